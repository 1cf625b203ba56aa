//! systemd's service notifications (`sd_notify`): `READY=1` once the agent
//! runs, and `WATCHDOG=1` from the onboard loop while it turns, so that a
//! unit with `WatchdogSec=` restarts an agent whose loop hangs (the base's
//! own command timeout stops the robot meanwhile).
//!
//! The protocol is one datagram per notification to the Unix socket named
//! by `NOTIFY_SOCKET` (a path, or `@name` in the abstract namespace);
//! `WATCHDOG_USEC` gives the watchdog's period, and the loop notifies at
//! half of it. Without `NOTIFY_SOCKET` (not under systemd) nothing is sent.

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

/// A connection to systemd's notification socket.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    /// How often to send `WATCHDOG=1` (half `WATCHDOG_USEC`), if asked.
    every: Option<Duration>,
    last: Option<Instant>,
}

/// The watchdog's notification period from `WATCHDOG_USEC`: half of it.
pub fn period(watchdog_usec: Option<&str>) -> Option<Duration> {
    let us: u64 = watchdog_usec?.trim().parse().ok().filter(|u| *u > 0)?;
    Some(Duration::from_micros(us / 2))
}

impl Notifier {
    /// From `NOTIFY_SOCKET` and `WATCHDOG_USEC`; None when not under systemd.
    pub fn from_env() -> Option<Self> {
        let path = std::env::var_os("NOTIFY_SOCKET")?;
        let every = period(std::env::var("WATCHDOG_USEC").ok().as_deref());
        Self::connect(&path, every).ok()
    }

    /// To the socket at `path` (`@` first: abstract namespace).
    pub fn connect(path: &std::ffi::OsStr, every: Option<Duration>) -> std::io::Result<Self> {
        use std::os::unix::ffi::OsStrExt;
        let socket = UnixDatagram::unbound()?;
        let bytes = path.as_bytes();
        if let Some(name) = bytes.strip_prefix(b"@") {
            use std::os::linux::net::SocketAddrExt;
            let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
            socket.connect_addr(&addr)?;
        } else {
            socket.connect(path)?;
        }
        Ok(Self { socket, every, last: None })
    }

    /// Tells systemd the service is up.
    pub fn ready(&self) {
        let _ = self.socket.send(b"READY=1\nSTATUS=running");
    }

    /// `WATCHDOG=1` when one is due (call it often; it sends at the period).
    pub fn ping(&mut self) {
        let Some(every) = self.every else { return };
        let now = Instant::now();
        if self.last.is_none_or(|t| now.duration_since(t) >= every) {
            self.last = Some(now);
            let _ = self.socket.send(b"WATCHDOG=1");
        }
    }

    /// Tells systemd the service is stopping.
    pub fn stopping(&self) {
        let _ = self.socket.send(b"STOPPING=1");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notifications_reach_the_socket_at_the_watchdog_period() {
        assert_eq!(period(Some("10000000")), Some(Duration::from_secs(5)));
        assert_eq!(period(Some("0")), None);
        assert_eq!(period(Some("x")), None);
        assert_eq!(period(None), None);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let systemd = UnixDatagram::bind(&path).unwrap();
        systemd.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut n = Notifier::connect(path.as_os_str(), Some(Duration::from_millis(50))).unwrap();
        n.ready();
        let mut buf = [0u8; 64];
        let len = systemd.recv(&mut buf).unwrap();
        assert!(buf[..len].starts_with(b"READY=1"));
        n.ping();
        n.ping();
        let len = systemd.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"WATCHDOG=1");
        systemd.set_nonblocking(true).unwrap();
        assert!(systemd.recv(&mut buf).is_err(), "the second ping within the period sends nothing");
        std::thread::sleep(Duration::from_millis(60));
        n.ping();
        systemd.set_nonblocking(false).unwrap();
        let len = systemd.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"WATCHDOG=1");
    }
}
