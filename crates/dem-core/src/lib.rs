//! DEM soil grains (paper §3.1, §4.4): pure contact formulas a downstream crate can use alone.
//! Units: SI (m, kg, N, Pa, s).
//!
//! * [`contact`]: effective radius, mass and modulus; the Hertz normal force
//!   (`F = 4/3 E* √R* δ^{3/2}`) and the paper's linear spring ([Hentz 2004], `K_N = E·2r1r2/(r1+r2)`);
//!   normal damping from a coefficient of restitution (ERRATA 10: exact for the linear spring,
//!   [Tsuji 1992] for Hertz); the tangential velocity `v_t = v − (v·n̂)n̂` (ERRATA 9) and
//!   the Coulomb cap `|F_t| ≤ |F_n| tan φ`; the analytic Hertz impact (δ_max, F_max, t_c);
//! * [`time_step`]: the Rayleigh step (paper eq. 18 with the shear modulus, ERRATA 12).
//!
//! * [`params`]: the soil material (`[soil]` in scenes) and the term's parameters;
//! * [`term`]: the contact term `"dem.contact"` over grain pairs and grain–boundary pairs, with
//!   the tangential spring history and the Rayleigh / contact-time bounds.

pub mod contact;
pub mod params;
pub mod term;
pub mod time_step;

pub use params::{ContactLaw, ContactParams, Soil, SoilMaterial};
pub use term::DemContact;
