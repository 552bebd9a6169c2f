//! Parity tests: each GPU kernel against its CPU twin on the same inputs. Skipped with a
//! message where no adapter exists; failures where `LOAM_REQUIRE_GPU=1`.

use crate::context::skip_test;
use crate::{FluidPrePass, Gpu, GpuError, GpuGrid, GridKernels, pack_positions};
use loam_base::term::{FluidFields, Term};
use loam_base::{BoundarySet, NeighborGrid, ParticleSet, Real, State, Vec3};
use sph_core::WaterParams;
use std::sync::OnceLock;

/// One device for all tests of the binary (opening one per test costs ~20 ms each on lavapipe,
/// and a real GPU may allow only a few devices); each test without one says so.
fn gpu(test: &str) -> Option<&'static Gpu> {
    static GPU: OnceLock<Result<Gpu, GpuError>> = OnceLock::new();
    match GPU.get_or_init(Gpu::open) {
        Ok(gpu) => Some(gpu),
        Err(e) => {
            skip_test(test, e);
            None
        }
    }
}

/// splitmix64: a reproducible stream of uniform numbers in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn point(&mut self, lo: Vec3, hi: Vec3) -> Vec3 {
        Vec3::new(
            lo.x + (hi.x - lo.x) * self.next(),
            lo.y + (hi.y - lo.y) * self.next(),
            lo.z + (hi.z - lo.z) * self.next(),
        )
    }
}

/// Point sets: a uniform box, a box with far outliers (the grid falls back to the bulk's
/// quantile box and clamps), a single particle, coincident particles.
fn point_sets() -> Vec<(&'static str, Vec<Vec3>, Real)> {
    let mut rng = Rng(7);
    let uniform: Vec<Vec3> = (0..20_000)
        .map(|_| rng.point(Vec3::new(-0.3, 0.1, 0.0), Vec3::new(0.2, 0.4, 0.25)))
        .collect();
    let mut outliers: Vec<Vec3> = (0..5_000)
        .map(|_| rng.point(Vec3::zeros(), Vec3::new(0.1, 0.1, 0.1)))
        .collect();
    for k in 0..20 {
        outliers.push(Vec3::new(50.0 + k as Real, -30.0, 400.0 * rng.next()));
    }
    let coincident = vec![Vec3::new(0.5, 0.5, 0.5); 40];
    // Enough cells for three levels of the prefix sum (cells enlarged to the cell budget).
    let fine: Vec<Vec3> = (0..30_000)
        .map(|_| rng.point(Vec3::zeros(), Vec3::new(0.5, 0.4, 0.25)))
        .collect();
    vec![
        ("fine", fine, 0.004),
        ("empty", Vec::new(), 0.1),
        ("uniform box", uniform, 0.02),
        ("outliers", outliers, 0.01),
        ("single", vec![Vec3::new(1.0, 2.0, 3.0)], 0.1),
        ("coincident", coincident, 0.05),
    ]
}

/// Distance (in cells) from `x` to the nearest face of its cell on any axis, in the CPU's f64.
fn distance_to_cell_face(grid: &NeighborGrid, x: &Vec3) -> Real {
    let (o, inv) = (grid.origin(), 1.0 / grid.binning_cell());
    (0..3)
        .map(|a| {
            let c = (x[a] - o[a]) * inv;
            (c - c.round()).abs()
        })
        .fold(Real::INFINITY, Real::min)
}

/// The grid on the GPU bins every particle into the CPU's cell (but for particles within f32
/// rounding of a cell face), its CSR offsets are the exact counting sort of its cells, each
/// cell ascending as on the CPU, and neighbour counts agree but for pairs within f32 rounding
/// of the radius.
#[test]
fn grid_matches_cpu() {
    let Some(gpu) = gpu("grid_matches_cpu") else { return };
    let kernels = GridKernels::new(gpu).unwrap();
    for (name, positions, radius) in point_sets() {
        let mut cpu = NeighborGrid::new(radius);
        cpu.rebuild(&positions);
        let frame = cpu.origin() + Vec3::repeat(0.5 * radius);
        let packed = pack_positions(&positions, &vec![1.0; positions.len()], frame);
        let buffer = gpu.upload("test positions", &packed).unwrap();
        let grid = GpuGrid::build(gpu, &kernels, &buffer, positions.len(), &cpu, frame).unwrap();
        let (starts, sorted, cells) = (
            grid.cell_starts(gpu).unwrap(),
            grid.sorted_indices(gpu).unwrap(),
            grid.cells_of(gpu).unwrap(),
        );
        // Cells: the CPU's, but for particles within f32 rounding of a face.
        let mut cpu_cell = vec![0u32; positions.len()];
        for c in 0..cpu.cell_starts().len() - 1 {
            for k in cpu.cell_starts()[c]..cpu.cell_starts()[c + 1] {
                cpu_cell[cpu.sorted_indices()[k as usize] as usize] = c as u32;
            }
        }
        let mut moved = 0;
        for i in 0..positions.len() {
            if cells[i] != cpu_cell[i] {
                moved += 1;
                let d = distance_to_cell_face(&cpu, &positions[i]);
                assert!(
                    d < 1e-4,
                    "{name}: particle {i} in cell {} on the GPU, {} on the CPU, {d} cells from a face",
                    cells[i],
                    cpu_cell[i]
                );
            }
        }
        // CSR: exactly the stable counting sort of the GPU's cells.
        let ncells = cpu.cell_starts().len() - 1;
        let mut expect_start = vec![0u32; ncells + 1];
        for &c in &cells {
            expect_start[c as usize + 1] += 1;
        }
        for c in 0..ncells {
            expect_start[c + 1] += expect_start[c];
        }
        let mut cursor = expect_start.clone();
        let mut expect_sorted = vec![0u32; positions.len()];
        for (i, &c) in cells.iter().enumerate() {
            expect_sorted[cursor[c as usize] as usize] = i as u32;
            cursor[c as usize] += 1;
        }
        assert_eq!(starts, expect_start, "{name}: cell offsets");
        assert_eq!(sorted, expect_sorted, "{name}: sorted indices");
        if moved == 0 {
            assert_eq!(&starts[..], cpu.cell_starts(), "{name}");
            assert_eq!(&sorted[..], cpu.sorted_indices(), "{name}");
        }
        // Neighbour counts: between the CPU counts at radius (1 ∓ 1e-5) R.
        let counts = grid
            .count_neighbors(gpu, &kernels, &buffer, positions.len(), radius)
            .unwrap();
        let mut wide = NeighborGrid::new(radius * (1.0 + 1e-5));
        wide.rebuild(&positions);
        for (i, x) in positions.iter().enumerate() {
            let lo = cpu.neighbors_within(x, radius * (1.0 - 1e-5)).len() as u32;
            let hi = wide.neighbors_within(x, radius * (1.0 + 1e-5)).len() as u32;
            assert!(
                lo <= counts[i] && counts[i] <= hi,
                "{name}: particle {i}: GPU {} neighbours, CPU {lo}..{hi}",
                counts[i]
            );
        }
        eprintln!(
            "{name}: {} particles, {ncells} cells, {moved} binned across a face by f32",
            positions.len()
        );
    }
}

