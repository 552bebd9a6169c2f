//! Capillary bridge between soil grains (paper §3.2). **Not implemented yet** (issue 4); this
//! crate holds no API.
//!
//! It will hold pure, documented functions usable on their own:
//! * the Rabinovich et al. 2005 meniscus and surface terms with the half-filling angle
//!   (paper eq. 1–5, corrected per ERRATA 1–3: `H` is the surface gap, the factor 2 in eq. 2,
//!   the `H → 0` limit);
//! * the Willett et al. 2000 rupture distance (eq. 6, ERRATA 4);
//! * the composite quadratic Bézier coefficient `Γ(S)` (eq. 7, ERRATA 7);
//!
//! and the term that applies the attractive bridge force to grain pairs (ERRATA 5).
