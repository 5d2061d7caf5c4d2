//! The bank of hypotheses (issue 8): the result no longer depends on the first guess, a mirror
//! image that fits as well is reported, and the object's first estimate may be left out.
//! Every record here is simulated from its scenario (exact motion, seeded noise of 0.2 µA), so the
//! truth is known exactly; the oracle is that truth.

use crate::common;

use assert_cmd::Command;
use common::repo;
use elocate::bank::{self, Origin, Screened};
use elocate::experiment::Experiment;
use elocate::run::{RunOptions, RunOutput, position_error, run};
use elocate::scenario::Scenario;
use rayon::prelude::*;

fn load(path: &str, overrides: &[String]) -> Scenario {
    Scenario::load(&repo(path), overrides).expect("scenario")
}

fn simulated(path: &str) -> Experiment {
    elocate::simulate::simulate(&load(path, &[]), None).expect("simulate")
}

fn reconstruct(path: &str, overrides: &[String], experiment: &Experiment) -> RunOutput {
    run(&load(path, overrides), experiment, RunOptions::default()).expect("run")
}

/// The final centre error of the best hypothesis (the filter's table).
fn final_error(output: &RunOutput) -> f64 {
    let last = output.filter().records.last().unwrap();
    let n = output.states();
    position_error(output.scene, &last.state[..n], &last.truth.unwrap()[..n])
}

/// The final centre errors of every hypothesis that ran to the end.
fn hypothesis_errors(output: &RunOutput) -> Vec<f64> {
    let last = output.filter().records.last().unwrap();
    let n = output.states();
    let truth = &last.truth.unwrap()[..n];
    output
        .search
        .as_ref()
        .unwrap()
        .hypotheses
        .iter()
        .filter(|h| h.pruned_at.is_none() && h.failure.is_none())
        .map(|h| position_error(output.scene, &h.final_state, truth))
        .collect()
}

fn set(key: &str, value: f64) -> String {
    format!("{key}={value}")
}

/// On the conductor record of `tests/data/contrast.toml` (an axial probe, the contrast
/// estimated) the grid's filters lose to the filter from `initial` by thousands of nats, so only
/// the mirror image of `initial` finds the tie. A bank that screened that mirror image by its
/// static-world fit (which fails from such a first estimate) called this record unambiguous,
/// with a runner-up 75 nats behind: measured, and why the given starts always run.
#[test]
fn the_mirror_image_of_initial_finds_the_tie_the_grid_misses() {
    let path = "tests/data/contrast.toml";
    let output = reconstruct(path, &[], &simulated(path));
    let search = output.search.as_ref().unwrap();
    assert!(search.ambiguous);
    let (_, distance, deficit) = search.runner_up.unwrap();
    assert!(distance > 0.1, "the mirror image is {distance} m away");
    // Measured: 4e-9 nats (the two filters are mirror images to rounding).
    assert!(deficit.abs() < 1e-6, "mirror images fit equally: {deficit}");
}

#[test]
fn a_symmetric_probe_started_on_the_wrong_side_is_ambiguous_with_one_hypothesis_on_the_truth() {
    // The default probe is axial: mirror images give the same currents exactly.
    let experiment = simulated("scenarios/sphere.toml");
    let output = reconstruct(
        "scenarios/sphere.toml",
        &[set("filter.initial.theta", -0.494)],
        &experiment,
    );
    let search = output.search.as_ref().unwrap();
    assert!(search.ambiguous);
    let (_, distance, deficit) = search.runner_up.unwrap();
    assert!(distance > 0.1, "the mirror image is {distance} m away");
    assert!(deficit.abs() < 1e-6, "mirror images fit equally: {deficit}");
    let best = hypothesis_errors(&output)
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    // Measured: 0.22 mm.
    assert!(best < 3e-3, "closest hypothesis {best} m");
}

#[test]
fn a_lateral_pair_resolves_the_mirror() {
    let experiment = simulated("tests/data/lateral.toml");
    let output = reconstruct("tests/data/lateral.toml", &[], &experiment);
    assert!(!output.search.as_ref().unwrap().ambiguous);
    // Measured: 0.77 mm, on the left (θ > 0) though the first estimate was on the right.
    let error = final_error(&output);
    assert!(error < 3e-3, "{error}");
}

#[test]
fn in_a_corner_the_walls_resolve_the_mirror() {
    let scenario = "scenarios/corner.toml";
    let experiment = elocate::pipeline::load_experiment(&load(scenario, &[]), None).unwrap();
    let output = reconstruct(scenario, &[set("filter.initial.theta", -0.40)], &experiment);
    assert!(!output.search.as_ref().unwrap().ambiguous);
    // Measured: 0.30 mm.
    let error = final_error(&output);
    assert!(error < 2e-3, "{error}");
}

/// From 30 poor first estimates of the sphere on a grid (d 0.35–0.60 m, θ −0.3–0.5 rad, the walls
/// right), the bank ends within 2 mm from all 30 (measured 1.48 mm each: the grid search does not
/// depend on the first estimate). The single filter of `search = "off"` ends within 2 mm from 2
/// of the 30 (measured: 0.68 and 1.39 mm, 2.9 mm to 0.92 m otherwise).
#[test]
fn from_thirty_poor_first_estimates_in_a_corner_at_least_29_end_within_2_mm() {
    let path = "tests/data/corner-ahead.toml";
    let experiment = simulated(path);
    let starts: Vec<(f64, f64)> = (0..5)
        .flat_map(|i| (0..6).map(move |j| (0.35 + 0.0625 * i as f64, -0.3 + 0.16 * j as f64)))
        .collect();
    let count = |search: &str| -> usize {
        starts
            .par_iter()
            .filter(|(d, theta)| {
                let overrides = [
                    set("filter.initial.d", *d),
                    set("filter.initial.theta", *theta),
                    format!("filter.search={search}"),
                ];
                final_error(&reconstruct(path, &overrides, &experiment)) < 2e-3
            })
            .count()
    };
    let bank = count("bank");
    assert!(bank >= 29, "{bank} of 30 within 2 mm");
    let single = count("off");
    assert!(single <= 3, "the single filter: {single} of 30");
}

