//! Capillary liquid bridges between soil grains (paper §3.2), as pure, documented functions a
//! downstream crate can use on its own, plus the term that applies them. Units: SI (m, N, N/m,
//! m³, rad).
//!
//! * [`rabinovich`]: the [Rabinovich 2005] surface and meniscus forces with the
//!   half-filling angle (paper eq. 1–5, corrected per ERRATA 1–3: `H` is the surface gap,
//!   `R` the Derjaguin radius, the factor 2 in eq. 2, the `H → 0` limit);
//! * [`rupture`]: the [Willett 2000] rupture distance (eq. 6, ERRATA 4);
//! * [`bezier`]: the composite quadratic Bézier coefficient `Γ(S)` (eq. 7, ERRATA 7), which
//!   the adhesion term reuses with its β values;
//! * [`willett`]: the [Willett 2000] closed-form force, a cross-check model;
//! * [`term`]: `"capillary.bridge"`, the attractive bridge force (eq. 7, ERRATA 5) on grain
//!   pairs and grain–boundary pairs within the rupture gap.

pub mod bezier;
pub mod rabinovich;
pub mod rupture;
pub mod term;
pub mod willett;

pub use term::{BridgeParams, CapillaryBridge};
