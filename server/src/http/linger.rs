//! Lingering close: a connection closed while its client is still sending
//! is drained for a moment before the socket goes away, so that the client
//! reads the answer it was sent.
//!
//! The server answers a body over its limit (`413`) once it has read the
//! limit, and hyper then closes the connection. Closing a socket whose
//! receive buffer still holds data makes the kernel send a reset, and a
//! client that is still writing its body (reqwest, hyper, many robot-side
//! HTTP clients) then sees a broken pipe or a reset instead of the `413` and
//! its JSON error, and may drop the answer it had already received. nginx
//! calls the cure `lingering_close`: shut down the write side (the client
//! gets a FIN after the answer), read and discard what is still coming, and
//! only then close.
//!
//! Here a connection lingers only when its last request's body was not read
//! to its end ([`Tracked`] says so) or data is waiting at the moment it is
//! dropped. That is the case after an early answer, and not after an
//! ordinary close, an idle timeout or an eviction of a silent connection.
//! Data waiting alone is not enough: a client that is a moment behind the
//! server has nothing in flight when the answer goes out, and its next
//! write would meet a closed socket.
//! Lingering is bounded three ways: [`LINGER_TIME`] in all, [`LINGER_BYTES`]
//! read, and at most [`LINGERING`] connections at once (beyond that a
//! connection closes at once, as it would without this).

use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::Semaphore;

/// Longest a closed connection is drained.
pub const LINGER_TIME: Duration = Duration::from_secs(2);
/// Most bytes a closed connection is drained of.
pub const LINGER_BYTES: usize = 32 << 20;
/// Most connections lingering at once.
pub const LINGERING: usize = 64;

/// The budget of lingering connections a listener shares.
#[derive(Clone)]
pub struct Lingerers(Arc<Semaphore>);

impl Default for Lingerers {
    fn default() -> Self {
        Self(Arc::new(Semaphore::new(LINGERING)))
    }
}

/// Whether a connection's last request body is still unread, shared by the
/// connection's [`Lingering`] stream and its requests' [`Tracked`] bodies.
#[derive(Clone, Default)]
pub struct Unread(Arc<AtomicBool>);

impl Unread {
    /// Wraps a request's body so that reading it to its end clears the flag.
    pub fn track<B: hyper::body::Body>(&self, body: B) -> Tracked<B> {
        self.0.store(!body.is_end_stream(), Ordering::Relaxed);
        Tracked { inner: body, unread: self.clone() }
    }

    fn get(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// A request body that tells its connection when it has been read to its end.
pub struct Tracked<B> {
    inner: B,
    unread: Unread,
}

impl<B: hyper::body::Body + Unpin> hyper::body::Body for Tracked<B> {
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Result<hyper::body::Frame<B::Data>, B::Error>>> {
        let this = self.get_mut();
        let frame = ready!(Pin::new(&mut this.inner).poll_frame(cx));
        if frame.is_none() || this.inner.is_end_stream() {
            this.unread.0.store(false, Ordering::Relaxed);
        }
        Poll::Ready(frame)
    }
    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }
    fn size_hint(&self) -> hyper::body::SizeHint {
        self.inner.size_hint()
    }
}

/// A TCP stream that lingers when dropped with a request body unread or
/// data still arriving.
pub struct Lingering {
    stream: Option<TcpStream>,
    lingerers: Lingerers,
    unread: Unread,
}

impl Lingering {
    pub fn new(stream: TcpStream, lingerers: Lingerers, unread: Unread) -> Self {
        Self { stream: Some(stream), lingerers, unread }
    }

    fn stream(&mut self) -> &mut TcpStream {
        self.stream.as_mut().expect("a stream until dropped")
    }
}

impl AsyncRead for Lingering {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        Pin::new(self.get_mut().stream()).poll_read(cx, buf)
    }
}

impl AsyncWrite for Lingering {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        Pin::new(self.get_mut().stream()).poll_write(cx, buf)
    }
    fn poll_write_vectored(self: Pin<&mut Self>, cx: &mut Context<'_>, bufs: &[io::IoSlice<'_>]) -> Poll<io::Result<usize>> {
        Pin::new(self.get_mut().stream()).poll_write_vectored(cx, bufs)
    }
    fn is_write_vectored(&self) -> bool {
        self.stream.as_ref().is_some_and(|s| s.is_write_vectored())
    }
    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(self.get_mut().stream()).poll_flush(cx)
    }
    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(self.get_mut().stream()).poll_shutdown(cx)
    }
}

impl Drop for Lingering {
    fn drop(&mut self) {
        let Some(stream) = self.stream.take() else { return };
        let waiting = self.unread.get() || matches!(stream.try_read(&mut [0u8; 1]), Ok(n) if n > 0);
        if !waiting {
            return;
        }
        let (Ok(permit), Ok(runtime)) = (self.lingerers.0.clone().try_acquire_owned(), tokio::runtime::Handle::try_current()) else { return };
        runtime.spawn(async move {
            let _ = tokio::time::timeout(LINGER_TIME, drain(stream)).await;
            drop(permit);
        });
    }
}

/// Sends FIN after what was written, then reads and discards until the
/// client closes, errs, or has sent [`LINGER_BYTES`].
async fn drain(mut stream: TcpStream) {
    let _ = stream.shutdown().await;
    let mut sink = vec![0u8; 64 << 10];
    let mut read = 0;
    while read < LINGER_BYTES {
        match stream.read(&mut sink).await {
            Ok(0) | Err(_) => return,
            Ok(n) => read += n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The oracle is the kernel: without lingering, a server that answers
    /// early and closes resets the client still writing (this test fails
    /// then, checked by disabling the linger); with it, the client writes
    /// everything and reads the answer, every time.
    #[tokio::test]
    async fn a_client_still_sending_reads_the_early_answer() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let lingerers = Lingerers::default();
        let server = tokio::spawn(async move {
            for _ in 0..5 {
                let (s, _) = listener.accept().await.unwrap();
                let mut s = Lingering::new(s, lingerers.clone(), Unread::default());
                let mut head = vec![0u8; 1 << 20];
                s.read_exact(&mut head).await.unwrap();
                s.write_all(b"413 too large").await.unwrap();
                drop(s);
            }
        });
        for _ in 0..5 {
            let mut c = TcpStream::connect(addr).await.unwrap();
            let body = vec![b' '; 8 << 20];
            c.write_all(&body).await.expect("the whole body is taken, not reset");
            let mut answer = Vec::new();
            tokio::time::timeout(Duration::from_secs(5), c.read_to_end(&mut answer)).await.unwrap().unwrap();
            assert_eq!(answer, b"413 too large");
        }
        server.await.unwrap();
    }

    #[tokio::test]
    async fn an_ordinary_close_does_not_linger() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let lingerers = Lingerers::default();
        let mut c = TcpStream::connect(addr).await.unwrap();
        let (s, _) = listener.accept().await.unwrap();
        drop(Lingering::new(s, lingerers.clone(), Unread::default()));
        assert_eq!(lingerers.0.available_permits(), LINGERING, "nothing was waiting, so nothing lingers");
        let mut rest = Vec::new();
        tokio::time::timeout(Duration::from_secs(5), c.read_to_end(&mut rest)).await.unwrap().unwrap();
        assert!(rest.is_empty());
    }
}
