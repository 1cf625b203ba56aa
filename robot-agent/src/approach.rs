//! The approach: a collision-free drive from where the robot stands to a
//! path's first pose, for `POST /api/v1/robots/{id}/go-to-start`.
//!
//! Planned on Reeds–Shepp curves ([`crate::reeds_shepp`]), forward and
//! reverse, on the turning radius of the approach's limits (v_max/ω_max).
//! Every candidate curve, shortest first, is checked against the orchard:
//! each row is a hedge of trunks (a point every [`ROW_STEP_M`] along it,
//! trunk radius [`ApproachSettings::trunk_radius_m`]), and the robot's
//! footprint (0.97 × 0.79 m, docs/plant.md) inflated by the margin must
//! clear every trunk at every pose, sampled every [`CHECK_STEP_M`]. When
//! no direct curve is clear, routes through a few poses in the headlands
//! (each lane's end, facing along the rows or across them) are tried;
//! when none is clear either, the refusal says why, so the operator can
//! teleoperate. Every approach ends with a straight run-in of
//! [`RUN_IN_M`] along the start's heading where the trees allow it.
//!
//! The plan becomes a time-parameterised [`Path`] at the approach speed
//! (trapezoidal speed profile per stretch, a stop at every cusp), which
//! the agent tracks with the NMPC at the approach's limits, under the
//! same safety layer as any trial. Pure: no clock, no I/O.

use crate::geometry::Pose;
use crate::orchard::{Orchard, Path, Segment as Label};
use crate::reeds_shepp::{self, RsPath, Steer};
use crate::reference::ReferenceSample;

/// Spacing of the points that stand for a row's trunks [m].
pub const ROW_STEP_M: f64 = 0.1;
/// Spacing of the poses checked along a curve [m].
pub const CHECK_STEP_M: f64 = 0.05;
/// The NMPC's weight on the lateral error during an approach.
pub const APPROACH_Q_Y: f64 = 30.0;

/// The straight run-in every approach ends with, along the start's heading
/// [m]: a unicycle cannot correct a sideways error standing still, and the
/// tight turns before leave one (0.3 m on soft ground); 1.5 m of straight
/// driving takes it out.
pub const RUN_IN_M: f64 = 1.5;

/// How an approach is planned and driven.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachSettings {
    /// Top speed [m/s]. Default 0.5.
    pub v_max: f64,
    /// Top yaw rate [rad/s]. Default 0.8.
    pub w_max: f64,
    /// The tightest turning radius of the curves [m]. Default 0.25: a
    /// skid-steer turns that tight at ω_max·r = 0.2 m/s, and in a 2.7 m lane
    /// the footprint plus the margin then still clears both rows while it
    /// turns. Curves on 4 r and 2 r are tried first (tracked more closely).
    pub radius_m: f64,
    /// Acceleration of the speed profile [m/s²]. Default 0.3.
    pub accel: f64,
    /// Clearance kept from every trunk beyond the footprint [m]. Default 0.3.
    pub margin_m: f64,
    /// Trunk radius [m]. Default 0.1.
    pub trunk_radius_m: f64,
    /// The robot's footprint, length × width [m]. Default 0.97 × 0.79.
    pub length_m: f64,
    pub width_m: f64,
}

impl Default for ApproachSettings {
    fn default() -> Self {
        Self { v_max: 0.5, w_max: 0.8, radius_m: 0.25, accel: 0.3, margin_m: 0.3, trunk_radius_m: 0.1, length_m: 0.97, width_m: 0.79 }
    }
}

impl ApproachSettings {
    /// The turning radius of the approach [m].
    pub fn radius(&self) -> f64 {
        self.radius_m
    }

    /// The NMPC that tracks the approach: Table 1's, at the approach's
    /// limits, with the weight on the lateral error `q_y` raised from 1 to
    /// [`APPROACH_Q_Y`] (at 0.2–0.5 m/s Table 1's weights leave up to
    /// 0.6 m of it at the start, which the robot cannot then remove).
    pub fn controller(&self) -> crate::control::ControllerParams {
        let o = serde_json::json!({"limits": {"v_max": self.v_max, "w_max": self.w_max}, "weights": {"q": [1.0, APPROACH_Q_Y, 1.3]}});
        let o = crate::control::ParamOverrides(o.as_object().cloned().unwrap_or_default());
        crate::control::ControllerParams::resolve(crate::control::ControllerKind::Nmpc, Some(&o)).expect("the approach's NMPC parameters are valid")
    }