/// A simulated corner: the bundled scenario with the sphere and walls of its `truth.initial`
/// and the noise's seed overridden.
fn corner_record(truth: [f64; 6], seed: f64) -> (Scenario, Experiment) {
    let [theta, d, a, dy, dx, theta_c] = truth;
    let overrides = [
        set("truth.initial.theta", theta),
        set("truth.initial.d", d),
        set("truth.initial.a", a),
        set("truth.initial.dy", dy),
        set("truth.initial.dx", dx),
        set("truth.initial.theta_c", theta_c),
        set("simulate.seed", seed),
    ];
    let scenario = load("scenarios/corner.toml", &overrides);
    let experiment = elocate::simulate::simulate(&scenario, None).expect("simulate");
    (scenario, experiment)
}

/// A sphere of 17 mm, 32 cm from the start, its centre 20 cm to the left of the probe's path at
/// its nearest and 7.5 cm from wall y, is barely seen by the record: the filter ends 0.4 m from
/// it (with its radius shrunk to 1 mm), and says so by its own σ. Its final centre's σ exceeds
/// its radius, and the run warns that the record does not place the object. (Measured: the 21
/// of 131 simulated corners of the README's bank section that end beyond 50 mm all have σ > a;
/// none within 5 mm has.)
#[test]
fn a_sphere_the_record_barely_sees_is_reported_as_not_placed() {
    let truth = [
        0.6909170169065834,
        0.31861945011517095,
        0.016783035545692722,
        0.2752994944296923,
        0.4133245069748923,
        -0.009245295805415027,
    ];
    let (scenario, experiment) = corner_record(truth, 7030.0);
    let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
    let summary = elocate::output::summary::run_summary(&output, 0.0);
    let error = final_error(&output);
    let sd = summary.filter.position_sd_final.unwrap();
    let radius = summary.filter.final_state[5];
    assert!(error > 0.05, "{error}");
    assert!(sd > radius && sd > 0.1, "σ {sd}, a {radius}");
    let warned: Vec<&String> = summary
        .warnings
        .iter()
        .filter(|w| w.contains("does not place the object"))
        .collect();
    assert_eq!(warned.len(), 1, "{:?}", summary.warnings);
    assert!(warned[0].starts_with("filter: "), "{}", warned[0]);
    assert_eq!(
        summary.json["warnings"].as_array().unwrap().len(),
        summary.warnings.len()
    );

    // The bundled corner's sphere is placed: σ well below its radius, no such warning.
    let (scenario, experiment) = (
        load("scenarios/corner.toml", &[]),
        simulated("scenarios/corner.toml"),
    );
    let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
    let summary = elocate::output::summary::run_summary(&output, 0.0);
    let sd = summary.filter.position_sd_final.unwrap();
    assert!(sd < 0.2 * summary.filter.final_state[5], "{sd}");
    assert!(
        summary
            .warnings
            .iter()
            .all(|w| !w.contains("does not place"))
    );
}

/// What a corner record's first search needs: the system, the first estimate and its σ, 1/σ of
/// the receivers, the scenario's given starts (its initial and their mirror image) and the grid.
struct FirstSearchInputs {
    system: elocate::scene::CornerSystem<3>,
    base: nalgebra::SVector<f64, 6>,
    base_sd: nalgebra::SVector<f64, 6>,
    inv_sd: nalgebra::SVector<f64, 3>,
    given: [bank::Start<6>; 2],
    spread: bank::Spread,
    grid: Option<bank::Grid<3>>,
}

fn first_search_inputs(scenario: &Scenario, experiment: &Experiment) -> FirstSearchInputs {
    use elocate::scene::CornerSystem;
    use elocate::world::PathSummary;
    use nalgebra::SVector;
    let system = CornerSystem::new(scenario.measurement_model::<3>().unwrap());
    let settings = &scenario.filter;
    let template = settings.ukf::<6, 3>();
    let inv_sd = SVector::<f64, 3>::from_fn(|i, _| 1.0 / settings.measurement_sd[i]);
    let base_sd = SVector::<f64, 6>::from_column_slice(&settings.initial_sd);
    let given = bank::Start {
        x: template.x,
        sd: base_sd,
        origin: Origin::Initial,
    };
    let mirror = bank::Start {
        x: bank::mirror(&given.x, 3),
        origin: Origin::Mirror,
        ..given
    };
    let spread = elocate::run::spread(scenario);
    let grid = bank::Grid::new(
        &system,
        experiment,
        &PathSummary::of(experiment).unwrap(),
        &inv_sd,
        &template.x,
        &spread,
        bank::grid_evaluations(experiment.t.len(), 6),
    );
    FirstSearchInputs {
        system,
        base: template.x,
        base_sd,
        inv_sd,
        given: [given, mirror],
        spread,
        grid,
    }
}

/// The first search of a corner record, around its walls fitted without an object by least
/// squares or robustly: its starts, and whether its best fit explains the record.
fn first_search(
    scenario: &Scenario,
    experiment: &Experiment,
    around: bank::Around,
) -> bank::Starts<6> {
    use elocate::world::PathSummary;
    let inputs = first_search_inputs(scenario, experiment);
    bank::starts(
        &inputs.system,
        experiment,
        &PathSummary::of(experiment).unwrap(),
        &inputs.inv_sd,
        &inputs.base,
        &inputs.base_sd,
        &inputs.spread,
        &inputs.given,
        8,
        bank::grid_evaluations(experiment.t.len(), 6),
        around,
    )
}

