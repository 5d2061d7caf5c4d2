//! Scenario files (SPEC §5): strict parsing with spans, `--set` overrides, and validation into a
//! [`Scenario`]. Every rule broken is an [`InputError`] naming the file, line and column.

mod file;
mod source;

pub use source::ScenarioSource;

use crate::error::{InputError, Location};
use crate::filter::{SigmaWeights, Ukf};
use crate::model::{Electrode, MeasurementModel, ObjectConductivity, Probe};
use crate::scene::{Body, Scene, domain};
use file::{MeasurementSdFile, ScenarioFile, StateTable};
use nalgebra::{SMatrix, SVector};
use serde::Deserialize;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

pub use crate::model::MAX_RECEIVERS;

/// Most rows `elocate simulate` writes (10⁷ rows is about 2 GB of CSV).
pub const MAX_SIMULATED_ROWS: usize = 10_000_000;

/// Dipole-equivalent sphere radius of an insulating cube, per unit side: a = 0.6389 L, from the
/// polarizability −1.6384 L³ (Helsing & Perfekt 2013).
pub const CUBE_EQUIVALENT_INSULATING: f64 = 0.6389;
/// The same for a perfectly conducting cube: a = 0.6619 L.
pub const CUBE_EQUIVALENT_CONDUCTING: f64 = 0.6619;

/// Defaults of the contrast χ when it is estimated: `initial`, `initial_sd`, `process_sd`.
pub const DEFAULT_CHI: (f64, f64, f64) = (0.0, 0.5, 0.0);

/// Default number of filters in the bank of hypotheses.
pub const DEFAULT_BANK_SIZE: usize = 8;
/// Most filters in the bank.
pub const MAX_BANK_SIZE: usize = 64;

/// How the filter finds its first estimate (SPEC §8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// A bank of `size` filters scored by the whole record's log-likelihood.
    Bank {
        /// Filters run side by side: the scenario's initial, its mirror, and grid cells.
        size: usize,
    },
    /// The single filter from `initial` (the paper's method).
    Off,
}

/// The filter's settings (SPEC §4), states in the scene's order.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterSettings {
    /// Initial estimate x₀. Without an object initial (`object_initial` false) its object
    /// states hold a placeholder (d = 1 m ahead, a = 1 cm) that only the bank's grid replaces.
    pub initial: Vec<f64>,
    /// Whether the scenario gave the object's initial estimate.
    pub object_initial: bool,
    /// How the first estimate is found.
    pub search: Search,
    /// Initial standard deviations (P₀ = diag(sd²)).
    pub initial_sd: Vec<f64>,
    /// Process noise q per √s (Q_k = diag(q²) Δt_k).
    pub process_sd: Vec<f64>,
    /// Measurement noise σ per receiver (A).
    pub measurement_sd: Vec<f64>,
    /// Sigma-point spread α.
    pub alpha: f64,
    /// Prior-knowledge parameter β.
    pub beta: f64,
    /// Secondary scaling κ.
    pub kappa: f64,
}

impl FilterSettings {
    /// The UKF these settings start: x₀ = `initial`, P₀ = diag(`initial_sd`²),
    /// Rm = diag(`measurement_sd`²) and the sigma weights of (α, β, κ). N and M must be the
    /// scene's state count and the probe's receiver count, as they are for a validated scenario.
    pub fn ukf<const N: usize, const M: usize>(&self) -> Ukf<N, M> {
        let squares = |values: &[f64]| values.iter().map(|v| v * v).collect::<Vec<_>>();
        Ukf::new(
            SVector::from_column_slice(&self.initial),
            SMatrix::from_diagonal(&SVector::from_column_slice(&squares(&self.initial_sd))),
            SigmaWeights::new(N, self.alpha, self.beta, self.kappa),
            SMatrix::from_diagonal(&SVector::from_column_slice(&squares(&self.measurement_sd))),
        )
    }

    /// The process noise q per √s as a vector (Q_k = diag(q²) Δt_k).
    pub fn process_sd<const N: usize>(&self) -> SVector<f64, N> {
        SVector::from_column_slice(&self.process_sd)
    }
}