    /// The speed on a stretch with arcs of `radius`, so that |ω| stays within w_max [m/s].
    pub fn arc_speed(&self, radius: f64) -> f64 {
        self.v_max.min(self.w_max * radius)
    }
}

/// Why no approach was planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApproachError {
    #[error("the robot stands within {margin} m of the tree row at y = {row_y:.2} m; teleoperate it clear first")]
    StartBlocked { row_y: f64, margin: f64 },
    #[error("the path's start is within {margin} m of the tree row at y = {row_y:.2} m; no approach can reach it")]
    GoalBlocked { row_y: f64, margin: f64 },
    #[error(
        "every Reeds–Shepp curve to the path's start ({direct} tried) crosses the trees within {margin} m, the first at ({x:.1}, {y:.1}) by the row at y = {row_y:.2} m, and so does every route through the {via} headland poses tried; teleoperate the robot"
    )]
    Blocked { direct: usize, via: usize, margin: f64, x: f64, y: f64, row_y: f64 },
}

/// A trunk: its (x, y) and its row's y.
type Trunk = (f64, f64, f64);

/// The trunks the footprint must clear, bucketed on a 1 m grid.
pub struct Obstacles {
    /// Cell → the trunks in it.
    cells: std::collections::HashMap<(i64, i64), Vec<Trunk>>,
}

const CELL_M: f64 = 1.0;

fn cell(x: f64, y: f64) -> (i64, i64) {
    ((x / CELL_M).floor() as i64, (y / CELL_M).floor() as i64)
}

impl Obstacles {
    pub fn of(orchard: &Orchard) -> Self {
        let mut cells: std::collections::HashMap<(i64, i64), Vec<Trunk>> = Default::default();
        for r in &orchard.rows {
            let (a, b) = (r.x_start.min(r.x_end), r.x_start.max(r.x_end));
            let n = ((b - a) / ROW_STEP_M).ceil() as usize;
            for i in 0..=n {
                let x = if n == 0 { a } else { a + (b - a) * i as f64 / n as f64 };
                cells.entry(cell(x, r.y)).or_default().push((x, r.y, r.y));
            }
        }
        Self { cells }
    }

    /// The row whose trunk the footprint at `p` (inflated by the margin) touches, if any.
    pub fn hit(&self, p: &Pose, s: &ApproachSettings) -> Option<f64> {
        // A trunk touches when its centre is within margin + trunk radius of the footprint rectangle.
        let (hx, hy, clear) = (0.5 * s.length_m, 0.5 * s.width_m, s.margin_m + s.trunk_radius_m);
        let reach = hx.hypot(hy) + clear;
        let (sn, cs) = p.theta.sin_cos();
        let (c0, c1) = (cell(p.x - reach, p.y - reach), cell(p.x + reach, p.y + reach));
        for cx in c0.0..=c1.0 {
            for cy in c0.1..=c1.1 {
                let Some(pts) = self.cells.get(&(cx, cy)) else { continue };
                for &(x, y, row) in pts {
                    let (dx, dy) = (x - p.x, y - p.y);
                    let (bx, by) = (cs * dx + sn * dy, -sn * dx + cs * dy);
                    if (bx.abs() - hx).max(0.0).hypot((by.abs() - hy).max(0.0)) <= clear {
                        return Some(row);
                    }
                }
            }
        }
        None
    }

    /// The first pose of `path` that touches a trunk, with its row.
    pub fn first_hit(&self, path: &RsPath, s: &ApproachSettings) -> Option<(Pose, f64)> {
        let n = (path.length() / CHECK_STEP_M).ceil() as usize;
        (0..=n).find_map(|i| {
            let p = path.pose_at(path.length() * i as f64 / n.max(1) as f64).0;
            self.hit(&p, s).map(|row| (p, row))
        })
    }
}

