//! SPH water (paper §4.1 and §4.4): weakly compressible SPH after [Becker 2007], or
//! incompressible divergence-free SPH after [Bender 2017], with [Akinci 2012] boundary particles.
//!
//! Layers, as in every loam term crate:
//! * pure formulas: [`kernel`] (cubic spline, support radius 4 × particle radius),
//!   [`eos`] (Tait equation), [`viscosity`] (Monaghan artificial viscosity),
//!   [`time_step`] (paper eq. 19, CFL, viscous bound);
//! * validated parameters: [`WaterMaterial`] and [`WaterParams`] → [`Water`], [`WcsphParams`], [`DfsphParams`],
//!   [`AkinciBoundaryParams`];
//! * the loops: [`density`] (the density/pressure pre-pass), [`dfsph`] (the constant-density and
//!   divergence-free solves of [Bender 2017] on neighbour lists built once per step), the terms
//!   [`Wcsph`] (`"sph.wcsph"`, pressure and viscosity between water particles) or [`Dfsph`]
//!   (`"sph.dfsph"`, the solves as a pressure projection and laminar viscosity), and the term [`AkinciBoundary`]
//!   (`"sph.akinci_boundary"`, pressure and friction from boundary particles).
//!
//! Units: SI (m, s, kg, N, Pa).

pub mod akinci;
pub mod density;
pub mod dfsph;
pub mod dfsph_term;
pub mod eos;
pub mod kernel;
pub mod params;
pub mod time_step;
pub mod viscosity;
pub mod wcsph;

pub use akinci::{AkinciBoundary, AkinciBoundaryParams};
pub use dfsph_term::{Dfsph, DfsphParams, OnIterationLimit};
pub use kernel::CubicSpline;
pub use params::{Water, WaterMaterial, WaterParams};
pub use wcsph::{Wcsph, WcsphParams};