/// One constant-control segment of a simulated path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Duration (s).
    pub duration: f64,
    /// Forward speed V (m/s).
    pub v: f64,
    /// Yaw rate ω (rad/s).
    pub omega: f64,
}

/// The `[simulate]` block.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulateSettings {
    /// Row spacing Δt (s).
    pub dt: f64,
    /// Gaussian current noise (A).
    pub noise_sd: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// The path.
    pub segments: Vec<Segment>,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The scenario file.
    pub path: PathBuf,
    /// Which scene: its definition, with the contrast χ among its states when
    /// `estimate_contrast`.
    pub scene: &'static Scene,
    /// The input CSV named by `data`, resolved against the scenario's folder.
    pub data: Option<PathBuf>,
    /// Water conductivity γ (S/m).
    pub medium_conductivity: f64,
    /// Emitter voltage U (V).
    pub voltage: f64,
    /// Electrodes, E0 first.
    pub electrodes: Vec<Electrode>,
    /// Per-receiver gains (`[sensor] gains`, default 1): predicted currents are multiplied by them.
    pub gains: Vec<f64>,
    /// Object conductivity γs (unused when `estimate_contrast`).
    pub object_conductivity: ObjectConductivity,
    /// Whether the object's contrast χ is a state (`object.conductivity = "estimate"`).
    pub estimate_contrast: bool,
    /// Cube side (scene `cube`).
    pub side: Option<f64>,
    /// Multipole order L.
    pub multipole_order: usize,
    /// Filter settings.
    pub filter: FilterSettings,
    /// True initial state, if known.
    pub truth: Option<Vec<f64>>,
    /// Simulation settings, if any.
    pub simulate: Option<SimulateSettings>,
}

impl Scenario {
    /// Reads and validates a scenario file with `--set` overrides.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, text, overrides)
    }

    /// Validates the text of a scenario file named `path`.
    pub fn parse(path: &Path, text: String, overrides: &[String]) -> Result<Self, InputError> {
        let source = ScenarioSource::new(path, text, overrides)?;
        let document = source.document()?;
        let raw = ScenarioFile::deserialize(toml::de::Deserializer::from(document))
            .map_err(|e| InputError::at(source.locate(e.span()), source::toml_message(&e)))?;
        Validator { source: &source }.scenario(raw)
    }

    /// Number of receivers m.
    pub fn receivers(&self) -> usize {
        self.electrodes.len() - 1
    }

    /// The state names of the scene.
    pub fn state_names(&self) -> &'static [&'static str] {
        self.scene.names
    }

    /// The file stem, naming the default output folder `out/<stem>/`.
    pub fn stem(&self) -> String {
        stem_of(&self.path)
    }

    /// The probe, for a receiver count fixed at compile time.
    pub fn probe<const M: usize>(&self) -> Option<Probe<M>> {
        Probe::from_slice(&self.electrodes)
    }

    /// The measurement model of SPEC §2 for this scenario's probe, medium, object and order;
    /// an error if the probe does not have M receivers.
    pub fn measurement_model<const M: usize>(&self) -> Result<MeasurementModel<M>, InputError> {
        let probe = self.probe::<M>().ok_or_else(|| {
            InputError::at(
                Location::WholeFile(self.path.clone()),
                format!("the probe has {} receivers, not {M}", self.receivers()),
            )
        })?;
        Ok(MeasurementModel::new(
            probe,
            self.medium_conductivity,
            self.voltage,
            self.object_conductivity,
            self.multipole_order,
        )
        .with_gains(SVector::from_column_slice(&self.gains)))
    }
}

/// The stem of a scenario file's name (`scenario` if it has none): its default output folder is
/// `out/<stem>/`.
pub fn stem_of(path: &Path) -> String {
    path.file_stem()
        .map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned())
}

/// The equivalent sphere radius of a cube of side `side`, where it is known.
pub fn cube_equivalent_radius(side: f64, conductivity: ObjectConductivity) -> Option<f64> {
    match conductivity {
        ObjectConductivity::Finite(0.0) => Some(CUBE_EQUIVALENT_INSULATING * side),
        ObjectConductivity::Perfect => Some(CUBE_EQUIVALENT_CONDUCTING * side),
        ObjectConductivity::Finite(_) => None,
    }
}

