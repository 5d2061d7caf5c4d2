//! `elocate simulate`: an input CSV with truth columns from a scenario's `[simulate]` and
//! `[truth]` blocks. Rows at t_k = kΔt for k = 0..round(T/Δt); row k carries the control of the
//! segment containing t_k; the sensor moves between rows by the exact unicycle motion; objects
//! and walls stay fixed in the world; currents are the model's plus seeded Gaussian noise.
//!
//! The noise is reproducible from its seed alone, whatever the platform or the version of rand:
//! the generator is ChaCha20 ([`rand_chacha::ChaCha20Rng`], whose stream rand_chacha documents
//! as value-stable), seeded by rand_core's `seed_from_u64` (documented as value-stable), and the
//! Gaussian draws are rand_distr 0.5's `Normal`, one per current, row by row, receiver by
//! receiver. (`StdRng`, used before, may change its algorithm in any release of rand.)

use crate::error::{InputError, Location};
use crate::experiment::Experiment;
use crate::model::{Corner, Pose, Probe, Sphere, unicycle_step, wrap_angle};
use crate::scenario::{Scenario, SimulateSettings};
use crate::scene::SceneKind;
use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, Normal};

/// The noise generator of `seed`: ChaCha20 seeded by `seed_from_u64`, the same stream on every
/// platform and version (`simulate`, `sweep --seeds`, and tests that add noise).
pub fn noise_rng(seed: u64) -> ChaCha20Rng {
    ChaCha20Rng::seed_from_u64(seed)
}

/// The control of row k: that of the segment containing t_k (segments are half-open
/// [start, end), the last row gets the last segment's).
pub fn segment_control(settings: &SimulateSettings, t: f64) -> (f64, f64) {
    let mut end = 0.0;
    let tolerance = 1e-9 * settings.dt;
    for segment in &settings.segments {
        end += segment.duration;
        if t < end - tolerance {
            return (segment.v, segment.omega);
        }
    }
    let last = settings.segments[settings.segments.len() - 1];
    (last.v, last.omega)
}

/// Simulates the scenario's record with the seed `seed` (default: the scenario's).
pub fn simulate(scenario: &Scenario, seed: Option<u64>) -> Result<Experiment, InputError> {
    let whole = || Location::WholeFile(scenario.path.clone());
    let settings = scenario
        .simulate
        .as_ref()
        .ok_or_else(|| InputError::at(whole(), "`elocate simulate` needs a [simulate] block"))?;
    let truth = scenario
        .truth
        .as_ref()
        .ok_or_else(|| InputError::at(whole(), "`elocate simulate` needs [truth] initial"))?;
    crate::with_receivers!(scenario.receivers(), M => simulate_with::<M>(scenario, settings, truth, seed.unwrap_or(settings.seed)),
        _ => Err(InputError::at(whole(), "unsupported number of receivers")))
}

