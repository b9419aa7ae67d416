//! Exact, noise-free two-view data must give the true pose (issue 13, class 8: pure sideways
//! motion used to end in "RANSAC found no model"), and noisy data must still work.

use glam::{DMat3, DVec2, DVec3};
use unicorrn_geometry::{Intrinsics, RansacOptions, essential_ransac};

/// Rotation about `axis` (unit) by `angle` radians (Rodrigues).
fn rotation(axis: DVec3, angle: f64) -> DMat3 {
    DMat3::from_axis_angle(axis.normalize(), angle)
}

/// A fixed, well-spread scene in front of camera 1: 40 points at depths 3 to 7.
fn scene() -> Vec<DVec3> {
    (0..40)
        .map(|i| {
            let f = f64::from(i);
            DVec3::new(
                (f * 0.71).sin() * 1.5,
                (f * 1.37).cos() * 1.1,
                5.0 + 2.0 * (f * 0.43).sin(),
            )
        })
        .collect()
}

fn k() -> Intrinsics {
    Intrinsics::new(500.0, 500.0, 320.0, 240.0).expect("valid intrinsics")
}

fn project(k: &Intrinsics, p: DVec3) -> DVec2 {
    DVec2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy)
}

/// Pixels of the scene in both cameras, `x₂ = R·x₁ + t`; `noise(i)` is added to camera 2.
fn pixels(r: DMat3, t: DVec3, noise: impl Fn(usize) -> DVec2) -> (Vec<DVec2>, Vec<DVec2>) {
    let k = k();
    let pts = scene();
    let p1 = pts.iter().map(|p| project(&k, *p)).collect();
    let p2 = pts
        .iter()
        .enumerate()
        .map(|(i, p)| project(&k, r * *p + t) + noise(i))
        .collect();
    (p1, p2)
}

/// Runs the estimator and checks the rotation and the translation's direction.
fn assert_recovers(r: DMat3, t: DVec3, noise: impl Fn(usize) -> DVec2, tolerance: f64) {
    let (p1, p2) = pixels(r, t, noise);
    let est = essential_ransac(&p1, &p2, &k(), &k(), &RansacOptions::new(1.0))
        .unwrap_or_else(|e| panic!("t = {t}: {e}"));
    let pose = est.model.pose;
    let rot_err = (pose.rotation - r)
        .to_cols_array()
        .iter()
        .fold(0.0_f64, |a, b| a.max(b.abs()));
    let dir_err = (pose.translation - t.normalize()).length();
    assert!(rot_err < tolerance, "t = {t}: rotation off by {rot_err}");
    assert!(dir_err < tolerance, "t = {t}: direction off by {dir_err}");
    assert_eq!(
        est.inliers.len(),
        p1.len(),
        "t = {t}: every point is an inlier"
    );
}

fn exact(_: usize) -> DVec2 {
    DVec2::ZERO
}

#[test]
fn exact_sideways_motion() {
    assert_recovers(DMat3::IDENTITY, DVec3::new(0.5, 0.0, 0.0), exact, 1e-6);
}

#[test]
fn exact_vertical_motion() {
    assert_recovers(DMat3::IDENTITY, DVec3::new(0.0, -0.3, 0.0), exact, 1e-6);
}

#[test]
fn exact_forward_motion() {
    assert_recovers(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.4), exact, 1e-6);
}

#[test]
fn exact_rotation_and_translation() {
    let r = rotation(DVec3::new(0.2, 1.0, -0.1), 0.15);
    assert_recovers(r, DVec3::new(0.3, 0.05, -0.2), exact, 1e-6);
}

#[test]
fn exact_rotation_and_sideways_translation() {
    let r = rotation(DVec3::Y, 0.1);
    assert_recovers(r, DVec3::new(0.5, 0.0, 0.0), exact, 1e-6);
}

#[test]
fn noisy_sideways_motion_still_works() {
    // Deterministic ±0.3 px noise.
    let noise = |i: usize| {
        let f = i as f64;
        DVec2::new((f * 2.3).sin() * 0.3, (f * 3.1).cos() * 0.3)
    };
    let (p1, p2) = pixels(DMat3::IDENTITY, DVec3::new(0.5, 0.0, 0.0), noise);
    let est = essential_ransac(&p1, &p2, &k(), &k(), &RansacOptions::new(1.0)).expect("pose");
    assert!((est.model.pose.translation - DVec3::X).length() < 0.05);
    assert!(est.inliers.len() >= 36, "{} inliers", est.inliers.len());
}
