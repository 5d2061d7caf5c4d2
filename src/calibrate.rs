//! `elocate calibrate`: per-receiver amplifier gains and noise levels from a recording without an
//! object (free water, or a corner scenario's walls alone, at the walls' `filter.initial`).
//!
//! The model without an object gives each row's currents b_k (constant in free water; along the
//! dead-reckoned path past the walls). The gain of receiver a is the least-squares factor of
//! measured = g_a × model, g_a = Σ_k z_ka b_ka / Σ_k b_ka², with standard error σ_a / √Σ b_ka²,
//! and its noise σ_a is the standard deviation of the residuals z_ka − g_a b_ka.
//!
//! Electrode radii are not fitted. In free water the record holds m constant levels, and the m
//! gains reproduce any change of the m + 1 radii exactly: radii and gains are confounded. Along
//! walls the radii enter the path-dependent part of the currents only through R⁻¹, a second-order
//! effect next to the gains' first-order one (the images sit far from the electrodes compared
//! with their radii), so a walls-only record determines them poorly and a wrong radius would
//! bias the gains; they stay as the scenario gives them.

use crate::error::{InputError, Location};
use crate::experiment::Experiment;
use crate::model::{Corner, World};
use crate::scenario::Scenario;
use crate::world::dead_reckon;
use nalgebra::SVector;

/// Fewest rows with every current that a calibration accepts: the noise level's own relative
/// error is about 1/√(2N), 7 % at 100 rows.
pub const MIN_ROWS: usize = 100;
/// Residuals whose variance exceeds this many times what their row-to-row differences imply are
/// not noise (an object in view, or walls not where the scenario says): white noise gives 1.
pub const MAX_STRUCTURE: f64 = 2.0;
/// Gains outside [1/x, x] are refused: not this probe, or not this medium.
pub const MAX_GAIN_FACTOR: f64 = 2.0;

/// A fitted calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// g_a per receiver.
    pub gains: Vec<f64>,
    /// Their standard errors.
    pub gain_se: Vec<f64>,
    /// The noise standard deviation σ_a per receiver (A).
    pub noise_sd: Vec<f64>,
    /// Per receiver, the residuals' variance over half their mean squared row-to-row difference
    /// (1 for white noise).
    pub structure: Vec<f64>,
    /// Rows used (those with every current).
    pub rows: usize,
}

/// Fits the gains and noise of the scenario's probe to a recording without an object.
pub fn calibrate(scenario: &Scenario, experiment: &Experiment) -> Result<Calibration, InputError> {
    crate::with_receivers!(scenario.receivers(), M => calibrate_with::<M>(scenario, experiment),
        _ => Err(InputError::at(Location::WholeFile(scenario.path.clone()), "unsupported number of receivers")))
}

fn refuse(experiment: &Experiment, message: String) -> InputError {
    InputError::at(Location::WholeFile(experiment.path.clone()), message)
}

