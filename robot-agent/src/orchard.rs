//! Orchard model and the trial path generator.
//!
//! The default orchard is the Simcoe site (Section 2.2): two tree rows
//! 2.7 m apart, 37 m long, trees every 1 m. Rows run along +x of `map`;
//! the robot starts between them at the row start, heading +x.
//!
//! The path traverses the three lanes (between the rows, y = 0, and outside
//! each row, y = ±2.7 m) in the cycle 0 → +2.7 → −2.7 → 0 …, joined by
//! T-shaped headland turns. Moving to the adjacent lane (2.7 m) is a
//! **small T-turn** (arc radius 1.0 m); crossing both rows (5.4 m) is a
//! **large T-turn** (arc radius 1.6 m). The number of passes is chosen so
//! the trial lasts about `target_duration` (1538 s, the paper's), and the
//! last pass ends at the start.
//!
//! **The T-turn, and why it turns through 2π.** The paper does not draw its
//! turns in a form we can read, but its tables bound them. For any
//! controller, ∫|ω| ≤ ∫|ω_r| + ∫|ω − ω_r| ≤ ∫|ω_r| + T·RMSE_ω (Cauchy–Schwarz),
//! so Table 3's IAC ω and Table 2's ω RMSE over T = 1538 s give
//! ∫|ω_r| ≥ 189.68 − 1538 · 0.0263 = 149 rad (CLF; 127–145 for the others),
//! and in the same way ∫|v_r| ≈ 1146–1234 m. A path of ~1188 m between two
//! 37 m rows has ~21 turns, so each turn must change the heading by about
//! 2π in absolute terms, not the π of a U-turn. Our T-turn is driven
//! forwards (the CLF and SMC laws assume v_r > 0): a quarter turn out of
//! the lane onto the headland *away* from the next lane, `bar_out` metres
//! along that bar, a U-turn, back along the bar past the lane to the next
//! one, and a quarter turn in. Net heading change π, absolute 2π. The
//! default path is 1182 m with ∫|ω_r| = 132 rad; the rest of the paper's
//! 176–221 rad is control activity, which our plant and sensors provoke in
//! about the paper's amount (docs/validation.md).
//!
//! Curvature ramps linearly over `curvature_ramp` (0.6 m) between the
//! primitives (clothoid transitions), so the reference yaw rate is
//! continuous; see `trace`.

use crate::reference::{ReferenceSample, Trajectory};
use serde::{Deserialize, Serialize};

/// Path segment label.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Segment {
    Straight,
    SmallTTurn,
    LargeTTurn,
}

/// A tree row: a line of trees at constant y.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TreeRow {
    pub y: f64,
    pub x_start: f64,
    pub x_end: f64,
    pub spacing: f64,
}

impl TreeRow {
    pub fn trees(&self) -> Vec<(f64, f64)> {
        let n = ((self.x_end - self.x_start) / self.spacing).floor() as usize;
        (0..=n).map(|i| (self.x_start + i as f64 * self.spacing, self.y)).collect()
    }
}

/// A WGS84 position [degrees].
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeoPoint {
    pub lat: f64,
    pub lon: f64,
}

impl GeoPoint {
    /// The Simcoe research station, the paper's site.
    pub const SIMCOE: GeoPoint = GeoPoint { lat: crate::sensors::gnss::SIMCOE_LAT, lon: crate::sensors::gnss::SIMCOE_LON };
}

/// An orchard block, in its own map frame (REP-105 `map`: x east, y north,
/// metres from `origin` on the UTM grid).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Orchard {
    pub name: String,
    pub rows: Vec<TreeRow>,
    /// The map frame's geodetic origin. Absent in orchards given in map
    /// metres without one, and in orchards stored before origins existed:
    /// those keep the frame they were given in, the Simcoe station's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<GeoPoint>,
}

impl Orchard {
    /// Simcoe: two rows 2.7 m apart, 37 m long, trees at 1 m (demo data).
    pub fn simcoe() -> Self {
        let row = |y| TreeRow { y, x_start: 0.0, x_end: 37.0, spacing: 1.0 };
        Self { name: "Simcoe research station".into(), rows: vec![row(1.35), row(-1.35)], origin: Some(GeoPoint::SIMCOE) }
    }

    /// The geodetic origin of the map frame (see [`Orchard::origin`]).
    pub fn origin(&self) -> GeoPoint {
        self.origin.unwrap_or(GeoPoint::SIMCOE)
    }

