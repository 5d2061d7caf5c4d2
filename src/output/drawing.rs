//! Geometry for drawing a run the way the paper draws its scenes, shared by the Rerun recording
//! and the SVG figures: the outlines of the shapes a scene draws ([`crate::scene::Shape`]: the
//! cube's square, the walls in the sensor frame), 2σ ellipses, and the world (or corner) frame
//! poses.

use crate::model::{Corner, Pose, unicycle_step};
use crate::run::{RunOutput, StepRecord};
use nalgebra::{Rotation2, Vector2};

/// A 2D point as the viewers take it.
pub type Point = [f32; 2];

fn point(v: Vector2<f64>) -> Point {
    [v.x as f32, v.y as f32]
}

/// The k-σ ellipse of a centre with covariance (var x, var y, cov xy), as a closed polygon.
pub fn confidence_ellipse(
    center: Vector2<f64>,
    covariance: [f64; 3],
    k: f64,
    segments: usize,
) -> Vec<Point> {
    let [sxx, syy, sxy] = covariance;
    let m = nalgebra::Matrix2::new(sxx, sxy, sxy, syy);
    let eigen = m.symmetric_eigen();
    let axes = eigen.eigenvectors;
    let half: Vec<f64> = eigen
        .eigenvalues
        .iter()
        .map(|l| k * l.max(0.0).sqrt())
        .collect();
    (0..=segments)
        .map(|i| {
            let phi = std::f64::consts::TAU * i as f64 / segments as f64;
            point(
                center
                    + axes.column(0) * (half[0] * phi.cos())
                    + axes.column(1) * (half[1] * phi.sin()),
            )
        })
        .collect()
}

/// A closed square of side `side` centred at `center`, turned by `angle`.
pub fn square(center: Vector2<f64>, side: f64, angle: f64) -> Vec<Point> {
    let r = Rotation2::new(angle);
    [
        (-1.0, -1.0),
        (1.0, -1.0),
        (1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, -1.0),
    ]
    .iter()
    .map(|(x, y)| point(center + r * Vector2::new(x * side / 2.0, y * side / 2.0)))
    .collect()
}

/// Walls x (X = dx) and y (Y = dy) of a corner as two segments in the sensor frame,
/// each running from the corner back `length` metres.
pub fn walls_in_sensor_frame(corner: &Corner, length: f64) -> [Vec<Point>; 2] {
    let Corner { dx, dy, theta_c } = *corner;
    let back = Rotation2::new(-theta_c);
    let corner = Vector2::new(dx, dy);
    [
        vec![
            point(back * corner),
            point(back * Vector2::new(dx, dy - length)),
        ],
        vec![
            point(back * corner),
            point(back * Vector2::new(dx - length, dy)),
        ],
    ]
}

/// The sensor's pose at every row by exact unicycle motion from (0, 0, heading 0): the world
/// frame of the sphere and cube scenes (the sensor frame at t = 0).
pub fn dead_reckoned_poses(records: &[StepRecord]) -> Vec<Pose> {
    let mut pose = Pose {
        position: Vector2::zeros(),
        heading: 0.0,
    };
    let mut poses = Vec::with_capacity(records.len());
    for (k, r) in records.iter().enumerate() {
        poses.push(pose);
        if let Some(next) = records.get(k + 1) {
            pose = unicycle_step(&pose, r.v, r.omega, next.t - r.t);
        }
    }
    poses
}

/// The world-frame poses of a run for its estimate (and, for truth, from the truth columns):
/// the frame the scene's state anchors ([`crate::scene::Scene::anchored_pose`], the corner's),
/// or else dead reckoning from the sensor frame at t = 0.
pub fn world_poses(output: &RunOutput, truth: bool) -> Vec<Pose> {
    let records = &output.filter().records;
    records
        .iter()
        .map(|r| {
            output.scene.anchored_pose(if truth {
                r.truth.as_ref().map_or(&r.state, |t| t)
            } else {
                &r.state
            })
        })
        .collect::<Option<Vec<Pose>>>()
        .or_else(|| output.display_poses.clone())
        .unwrap_or_else(|| dead_reckoned_poses(records))
}

/// Converts a sensor-frame point to the world frame of `pose`.
pub fn to_world(pose: &Pose, p: Vector2<f64>) -> Point {
    point(pose.sensor_to_world(&p))
}

/// `point` for callers.
pub fn as_point(v: Vector2<f64>) -> Point {
    point(v)
}

pub use crate::experiment::frame_rows;

/// Two-sided 95 % bounds of a χ² variable with `dof` degrees of freedom (Wilson–Hilferty):
/// q_p ≈ k (1 − 2/(9k) + z_p √(2/(9k)))³ with z = ∓1.959964.
pub fn chi_square_95(dof: usize) -> (f64, f64) {
    let k = dof as f64;
    let s = (2.0 / (9.0 * k)).sqrt();
    let q = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * s).max(0.0).powi(3);
    (q(-1.959964), q(1.959964))
}
