//! RTK-GNSS in NMEA 0183: the simulator writes GGA sentences, the agent
//! parses them with the `nmea` crate and projects them into `map`.
//!
//! * **Site.** The default local origin is the Simcoe research site,
//!   42°51′30.4562″N 80°15′56.1024″W. `map` is ENU (REP-105): x east,
//!   y north, metres from the origin's UTM coordinates (UTM zone 17T; the
//!   0.8° meridian convergence there is left in, as a robot using UTM would).
//! * **Fix quality** follows a Markov chain over 0.2 s epochs: RTK fixed (4)
//!   ↔ float (5) ↔ none (0). Mean times: fixed 300 s before a loss, float
//!   60 s before re-fix (the Reach RS+ needs 1–2 min), none 20 s.
//! * **Errors.** Fixed: white 1 cm (7 mm + 1 ppm). Float: a Gauss–Markov
//!   offset, σ 0.2 m, τ 30 s, plus white 5 cm. None: empty position fields.
//! * **Outages** (optional, [`Outages`]): no fix at all for a set time,
//!   periodically, as under a canopy; the receiver comes back in float.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Simcoe research site (paper Section 2.2).
/// GGA fix quality 4: RTK fixed.
pub const FIX_RTK: u8 = FixQuality::RtkFixed as u8;

pub const SIMCOE_LAT: f64 = 42.0 + 51.0 / 60.0 + 30.4562 / 3600.0;
pub const SIMCOE_LON: f64 = -(80.0 + 15.0 / 60.0 + 56.1024 / 3600.0);

/// GGA fix quality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FixQuality {
    None = 0,
    Single = 1,
    RtkFixed = 4,
    RtkFloat = 5,
}

impl FixQuality {
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// WGS84 ↔ local `map` through UTM.
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    pub zone: u8,
    pub zone_letter: char,
    pub easting0: f64,
    pub northing0: f64,
}

/// Why a sentence could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GnssError {
    #[error("not a valid NMEA sentence: {0}")]
    Parse(String),
    #[error("not a GGA sentence")]
    NotGga,
    #[error("GGA without a position fix")]
    NoFix,
    #[error("position outside the UTM domain: {0}")]
    Projection(String),
}

impl LocalFrame {
    pub fn new(lat: f64, lon: f64) -> Self {
        let zone = utm::lat_lon_to_zone_number(lat, lon);
        let zone_letter = utm::lat_to_zone_letter(lat).unwrap_or('T');
        let (northing0, easting0, _) = utm::to_utm_wgs84(lat, lon, zone);
        Self { zone, zone_letter, easting0, northing0 }
    }

    pub fn simcoe() -> Self {
        Self::new(SIMCOE_LAT, SIMCOE_LON)
    }

    /// (lat, lon) → map (x east, y north).
    pub fn to_map(&self, lat: f64, lon: f64) -> (f64, f64) {
        let (n, e, _) = utm::to_utm_wgs84(lat, lon, self.zone);
        (e - self.easting0, n - self.northing0)
    }

    /// map → (lat, lon). The `utm` crate's inverse is good to a few
    /// millimetres; two Newton steps on the forward projection make the
    /// round trip exact to well below a millimetre.
    pub fn to_wgs84(&self, x: f64, y: f64) -> Result<(f64, f64), GnssError> {
        let (mut lat, mut lon) = utm::wsg84_utm_to_lat_lon(self.easting0 + x, self.northing0 + y, self.zone, self.zone_letter)
            .map_err(|e| GnssError::Projection(format!("{e:?}")))?;
        let h = 1e-7;
        for _ in 0..2 {
            let (x0, y0) = self.to_map(lat, lon);
            let (xa, ya) = self.to_map(lat + h, lon);
            let (xo, yo) = self.to_map(lat, lon + h);
            let (a, b, c, d) = ((xa - x0) / h, (xo - x0) / h, (ya - y0) / h, (yo - y0) / h);
            let det = a * d - b * c;
            let (rx, ry) = (x - x0, y - y0);
            lat += (d * rx - b * ry) / det;
            lon += (-c * rx + a * ry) / det;
        }
        Ok((lat, lon))
    }
}

