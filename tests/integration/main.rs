//! The integration tests in one binary (each test binary links the whole harness with
//! faer, plotters and image: one link instead of fourteen). One module per subject;
//! `tests/resources.rs` stays a binary of its own (it measures the process's peak RSS,
//! which tests running beside it would move).
mod architecture;
mod cli;
mod common;
mod conformance;
mod datasets_real;
mod docs;
mod example_report;
mod external;
mod formats;
mod gpl;
mod invariance;
mod metrics_props;
mod report;
mod runner;
mod scripts;
mod synthetic;
