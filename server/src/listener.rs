//! The HTTP listener: axum's router served by hyper with the limits a
//! service in front of robots needs, none of which `axum::serve` sets.
//!
//! * **Connection cap.** At most [`Limits::max_connections`] connections
//!   are served at once. When they are all taken, the oldest connection that
//!   has not yet sent a whole request head (a stalled or idle one) is closed
//!   to make room, so a slowloris flood cannot lock out a health check or a
//!   robot; only when every connection is busy with a request is the
//!   newcomer answered `503` with `Retry-After` and closed. A flood cannot
//!   exhaust file descriptors either way. (Upgraded WebSockets leave the
//!   HTTP pool once upgraded; their own idle timeouts bound them.)
//! * **Header read timeout.** A request's headers must arrive within
//!   [`Limits::header_read_timeout`] (at most 30 s) of the connection
//!   opening or going idle after a response; a stalled half-sent request, or
//!   an idle keep-alive connection, is closed then.
//! * **Request timeouts** (tower layers in [`layers`]): a body must arrive
//!   within [`Limits::body_timeout`] and a response be ready within
//!   [`Limits::request_timeout`]; WebSocket sessions, once upgraded, have
//!   their own idle timeouts.
//!
//! * **Lingering close** ([`crate::linger`]): a connection closed while its
//!   client is still sending (after a `413`, say) is drained for up to 2 s
//!   first, so the client reads the answer instead of a reset.
//!
//! Shutdown is graceful: connections finish their requests, bounded by 5 s.

use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use hyper_util::service::TowerToHyperService;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpListener;
use tokio::sync::{Notify, Semaphore};
use tower::ServiceExt;

/// Connection and request limits, with their defaults.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections served at once. Default 512.
    pub max_connections: usize,
    /// Time for a request's headers to arrive. Default 10 s.
    pub header_read_timeout: Duration,
    /// Time for a request's body to arrive. Default 30 s.
    pub body_timeout: Duration,
    /// Time for a response to be ready. Default 60 s.
    pub request_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_connections: 512,
            header_read_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(30),
            request_timeout: Duration::from_secs(60),
        }
    }
}

/// The request-level limits as tower layers around `router`.
pub fn layers(router: Router, limits: &Limits) -> Router {
    use axum::http::StatusCode;
    use tower_http::timeout::{RequestBodyTimeoutLayer, TimeoutLayer};
    router.layer(TimeoutLayer::with_status_code(StatusCode::GATEWAY_TIMEOUT, limits.request_timeout)).layer(RequestBodyTimeoutLayer::new(limits.body_timeout))
}

