//! Every scene is one definition: its angle flags, object, walls and contrast indices are those
//! the filter's systems use, its world is what the systems observe, and its drawn geometry of a
//! known state has the expected numbers.

use crate::common;

use common::repo;
use elocate::model::{Corner, MeasurementModel, World};
use elocate::scenario::Scenario;
use elocate::scene::{
    CORNER, CORNER_CHI, CUBE, CUBE_CHI, CornerSystem, Drawn, SCENES, SPHERE, SPHERE_CHI, Scene,
    SceneKind, Shape, SphereSystem,
};
use elocate::world::StaticWorld;
use nalgebra::{SVector, Vector2};
use std::f64::consts::FRAC_PI_2;

fn model() -> MeasurementModel<3> {
    Scenario::load(&repo("scenarios/sphere.toml"), &[])
        .expect("the bundled scenario")
        .measurement_model::<3>()
        .expect("three receivers")
}

/// A state of `scene` clear of the default probe: walls 0.4 m ahead and 0.2 m left, a sphere
/// 0.25 m away at 0.3 rad of radius 2 cm, χ = 0.5.
fn state_of(scene: &Scene) -> Vec<f64> {
    let mut state = vec![0.0; scene.len()];
    if let Some(w) = scene.walls {
        state[w..w + 3].copy_from_slice(&[0.4, 0.2, 0.1]);
    }
    state[scene.object_states()].copy_from_slice(&[0.25, 0.3, 0.02]);
    if let Some(c) = scene.contrast {
        state[c] = 0.5;
    }
    state
}

fn agrees<const N: usize, S: StaticWorld<N, 3>>(
    scene: &Scene,
    system: &S,
    model: &MeasurementModel<3>,
) {
    assert_eq!(scene.len(), N, "{}", scene.name());
    for i in 0..N + 2 {
        assert_eq!(
            scene.is_angle(i),
            system.is_angle(i),
            "{} state {i}",
            scene.name()
        );
    }
    assert_eq!(scene.object, system.object_offset(), "{}", scene.name());
    assert_eq!(scene.contrast, system.contrast_index(), "{}", scene.name());
    let state = state_of(scene);
    let x = SVector::<f64, N>::from_column_slice(&state);
    let world = scene.world(&state);
    let expected = match scene.chi(&state) {
        Some(chi) => model.currents_with_contrast(&world, chi),
        None => model.currents(&world),
    };
    assert_eq!(system.observe(&x), expected, "{}", scene.name());
    assert_eq!(system.center(&x), scene.center(&state), "{}", scene.name());
}

#[test]
fn every_definition_agrees_with_its_system() {
    let model = model();
    let sphere = SphereSystem::new(model.clone());
    let corner = CornerSystem::new(model.clone());
    agrees::<3, _>(&SPHERE, &sphere, &model);
    agrees::<4, _>(&SPHERE_CHI, &sphere, &model);
    agrees::<3, _>(&CUBE, &sphere, &model);
    agrees::<4, _>(&CUBE_CHI, &sphere, &model);
    agrees::<6, _>(&CORNER, &corner, &model);
    agrees::<7, _>(&CORNER_CHI, &corner, &model);
    for kind in [SceneKind::Sphere, SceneKind::Cube, SceneKind::Corner] {
        for chi in [false, true] {
            let scene = kind.scene(chi);
            assert!(SCENES.contains(&scene));
            assert_eq!(scene.contrast.is_some(), chi);
        }
    }
}

