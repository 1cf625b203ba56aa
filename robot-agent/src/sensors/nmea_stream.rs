//! NMEA 0183 straight from an RTK receiver's byte stream (the paper's EMLID
//! Reach RS+ serves it over TCP or its serial port): where the receiver is
//! ([`GnssSource`], from `nmea+tcp://HOST:PORT` or
//! `nmea+serial:///dev/ttyACM0?baud=115200`), and the splitting of a
//! byte stream into checked GGA sentences ([`NmeaSplitter`]). A malformed
//! line, a checksum error or an overlong line is counted in [`NmeaStats`]
//! and skipped, never fatal. The sentences then go through the same
//! [`super::gnss::parse_gga`] path as the simulated receiver's.

use super::gnss::nmea_checksum;
use std::fmt;
use std::str::FromStr;

/// Longest line kept [bytes]; NMEA allows 82, receivers add a little.
pub const MAX_LINE: usize = 256;

/// The serial line speed when the address does not give one [baud].
pub const DEFAULT_BAUD: u32 = 115_200;

/// Where GGA sentences come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GnssSource {
    /// A TCP server on the receiver (EMLID: "TCP server" output).
    Tcp { host: String, port: u16 },
    /// A serial device (USB CDC-ACM or a UART), 8N1 at `baud`.
    Serial { path: String, baud: u32 },
}

/// Why a GNSS source address was refused; each names the part at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GnssSourceError {
    #[error("`{0}`: expected nmea+tcp://HOST:PORT or nmea+serial:///dev/DEVICE?baud=N")]
    Scheme(String),
    #[error("`{0}`: the host is empty")]
    Host(String),
    #[error("`{0}`: the port must be a number from 1 to 65535")]
    Port(String),
    #[error("`{0}`: the device must be an absolute path, e.g. nmea+serial:///dev/ttyACM0")]
    Device(String),
    #[error("`{0}`: baud must be a number from 1200 to 4000000 (`?baud=115200`)")]
    Baud(String),
}

impl FromStr for GnssSource {
    type Err = GnssSourceError;
    fn from_str(s: &str) -> Result<Self, GnssSourceError> {
        if let Some(rest) = s.strip_prefix("nmea+serial://") {
            let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
            if !path.starts_with('/') || path.len() < 2 {
                return Err(GnssSourceError::Device(s.into()));
            }
            let mut baud = DEFAULT_BAUD;
            for kv in query.split('&').filter(|kv| !kv.is_empty()) {
                match kv.split_once('=') {
                    Some(("baud", v)) => baud = v.parse().ok().filter(|b| (1200..=4_000_000).contains(b)).ok_or_else(|| GnssSourceError::Baud(s.into()))?,
                    _ => return Err(GnssSourceError::Baud(s.into())),
                }
            }
            return Ok(GnssSource::Serial { path: path.into(), baud });
        }
        let rest = s.strip_prefix("nmea+tcp://").ok_or_else(|| GnssSourceError::Scheme(s.into()))?;
        let rest = rest.trim_end_matches('/');
        let (host, port) = rest.rsplit_once(':').ok_or_else(|| GnssSourceError::Port(s.into()))?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(GnssSourceError::Host(s.into()));
        }
        let port = port.parse::<u16>().ok().filter(|p| *p > 0).ok_or_else(|| GnssSourceError::Port(s.into()))?;
        Ok(GnssSource::Tcp { host: host.into(), port })
    }
}

impl fmt::Display for GnssSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tcp { host, port } if host.contains(':') => write!(f, "nmea+tcp://[{host}]:{port}"),
            Self::Tcp { host, port } => write!(f, "nmea+tcp://{host}:{port}"),
            Self::Serial { path, baud } => write!(f, "nmea+serial://{path}?baud={baud}"),
        }
    }
}

/// What the splitter has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NmeaStats {
    /// Well-formed sentences with a good checksum, of any type.
    pub sentences: u64,
    /// Of those, GGA sentences (passed on).
    pub gga: u64,
    /// Sentences whose checksum did not match.
    pub bad_checksum: u64,
    /// Lines that were not sentences at all, or longer than [`MAX_LINE`].
    pub malformed: u64,
}

/// Splits a byte stream into checked NMEA sentences and keeps the GGAs.
#[derive(Debug, Default)]
pub struct NmeaSplitter {
    line: Vec<u8>,
    overlong: bool,
    pub stats: NmeaStats,
}

