//! Prints the dam-break front of the quasi-2D slab (diagnostics).
use loam_base::Vec3;
use solver::Solver;
use solver::geometry::WallSampling;
use validation::setups::WaterInTank;
fn main() {
    let width = 0.05715; let n = 10.0; let spacing = width / n; let height = 2f64.sqrt() * width; let thickness = 4.0 * spacing;
    let setup = WaterInTank { tank: Vec3::new(10.0 * width, thickness, 1.5 * height), water_lo: Vec3::zeros(), water_hi: Vec3::new(width, thickness, height), spacing, speed_of_sound: 20.0 * (9.81 * height).sqrt(), viscosity: 0.02, wall_friction: 0.0, walls: WallSampling::open_tank(spacing) };
    let (config, mut state) = setup.build();
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let ts = (2.0 * 9.81 / width).sqrt();
    for k in 1..=10 {
        solver.advance_to(&mut state, k as f64 * 0.5 / ts).unwrap();
        let front = state.water.position.iter().map(|x| x.x).fold(f64::MIN, f64::max);
        let ymin = state.water.position.iter().map(|x| x.y).fold(f64::MAX, f64::min);
        let ymax = state.water.position.iter().map(|x| x.y).fold(f64::MIN, f64::max);
        let zmax = state.water.position.iter().map(|x| x.z).fold(f64::MIN, f64::max);
        let zmin = state.water.position.iter().map(|x| x.z).fold(f64::MAX, f64::min);
        println!("T {:.2} Z {:.3} y [{ymin:.4},{ymax:.4}] z [{zmin:.4},{zmax:.4}] vmax {:.2} steps {}", k as f64 * 0.5, front / width, state.water.velocity.iter().map(|v| v.norm()).fold(0.0, f64::max), solver.stats().steps);
    }
}
