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
use crate::model::{Corner, Pose, Probe, World, unicycle_step, wrap_angle};
use crate::scenario::{Scenario, SimulateSettings};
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
    let scene = scenario.scene;
    let n = scene.len();

    // The world of the truth at t = 0, in the sensor frame then. The world frame: with walls,
    // the corner frame (sensor at its origin with heading θc); the sensor frame at t = 0
    // otherwise. The spheres and the walls stay fixed in it.
    let start = scene.world(truth);
    let mut pose = Pose {
        position: Vector2::zeros(),
        heading: start.corner.map_or(0.0, |c| c.theta_c),
    };
    let mut spheres_world = start;
    for sphere in spheres_world.spheres_mut() {
        sphere.center = pose.sensor_to_world(&sphere.center);
    }
    let walls_world = start.corner.map(|c| (c.dx, c.dy));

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
    // With the conductivity estimated, the true contrast χ comes from the truth.
    let contrast = scene.chi(truth);
    if let (Some(c), Some(chi)) = (scene.contrast, contrast) {
        state[c] = chi;
    }
    for k in 0..rows {
        let t = k as f64 * settings.dt;
        let (v, omega) = segment_control(settings, t);
        let mut world = spheres_world;
        for sphere in world.spheres_mut() {
            sphere.center = pose.world_to_sensor(&sphere.center);
        }
        world.corner = walls_world.map(|(wx, wy)| Corner {
            dx: wx - pose.position.x,
            dy: wy - pose.position.y,
            theta_c: wrap_angle(pose.heading),
        });
        scene.set_world(&world, &mut state);
        check_geometry(&model.probe, &world).map_err(|rule| {
            InputError::at(
                Location::WholeFile(scenario.path.clone()),
                format!("the simulated path is not physical at t = {t} s: {rule}"),
            )
        })?;
        let currents = match contrast {
            Some(chi) => model.currents_with_contrast(&world, chi),
            None => model.currents(&world),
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

/// The physical rules along a simulated path: every sphere clear of every electrode and, with
/// walls, every electrode at least its radius inside both.
fn check_geometry<const M: usize>(probe: &Probe<M>, world: &World) -> Result<(), String> {
    for sphere in world.spheres() {
        for (i, e) in probe.electrodes().enumerate() {
            if (sphere.center - e.position).norm() <= sphere.radius + e.radius {
                return Err(format!("the sphere overlaps electrode E{i}"));
            }
        }
    }
    if let Some(corner) = &world.corner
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
