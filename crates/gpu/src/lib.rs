//! GPU versions of loam's terms through wgpu (WGSL). **Not implemented yet** (issue 6); this
//! crate holds no API and does not depend on wgpu yet.
//!
//! It will hold one WGSL kernel per term (neighbour search with atomics and a prefix sum, SPH
//! density and WCSPH forces, Akinci boundaries, DEM contact, capillary, seepage, adhesion,
//! integration and the time-step reductions), each the twin of its Rust formula, with parity
//! tests against the CPU terms that run on Mesa lavapipe in CI.
