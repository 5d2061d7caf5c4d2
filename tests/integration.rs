//! The integration tests, one binary: each file of `tests/` beside this one is a module here,
//! so that the suite links the library and its dependencies once instead of two dozen times
//! (each test binary weighed about 200 MB, and a clean `cargo test` filled 5.5 GB of `target/`).
//! `allocations.rs` stays a binary of its own, because its counting allocator would count every
//! other test's allocations too.

mod common;

mod bank;
mod bem;
mod calibrate;
mod cli_run;
mod cli_validation;
mod conformance;
mod contrast;
mod filterpy_reference;
mod missing;
mod model_properties;
mod plots;
mod reconstruction;
mod recording;
mod refine;
mod regression;
mod robustness;
mod scenes;
mod simulate;
mod smoother;
mod streaming;
mod sweep;
mod ukf;