struct Validator<'a> {
    source: &'a ScenarioSource,
}

impl Validator<'_> {
    fn err(&self, span: Range<usize>, message: impl Into<String>) -> InputError {
        self.source.error(span, message)
    }

    fn finite(&self, value: &Spanned<f64>, what: &str) -> Result<f64, InputError> {
        let v = *value.get_ref();
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(
                value.span(),
                format!("{what} must be a finite number, got {v}"),
            ))
        }
    }

    fn positive(&self, value: &Spanned<f64>, what: &str) -> Result<f64, InputError> {
        let v = *value.get_ref();
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(
                value.span(),
                format!("{what} must be positive and finite, got {v}"),
            ))
        }
    }

    fn scenario(&self, raw: ScenarioFile) -> Result<Scenario, InputError> {
        let kind = *raw.scene.get_ref();
        let body = kind.scene(false).body;
        let medium_conductivity = self.positive(&raw.medium.conductivity, "medium.conductivity")?;
        let voltage = self.positive(&raw.sensor.voltage, "sensor.voltage")?;
        let electrodes = self.electrodes(&raw.sensor.electrodes)?;
        let gains = self.gains(raw.sensor.gains.as_ref(), electrodes.len() - 1)?;

        let (object_conductivity, side, contrast) = match &raw.object {
            None => (ObjectConductivity::Finite(0.0), None, false),
            Some(object) => {
                let conductivity = &object.get_ref().conductivity;
                let (g, contrast) = match conductivity.get_ref() {
                    file::ConductivityFile::Value(g) => (*g, false),
                    file::ConductivityFile::Word(w) if w == "estimate" => (0.0, true),
                    file::ConductivityFile::Word(w) => {
                        return Err(self.err(
                            conductivity.span(),
                            format!("object.conductivity must be a number (S/m; inf for a perfect conductor) or \"estimate\", got \"{w}\""),
                        ));
                    }
                };
                if g.is_nan() || g < 0.0 {
                    return Err(self.err(
                        object.get_ref().conductivity.span(),
                        format!("object.conductivity must be 0 (insulator), positive, or inf (perfect conductor), got {g}"),
                    ));
                }
                let side = match &object.get_ref().side {
                    Some(side) if body != Body::Cube => {
                        return Err(self.err(side.span(), "object.side is for scene \"cube\" only"));
                    }
                    Some(side) => Some(self.positive(side, "object.side")?),
                    None => None,
                };
                (ObjectConductivity::from_value(g), side, contrast)
            }
        };
        if body == Body::Cube && side.is_none() {
            let span = raw.object.as_ref().map_or(raw.scene.span(), Spanned::span);
            return Err(self.err(span, "scene \"cube\" needs object.side (m)"));
        }

        let multipole_order = match &raw.model {
            None => 8,
            Some(model) => {
                let order = *model.multipole_order.get_ref();
                let max = crate::model::MAX_MULTIPOLE_ORDER as i64;
                if !(1..=max).contains(&order) {
                    return Err(self.err(
                        model.multipole_order.span(),
                        format!("model.multipole_order must be between 1 and {max}, got {order}"),
                    ));
                }
                order as usize
            }
        };

        let scene = kind.scene(contrast);
        let names = scene.names;
        let f = &raw.filter;
        let search = match &f.search {
            Some(s) if *s.get_ref() == file::SearchFile::Off => {
                if let Some(size) = &f.bank_size {
                    return Err(self.err(
                        size.span(),
                        "filter.bank_size needs filter.search = \"bank\"",
                    ));
                }
                Search::Off
            }
            _ => {
                let size = match &f.bank_size {
                    None => DEFAULT_BANK_SIZE,
                    Some(size) => {
                        let v = *size.get_ref();
                        if !(1..=MAX_BANK_SIZE as i64).contains(&v) {
                            return Err(self.err(
                                size.span(),
                                format!("filter.bank_size must be between 1 and {MAX_BANK_SIZE}, got {v}"),
                            ));
                        }
                        v as usize
                    }
                };
                Search::Bank { size }
            }
        };
        let (initial, object_initial) = self.initial(scene, f, search)?;
        let initial_sd =
            self.states_defaulted(&f.initial_sd, names, "filter.initial_sd", DEFAULT_CHI.1)?;
        self.all_positive(&f.initial_sd, "filter.initial_sd")?;
        let process_sd =
            self.states_defaulted(&f.process_sd, names, "filter.process_sd", DEFAULT_CHI.2)?;
        self.non_negative(&f.process_sd, "filter.process_sd")?;
        let measurement_sd = self.measurement_sd(&f.measurement_sd, electrodes.len() - 1)?;
        let alpha = match &f.alpha {
            Some(a) => self.positive(a, "filter.alpha")?,
            None => 1.0,
        };
        let beta = f
            .beta
            .as_ref()
            .map(|b| self.finite(b, "filter.beta"))
            .transpose()?
            .unwrap_or(2.0);
        let kappa = f
            .kappa
            .as_ref()
            .map(|k| self.finite(k, "filter.kappa"))
            .transpose()?
            .unwrap_or(0.0);
        let n = names.len() as f64;
        if alpha * alpha * (n + kappa) <= 0.0 {
            let span = f.kappa.as_ref().map_or(f.initial_sd.span(), Spanned::span);
            return Err(self.err(
                span,
                format!("filter.kappa must make α²(n + κ) positive (n = {n})"),
            ));
        }

        let check_state = |table: &StateTable,
                           state: &[f64],
                           what: &str,
                           domain: bool|
         -> Result<(), InputError> {
            self.physical_state(scene, &electrodes, state, domain)
                .map_err(|rule| self.err(table.span(), format!("{what}: {rule}")))
        };
        // Without an object initial the placeholder (1 m ahead, a = 1 cm) stands in: the walls
        // and chi are checked all the same.
        if let Some(table) = &f.initial {
            check_state(table, &initial, "filter.initial", true)?;
        }

        let truth = match &raw.truth {
            None => None,
            Some(t) => {
                let cube_a = match (body, side) {
                    (Body::Cube, Some(side)) => cube_equivalent_radius(side, object_conductivity),
                    _ => None,
                };
                let mut state =
                    self.states(&t.initial, names, "truth.initial", cube_a.is_none())?;
                let a_index = scene.object + 2;
                if let Some(a) = cube_a
                    && state[a_index].is_nan()
                {
                    state[a_index] = a;
                }
                if let Some(i) = state.iter().position(|v| v.is_nan()) {
                    return Err(self.err(
                        t.initial.span(),
                        format!(
                            "truth.initial: missing state `{}`; this scene's states are {}",
                            names[i],
                            names.join(", ")
                        ),
                    ));
                }
                check_state(&t.initial, &state, "truth.initial", false)?;
                Some(state)
            }
        };

        let simulate = raw
            .simulate
            .as_ref()
            .map(|s| self.simulate(s))
            .transpose()?;
        let data = raw.data.as_ref().map(|d| {
            let folder = self.source.path().parent().unwrap_or(Path::new(""));
            folder.join(d.get_ref())
        });
        Ok(Scenario {
            path: self.source.path().to_path_buf(),
            scene,
            data,
            medium_conductivity,
            voltage,
            electrodes,
            gains,
            object_conductivity,
            estimate_contrast: contrast,
            side,
            multipole_order,
            filter: FilterSettings {
                initial,
                object_initial,
                search,
                initial_sd,
                process_sd,
                measurement_sd,
                alpha,
                beta,
                kappa,
            },
            truth,
            simulate,
        })
    }

    fn gains(
        &self,
        raw: Option<&Spanned<Vec<f64>>>,
        receivers: usize,
    ) -> Result<Vec<f64>, InputError> {
        let Some(raw) = raw else {
            return Ok(vec![1.0; receivers]);
        };
        let gains = raw.get_ref();
        if gains.len() != receivers {
            return Err(self.err(
                raw.span(),
                format!(
                    "sensor.gains needs one value per receiver ({receivers}), got {}",
                    gains.len()
                ),
            ));
        }
        if let Some(bad) = gains.iter().find(|g| !(g.is_finite() && **g > 0.0)) {
            return Err(self.err(
                raw.span(),
                format!("sensor.gains must be positive and finite, got {bad}"),
            ));
        }
        Ok(gains.clone())
    }

    fn electrodes(
        &self,
        raw: &Spanned<Vec<Spanned<file::ElectrodeFile>>>,
    ) -> Result<Vec<Electrode>, InputError> {
        let list = raw.get_ref();
        if list.len() < 2 {
            return Err(self.err(raw.span(), format!("sensor.electrodes needs at least 2 electrodes (an emitter and a receiver), got {}", list.len())));
        }
        if list.len() > MAX_RECEIVERS + 1 {
            return Err(self.err(
                raw.span(),
                format!(
                    "sensor.electrodes supports at most {} electrodes, got {}",
                    MAX_RECEIVERS + 1,
                    list.len()
                ),
            ));
        }
        let mut electrodes = Vec::with_capacity(list.len());
        for (i, e) in list.iter().enumerate() {
            let e = e.get_ref();
            let x = self.finite(&e.x, &format!("sensor.electrodes[{i}].x"))?;
            let y =
                e.y.as_ref()
                    .map(|y| self.finite(y, &format!("sensor.electrodes[{i}].y")))
                    .transpose()?
                    .unwrap_or(0.0);
            let radius = self.positive(&e.radius, &format!("sensor.electrodes[{i}].radius"))?;
            electrodes.push(Electrode::new(x, y, radius));
        }
        for (j, ej) in electrodes.iter().enumerate() {
            for (i, ei) in electrodes.iter().enumerate().take(j) {
                let gap = (ei.position - ej.position).norm() - ei.radius - ej.radius;
                if gap <= 0.0 {
                    return Err(self.err(list[j].span(), format!("electrode E{j} overlaps electrode E{i} (centres {:.4} m apart, radii sum {:.4} m)", (ei.position - ej.position).norm(), ei.radius + ej.radius)));
                }
            }
        }
        Ok(electrodes)
    }

    /// The values of a state table in state order; every state must be present (unless
    /// `require_all` is false, when a missing one is NaN, for the caller to rule on) and no
    /// other key.
    fn states(
        &self,
        table: &StateTable,
        names: &[&str],
        what: &str,
        require_all: bool,
    ) -> Result<Vec<f64>, InputError> {
        for (key, value) in table.get_ref() {
            if !names.contains(&key.get_ref().as_str()) {
                return Err(self.err(
                    key.span(),
                    format!(
                        "{what}: unknown state `{}`; this scene's states are {}",
                        key.get_ref(),
                        names.join(", ")
                    ),
                ));
            }
            self.finite(value, &format!("{what}.{}", key.get_ref()))?;
        }
        names
            .iter()
            .map(|name| match table.get_ref().get(*name) {
                Some(v) => Ok(*v.get_ref()),
                None if !require_all => Ok(f64::NAN),
                None => Err(self.err(
                    table.span(),
                    format!(
                        "{what}: missing state `{name}`; this scene's states are {}",
                        names.join(", ")
                    ),
                )),
            })
            .collect()
    }

    /// `filter.initial`: the walls of a corner are required; the object's states (d, θ, a) are
    /// all given or, under the bank, all left out (a placeholder fills them).
    fn initial(
        &self,
        scene: &Scene,
        f: &file::FilterFile,
        search: Search,
    ) -> Result<(Vec<f64>, bool), InputError> {
        let names = scene.names;
        let o = scene.object;
        let object = &names[scene.object_states()];
        let given: Vec<&str> = f.initial.as_ref().map_or_else(Vec::new, |t| {
            names
                .iter()
                .copied()
                .filter(|n| t.get_ref().contains_key(*n))
                .collect()
        });
        let missing = |states: &[&str]| -> Vec<String> {
            states
                .iter()
                .filter(|n| !given.contains(n))
                .map(|n| format!("`{n}`"))
                .collect()
        };
        let named = |states: &[String]| {
            let noun = if states.len() == 1 { "state" } else { "states" };
            format!("{noun} {}", states.join(", "))
        };
        let span = f
            .initial
            .as_ref()
            .map_or_else(|| f.initial_sd.span(), Spanned::span);
        let walls: &[&str] = scene.walls.map_or(&[], |w| &names[w..w + 3]);
        let walls_missing = missing(walls);
        if !walls_missing.is_empty() {
            return Err(self.err(
                span,
                format!(
                    "filter.initial: missing {}; the walls always need their first estimate",
                    named(&walls_missing)
                ),
            ));
        }
        let object_missing = missing(object);
        let object_initial = object_missing.is_empty();
        if !object_initial && (object_missing.len() < 3 || search == Search::Off) {
            let why = if search == Search::Off {
                "filter.search = \"off\" needs the whole first estimate"
            } else {
                "give all of d, theta and a, or none of them to let the bank find the object"
            };
            return Err(self.err(
                span,
                format!("filter.initial: missing {}; {why}", named(&object_missing)),
            ));
        }
        let mut values = match &f.initial {
            Some(table) => self.states(table, names, "filter.initial", false)?,
            None => vec![f64::NAN; names.len()],
        };
        if !object_initial {
            values[o] = 1.0;
            values[o + 1] = 0.0;
            values[o + 2] = 0.01;
        }
        if let Some(c) = scene.contrast
            && values[c].is_nan()
        {
            values[c] = DEFAULT_CHI.0;
        }
        Ok((values, object_initial))
    }

    /// [`Validator::states`] with every state required except the contrast `chi`, which
    /// takes `chi_default` when it is left out.
    fn states_defaulted(
        &self,
        table: &StateTable,
        names: &[&str],
        what: &str,
        chi_default: f64,
    ) -> Result<Vec<f64>, InputError> {
        let mut values = self.states(table, names, what, false)?;
        for (value, name) in values.iter_mut().zip(names) {
            if value.is_nan() {
                if *name != "chi" {
                    return Err(self.err(
                        table.span(),
                        format!(
                            "{what}: missing state `{name}`; this scene's states are {}",
                            names.join(", ")
                        ),
                    ));
                }
                *value = chi_default;
            }
        }
        Ok(values)
    }

    fn all_positive(&self, table: &StateTable, what: &str) -> Result<(), InputError> {
        for (key, value) in table.get_ref() {
            self.positive(value, &format!("{what}.{}", key.get_ref()))?;
        }
        Ok(())
    }

    fn non_negative(&self, table: &StateTable, what: &str) -> Result<(), InputError> {
        for (key, value) in table.get_ref() {
            let v = *value.get_ref();
            if v < 0.0 {
                return Err(self.err(
                    value.span(),
                    format!("{what}.{} must not be negative, got {v}", key.get_ref()),
                ));
            }
        }
        Ok(())
    }

    fn measurement_sd(
        &self,
        raw: &Spanned<MeasurementSdFile>,
        receivers: usize,
    ) -> Result<Vec<f64>, InputError> {
        let values = match raw.get_ref() {
            MeasurementSdFile::One(v) => vec![*v; receivers],
            MeasurementSdFile::PerReceiver(list) if list.len() == receivers => list.clone(),
            MeasurementSdFile::PerReceiver(list) => {
                return Err(self.err(
                    raw.span(),
                    format!(
                        "filter.measurement_sd needs one value per receiver ({receivers}), got {}",
                        list.len()
                    ),
                ));
            }
        };
        if let Some(bad) = values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(self.err(
                raw.span(),
                format!("filter.measurement_sd must be positive and finite, got {bad}"),
            ));
        }
        Ok(values)
    }

    /// The physical rules for an initial or true state: d > 0, a > 0, the sphere clear of every
    /// electrode, and (corner) every electrode at least its radius inside both walls. A true
    /// state's sphere must also lie wholly inside both walls (the model has no images of the
    /// sphere in them, and `simulate` would make currents of a world that cannot be). With
    /// `domain` (the filter's initial estimate) the sphere must also lie in the filter's domain,
    /// |c − p_i| ≥ a + r_i + 1 mm ([`domain::min_electrode_distance`]), the rule the filter
    /// projects onto; a true state need only not overlap an electrode.
    fn physical_state(
        &self,
        scene: &Scene,
        electrodes: &[Electrode],
        state: &[f64],
        domain: bool,
    ) -> Result<(), String> {
        let o = scene.object;
        let (d, a) = (state[o], state[o + 2]);
        if let Some(chi) = scene.chi(state) {
            let (lo, hi) = crate::scene::systems::CONTRAST_RANGE;
            if !(lo..=hi).contains(&chi) {
                return Err(format!(
                    "the contrast chi must lie in [{lo}, {hi}] (an insulator to a perfect conductor), got {chi}"
                ));
            }
        }
        if d <= 0.0 {
            return Err(format!("d must be positive, got {d}"));
        }
        if a <= 0.0 {
            return Err(format!("the sphere radius a must be positive, got {a}"));
        }
        let sphere = scene.sphere(state);
        for (i, e) in electrodes.iter().enumerate() {
            let distance = (sphere.center - e.position).norm();
            if distance <= a + e.radius {
                return Err(format!(
                    "the sphere (centre {distance:.4} m from E{i}) overlaps electrode E{i}"
                ));
            }
            let needed = domain::min_electrode_distance(a, e.radius);
            if domain && distance < needed {
                return Err(format!(
                    "the sphere is only {:.2} mm clear of electrode E{i}; the filter needs at least {} mm (|c − p_i| ≥ a + r_i + {} mm)",
                    (distance - a - e.radius) * 1e3,
                    domain::ELECTRODE_CLEARANCE * 1e3,
                    domain::ELECTRODE_CLEARANCE * 1e3,
                ));
            }
        }
        if let Some(corner) = scene.corner(state) {
            for (i, e) in electrodes.iter().enumerate() {
                let p = corner.to_corner_frame(&e.position);
                if p.x + e.radius > corner.dx || p.y + e.radius > corner.dy {
                    return Err(format!(
                        "the sensor is outside the walls: electrode E{i} is not inside both walls (dx = {}, dy = {}, theta_c = {})",
                        corner.dx, corner.dy, corner.theta_c
                    ));
                }
            }
            let c = corner.to_corner_frame(&sphere.center);
            let (to_x, to_y) = (corner.dx - c.x, corner.dy - c.y);
            if !domain && (to_x <= a || to_y <= a) {
                return Err(format!(
                    "the sphere crosses a wall: its centre lies {:.1} mm from wall x and {:.1} mm from wall y, and its radius is {:.1} mm; a true sphere must lie wholly inside both walls",
                    to_x * 1e3,
                    to_y * 1e3,
                    a * 1e3
                ));
            }
        }
        Ok(())
    }

    fn simulate(&self, raw: &Spanned<file::SimulateFile>) -> Result<SimulateSettings, InputError> {
        let s = raw.get_ref();
        let dt = self.positive(&s.dt, "simulate.dt")?;
        let noise_sd = match &s.noise_sd {
            Some(n) if !(n.get_ref().is_finite() && *n.get_ref() >= 0.0) => {
                return Err(self.err(
                    n.span(),
                    format!(
                        "simulate.noise_sd must be 0 or positive, got {}",
                        n.get_ref()
                    ),
                ));
            }
            Some(n) => *n.get_ref(),
            None => 0.0,
        };
        let seed = s.seed.as_ref().map_or(1, |s| *s.get_ref());
        if s.segments.get_ref().is_empty() {
            return Err(self.err(
                s.segments.span(),
                "simulate.segments needs at least one segment",
            ));
        }
        let mut segments = Vec::new();
        for (i, seg) in s.segments.get_ref().iter().enumerate() {
            let seg = seg.get_ref();
            segments.push(Segment {
                duration: self
                    .positive(&seg.duration, &format!("simulate.segments[{i}].duration"))?,
                v: self.finite(&seg.v, &format!("simulate.segments[{i}].v"))?,
                omega: self.finite(&seg.omega, &format!("simulate.segments[{i}].omega"))?,
            });
        }
        let total: f64 = segments.iter().map(|s| s.duration).sum();
        let rows = (total / dt).round() + 1.0;
        if rows > MAX_SIMULATED_ROWS as f64 {
            return Err(self.err(
                s.dt.span(),
                format!("simulate.dt = {dt} over {total} s would give {rows:.0} rows; at most {MAX_SIMULATED_ROWS}"),
            ));
        }
        Ok(SimulateSettings {
            dt,
            noise_sd,
            seed,
            segments,
        })
    }
}
