//! Criterion benchmarks (`cargo bench`): one evaluation of h (sphere and corner); h at a corner
//! step's 13 sigma points, as one batch of lanes and one by one; one UKF step
//! (update + predict) of the sphere scene at L = 1 and L = 8 and of the corner scene at L = 1
//! and L = 8; a full run of a 25,001-row corner record (25 s at 1 kHz) with the bank, without
//! and with the recording, and with the single filter; sweep throughput at 1 and 2 jobs; the bank
//! of hypotheses against the single filter on each bundled scenario; a 1,000-run sweep of the
//! corner fixture (runs/s); and the static-world refinement of the corner fixture.

use criterion::{BatchSize, Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use elocate::filter::{System, Ukf};
use elocate::model::MeasurementModel;
use elocate::output::experiment_csv;
use elocate::pipeline::{RunRequest, execute_run};
use elocate::scenario::Scenario;
use elocate::scene::{Control, CornerSystem, SphereSystem};
use nalgebra::SVector;
use std::path::{Path, PathBuf};

fn scenario(name: &str, overrides: &[&str]) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name);
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load(&path, &overrides).expect("bundled scenario")
}

fn model(s: &Scenario) -> MeasurementModel<3> {
    s.measurement_model::<3>()
        .expect("a probe with 3 receivers")
}

fn filter<const N: usize>(s: &Scenario) -> Ukf<N, 3> {
    // A tenth of the initial spread: the steady stepping of a converging run.
    let mut ukf = s.filter.ukf::<N, 3>();
    ukf.p *= 0.01;
    ukf
}