/// The run's first search of a corner record (`bank::first_search`), and how far apart (m) its
/// least-squares and robust fits of the walls without an object lie (`distance_to`: the larger
/// of |Δdx| and |Δdy|).
fn run_first_search(scenario: &Scenario, experiment: &Experiment) -> (bank::FirstSearch<6>, f64) {
    let inputs = first_search_inputs(scenario, experiment);
    let grid = inputs.grid.as_ref().expect("a grid");
    let fit =
        |around| grid.fit_without_object(&inputs.system, &inputs.base, &inputs.base_sd, around);
    let (least_squares, robust) = (fit(bank::Around::Fitted), fit(bank::Around::FittedRobustly));
    let apart = robust.distance_to(&inputs.system, &least_squares);
    let search = bank::first_search(
        &inputs.system,
        inputs.grid.as_ref(),
        &inputs.inv_sd,
        &inputs.base,
        &inputs.base_sd,
        &inputs.spread,
        &inputs.given,
        8,
    );
    (search, apart)
}

/// The first search begins around the least-squares fit of the walls without an object where
/// the robust fit lies within `PULLED_WALLS` of the probe's length of it (ℓ = 0.219 m here, so
/// 5.5 cm), and around the robust fit first where it lies farther (the comparison is checked in
/// closed form below). The search kept is the first that explains the record, the least-squares
/// one where neither does. Since the two fits run until they converge
/// (`bank::Grid::fit_without_object`), they lie within that distance on every record here, so the
/// least-squares search comes first on all of them:
/// - the bundled corner, and the three records of the next test and the seed-906 record of the
///   second-search test below (0.0–4.5 cm apart, measured): it explains the record alone. With
///   three unchecked Gauss–Newton steps the three lay 9.8–11.6 cm apart, and only the robust
///   search explained them;
/// - the two records of the second-search test (3.9 and 0.6 cm apart, measured): neither search
///   explains them, so both run and the least-squares one is kept.
#[test]
fn the_first_search_begins_around_the_least_squares_fit_where_the_two_fits_of_the_walls_agree() {
    use bank::Around::{Fitted, FittedRobustly};
    let scenario = load("scenarios/corner.toml", &[]);
    let experiment = simulated("scenarios/corner.toml");
    let (search, apart) = run_first_search(&scenario, &experiment);
    let tolerance = bank::PULLED_WALLS * elocate::run::spread(&scenario).probe_length;
    assert!((tolerance - 0.0547).abs() < 1e-4, "{tolerance}");
    assert!(
        (apart - 0.0422).abs() < 2e-3,
        "bundled corner: {apart} m apart"
    );
    assert_eq!(search.searched, vec![Fitted]);
    assert!(search.starts.explained);
    assert_eq!(search.starts, first_search(&scenario, &experiment, Fitted));

    // The order searched. The least-squares search is kept on every record, and only a lone
    // search explains it.
    let (alone, both) = (&[Fitted][..], &[Fitted, FittedRobustly][..]);
    for (truth, seed, measured, order) in [
        (
            [-0.565, 0.235, 0.024, 0.170, 0.443, -0.054],
            225.0,
            0.0000,
            alone,
        ),
        (
            [-0.243, 0.225, 0.026, 0.133, 0.476, 0.070],
            605.0,
            0.0069,
            alone,
        ),
        (
            [-0.524, 0.337, 0.035, 0.129, 0.500, -0.018],
            155.0,
            0.0447,
            alone,
        ),
        (
            [0.481, 0.339, 0.022, 0.213, 0.511, -0.015],
            906.0,
            0.0001,
            alone,
        ),
        (
            [-0.117, 0.245, 0.018, 0.206, 0.501, 0.013],
            139.0,
            0.0385,
            both,
        ),
        (
            [-0.168, 0.282, 0.026, 0.220, 0.465, -0.017],
            538.0,
            0.0064,
            both,
        ),
    ] {
        let (scenario, experiment) = corner_record(truth, seed);
        let (search, apart) = run_first_search(&scenario, &experiment);
        assert!(
            apart < tolerance && (apart - measured).abs() < 2e-3,
            "seed {seed}: {apart} m apart (measured {measured})"
        );
        assert_eq!(search.searched, order, "seed {seed}");
        assert_eq!(search.starts.explained, order.len() == 1, "seed {seed}");
        assert_eq!(
            search.starts,
            first_search(&scenario, &experiment, Fitted),
            "seed {seed}"
        );
    }
}

/// `WithoutObject::distance_to` and `differs_from` compare the other states that are not angles
/// (a corner's walls, in metres) and ignore θc: walls 3 cm apart in dy lie 0.03 m apart and differ
/// at a tolerance of 2 cm and not at 5 cm, whatever their θc; the object's states do not count.
#[test]
fn two_worlds_without_an_object_differ_by_their_walls_alone() {
    use nalgebra::SVector;
    let system = elocate::scene::CornerSystem::new(
        load("scenarios/corner.toml", &[])
            .measurement_model::<3>()
            .unwrap(),
    );
    let world = |dy: f64, theta_c: f64, d: f64| bank::WithoutObject {
        x: SVector::<f64, 6>::from_column_slice(&[0.4, dy, theta_c, d, 0.3, 0.02]),
        around: bank::Around::Fitted,
    };
    let (a, b) = (world(0.20, 0.0, 0.3), world(0.23, 0.5, 5.0));
    assert!((a.distance_to(&system, &b) - 0.03).abs() < 1e-12);
    assert!(a.differs_from(&system, &b, 0.02));
    assert!(!a.differs_from(&system, &b, 0.05));
    assert!(!a.differs_from(&system, &world(0.20, 1.0, 1e3), 1e-12));
}

