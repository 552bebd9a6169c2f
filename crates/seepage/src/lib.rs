//! Seepage flow through soil (paper §4.2): water and soil grains exchange momentum through a
//! porosity-dependent drag and a buoyancy, and each grain gets a saturation from the water around
//! it. Units: SI (m, s, kg, N, Pa).
//!
//! * [`formulas`]: the pure formulas — porosity (eq. 10, clamped per ERRATA 15), saturation
//!   (ERRATA 8), the drag coefficient of a grain (eq. 12 as a force, ERRATA 13), the exponential
//!   relaxation factor that keeps the stiff drag stable (ERRATA 16), grain volume;
//! * [`fields`]: the per-step coupling pre-pass — `n_i` (eq. 10), `n_k` (eq. 11), `v̄_k` (eq. 9)
//!   and `S_k`, shared by every coupling term and the capillary bridge;
//! * [`term`]: `"seepage.drag"` (eq. 12–13 with ERRATA 13, 14, 16) and `"seepage.buoyancy"`
//!   (eq. 14–15, ERRATA 18).
//!
//! **Water in pores (ERRATA 19).** The SPH density of a water particle counts water (and
//! boundary) neighbours only. loam's default ([`PorePressure::Superficial`], as the authors'
//! code) feeds it to the equation of state unchanged: water keeps its free-water density among
//! grains, i.e. it overlaps them, and the pressure stays the free-water pressure. To keep that
//! consistent, the buoyancy term removes the weight of the grain share `1 − n_i` of each water
//! particle; with the grains' buoyancy `−V_k ∇p` and its reaction, the water feels
//! `n (ρ_0 g − ∇p)` per volume: a saturated bed at rest is hydrostatic, `p = ρ_0 g (H − z)`
//! through the bed, with no spurious seepage (validated by `seepage_saturated_bed_at_rest`).
//! What it costs: the inertia of water in soil is that of free water, and a soil body soaks up
//! water as if its grains were not there. [`PorePressure::Intrinsic`] (EOS on `ρ_i / n_i`) is
//! the textbook alternative; it is experimental here (see its docs for the measured noise).
//!
//! **Limitation (ERRATA 17).** The drag `∝ (1 − n)²/n` vanishes as `n → 1`: an isolated grain
//! in open water feels only buoyancy and gravity and has no terminal velocity.

pub mod fields;
#[cfg(any(test, feature = "fixture"))]
pub mod fixture;
pub mod formulas;
pub mod term;

pub use fields::{CouplingParams, PorePressure, update_coupling_fields};
pub use term::{Buoyancy, BuoyancyParams, Drag, DragParams, DragRelaxation};
