//! The sinks of a run, all fed by the same [`crate::run::StepRecord`]s: `estimates.csv`,
//! `summary.json`, the Rerun recording and the SVG figures, plus the simulator's input CSV.
//! Files are staged under temporary names and renamed only when everything succeeded.

pub mod atomic;
pub mod csv_files;
pub mod drawing;
pub mod plots;
pub mod recording;
pub mod stream;
pub mod summary;

pub use atomic::StagedFiles;
pub use csv_files::{EstimatesWriter, estimates_csv, experiment_csv};
pub use summary::Summary;
