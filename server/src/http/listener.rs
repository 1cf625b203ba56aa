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
//! * **Lingering close** ([`crate::http::linger`]): a connection closed while its
//!   client is still sending (after a `413`, say) is drained for up to 2 s
//!   first, so the client reads the answer instead of a reset.
//!
//! * **Agent links on their own workers.** A connection whose request line
//!   is an agent link's (`GET /api/v1/agent`, seen without reading it) is
//!   served on the sessions' runtime ([`crate::http::runtime`]), its socket
//!   registered with that runtime's reactor; the rest stay here.
//!
//! Shutdown is graceful: connections finish their requests, bounded by 5 s.

use crate::http::runtime::LinkRuntime;
use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use hyper_util::service::TowerToHyperService;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore};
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

/// Whether a connection opens with an agent link's upgrade request, seen
/// in its first bytes without reading them. A request line split over two
/// segments reads as another request (it is served all the same, with the
/// API's connections).
async fn opens_agent_link(stream: &TcpStream) -> bool {
    const GET: &[u8] = b"GET ";
    const PATH: &[u8] = aros_agent::link::PATH.as_bytes();
    let mut head = [0u8; GET.len() + PATH.len() + 1];
    match stream.peek(&mut head).await {
        Ok(n) if n == head.len() => head.starts_with(GET) && head[GET.len()..].starts_with(PATH) && matches!(head[head.len() - 1], b' ' | b'?'),
        _ => false,
    }
}

/// An accepted connection with its place in the cap, to be served.
struct Connection {
    app: Router,
    builder: Builder<TokioExecutor>,
    lingerers: crate::http::linger::Lingerers,
    watcher: hyper_util::server::graceful::Watcher,
    slot: Arc<Slot>,
    pool: Arc<Pool>,
    permit: OwnedSemaphorePermit,
}

impl Connection {
    /// Serves the connection on the current runtime until it ends or is
    /// evicted; over TLS when `tls` is given, its handshake bounded by
    /// `handshake` (a connection still in its handshake has sent no request,
    /// so the cap may evict it).
    async fn serve(self, stream: TcpStream, tls: Option<tokio_rustls::TlsAcceptor>, handshake: Duration) {
        let peer = stream.peer_addr().ok();
        let unread = crate::http::linger::Unread::default();
        let lingering = crate::http::linger::Lingering::new(stream, self.lingerers.clone(), unread.clone());
        let Some(acceptor) = tls else {
            return self.serve_io(lingering, unread, peer, false).await;
        };
        let accepted = tokio::select! {
            r = tokio::time::timeout(handshake, acceptor.accept(lingering)) => match r {
                Ok(Ok(s)) => Some(s),
                Ok(Err(e)) => {
                    tracing::debug!(?peer, error = %e, "TLS handshake failed");
                    None
                }
                Err(_) => None,
            },
            _ = self.slot.evict.notified() => None,
        };
        match accepted {
            Some(s) => self.serve_io(s, unread, peer, true).await,
            None => self.close(),
        }
    }

    /// Serves HTTP on `io` (the TCP stream, or TLS over it: `tls`).
    async fn serve_io<S>(self, io: S, unread: crate::http::linger::Unread, peer: Option<std::net::SocketAddr>, tls: bool)
    where
        S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    {
        let Self { app, builder, lingerers: _, watcher, slot, pool, permit } = self;
        let marker = slot.clone();
        let tracker = unread;
        let svc = TowerToHyperService::new(app.map_request(move |mut req: axum::extract::Request<hyper::body::Incoming>| {
            marker.requested.store(true, Ordering::Relaxed);
            if let Some(p) = peer {
                req.extensions_mut().insert(axum::extract::ConnectInfo(p));
            }
            if tls {
                req.extensions_mut().insert(crate::http::tls::OverTls);
            }
            req.map(|body| tracker.track(body))
        }));
        let conn = builder.serve_connection_with_upgrades(TokioIo::new(io), svc).into_owned();
        tokio::select! {
            _ = watcher.watch(conn) => {}
            _ = slot.evict.notified() => {}
        }
        pool.remove(&slot);
        drop(permit);
    }

    /// Serves an agent link's connection on the sessions' runtime, its
    /// socket registered with that runtime's reactor, so the worker that
    /// is woken by the socket runs its session; any other one here. A
    /// connection that sends nothing within `opening` is closed, as hyper
    /// would (its header read timeout), and so is one evicted meanwhile.
    async fn place(self, stream: TcpStream, agents: &LinkRuntime, opening: Duration) {
        let opens = tokio::select! {
            opens = tokio::time::timeout(opening, opens_agent_link(&stream)) => opens.ok(),
            _ = self.slot.evict.notified() => None,
        };
        match opens {
            Some(false) => self.serve(stream, None, opening).await,
            Some(true) => match stream.into_std() {
                Ok(stream) => drop(agents.spawn(async move {
                    match TcpStream::from_std(stream) {
                        Ok(stream) => self.serve(stream, None, opening).await,
                        Err(_) => self.close(),
                    }
                })),
                Err(_) => self.close(),
            },
            None => self.close(),
        }
    }