/// A jittered water block resting on a sampled floor and against one wall (Akinci volumes).
fn water_on_floor(r: Real, n: usize, jitter: Real, rng: &mut Rng) -> (ParticleSet, BoundarySet) {
    let s = 2.0 * r;
    let mut water = Vec::new();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let base = Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * s;
                let d = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * (jitter * s);
                water.push(base + d);
            }
        }
    }
    let mut walls = Vec::new();
    for i in -2..n as i64 + 2 {
        for j in -2..n as i64 + 2 {
            walls.push(Vec3::new(i as Real, j as Real, -0.5) * s);
            walls.push(Vec3::new(-0.5, i as Real, j as Real) * s);
        }
    }
    let params = WaterParams::new(r, 20.0).validate().unwrap();
    let set = ParticleSet::at_rest(water, params.particle_mass(), r);
    let mut boundary = BoundarySet::new(walls);
    let mut grid = NeighborGrid::new(params.kernel.support_radius());
    grid.rebuild(&boundary.position);
    boundary.volume = sph_core::akinci::boundary_volumes(&params.kernel, &boundary.position, &grid);
    (set, boundary)
}

/// The density pre-pass on the GPU matches `sph_core::density::update_fluid_fields` in f64:
/// density within 1e-5 relative (f32 carries ~6e-8 of each position relative to the frame,
/// ~1e-6 of the kernel value at the block's size; observed below), pressure within the same
/// relative error carried through the Tait slope γ (ρ/ρ0)^γ B.
#[test]
fn fluid_fields_match_cpu() {
    let Some(gpu) = gpu("fluid_fields_match_cpu") else {
        return;
    };
    let prepass = FluidPrePass::new(gpu).unwrap();
    let mut rng = Rng(11);
    for (r, n, jitter, with_walls) in [(0.01, 24, 0.3, true), (0.002, 16, 0.6, true), (0.05, 10, 0.0, false)] {
        let (set, boundary) = water_on_floor(r, n, jitter, &mut rng);
        let water = WaterParams::new(r, 20.0).validate().unwrap();
        let mut grid = NeighborGrid::new(water.kernel.support_radius());
        grid.rebuild(&set.position);
        let mut bgrid = NeighborGrid::new(water.kernel.support_radius());
        bgrid.rebuild(&boundary.position);
        let mut cpu = FluidFields::default();
        let walls = with_walls.then_some((&boundary, &bgrid));
        sph_core::density::update_fluid_fields(&water, &set, &grid, walls, None, &mut cpu);
        let (density, pressure) = prepass
            .fluid_fields(gpu, &water, &set, with_walls.then_some(&boundary))
            .unwrap();
        let mut worst: (Real, Real) = (0.0, 0.0);
        for i in 0..set.len() {
            let rel = (density[i] - cpu.density[i]).abs() / cpu.density[i];
            assert!(
                rel <= 1e-5,
                "r = {r}: particle {i}: density {} on the GPU, {} on the CPU",
                density[i],
                cpu.density[i]
            );
            let slope =
                water.exponent as Real * water.stiffness * (cpu.density[i] / water.rest_density).powi(water.exponent);
            let dp = (pressure[i] - cpu.pressure[i]).abs();
            assert!(
                dp <= 1e-5 * slope + 1e-6 * cpu.pressure[i].abs(),
                "r = {r}: particle {i}: pressure {} on the GPU, {} on the CPU",
                pressure[i],
                cpu.pressure[i]
            );
            worst = (worst.0.max(rel), worst.1.max(dp / slope));
        }
        eprintln!(
            "r = {r}: {} water particles, worst density error {:.1e}, pressure {:.1e} of γB(ρ/ρ0)^γ",
            set.len(),
            worst.0,
            worst.1
        );
    }
}

/// A buffer the adapter cannot bind is refused with the numbers, not a panic.
#[test]
fn oversized_buffer_is_a_clear_error() {
    let Some(gpu) = gpu("oversized_buffer_is_a_clear_error") else {
        return;
    };
    let limit = gpu.limits().max_storage_buffer_binding_size;
    let err = gpu
        .check_storage("water positions", limit + 16)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&(limit + 16).to_string()) && err.contains(&limit.to_string()),
        "{err}"
    );
    assert!(gpu.check_storage("water positions", limit).is_ok());
}

/// The water forces on the GPU (WCSPH pressure and viscosity, Akinci wall pressure and
/// friction, after the GPU's own density pass) match `sph.wcsph` + `sph.akinci_boundary` on the CPU,
/// for jittered water with random velocities against walls; so do the time-step maxima. The
/// tolerance is relative to the largest force: a particle's net force is a sum of pair forces
/// up to a hundred times larger that cancel, so its own relative error is not meaningful.
#[test]
fn water_forces_match_cpu() {
    use loam_base::term::Term;
    use loam_base::{Forces, State, StepContext};
    let Some(gpu) = gpu("water_forces_match_cpu") else {
        return;
    };
    let mut rng = Rng(5);
    for (r, n, jitter, friction, alpha) in [(0.01, 20, 0.4, 0.5, 0.1), (0.002, 14, 0.2, 0.0, 0.02)] {
        let (mut set, boundary) = water_on_floor(r, n, jitter, &mut rng);
        for v in &mut set.velocity {
            *v = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 2.0;
        }
        let water = WaterParams::new(r, 20.0).validate().unwrap();
        let wcsph = sph_core::WcsphParams {
            viscosity: alpha,
            ..Default::default()
        }
        .validate(&water)
        .unwrap();
        let walls = sph_core::AkinciBoundaryParams { friction }.validate(&water).unwrap();
        let state = State {
            water: set,
            boundary,
            ..State::default()
        };
        let support = water.kernel.support_radius();
        let mut grid = NeighborGrid::new(support);
        grid.rebuild(&state.water.position);
        let mut bgrid = NeighborGrid::new(support);
        bgrid.rebuild(&state.boundary.position);
        let mut fields = FluidFields::default();
        sph_core::density::update_fluid_fields(
            &water,
            &state.water,
            &grid,
            Some((&state.boundary, &bgrid)),
            None,
            &mut fields,
        );
        let gravity = Vec3::new(0.0, 0.0, -9.81);
        let ctx = StepContext::new(&state, gravity)
            .with_water_grid(&grid)
            .with_boundary_grid(&bgrid)
            .with_fluid_fields(&fields);
        let mut cpu = Forces::default();
        cpu.reset(&state);
        wcsph.accumulate(&ctx, &mut cpu).unwrap();
        walls.accumulate(&ctx, &mut cpu).unwrap();

        let mut stepper = crate::GpuWater::new(
            gpu,
            crate::WaterStepConfig {
                water,
                viscosity: wcsph.viscosity(),
                dfsph: None,
                wall_friction: friction,
                gravity,
                reorder_interval: crate::DEFAULT_REORDER_INTERVAL,
            },
        )
        .unwrap();
        stepper.upload(gpu, &state, true).unwrap();
        let maxima = stepper.forces_and_maxima(gpu).unwrap();
        let f = stepper.forces(gpu).unwrap();
        let scale = cpu.water.iter().map(|x| x.norm()).fold(0.0, Real::max);
        let worst = f
            .iter()
            .zip(&cpu.water)
            .map(|(a, b)| (a - b).norm() / scale)
            .fold(0.0, Real::max);
        assert!(
            worst <= 1e-5,
            "r = {r}: force differs by {worst:.2e} of the largest force"
        );
        let m = &state.water.mass;
        let max_speed = state.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
        let max_accel = (0..m.len())
            .map(|i| (cpu.water[i] / m[i] + gravity).norm())
            .fold(0.0, Real::max);
        assert!(maxima.finite);
        assert!(
            (maxima.max_speed / max_speed - 1.0).abs() < 1e-6,
            "{} vs {max_speed}",
            maxima.max_speed
        );
        assert!(
            (maxima.max_acceleration / max_accel - 1.0).abs() < 1e-5,
            "{} vs {max_accel}",
            maxima.max_acceleration
        );
        eprintln!("r = {r}: {} water, forces within {worst:.1e} of the largest", m.len());
    }
}