/// A large sphere (a = 31 mm), its centre 8.4 cm beside the path and wall y 17 cm from the
/// probe's start: its rows
/// pull the least-squares fit of the walls without an object off, and no fit of that fit's
/// search explains the record. The robust fit lies farther than `PULLED_WALLS` of the probe's
/// length from it, so its search is made first; it explains the record, and the least-squares
/// search is never made. (Found among 150 simulated corners drawn with large spheres near the
/// path and near wall y, by a build that made the least-squares search first: 4 made both
/// searches, and the robust one explained 3 of them; on this record that build took about 1.3
/// times as long, 11 pairs of whole processes.)
#[test]
fn where_the_object_pulls_the_least_squares_fit_off_the_robust_search_comes_first() {
    use bank::Around::{Fitted, FittedRobustly};
    let truth = [
        0.3003064206466692,
        0.2781209910943003,
        0.03126661317433374,
        0.17294597363530925,
        0.5199557374168637,
        -0.0215312892061498,
    ];
    let (scenario, experiment) = corner_record(truth, 5086.0);
    let (search, apart) = run_first_search(&scenario, &experiment);
    let tolerance = bank::PULLED_WALLS * elocate::run::spread(&scenario).probe_length;
    // Measured: 2.99 m apart (the least-squares fit moves wall x out of the way).
    assert!(
        apart > 1.0 && tolerance < 0.06,
        "{apart} m apart, tolerance {tolerance}"
    );
    assert_eq!(search.searched, vec![FittedRobustly]);
    assert!(!first_search(&scenario, &experiment, Fitted).explained);
    let robust = first_search(&scenario, &experiment, FittedRobustly);
    assert!(robust.explained);
    assert_eq!(search.starts, robust);
    let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
    // Measured: 0.14 mm.
    let error = final_error(&output);
    assert!(error < 1e-3, "final error {error} m");
}

/// Three simulated corners (the bundled scenario's probe, path and first estimates; each sphere
/// at least 2 cm inside both walls) where three unchecked Gauss–Newton steps, the fit of the
/// walls without an object until this session, left the walls far off: no grid fit around them
/// explained the record, and the best grid start that ran lay 53–357 mm from the truth. Fitted
/// until they converge, by least squares or robustly, the walls let the grid find the sphere:
/// both searches explain the record, and their best grid start lies within 1 cm of the truth
/// (measured 4.7, 0.04 and 0.03 mm, the same for both fits). The run needs no second search and
/// ends within 2 mm of the truth (measured 0.63, 0.21 and 0.04 mm) from a `grid` start.
#[test]
fn where_three_gauss_newton_steps_left_the_walls_astray_the_converged_fit_finds_the_sphere() {
    for (truth, seed, measured) in [
        ([-0.565, 0.235, 0.024, 0.170, 0.443, -0.054], 225.0, 0.63e-3),
        ([-0.243, 0.225, 0.026, 0.133, 0.476, 0.070], 605.0, 0.21e-3),
        ([-0.524, 0.337, 0.035, 0.129, 0.500, -0.018], 155.0, 0.04e-3),
    ] {
        let (scenario, experiment) = corner_record(truth, seed);
        // The best grid start that runs, and its object centre's distance from the truth's.
        let [theta, d, a, dy, dx, theta_c] = truth;
        let truth_state = [dx, dy, theta_c, d, theta, a];
        let start_off = |starts: &bank::Starts<6>| {
            let best = starts
                .candidates
                .iter()
                .find(|c| c.start.origin == Origin::Grid && c.screened.is_none())
                .expect("a grid start runs");
            position_error(
                &elocate::scene::CORNER,
                best.start.x.as_slice(),
                &truth_state,
            )
        };
        let least_squares = first_search(&scenario, &experiment, bank::Around::Fitted);
        let robust = first_search(&scenario, &experiment, bank::Around::FittedRobustly);
        assert!(least_squares.explained && robust.explained, "seed {seed}");
        let (ls_off, robust_off) = (start_off(&least_squares), start_off(&robust));
        assert!(
            ls_off < 1e-2 && robust_off < 1e-2,
            "seed {seed}: the best grid starts {ls_off} m (least squares) and {robust_off} m \
             (robust) off"
        );
        let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
        let search = output.search.as_ref().unwrap();
        assert_eq!(search.filter_start, Origin::Grid, "seed {seed}");
        assert!(
            search.hypotheses.iter().all(|h| h.origin != Origin::Regrid),
            "seed {seed}: a second search ran"
        );
        let error = final_error(&output);
        assert!(error < 2e-3, "seed {seed}: {error} m (measured {measured})");
    }
}

/// Two simulated corners where neither fit of the walls without an object, least squares or
/// robust, lets a grid fit explain the record. The second search, holding the walls where the
/// best filter found them and where the scenario puts them, ends within 2 mm of the truth
/// (measured 0.36 and 1.34 mm), from a `regrid` start. A second run of one of them gives the
/// same hypotheses and table, to the bit.
#[test]
fn where_no_fit_of_the_walls_explains_the_record_the_second_search_finds_the_sphere() {
    for (truth, seed, measured) in [
        ([-0.117, 0.245, 0.018, 0.206, 0.501, 0.013], 139.0, 0.36e-3),
        ([-0.168, 0.282, 0.026, 0.220, 0.465, -0.017], 538.0, 1.34e-3),
    ] {
        let (scenario, experiment) = corner_record(truth, seed);
        let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
        let search = output.search.as_ref().unwrap();
        assert_eq!(search.filter_start, Origin::Regrid, "seed {seed}");
        // The search around the scenario's walls runs beside the first bank, on the pool's
        // threads: the run is the same to the bit every time.
        if seed == 139.0 {
            let again = run(&scenario, &experiment, RunOptions::default()).expect("run");
            assert_eq!(again.search.as_ref(), Some(search), "seed {seed}");
            assert_eq!(
                again.filter().records,
                output.filter().records,
                "seed {seed}"
            );
        }
        let error = final_error(&output);
        assert!(error < 2e-3, "seed {seed}: {error} m (measured {measured})");
    }
}