    /// Closes the connection unserved, freeing its place in the cap.
    fn close(self) {
        self.pool.remove(&self.slot);
    }
}

/// Serves `app` on `listener` until `shutdown` resolves; agent links on
/// `agents`' runtime when given (see [`Connection::place`]), everything
/// else on the current one.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    agents: Option<LinkRuntime>,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    serve_with(listener, app, limits, agents, None, shutdown).await
}

/// [`serve`] over TLS with `tls` (see [`crate::http::tls`]). The request
/// line is encrypted, so connections are not placed by it: every one is
/// served here, and an agent link's session still runs on the link
/// runtime's workers (the endpoint spawns it there).
pub async fn serve_tls(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    agents: Option<LinkRuntime>,
    tls: Arc<rustls::ServerConfig>,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    serve_with(listener, app, limits, agents, Some(tokio_rustls::TlsAcceptor::from(tls)), shutdown).await
}

async fn serve_with(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    agents: Option<LinkRuntime>,
    tls: Option<tokio_rustls::TlsAcceptor>,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    let app = layers(app, &limits);
    let permits = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let pool = Arc::new(Pool::default());
    let lingerers = crate::http::linger::Lingerers::default();
    let mut builder = Builder::new(TokioExecutor::new());
    let header_read_timeout = limits.header_read_timeout.min(Duration::from_secs(30));
    builder.http1().timer(TokioTimer::new()).header_read_timeout(header_read_timeout).keep_alive(true);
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
        let connection = Connection {
            app: app.clone(),
            builder: builder.clone(),
            lingerers: lingerers.clone(),
            watcher: graceful.watcher(),
            slot,
            pool: pool.clone(),
            permit,
        };
        let agents = agents.clone();
        let opening = header_read_timeout;
        let tls = tls.clone();
        tokio::spawn(async move {
            match (agents, tls) {
                (Some(agents), None) => connection.place(stream, &agents, opening).await,
                (_, tls) => connection.serve(stream, tls, opening).await,
            }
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

    /// The thread that served a request: the oracle for where a connection runs.
    fn where_served() -> Router {
        let name = || async { std::thread::current().name().unwrap_or("").to_string() };
        Router::new()
            .route(aros_agent::link::PATH, axum::routing::get(name))
            .route("/api/v1/agents", axum::routing::get(name))
            .route("/api/v1/health", axum::routing::get(name))
    }

    async fn get(addr: std::net::SocketAddr, parts: &[&str]) -> String {
        let mut c = tokio::net::TcpStream::connect(addr).await.unwrap();
        for (i, p) in parts.iter().enumerate() {
            if i > 0 {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            c.write_all(p.as_bytes()).await.unwrap();
        }
        let mut answer = Vec::new();
        tokio::time::timeout(Duration::from_secs(5), c.read_to_end(&mut answer)).await.expect("answered in 5 s").unwrap();
        let answer = String::from_utf8_lossy(&answer).to_string();
        assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
        answer.rsplit("\r\n").next().unwrap_or_default().to_string()
    }

    /// Agent links are served on the sessions' workers (named `aros-link`)
    /// from their first byte; everything else, a look-alike path and a
    /// request line that comes in two pieces included, on the API's; a
    /// connection that says nothing is closed at the header timeout.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn agent_links_are_served_on_the_sessions_workers() {
        let sessions = LinkRuntime::start(1).unwrap();
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let limits = Limits { header_read_timeout: Duration::from_millis(300), ..Default::default() };
        tokio::spawn(serve(listener, where_served(), limits, Some(sessions.clone()), std::future::pending()));
        let close = "host: x\r\nconnection: close\r\n\r\n";
        assert_eq!(get(addr, &[&format!("GET /api/v1/agent HTTP/1.1\r\n{close}")]).await, "aros-link");
        assert_eq!(get(addr, &[&format!("GET /api/v1/agent?x=1 HTTP/1.1\r\n{close}")]).await, "aros-link");
        let others: [Vec<String>; 3] = [
            vec![format!("GET /api/v1/agents HTTP/1.1\r\n{close}")],
            vec![format!("GET /api/v1/health HTTP/1.1\r\n{close}")],
            vec!["GE".into(), format!("T /api/v1/agent HTTP/1.1\r\n{close}")],
        ];
        for parts in &others {
            let parts: Vec<&str> = parts.iter().map(String::as_str).collect();
            let served = get(addr, &parts).await;
            assert!(!served.starts_with("aros-link"), "{parts:?} was served on {served}");
        }
        let mut silent = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut rest = Vec::new();
        let closed = tokio::time::timeout(Duration::from_secs(3), silent.read_to_end(&mut rest)).await;
        assert!(matches!(closed, Ok(Ok(0))), "a silent connection is closed at the header timeout: {closed:?}");
    }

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
        tokio::spawn(serve(listener, app, Limits::default(), None, std::future::pending()));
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
