//! Adhesion between water and soil (paper §4.3). **Not implemented yet** (issue 5); this crate
//! holds no API.
//!
//! It will hold the Akinci et al. 2013 spline `A(r)` (zero outside `(h/2, h]`), the attractive
//! water→soil force (eq. 16, ERRATA 20) and its reaction on grains (eq. 17 with the minus sign,
//! ERRATA 14), with the coefficient `Γ(S)` from `β_0, β_mc, β_sat`.
