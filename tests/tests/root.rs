//! loam's integration tests: one binary, one module per topic.

mod cli;
mod coupling;
mod decomposition;
mod dfsph;
mod distributed;
#[cfg(feature = "gpu")]
mod gpu_backend;
mod scenes;
mod soil;
mod soil_substeps;
mod solver_core;
mod stability;
mod watchdog;