/// The water-forces kernel in its `sph.dfsph` mode (laminar viscosity between water
/// particles, the walls' friction only; the pressure comes from the solves) matches
/// `Dfsph::accumulate` + `AkinciBoundary::friction_only` on the CPU, for jittered water with
/// random velocities against walls, within 1e-5 of the largest force. No divergence solve runs
/// (no previous step), so the forces are those of the uploaded velocities.
#[test]
fn dfsph_water_forces_match_cpu() {
    use loam_base::term::Projection;
    use loam_base::{Forces, StepContext};
    let Some(gpu) = gpu("dfsph_water_forces_match_cpu") else {
        return;
    };
    let mut rng = Rng(17);
    for (r, n, friction, nu) in [(0.01, 16, 0.5, 1e-3), (0.002, 12, 0.0, 1.8e-4)] {
        let (mut set, boundary) = water_on_floor(r, n, 0.4, &mut rng);
        for v in &mut set.velocity {
            *v = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 2.0;
        }
        let water = WaterParams::new(r, 20.0).validate().unwrap();
        let mut dfsph = sph_core::DfsphParams {
            viscosity: nu,
            ..Default::default()
        }
        .validate(&water)
        .unwrap();
        let walls = sph_core::AkinciBoundaryParams { friction }
            .validate(&water)
            .unwrap()
            .friction_only();
        let state = State {
            water: set,
            boundary,
            ..State::default()
        };
        let support = water.kernel.support_radius();
        let (mut grid, mut bgrid) = (NeighborGrid::new(support), NeighborGrid::new(support));
        grid.rebuild(&state.water.position);
        bgrid.rebuild(&state.boundary.position);
        let mut fields = FluidFields::default();
        let walls_of = Some((&state.boundary, &bgrid));
        sph_core::density::update_fluid_fields(&water, &state.water, &grid, walls_of, None, &mut fields);
        let gravity = Vec3::new(0.0, 0.0, -9.81);
        let ctx = StepContext::new(&state, gravity)
            .with_water_grid(&grid)
            .with_boundary_grid(&bgrid)
            .with_fluid_fields(&fields);
        let mut velocity = state.water.velocity.clone();
        dfsph.begin(&ctx, 0.0, &mut velocity).unwrap(); // the lists; no solve without a previous step
        let mut cpu = Forces::default();
        cpu.reset(&state);
        dfsph.accumulate(&ctx, &mut cpu).unwrap();
        walls.accumulate(&ctx, &mut cpu).unwrap();
        let mut stepper = crate::GpuWater::new(
            gpu,
            crate::WaterStepConfig {
                water,
                viscosity: nu,
                dfsph: Some(crate::water::DfsphStepConfig {
                    settings: *dfsph.solve_settings(),
                    divergence_solve: true,
                    check_every: 1,
                }),
                wall_friction: friction,
                gravity,
                reorder_interval: crate::DEFAULT_REORDER_INTERVAL,
            },
        )
        .unwrap();
        stepper.upload(gpu, &state, true).unwrap();
        stepper.forces_and_maxima(gpu).unwrap();
        assert_eq!(stepper.divergence_outcome().map(|o| o.iterations), Some(0));
        let f = stepper.forces(gpu).unwrap();
        let scale = cpu.water.iter().map(|x| x.norm()).fold(0.0, Real::max);
        let worst = f
            .iter()
            .zip(&cpu.water)
            .map(|(a, b)| (a - b).norm() / scale)
            .fold(0.0, Real::max);
        assert!(
            scale > 0.0 && worst <= 1e-5,
            "r = {r}: force differs by {worst:.2e} of the largest force"
        );
        eprintln!(
            "r = {r}: {} water, DFSPH viscosity and friction within {worst:.1e} of the largest",
            f.len()
        );
    }
}

/// A jittered cubic pack of `n³` grains of radius about `r` (±10 %) at spacing `2r(1 − squeeze)`
/// on a sampled floor and one side wall, with random velocities and spins; positions and
/// walls rounded to f32 (frame at the origin), so both backends see the same input.
fn grain_pack(r: Real, n: usize, squeeze: Real, rng: &mut Rng) -> loam_base::State {
    let s = 2.0 * r * (1.0 - squeeze);
    let f32_exact = |x: Vec3| Vec3::new(x.x as f32 as Real, x.y as f32 as Real, x.z as f32 as Real);
    let mut position = Vec::new();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let base = Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * s;
                let d = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * (0.1 * r);
                position.push(f32_exact(base + d + Vec3::new(0.0, 0.0, -0.1 * r)));
            }
        }
    }
    let soil_material = dem_core::SoilMaterial::default().validate().unwrap();
    let mut soil = ParticleSet::at_rest(position, 0.0, r);
    for g in 0..soil.len() {
        soil.radius[g] = r * (0.9 + 0.2 * rng.next()) as f32 as Real;
        soil.mass[g] = soil_material.grain_mass(soil.radius[g]) as f32 as Real;
        soil.velocity[g] = f32_exact(Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * 0.2);
        soil.angular_velocity[g] =
            f32_exact(Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * (0.2 / r));
    }
    // Wall particles at the grain spacing: the floor z = -r/2 and the side x = -r/2.
    let mut walls = Vec::new();
    for i in -1..n as i64 + 1 {
        for j in -1..n as i64 + 1 {
            walls.push(f32_exact(Vec3::new(i as Real * s, j as Real * s, -0.5 * r)));
            walls.push(f32_exact(Vec3::new(-0.5 * r, i as Real * s, j as Real * s)));
        }
    }
    loam_base::State {
        soil,
        boundary: BoundarySet::new(walls),
        ..loam_base::State::default()
    }
}