fn simulate_with<const M: usize>(
    scenario: &Scenario,
    settings: &SimulateSettings,
    truth: &[f64],
    seed: u64,
) -> Result<Experiment, InputError> {
    let model = scenario.measurement_model::<M>()?;
    let total: f64 = settings.segments.iter().map(|s| s.duration).sum();
    let last_row = (total / settings.dt).round() as usize;
    let rows = last_row + 1;
    let names = scenario.state_names();
    let n = names.len();
    let o = scenario.scene.sphere_offset();

    // The world frame: the corner frame for `corner` (sensor at its origin with heading θc),
    // the sensor frame at t = 0 otherwise.
    let (mut pose, corner_world) = match scenario.scene {
        SceneKind::Corner => (
            Pose {
                position: Vector2::zeros(),
                heading: truth[2],
            },
            Some((truth[0], truth[1])),
        ),
        SceneKind::Sphere | SceneKind::Cube => (
            Pose {
                position: Vector2::zeros(),
                heading: 0.0,
            },
            None,
        ),
    };
    let sphere_sensor = Sphere::from_polar(truth[o], truth[o + 1], truth[o + 2]);
    let sphere_world = pose.sensor_to_world(&sphere_sensor.center);
    let radius = truth[o + 2];

    let mut rng = noise_rng(seed);
    let noise = Normal::new(0.0, settings.noise_sd).map_err(|e| {
        InputError::at(
            Location::WholeFile(scenario.path.clone()),
            format!("simulate.noise_sd: {e}"),
        )
    })?;

    let mut experiment = Experiment {
        path: scenario.path.with_extension("csv"),
        t: Vec::with_capacity(rows),
        v: Vec::with_capacity(rows),
        omega: Vec::with_capacity(rows),
        receivers: M,
        currents: Vec::with_capacity(rows * M),
        measured: vec![true; rows],
        truth: Some(Vec::with_capacity(rows * n)),
        ignored: Vec::new(),
    };
    let mut state = vec![0.0; n];
    // With the conductivity estimated, the true contrast χ comes from the truth (last state).
    let contrast = scenario.estimate_contrast.then(|| truth[n - 1]);
    if let Some(chi) = contrast {
        state[n - 1] = chi;
    }
    for k in 0..rows {
        let t = k as f64 * settings.dt;
        let (v, omega) = segment_control(settings, t);
        let center = pose.world_to_sensor(&sphere_world);
        state[o] = center.norm();
        state[o + 1] = wrap_angle(center.y.atan2(center.x));
        state[o + 2] = radius;
        let corner = corner_world.map(|(wx, wy)| Corner {
            dx: wx - pose.position.x,
            dy: wy - pose.position.y,
            theta_c: wrap_angle(pose.heading),
        });
        if let Some(c) = &corner {
            state[0] = c.dx;
            state[1] = c.dy;
            state[2] = c.theta_c;
        }
        let sphere = Sphere { center, radius };
        check_geometry(&model.probe, &sphere, corner.as_ref()).map_err(|rule| {
            InputError::at(
                Location::WholeFile(scenario.path.clone()),
                format!("the simulated path is not physical at t = {t} s: {rule}"),
            )
        })?;
        let currents = match contrast {
            Some(chi) => model.currents_with_contrast(&sphere, corner.as_ref(), chi),
            None => model.currents(Some(&sphere), corner.as_ref()),
        }
        .ok_or_else(|| {
            InputError::at(
                Location::WholeFile(scenario.path.clone()),
                format!("the simulated geometry at t = {t} s is outside the model's domain"),
            )
        })?;
        experiment.t.push(t);
        experiment.v.push(v);
        experiment.omega.push(omega);
        for i in currents.iter() {
            let noisy = if settings.noise_sd > 0.0 {
                i + noise.sample(&mut rng)
            } else {
                *i
            };
            experiment.currents.push(noisy);
        }
        if let Some(all) = experiment.truth.as_mut() {
            all.extend_from_slice(&state);
        }
        pose = unicycle_step(&pose, v, omega, settings.dt);
    }
    Ok(experiment)
}

/// The physical rules along a simulated path: the sphere clear of every electrode and, in a
/// corner, every electrode at least its radius inside both walls.
fn check_geometry<const M: usize>(
    probe: &Probe<M>,
    sphere: &Sphere,
    corner: Option<&Corner>,
) -> Result<(), String> {
    for (i, e) in probe.electrodes().enumerate() {
        if (sphere.center - e.position).norm() <= sphere.radius + e.radius {
            return Err(format!("the sphere overlaps electrode E{i}"));
        }
    }
    if let Some(corner) = corner
        && corner.clearance(probe) < 0.0
    {
        return Err("an electrode is outside the walls".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use rand::RngCore;

    /// The generator's stream is pinned: a change of rand_chacha or of rand_core's seeding that
    /// altered it would change every simulated record.
    #[test]
    fn the_noise_stream_of_a_seed_is_fixed() {
        let mut rng = super::noise_rng(1);
        let first: Vec<u64> = (0..2).map(|_| rng.next_u64()).collect();
        assert_eq!(first, [11413071731502626714, 2822430395410641094]);
    }
}
