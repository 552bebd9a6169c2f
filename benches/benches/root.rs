//! Criterion benchmarks of one DEM step of a settling soil block (`dem.step`, 20k/80k/300k
//! grains) and of one WCSPH step of a 3D dam break (about 30k, 120k, 500k water
//! particles; `BENCH_QUICK=1`: 5k, 20k), and of its stages apart: neighbour search, density,
//! forces, integration. Throughput is in water particles, so criterion's "elem/s" is
//! particle-steps per second.

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use loam_base::{Forces, NeighborGrid, StepContext, Term, Vec3};
use sph_core::{AkinciBoundaryParams, WaterParams, WcsphParams};
use std::hint::black_box;

fn label(n: usize) -> String {
    if n >= 1000 {
        format!("{}k", n / 1000)
    } else {
        n.to_string()
    }
}

fn wcsph_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("sph.wcsph_step");
    group.sample_size(10);
    for n in benches::sizes() {
        let (mut solver, mut state) = benches::dam_break(n, 10);
        group.throughput(Throughput::Elements(state.water.len() as u64));
        group.bench_function(BenchmarkId::from_parameter(label(n)), |b| {
            b.iter(|| solver.step(&mut state).expect("stable"))
        });
        // Per-stage time per step over the steps criterion ran, from the solver's own timers.
        let s = solver.stats();
        let stages: Vec<String> = s
            .stage_seconds
            .iter()
            .map(|(k, v)| format!("{k} {:.2} ms", v / s.steps as f64 * 1e3))
            .collect();
        println!(
            "sph.wcsph_step/{}: {} water particles, per step: {}",
            label(n),
            state.water.len(),
            stages.join(", ")
        );
    }
    group.finish();
}

fn stages(c: &mut Criterion) {
    let mut group = c.benchmark_group("sph.stages");
    group.sample_size(10);
    for n in benches::sizes() {
        let (solver, state) = benches::dam_break(n, 10);
        let water = WaterParams::new(benches::PARTICLE_RADIUS, solver.water().unwrap().speed_of_sound)
            .validate()
            .unwrap();
        let support = water.kernel.support_radius();
        let mut grid = NeighborGrid::new(support);
        let mut boundary_grid = NeighborGrid::new(support);
        boundary_grid.rebuild(&state.boundary.position);
        let elems = Throughput::Elements(state.water.len() as u64);
        group.throughput(elems);
        let id = label(n);
        group.bench_function(BenchmarkId::new("neighbour_search", &id), |b| {
            b.iter(|| grid.rebuild(black_box(&state.water.position)))
        });
        grid.rebuild(&state.water.position);
        let mut fields = loam_base::term::FluidFields::default();
        group.bench_function(BenchmarkId::new("density", &id), |b| {
            b.iter(|| {
                sph_core::density::update_fluid_fields(
                    &water,
                    &state.water,
                    &grid,
                    Some((&state.boundary, &boundary_grid)),
                    None,
                    &mut fields,
                )
            })
        });
        let wcsph = WcsphParams::default().validate(&water).unwrap();
        let akinci = AkinciBoundaryParams { friction: 0.0 }.validate(&water).unwrap();
        let ctx = StepContext::new(&state, Vec3::new(0.0, 0.0, -9.81))
            .with_water_grid(&grid)
            .with_boundary_grid(&boundary_grid)
            .with_fluid_fields(&fields);
        let mut forces = Forces::default();
        group.bench_function(BenchmarkId::new("forces", &id), |b| {
            b.iter(|| {
                forces.reset(&state);
                wcsph.accumulate(&ctx, &mut forces).unwrap();
                akinci.accumulate(&ctx, &mut forces).unwrap();
            })
        });
        group.bench_function(BenchmarkId::new("integrate", &id), |b| {
            b.iter_batched_ref(
                || state.water.clone(),
                |w| solver::integrate(w, &forces.water, Vec3::new(0.0, 0.0, -9.81), benches::FIXED_DT),
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

/// One solver step of the settling soil block (dem.contact + capillary.bridge, neighbour search,
/// bounds, integration) at about 20k, 80k, 300k grains; throughput in grains, so `elem/s` is
/// grain-steps per second. Prints the solver's own time per term and stage.
fn dem_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("dem.step");
    group.sample_size(10);
    for n in benches::dem_sizes() {
        let (mut solver, mut state) = benches::soil_box(n, true, 20);
        group.throughput(Throughput::Elements(state.soil.len() as u64));
        group.bench_function(BenchmarkId::from_parameter(label(n)), |b| {
            b.iter(|| solver.step(&mut state).expect("stable"))
        });
        let s = solver.stats();
        let per = |m: &std::collections::BTreeMap<String, f64>| {
            m.iter()
                .map(|(k, v)| format!("{k} {:.2} ms", v / s.steps as f64 * 1e3))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "dem.step/{}: {} grains, per step: terms {}; stages {}",
            label(n),
            state.soil.len(),
            per(&s.term_seconds),
            per(&s.stage_seconds)
        );
    }
    group.finish();
}

/// One solver step of the coupled tank (SPH + DEM + seepage + capillary + adhesion) at about
/// 100k, 500k and 1.4M moving particles; throughput in moving particles (`elem/s` =
/// particle-steps per second). Prints each term's and stage's share of the step.
fn coupled_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("coupled.step");
    group.sample_size(10);
    for n in benches::coupled_sizes() {
        let (mut solver, mut state) = benches::coupled_tank(n, 3);
        let moving = state.water.len() + state.soil.len();
        group.throughput(Throughput::Elements(moving as u64));
        group.bench_function(BenchmarkId::from_parameter(label(n)), |b| {
            b.iter(|| solver.step(&mut state).expect("stable"))
        });
        let s = solver.stats();
        let total: f64 = s.stage_seconds.values().sum();
        let share = |m: &std::collections::BTreeMap<String, f64>| {
            m.iter()
                .map(|(k, v)| format!("{k} {:.1} ms ({:.0} %)", v / s.steps as f64 * 1e3, 100.0 * v / total))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "coupled.step/{}: {} water, {} grains, {} boundary; per step: terms {}; stages {}",
            label(n),
            state.water.len(),
            state.soil.len(),
            state.boundary.len(),
            share(&s.term_seconds),
            share(&s.stage_seconds)
        );
    }
    group.finish();
}

criterion_group!(all, wcsph_step, stages, dem_step, coupled_step);
criterion_main!(all);
