//! loam's integration tests: one binary, one module per topic.

mod solver_core;
mod stability;