#[test]
fn the_drawn_geometry_of_a_known_state() {
    // A sphere 0.2 m away straight to the left, radius 3 cm.
    let shapes = SPHERE.shapes(&[0.2, FRAC_PI_2, 0.03], Drawn::Estimate);
    let [Shape::Circle { center, radius }] = shapes[..] else {
        panic!("one circle: {shapes:?}")
    };
    assert!((center - Vector2::new(0.0, 0.2)).norm() < 1e-15, "{center}");
    assert_eq!(radius, 0.03);

    // The true cube of side 4 cm, the sensor turned by 0.25 rad in the world: a square turned
    // back by 0.25 rad; its estimate stays the equivalent sphere's circle.
    let state = [0.3, 0.0, 0.0256];
    let truth = Drawn::Truth {
        side: Some(0.04),
        heading: 0.25,
    };
    assert_eq!(
        CUBE.shapes(&state, truth),
        [Shape::Square {
            center: Vector2::new(0.3, 0.0),
            side: 0.04,
            angle: -0.25
        }]
    );
    assert!(matches!(
        CUBE.shapes(&state, Drawn::Estimate)[..],
        [Shape::Circle { radius: 0.0256, .. }]
    ));
    // A true sphere is drawn as its circle whatever the side.
    assert!(matches!(
        SPHERE.shapes(&state, truth)[..],
        [Shape::Circle { .. }]
    ));

    // The corner: the sphere at (d cos θ, d sin θ), then the walls as data.
    let state = [0.45, 0.16, 0.0, 0.1, 0.0, 0.02, 0.3];
    let walls = Corner {
        dx: 0.45,
        dy: 0.16,
        theta_c: 0.0,
    };
    assert_eq!(
        CORNER_CHI.shapes(&state, Drawn::Estimate),
        [
            Shape::Circle {
                center: Vector2::new(0.1, 0.0),
                radius: 0.02
            },
            Shape::Walls(walls)
        ]
    );
    assert_eq!(
        CORNER_CHI.world(&state),
        World::new(
            &[elocate::model::Sphere::from_polar(0.1, 0.0, 0.02)],
            Some(walls)
        )
    );
    assert_eq!(CORNER_CHI.chi(&state), Some(0.3));
    assert_eq!(
        CORNER.anchored_pose(&state).map(|p| p.position),
        Some(Vector2::new(-0.45, -0.16))
    );
    assert_eq!(SPHERE.anchored_pose(&[0.2, 0.0, 0.01]), None);
}

#[test]
fn the_metrics_wrap_angles_only() {
    use std::f64::consts::PI;
    for scene in SCENES {
        for i in 0..scene.len() {
            let error = scene.state_error(i, PI - 0.1, -PI + 0.1);
            if scene.states[i].angle {
                assert!((error + 0.2).abs() < 1e-12, "{} {i}", scene.name());
            } else {
                assert!(
                    (error - (2.0 * PI - 0.2)).abs() < 1e-12,
                    "{} {i}",
                    scene.name()
                );
            }
        }
    }
    // Mirror images across the probe's axis lie 2 d sin θ apart.
    let error = SPHERE.position_error(&[0.2, 0.3, 0.01], &[0.2, -0.3, 0.01]);
    assert!((error - 0.4 * 0.3_f64.sin()).abs() < 1e-15);
}

/// Sigma points about `center` along a lower-triangular spread, as the Cholesky factor gives:
/// column i moves the states from i on.
fn sigma_points<const N: usize>(
    center: &SVector<f64, N>,
) -> (nalgebra::SMatrix<f64, N, N>, nalgebra::SMatrix<f64, N, N>) {
    let offsets = nalgebra::SMatrix::<f64, N, N>::from_fn(|r, c| {
        if r >= c {
            1e-3 * (1 + r + c) as f64
        } else {
            0.0
        }
    });
    (
        nalgebra::SMatrix::<f64, N, N>::from_fn(|r, c| center[r] + offsets[(r, c)]),
        nalgebra::SMatrix::<f64, N, N>::from_fn(|r, c| center[r] - offsets[(r, c)]),
    )
}