/// A planned approach: one curve, or two through a headland pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Approach {
    pub legs: Vec<RsPath>,
}

impl Approach {
    /// Total length driven [m].
    pub fn length(&self) -> f64 {
        self.legs.iter().map(RsPath::length).sum()
    }

    /// The approach as a 25 Hz path at the settings' speed: a trapezoidal
    /// profile over each stretch driven in one direction, at rest at every
    /// cusp; v is negative in reverse, ω = v κ.
    pub fn to_path(&self, s: &ApproachSettings, dt: f64) -> Path {
        let mut samples: Vec<ReferenceSample> = Vec::new();
        let mut t0 = 0.0;
        for leg in &self.legs {
            for stretch in stretches(leg) {
                let (a, b, forward, arcs) = stretch;
                let len = b - a;
                let (vmax, acc) = (if arcs { s.arc_speed(leg.radius) } else { s.v_max }, s.accel);
                // Trapezoid (or triangle when short): accelerate, cruise, brake.
                let ta = (vmax / acc).min((len / acc).sqrt());
                let vpk = acc * ta;
                let tc = ((len - vpk * ta) / vpk.max(1e-9)).max(0.0);
                let total = 2.0 * ta + tc;
                let n = (total / dt).ceil().max(1.0) as usize;
                let start_k = usize::from(!samples.is_empty());
                for k in start_k..=n {
                    let t = (k as f64 * dt).min(total);
                    let (d, v) = if t < ta {
                        (0.5 * acc * t * t, acc * t)
                    } else if t < ta + tc {
                        (0.5 * acc * ta * ta + vpk * (t - ta), vpk)
                    } else {
                        let r = (total - t).max(0.0);
                        (len - 0.5 * acc * r * r, acc * r)
                    };
                    let at = a + d.clamp(0.0, len);
                    let (pose, _) = leg.pose_at(at);
                    let sign = if forward { 1.0 } else { -1.0 };
                    let kappa = curvature(leg, at);
                    // The heading is unwrapped against the previous sample.
                    let theta = samples.last().map_or(pose.theta, |p| crate::geometry::unwrap_near(pose.theta, p.theta));
                    samples.push(ReferenceSample { t: t0 + k as f64 * dt, x: pose.x, y: pose.y, theta, v: sign * v, omega: sign * v * kappa });
                }
                t0 += n as f64 * dt;
            }
        }
        if samples.is_empty() {
            let p = self.legs.first().map(|l| l.start).unwrap_or_default();
            samples.push(ReferenceSample { t: 0.0, x: p.x, y: p.y, theta: p.theta, v: 0.0, omega: 0.0 });
        }
        let segments = vec![Label::Straight; samples.len()];
        Path { samples, segments }
    }
}

/// The stretches of `leg` driven in one direction: (from, to, forward,
/// whether it has arcs) in metres along it.
fn stretches(leg: &RsPath) -> Vec<(f64, f64, bool, bool)> {
    let mut out: Vec<(f64, f64, bool, bool)> = Vec::new();
    let mut s = 0.0;
    for g in leg.segments.iter().filter(|g| g.length.abs() > 1e-9) {
        let fwd = g.length > 0.0;
        let arc = g.steer != Steer::Straight;
        let e = s + g.length.abs();
        match out.last_mut() {
            Some(last) if last.2 == fwd => {
                last.1 = e;
                last.3 |= arc;
            }
            _ => out.push((s, e, fwd, arc)),
        }
        s = e;
    }
    out
}

/// Curvature of the travel direction at `s` along `leg` (left positive, per metre driven forward).
fn curvature(leg: &RsPath, s: f64) -> f64 {
    let mut at = 0.0;
    for g in &leg.segments {
        let l = g.length.abs();
        if s <= at + l + 1e-12 && l > 1e-12 {
            return match g.steer {
                Steer::Straight => 0.0,
                // Reverse on a left arc turns the heading right: θ' = (sign v)/r for Left.
                Steer::Left => 1.0 / leg.radius * g.length.signum(),
                Steer::Right => -1.0 / leg.radius * g.length.signum(),
            };
        }
        at += l;
    }
    0.0
}

