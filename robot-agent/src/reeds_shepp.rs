//! Reeds–Shepp curves: the shortest path between two poses for a vehicle
//! that turns no tighter than a radius ρ and drives forward and in reverse
//! (J. A. Reeds and L. A. Shepp, "Optimal paths for a car that goes both
//! forwards and backwards", Pacific J. Math. 145(2), 1990).
//!
//! The 48 words of the paper's sufficient family, in its five groups
//! (CSC, CCC, CCCC, CCSC, CCSCC, formulas 8.1–8.11), each through the
//! paper's symmetries (time-flip, reflection, backwards), as OMPL's
//! `ReedsSheppStateSpace` organises them, including the two corrections
//! it makes to the paper's printed formulas 8.4 and 8.11. In unit-radius
//! coordinates; [`shortest`] scales by ρ. [`candidates`] gives every word
//! that connects the poses, shortest first, for a planner that must skip
//! the ones that collide.

use crate::geometry::{wrap_angle, Pose};
use std::f64::consts::{FRAC_PI_2, PI};

/// Which way a segment steers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Steer {
    Left,
    Straight,
    Right,
}

/// One segment: its steering and signed length (negative in reverse) [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub steer: Steer,
    pub length: f64,
}

/// A Reeds–Shepp path of turning radius `radius` [m] from `start`.
#[derive(Debug, Clone, PartialEq)]
pub struct RsPath {
    pub start: Pose,
    pub radius: f64,
    pub segments: Vec<Segment>,
}

impl RsPath {
    /// Total length driven, forward and reverse [m].
    pub fn length(&self) -> f64 {
        self.segments.iter().map(|s| s.length.abs()).sum()
    }

    /// Number of changes between forward and reverse.
    pub fn cusps(&self) -> usize {
        let dirs: Vec<bool> = self.segments.iter().filter(|s| s.length.abs() > 1e-9).map(|s| s.length > 0.0).collect();
        dirs.windows(2).filter(|w| w[0] != w[1]).count()
    }

    /// The pose after driving `s` metres along the path (0 ≤ s ≤ length),
    /// and whether the robot is driving forward there.
    pub fn pose_at(&self, s: f64) -> (Pose, bool) {
        let r = self.radius;
        let mut p = self.start;
        let mut left = s.max(0.0);
        let mut forward = self.segments.first().is_none_or(|g| g.length >= 0.0);
        for g in &self.segments {
            let l = g.length.abs();
            if l < 1e-12 {
                continue;
            }
            forward = g.length >= 0.0;
            let d = left.min(l) * g.length.signum();
            p = advance(p, g.steer, d, r);
            left -= l;
            if left <= 0.0 {
                break;
            }
        }
        (Pose::new(p.x, p.y, wrap_angle(p.theta)), forward)
    }

    /// The pose at the path's end.
    pub fn end(&self) -> Pose {
        self.pose_at(self.length()).0
    }
}

/// `p` driven `d` metres (negative: in reverse) steering `steer` on radius `r`.
fn advance(p: Pose, steer: Steer, d: f64, r: f64) -> Pose {
    let (s, c) = p.theta.sin_cos();
    match steer {
        Steer::Straight => Pose::new(p.x + d * c, p.y + d * s, p.theta),
        Steer::Left => {
            let phi = d / r;
            let th = p.theta + phi;
            Pose::new(p.x + r * (th.sin() - s), p.y - r * (th.cos() - c), th)
        }
        Steer::Right => {
            let phi = d / r;
            let th = p.theta - phi;
            Pose::new(p.x - r * (th.sin() - s), p.y + r * (th.cos() - c), th)
        }
    }
}

const ZERO: f64 = 1e-9;

/// An angle in (−π, π].
fn mod2pi(x: f64) -> f64 {
    let v = x % (2.0 * PI);
    if v < -PI {
        v + 2.0 * PI
    } else if v > PI {
        v - 2.0 * PI
    } else {
        v
    }
}

fn polar(x: f64, y: f64) -> (f64, f64) {
    (x.hypot(y), y.atan2(x))
}