/// Asserts that h at a set of sigma points is h at each point on its own, to the bit; returns h
/// at the centre.
fn sigma_points_one_by_one<const N: usize, S: elocate::filter::System<N, 3>>(
    system: &S,
    center: &SVector<f64, N>,
    plus: &nalgebra::SMatrix<f64, N, N>,
    minus: &nalgebra::SMatrix<f64, N, N>,
) -> SVector<f64, 3> {
    let (z0, zp, zm) = system.observe_sigma(center, plus, minus).expect("h");
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let alone = system.observe(center).expect("h");
    assert_eq!(bits(z0.as_slice()), bits(alone.as_slice()));
    for i in 0..N {
        let p = system.observe(&plus.column(i).into_owned()).expect("h");
        let m = system.observe(&minus.column(i).into_owned()).expect("h");
        assert_eq!(bits(zp.column(i).as_slice()), bits(p.as_slice()), "+{i}");
        assert_eq!(bits(zm.column(i).as_slice()), bits(m.as_slice()), "−{i}");
    }
    z0
}

/// The shared wall term gives the same numbers, to the bit, as evaluating every point on its own:
/// sigma points along the object's columns (walls kept) and along the walls' (walls moved), and
/// a state beside a background made at another object (the grid's and the fit's use). At L = 1
/// the sigma points go through the model's batch of lanes, at L = 3 one by one.
#[test]
fn shared_wall_terms_change_no_bit() {
    use elocate::filter::System;
    fn check<const N: usize>(scene: &Scene, order: usize) {
        let bundled = model();
        let system = CornerSystem::new(MeasurementModel::new(
            bundled.probe,
            bundled.medium_conductivity,
            bundled.voltage,
            bundled.object_conductivity,
            order,
        ));
        let center = SVector::<f64, N>::from_column_slice(&state_of(scene));
        let (plus, minus) = sigma_points(&center);
        let z0 = sigma_points_one_by_one(&system, &center, &plus, &minus);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let background = system.background(&center);
        assert!(background.is_some(), "a corner has walls to share");
        let mut moved = center;
        let o = scene.object;
        moved[o] += 0.03;
        moved[o + 1] -= 0.2;
        moved[o + 2] *= 1.5;
        let beside = system.observe_beside(&background, &moved).expect("h");
        let alone = System::<N, 3>::observe(&system, &moved).expect("h");
        assert_eq!(bits(beside.as_slice()), bits(alone.as_slice()));
        assert_ne!(
            bits(beside.as_slice()),
            bits(z0.as_slice()),
            "the object moved"
        );
    }
    for order in [1, 3] {
        check::<6>(&CORNER, order);
        check::<7>(&CORNER_CHI, order);
    }
}

/// The sphere's sigma points through the model's batch of lanes (L = 1) give the same numbers,
/// to the bit, as evaluating every point on its own, with and without χ.
#[test]
fn the_sphere_s_batch_of_sigma_points_changes_no_bit() {
    use elocate::filter::System;
    fn check<const N: usize>(scene: &Scene) {
        let system = SphereSystem::new(model());
        assert_eq!(system.model.order, 1);
        let center = SVector::<f64, N>::from_column_slice(&state_of(scene));
        let (plus, minus) = sigma_points(&center);
        sigma_points_one_by_one(&system, &center, &plus, &minus);
        // A sigma point where h is undefined (a NaN distance) leaves h undefined at the set, as
        // at that point alone.
        let mut undefined = plus;
        undefined[(scene.object, 0)] = f64::NAN;
        assert!(System::<N, 3>::observe(&system, &undefined.column(0).into_owned()).is_none());
        assert!(system.observe_sigma(&center, &undefined, &minus).is_none());
    }
    check::<3>(&SPHERE);
    check::<4>(&SPHERE_CHI);
}