/// Largest difference between two force lists, relative to the largest force of `reference`.
fn worst_relative(gpu: &[Vec3], reference: &[Vec3]) -> Real {
    let scale = reference.iter().map(|x| x.norm()).fold(0.0, Real::max).max(1e-300);
    gpu.iter()
        .zip(reference)
        .map(|(a, b)| (a - b).norm() / scale)
        .fold(0.0, Real::max)
}

/// DEM contact (both laws, rotation with rolling friction or without rotation) and the
/// capillary bridge (dry Γ and Γ(S) at random saturations) on the GPU match `dem.contact` and
/// `capillary.bridge` on the CPU for a jittered, squeezed pack on two walls: forces and torques
/// of the fresh contacts, then again after one `advance_history` (GPU and CPU) with
/// the same steps, so the springs (tangential and rolling, capped) are compared too. The inputs
/// are exact in f32; the GPU's f32 arithmetic then loses ~6e-8 of each coordinate in the
/// centre distance, which the overlap (here up to 15 % of a radius) amplifies by |x|/δ: the
/// bound is 1e-5 of the largest force or torque (observed ~1e-6, printed). A grain's net force
/// is a sum of pair forces that partly cancel, hence the scale of the largest.
#[test]
fn soil_forces_match_cpu() {
    use loam_base::term::{CouplingFields, Term};
    use loam_base::{Forces, StepContext};
    let Some(gpu) = gpu("soil_forces_match_cpu") else {
        return;
    };
    let mut rng = Rng(23);
    let cases = [
        (dem_core::ContactLaw::Linear, true, 0.3, Some(0.15), false),
        (dem_core::ContactLaw::Hertz, true, 0.0, Some(0.6), true),
        (dem_core::ContactLaw::Linear, false, 0.0, None, false),
    ];
    for (law, rotation, rolling, gamma, saturated) in cases {
        let r = 0.001;
        let mut state = grain_pack(r, 12, 0.05, &mut rng);
        let material = dem_core::SoilMaterial {
            contact_law: law,
            rotation,
            rolling_friction: rolling,
            youngs_modulus: if law == dem_core::ContactLaw::Hertz { 5e6 } else { 1e5 },
            ..Default::default()
        };
        let soil = material.validate().unwrap();
        let mut contact = dem_core::ContactParams::default().validate(&soil).unwrap();
        let bridge = gamma.map(|g| {
            let mut p = capillary::BridgeParams::dry(g);
            if saturated {
                p.gamma_mc = Some(1.2 * g);
                p.gamma_sat = Some(0.3 * g);
            }
            p.validate().unwrap().with_saturation(saturated)
        });
        if !rotation {
            for w in &mut state.soil.angular_velocity {
                *w = Vec3::zeros();
            }
        }
        let range = bridge
            .as_ref()
            .map_or(0.0, |b| b.soil_range(&state))
            .max(contact.soil_range(&state));
        let mut grid = NeighborGrid::new(range);
        grid.rebuild(&state.soil.position);
        let mut walls = NeighborGrid::new(range);
        walls.rebuild(&state.boundary.position);
        let mut coupling = CouplingFields::default();
        if saturated {
            coupling.soil_saturation = (0..state.soil.len()).map(|_| rng.next() as f32 as Real).collect();
        }
        let gravity = Vec3::new(0.0, 0.0, -9.81);
        let cpu_forces = |contact: &dem_core::DemContact| {
            let mut ctx = StepContext::new(&state, gravity)
                .with_soil_grid(&grid)
                .with_boundary_grid(&walls);
            if saturated {
                ctx = ctx.with_coupling(&coupling, &grid);
            }
            let mut f = Forces::default();
            f.reset(&state);
            contact.accumulate(&ctx, &mut f).unwrap();
            if let Some(b) = &bridge {
                b.accumulate(&ctx, &mut f).unwrap();
            }
            f
        };
        // Twenty advances on the same state grow the springs to ~4e-5 m, past the Coulomb cap.
        const ADVANCES: usize = 20;
        let dt = 2e-5;
        let fresh = cpu_forces(&contact);
        for _ in 0..ADVANCES {
            let ctx = StepContext::new(&state, gravity)
                .with_soil_grid(&grid)
                .with_boundary_grid(&walls);
            contact.advance_history(&ctx, dt);
        }
        let sprung = cpu_forces(&contact);

        let mut stepper = crate::GpuSoil::new(
            gpu,
            crate::SoilStepConfig {
                contact: Some(contact.clone()),
                bridge: bridge.clone(),
                gravity,
            },
        )
        .unwrap();
        stepper.upload(gpu, &state, Some(Vec3::zeros())).unwrap();
        let saturation = saturated.then(|| {
            let s: Vec<f32> = coupling.soil_saturation.iter().map(|&s| s as f32).collect();
            gpu.upload("saturation", &s).unwrap()
        });
        stepper.forces(gpu, saturation.as_ref()).unwrap();
        let (f0, t0) = stepper.read_forces(gpu).unwrap();
        for _ in 0..ADVANCES {
            stepper.advance_history(gpu, dt).unwrap();
        }
        stepper.forces(gpu, saturation.as_ref()).unwrap();
        let (f1, t1) = stepper.read_forces(gpu).unwrap();
        stepper.check_history(gpu).unwrap();
        let errors = [
            worst_relative(&f0, &fresh.soil),
            worst_relative(&t0, &fresh.soil_torque),
            worst_relative(&f1, &sprung.soil),
            worst_relative(&t1, &sprung.soil_torque),
        ];
        eprintln!(
            "{law:?}, rotation {rotation}, μ_r {rolling}, Γ {gamma:?} (S-dependent {saturated}): {} grains, {} springs; \
             worst force/torque error fresh {:.1e}/{:.1e}, with springs {:.1e}/{:.1e} of the largest",
            state.soil.len(),
            contact.springs(),
            errors[0],
            errors[1],
            errors[2],
            errors[3]
        );
        assert!(contact.springs() > state.soil.len(), "the pack must be in contact");
        let spring_effect = worst_relative(&sprung.soil, &fresh.soil);
        assert!(spring_effect > 1e-2, "the springs must matter ({spring_effect:.1e})");
        for e in errors {
            assert!(
                e <= 1e-5,
                "{law:?}: GPU and CPU differ by {e:.2e} of the largest force or torque"
            );
        }
        if !rotation {
            assert!(t1.iter().all(|t| t.norm() == 0.0));
        }
    }
}