fn tau_omega(u: f64, v: f64, xi: f64, eta: f64, phi: f64) -> (f64, f64) {
    let delta = mod2pi(u - v);
    let a = u.sin() - delta.sin();
    let b = u.cos() - delta.cos() - 1.0;
    let t1 = (eta * a - xi * b).atan2(xi * a + eta * b);
    let t2 = 2.0 * (delta.cos() - v.cos() - u.cos()) + 3.0;
    let tau = if t2 < 0.0 { mod2pi(t1 + PI) } else { mod2pi(t1) };
    (tau, mod2pi(tau - u + v - phi))
}

// Formula 8.1: L+ S+ L+.
fn lp_sp_lp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (u, t) = polar(x - phi.sin(), y - 1.0 + phi.cos());
    if t >= -ZERO {
        let v = mod2pi(phi - t);
        if v >= -ZERO {
            return Some((t, u, v));
        }
    }
    None
}

// Formula 8.2: L+ S+ R+.
fn lp_sp_rp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (u1, t1) = polar(x + phi.sin(), y - 1.0 - phi.cos());
    let u1 = u1 * u1;
    if u1 >= 4.0 {
        let u = (u1 - 4.0).sqrt();
        let theta = 2.0f64.atan2(u);
        let t = mod2pi(t1 + theta);
        let v = mod2pi(t - phi);
        if t >= -ZERO && v >= -ZERO {
            return Some((t, u, v));
        }
    }
    None
}

