//! The raw serde image of a scenario TOML (SPEC §5): every table denies unknown keys and every
//! value that a later rule checks keeps its span, so that errors can name line and column.

use crate::scene::SceneKind;
use serde::Deserialize;
use std::collections::BTreeMap;
use toml::Spanned;

/// A table of per-state numbers, such as `initial = { d = 0.146, theta = 0.494, a = 0.0105 }`.
pub type StateTable = Spanned<BTreeMap<Spanned<String>, Spanned<f64>>>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub scene: Spanned<SceneKind>,
    pub data: Option<Spanned<String>>,
    pub medium: MediumFile,
    pub sensor: SensorFile,
    #[serde(default)]
    pub object: Option<Spanned<ObjectFile>>,
    #[serde(default)]
    pub model: Option<ModelFile>,
    pub filter: FilterFile,
    #[serde(default)]
    pub truth: Option<TruthFile>,
    #[serde(default)]
    pub simulate: Option<Spanned<SimulateFile>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediumFile {
    pub conductivity: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFile {
    pub voltage: Spanned<f64>,
    pub electrodes: Spanned<Vec<Spanned<ElectrodeFile>>>,
    #[serde(default)]
    pub gains: Option<Spanned<Vec<f64>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElectrodeFile {
    pub x: Spanned<f64>,
    #[serde(default)]
    pub y: Option<Spanned<f64>>,
    pub radius: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectFile {
    pub conductivity: Spanned<ConductivityFile>,
    #[serde(default)]
    pub side: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    pub multipole_order: Spanned<i64>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum MeasurementSdFile {
    One(f64),
    PerReceiver(Vec<f64>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterFile {
    #[serde(default)]
    pub initial: Option<StateTable>,
    pub initial_sd: StateTable,
    pub process_sd: StateTable,
    pub measurement_sd: Spanned<MeasurementSdFile>,
    #[serde(default)]
    pub alpha: Option<Spanned<f64>>,
    #[serde(default)]
    pub beta: Option<Spanned<f64>>,
    #[serde(default)]
    pub kappa: Option<Spanned<f64>>,
    #[serde(default)]
    pub search: Option<Spanned<SearchFile>>,
    #[serde(default)]
    pub bank_size: Option<Spanned<i64>>,
}

/// `object.conductivity`: a number (S/m, `inf` for a perfect conductor) or `"estimate"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ConductivityFile {
    Value(f64),
    Word(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SearchFile {
    Bank,
    Off,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthFile {
    pub initial: StateTable,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateFile {
    pub dt: Spanned<f64>,
    #[serde(default)]
    pub noise_sd: Option<Spanned<f64>>,
    #[serde(default)]
    pub seed: Option<Spanned<u64>>,
    pub segments: Spanned<Vec<Spanned<SegmentFile>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentFile {
    pub duration: Spanned<f64>,
    pub v: Spanned<f64>,
    pub omega: Spanned<f64>,
}