/// Water over and among grains on a sampled floor: a jittered water block covering the left
/// half of a grain pack and the water above it, so that grains are saturated, partly wetted
/// and dry; random velocities. Positions, velocities, masses and radii exact in f32 (frame at
/// the origin).
fn mixture(rng: &mut Rng) -> (loam_base::State, sph_core::Water) {
    let r = 0.001;
    let f32_exact = |x: Vec3| Vec3::new(x.x as f32 as Real, x.y as f32 as Real, x.z as f32 as Real);
    let random = |rng: &mut Rng, scale: Real| Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5) * scale;
    let water = WaterParams::new(r, 20.0).validate().unwrap();
    let mut grains = Vec::new();
    for i in 0..10 {
        for j in 0..8 {
            for k in 0..6 {
                let base = Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * (2.0 * r);
                grains.push(f32_exact(base + random(rng, 0.2 * r)));
            }
        }
    }
    let mut drops = Vec::new();
    for i in -2..6 {
        for j in -1..9 {
            for k in 0..12 {
                let base = Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * (2.0 * r);
                drops.push(f32_exact(base + random(rng, 0.6 * r)));
            }
        }
    }
    let mut soil = ParticleSet::at_rest(grains, (2650.0 * loam_base::sphere_volume(r)) as f32 as Real, r);
    for k in 0..soil.len() {
        soil.velocity[k] = f32_exact(random(rng, 0.2));
    }
    let mut w = ParticleSet::at_rest(drops, water.particle_mass() as f32 as Real, r);
    for i in 0..w.len() {
        w.velocity[i] = f32_exact(random(rng, 0.4));
    }
    let mut walls = Vec::new();
    for i in -6..14 {
        for j in -5..13 {
            walls.push(f32_exact(Vec3::new(i as Real, j as Real, -0.5) * (2.0 * r)));
        }
    }
    let mut boundary = BoundarySet::new(walls);
    let mut grid = NeighborGrid::new(water.kernel.support_radius());
    grid.rebuild(&boundary.position);
    boundary.volume = sph_core::akinci::boundary_volumes(&water.kernel, &boundary.position, &grid);
    (
        loam_base::State {
            water: w,
            soil,
            boundary,
            ..loam_base::State::default()
        },
        water,
    )
}

/// The coupling on the GPU against the CPU on the mixture above, one test per term (below): the
/// coupling fields (eq. 9–11, with saturation memory), buoyancy, adhesion and the relaxed drag,
/// each term alone on both backends (observed ≤ 2.4e-6 of the largest force on lavapipe).
///
/// The mixture of `mixture()` on both backends: the CPU's grids, fields and coupling fields,
/// and the water and grains on the device (the coupling kernels are made per test).
struct CouplingFixture {
    gpu: &'static Gpu,
    state: State,
    water: sph_core::Water,
    water_grid: NeighborGrid,
    soil_grid: NeighborGrid,
    wall_grid: NeighborGrid,
    fluid: FluidFields,
    params: seepage::CouplingParams,
    /// The remembered saturation uploaded to the device, and the CPU's after its update.
    memory0: Vec<Real>,
    memory: Vec<Real>,
    cpu: loam_base::term::CouplingFields,
    gpu_water: crate::GpuWater,
    gpu_soil: crate::GpuSoil,
}

/// Gravity of the fixture, m/s².
fn gravity() -> Vec3 {
    Vec3::new(0.0, 0.0, -9.81)
}

impl CouplingFixture {
    fn new(gpu: &'static Gpu) -> Self {
        let mut rng = Rng(31);
        let (state, water) = mixture(&mut rng);
        let support = water.kernel.support_radius();
        let grid = |p: &[Vec3]| {
            let mut g = NeighborGrid::new(support);
            g.rebuild(p);
            g
        };
        let (water_grid, soil_grid, wall_grid) = (
            grid(&state.water.position),
            grid(&state.soil.position),
            grid(&state.boundary.position),
        );
        let mut fluid = FluidFields::default();
        sph_core::density::update_fluid_fields(
            &water,
            &state.water,
            &water_grid,
            Some((&state.boundary, &wall_grid)),
            None,
            &mut fluid,
        );
        let params = seepage::CouplingParams::default();
        let memory0: Vec<Real> = (0..state.soil.len())
            .map(|_| (0.5 * rng.next()) as f32 as Real)
            .collect();
        let mut memory = memory0.clone();
        let mut cpu = loam_base::term::CouplingFields::default();
        seepage::update_coupling_fields(
            &water.kernel,
            water.rest_density,
            &params,
            &state,
            &water_grid,
            &soil_grid,
            &mut memory,
            &mut cpu,
        );
        let wet = cpu.soil_water_fraction.iter().filter(|&&a| a > 0.0).count();
        let full = cpu.soil_wetted_fraction.iter().filter(|&&s| s >= 1.0).count();
        assert!(
            wet > full && full > 0 && wet < state.soil.len(),
            "the mixture must have dry, wet and saturated grains"
        );
        let frame = Vec3::zeros();
        let mut gpu_water = crate::GpuWater::new(
            gpu,
            crate::WaterStepConfig {
                water,
                viscosity: 0.0,
                dfsph: None,
                wall_friction: 0.0,
                gravity: gravity(),
                reorder_interval: crate::DEFAULT_REORDER_INTERVAL,
            },
        )
        .unwrap();
        gpu_water.upload_in_frame(gpu, &state, true, Some(frame)).unwrap();
        gpu_water.prepare(gpu).unwrap();
        let mut gpu_soil = crate::GpuSoil::new(
            gpu,
            crate::SoilStepConfig {
                contact: None,
                bridge: None,
                gravity: gravity(),
            },
        )
        .unwrap();
        gpu_soil.upload(gpu, &state, Some(frame)).unwrap();
        CouplingFixture {
            gpu,
            state,
            water,
            water_grid,
            soil_grid,
            wall_grid,
            fluid,
            params,
            memory0,
            memory,
            cpu,
            gpu_water,
            gpu_soil,
        }
    }