/// On a simulated corner that searches twice (the seed-139 record of the test above), of the 16
/// `regrid` starts (8 at each place) 2 run; every other one lies more than `SCREEN_NATS` behind
/// the best fit of its screen or failed its fit. (The seed-906 record this test used searched
/// twice with three unchecked Gauss–Newton steps for the walls' fit; it now searches once.
/// Whether the two places are screened together is checked on the screen itself, by
/// `screening_two_searches_together_judges_each_fit_against_the_best_of_both`.)
#[test]
fn a_second_search_runs_only_the_starts_its_screen_keeps() {
    let (scenario, experiment) = corner_record([-0.117, 0.245, 0.018, 0.206, 0.501, 0.013], 139.0);
    let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
    let search = output.search.as_ref().unwrap();
    let regrid: Vec<_> = search
        .hypotheses
        .iter()
        .filter(|h| h.origin == Origin::Regrid)
        .collect();
    let ran = regrid.iter().filter(|h| h.screened.is_none()).count();
    assert_eq!((regrid.len(), ran), (16, 2));
    for h in regrid.iter().filter_map(|h| h.screened) {
        match h {
            Screened::Behind(deficit) => assert!(deficit > bank::SCREEN_NATS),
            Screened::NoFit => {}
            other => panic!("{other:?}"),
        }
    }
    // Measured: 0.360 mm.
    let error = final_error(&output);
    assert!(error < 2e-3, "{error} m");
}

#[test]
fn without_an_object_initial_the_fixtures_are_found() {
    // The corner: its walls break the mirror symmetry.
    let corner = "scenarios/corner.toml";
    let experiment = elocate::pipeline::load_experiment(&load(corner, &[]), None).unwrap();
    let text = std::fs::read_to_string(repo(corner)).unwrap().replace(
        "initial    = { dx = 0.40, dy = 0.20, theta_c = 0.1,   d = 0.20, theta = 0.40, a = 0.015 }",
        "initial    = { dx = 0.40, dy = 0.20, theta_c = 0.1 }",
    );
    let scenario = Scenario::parse(&repo(corner), text, &[]).unwrap();
    assert!(!scenario.filter.object_initial);
    let output = run(&scenario, &experiment, RunOptions::default()).unwrap();
    // Measured: 0.30 mm.
    assert!(final_error(&output) < 2e-3, "{}", final_error(&output));
    assert!(!output.search.as_ref().unwrap().ambiguous);

    // The sphere and the cube pass the axial probe, which cannot tell left from right: the
    // result is ambiguous, and one of the two mirror images is the truth.
    for (path, line) in [
        (
            "scenarios/sphere.toml",
            "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }\n",
        ),
        (
            "scenarios/cube.toml",
            "initial    = { d = 0.145, theta = 0.498, a = 0.001 }\n",
        ),
    ] {
        let original = std::fs::read_to_string(repo(path)).unwrap();
        assert!(original.contains(line), "{path}");
        let scenario = Scenario::parse(&repo(path), original.replace(line, ""), &[]).unwrap();
        let experiment = elocate::pipeline::load_experiment(&scenario, None).unwrap();
        let output = run(&scenario, &experiment, RunOptions::default()).unwrap();
        let search = output.search.as_ref().unwrap();
        assert!(search.ambiguous, "{path}");
        let best = hypothesis_errors(&output)
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        // Measured: 0.22 mm (sphere), 0.03 mm (cube).
        assert!(best < 2e-3, "{path}: {best}");
    }
}

#[test]
fn search_off_is_the_single_filter_from_the_initial() {
    let path = "scenarios/sphere.toml";
    let experiment = elocate::pipeline::load_experiment(&load(path, &[]), None).unwrap();
    let off = reconstruct(path, &["filter.search=off".into()], &experiment);
    assert!(off.search.is_none());
    assert_eq!(off.tables.len(), 1);
    let first = off.filter().records[0].state;
    // The first row is updated from the scenario's initial (0.146, 0.494, 0.0105).
    assert!(
        (first[0] - 0.146).abs() < 0.05 && first[1] > 0.0,
        "{first:?}"
    );
}

fn elocate() -> Command {
    Command::cargo_bin("elocate").unwrap()
}

#[test]
fn a_partly_given_object_initial_is_rejected_naming_the_missing_keys() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo("scenarios/sphere.toml"))
        .unwrap()
        .replace(
            "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }",
            "initial    = { d = 0.146 }",
        )
        .replace("../fixtures/", &format!("{}/", repo("fixtures").display()));
    let path = dir.path().join("partial.toml");
    std::fs::write(&path, text).unwrap();
    let output = elocate()
        .arg("run")
        .arg(&path)
        .arg("--out")
        .arg(dir.path().join("out"))
        .arg("--no-recording")
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("partial.toml:")
            && stderr.contains("filter.initial: missing states `theta`, `a`"),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists());
}

#[test]
fn the_bank_reports_its_hypotheses_and_the_sweep_table_its_verdict() {
    let dir = tempfile::tempdir().unwrap();
    elocate()
        .arg("run")
        .arg(repo("scenarios/corner.toml"))
        .arg("--out")
        .arg(dir.path())
        .arg("--no-recording")
        .assert()
        .success();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["search"], "bank");
    assert_eq!(summary["ambiguous"], false);
    let hypotheses = summary["hypotheses"].as_array().unwrap();
    assert!(hypotheses.len() >= 3);
    let likelihoods: Vec<f64> = hypotheses
        .iter()
        .filter(|h| h.get("pruned_at").is_none())
        .map(|h| h["log_likelihood"].as_f64().unwrap())
        .collect();
    assert!(
        likelihoods.windows(2).all(|w| w[0] >= w[1]),
        "{likelihoods:?}"
    );
    for h in hypotheses {
        for key in ["initial", "final"] {
            assert_eq!(h[key].as_object().unwrap().len(), 6);
        }
        assert!(h["nis_mean"].as_f64().unwrap() >= 0.0);
    }
    // The best hypothesis is the one estimates.csv holds.
    assert_eq!(hypotheses[0]["final"], summary["final"]);

    let table = dir.path().join("sweep.csv");
    elocate()
        .arg("sweep")
        .arg(repo("scenarios/sphere.toml"))
        .args(["--vary", "filter.initial.theta=0.494,-0.494"])
        .arg("--out")
        .arg(&table)
        .assert()
        .success();
    let text = std::fs::read_to_string(&table).unwrap();
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (ambiguous, count) = (column("ambiguous"), column("hypotheses"));
    for row in rows {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells[ambiguous], "true", "{row}");
        assert!(cells[count].parse::<usize>().unwrap() >= 2, "{row}");
    }
}