/// A decoded GGA fix in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssFix {
    pub x: f64,
    pub y: f64,
    pub quality: u8,
    pub satellites: u32,
    pub hdop: f64,
    /// The receiver's own horizontal 1-σ [m], when it reports one.
    pub sigma: Option<f64>,
}

/// A position measurement as the receiver reports it, before projection.
#[derive(Debug, Clone, PartialEq)]
pub enum GnssObservation {
    /// An NMEA GGA sentence: the simulated receiver's, or one read straight
    /// from a receiver (`--gnss nmea+tcp://…`).
    Gga(String),
    /// A decoded geodetic fix (`sensor_msgs/NavSatFix`) with its GGA-style
    /// quality and, when the covariance type is known, its horizontal σ [m].
    Geodetic { lat: f64, lon: f64, quality: u8, sigma: Option<f64> },
}

impl GnssObservation {
    /// Projects the observation into `map`.
    pub fn to_map(&self, frame: &LocalFrame) -> Result<GnssFix, GnssError> {
        match self {
            Self::Gga(s) => parse_gga(s, frame),
            Self::Geodetic { quality: 0, .. } => Err(GnssError::NoFix),
            Self::Geodetic { lat, lon, .. } if !(lat.is_finite() && lon.is_finite() && lat.abs() <= 84.0 && lon.abs() <= 180.0) => {
                Err(GnssError::Projection(format!("latitude {lat}, longitude {lon}")))
            }
            Self::Geodetic { lat, lon, quality, sigma } => {
                let (x, y) = frame.to_map(*lat, *lon);
                Ok(GnssFix { x, y, quality: *quality, satellites: 0, hdop: f64::NAN, sigma: *sigma })
            }
        }
    }
}

/// A GNSS observation with its time of validity [s on the loop's clock].
#[derive(Debug, Clone, PartialEq)]
pub struct GnssReading {
    pub t: f64,
    pub observation: GnssObservation,
}

/// Parses a GGA sentence with the `nmea` crate and projects it to `map`.
pub fn parse_gga(sentence: &str, frame: &LocalFrame) -> Result<GnssFix, GnssError> {
    let parsed = nmea::parse_str(sentence.trim()).map_err(|e| GnssError::Parse(format!("{e:?}")))?;
    let nmea::ParseResult::GGA(g) = parsed else {
        return Err(GnssError::NotGga);
    };
    let quality = match g.fix_type {
        Some(nmea::sentences::FixType::Rtk) => 4,
        Some(nmea::sentences::FixType::FloatRtk) => 5,
        Some(nmea::sentences::FixType::DGps) => 2,
        Some(nmea::sentences::FixType::Gps) => 1,
        _ => 0,
    };
    let (Some(lat), Some(lon)) = (g.latitude, g.longitude) else {
        return Err(GnssError::NoFix);
    };
    if quality == 0 {
        return Err(GnssError::NoFix);
    }
    let (x, y) = frame.to_map(lat, lon);
    Ok(GnssFix { x, y, quality, satellites: g.fix_satellites.unwrap_or(0), hdop: g.hdop.map(f64::from).unwrap_or(f64::NAN), sigma: None })
}

/// NMEA 0183 checksum: XOR of the bytes between `$` and `*`.
pub fn nmea_checksum(body: &str) -> u8 {
    body.bytes().fold(0, |a, b| a ^ b)
}

fn ddmm(value: f64, deg_width: usize) -> (String, bool) {
    let neg = value < 0.0;
    let v = value.abs();
    let deg = v.floor();
    let min = (v - deg) * 60.0;
    (format!("{:0w$}{:011.8}", deg as u32, min, w = deg_width), neg)
}