    /// The CPU step context with every coupling input.
    fn ctx(&self) -> loam_base::StepContext<'_> {
        loam_base::StepContext::new(&self.state, gravity())
            .with_water_grid(&self.water_grid)
            .with_boundary_grid(&self.wall_grid)
            .with_fluid_fields(&self.fluid)
            .with_coupling(&self.cpu, &self.soil_grid)
    }

    /// The coupling kernels of the given terms with their fields computed and the force
    /// accumulators cleared.
    fn coupling(
        &self,
        buoyancy: bool,
        adhesion: Option<adhesion::Adhesion>,
        drag: Option<seepage::Drag>,
    ) -> crate::GpuCoupling {
        let gpu = self.gpu;
        let mut c = crate::GpuCoupling::new(
            gpu,
            crate::CouplingStepConfig {
                water: self.water,
                params: self.params.clone(),
                drag,
                buoyancy,
                adhesion,
                gravity: gravity(),
            },
        )
        .unwrap();
        c.upload(gpu, &self.state, Vec3::zeros(), &self.memory0).unwrap();
        c.fields(gpu, &self.gpu_water, &self.gpu_soil).unwrap();
        self.gpu_water.clear_forces(gpu).unwrap();
        self.gpu_soil.clear_forces(gpu).unwrap();
        c
    }

    /// The forces one CPU term adds alone.
    fn cpu_forces(&self, f: impl Fn(&mut loam_base::Forces)) -> loam_base::Forces {
        let mut forces = loam_base::Forces::default();
        forces.reset(&self.state);
        f(&mut forces);
        forces
    }

    /// The device's forces against `reference`, within `tol` of the largest force.
    fn assert_forces_match(&self, what: &str, reference: &loam_base::Forces, tol: Real) {
        let (soil, _) = self.gpu_soil.read_forces(self.gpu).unwrap();
        let water_f = self.gpu_water.forces(self.gpu).unwrap();
        let (ew, es) = (
            worst_relative(&water_f, &reference.water),
            worst_relative(&soil, &reference.soil),
        );
        eprintln!("{what}: worst water/soil force error {ew:.1e}/{es:.1e} of the largest");
        assert!(
            reference.soil.iter().any(|f| f.norm() > 0.0),
            "{what}: the term must act"
        );
        assert!(
            ew <= tol && es <= tol,
            "{what}: GPU and CPU differ by {ew:.2e} (water) / {es:.2e} (soil)"
        );
    }
}

/// Fields: fractions and saturations within 1e-5, the mean velocity within 1e-5 of the largest
/// speed, the saturation memory within 1e-5.
#[test]
fn coupling_fields_match_cpu() {
    let Some(gpu) = gpu("coupling_fields_match_cpu") else {
        return;
    };
    let f = CouplingFixture::new(gpu);
    let c = f.coupling(false, None, None);
    let g = c.read_fields(gpu).unwrap();
    let cpu = &f.cpu;
    let close = |what: &str, a: &[Real], b: &[Real]| {
        assert_eq!(a.len(), b.len(), "{what}");
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, Real::max);
        eprintln!("{what}: worst difference {worst:.1e}");
        assert!(worst <= 1e-5, "{what}: GPU and CPU differ by {worst:.2e}");
    };
    close(
        "water solid fraction",
        &g.water_solid_fraction,
        &cpu.water_solid_fraction,
    );
    close("water porosity", &g.water_porosity, &cpu.water_porosity);
    close(
        "water displaced fraction",
        &g.water_displaced_fraction,
        &cpu.water_displaced_fraction,
    );
    close("soil water fraction", &g.soil_water_fraction, &cpu.soil_water_fraction);
    close("soil porosity", &g.soil_porosity, &cpu.soil_porosity);
    close("soil saturation", &g.soil_saturation, &cpu.soil_saturation);
    close(
        "soil wetted fraction",
        &g.soil_wetted_fraction,
        &cpu.soil_wetted_fraction,
    );
    close("saturation memory", &c.saturation_memory(gpu).unwrap(), &f.memory);
    let top = f.state.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let largest = cpu
        .soil_mean_water_velocity
        .iter()
        .map(|v| v.norm())
        .fold(0.0, Real::max);
    let dv = worst_relative(&g.soil_mean_water_velocity, &cpu.soil_mean_water_velocity) * largest / top;
    eprintln!("mean water velocity: worst difference {dv:.1e} of the largest speed");
    assert!(
        dv <= 1e-5,
        "mean water velocity differs by {dv:.2e} of the largest speed"
    );
}

/// `seepage.buoyancy` alone on both backends, within 1e-5 of its largest force.
#[test]
fn buoyancy_matches_cpu() {
    let Some(gpu) = gpu("buoyancy_matches_cpu") else {
        return;
    };
    let f = CouplingFixture::new(gpu);
    let buoyancy = seepage::BuoyancyParams {}.validate(&f.water).unwrap();
    let c = f.coupling(true, None, None);
    c.explicit_forces(gpu, &f.gpu_water, &f.gpu_soil).unwrap();
    let ctx = f.ctx();
    f.assert_forces_match(
        "buoyancy",
        &f.cpu_forces(|o| buoyancy.accumulate(&ctx, o).unwrap()),
        1e-5,
    );
}

/// `adhesion.akinci` with Γ(S) alone on both backends, within 2e-5 of its largest force.
#[test]
fn adhesion_matches_cpu() {
    let Some(gpu) = gpu("adhesion_matches_cpu") else {
        return;
    };
    let f = CouplingFixture::new(gpu);
    let adhesion = adhesion::AdhesionParams {
        beta_0: 1.0,
        beta_mc: 1.2,
        beta_sat: 0.3,
        optimum_saturation: 0.1,
    }
    .validate(&f.water)
    .unwrap();
    let c = f.coupling(false, Some(adhesion.clone()), None);
    c.explicit_forces(gpu, &f.gpu_water, &f.gpu_soil).unwrap();
    let ctx = f.ctx();
    f.assert_forces_match(
        "adhesion",
        &f.cpu_forces(|o| adhesion.accumulate(&ctx, o).unwrap()),
        2e-5,
    );
}

/// `seepage.drag` relaxed with the chosen step, at an explicit step (1e-5 s) and a stiff one
/// (0.1 s, relaxation factor well below 1), within 1e-5 of its largest force.
#[test]
fn drag_matches_cpu() {
    let Some(gpu) = gpu("drag_matches_cpu") else {
        return;
    };
    let f = CouplingFixture::new(gpu);
    let drag = seepage::DragParams {
        drag_coefficient: 0.05,
        by_body: Default::default(),
    }
    .validate(&f.water)
    .unwrap();
    let ctx = f.ctx();
    for dt in [1e-5, 0.1] {
        let c = f.coupling(false, None, Some(drag.clone()));
        c.drag(gpu, &f.gpu_water, &f.gpu_soil, dt).unwrap();
        let (on_water, on_soil) = drag.forces(&ctx, dt).unwrap();
        let reference = loam_base::Forces {
            water: on_water,
            soil: on_soil,
            soil_torque: Vec::new(),
        };
        f.assert_forces_match(&format!("drag, Δt = {dt} s"), &reference, 1e-5);
    }
}

