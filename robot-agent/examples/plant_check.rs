//! Steady-state slip and ICR expansion of the dynamic plant per terrain:
//! `cargo run --release -p aros-agent --example plant_check`.
use aros_agent::geometry::{Pose, Twist};
use aros_agent::sim::{DynamicPlant, Plant, PlatformParams, Terrain, TerrainKind};
fn main() {
    for kind in [TerrainKind::Firm, TerrainKind::Soft, TerrainKind::Snowmelt] {
        for cmd in [Twist::new(0.8, 0.0), Twist::new(0.4, 0.4), Twist::new(0.0, 0.8)] {
            let mut p = DynamicPlant::new(PlatformParams::default(), Pose::default());
            let t = Terrain::flat(kind);
            p.set_command(cmd);
            for _ in 0..8000 {
                p.step(0.001, &t);
            }
            let s = p.state();
            let rim_v = 0.5 * (s.rim[0] + s.rim[1]);
            let a = if rim_v.abs() > 1e-3 { s.u / rim_v } else { f64::NAN };
            let chi = if s.omega.abs() > 1e-4 { (s.rim[1] - s.rim[0]) / (s.omega * p.p.track) } else { f64::NAN };
            println!("{kind:?} cmd ({:.1},{:.1}): u {:.3} w {:.4} ω {:.3} slip {:.3} a {:.3} χ {:.2}", cmd.v, cmd.omega, s.u, s.w, s.omega, s.slip, a, chi);
        }
    }
}
