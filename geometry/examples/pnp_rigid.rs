//! Poses from your own correspondences, with outliers: a camera pose from 2-D ↔ 3-D matches
//! (P3P inside RANSAC, then Gauss-Newton) and a rigid transform from 3-D ↔ 3-D matches
//! (Kabsch inside RANSAC), each compared with the ground truth it was made from.
//!
//! Run with `cargo run -p unicorrn-geometry --example pnp_rigid`.

use unicorrn_geometry::glam::{DMat3, DVec3, EulerRot};
use unicorrn_geometry::metrics::{rotation_error_deg, translation_error};
use unicorrn_geometry::{
    GeometryError, Intrinsics, RansacOptions, RigidTransform, SplitMix64, pnp_ransac, rigid_ransac,
};

fn main() -> Result<(), GeometryError> {
    let mut rng = SplitMix64::new(7);
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();

    // The ground truth: world → camera, x_cam = R·X + t.
    let truth = RigidTransform::new(
        DMat3::from_euler(EulerRot::XYZ, 0.2, -0.1, 0.05),
        DVec3::new(0.3, -0.2, 4.0),
    );
    let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0)?;

    // 100 world points in front of the camera, projected with ±0.5 px of noise; the last 30
    // pixels are outliers.
    let world: Vec<[f64; 3]> = (0..100)
        .map(|_| [uniform(-1.0, 1.0), uniform(-1.0, 1.0), uniform(-1.0, 1.0)])
        .collect();
    let mut pixels: Vec<[f64; 2]> = world
        .iter()
        .map(|&x| {
            let c = truth.apply(DVec3::from_array(x));
            let noise = [uniform(-0.5, 0.5), uniform(-0.5, 0.5)];
            [
                k.fx * c.x / c.z + k.cx + noise[0],
                k.fy * c.y / c.z + k.cy + noise[1],
            ]
        })
        .collect();
    for p in &mut pixels[70..] {
        *p = [uniform(0.0, 640.0), uniform(0.0, 480.0)];
    }

    // 2-pixel threshold; the default confidence 0.999, at most 10 000 hypotheses, seed 0.
    let pnp = pnp_ransac(&pixels, &world, &k, &RansacOptions::new(2.0))?;
    report(
        "PnP RANSAC",
        &truth,
        &pnp.model,
        &pnp.inliers,
        70,
        pnp.iterations,
    );

    // 3-D ↔ 3-D: the same world points seen from a second scan with ±5 mm of noise, 25 % of
    // the matches wrong.
    let source = world.clone();
    let mut target: Vec<[f64; 3]> = source
        .iter()
        .map(|&x| {
            let noise = DVec3::new(
                uniform(-0.005, 0.005),
                uniform(-0.005, 0.005),
                uniform(-0.005, 0.005),
            );
            (truth.apply(DVec3::from_array(x)) + noise).to_array()
        })
        .collect();
    for p in &mut target[75..] {
        *p = [uniform(-2.0, 2.0), uniform(-2.0, 2.0), uniform(2.0, 6.0)];
    }
    // 5 cm threshold, a pinned seed: the same set of matches gives the same result.
    let rigid = rigid_ransac(&source, &target, &RansacOptions::new(0.05).with_seed(42))?;
    report(
        "rigid RANSAC",
        &truth,
        &rigid.model,
        &rigid.inliers,
        75,
        rigid.iterations,
    );
    println!("4×4 [R | t] of the rigid estimate:");
    for row in rigid.model.to_matrix4() {
        println!("  {row:+.4?}");
    }
    Ok(())
}

/// Prints the estimate's errors; correspondences from `first_outlier` on were planted.
fn report(
    name: &str,
    truth: &RigidTransform,
    est: &RigidTransform,
    inliers: &[usize],
    first_outlier: usize,
    iterations: usize,
) {
    let outliers_kept = inliers.iter().filter(|&&i| i >= first_outlier).count();
    println!(
        "{name}: {} inliers ({outliers_kept} of them planted outliers) after {iterations} hypotheses; \
         rotation error {:.3}°, translation error {:.4}",
        inliers.len(),
        rotation_error_deg(&truth.rotation, &est.rotation),
        translation_error(truth.translation, est.translation),
    );
}