    /// The orchard's local frame: the UTM grid shifted to its origin.
    pub fn frame(&self) -> crate::sensors::gnss::LocalFrame {
        let o = self.origin();
        crate::sensors::gnss::LocalFrame::new(o.lat, o.lon)
    }

    pub fn trees(&self) -> Vec<(f64, f64)> {
        self.rows.iter().flat_map(TreeRow::trees).collect()
    }

    /// Lane centre lines: between neighbouring rows and one row spacing
    /// outside the first and last rows, sorted by y.
    pub fn lanes(&self) -> Vec<f64> {
        let mut ys: Vec<f64> = self.rows.iter().map(|r| r.y).collect();
        ys.sort_by(f64::total_cmp);
        let spacing = if ys.len() > 1 { ys[1] - ys[0] } else { 2.7 };
        let mut lanes = vec![ys[0] - 0.5 * spacing];
        lanes.extend(ys.windows(2).map(|w| 0.5 * (w[0] + w[1])));
        lanes.push(ys[ys.len() - 1] + 0.5 * spacing);
        lanes
    }

    /// (x_min, x_max, y_min, y_max) of the trees.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let t = self.trees();
        let f =
            |g: fn(&(f64, f64)) -> f64, max: bool| t.iter().map(g).fold(if max { f64::MIN } else { f64::MAX }, |a, b| if max { a.max(b) } else { a.min(b) });
        (f(|p| p.0, false), f(|p| p.0, true), f(|p| p.1, false), f(|p| p.1, true))
    }
}

/// Path generator settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathSpec {
    /// Cruise speed on straights [m/s]; rescaled within `max_speed` to hit the duration.
    pub straight_speed: f64,
    /// Speed in turns [m/s].
    pub turn_speed: f64,
    /// Longitudinal acceleration limit [m/s²].
    pub accel: f64,
    /// Distance driven past the row ends before turning [m].
    pub headland: f64,
    /// Straight along the bar of a T-turn between its quarter turn out and
    /// its U-turn, where the turning direction reverses [m]. Default 0.5.
    pub bar_out: f64,
    /// Length over which the curvature ramps between primitives [m]
    /// (clothoid transitions); 0 gives curvature steps. Default 0.6.
    pub curvature_ramp: f64,
    pub small_turn_radius: f64,
    pub large_turn_radius: f64,
    /// Target trial length [s]; 1538 s in the paper.
    pub target_duration: f64,
    /// Sample period of the generated reference [s].
    pub dt: f64,
    pub max_speed: f64,
    pub max_yaw_rate: f64,
}

/// A path setting outside the range the generator handles.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}` must be between {lo} and {hi}, got {value}")]
pub struct SpecError {
    pub field: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub value: f64,
}

impl PathSpec {
    /// Every setting within the range the generator handles; the error
    /// names the field (`turn_speed must be between 0.05 and 1, got 3`).
    pub fn validate(&self) -> Result<(), SpecError> {
        for (n, v, lo, hi) in [
            ("straight_speed", self.straight_speed, 0.05, 1.0),
            ("turn_speed", self.turn_speed, 0.05, 1.0),
            ("accel", self.accel, 0.05, 3.0),
            ("target_duration", self.target_duration, 10.0, 20000.0),
            ("small_turn_radius", self.small_turn_radius, 0.2, 20.0),
            ("large_turn_radius", self.large_turn_radius, 0.2, 20.0),
            ("headland", self.headland, 0.0, 20.0),
            ("bar_out", self.bar_out, 0.0, 20.0),
            ("curvature_ramp", self.curvature_ramp, 0.0, 5.0),
            ("max_speed", self.max_speed, 0.05, 1.0),
            ("max_yaw_rate", self.max_yaw_rate, 0.05, 1.0),
            ("dt", self.dt, 0.04, 0.04),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(SpecError { field: n, lo, hi, value: v });
            }
        }
        Ok(())
    }
}

impl Default for PathSpec {
    fn default() -> Self {
        Self {
            straight_speed: 0.8,
            turn_speed: 0.5,
            accel: 0.3,
            headland: 1.5,
            bar_out: 0.5,
            curvature_ramp: 0.6,
            small_turn_radius: 1.0,
            large_turn_radius: 1.6,
            target_duration: 1538.0,
            dt: 0.04,
            max_speed: 1.0,
            max_yaw_rate: 1.0,
        }
    }
}