/// A grain touched by more partners than the device keeps histories for is an error with the
/// numbers (here 26 grains squeezed around one), reported by the history check and by the
/// step's maxima; a pack within the slots is not.
#[test]
fn contact_slots_overflow_is_an_error() {
    let Some(gpu) = gpu("contact_slots_overflow_is_an_error") else {
        return;
    };
    let r = 0.001;
    let soil_material = dem_core::SoilMaterial::default().validate().unwrap();
    let contact = dem_core::ContactParams::default().validate(&soil_material).unwrap();
    let gravity = Vec3::new(0.0, 0.0, -9.81);
    for (spacing, overflow) in [(1.1 * r, true), (1.9 * r, false)] {
        let mut position = Vec::new();
        for i in -1..=1 {
            for j in -1..=1 {
                for k in -1..=1 {
                    position.push(Vec3::new(i as Real, j as Real, k as Real) * spacing);
                }
            }
        }
        let state = loam_base::State {
            soil: ParticleSet::at_rest(position, soil_material.grain_mass(r), r),
            ..loam_base::State::default()
        };
        let mut step = crate::GpuStep {
            soil: Some(
                crate::GpuSoil::new(
                    gpu,
                    crate::SoilStepConfig {
                        contact: Some(contact.clone()),
                        bridge: None,
                        gravity,
                    },
                )
                .unwrap(),
            ),
            ..Default::default()
        };
        step.upload(gpu, &state, &[]).unwrap();
        step.forces(gpu).unwrap();
        step.finish(gpu, 1e-6).unwrap();
        let maxima = step.forces(gpu).unwrap();
        let check = step.soil.as_ref().unwrap().check_history(gpu);
        if overflow {
            assert_eq!(maxima.most_contacts, 26, "the centre grain touches all 26");
            let e = check.unwrap_err().to_string();
            assert!(e.contains("26") && e.contains(&crate::CONTACT_SLOTS.to_string()), "{e}");
        } else {
            assert_eq!(maxima.most_contacts, 0, "counted only beyond the slots");
            check.unwrap();
        }
    }
}

/// The DFSPH solves' inputs on both sides: a jittered block on a floor against a wall, squeezed
/// by `squeeze` (so that the constant-density solve has work), with random velocities.
struct DfsphCase {
    water: sph_core::Water,
    set: ParticleSet,
    boundary: BoundarySet,
    density: Vec<Real>,
    lists: sph_core::dfsph::Neighbourhoods,
}

fn dfsph_case(squeeze: Real, speed: Real, rng: &mut Rng) -> DfsphCase {
    let r = 0.01;
    let (mut set, boundary) = water_on_floor(r, 12, 0.3, rng);
    for (x, v) in set.position.iter_mut().zip(set.velocity.iter_mut()) {
        *x *= squeeze;
        *v = Vec3::new(rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.8) * speed;
    }
    let water = WaterParams::new(r, 20.0).validate().unwrap();
    let support = water.kernel.support_radius();
    let (mut grid, mut bgrid) = (NeighborGrid::new(support), NeighborGrid::new(support));
    grid.rebuild(&set.position);
    bgrid.rebuild(&boundary.position);
    let mut fields = FluidFields::default();
    sph_core::density::update_fluid_fields(&water, &set, &grid, Some((&boundary, &bgrid)), None, &mut fields);
    let lists = sph_core::dfsph::Neighbourhoods::build(
        &water.kernel,
        &set.position,
        &set.mass,
        &grid,
        Some((&boundary, &bgrid)),
        water.rest_density,
    );
    DfsphCase {
        water,
        set,
        boundary,
        density: fields.density,
        lists,
    }
}

/// The case's water on the device: positions with masses, velocities, densities and both grids.
struct DfsphOnDevice {
    position: wgpu::Buffer,
    velocity: wgpu::Buffer,
    density: wgpu::Buffer,
    grid: GpuGrid,
    walls: GpuGrid,
}

impl DfsphOnDevice {
    fn new(gpu: &Gpu, case: &DfsphCase) -> Self {
        let kernels = GridKernels::new(gpu).unwrap();
        let support = case.water.kernel.support_radius();
        let mut plan = NeighborGrid::new(support);
        plan.plan(&case.set.position);
        let frame = plan.origin();
        let position = gpu
            .upload_positions("water", &pack_positions(&case.set.position, &case.set.mass, frame))
            .unwrap();
        let grid = GpuGrid::build(gpu, &kernels, &position, case.set.len(), &plan, frame).unwrap();
        let mut wall_plan = NeighborGrid::new(support);
        wall_plan.plan(&case.boundary.position);
        let wall_position = gpu
            .upload_positions(
                "walls",
                &pack_positions(&case.boundary.position, &case.boundary.volume, frame),
            )
            .unwrap();
        let walls = GpuGrid::build(gpu, &kernels, &wall_position, case.boundary.len(), &wall_plan, frame).unwrap();
        let velocity: Vec<[f32; 4]> = case
            .set
            .velocity
            .iter()
            .map(|v| [v.x as f32, v.y as f32, v.z as f32, 0.0])
            .collect();
        let density: Vec<f32> = case.density.iter().map(|d| *d as f32).collect();
        DfsphOnDevice {
            position,
            velocity: gpu.upload("velocity", &velocity).unwrap(),
            density: gpu.upload("density", &density).unwrap(),
            grid,
            walls,
        }
    }

    fn view<'a>(&'a self, case: &'a DfsphCase) -> crate::DeviceWater<'a> {
        crate::DeviceWater {
            water: &case.water,
            position: &self.position,
            velocity: &self.velocity,
            density: &self.density,
            particles: case.set.len(),
            grid: &self.grid,
            walls: Some(&self.walls),
        }
    }

    fn velocities(&self, gpu: &Gpu, n: usize) -> Vec<Vec3> {
        let v: Vec<[f32; 4]> = gpu.read_back("velocity", &self.velocity, n).unwrap();
        v.iter()
            .map(|v| Vec3::new(v[0].into(), v[1].into(), v[2].into()))
            .collect()
    }
}