impl NmeaSplitter {
    /// Feeds bytes as they arrive; appends every complete, checked GGA
    /// sentence (without its line ending) to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<String>) {
        for &b in bytes {
            match b {
                b'\n' | b'\r' => {
                    if self.overlong {
                        self.stats.malformed += 1;
                    } else if !self.line.is_empty() {
                        let line = std::mem::take(&mut self.line);
                        self.sentence(&line, out);
                    }
                    self.line.clear();
                    self.overlong = false;
                }
                _ if self.line.len() >= MAX_LINE => self.overlong = true,
                _ => self.line.push(b),
            }
        }
    }

    fn sentence(&mut self, line: &[u8], out: &mut Vec<String>) {
        let Ok(text) = std::str::from_utf8(line) else {
            self.stats.malformed += 1;
            return;
        };
        let Some((body, sum)) = text.strip_prefix('$').and_then(|t| t.rsplit_once('*')) else {
            self.stats.malformed += 1;
            return;
        };
        match u8::from_str_radix(sum.trim(), 16) {
            Ok(s) if sum.trim().len() == 2 && s == nmea_checksum(body) => {}
            Ok(_) if sum.trim().len() == 2 => {
                self.stats.bad_checksum += 1;
                return;
            }
            _ => {
                self.stats.malformed += 1;
                return;
            }
        }
        self.stats.sentences += 1;
        // Any talker: GPGGA, GNGGA, GLGGA, …
        if body.len() >= 5 && &body[2..5] == "GGA" {
            self.stats.gga += 1;
            out.push(text.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::gnss::{format_gga, parse_gga, FixQuality, LocalFrame};
    use proptest::prelude::*;

    fn good() -> String {
        format_gga(12.0 * 3600.0, Some((42.858, -80.266)), FixQuality::RtkFixed, 12, 0.7, 1.0)
    }

    #[test]
    fn addresses_parse_or_name_the_part_at_fault() {
        assert_eq!("nmea+tcp://192.168.42.1:9001".parse(), Ok(GnssSource::Tcp { host: "192.168.42.1".into(), port: 9001 }));
        assert_eq!("nmea+tcp://[::1]:2000".parse::<GnssSource>().unwrap().to_string(), "nmea+tcp://[::1]:2000");
        assert!(matches!("tcp://x:1".parse::<GnssSource>(), Err(GnssSourceError::Scheme(_))));
        assert!(matches!("nmea+tcp://:9001".parse::<GnssSource>(), Err(GnssSourceError::Host(_))));
        assert!(matches!("nmea+tcp://reach:0".parse::<GnssSource>(), Err(GnssSourceError::Port(_))));
        assert!(matches!("nmea+tcp://reach".parse::<GnssSource>(), Err(GnssSourceError::Port(_))));
        assert_eq!("nmea+serial:///dev/ttyACM0?baud=115200".parse(), Ok(GnssSource::Serial { path: "/dev/ttyACM0".into(), baud: 115_200 }));
        assert_eq!("nmea+serial:///dev/ttyUSB1".parse(), Ok(GnssSource::Serial { path: "/dev/ttyUSB1".into(), baud: DEFAULT_BAUD }));
        assert_eq!("nmea+serial:///dev/ttyS0?baud=38400".parse::<GnssSource>().unwrap().to_string(), "nmea+serial:///dev/ttyS0?baud=38400");
        assert!(matches!("nmea+serial://dev/ttyACM0".parse::<GnssSource>(), Err(GnssSourceError::Device(_))));
        assert!(matches!("nmea+serial:///dev/ttyACM0?baud=fast".parse::<GnssSource>(), Err(GnssSourceError::Baud(_))));
        assert!(matches!("nmea+serial:///dev/ttyACM0?baud=0".parse::<GnssSource>(), Err(GnssSourceError::Baud(_))));
        assert!(matches!("nmea+serial:///dev/ttyACM0?parity=odd".parse::<GnssSource>(), Err(GnssSourceError::Baud(_))));
    }

    #[test]
    fn good_sentences_pass_in_any_chunking_and_bad_ones_are_counted() {
        let g = good();
        let mut bad = g.clone();
        bad.replace_range(bad.len() - 2.., "00");
        let stream = format!("{g}\r\n$GPRMC,foo*00\r\ngarbage\n{bad}\r\n{}\n{g}\r\n", "x".repeat(400));
        for chunk in [1, 7, 64, stream.len()] {
            let mut sp = NmeaSplitter::default();
            let mut out = Vec::new();
            for c in stream.as_bytes().chunks(chunk) {
                sp.feed(c, &mut out);
            }
            assert_eq!(out, vec![g.clone(), g.clone()], "chunks of {chunk}");
            assert_eq!(sp.stats, NmeaStats { sentences: 2, gga: 2, bad_checksum: 2, malformed: 2 }, "chunks of {chunk}");
        }
        let fix = parse_gga(&good(), &LocalFrame::simcoe()).unwrap();
        assert_eq!(fix.quality, 4, "the sentence goes through the existing GGA path");
    }

    proptest! {
        #[test]
        fn any_bytes_are_split_without_panic_and_every_output_is_checked(bytes in prop::collection::vec(any::<u8>(), 0..2000)) {
            let mut sp = NmeaSplitter::default();
            let mut out = Vec::new();
            sp.feed(&bytes, &mut out);
            for s in &out {
                let (body, sum) = s[1..].rsplit_once('*').unwrap();
                prop_assert_eq!(u8::from_str_radix(sum, 16).unwrap(), nmea_checksum(body));
                prop_assert!(s.len() <= MAX_LINE);
            }
            prop_assert_eq!(sp.stats.gga as usize, out.len());
        }
    }
}
