//! Prints the settled pressure profile of the hydrostatic tank (diagnostics).
use loam_base::Vec3;
use solver::Solver;
use solver::geometry::WallSampling;
use validation::setups::WaterInTank;
fn main() {
    let n: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(12.0);
    let depth = 0.4;
    let spacing = depth / n;
    let setup = WaterInTank {
        tank: Vec3::new(depth, depth, 1.5 * depth),
        water_lo: Vec3::zeros(),
        water_hi: Vec3::new(depth, depth, depth),
        spacing,
        speed_of_sound: 28.0,
        viscosity: 0.1,
        wall_friction: 0.0,
        walls: WallSampling::open_tank(spacing),
    };
    let (config, mut state) = setup.build();
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 1.2).unwrap();
    solver.step(&mut state).unwrap();
    let f = solver.fluid_fields();
    let zmax = state.water.position.iter().map(|x| x.z).fold(0.0, f64::max);
    println!(
        "zmax {zmax:.4} (fill {depth}), vmax {:.3}",
        state
            .water
            .velocity
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max)
    );
    let nb = n as usize;
    for b in 0..nb {
        let (lo, hi) = (b as f64 * spacing, (b + 1) as f64 * spacing);
        let (mut p, mut r, mut c) = (0.0, 0.0, 0);
        for (i, x) in state.water.position.iter().enumerate() {
            if x.z >= lo
                && x.z < hi
                && x.x > 2.0 * spacing
                && x.x < depth - 2.0 * spacing
                && x.y > 2.0 * spacing
                && x.y < depth - 2.0 * spacing
            {
                p += f.pressure[i];
                r += f.density[i];
                c += 1;
            }
        }
        let zc = 0.5 * (lo + hi);
        if c > 0 {
            println!(
                "z {zc:.3}: n {c:4} p {:9.1} ref {:9.1} ratio {:.3} rho {:.2}",
                p / c as f64,
                9810.0 * (depth - zc),
                p / c as f64 / (9810.0 * (depth - zc)),
                r / c as f64
            );
        }
    }
}