// Formulas 8.3/8.4: L+ R- L (8.4 as corrected by OMPL).
fn lp_rm_l(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (u1, theta) = polar(x - phi.sin(), y - 1.0 + phi.cos());
    if u1 <= 4.0 {
        let u = -2.0 * (0.25 * u1).asin();
        let t = mod2pi(theta + 0.5 * u + PI);
        let v = mod2pi(phi - t + u);
        if t >= -ZERO && u <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

// Formula 8.7: L+ R+ L- R-.
fn lp_rup_lum_rm(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let rho = 0.25 * (2.0 + (xi * xi + eta * eta).sqrt());
    if rho <= 1.0 {
        let u = rho.acos();
        let (t, v) = tau_omega(u, -u, xi, eta, phi);
        if t >= -ZERO && v <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

// Formula 8.8: L+ R- L- R+.
fn lp_rum_lum_rp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let rho = (20.0 - xi * xi - eta * eta) / 16.0;
    if (0.0..=1.0).contains(&rho) {
        let u = -rho.acos();
        if u >= -0.5 * PI {
            let (t, v) = tau_omega(u, u, xi, eta, phi);
            if t >= -ZERO && v >= -ZERO {
                return Some((t, u, v));
            }
        }
    }
    None
}

// Formula 8.9: L+ R- S- L-.
fn lp_rm_sm_lm(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (rho, theta) = polar(x - phi.sin(), y - 1.0 + phi.cos());
    if rho >= 2.0 {
        let r = (rho * rho - 4.0).sqrt();
        let u = 2.0 - r;
        let t = mod2pi(theta + r.atan2(-2.0));
        let v = mod2pi(phi - 0.5 * PI - t);
        if t >= -ZERO && u <= ZERO && v <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

// Formula 8.10: L+ R- S- R-.
fn lp_rm_sm_rm(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let (rho, theta) = polar(-eta, xi);
    if rho >= 2.0 {
        let t = theta;
        let u = 2.0 - rho;
        let v = mod2pi(t + 0.5 * PI - phi);
        if t >= -ZERO && u <= ZERO && v <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

// Formula 8.11 (as corrected by OMPL): L+ R- S- L- R+.
fn lp_rm_s_lm_rp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let (rho, _) = polar(xi, eta);
    if rho >= 2.0 {
        let u = 4.0 - (rho * rho - 4.0).sqrt();
        if u <= ZERO {
            let t = mod2pi(((4.0 - u) * xi - 2.0 * eta).atan2(-2.0 * xi + (u - 4.0) * eta));
            let v = mod2pi(t - phi);
            if t >= -ZERO && v >= -ZERO {
                return Some((t, u, v));
            }
        }
    }
    None
}

use Steer::{Left as L, Right as R, Straight as S};

/// Every word that connects (0, 0, 0) to (x, y, φ) at unit radius, as
/// steering and signed unit lengths.
fn words(x: f64, y: f64, phi: f64) -> Vec<Vec<(Steer, f64)>> {
    let mut out: Vec<Vec<(Steer, f64)>> = Vec::new();
    let mut push = |steers: &[Steer], lens: &[f64]| out.push(steers.iter().copied().zip(lens.iter().copied()).collect());
    // The symmetries: (x, y, φ), time-flip (−x, y, −φ), reflection (x, −y, −φ), both (−x, −y, φ).
    let flips = [(1.0, 1.0, 1.0, false), (-1.0, 1.0, -1.0, false), (1.0, -1.0, -1.0, true), (-1.0, -1.0, 1.0, true)];
    let mirror = |s: &[Steer], reflect: bool| -> Vec<Steer> {
        s.iter()
            .map(|&d| match (d, reflect) {
                (L, true) => R,
                (R, true) => L,
                (d, _) => d,
            })
            .collect()
    };
    // CSC.
    for &(fx, fy, fp, refl) in &flips {
        let sign = fx; // a time-flip negates every length
        if let Some((t, u, v)) = lp_sp_lp(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, S, L], refl), &[sign * t, sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_sp_rp(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, S, R], refl), &[sign * t, sign * u, sign * v]);
        }
    }
    // CCC, forwards and backwards.
    let (xb, yb) = (x * phi.cos() + y * phi.sin(), x * phi.sin() - y * phi.cos());
    for &(fx, fy, fp, refl) in &flips {
        let sign = fx;
        if let Some((t, u, v)) = lp_rm_l(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, R, L], refl), &[sign * t, sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_rm_l(fx * xb, fy * yb, fp * phi) {
            push(&mirror(&[L, R, L], refl), &[sign * v, sign * u, sign * t]);
        }
    }
    // CCCC.
    for &(fx, fy, fp, refl) in &flips {
        let sign = fx;
        if let Some((t, u, v)) = lp_rup_lum_rm(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, R, L, R], refl), &[sign * t, sign * u, -sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_rum_lum_rp(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, R, L, R], refl), &[sign * t, sign * u, sign * u, sign * v]);
        }
    }
    // CCSC, forwards and backwards.
    for &(fx, fy, fp, refl) in &flips {
        let sign = fx;
        if let Some((t, u, v)) = lp_rm_sm_lm(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, R, S, L], refl), &[sign * t, -sign * FRAC_PI_2, sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_rm_sm_rm(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, R, S, R], refl), &[sign * t, -sign * FRAC_PI_2, sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_rm_sm_lm(fx * xb, fy * yb, fp * phi) {
            push(&mirror(&[L, S, R, L], refl), &[sign * v, sign * u, -sign * FRAC_PI_2, sign * t]);
        }
        if let Some((t, u, v)) = lp_rm_sm_rm(fx * xb, fy * yb, fp * phi) {
            push(&mirror(&[R, S, R, L], refl), &[sign * v, sign * u, -sign * FRAC_PI_2, sign * t]);
        }
    }
    // CCSCC.
    for &(fx, fy, fp, refl) in &flips {
        let sign = fx;
        if let Some((t, u, v)) = lp_rm_s_lm_rp(fx * x, fy * y, fp * phi) {
            push(&mirror(&[L, R, S, L, R], refl), &[sign * t, -sign * FRAC_PI_2, sign * u, -sign * FRAC_PI_2, sign * v]);
        }
    }
    out
}

