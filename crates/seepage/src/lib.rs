//! Seepage flow through soil (paper §4.2). **Not implemented yet** (issue 5); this crate holds
//! no API.
//!
//! It will hold: water porosity (eq. 10) and grain porosity (eq. 11) with clamping (ERRATA 15);
//! the averaged water velocity around a grain (eq. 9); the drag on grains (eq. 12 as a force,
//! ERRATA 13) and its reaction on water (eq. 13 with the minus sign, ERRATA 14), integrated
//! stably when stiff (ERRATA 16); buoyancy (eq. 14–15, ERRATA 18); and the saturation of each
//! grain (ERRATA 8).