/// The screen (issue 11): the grid starts whose static-world fits lie more than
/// [`bank::SCREEN_NATS`] behind the best one are not run. The oracle is the bank without its
/// screen, every start's filter run side by side: on the bundled corner record it picks the
/// same winner, with the same log-likelihood and last state to the bit, and its own pruning
/// drops every screened start's filter, far behind. The verdict of the bank without an object
/// `initial` (one start runs, its rows streamed straight into the table) is that of the same
/// start run by the bank's own filters, to the bit.
#[test]
fn the_screen_drops_only_filters_the_unscreened_bank_drops_too() {
    use elocate::bank::Start;
    use elocate::scene::CornerSystem;
    use elocate::world::PathSummary;
    use nalgebra::SVector;

    let path = "scenarios/corner.toml";
    let scenario = load(path, &[]);
    let experiment = elocate::pipeline::load_experiment(&scenario, None).unwrap();
    let system = CornerSystem::new(scenario.measurement_model::<3>().unwrap());
    let settings = &scenario.filter;
    let template = settings.ukf::<6, 3>();
    let q = settings.process_sd::<6>();
    let inv_sd = SVector::<f64, 3>::from_fn(|i, _| 1.0 / settings.measurement_sd[i]);
    let base_sd = SVector::<f64, 6>::from_column_slice(&settings.initial_sd);
    let summary = PathSummary::of(&experiment).unwrap();
    let given = Start {
        x: template.x,
        sd: base_sd,
        origin: Origin::Initial,
    };
    let mirror = Start {
        x: bank::mirror(&given.x, 3),
        origin: Origin::Mirror,
        ..given
    };
    let rows = experiment.t.len();
    // The default bank: 8 starts, the grid's default budget of model evaluations.
    let starts_of = |scenario: &Scenario, given: &[Start<6>]| {
        bank::starts(
            &system,
            &experiment,
            &summary,
            &inv_sd,
            &scenario.filter.ukf::<6, 3>().x,
            &base_sd,
            &elocate::run::spread(scenario),
            given,
            8,
            bank::grid_evaluations(rows, 6),
            bank::Around::Fitted,
        )
        .candidates
    };
    let candidates = starts_of(&scenario, &[given, mirror]);
    assert_eq!(candidates.len(), 8);
    let screened: Vec<_> = candidates.iter().filter(|c| c.screened.is_some()).collect();
    // Measured: 5 of the 6 grid starts, two about 10⁸ nats behind and three whose fits failed,
    // and the two given starts, since the best grid fit explains the record to its noise
    // (χ² 7,574 over 7,503 cells: 0.63 σ above its expectation).
    assert_eq!(screened.len(), 7);
    for c in &screened {
        match (c.start.origin, c.screened) {
            (Origin::Grid, Some(Screened::Behind(d))) => assert!(d > 1e6, "{d}"),
            (Origin::Grid, Some(Screened::NoFit)) => {}
            (Origin::Initial | Origin::Mirror, Some(Screened::Explained { chi2, cells })) => {
                assert_eq!(cells, 7503);
                assert!(bank::explains(chi2, cells, 6), "χ² {chi2}");
            }
            other => panic!("unexpected screen {other:?}"),
        }
    }

    let frames = elocate::experiment::frame_rows(rows, 200);
    let side_by_side = |starts: &[Start<6>]| {
        bank::run_bank(&system, &template, &q, &experiment, starts, &frames, false).unwrap()
    };
    let all: Vec<Start<6>> = candidates.iter().map(|c| c.start).collect();
    let running: Vec<Start<6>> = candidates
        .iter()
        .filter(|c| c.screened.is_none())
        .map(|c| c.start)
        .collect();
    let unscreened = bank::judge(&system, side_by_side(&all), Some(&given), &summary.last);
    let screened_verdict =
        bank::judge(&system, side_by_side(&running), Some(&given), &summary.last);
    let (a, b) = (&unscreened.outcomes[0], &screened_verdict.outcomes[0]);
    assert_eq!(a.start, b.start);
    assert_eq!(a.log_likelihood.to_bits(), b.log_likelihood.to_bits());
    assert_eq!(a.last, b.last);
    // Every screened start's filter, run anyway, is dropped by the bank's own pruning before the
    // end. The grid's are far behind (measured: at rows 625 to 1,499 of 2,501; a fit that
    // failed leaves its cell's wide start, whose filter takes longest to fall behind). The given
    // ones never come near the winner: `initial` is dropped 1,506 nats behind at row 1,625, and
    // its mirror image merges into the winner at row 2,000, 493 nats behind.
    for c in &screened {
        let outcome = unscreened
            .outcomes
            .iter()
            .find(|o| o.start == c.start)
            .unwrap();
        let (row, _) = outcome.pruned_at.expect("pruned");
        assert!(row + 1 < rows, "pruned at row {row}");
        let margin = match c.start.origin {
            Origin::Grid => bank::PRUNE_NATS,
            _ => 400.0,
        };
        assert!(
            outcome.log_likelihood < a.log_likelihood - margin,
            "{:?} {} nats behind",
            c.start.origin,
            a.log_likelihood - outcome.log_likelihood
        );
    }

    // Without an object initial: one start runs, its rows streamed into the table.
    let text = std::fs::read_to_string(repo(path)).unwrap().replace(
        "initial    = { dx = 0.40, dy = 0.20, theta_c = 0.1,   d = 0.20, theta = 0.40, a = 0.015 }",
        "initial    = { dx = 0.40, dy = 0.20, theta_c = 0.1 }",
    );
    let bare = Scenario::parse(&repo(path), text, &[]).unwrap();
    let output = run(&bare, &experiment, RunOptions::default()).unwrap();
    let search = output.search.as_ref().unwrap();
    assert_eq!(
        search
            .hypotheses
            .iter()
            .filter(|h| h.screened.is_none())
            .count(),
        1
    );
    let candidates = starts_of(&bare, &[]);
    let only: Vec<Start<6>> = candidates
        .iter()
        .filter(|c| c.screened.is_none())
        .map(|c| c.start)
        .collect();
    assert_eq!(only.len(), 1);
    let by_the_bank = &side_by_side(&only)[0];
    let best = &search.hypotheses[0];
    assert_eq!(
        best.log_likelihood.to_bits(),
        by_the_bank.log_likelihood.to_bits()
    );
    assert_eq!(best.final_state, by_the_bank.last.as_slice());
    let last = output.filter().records.last().unwrap();
    assert_eq!(&last.state[..6], by_the_bank.last.as_slice());
}

