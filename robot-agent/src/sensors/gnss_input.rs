//! A direct RTK-GNSS input: reads NMEA from the receiver at a
//! [`GnssSource`] (TCP, or a serial device) on its own thread, reconnecting
//! (1 s doubling to 5 s) whenever the stream drops or the device goes away,
//! and hands every checked GGA sentence to the onboard loop as it arrives. Counts of good and bad sentences are
//! shared with the caller; nothing a receiver sends can stop the thread.

use crate::sensors::nmea_stream::{GnssSource, NmeaSplitter, NmeaStats};
use std::io::Read;
use std::net::TcpStream;

/// Opens the stream, with a short read timeout so a stop is quick.
fn open(source: &GnssSource) -> Option<Box<dyn Read + Send>> {
    match source {
        GnssSource::Tcp { host, port } => {
            let addr = format!("{host}:{port}");
            let s = std::net::ToSocketAddrs::to_socket_addrs(&addr)
                .ok()
                .and_then(|mut a| a.next())
                .and_then(|a| TcpStream::connect_timeout(&a, Duration::from_secs(2)).ok())?;
            s.set_read_timeout(Some(Duration::from_millis(200))).ok()?;
            Some(Box::new(s))
        }
        GnssSource::Serial { path, baud } => {
            let port = serialport::new(path, *baud).timeout(Duration::from_millis(200)).open().ok()?;
            Some(Box::new(port))
        }
    }
}
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The reader's handle: its counters and its stop flag.
pub struct GnssInput {
    pub stats: Arc<Mutex<NmeaStats>>,
    /// Connections made so far.
    pub connections: Arc<std::sync::atomic::AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for GnssInput {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts reading `source`; `on_gga` receives each checked GGA sentence.
pub fn spawn(source: GnssSource, mut on_gga: impl FnMut(String) + Send + 'static) -> GnssInput {
    let stats = Arc::new(Mutex::new(NmeaStats::default()));
    let connections = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let (st, cn, sp) = (stats.clone(), connections.clone(), stop.clone());
    let thread = std::thread::Builder::new()
        .name("aros-gnss".into())
        .spawn(move || {
            let mut backoff = Duration::from_secs(1);
            let mut out = Vec::new();
            while !sp.load(Ordering::Relaxed) {
                if let Some(mut s) = open(&source) {
                    cn.fetch_add(1, Ordering::Relaxed);
                    backoff = Duration::from_secs(1);
                    let mut splitter = NmeaSplitter::default();
                    let mut buf = [0u8; 4096];
                    while !sp.load(Ordering::Relaxed) {
                        match s.read(&mut buf) {
                            Ok(0) => break,
                            Ok(n) => {
                                let before = splitter.stats;
                                splitter.feed(&buf[..n], &mut out);
                                let mut total = st.lock().expect("stats lock");
                                total.sentences += splitter.stats.sentences - before.sentences;
                                total.gga += splitter.stats.gga - before.gga;
                                total.bad_checksum += splitter.stats.bad_checksum - before.bad_checksum;
                                total.malformed += splitter.stats.malformed - before.malformed;
                                drop(total);
                                out.drain(..).for_each(&mut on_gga);
                            }
                            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                            Err(_) => break,
                        }
                    }
                }
                // Wait before reconnecting, in small steps so a stop is quick.
                let mut waited = Duration::ZERO;
                while waited < backoff && !sp.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(50));
                    waited += Duration::from_millis(50);
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
            }
        })
        .ok();
    GnssInput { stats, connections, stop, thread }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::gnss::{format_gga, FixQuality};
    use std::io::Write;

    /// A receiver on loopback that serves `n` sentences (and junk) per
    /// connection, then drops it; the reader reconnects and loses nothing
    /// of a connection it read.
    #[test]
    fn the_reader_survives_junk_and_drops_and_reconnects() {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let server = std::thread::spawn(move || {
            for round in 0..2 {
                let (mut c, _) = l.accept().unwrap();
                for i in 0..5 {
                    let g = format_gga((round * 10 + i) as f64, Some((42.858, -80.266)), FixQuality::RtkFixed, 12, 0.7, 1.0);
                    c.write_all(format!("{g}\r\n$GPGSV,junk*00\r\nnot nmea\r\n").as_bytes()).unwrap();
                }
                c.flush().unwrap();
                std::thread::sleep(Duration::from_millis(100));
            }
        });
        let got = Arc::new(Mutex::new(Vec::new()));
        let g2 = got.clone();
        let input = spawn(format!("nmea+tcp://127.0.0.1:{port}").parse().unwrap(), move |s| g2.lock().unwrap().push(s));
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while got.lock().unwrap().len() < 10 && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        server.join().unwrap();
        assert_eq!(got.lock().unwrap().len(), 10, "every GGA of both connections");
        let stats = *input.stats.lock().unwrap();
        assert_eq!((stats.gga, stats.bad_checksum, stats.malformed), (10, 10, 10));
        assert!(input.connections.load(Ordering::Relaxed) >= 2, "it reconnected");
    }

    /// A serial receiver: a pseudo-terminal (a Python helper holds its
    /// master end and writes GGA with junk into it), read as
    /// `nmea+serial:///dev/pts/N?baud=115200`.
    #[test]
    fn a_serial_receiver_is_read_through_a_pty() {
        let g = format_gga(3600.0, Some((42.858, -80.266)), FixQuality::RtkFixed, 12, 0.7, 1.0);
        let script = format!(
            "import os,pty,sys,time\nm,s=pty.openpty()\nprint(os.ttyname(s),flush=True)\ntime.sleep(0.5)\nfor i in range(20):\n    os.write(m,b'{g}\\r\\n$GPGSV,junk*00\\r\\n')\n    time.sleep(0.05)\ntime.sleep(1)\n"
        );
        let Ok(mut helper) = std::process::Command::new("python3").args(["-c", &script]).stdout(std::process::Stdio::piped()).spawn() else {
            panic!("python3 is needed for the pty helper");
        };
        let mut name = String::new();
        std::io::BufRead::read_line(&mut std::io::BufReader::new(helper.stdout.take().unwrap()), &mut name).unwrap();
        let got = Arc::new(Mutex::new(Vec::new()));
        let g2 = got.clone();
        let input = spawn(format!("nmea+serial://{}?baud=115200", name.trim()).parse().unwrap(), move |s| g2.lock().unwrap().push(s));
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while got.lock().unwrap().len() < 15 && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = helper.wait();
        let n = got.lock().unwrap().len();
        assert!(n >= 15, "GGA read from the serial device: {n} of 20");
        assert!(got.lock().unwrap().iter().all(|s| *s == g));
        assert!(input.stats.lock().unwrap().bad_checksum >= 15, "the junk is counted");
    }
}