fn calibrate_with<const M: usize>(
    scenario: &Scenario,
    experiment: &Experiment,
) -> Result<Calibration, InputError> {
    if experiment.receivers != M {
        return Err(refuse(
            experiment,
            format!(
                "the CSV has {} receivers, the scenario {M}",
                experiment.receivers
            ),
        ));
    }
    for a in 0..M {
        let present = (0..experiment.rows())
            .filter(|&k| experiment.currents[k * M + a].is_finite())
            .count();
        if present == 0 {
            return Err(refuse(
                experiment,
                format!(
                    "missing channel: receiver i{} has no current in any row",
                    a + 1
                ),
            ));
        }
    }
    let rows: Vec<usize> = (0..experiment.rows())
        .filter(|&k| experiment.currents(k).is_some())
        .collect();
    if rows.len() < MIN_ROWS {
        return Err(refuse(
            experiment,
            format!(
                "too short: {} rows have every current; calibrate needs at least {MIN_ROWS} (the noise level's own error is about 1/√(2N))",
                rows.len()
            ),
        ));
    }
    // The model without an object, through ideal receivers.
    let model = scenario
        .measurement_model::<M>()?
        .with_gains(SVector::repeat(1.0));
    let poses = dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
    let walls = scenario.scene.corner(&scenario.filter.initial);
    let mut zb = SVector::<f64, M>::zeros();
    let mut bb = SVector::<f64, M>::zeros();
    let mut pairs: Vec<(SVector<f64, M>, SVector<f64, M>)> = Vec::with_capacity(rows.len());
    for &k in &rows {
        let corner = walls.map(|w| {
            let q = crate::model::trig::rotation(w.theta_c) * poses[k].position;
            Corner {
                dx: w.dx - q.x,
                dy: w.dy - q.y,
                theta_c: w.theta_c + poses[k].heading,
            }
        });
        let b = model.currents(&World::new(&[], corner)).ok_or_else(|| {
            refuse(
                experiment,
                format!(
                    "line {}: the probe is outside the scenario's walls there",
                    k + 2
                ),
            )
        })?;
        let z = SVector::<f64, M>::from_column_slice(experiment.currents(k).unwrap_or(&[]));
        zb += z.component_mul(&b);
        bb += b.component_mul(&b);
        pairs.push((z, b));
    }
    let gains = zb.component_div(&bb);
    let n = pairs.len() as f64;
    let mut squares = SVector::<f64, M>::zeros();
    let mut differences = SVector::<f64, M>::zeros();
    let mut previous: Option<SVector<f64, M>> = None;
    for (z, b) in &pairs {
        let e = z - gains.component_mul(b);
        squares += e.component_mul(&e);
        if let Some(p) = previous {
            let d = e - p;
            differences += d.component_mul(&d);
        }
        previous = Some(e);
    }
    let variance = squares / (n - 1.0);
    let noise_sd: Vec<f64> = variance.iter().map(|v| v.sqrt()).collect();
    let structure: Vec<f64> = (0..M)
        .map(|a| variance[a] / (differences[a] / (2.0 * (n - 1.0))).max(f64::MIN_POSITIVE))
        .collect();
    for a in 0..M {
        if structure[a] > MAX_STRUCTURE {
            return Err(refuse(
                experiment,
                format!(
                    "receiver i{}: the residuals are not noise: their variance is {:.1}× what their row-to-row differences imply (an object in view, or walls not where the scenario's filter.initial puts them)",
                    a + 1,
                    structure[a]
                ),
            ));
        }
        let g = gains[a];
        if !(g.is_finite() && g > 1.0 / MAX_GAIN_FACTOR && g < MAX_GAIN_FACTOR) {
            return Err(refuse(
                experiment,
                format!(
                    "receiver i{}: gain {g:.4} is outside [{:.2}, {:.2}]: is this the scenario's probe and medium?",
                    a + 1,
                    1.0 / MAX_GAIN_FACTOR,
                    MAX_GAIN_FACTOR
                ),
            ));
        }
        if noise_sd[a] <= 0.0 {
            return Err(refuse(
                experiment,
                format!(
                    "receiver i{}: the residuals are exactly zero: a noise-free record cannot set measurement_sd",
                    a + 1
                ),
            ));
        }
    }
    Ok(Calibration {
        gains: gains.iter().copied().collect(),
        gain_se: (0..M).map(|a| noise_sd[a] / bb[a].sqrt()).collect(),
        noise_sd,
        structure,
        rows: pairs.len(),
    })
}

/// The scenario's text with `[sensor] gains` and `[filter] measurement_sd` set from the
/// calibration, every other key kept, and `data` rewritten as an absolute path so that it still
/// resolves from the new file's folder.
pub fn calibrated_scenario(
    scenario: &Scenario,
    text: &str,
    calibration: &Calibration,
) -> Result<String, InputError> {
    let mut document: toml_edit::DocumentMut =
        text.parse().map_err(|e: toml_edit::TomlError| {
            InputError::at(Location::WholeFile(scenario.path.clone()), e.to_string())
        })?;
    let array = |values: &[f64]| {
        let mut array = toml_edit::Array::new();
        for v in values {
            array.push(*v);
        }
        toml_edit::value(array)
    };
    document["sensor"]["gains"] = array(&calibration.gains);
    document["filter"]["measurement_sd"] = array(&calibration.noise_sd);
    if let Some(data) = &scenario.data {
        let absolute = std::fs::canonicalize(data)
            .or_else(|_| std::path::absolute(data))
            .unwrap_or_else(|_| data.clone());
        document["data"] = toml_edit::value(absolute.display().to_string());
    }
    Ok(document.to_string())
}