/// Formats a GGA sentence (with checksum) for a time of day and position.
pub fn format_gga(seconds_of_day: f64, latlon: Option<(f64, f64)>, quality: FixQuality, satellites: u32, hdop: f64, age: f64) -> String {
    let s = seconds_of_day.rem_euclid(86400.0);
    let (h, m) = ((s / 3600.0) as u32, ((s % 3600.0) / 60.0) as u32);
    let sec = s % 60.0;
    let time = format!("{h:02}{m:02}{sec:05.2}");
    let body = match latlon {
        Some((lat, lon)) if quality != FixQuality::None => {
            let (la, south) = ddmm(lat, 2);
            let (lo, west) = ddmm(lon, 3);
            let age = if matches!(quality, FixQuality::RtkFixed | FixQuality::RtkFloat) { format!("{age:.1}") } else { String::new() };
            format!(
                "GNGGA,{time},{la},{},{lo},{},{},{satellites:02},{hdop:.1},{:.3},M,-34.0,M,{age},0000",
                if south { 'S' } else { 'N' },
                if west { 'W' } else { 'E' },
                quality.code(),
                215.0
            )
        }
        _ => format!("GNGGA,{time},,,,,0,{satellites:02},,,M,,M,,"),
    };
    format!("${body}*{:02X}", nmea_checksum(&body))
}

/// The simulated receiver.
#[derive(Debug, Clone)]
pub struct GnssReceiver {
    pub frame: LocalFrame,
    pub quality: FixQuality,
    float_offset: (f64, f64),
    /// Start time of day [s] for the GGA time field.
    pub time_of_day0: f64,
    /// RTK-fixed noise σ per axis [m].
    pub fixed_sigma: f64,
    /// Mean time in RTK fixed before a drop to float [s].
    pub fixed_mean_s: f64,
    /// Scheduled outages, if any.
    pub outages: Option<Outages>,
}

/// Periodic outages: no fix during [(k + ½)·every, (k + ½)·every + length).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outages {
    /// Each outage's length [s].
    pub length_s: f64,
    /// Their period [s].
    pub every_s: f64,
}

impl Outages {
    /// Whether time `t` [s] falls in an outage.
    pub fn covers(&self, t: f64) -> bool {
        let phase = (t - 0.5 * self.every_s).rem_euclid(self.every_s);
        t >= 0.5 * self.every_s && phase < self.length_s
    }
}

impl GnssReceiver {
    pub fn new(frame: LocalFrame) -> Self {
        // 15:00 UTC, mid-morning at Simcoe in March.
        Self {
            frame,
            quality: FixQuality::RtkFixed,
            float_offset: (0.0, 0.0),
            time_of_day0: 15.0 * 3600.0,
            fixed_sigma: 0.01,
            fixed_mean_s: 300.0,
            outages: None,
        }
    }

    fn transition(&mut self, rng: &mut impl Rng) {
        let u: f64 = rng.random();
        self.quality = match self.quality {
            FixQuality::RtkFixed if u < 0.2 / self.fixed_mean_s => FixQuality::RtkFloat,
            FixQuality::RtkFloat if u < 0.2 / 60.0 => FixQuality::RtkFixed,
            FixQuality::RtkFloat if u < 0.2 / 60.0 + 0.2 / 600.0 => FixQuality::None,
            FixQuality::None if u < 0.2 / 20.0 => FixQuality::RtkFloat,
            q => q,
        };
    }

    /// One 5 Hz epoch at time t for the true antenna position (map frame).
    pub fn epoch(&mut self, t: f64, x: f64, y: f64, rng: &mut impl Rng) -> String {
        self.transition(rng);
        // In a scheduled outage there is no fix; the first epoch after it
        // is float, as an RTK receiver re-acquires.
        match self.outages {
            Some(o) if o.covers(t) => self.quality = FixQuality::None,
            Some(o) if self.quality == FixQuality::None && o.covers(t - 0.2) => self.quality = FixQuality::RtkFloat,
            _ => {}
        }
        let n = Normal::new(0.0, 1.0).unwrap();
        let phi = (-0.2f64 / 30.0).exp();
        let k = 0.2 * (1.0 - phi * phi).sqrt();
        self.float_offset = (phi * self.float_offset.0 + k * n.sample(rng), phi * self.float_offset.1 + k * n.sample(rng));
        let (ex, ey, sats, hdop) = match self.quality {
            FixQuality::RtkFixed => (self.fixed_sigma * n.sample(rng), self.fixed_sigma * n.sample(rng), 16, 0.7),
            FixQuality::RtkFloat => (self.float_offset.0 + 0.05 * n.sample(rng), self.float_offset.1 + 0.05 * n.sample(rng), 11, 1.1),
            _ => (0.0, 0.0, 4, 9.9),
        };
        let latlon = self.frame.to_wgs84(x + ex, y + ey).ok();
        format_gga(self.time_of_day0 + t, latlon, self.quality, sats, hdop, 1.0)
    }
}