/// A time-parameterised path with segment labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub samples: Vec<ReferenceSample>,
    pub segments: Vec<Segment>,
}

#[derive(Clone, Copy)]
enum Prim {
    Line(f64),
    Arc(f64, f64), // radius, signed angle (left positive)
}

struct Geometry {
    pts: Vec<(f64, f64, f64, f64, Segment)>, // x, y, θ, κ, label — every `ds` metres
}

/// Integrates the primitives every `ds` metres. With `ramp` > 0 the
/// curvature is first averaged over a window of `ramp` metres, which turns
/// every curvature step into a linear ramp (a clothoid, as continuous-
/// curvature planners use): the reference yaw rate then never jumps, which
/// no robot could follow. Averaging keeps ∫κ ds, so every heading change is
/// kept exactly; positions move by millimetres.
fn trace(prims: &[(Prim, Segment)], ds: f64, ramp: f64) -> Geometry {
    // Steps of length h with heading change dθ = κ h; each primitive is cut
    // into whole steps so that its length and angle are exact.
    let mut steps: Vec<(f64, f64, Segment)> = Vec::new();
    for &(p, label) in prims {
        let (len, kappa) = match p {
            Prim::Line(l) => (l, 0.0),
            Prim::Arc(r, a) => (r * a.abs(), a.signum() / r),
        };
        let n = (len / ds).round().max(1.0) as usize;
        let h = len / n as f64;
        steps.extend(std::iter::repeat_n((h, kappa * h, label), n));
    }
    let half = (0.5 * ramp / ds).round() as usize;
    let dth: Vec<f64> = if half == 0 {
        steps.iter().map(|s| s.1).collect()
    } else {
        // Moving average of dθ over [i − half, i + half], clipped at the ends.
        let mut prefix = vec![0.0; steps.len() + 1];
        for (i, s) in steps.iter().enumerate() {
            prefix[i + 1] = prefix[i] + s.1;
        }
        (0..steps.len())
            .map(|i| {
                let (lo, hi) = (i.saturating_sub(half), (i + half + 1).min(steps.len()));
                (prefix[hi] - prefix[lo]) / (2 * half + 1) as f64
            })
            .collect()
    };
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let mut pts = vec![(x, y, th, 0.0, Segment::Straight)];
    for (&(h, _, label), &d) in steps.iter().zip(&dth) {
        // Exact arc/line step.
        let kappa = if d.abs() < 1e-12 { 0.0 } else { d / h };
        if kappa == 0.0 {
            x += h * th.cos();
            y += h * th.sin();
        } else {
            x += (th + d).sin() / kappa - th.sin() / kappa;
            y += -(th + d).cos() / kappa + th.cos() / kappa;
            th += d;
        }
        pts.push((x, y, th, kappa, label));
    }
    Geometry { pts }
}

impl Path {
    /// The orchard trial path.
    pub fn orchard(orchard: &Orchard, spec: &PathSpec) -> Path {
        let lanes = orchard.lanes();
        let (x0, x1, _, _) = orchard.extent();
        let mid = lanes[lanes.len() / 2];
        let cycle = [mid, lanes[lanes.len() - 1], lanes[0]];
        let build = |passes: usize, speed: f64| {
            let mut prims = Vec::new();
            let mut heading_pos = true;
            // x where the current pass starts: the row start, then where the last turn ended.
            let mut start = x0;
            for i in 0..passes {
                let lane = cycle[i % 3];
                let last = i + 1 == passes;
                let end = if last {
                    x0
                } else if heading_pos {
                    x1 + spec.headland
                } else {
                    x0 - spec.headland
                };
                prims.push((Prim::Line((end - start).abs()), Segment::Straight));
                if last {
                    break;
                }
                let next = cycle[(i + 1) % 3];
                let shift = next - lane;
                let large = shift.abs() > 1.5 * (lanes[1] - lanes[0]).abs().max(0.1);
                let r = if large { spec.large_turn_radius } else { spec.small_turn_radius };
                let label = if large { Segment::LargeTTurn } else { Segment::SmallTTurn };
                // `a`: a quarter turn towards `next`, relative to the heading.
                let left = (shift > 0.0) == heading_pos;
                let a = if left { std::f64::consts::FRAC_PI_2 } else { -std::f64::consts::FRAC_PI_2 };
                // The T: out along the bar away from `next`, a U-turn, back along the bar
                // past the lane to `next`, and in. Net π, 2π of absolute heading change.
                prims.push((Prim::Arc(r, -a), label));
                prims.push((Prim::Line(spec.bar_out), label));
                prims.push((Prim::Arc(r, 2.0 * a), label));
                prims.push((Prim::Line(shift.abs() + spec.bar_out), label));
                prims.push((Prim::Arc(r, a), label));
                // The U-turn moves the track 2r further out of the orchard.
                start = if heading_pos { end + 2.0 * r } else { end - 2.0 * r };
                heading_pos = !heading_pos;
            }
            let g = trace(&prims, 0.01, spec.curvature_ramp);
            Self::time_parameterise(&g, (x0, mid), spec, speed)
        };
        // Passes ≡ 4 (mod 6) end on the middle lane heading back to the start.
        let nominal = |p: usize| build(p, spec.straight_speed);
        let mut best = nominal(4);
        for p in (10..200).step_by(6) {
            let cand = nominal(p);
            let d = |c: &Path| (c.duration() - spec.target_duration).abs();
            if d(&cand) < d(&best) {
                best = cand;
            } else {
                break;
            }
        }
        // Rescale the cruise speed so the duration matches the target.
        let passes = Self::count_passes(&best);
        let mut speed = spec.straight_speed;
        for _ in 0..6 {
            let c = build(passes, speed);
            let ratio = c.duration() / spec.target_duration;
            best = c;
            if (ratio - 1.0).abs() < 0.002 {
                break;
            }
            speed = (speed * ratio.powf(1.2)).clamp(0.2, spec.max_speed);
        }
        best
    }

