//! Where a result came from: the elocate version, the scenario file and the data CSV (each by
//! path and SHA-256 of its bytes), every `--set` override in order, and the effective settings
//! the run used (read from the validated [`Scenario`]). `summary.json` carries it under
//! `provenance`; the sweep table carries the version and the two digests per row.

use crate::error::InputError;
use crate::model::ObjectConductivity;
use crate::scenario::{Scenario, Search};
use serde::{Serialize, Serializer};
use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::io::Read;
use std::path::Path;

/// The version of this build of elocate.
pub const ELOCATE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The provenance of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// `CARGO_PKG_VERSION` of the elocate that ran.
    pub elocate_version: String,
    /// The scenario file.
    pub scenario: FileDigest,
    /// The input CSV; `None` for a simulated record.
    pub data: Option<FileDigest>,
    /// The `--set KEY=VALUE` overrides, in the order applied.
    pub overrides: Vec<String>,
    /// The effective settings, after the overrides.
    pub settings: Settings,
}

/// A file by path and content.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileDigest {
    /// The path as given (or as resolved against the scenario's folder).
    pub path: String,
    /// SHA-256 of its bytes, 64 lower-case hex digits.
    pub sha256: String,
}

impl FileDigest {
    /// Reads and hashes `path`.
    pub fn of(path: &Path) -> Result<Self, InputError> {
        Ok(Self {
            path: path.display().to_string(),
            sha256: file_sha256(path)?,
        })
    }
}

/// Values per state, serialized as a map in state order.
#[derive(Debug, Clone, PartialEq)]
pub struct StateValues(pub Vec<(&'static str, f64)>);

impl Serialize for StateValues {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.0.iter().map(|(k, v)| (*k, *v)))
    }
}

/// A conductivity: a number in S/m, or `"inf"` for a perfect conductor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Conductivity {
    /// γs (S/m).
    Finite(f64),
    /// `"inf"`.
    Named(&'static str),
}

/// The effective settings of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Settings {
    /// `scene`.
    pub scene: &'static str,
    /// `[filter]`.
    pub filter: FilterRecord,
    /// `[model]`.
    pub model: ModelRecord,
    /// `[medium]`.
    pub medium: MediumRecord,
    /// `[sensor]`.
    pub sensor: SensorRecord,
    /// `[object]`.
    pub object: ObjectRecord,
}

/// `[filter]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FilterRecord {
    /// The initial estimate of the states the scenario gives (under the bank the object's may
    /// be left out).
    pub initial: StateValues,
    /// Initial standard deviations.
    pub initial_sd: StateValues,
    /// Process noise per √s.
    pub process_sd: StateValues,
    /// Measurement noise per receiver (A).
    pub measurement_sd: Vec<f64>,
    /// α.
    pub alpha: f64,
    /// β.
    pub beta: f64,
    /// κ.
    pub kappa: f64,
    /// `"bank"` or `"off"`.
    pub search: &'static str,
    /// Filters in the bank, under `"bank"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bank_size: Option<usize>,
}

/// `[model]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelRecord {
    /// L.
    pub multipole_order: usize,
}

/// `[medium]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MediumRecord {
    /// γ (S/m).
    pub conductivity: f64,
}

/// `[sensor]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorRecord {
    /// U (V).
    pub voltage: f64,
    /// E0 first.
    pub electrodes: Vec<ElectrodeRecord>,
}

/// One electrode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ElectrodeRecord {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Radius (m).
    pub radius: f64,
}

/// `[object]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectRecord {
    /// γs.
    pub conductivity: Conductivity,
    /// The cube's side (m), scene `cube`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub side: Option<f64>,
}

impl Settings {
    /// The effective settings of a validated scenario.
    pub fn of(scenario: &Scenario) -> Self {
        let names = scenario.state_names();
        let table = |values: &[f64]| {
            StateValues(names.iter().copied().zip(values.iter().copied()).collect())
        };
        let f = &scenario.filter;
        let object = scenario.scene.object_states();
        let initial = StateValues(
            names
                .iter()
                .copied()
                .zip(f.initial.iter().copied())
                .enumerate()
                .filter(|(i, _)| f.object_initial || !object.contains(i))
                .map(|(_, pair)| pair)
                .collect(),
        );
        let (search, bank_size) = match f.search {
            Search::Bank { size } => ("bank", Some(size)),
            Search::Off => ("off", None),
        };
        Self {
            scene: scenario.scene.name(),
            filter: FilterRecord {
                initial,
                initial_sd: table(&f.initial_sd),
                process_sd: table(&f.process_sd),
                measurement_sd: f.measurement_sd.clone(),
                alpha: f.alpha,
                beta: f.beta,
                kappa: f.kappa,
                search,
                bank_size,
            },
            model: ModelRecord {
                multipole_order: scenario.multipole_order,
            },
            medium: MediumRecord {
                conductivity: scenario.medium_conductivity,
            },
            sensor: SensorRecord {
                voltage: scenario.voltage,
                electrodes: scenario
                    .electrodes
                    .iter()
                    .map(|e| ElectrodeRecord {
                        x: e.position.x,
                        y: e.position.y,
                        radius: e.radius,
                    })
                    .collect(),
            },
            object: ObjectRecord {
                conductivity: match scenario.object_conductivity {
                    ObjectConductivity::Finite(g) => Conductivity::Finite(g),
                    ObjectConductivity::Perfect => Conductivity::Named("inf"),
                },
                side: scenario.side,
            },
        }
    }
}