#[cfg(test)]
mod outage_tests {
    use super::*;
    use rand::SeedableRng;

    /// An outage of 20 s every 120 s: no fix in it, float right after, and
    /// the chain's own states elsewhere.
    #[test]
    fn outages_have_no_fix_and_end_in_float() {
        let mut g = GnssReceiver::new(LocalFrame::simcoe());
        g.outages = Some(Outages { length_s: 20.0, every_s: 120.0 });
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut none_in_outage = 0;
        for k in 0..3000 {
            let t = k as f64 * 0.2;
            let gga = g.epoch(t, 1.0, 2.0, &mut rng);
            let in_outage = (60.0..80.0).contains(&t) || (180.0..200.0).contains(&t);
            if in_outage {
                assert_eq!(g.quality, FixQuality::None, "t {t}: {gga}");
                none_in_outage += 1;
            }
            if (t - 80.0).abs() < 1e-9 || (t - 200.0).abs() < 1e-9 {
                assert_eq!(g.quality, FixQuality::RtkFloat, "t {t}: back in float");
            }
        }
        assert_eq!(none_in_outage, 200);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn receiver_documentation_vectors_parse() {
        let frame = LocalFrame::new(51.1, -114.0);
        // NovAtel OEM7 log reference, GPGGA example (DGPS).
        let f = parse_gga("$GPGGA,134658.00,5106.9792,N,11402.3003,W,2,09,1.0,1048.47,M,-16.27,M,08,AAAA*60", &frame).unwrap();
        assert_eq!((f.quality, f.satellites), (2, 9));
        let (x, y) = frame.to_map(51.0 + 6.9792 / 60.0, -(114.0 + 2.3003 / 60.0));
        assert!((f.x - x).abs() < 1e-6 && (f.y - y).abs() < 1e-6);
        // u-blox protocol specification, GPGGA example.
        let fb = LocalFrame::new(47.28, 8.56);
        let f = parse_gga("$GPGGA,092725.00,4717.11399,N,00833.91590,E,1,08,1.01,499.6,M,48.0,M,,*5B", &fb).unwrap();
        assert_eq!((f.quality, f.satellites), (1, 8));
        assert!(f.x.abs() < 2000.0 && f.y.abs() < 2000.0);
        // Trimble GGA reference example.
        let ft = LocalFrame::new(37.39, -122.04);
        let f = parse_gga("$GPGGA,172814.0,3723.46587704,N,12202.26957864,W,2,6,1.2,18.893,M,-25.669,M,2.0,0031*4F", &ft).unwrap();
        assert_eq!(f.satellites, 6);
        // A corrupted checksum and a fix-less sentence are refused with a reason.
        assert!(matches!(parse_gga("$GPGGA,092725.00,4717.11399,N,00833.91590,E,1,08,1.01,499.6,M,48.0,M,,*5C", &fb), Err(GnssError::Parse(_))));
        assert_eq!(parse_gga("$GPGGA,,,,,,0,,,,,,,,*66", &fb), Err(GnssError::NoFix));
    }

    #[test]
    fn simulated_sentences_round_trip_to_the_map_frame() {
        let frame = LocalFrame::simcoe();
        let (lat, lon) = frame.to_wgs84(12.345, -6.789).unwrap();
        let s = format_gga(54000.0, Some((lat, lon)), FixQuality::RtkFixed, 16, 0.7, 1.0);
        assert!(s.starts_with("$GNGGA,150000.00,4251.") && s.contains(",W,4,16,"), "{s}");
        let f = parse_gga(&s, &frame).unwrap();
        assert!((f.x - 12.345).abs() < 1e-3 && (f.y + 6.789).abs() < 1e-3, "{f:?}");
        assert_eq!(f.quality, 4);
        let none = format_gga(54000.0, None, FixQuality::None, 4, 9.9, 0.0);
        assert_eq!(parse_gga(&none, &frame), Err(GnssError::NoFix));
    }
}