    fn count_passes(p: &Path) -> usize {
        1 + p.segments.windows(2).filter(|w| w[0] != Segment::Straight && w[1] == Segment::Straight).count()
    }

    fn time_parameterise(g: &Geometry, origin: (f64, f64), spec: &PathSpec, cruise: f64) -> Path {
        let (x0, y0) = origin;
        let ds = 0.01;
        let n = g.pts.len();
        // Speed limits per point, then forward/backward acceleration passes.
        let mut v: Vec<f64> = g
            .pts
            .iter()
            .map(|p| {
                let lim = if p.3 == 0.0 { cruise } else { spec.turn_speed.min(spec.max_yaw_rate / p.3.abs()) };
                lim.min(spec.max_speed)
            })
            .collect();
        v[0] = 0.0;
        v[n - 1] = 0.0;
        for i in 1..n {
            v[i] = v[i].min((v[i - 1] * v[i - 1] + 2.0 * spec.accel * ds).sqrt());
        }
        for i in (0..n - 1).rev() {
            v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * spec.accel * ds).sqrt());
        }
        // Time stamps.
        let mut t = vec![0.0; n];
        for i in 1..n {
            let vm = 0.5 * (v[i] + v[i - 1]);
            t[i] = t[i - 1] + if vm > 1e-6 { ds / vm } else { (2.0 * ds / spec.accel).sqrt() };
        }
        // Resample at dt.
        let total = t[n - 1];
        let m = (total / spec.dt).ceil() as usize;
        let mut samples = Vec::with_capacity(m + 1);
        let mut segments = Vec::with_capacity(m + 1);
        let mut j = 0;
        for k in 0..=m {
            let tk = (k as f64 * spec.dt).min(total);
            while j + 1 < n - 1 && t[j + 1] < tk {
                j += 1;
            }
            let a = if t[j + 1] > t[j] { ((tk - t[j]) / (t[j + 1] - t[j])).clamp(0.0, 1.0) } else { 0.0 };
            let (p0, p1) = (g.pts[j], g.pts[j + 1]);
            let vk = v[j] + a * (v[j + 1] - v[j]);
            let kappa = p1.3;
            samples.push(ReferenceSample {
                t: tk,
                x: x0 + p0.0 + a * (p1.0 - p0.0),
                y: y0 + p0.1 + a * (p1.1 - p0.1),
                theta: p0.2 + a * (p1.2 - p0.2),
                v: vk,
                omega: kappa * vk,
            });
            segments.push(p1.4);
        }
        Path { samples, segments }
    }

    pub fn duration(&self) -> f64 {
        self.samples.last().map(|s| s.t).unwrap_or(0.0)
    }

    /// Path length [m].
    pub fn length(&self) -> f64 {
        self.samples.windows(2).map(|w| w[0].pose().distance_to(&w[1].pose())).sum()
    }

    /// Segment label at time t.
    pub fn segment_at(&self, t: f64) -> Segment {
        let i = self.index_at(t);
        self.segments[i]
    }

    fn index_at(&self, t: f64) -> usize {
        let dt = if self.samples.len() > 1 { self.samples[1].t - self.samples[0].t } else { 1.0 };
        ((t / dt).floor().max(0.0) as usize).min(self.samples.len() - 1)
    }
}