/// The goodness-of-fit rule that lets the bank leave the given starts out, against its closed
/// form: χ² ≤ ν + 4 √(2ν) with ν = cells − states.
/// Two searches' grid starts screened together, against the closed form: each fit's deficit is
/// its cost less the best cost of both searches (nats), a start more than `SCREEN_NATS` behind
/// is left out, a failed fit is left out once any fit succeeded, and a given start is kept.
#[test]
fn screening_two_searches_together_judges_each_fit_against_the_best_of_both() {
    use elocate::bank::{Candidate, Start, screen_together};
    use nalgebra::SVector;
    let start = |origin| Start::<6> {
        x: SVector::zeros(),
        sd: SVector::repeat(1.0),
        origin,
    };
    let candidate = |origin, fit_nats, screened| Candidate {
        start: start(origin),
        screened,
        fit_nats,
    };
    // The first search's best fit (12,000 nats) ran against its own best; the second search's
    // best (10,500) is 1,500 behind the other's best (9,000), and its failed fit ran because
    // none of its own succeeded.
    let mut candidates = vec![
        candidate(Origin::Regrid, Some(9_000.0), None),
        candidate(Origin::Regrid, Some(9_999.0), None),
        candidate(
            Origin::Regrid,
            Some(10_000.5),
            Some(Screened::Behind(1000.5)),
        ),
        candidate(Origin::Regrid, Some(10_500.0), None),
        candidate(Origin::Regrid, None, None),
        candidate(Origin::Initial, None, None),
    ];
    screen_together(&mut candidates);
    let verdicts: Vec<Option<Screened>> = candidates.iter().map(|c| c.screened).collect();
    assert_eq!(
        verdicts,
        [
            None,
            None,
            Some(Screened::Behind(1000.5)),
            Some(Screened::Behind(1500.0)),
            Some(Screened::NoFit),
            None,
        ]
    );
    // Without a successful fit nothing is screened: every grid start runs.
    let mut failed = vec![candidate(Origin::Grid, None, Some(Screened::NoFit))];
    screen_together(&mut failed);
    assert_eq!(failed[0].screened, None);
}

#[test]
fn explains_is_chi_squared_within_four_standard_deviations() {
    use elocate::bank::explains;
    // ν = 100: the bound is 100 + 4 √200 = 156.5685.
    assert!(explains(156.56, 106, 6));
    assert!(!explains(156.58, 106, 6));
    assert!(explains(0.0, 106, 6));
    // No degrees of freedom left: nothing is explained.
    assert!(!explains(0.0, 6, 6));
    assert!(!explains(0.0, 3, 6));
}

/// The rule accepts what noise alone leaves and rejects a world 2 mm off: on the bundled corner
/// record (simulated with noise of the filter's σ), the true static world's χ² over every row
/// is within its bound, and a sphere moved 2 mm farther is not.
#[test]
fn the_true_world_explains_its_record_and_one_two_millimetres_off_does_not() {
    use elocate::bank::explains;
    use elocate::refine::{Record, residual_cost};
    use elocate::scene::CornerSystem;
    use nalgebra::SVector;

    let scenario = load("scenarios/corner.toml", &[]);
    let experiment = elocate::pipeline::load_experiment(&scenario, None).unwrap();
    let system = CornerSystem::new(scenario.measurement_model::<3>().unwrap());
    let inv_sd = SVector::<f64, 3>::from_fn(|i, _| 1.0 / scenario.filter.measurement_sd[i]);
    let poses = elocate::world::dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
    let record = Record {
        poses: &poses,
        experiment: &experiment,
        inv_sd,
        rows: None,
    };
    let truth = SVector::<f64, 6>::from_column_slice(scenario.truth.as_ref().unwrap());
    let (chi2, cells) = residual_cost(&system, &record, &truth).unwrap();
    assert_eq!(cells, 7503);
    // Measured: χ² = 7,432, 0.53 σ below ν = 7,497.
    assert!(explains(chi2, cells, 6), "χ² {chi2}");
    assert!(
        (chi2 - 7497.0).abs() < 2.0 * (2.0 * 7497.0_f64).sqrt(),
        "χ² {chi2}"
    );
    let mut off = truth;
    off[3] += 2e-3;
    let (chi2, _) = residual_cost(&system, &record, &off).unwrap();
    // Measured: 2.8 × 10⁶.
    assert!(!explains(chi2, cells, 6), "χ² {chi2}");
}