/// Every Reeds–Shepp word from `start` to `goal` at turning radius
/// `radius` [m], shortest first; each is checked to end at `goal`.
pub fn candidates(start: Pose, goal: Pose, radius: f64) -> Vec<RsPath> {
    let (dx, dy) = (goal.x - start.x, goal.y - start.y);
    let (s, c) = start.theta.sin_cos();
    let (x, y) = ((c * dx + s * dy) / radius, (-s * dx + c * dy) / radius);
    let phi = wrap_angle(goal.theta - start.theta);
    let mut paths: Vec<RsPath> = words(x, y, phi)
        .into_iter()
        .map(|w| RsPath { start, radius, segments: w.into_iter().map(|(steer, l)| Segment { steer, length: l * radius }).collect() })
        .filter(|p| {
            let e = p.end();
            e.distance_to(&goal) < 1e-6 * radius.max(1.0) && wrap_angle(e.theta - goal.theta).abs() < 1e-6
        })
        .collect();
    paths.sort_by(|a, b| a.length().total_cmp(&b.length()));
    paths
}

/// The shortest Reeds–Shepp path (None only for non-finite input).
pub fn shortest(start: Pose, goal: Pose, radius: f64) -> Option<RsPath> {
    if start.distance_to(&goal) < 1e-9 && wrap_angle(goal.theta - start.theta).abs() < 1e-9 {
        return Some(RsPath { start, radius, segments: Vec::new() });
    }
    candidates(start, goal, radius).into_iter().next()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The independent implementation: the `reeds_shepp` crate (a port of
    /// another reading of the paper, with its own enumeration of the words).
    fn oracle(start: Pose, goal: Pose, radius: f64) -> Option<f64> {
        let p = |q: Pose| reeds_shepp_lib::Pose { x: q.x / radius, y: q.y / radius, theta_degree: q.theta.to_degrees() };
        reeds_shepp_lib::get_optimal_path(p(start), p(goal)).map(|path| reeds_shepp_lib::path_length(&path) * radius)
    }

    #[test]
    fn the_shortest_path_matches_an_independent_implementation_and_ends_at_the_goal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut equal, mut n) = (0, 0);
        for _ in 0..2000 {
            let start = Pose::new(rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0), rng.random_range(-PI..PI));
            let goal = Pose::new(rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0), rng.random_range(-PI..PI));
            let radius = rng.random_range(0.5..3.0);
            let ours = shortest(start, goal, radius).expect("a path always exists");
            let end = ours.end();
            assert!(end.distance_to(&goal) < 1e-6 && wrap_angle(end.theta - goal.theta).abs() < 1e-6, "{start:?} → {goal:?}: ends at {end:?}");
            let Some(theirs) = oracle(start, goal, radius) else { continue };
            n += 1;
            // Never longer than the oracle's; the same length almost always.
            assert!(ours.length() <= theirs + 1e-6, "{start:?} → {goal:?} r {radius}: ours {} theirs {theirs}", ours.length());
            if (ours.length() - theirs).abs() < 1e-6 {
                equal += 1;
            }
        }
        eprintln!("the shortest path's length equals the oracle's in {equal} of {n} pairs, and is never longer");
        assert!(n > 1900, "the oracle answered {n} of 2000");
        assert!(equal as f64 >= 0.99 * n as f64, "equal length in {equal} of {n}");
    }

    #[test]
    fn simple_cases_have_the_obvious_answer() {
        let r = 1.0;
        // Straight ahead and straight back.
        let p = shortest(Pose::default(), Pose::new(5.0, 0.0, 0.0), r).unwrap();
        assert!((p.length() - 5.0).abs() < 1e-9 && p.cusps() == 0, "{p:?}");
        let p = shortest(Pose::default(), Pose::new(-3.0, 0.0, 0.0), r).unwrap();
        assert!((p.length() - 3.0).abs() < 1e-9 && !p.pose_at(1.0).1, "{p:?}");
        // A quarter turn left on the radius.
        let p = shortest(Pose::default(), Pose::new(1.0, 1.0, FRAC_PI_2), r).unwrap();
        assert!((p.length() - FRAC_PI_2).abs() < 1e-9, "{p:?}");
        // Sideways 2 m, same heading: it backs and fills.
        let p = shortest(Pose::default(), Pose::new(0.0, 2.0, 0.0), r).unwrap();
        assert!(p.cusps() >= 1, "{p:?}");
    }
}