impl Provenance {
    /// The provenance of a run of `scenario` (loaded with `overrides`) on the CSV `data`, or on
    /// a simulated record without it; reads and hashes both files.
    pub fn of(
        scenario: &Scenario,
        data: Option<&Path>,
        overrides: &[String],
    ) -> Result<Self, InputError> {
        Ok(Self::new(
            scenario,
            FileDigest::of(&scenario.path)?,
            data.map(FileDigest::of).transpose()?,
            overrides,
        ))
    }

    /// The provenance from digests already made.
    pub fn new(
        scenario: &Scenario,
        scenario_file: FileDigest,
        data: Option<FileDigest>,
        overrides: &[String],
    ) -> Self {
        Self {
            elocate_version: ELOCATE_VERSION.to_string(),
            scenario: scenario_file,
            data,
            overrides: overrides.to_vec(),
            settings: Settings::of(scenario),
        }
    }

    /// As a JSON object (the `provenance` block of `summary.json`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// As Markdown, for a text document in the recording: the version, the files with their
    /// digests, the overrides, and the settings as JSON.
    pub fn to_markdown(&self) -> String {
        let mut out = String::from("# Provenance\n\n");
        let _ = writeln!(out, "- elocate {}", self.elocate_version);
        let _ = writeln!(
            out,
            "- scenario `{}` (SHA-256 `{}`)",
            self.scenario.path, self.scenario.sha256
        );
        match &self.data {
            Some(data) => {
                let _ = writeln!(out, "- data `{}` (SHA-256 `{}`)", data.path, data.sha256);
            }
            None => out.push_str("- data: simulated\n"),
        }
        if self.overrides.is_empty() {
            out.push_str("- no `--set` overrides\n");
        } else {
            out.push_str("- overrides, in order:");
            for o in &self.overrides {
                let _ = write!(out, " `--set {o}`");
            }
            out.push('\n');
        }
        let settings = serde_json::to_string_pretty(&self.settings).unwrap_or_default();
        let _ = write!(out, "\n## Effective settings\n\n```json\n{settings}\n```\n");
        out
    }
}

/// SHA-256 of `bytes` as 64 lower-case hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// SHA-256 of the file `path`, read in blocks (memory does not grow with its size).
pub fn file_sha256(path: &Path) -> Result<String, InputError> {
    let read_error = |source| InputError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(read_error)?;
    let mut hasher = Sha256::new();
    let mut block = vec![0u8; 1 << 16];
    loop {
        match file.read(&mut block) {
            Ok(0) => break,
            Ok(n) => hasher.update(&block[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(read_error(e)),
        }
    }
    Ok(hex(&hasher.finalize()))
}

fn hex(digest: &[u8]) -> String {
    digest.iter().fold(String::with_capacity(64), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_known_text() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn settings_and_overrides_of_a_scenario() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sphere.toml");
        let overrides = vec![
            "filter.alpha=0.5".to_string(),
            "filter.search=off".to_string(),
        ];
        let scenario = Scenario::load(&path, &overrides).unwrap();
        let data = scenario.data.clone();
        let p = Provenance::of(&scenario, data.as_deref(), &overrides).unwrap();
        assert_eq!(p.elocate_version, ELOCATE_VERSION);
        assert_eq!(
            p.scenario.sha256,
            sha256_hex(&std::fs::read(&path).unwrap())
        );
        let json = p.to_json();
        assert_eq!(json["overrides"][1], "filter.search=off");
        assert_eq!(json["settings"]["filter"]["alpha"], 0.5);
        assert_eq!(json["settings"]["filter"]["search"], "off");
        assert_eq!(json["settings"]["filter"]["initial"]["theta"], 0.494);
        assert_eq!(json["settings"]["model"]["multipole_order"], 1);
        assert_eq!(
            json["settings"]["sensor"]["electrodes"][3]["radius"],
            0.0089
        );
        assert_eq!(json["settings"]["object"]["conductivity"], 0.0);
        let markdown = p.to_markdown();
        assert!(markdown.contains(&p.data.as_ref().unwrap().sha256));
        assert!(markdown.contains("`--set filter.alpha=0.5` `--set filter.search=off`"));
    }
}
