//! elocate: offline reconstruction of small objects (and walls) from active electrolocation
//! recordings with an unscented Kalman filter, after Lebastard et al., *Localization of small
//! objects with electric sense based on Kalman filter*.

#[macro_use]
pub mod dispatch;
pub mod bank;
pub mod calibrate;
pub mod compare;
pub mod error;
pub mod experiment;
pub mod filter;
pub mod model;
pub mod output;
pub mod pipeline;
pub mod provenance;
pub mod refine;
pub mod run;
pub mod scenario;
pub mod scene;
pub mod simulate;
pub mod sweep;
pub mod world;

pub use error::{Error, InputError, Location};