const BUSY: &[u8] = b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\nretry-after: 1\r\nconnection: close\r\ncontent-length: 76\r\n\r\n{\"error\":\"unavailable\",\"message\":\"too many connections; retry in a second\"}";

/// One served connection, as the cap sees it.
struct Slot {
    /// Set once the connection's first request head has arrived.
    requested: AtomicBool,
    /// Closes the connection.
    evict: Notify,
}

/// The connections being served, oldest first.
#[derive(Default)]
struct Pool {
    slots: Mutex<VecDeque<Arc<Slot>>>,
}

impl Pool {
    /// Closes the oldest connection that has sent no request yet; false if
    /// every connection is busy with one.
    fn evict_one(&self) -> bool {
        let slots = self.slots.lock().expect("pool lock");
        match slots.iter().find(|s| !s.requested.load(Ordering::Relaxed)) {
            Some(s) => {
                s.evict.notify_one();
                true
            }
            None => false,
        }
    }

    fn remove(&self, slot: &Arc<Slot>) {
        self.slots.lock().expect("pool lock").retain(|s| !Arc::ptr_eq(s, slot));
    }
}

/// Serves `app` on `listener` until `shutdown` resolves.
pub async fn serve(listener: TcpListener, app: Router, limits: Limits, shutdown: impl std::future::Future<Output = ()>) -> std::io::Result<()> {
    let app = layers(app, &limits);
    let permits = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let pool = Arc::new(Pool::default());
    let lingerers = crate::linger::Lingerers::default();
    let mut builder = Builder::new(TokioExecutor::new());
    builder.http1().timer(TokioTimer::new()).header_read_timeout(limits.header_read_timeout.min(Duration::from_secs(30))).keep_alive(true);
    builder.http2().timer(TokioTimer::new()).keep_alive_interval(Some(Duration::from_secs(20)));
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    tokio::pin!(shutdown);
    loop {
        let (mut stream, _) = tokio::select! {
            _ = &mut shutdown => break,
            r = listener.accept() => match r {
                Ok(s) => s,
                Err(_) => {
                    // EMFILE and friends: back off briefly instead of spinning or exiting.
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                }
            },
        };
        let permit = match permits.clone().try_acquire_owned() {
            Ok(p) => Some(p),
            Err(_) if pool.evict_one() => tokio::time::timeout(Duration::from_millis(200), permits.clone().acquire_owned()).await.ok().and_then(|p| p.ok()),
            Err(_) => None,
        };
        let Some(permit) = permit else {
            tokio::spawn(async move {
                let _ = tokio::time::timeout(Duration::from_secs(1), stream.write_all(BUSY)).await;
                let _ = stream.shutdown().await;
            });
            continue;
        };
        let _ = stream.set_nodelay(true);
        let slot = Arc::new(Slot { requested: AtomicBool::new(false), evict: Notify::new() });
        pool.slots.lock().expect("pool lock").push_back(slot.clone());
        let marker = slot.clone();
        let unread = crate::linger::Unread::default();
        let tracker = unread.clone();
        let svc = TowerToHyperService::new(app.clone().map_request(move |req: axum::extract::Request<hyper::body::Incoming>| {
            marker.requested.store(true, Ordering::Relaxed);
            req.map(|body| tracker.track(body))
        }));
        let conn = builder.serve_connection_with_upgrades(TokioIo::new(crate::linger::Lingering::new(stream, lingerers.clone(), unread)), svc).into_owned();
        let conn = graceful.watch(conn);
        let pool = pool.clone();
        tokio::spawn(async move {
            tokio::select! {
                _ = conn => {}
                _ = slot.evict.notified() => {}
            }
            pool.remove(&slot);
            drop(permit);
        });
    }
    drop(listener);
    let _ = tokio::time::timeout(Duration::from_secs(5), graceful.shutdown()).await;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::extract::DefaultBodyLimit;
    use axum::routing::post;
    use tokio::io::AsyncReadExt;

    /// A client a moment behind the server: it has sent just past the body
    /// limit when the server answers `413`, and nothing of it is in flight.
    /// It must still write the rest of its body and read the answer. The
    /// oracle is the kernel: closing at once (the lingering decided only by
    /// data waiting) resets this client; checked by ignoring `Unread`.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_slow_client_past_the_body_limit_reads_its_413() {
        const LIMIT: usize = 64 << 10;
        let app = Router::new().route("/up", post(|body: axum::body::Bytes| async move { body.len().to_string() })).layer(DefaultBodyLimit::max(LIMIT));
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        tokio::spawn(serve(listener, app, Limits::default(), std::future::pending()));
        for _ in 0..3 {
            let mut c = tokio::net::TcpStream::connect(addr).await.unwrap();
            let total = 4 * LIMIT;
            c.write_all(format!("POST /up HTTP/1.1\r\nhost: x\r\ncontent-length: {total}\r\n\r\n").as_bytes()).await.unwrap();
            c.write_all(&vec![b'a'; LIMIT + 1]).await.unwrap();
            tokio::time::sleep(Duration::from_millis(300)).await;
            for _ in 0..(total - LIMIT - 1) / 4096 {
                c.write_all(&[b'b'; 4096]).await.expect("the rest of the body is taken, not reset");
                tokio::time::sleep(Duration::from_micros(200)).await;
            }
            c.write_all(&vec![b'c'; (total - LIMIT - 1) % 4096]).await.expect("the rest of the body is taken, not reset");
            let mut answer = Vec::new();
            tokio::time::timeout(Duration::from_secs(5), c.read_to_end(&mut answer)).await.unwrap().expect("the answer, not a reset");
            let answer = String::from_utf8_lossy(&answer);
            assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
        }
    }
}