fn bench_step<const N: usize, S: System<N, 3, Control = Control>>(
    c: &mut Criterion,
    name: &str,
    system: &S,
    s: &Scenario,
) {
    let ukf = filter::<N>(s);
    let truth = SVector::<f64, N>::from_iterator(s.truth.clone().expect("truth"));
    let z = system.observe(&truth).expect("currents");
    let q = s.filter.process_sd::<N>();
    let control = Control {
        v: 0.04,
        omega: 0.01,
    };
    let mut group = c.benchmark_group("ukf_step");
    group.throughput(Throughput::Elements(1));
    group.bench_function(name, |b| {
        b.iter_batched_ref(
            || ukf.clone(),
            |u| {
                u.update(system, &z).expect("update");
                u.predict(system, &control, 0.01, &q).expect("predict");
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
}

fn ukf_steps(c: &mut Criterion) {
    let sphere = scenario("sphere.toml", &[]);
    bench_step::<3, _>(c, "sphere_L1", &SphereSystem::new(model(&sphere)), &sphere);
    let sphere8 = scenario("sphere.toml", &["model.multipole_order=8"]);
    bench_step::<3, _>(
        c,
        "sphere_L8",
        &SphereSystem::new(model(&sphere8)),
        &sphere8,
    );
    let corner = scenario("corner.toml", &[]);
    bench_step::<6, _>(c, "corner_L1", &CornerSystem::new(model(&corner)), &corner);
    let corner8 = scenario("corner.toml", &["model.multipole_order=8"]);
    bench_step::<6, _>(
        c,
        "corner_L8",
        &CornerSystem::new(model(&corner8)),
        &corner8,
    );
}

/// One evaluation of the measurement model h: the corner scene's true state at L = 1 and L = 8,
/// and the sphere's at L = 1.
fn measurements(c: &mut Criterion) {
    let mut group = c.benchmark_group("observe");
    group.throughput(Throughput::Elements(1));
    for (name, file, order) in [
        ("sphere_L1", "sphere.toml", 1),
        ("corner_L1", "corner.toml", 1),
        ("corner_L8", "corner.toml", 8),
    ] {
        let s = scenario(file, &[&format!("model.multipole_order={order}")]);
        let truth: Vec<f64> = s.truth.clone().expect("truth");
        if file == "corner.toml" {
            let system = CornerSystem::new(model(&s));
            let x = SVector::<f64, 6>::from_iterator(truth);
            group.bench_function(name, |b| {
                b.iter(|| System::<6, 3>::observe(&system, std::hint::black_box(&x)))
            });
        } else {
            let system = SphereSystem::new(model(&s));
            let x = SVector::<f64, 3>::from_iterator(truth);
            group.bench_function(name, |b| {
                b.iter(|| System::<3, 3>::observe(&system, std::hint::black_box(&x)))
            });
        }
    }
    group.finish();
}

/// h at the 13 sigma points of a corner step at L = 1: through the model's batch of lanes (what
/// the filter does) and one point at a time (the one-world path, `observe_each`).
fn sigma_point_measurements(c: &mut Criterion) {
    let s = scenario("corner.toml", &[]);
    let system = CornerSystem::new(model(&s));
    let ukf = filter::<6>(&s);
    let center = SVector::<f64, 6>::from_iterator(s.truth.clone().expect("truth"));
    let factor = ukf.p.cholesky().expect("P > 0").l();
    let spread = factor * (6.0 + ukf.weights.lambda).sqrt();
    let plus = nalgebra::SMatrix::<f64, 6, 6>::from_fn(|r, i| center[r] + spread[(r, i)]);
    let minus = nalgebra::SMatrix::<f64, 6, 6>::from_fn(|r, i| center[r] - spread[(r, i)]);
    let mut group = c.benchmark_group("observe_sigma");
    group.throughput(Throughput::Elements(13));
    group.bench_function("corner_L1_lanes", |b| {
        b.iter(|| {
            System::<6, 3>::observe_sigma(
                &system,
                std::hint::black_box(&center),
                std::hint::black_box(&plus),
                std::hint::black_box(&minus),
            )
        })
    });
    group.bench_function("corner_L1_one_by_one", |b| {
        b.iter(|| {
            elocate::filter::observe_each(
                std::hint::black_box(&center),
                std::hint::black_box(&plus),
                std::hint::black_box(&minus),
                |x| System::<6, 3>::observe(&system, x),
            )
        })
    });
    group.finish();
}

/// The 25,001-row corner record (25 s at 1 kHz), simulated once into a temporary folder.
fn corner_record(dir: &Path) -> PathBuf {
    let s = scenario("corner.toml", &["simulate.dt=0.001"]);
    let experiment = elocate::simulate::simulate(&s, None).expect("simulate");
    assert_eq!(experiment.rows(), 25_001);
    let csv = dir.join("corner-1khz.csv");
    std::fs::write(&csv, experiment_csv(&experiment, s.state_names())).expect("write");
    csv
}

fn full_runs(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let csv = corner_record(dir.path());
    let mut group = c.benchmark_group("corner_run_25001_rows");
    group.sample_size(10);
    group.throughput(Throughput::Elements(25_001));
    // The bank without and with the recording, and the single filter (its CSV read ahead).
    for (name, recording, search) in [
        ("without_recording", false, None),
        ("with_recording", true, None),
        (
            "search_off_without_recording",
            false,
            Some("filter.search=off"),
        ),
    ] {
        let request = RunRequest {
            scenario: Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/corner.toml"),
            data: Some(csv.clone()),
            out: Some(dir.path().join("out")),
            recording,
            overrides: search.into_iter().map(str::to_string).collect(),
            ..RunRequest::default()
        };
        group.bench_function(name, |b| b.iter(|| execute_run(&request).expect("run")));
    }
    group.finish();
}

fn sweeps(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sphere.toml");
    let plan = elocate::sweep::SweepPlan::new(
        &path,
        &[elocate::sweep::parse_axis("filter.alpha=0.5,1").expect("axis")],
        Some("1..4".parse().expect("seeds")),
        &[],
        &[],
        None,
    )
    .expect("plan");
    let mut group = c.benchmark_group("sweep_8_runs");
    group.sample_size(10);
    group.throughput(Throughput::Elements(plan.variants.len() as u64));
    for jobs in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .expect("pool");
        group.bench_function(format!("jobs_{jobs}"), |b| {
            b.iter(|| pool.install(|| elocate::sweep::execute(&plan, false)))
        });
    }
    group.finish();
}

/// A 1,000-run in-process sweep of the 2,501-row corner fixture at L = 1 with the single filter
/// (`search = "off"`, `measurement_sd` varied over 1,000 values), on the default rayon pool:
/// runs/s, to set beside one filter's own cost (`bank_vs_single/corner_off`), since a sweep
/// reads, filters and summarises each run in process.
fn sweep_1000(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/corner.toml");
    let plan = elocate::sweep::SweepPlan::new(
        &path,
        &[elocate::sweep::parse_axis("filter.measurement_sd=1.9e-7:2.1e-7:1000").expect("axis")],
        None,
        &[],
        &["filter.search=off".to_string()],
        None,
    )
    .expect("plan");
    assert_eq!(plan.variants.len(), 1000);
    let mut group = c.benchmark_group("sweep_1000");
    group.sample_size(10);
    group.sampling_mode(SamplingMode::Flat);
    group.measurement_time(std::time::Duration::from_secs(60));
    group.throughput(Throughput::Elements(1000));
    group.bench_function("corner_off", |b| {
        b.iter(|| elocate::sweep::execute(&plan, false))
    });
    group.finish();
}

/// The bank of hypotheses against the single filter (`search = "off"`) on each bundled scenario,
/// in process (parse and filter, no outputs): the budget is 10× one filter.
fn bank_against_single_filter(c: &mut Criterion) {
    let mut group = c.benchmark_group("bank_vs_single");
    group.sample_size(10);
    for name in ["sphere", "cube", "corner"] {
        for search in ["off", "bank"] {
            let s = scenario(
                &format!("{name}.toml"),
                &[&format!("filter.search={search}")],
            );
            let experiment = elocate::pipeline::load_experiment(&s, None).expect("fixture");
            group.bench_function(format!("{name}_{search}"), |b| {
                b.iter(|| {
                    elocate::run::run(&s, &experiment, elocate::run::RunOptions::default())
                        .expect("run")
                })
            });
        }
    }
    group.finish();
}

/// The static-world refinement of the 2,501-row corner fixture, seeded as `run --refine` seeds
/// it: the (bank's) filter's last estimate taken back to the first row (the budget is
/// 50 ms).
fn refinement(c: &mut Criterion) {
    use elocate::world::StaticWorld;
    let s = scenario("corner.toml", &[]);
    let experiment = elocate::pipeline::load_experiment(&s, None).expect("fixture");
    let output =
        elocate::run::run(&s, &experiment, elocate::run::RunOptions::default()).expect("run");
    let system = CornerSystem::new(model(&s));
    let poses = elocate::world::dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
    let last = output.filter().records.last().expect("rows");
    let x_last = SVector::<f64, 6>::from_column_slice(&last.state[..6]);
    let seed = system.transport_back(&x_last, &poses[poses.len() - 1]);
    let record = elocate::refine::Record {
        poses: &poses,
        experiment: &experiment,
        inv_sd: SVector::<f64, 3>::from_fn(|i, _| 1.0 / s.filter.measurement_sd[i]),
        rows: None,
    };
    let mut group = c.benchmark_group("refinement");
    group.sample_size(20);
    group.bench_function("corner_2501_rows", |b| {
        b.iter(|| elocate::refine::fit(&system, &record, &seed).expect("fit"))
    });
    group.finish();
}

criterion_group!(
    benches,
    ukf_steps,
    measurements,
    sigma_point_measurements,
    full_runs,
    sweeps,
    sweep_1000,
    bank_against_single_filter,
    refinement
);
criterion_main!(benches);