impl Trajectory for Path {
    /// Linear interpolation; before the start and after the end the robot
    /// should stand still at the first/last pose.
    fn sample(&self, t: f64) -> ReferenceSample {
        let last = *self.samples.last().expect("a path has samples");
        if t >= last.t {
            return ReferenceSample { t, v: 0.0, omega: 0.0, ..last };
        }
        if t <= 0.0 {
            return ReferenceSample { t, ..self.samples[0] };
        }
        let i = self.index_at(t);
        let (a, b) = (self.samples[i], self.samples[(i + 1).min(self.samples.len() - 1)]);
        let f = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 0.0 };
        ReferenceSample {
            t,
            x: a.x + f * (b.x - a.x),
            y: a.y + f * (b.y - a.y),
            theta: a.theta + f * (b.theta - a.theta),
            v: a.v + f * (b.v - a.v),
            omega: a.omega + f * (b.omega - a.omega),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_path_is_on_the_papers_scale_and_within_limits() {
        let o = Orchard::simcoe();
        assert_eq!(o.lanes(), vec![-2.7, 0.0, 2.7]);
        let p = Path::orchard(&o, &PathSpec::default());
        assert!((p.duration() - 1538.0).abs() < 10.0, "duration {}", p.duration());
        let (first, last) = (p.samples[0], *p.samples.last().unwrap());
        assert!(first.pose().distance_to(&last.pose()) < 0.05, "returns to the start: {first:?} → {last:?}");
        assert!(p.samples.iter().all(|s| s.v.abs() <= 1.0 + 1e-9 && s.omega.abs() <= 1.0 + 1e-9));
        assert!(p.segments.contains(&Segment::SmallTTurn) && p.segments.contains(&Segment::LargeTTurn));
        // Continuity: no position or heading jumps between samples.
        for w in p.samples.windows(2) {
            assert!(w[0].pose().distance_to(&w[1].pose()) < 0.05 && (w[1].theta - w[0].theta).abs() < 0.05);
        }
        // Never through a tree row: lanes are 1.35 m from the rows.
        let trees = o.trees();
        let min_clear =
            p.samples.iter().step_by(5).map(|s| trees.iter().map(|t| (t.0 - s.x).hypot(t.1 - s.y)).fold(f64::MAX, f64::min)).fold(f64::MAX, f64::min);
        assert!(min_clear > 1.0, "path passes {min_clear} m from a tree");
        let iac_w: f64 = p.samples.windows(2).map(|w| w[0].omega.abs() * (w[1].t - w[0].t)).sum();
        let iac_v: f64 = p.samples.windows(2).map(|w| w[0].v.abs() * (w[1].t - w[0].t)).sum();
        let vmax = p.samples.iter().map(|s| s.v).fold(0.0, f64::max);
        eprintln!("path: {:.0} s, {:.0} m, {} passes, IAC v {iac_v:.0} ω {iac_w:.0}, cruise {vmax:.2}", p.duration(), p.length(), Path::count_passes(&p));
        // The paper's scale (module doc): ~1188 m, and 2π of heading per T-turn.
        assert!((1100.0..1260.0).contains(&p.length()), "length {}", p.length());
        let turns = Path::count_passes(&p) - 1;
        assert!((iac_w - turns as f64 * std::f64::consts::TAU).abs() < 0.5, "{turns} turns, ∫|ω_r| {iac_w}");
        assert!(vmax < 0.9, "cruise {vmax} leaves the controllers no headroom under |v| ≤ 1");
        // Clothoid transitions: the yaw rate never jumps (a step of 0.5 rad/s
        // between two 40 ms samples would be 12.5 rad/s²).
        let jump = p.samples.windows(2).map(|w| (w[1].omega - w[0].omega).abs()).fold(0.0, f64::max);
        assert!(jump < 0.05, "yaw rate jumps by {jump} rad/s in one sample");
        // Every sample forwards: the CLF and SMC laws assume v_r ≥ 0.
        assert!(p.samples.iter().all(|s| s.v >= 0.0));
    }
}
