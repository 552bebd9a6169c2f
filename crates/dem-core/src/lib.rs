//! DEM soil grains (paper §3.1, §4.4). **Not implemented yet** (issue 4); this crate holds no API.
//!
//! It will hold, in three layers (pure formulas, validated parameters, the term loop):
//! * normal contact: the paper's linear spring (Hentz 2004, `K_N` from Young's modulus) and Hertz
//!   (`F ∝ δ^{3/2}`, effective modulus and radius), selectable per material;
//! * normal damping from a coefficient of restitution (ERRATA 10);
//! * tangential force `v_t = v_rel - (v_rel·n̂) n̂` with the Coulomb cap `|F_t| ≤ |F_n| tan φ` (ERRATA 9);
//! * grain–boundary contact treating boundary particles as grains (paper §4.4);
//! * the Rayleigh time step (paper eq. 18, with the shear modulus, ERRATA 12) as a solver bound.