/// The headland poses tried as a waypoint: each lane's two ends, a metre
/// and a half beyond the rows, facing along the lane either way and across.
fn headland_poses(orchard: &Orchard) -> Vec<Pose> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (x0, x1, _, _) = orchard.extent();
    let mut out = Vec::new();
    for y in orchard.lanes() {
        for x in [x0 - 1.5, x1 + 1.5] {
            for th in [0.0, PI, FRAC_PI_2, -FRAC_PI_2] {
                out.push(Pose::new(x, y, th));
            }
        }
    }
    out
}

/// The curves from `a` to `b`, cheapest first; with `run_in`, also each to
/// a pose [`RUN_IN_M`] short of `b` and then straight on to it.
fn curves(a: Pose, b: Pose, s: &ApproachSettings, run_in: bool) -> Vec<RsPath> {
    let mut out: Vec<(f64, RsPath)> = Vec::new();
    // Wide turns are tracked more closely than tight ones, and forward more
    // closely than in reverse: each curve's cost is its length with reverse
    // counted twice, a metre per cusp, and 1 m (2 r) or 3 m (r) for its radius.
    for (radius, penalty) in [(4.0 * s.radius(), 0.0), (2.0 * s.radius(), 1.0), (s.radius(), 3.0)] {
        let mut add = |c: RsPath, extra: f64| {
            let driven: f64 = c.segments.iter().map(|g| if g.length >= 0.0 { g.length } else { -2.0 * g.length }).sum();
            out.push((driven + c.cusps() as f64 + penalty + extra, c));
        };
        if run_in {
            let (sn, cs) = b.theta.sin_cos();
            let pre = Pose::new(b.x - RUN_IN_M * cs, b.y - RUN_IN_M * sn, b.theta);
            for mut c in reeds_shepp::candidates(a, pre, radius) {
                c.segments.push(reeds_shepp::Segment { steer: Steer::Straight, length: RUN_IN_M });
                add(c, 0.0);
            }
        }
        // Without the run-in only when no curve with it is clear.
        let extra = if run_in { 1e6 } else { 0.0 };
        reeds_shepp::candidates(a, b, radius).into_iter().for_each(|c| add(c, extra));
    }
    out.sort_by(|x, y| x.0.total_cmp(&y.0));
    out.into_iter().map(|(_, c)| c).collect()
}

/// The first collision-free curve from `a` to `b` (see [`curves`]), or the first hit of the first.
fn clear_curve(a: Pose, b: Pose, obs: &Obstacles, s: &ApproachSettings, run_in: bool) -> (Option<RsPath>, usize, Option<(Pose, f64)>) {
    let all = curves(a, b, s, run_in);
    let n = all.len();
    let mut first_hit = None;
    for c in all {
        match obs.first_hit(&c, s) {
            None => return (Some(c), n, first_hit),
            Some(h) => {
                first_hit.get_or_insert(h);
            }
        }
    }
    (None, n, first_hit)
}

