//! The hot path allocates nothing: a counting global allocator watches 1,000 UKF steps (update and
//! predict) of the sphere scene at L = 1 and L = 8 and of the corner scene at L = 8.

use elocate::filter::System;
use elocate::model::MeasurementModel;
use elocate::scenario::Scenario;
use elocate::scene::{Control, CornerSystem, SphereSystem};
use nalgebra::SVector;
use std::alloc::{GlobalAlloc, Layout, System as SystemAllocator};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { SystemAllocator.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { SystemAllocator.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn scenario(name: &str, overrides: &[&str]) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name);
    Scenario::load(
        &path,
        &overrides.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
    )
    .unwrap()
}

fn model(s: &Scenario) -> MeasurementModel<3> {
    s.measurement_model::<3>()
        .expect("a probe with 3 receivers")
}

fn allocations_in_steps<const N: usize, S: System<N, 3, Control = Control>>(
    system: &S,
    s: &Scenario,
) -> usize {
    let q = s.filter.process_sd::<N>();
    let truth = SVector::<f64, N>::from_iterator(s.truth.clone().unwrap());
    let z = system.observe(&truth).unwrap();
    let mut ukf = s.filter.ukf::<N, 3>();
    let control = Control {
        v: 0.04,
        omega: 0.02,
    };
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for _ in 0..1000 {
        ukf.update(system, &z).unwrap();
        ukf.predict(system, &control, 0.01, &q).unwrap();
    }
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

#[test]
fn ukf_steps_allocate_nothing() {
    let sphere = scenario("sphere.toml", &[]);
    assert_eq!(
        allocations_in_steps::<3, _>(&SphereSystem::new(model(&sphere)), &sphere),
        0
    );
    let sphere8 = scenario("sphere.toml", &["model.multipole_order=8"]);
    assert_eq!(
        allocations_in_steps::<3, _>(&SphereSystem::new(model(&sphere8)), &sphere8),
        0
    );
    let corner = scenario("corner.toml", &["model.multipole_order=8"]);
    assert_eq!(
        allocations_in_steps::<6, _>(&CornerSystem::new(model(&corner)), &corner),
        0
    );
}