/// The DFSPH factors and both solves with their warm starts on the GPU match
/// `sph_core::dfsph::PressureSolver` on the same input, two steps in a row (the second warm
/// started from the first), with a fixed number of iterations so that both take the same
/// ones: factors within 1e-5 relative, the velocities' changes within 1e-3 of the largest
/// change (f32 sums over ~40 neighbours, iterated), the errors within 1e-3 relative, the
/// warm-start memories within 1e-3 of their largest value.
#[test]
fn dfsph_solves_match_cpu() {
    use crate::{DfsphKernels, GpuPressureSolver, PressureSolve};
    use sph_core::dfsph::{PressureSolver, SolveSettings};
    let Some(gpu) = gpu("dfsph_solves_match_cpu") else {
        return;
    };
    let case = dfsph_case(0.99, 0.3, &mut Rng(21));
    let n = case.set.len();
    let settings = SolveSettings {
        density_tolerance: 0.0,
        divergence_tolerance: 0.0,
        min_density_iterations: 6,
        max_iterations: 6,
        warm_start: true,
    };
    let (dt, rho0) = (1e-3, case.water.rest_density);
    let device = DfsphOnDevice::new(gpu, &case);
    let kernels = DfsphKernels::new(gpu).unwrap();
    let mut on_gpu = GpuPressureSolver::new(1);
    on_gpu.prepare(gpu, &kernels, &device.view(&case)).unwrap();
    let mut cpu = PressureSolver::default();
    cpu.prepare(&case.lists, &case.density);
    let worst_factor = cpu
        .factors()
        .iter()
        .zip(on_gpu.factors(gpu).unwrap())
        .map(|(c, g)| (c - g).abs() / c.abs().max(1e-30))
        .fold(0.0, Real::max);
    assert!(
        worst_factor <= 1e-5,
        "factors: worst relative difference {worst_factor:.1e}"
    );
    let mut velocity = case.set.velocity.clone();
    for step in 0..2 {
        let before = velocity.clone();
        let cpu_div = cpu.solve_divergence(&case.lists, &case.density, &mut velocity, dt, rho0, &settings);
        let cpu_den = cpu.solve_density(&case.lists, &case.density, &mut velocity, dt, rho0, &settings);
        let view = device.view(&case);
        let gpu_div = on_gpu
            .solve(gpu, &kernels, &view, PressureSolve::Divergence, dt, &settings)
            .unwrap();
        let gpu_den = on_gpu
            .solve(gpu, &kernels, &view, PressureSolve::Density, dt, &settings)
            .unwrap();
        for (what, c, g) in [("divergence", cpu_div, gpu_div), ("density", cpu_den, gpu_den)] {
            assert_eq!(c.iterations, g.iterations, "step {step}, {what} solve: iterations");
            let rel = (c.error - g.error).abs() / c.error.max(1e-30);
            assert!(
                rel <= 1e-3,
                "step {step}, {what} solve: error {} on the GPU, {} on the CPU",
                g.error,
                c.error
            );
        }
        let gv = device.velocities(gpu, n);
        let change = velocity
            .iter()
            .zip(&before)
            .map(|(v, b)| (v - b).norm())
            .fold(0.0, Real::max);
        let worst = gv
            .iter()
            .zip(&velocity)
            .map(|(g, c)| (g - c).norm())
            .fold(0.0, Real::max);
        assert!(
            change > 1e-3,
            "step {step}: the solves changed the velocities by {change:.1e} m/s only"
        );
        assert!(
            worst <= 1e-3 * change,
            "step {step}: velocities differ by {worst:.2e} m/s, the solves changed them by {change:.2e} m/s"
        );
        let pressure = {
            let mut p = vec![0.0; n];
            cpu.pressure(&case.density, &mut p);
            p
        };
        let gpu_pressure = on_gpu.pressure(gpu, &case.density).unwrap();
        let top = pressure.iter().fold(0.0, |a: Real, p| a.max(p.abs()));
        let worst_p = pressure
            .iter()
            .zip(&gpu_pressure)
            .map(|(c, g)| (c - g).abs())
            .fold(0.0, Real::max);
        assert!(
            top > 0.0 && worst_p <= 1e-3 * top,
            "step {step}: pressure differs by {worst_p:.2e} Pa of {top:.2e} Pa"
        );
        eprintln!(
            "step {step}: {n} particles, iterations {}/{}, worst velocity difference {:.1e} of the change, pressure {:.1e} of its largest",
            gpu_div.iterations,
            gpu_den.iterations,
            worst / change,
            worst_p / top
        );
    }
}

/// With their tolerances the solves stop where the CPU's do when they check every iteration,
/// and within the checking interval after it when they check every 4: converged, at most 3
/// iterations more than the CPU, and with an error at most the CPU's.
#[test]
fn dfsph_convergence_is_checked_every_few_iterations() {
    use crate::{DfsphKernels, GpuPressureSolver, PressureSolve};
    use sph_core::dfsph::{PressureSolver, SolveSettings};
    let Some(gpu) = gpu("dfsph_convergence_is_checked_every_few_iterations") else {
        return;
    };
    let case = dfsph_case(0.985, 0.5, &mut Rng(5));
    let settings = SolveSettings::default();
    let (dt, rho0) = (2e-3, case.water.rest_density);
    let mut cpu = PressureSolver::default();
    cpu.prepare(&case.lists, &case.density);
    let mut velocity = case.set.velocity.clone();
    let cpu_div = cpu.solve_divergence(&case.lists, &case.density, &mut velocity, dt, rho0, &settings);
    let cpu_den = cpu.solve_density(&case.lists, &case.density, &mut velocity, dt, rho0, &settings);
    assert!(
        cpu_den.converged && cpu_den.iterations >= 4,
        "the case must take a few iterations: {cpu_den:?}"
    );
    let kernels = DfsphKernels::new(gpu).unwrap();
    for check_every in [1, 4] {
        let device = DfsphOnDevice::new(gpu, &case);
        let view = device.view(&case);
        let mut on_gpu = GpuPressureSolver::new(check_every);
        on_gpu.prepare(gpu, &kernels, &view).unwrap();
        let div = on_gpu
            .solve(gpu, &kernels, &view, PressureSolve::Divergence, dt, &settings)
            .unwrap();
        let den = on_gpu
            .solve(gpu, &kernels, &view, PressureSolve::Density, dt, &settings)
            .unwrap();
        for (what, c, g) in [("divergence", cpu_div, div), ("density", cpu_den, den)] {
            assert!(g.converged, "check every {check_every}, {what}: {g:?} (CPU {c:?})");
            if check_every == 1 {
                assert!(
                    g.iterations.abs_diff(c.iterations) <= 1,
                    "{what}: {} iterations on the GPU, {} on the CPU",
                    g.iterations,
                    c.iterations
                );
            } else {
                assert!(
                    g.iterations >= c.iterations.saturating_sub(1) && g.iterations < c.iterations + check_every,
                    "{what}, check every {check_every}: {} iterations on the GPU, {} on the CPU",
                    g.iterations,
                    c.iterations
                );
                assert!(
                    g.error <= c.error * 1.01 + 1e-12,
                    "{what}: error {} on the GPU, {} on the CPU",
                    g.error,
                    c.error
                );
            }
        }
        eprintln!(
            "check every {check_every}: divergence {} iterations (CPU {}), density {} (CPU {}), density error {:.2e} (CPU {:.2e})",
            div.iterations, cpu_div.iterations, den.iterations, cpu_den.iterations, den.error, cpu_den.error
        );
    }
}