/// Plans the approach from `from` to `to` in `orchard`.
pub fn plan(from: Pose, to: Pose, orchard: &Orchard, s: &ApproachSettings) -> Result<Approach, ApproachError> {
    let obs = Obstacles::of(orchard);
    if let Some(row_y) = obs.hit(&from, s) {
        return Err(ApproachError::StartBlocked { row_y, margin: s.margin_m });
    }
    if let Some(row_y) = obs.hit(&to, s) {
        return Err(ApproachError::GoalBlocked { row_y, margin: s.margin_m });
    }
    let (direct, tried, hit) = clear_curve(from, to, &obs, s, true);
    if let Some(c) = direct {
        return Ok(Approach { legs: vec![c] });
    }
    let vias = headland_poses(orchard);
    let mut best: Option<Approach> = None;
    for v in &vias {
        if obs.hit(v, s).is_some() {
            continue;
        }
        let (Some(a), _, _) = clear_curve(from, *v, &obs, s, false) else { continue };
        let (Some(b), _, _) = clear_curve(*v, to, &obs, s, true) else { continue };
        let cand = Approach { legs: vec![a, b] };
        if best.as_ref().is_none_or(|x| cand.length() < x.length()) {
            best = Some(cand);
        }
    }
    best.ok_or_else(|| {
        let (p, row_y) = hit.unwrap_or((from, f64::NAN));
        ApproachError::Blocked { direct: tried, via: vias.len(), margin: s.margin_m, x: p.x, y: p.y, row_y }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn lanes_only() -> Orchard {
        Orchard::simcoe()
    }

    #[test]
    fn a_robot_in_a_row_turned_away_gets_a_clear_approach_that_ends_at_the_start() {
        let o = lanes_only();
        let s = ApproachSettings::default();
        let start = Pose::new(0.0, 0.0, 0.0);
        let from = Pose::new(6.0, 0.0, FRAC_PI_2);
        let a = plan(from, start, &o, &s).expect("an approach");
        let obs = Obstacles::of(&o);
        for leg in &a.legs {
            assert!(obs.first_hit(leg, &s).is_none(), "{leg:?}");
        }
        let p = a.to_path(&s, 0.04);
        let last = p.samples.last().unwrap();
        assert!(Pose::new(last.x, last.y, last.theta).distance_to(&start) < 1e-6);
        assert!(crate::geometry::wrap_angle(last.theta - start.theta).abs() < 1e-6);
        // Within the approach's limits, at rest at both ends.
        for w in p.samples.windows(2) {
            assert!(w[1].v.abs() <= s.v_max + 1e-9 && w[1].omega.abs() <= s.w_max + 1e-6, "{:?}", w[1]);
            assert!(((w[1].v - w[0].v) / 0.04).abs() <= s.accel + 1e-6, "{w:?}");
        }
        assert_eq!((p.samples[0].v, last.v), (0.0, 0.0));
    }

    #[test]
    fn a_robot_walled_in_by_trees_is_refused_with_the_reason() {
        // A pen of trunks: two rows, and two walls of single trees (rows of one tree each).
        let tree = |x: f64, y: f64| crate::orchard::TreeRow { y, x_start: x, x_end: x, spacing: 1.0 };
        let mut rows = vec![
            crate::orchard::TreeRow { y: -1.5, x_start: -3.0, x_end: 3.0, spacing: 1.0 },
            crate::orchard::TreeRow { y: 1.5, x_start: -3.0, x_end: 3.0, spacing: 1.0 },
        ];
        for i in 0..=30 {
            let y = -1.5 + 0.1 * i as f64;
            rows.extend([tree(-3.0, y), tree(3.0, y)]);
        }
        let o = Orchard { name: "pen".into(), rows, origin: None };
        let s = ApproachSettings::default();
        let e = plan(Pose::new(0.0, 0.0, 0.0), Pose::new(10.0, 0.0, 0.0), &o, &s).unwrap_err();
        assert!(matches!(e, ApproachError::Blocked { .. }), "{e}");
        let msg = e.to_string();
        assert!(msg.contains("crosses the trees") && msg.contains("teleoperate"), "{msg}");
        // Standing in a row is refused before any planning, and so is a start in one.
        let e = plan(Pose::new(5.0, 1.35, 0.0), Pose::new(0.0, 0.0, 0.0), &Orchard::simcoe(), &s).unwrap_err();
        assert!(matches!(e, ApproachError::StartBlocked { .. }), "{e}");
        let e = plan(Pose::new(0.0, 0.0, 0.0), Pose::new(5.0, -1.35, 0.0), &Orchard::simcoe(), &s).unwrap_err();
        assert!(matches!(e, ApproachError::GoalBlocked { .. }), "{e}");
    }

    #[test]
    fn a_robot_across_a_lane_end_goes_round_through_the_headland_when_it_must() {
        // Parked mid-lane facing across it: no room to turn in the 2.7 m lane with the margin,
        // so the approach backs or drives out along the lane first, or turns within it.
        let o = Orchard::simcoe();
        let s = ApproachSettings::default();
        let from = Pose::new(20.0, 2.7, std::f64::consts::PI);
        let a = plan(from, Pose::new(0.0, 0.0, 0.0), &o, &s).expect("an approach");
        let obs = Obstacles::of(&o);
        assert!(a.legs.iter().all(|l| obs.first_hit(l, &s).is_none()));
        assert!(a.length() > 20.0, "it cannot cut through the row: {}", a.length());
    }
}