/// The shared trigonometry of the process model gives the same numbers, to the bit, as
/// propagating every sigma point on its own, for each scene (with and without χ): the points
/// along the later columns keep the centre's θc and θ, those along the earlier ones do not. The
/// control turns and the sphere is near, so that every term of the Euler step counts.
#[test]
fn shared_sines_in_the_process_model_change_no_bit() {
    use elocate::filter::System;
    use elocate::scene::Control;
    fn check<const N: usize, S: System<N, 3, Control = Control>>(system: &S, scene: &Scene) {
        let center = SVector::<f64, N>::from_column_slice(&state_of(scene));
        let (plus, minus) = sigma_points(&center);
        let u = Control {
            v: 0.04,
            omega: -0.3,
        };
        let dt = 0.01;
        let (x0, xp, xm) = system.propagate_sigma(&center, &plus, &minus, &u, dt);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let alone = system.propagate(&center, &u, dt);
        assert_eq!(bits(x0.as_slice()), bits(alone.as_slice()));
        assert_ne!(x0, center, "the step moves the state");
        for i in 0..N {
            let p = system.propagate(&plus.column(i).into_owned(), &u, dt);
            let m = system.propagate(&minus.column(i).into_owned(), &u, dt);
            assert_eq!(bits(xp.column(i).as_slice()), bits(p.as_slice()), "+{i}");
            assert_eq!(bits(xm.column(i).as_slice()), bits(m.as_slice()), "−{i}");
        }
    }
    let corner = CornerSystem::new(model());
    check::<6, _>(&corner, &CORNER);
    check::<7, _>(&corner, &CORNER_CHI);
    let sphere = SphereSystem::new(model());
    check::<3, _>(&sphere, &SPHERE);
    check::<4, _>(&sphere, &SPHERE_CHI);
}

/// The walls moved around a shared sphere term (the fit's Jacobian columns of the walls) give
/// the same numbers, to the bit, as transporting and observing each moved world on its own: at
/// several poses, for each wall state moved either way, with and without χ; and for the sphere
/// scenes, whose default path is the plain one.
#[test]
fn walls_moved_around_a_shared_sphere_term_change_no_bit() {
    use elocate::model::{Pose, Sphere};
    fn check<const N: usize, S: StaticWorld<N, 3>>(system: &S, scene: &Scene) {
        let x0 = SVector::<f64, N>::from_column_slice(&state_of(scene));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let others: Vec<usize> = (0..N)
            .filter(|i| !scene.object_states().contains(i) && Some(*i) != scene.contrast)
            .collect();
        assert_eq!(
            others.len(),
            scene.walls.map_or(0, |_| 3),
            "{}",
            scene.name()
        );
        for (k, pose) in [(0.0, 0.0, 0.0), (0.05, 0.01, 0.2), (0.12, -0.03, -0.7)]
            .into_iter()
            .enumerate()
        {
            let pose = Pose {
                position: Vector2::new(pose.0, pose.1),
                heading: pose.2,
            };
            let x = system.transport(&x0, &pose);
            let sphere = Sphere {
                center: system.center(&x) + Vector2::new(0.004, -0.002),
                radius: 0.021,
            };
            let foreground = system.foreground(&x, &sphere);
            assert_eq!(
                foreground.is_some(),
                scene.walls.is_some(),
                "{}",
                scene.name()
            );
            for &i in &others {
                for step in [1e-5, -1e-5] {
                    let mut moved = x0;
                    moved[i] += step;
                    let fast = system.transport_others(&moved, &x, &pose);
                    let plain = system.transport(&moved, &pose);
                    assert_eq!(
                        bits(fast.as_slice()),
                        bits(plain.as_slice()),
                        "pose {k} state {i}"
                    );
                    let amid = system.observe_amid(&foreground, &fast, &sphere).expect("h");
                    let alone = system
                        .observe_sphere_beside(&None, &plain, &sphere)
                        .expect("h");
                    assert_eq!(
                        bits(amid.as_slice()),
                        bits(alone.as_slice()),
                        "pose {k} state {i}"
                    );
                }
            }
            // With no wall moved the shared term gives the currents of x itself.
            let amid = system.observe_amid(&foreground, &x, &sphere).expect("h");
            let alone = system.observe_sphere_beside(&None, &x, &sphere).expect("h");
            assert_eq!(
                bits(amid.as_slice()),
                bits(alone.as_slice()),
                "{}",
                scene.name()
            );
        }
    }
    let corner = CornerSystem::new(model());
    check::<6, _>(&corner, &CORNER);
    check::<7, _>(&corner, &CORNER_CHI);
    let sphere = SphereSystem::new(model());
    check::<3, _>(&sphere, &SPHERE);
    check::<4, _>(&sphere, &SPHERE_CHI);
}