/// Two filters that settle in one basin a few millimetres apart are one answer, not an
/// ambiguity. On a noisier corner record (0.5 µA of noise, the filter told 1 µA) two grid
/// hypotheses end 4.0 mm and 0.09 nats apart (measured), each within the other's σ. The 3 mm
/// rule alone called such records ambiguous (measured: 4 of 12 noisy records); the centres' own
/// uncertainty now decides ([`elocate::bank::elsewhere`]).
#[test]
fn two_filters_in_one_basin_a_few_millimetres_apart_are_not_ambiguous() {
    use elocate::bank;
    let overrides = [
        set("simulate.noise_sd", 5e-7),
        set("simulate.seed", 1.0),
        set("truth.initial.theta", -0.5),
        set("filter.measurement_sd", 1e-6),
    ];
    let scenario = load("scenarios/corner.toml", &overrides);
    let experiment = elocate::simulate::simulate(&scenario, None).expect("simulate");
    let output = run(&scenario, &experiment, RunOptions::default()).expect("run");
    let search = output.search.as_ref().unwrap();
    let complete: Vec<_> = search
        .hypotheses
        .iter()
        .filter(|h| h.pruned_at.is_none() && h.failure.is_none())
        .collect();
    assert!(complete.len() >= 2, "{} complete", complete.len());
    let (best, second) = (complete[0], complete[1]);
    let apart = position_error(output.scene, &best.final_state, &second.final_state);
    assert!(apart > bank::SAME_PLACE && apart < 5e-3, "{apart} m apart");
    let deficit = best.log_likelihood - second.log_likelihood;
    assert!(deficit < bank::AMBIGUITY_NATS, "{deficit} nats");
    assert!(!search.ambiguous);
    assert_eq!(search.runner_up, None);
    // Measured: 1.00 mm.
    assert!(final_error(&output) < 2e-3, "{} m", final_error(&output));
}

/// [`elocate::bank::elsewhere`] against the closed form: for polar centres c = d (cos θ, sin θ),
/// J = [[cos θ, −d sin θ], [sin θ, d cos θ]] on (d, θ), and two hypotheses are elsewhere when
/// their centres are more than 3 mm apart and Δcᵀ (J_a P_a J_aᵀ + J_b P_b J_bᵀ)⁻¹ Δc > χ²₂(0.99).
#[test]
fn elsewhere_is_the_centres_mahalanobis_distance_beyond_three_millimetres() {
    use elocate::bank::{self, Origin, Outcome, Start};
    use elocate::scene::CornerSystem;
    use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

    let scenario = load("scenarios/corner.toml", &[]);
    let system = CornerSystem::new(scenario.measurement_model::<3>().unwrap());
    let outcome = |d: f64, theta: f64, sd_d: f64, sd_theta: f64| {
        let x = SVector::<f64, 6>::from_column_slice(&[0.1, 0.36, -1.57, d, theta, 0.03]);
        let mut sd = SVector::<f64, 6>::repeat(1e-3);
        sd[3] = sd_d;
        sd[4] = sd_theta;
        Outcome {
            start: Start {
                x,
                sd,
                origin: Origin::Grid,
            },
            last: x,
            last_p: SMatrix::from_diagonal(&sd.component_mul(&sd)),
            log_likelihood: 0.0,
            nis_mean: 0.0,
            pruned_at: None,
            failure: None,
            screened: None,
            track: Vec::new(),
            rows: Vec::new(),
            projections: 0,
            repairs: 0,
        }
    };
    let closed_form = |a: &Outcome<6>, b: &Outcome<6>| {
        let center = |o: &Outcome<6>| {
            let (d, t) = (o.last[3], o.last[4]);
            Vector2::new(d * t.cos(), d * t.sin())
        };
        let covariance = |o: &Outcome<6>| {
            let (d, t) = (o.last[3], o.last[4]);
            let j = Matrix2::new(t.cos(), -d * t.sin(), t.sin(), d * t.cos());
            let p = o.last_p.fixed_view::<2, 2>(3, 3).into_owned();
            j * p * j.transpose()
        };
        let delta = center(a) - center(b);
        let chi2 = delta.dot(&((covariance(a) + covariance(b)).try_inverse().unwrap() * delta));
        (delta.norm(), chi2)
    };
    // (d, θ, σ_d, σ_θ) of the best, of the other, and whether they are elsewhere.
    let (loose, tight) = ((2.6e-3, 0.022), (3e-4, 2.5e-3));
    let cases = [
        // A pair 3.4 mm apart, each within the other's σ of about 2.6 mm (a noisy record's).
        ((0.1166, -2.1775, loose), (0.1193, -2.1600, loose), false),
        // The same pair, each known to 0.3 mm: elsewhere.
        ((0.1166, -2.1775, tight), (0.1193, -2.1600, tight), true),
        // One known to 0.3 mm, the other as loosely as above: the same answer.
        ((0.1166, -2.1775, tight), (0.1193, -2.1600, loose), false),
        // A mirror image, 0.2 m away.
        ((0.1166, -2.1775, loose), (0.1166, 2.1775, loose), true),
        // Within 3 mm: the same place whatever the σ.
        (
            (0.1166, -2.1775, (1e-5, 1e-5)),
            (0.1186, -2.1775, (1e-5, 1e-5)),
            false,
        ),
    ];
    for ((d_a, t_a, sd_a), (d_b, t_b, sd_b), expected) in cases {
        let (a, b) = (
            outcome(d_a, t_a, sd_a.0, sd_a.1),
            outcome(d_b, t_b, sd_b.0, sd_b.1),
        );
        let (distance, chi2) = closed_form(&a, &b);
        let by_closed_form = distance > bank::SAME_PLACE && chi2 > bank::DISTINCT_CHI2;
        assert_eq!(by_closed_form, expected, "{distance} m, χ² {chi2}");
        assert_eq!(
            bank::elsewhere(&system, &a, &b),
            expected,
            "{distance} m, χ² {chi2}"
        );
        assert_eq!(bank::elsewhere(&system, &b, &a), expected, "symmetric");
    }
    // The noisy pair lies well inside the 99 % region (measured: χ² 1.7), the tight pair far
    // outside it (χ² 65).
    let pair = |sd: (f64, f64)| {
        closed_form(
            &outcome(0.1166, -2.1775, sd.0, sd.1),
            &outcome(0.1193, -2.1600, sd.0, sd.1),
        )
        .1
    };
    assert!(pair(loose) < 3.0, "χ² {}", pair(loose));
    assert!(
        pair(tight) > 5.0 * bank::DISTINCT_CHI2,
        "χ² {}",
        pair(tight)
    );
}
