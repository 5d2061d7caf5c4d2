//! A fixed-work harness for instruction counting (`valgrind --tool=cachegrind`): 20,000 UKF
//! steps of the sphere (L = 1 or 8) or corner (L = 8) scene. Timings on a shared VM are noisy;
//! instruction counts are repeatable. Usage: `cargo run --release --example steps -- s1|s8|c8`.

use elocate::filter::System;
use elocate::scenario::Scenario;
use elocate::scene::{Control, CornerSystem, SphereSystem};
use nalgebra::SVector;
fn run<const N: usize, S: System<N, 3, Control = Control>>(
    sys: &S,
    s: &Scenario,
    steps: usize,
) -> f64 {
    let f = &s.filter;
    let mut ukf = f.ukf::<N, 3>();
    ukf.p *= 0.01;
    let truth = SVector::<f64, N>::from_iterator(s.truth.clone().unwrap());
    let z = sys.observe(&truth).unwrap();
    let q = f.process_sd::<N>();
    let mut acc = 0.0;
    for _ in 0..steps {
        let mut u = ukf.clone();
        u.update(sys, &z).unwrap();
        u.predict(
            sys,
            &Control {
                v: 0.04,
                omega: 0.01,
            },
            0.01,
            &q,
        )
        .unwrap();
        acc += u.x[0];
    }
    acc
}
fn main() {
    let which = std::env::args().nth(1).unwrap();
    let steps = 20000;
    let load = |n: &str, o: &[&str]| {
        Scenario::load(
            std::path::Path::new(&format!("{}/scenarios/{n}", env!("CARGO_MANIFEST_DIR"))),
            &o.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        )
        .unwrap()
    };
    let m = |s: &Scenario| s.measurement_model::<3>().unwrap();
    let r = match which.as_str() {
        "s1" => {
            let s = load("sphere.toml", &[]);
            run::<3, _>(&SphereSystem::new(m(&s)), &s, steps)
        }
        "s8" => {
            let s = load("sphere.toml", &["model.multipole_order=8"]);
            run::<3, _>(&SphereSystem::new(m(&s)), &s, steps)
        }
        _ => {
            let s = load("corner.toml", &["model.multipole_order=8"]);
            run::<6, _>(&CornerSystem::new(m(&s)), &s, steps)
        }
    };
    println!("{r}");
}
