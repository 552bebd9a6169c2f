//! Adhesion between water and soil (paper §4.3): water particles are drawn towards nearby grains
//! with the [Akinci 2013] adhesion spline, with a coefficient that follows the grain's
//! saturation on the composite Bézier curve `Γ(S)` of the capillary model (β_0, β_mc, β_sat).
//!
//! * [`spline`]: `A(r)`, zero outside `(h/2, h]` (pure formula);
//! * [`term`]: `"adhesion.akinci"`, the attractive force on water (eq. 16, ERRATA 20) and its
//!   reaction on grains (eq. 17 with the minus sign, ERRATA 22).

pub mod spline;
pub mod term;

pub use term::{Adhesion, AdhesionParams};
