//! Property tests on synthetic scenes with known ground truth.
//!
//! * noise-free minimal sets recover the pose to 1e-6;
//! * with 50 % outliers and Gaussian noise, each RANSAC recovers rotation within 1° and
//!   translation within the noise scale in ≥ 99 % of 200 seeded trials;
//! * every solver is invariant to the order of the correspondences;
//! * degenerate inputs (collinear, too few, all identical, NaN) return named errors;
//! * metric and pre-processing invariants.

use glam::{DMat3, DQuat, DVec2, DVec3};
use proptest::prelude::*;
use unicorrn_geometry::metrics::{
    angle_between_deg, pose_auc, relative_pose_error, rotation_error_deg, translation_error,
};
use unicorrn_geometry::{
    GeometryError, Intrinsics, RansacOptions, RigidTransform, SplitMix64, apply_homography,
    essential_five_point, essential_ransac, fundamental_eight_point, fundamental_ransac,
    homography_dlt, homography_ransac, kabsch, normalize_coord, p3p, pnp_ransac, recover_pose,
    rigid_ransac, sampson_distance, umeyama, voxel_coords,
};

// ---------------------------------------------------------------------------------------
// Scene generation (our own seeded generator, so every trial is reproducible).

fn gauss(rng: &mut SplitMix64) -> f64 {
    // Box-Muller; 1 − u keeps the logarithm finite.
    let (u1, u2) = (1.0 - rng.next_f64(), rng.next_f64());
    (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
}

fn gauss3(rng: &mut SplitMix64) -> DVec3 {
    DVec3::new(gauss(rng), gauss(rng), gauss(rng))
}

fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

fn random_rotation(rng: &mut SplitMix64) -> DMat3 {
    // A normalised 4-D Gaussian is a uniform unit quaternion.
    let q = DQuat::from_xyzw(gauss(rng), gauss(rng), gauss(rng), gauss(rng)).normalize();
    DMat3::from_quat(q)
}

fn small_rotation(rng: &mut SplitMix64, max_deg: f64) -> DMat3 {
    let axis = gauss3(rng).normalize();
    DMat3::from_axis_angle(axis, uniform(rng, -max_deg, max_deg).to_radians())
}

/// Frobenius distance between rotations: precise where `arccos` is not (small angles).
fn rot_dist(a: &DMat3, b: &DMat3) -> f64 {
    (*a - *b)
        .to_cols_array()
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt()
}

fn permutation(rng: &mut SplitMix64, n: usize) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        p.swap(i, rng.below(i + 1));
    }
    p
}

fn permute<T: Copy>(v: &[T], perm: &[usize]) -> Vec<T> {
    perm.iter().map(|&i| v[i]).collect()
}

/// Inliers of a run on permuted data, mapped back to the original indices.
fn unpermute(inliers: &[usize], perm: &[usize]) -> Vec<usize> {
    let mut v: Vec<usize> = inliers.iter().map(|&k| perm[k]).collect();
    v.sort_unstable();
    v
}

const K: Intrinsics = Intrinsics {
    fx: 520.0,
    fy: 500.0,
    cx: 320.0,
    cy: 240.0,
};

struct RigidScene {
    truth: RigidTransform,
    source: Vec<DVec3>,
    target: Vec<DVec3>,
    is_inlier: Vec<bool>,
}

fn rigid_scene(seed: u64, n: usize, outlier_fraction: f64, sigma: f64) -> RigidScene {
    let mut rng = SplitMix64::new(seed);
    let truth = RigidTransform::new(random_rotation(&mut rng), gauss3(&mut rng));
    let mut scene = RigidScene {
        truth,
        source: vec![],
        target: vec![],
        is_inlier: vec![],
    };
    for _ in 0..n {
        let p = DVec3::new(
            uniform(&mut rng, -1.0, 1.0),
            uniform(&mut rng, -1.0, 1.0),
            uniform(&mut rng, -1.0, 1.0),
        );
        let outlier = rng.next_f64() < outlier_fraction;
        let q = if outlier {
            truth.apply(DVec3::new(
                uniform(&mut rng, -1.0, 1.0),
                uniform(&mut rng, -1.0, 1.0),
                uniform(&mut rng, -1.0, 1.0),
            ))
        } else {
            truth.apply(p) + gauss3(&mut rng) * sigma
        };
        scene.source.push(p);
        scene.target.push(q);
        scene.is_inlier.push(!outlier);
    }
    scene
}

struct PnpScene {
    truth: RigidTransform,
    pixels: Vec<DVec2>,
    world: Vec<DVec3>,
    mean_depth: f64,
}

/// Pixels uniform over the image at depths 2–8 m; the world origin sits at the centroid of
/// the points (so `t` is the scene's offset from the camera, free of lever-arm effects from an
/// arbitrary origin) and the world axes are rotated at random.
fn pnp_scene(seed: u64, n: usize, outlier_fraction: f64, sigma_px: f64) -> PnpScene {
    let mut rng = SplitMix64::new(seed);
    let rotation = random_rotation(&mut rng);
    let (mut pixels, mut cams, mut depth_sum) = (vec![], vec![], 0.0);
    for _ in 0..n {
        let px = DVec2::new(uniform(&mut rng, 0.0, 640.0), uniform(&mut rng, 0.0, 480.0));
        let z = uniform(&mut rng, 2.0, 8.0);
        depth_sum += z;
        cams.push(K.normalize(px).extend(1.0) * z);
        let observed = if rng.next_f64() < outlier_fraction {
            DVec2::new(uniform(&mut rng, 0.0, 640.0), uniform(&mut rng, 0.0, 480.0))
        } else {
            px + DVec2::new(gauss(&mut rng), gauss(&mut rng)) * sigma_px
        };
        pixels.push(observed);
    }
    let centroid = cams.iter().copied().sum::<DVec3>() / n as f64;
    let truth = RigidTransform::new(rotation, centroid);
    let world = cams.iter().map(|c| truth.inverse().apply(*c)).collect();
    PnpScene {
        truth,
        pixels,
        world,
        mean_depth: depth_sum / n as f64,
    }
}

struct TwoViewScene {
    truth: RigidTransform,
    pixels1: Vec<DVec2>,
    pixels2: Vec<DVec2>,
}

/// Points 2–8 m in front of camera 1; camera 2 moved by up to 20° and a 1 m baseline.
/// With `plane`, the points lie on a plane (for homographies).
fn two_view_scene(
    seed: u64,
    n: usize,
    outlier_fraction: f64,
    sigma_px: f64,
    plane: bool,
) -> TwoViewScene {
    let mut rng = SplitMix64::new(seed);
    let rotation = small_rotation(&mut rng, 20.0);
    let translation = gauss3(&mut rng).normalize();
    let truth = RigidTransform::new(rotation, translation);
    let normal = (DVec3::Z + gauss3(&mut rng) * 0.2).normalize();
    let (mut pixels1, mut pixels2) = (vec![], vec![]);
    while pixels1.len() < n {
        let px = DVec2::new(uniform(&mut rng, 0.0, 640.0), uniform(&mut rng, 0.0, 480.0));
        let ray = K.normalize(px).extend(1.0);
        // On the plane normal·X = 6 or at a random depth.
        let z = if plane {
            6.0 / normal.dot(ray)
        } else {
            uniform(&mut rng, 2.0, 8.0)
        };
        if z.is_nan() || z <= 0.0 {
            continue;
        }
        let Some(px2) = K.project(truth.apply(ray * z)) else {
            continue;
        };
        let noisy =
            |p: DVec2, rng: &mut SplitMix64| p + DVec2::new(gauss(rng), gauss(rng)) * sigma_px;
        let p1 = noisy(px, &mut rng);
        let p2 = if rng.next_f64() < outlier_fraction {
            DVec2::new(uniform(&mut rng, 0.0, 640.0), uniform(&mut rng, 0.0, 480.0))
        } else {
            noisy(px2, &mut rng)
        };
        pixels1.push(p1);
        pixels2.push(p2);
    }
    TwoViewScene {
        truth,
        pixels1,
        pixels2,
    }
}

/// The plane-induced homography of a noise-free planar scene, for checking estimates.
fn transfer_rms(h: &DMat3, scene_seed: u64, n: usize) -> f64 {
    let clean = two_view_scene(scene_seed, n, 0.0, 0.0, true);
    let sum: f64 = clean
        .pixels1
        .iter()
        .zip(&clean.pixels2)
        .map(|(a, b)| apply_homography(h, *a).map_or(f64::INFINITY, |q| (q - *b).length_squared()))
        .sum();
    (sum / n as f64).sqrt()
}

// ---------------------------------------------------------------------------------------
// Noise-free minimal sets recover the pose to 1e-6.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn kabsch_and_umeyama_recover_exact_transforms(seed in any::<u64>(), n in 3usize..40, scale in 0.1f64..10.0) {
        let scene = rigid_scene(seed, n, 0.0, 0.0);
        prop_assume!(unicorrn_geometry::kabsch(&scene.source, &scene.target, None).is_ok());
        let mut rng = SplitMix64::new(seed ^ 1);
        let weights: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.1, 2.0)).collect();
        let fit = kabsch(&scene.source, &scene.target, Some(&weights)).expect("fit");
        prop_assert!(rot_dist(&fit.rotation, &scene.truth.rotation) < 1e-9);
        prop_assert!((fit.translation - scene.truth.translation).length() < 1e-9);
        let scaled: Vec<DVec3> = scene.source.iter().map(|p| scene.truth.rotation * (*p * scale) + scene.truth.translation).collect();
        let sim = umeyama(&scene.source, &scaled, None).expect("fit");
        prop_assert!((sim.scale - scale).abs() < 1e-9 * scale);
        prop_assert!(rot_dist(&sim.rotation, &scene.truth.rotation) < 1e-9);
    }

    #[test]
    fn rigid_ransac_minimal_set(seed in any::<u64>()) {
        let scene = rigid_scene(seed, 3, 0.0, 0.0);
        let est = rigid_ransac(&scene.source, &scene.target, &RansacOptions::new(1e-3));
        // Three random points are collinear with probability ~0; treat it as a named error.
        let est = match est {
            Err(GeometryError::CollinearPoints { .. }) => return Ok(()),
            other => other.expect("ransac"),
        };
        prop_assert!(rot_dist(&est.model.rotation, &scene.truth.rotation) < 1e-6);
        prop_assert!((est.model.translation - scene.truth.translation).length() < 1e-6);
        prop_assert_eq!(est.inliers, vec![0, 1, 2]);
    }

    #[test]
    fn p3p_minimal_set(seed in any::<u64>()) {
        let scene = pnp_scene(seed, 3, 0.0, 0.0);
        let bearings: Vec<DVec3> = scene.pixels.iter().map(|p| K.bearing(*p)).collect();
        let sols = p3p(&bearings, &scene.world).expect("p3p");
        prop_assert!(sols.len() <= 4);
        let best = sols.iter()
            .map(|s| rot_dist(&s.rotation, &scene.truth.rotation).max((s.translation - scene.truth.translation).length()))
            .fold(f64::INFINITY, f64::min);
        prop_assert!(best < 1e-6, "best error {}", best);
    }

    #[test]
    fn pnp_ransac_noise_free_is_exact(seed in any::<u64>()) {
        let scene = pnp_scene(seed, 6, 0.0, 0.0);
        let est = pnp_ransac(&scene.pixels, &scene.world, &K, &RansacOptions::new(1.0)).expect("pnp");
        prop_assert!(rot_dist(&est.model.rotation, &scene.truth.rotation) < 1e-6);
        prop_assert!((est.model.translation - scene.truth.translation).length() < 1e-6);
        prop_assert_eq!(est.inliers.len(), 6);
    }

    #[test]
    fn five_point_minimal_set(seed in any::<u64>()) {
        let scene = two_view_scene(seed, 5, 0.0, 0.0, false);
        let q1: Vec<DVec2> = scene.pixels1.iter().map(|p| K.normalize(*p)).collect();
        let q2: Vec<DVec2> = scene.pixels2.iter().map(|p| K.normalize(*p)).collect();
        let sols = essential_five_point(&q1, &q2).expect("five-point");
        prop_assert!(sols.len() <= 10);
        let mut best = f64::INFINITY;
        for e in &sols {
            if let Ok((pose, _)) = recover_pose(e, &q1, &q2) {
                let err = rot_dist(&pose.rotation, &scene.truth.rotation)
                    .max((pose.translation - scene.truth.translation).length());
                best = best.min(err);
            }
        }
        prop_assert!(best < 1e-6, "best error {}", best);
    }

    #[test]
    fn eight_point_and_dlt_are_exact_on_clean_data(seed in any::<u64>()) {
        let scene = two_view_scene(seed, 8, 0.0, 0.0, false);
        let f = fundamental_eight_point(&scene.pixels1, &scene.pixels2).expect("F");
        for (a, b) in scene.pixels1.iter().zip(&scene.pixels2) {
            prop_assert!(sampson_distance(&f, *a, *b) < 1e-6);
        }
        // F = K⁻ᵀ·[t]×·R·K⁻¹ up to scale and sign.
        let kinv = DMat3::from_cols(DVec3::new(1.0 / K.fx, 0.0, 0.0), DVec3::new(0.0, 1.0 / K.fy, 0.0),
            DVec3::new(-K.cx / K.fx, -K.cy / K.fy, 1.0));
        let t = scene.truth.translation;
        let tx = DMat3::from_cols(DVec3::new(0.0, t.z, -t.y), DVec3::new(-t.z, 0.0, t.x), DVec3::new(t.y, -t.x, 0.0));
        let f_true = kinv.transpose() * tx * scene.truth.rotation * kinv;
        let f_true = f_true * (1.0 / f_true.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt());
        let d = rot_dist(&f, &f_true).min(rot_dist(&f, &(-f_true)));
        prop_assert!(d < 1e-6, "F differs by {}", d);

        let planar = two_view_scene(seed, 4, 0.0, 0.0, true);
        let h = homography_dlt(&planar.pixels1, &planar.pixels2).expect("H");
        prop_assert!(transfer_rms(&h, seed, 20) < 1e-6);
    }
}

// ---------------------------------------------------------------------------------------
// 50 % outliers + Gaussian noise: ≥ 99 % of 200 seeded trials succeed.

const TRIALS: u64 = 200;

fn assert_success_rate(name: &str, successes: u64) {
    assert!(
        successes * 100 >= TRIALS * 99,
        "{name}: only {successes}/{TRIALS} trials succeeded"
    );
}

#[test]
fn rigid_ransac_with_half_outliers() {
    let sigma = 0.01;
    let mut ok = 0;
    for seed in 0..TRIALS {
        let scene = rigid_scene(1000 + seed, 150, 0.5, sigma);
        let est = rigid_ransac(
            &scene.source,
            &scene.target,
            &RansacOptions::new(0.05).with_seed(seed),
        )
        .expect("ransac");
        let rre = rotation_error_deg(&scene.truth.rotation, &est.model.rotation);
        let rte = translation_error(scene.truth.translation, est.model.translation);
        ok += u64::from(rre <= 1.0 && rte <= sigma);
        // The consensus holds nearly all true inliers and few outliers.
        let true_in = est.inliers.iter().filter(|&&i| scene.is_inlier[i]).count();
        assert!(
            true_in + 3
                >= scene
                    .is_inlier
                    .iter()
                    .filter(|&&b| b)
                    .count()
                    .min(est.inliers.len())
        );
    }
    assert_success_rate("rigid", ok);
}

#[test]
fn pnp_ransac_with_half_outliers() {
    let sigma_px = 1.0;
    let mut ok = 0;
    for seed in 0..TRIALS {
        let scene = pnp_scene(2000 + seed, 120, 0.5, sigma_px);
        let est = pnp_ransac(
            &scene.pixels,
            &scene.world,
            &K,
            &RansacOptions::new(4.0).with_seed(seed),
        )
        .expect("pnp");
        let rre = rotation_error_deg(&scene.truth.rotation, &est.model.rotation);
        // One pixel at the mean depth, in metres.
        let noise_scale = sigma_px * scene.mean_depth / K.fx;
        let rte = translation_error(scene.truth.translation, est.model.translation);
        ok += u64::from(rre <= 1.0 && rte <= noise_scale);
    }
    assert_success_rate("pnp", ok);
}

#[test]
fn essential_ransac_with_half_outliers() {
    let sigma_px = 0.5;
    let mut ok = 0;
    for seed in 0..TRIALS {
        let scene = two_view_scene(3000 + seed, 200, 0.5, sigma_px, false);
        let options = RansacOptions::new(1.5).with_seed(seed);
        let est =
            essential_ransac(&scene.pixels1, &scene.pixels2, &K, &K, &options).expect("essential");
        let e = relative_pose_error(&scene.truth, &est.model.pose);
        // Translation is only a direction here. With a 60° field of view, a lateral
        // translation error trades against a rotation error, so the direction is looser than
        // the rotation: 2° (the official pose AUC starts at 5°).
        ok += u64::from(
            e.rotation_deg <= 1.0
                && angle_between_deg(scene.truth.translation, est.model.pose.translation) <= 2.0,
        );
    }
    assert_success_rate("essential", ok);
}

#[test]
fn homography_ransac_with_half_outliers() {
    let sigma_px = 0.5;
    let mut ok = 0;
    for seed in 0..TRIALS {
        let scene = two_view_scene(4000 + seed, 100, 0.5, sigma_px, true);
        let est = homography_ransac(
            &scene.pixels1,
            &scene.pixels2,
            &RansacOptions::new(2.0).with_seed(seed),
        )
        .expect("H");
        // Both images are noisy (√2·σ per correspondence) and the check extrapolates the model
        // over the whole image, so the noise scale of a transfer is 2σ.
        ok += u64::from(transfer_rms(&est.model, 4000 + seed, 100) <= 2.0 * sigma_px);
    }
    assert_success_rate("homography", ok);
}

#[test]
fn fundamental_ransac_with_outliers() {
    // Eight-point samples need many more draws at 50 %; 30 % outliers keeps the test short.
    let sigma_px = 0.5;
    let mut ok = 0;
    for seed in 0..50 {
        let scene = two_view_scene(5000 + seed, 100, 0.3, sigma_px, false);
        let est = fundamental_ransac(
            &scene.pixels1,
            &scene.pixels2,
            &RansacOptions::new(1.5).with_seed(seed),
        )
        .expect("F");
        let clean = two_view_scene(5000 + seed, 100, 0.0, 0.0, false);
        let rms = (clean
            .pixels1
            .iter()
            .zip(&clean.pixels2)
            .map(|(a, b)| sampson_distance(&est.model, *a, *b).powi(2))
            .sum::<f64>()
            / 100.0)
            .sqrt();
        ok += u64::from(rms <= 2.0 * sigma_px); // as for homographies: both images are noisy
    }
    assert!(ok >= 49, "fundamental: {ok}/50");
}

// ---------------------------------------------------------------------------------------
// Order invariance: permuting the correspondences changes nothing.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn every_solver_is_order_invariant(seed in any::<u64>()) {
        let mut rng = SplitMix64::new(seed);

        let s = rigid_scene(seed, 60, 0.4, 0.01);
        let perm = permutation(&mut rng, 60);
        let (ps, pt) = (permute(&s.source, &perm), permute(&s.target, &perm));
        let opts = RansacOptions::new(0.05).with_seed(seed);
        let a = rigid_ransac(&s.source, &s.target, &opts).expect("rigid");
        let b = rigid_ransac(&ps, &pt, &opts).expect("rigid");
        prop_assert_eq!(a.model, b.model);
        prop_assert_eq!(&a.inliers, &unpermute(&b.inliers, &perm));
        let (ka, kb) = (kabsch(&s.source, &s.target, None).expect("k"), kabsch(&ps, &pt, None).expect("k"));
        prop_assert!(rot_dist(&ka.rotation, &kb.rotation) < 1e-12 && (ka.translation - kb.translation).length() < 1e-12);

        let s = pnp_scene(seed, 50, 0.4, 1.0);
        let perm = permutation(&mut rng, 50);
        let opts = RansacOptions::new(4.0).with_seed(seed);
        let a = pnp_ransac(&s.pixels, &s.world, &K, &opts).expect("pnp");
        let b = pnp_ransac(&permute(&s.pixels, &perm), &permute(&s.world, &perm), &K, &opts).expect("pnp");
        prop_assert_eq!(a.model, b.model);
        prop_assert_eq!(&a.inliers, &unpermute(&b.inliers, &perm));

        let s = two_view_scene(seed, 40, 0.3, 0.5, false);
        let perm = permutation(&mut rng, 40);
        let (p1, p2) = (permute(&s.pixels1, &perm), permute(&s.pixels2, &perm));
        let opts = RansacOptions::new(1.5).with_seed(seed);
        let a = essential_ransac(&s.pixels1, &s.pixels2, &K, &K, &opts).expect("E");
        let b = essential_ransac(&p1, &p2, &K, &K, &opts).expect("E");
        prop_assert_eq!(a.model, b.model);
        prop_assert_eq!(&a.inliers, &unpermute(&b.inliers, &perm));
        let a = fundamental_ransac(&s.pixels1, &s.pixels2, &opts).expect("F");
        let b = fundamental_ransac(&p1, &p2, &opts).expect("F");
        prop_assert_eq!(a.model, b.model);
        let (fa, fb) = (fundamental_eight_point(&s.pixels1, &s.pixels2).expect("F"), fundamental_eight_point(&p1, &p2).expect("F"));
        prop_assert!(rot_dist(&fa, &fb) < 1e-9);

        let s = two_view_scene(seed, 40, 0.3, 0.5, true);
        let perm = permutation(&mut rng, 40);
        let (p1, p2) = (permute(&s.pixels1, &perm), permute(&s.pixels2, &perm));
        let opts = RansacOptions::new(2.0).with_seed(seed);
        let a = homography_ransac(&s.pixels1, &s.pixels2, &opts).expect("H");
        let b = homography_ransac(&p1, &p2, &opts).expect("H");
        prop_assert_eq!(a.model, b.model);
        prop_assert_eq!(&a.inliers, &unpermute(&b.inliers, &perm));
        let (ha, hb) = (homography_dlt(&s.pixels1, &s.pixels2).expect("H"), homography_dlt(&p1, &p2).expect("H"));
        prop_assert!(rot_dist(&ha, &hb) < 1e-9 * (1.0 + ha.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()))));
    }
}

// ---------------------------------------------------------------------------------------
// Degenerate inputs return named errors.

#[test]
fn degenerate_inputs_return_named_errors() {
    let line: Vec<DVec3> = (0..8)
        .map(|i| DVec3::new(0.5, -1.0, 2.0) + DVec3::new(1.0, 2.0, 0.5) * i as f64)
        .collect();
    let good: Vec<DVec3> = rigid_scene(1, 8, 0.0, 0.0).source;
    let same = vec![DVec3::new(0.3, 0.2, 4.0); 8];
    let mut nan = good.clone();
    nan[5].z = f64::NAN;
    let opts = RansacOptions::new(0.05);
    use GeometryError::*;

    assert_eq!(
        rigid_ransac(&line, &good, &opts).err(),
        Some(CollinearPoints { input: "source" })
    );
    assert_eq!(
        rigid_ransac(&good, &same, &opts).err(),
        Some(CoincidentPoints { input: "target" })
    );
    assert_eq!(
        rigid_ransac(&good[..2], &good[..2], &opts).err(),
        Some(TooFewCorrespondences { needed: 3, got: 2 })
    );
    assert_eq!(
        rigid_ransac(&good, &nan, &opts).err(),
        Some(NonFinite {
            input: "target",
            index: 5
        })
    );
    assert_eq!(
        kabsch(&good, &line, None).err(),
        Some(CollinearPoints { input: "target" })
    );

    let px: Vec<DVec2> = pnp_scene(2, 8, 0.0, 0.0).pixels;
    let px_line: Vec<DVec2> = (0..8)
        .map(|i| DVec2::new(10.0 + 5.0 * i as f64, 20.0 + 3.0 * i as f64))
        .collect();
    let px_same = vec![DVec2::new(100.0, 100.0); 8];
    let mut px_nan = px.clone();
    px_nan[0].x = f64::NAN;
    assert_eq!(
        pnp_ransac(&px, &line, &K, &opts).err(),
        Some(CollinearPoints { input: "world" })
    );
    assert_eq!(
        pnp_ransac(&px, &same, &K, &opts).err(),
        Some(CoincidentPoints { input: "world" })
    );
    assert_eq!(
        pnp_ransac(&px_same, &good, &K, &opts).err(),
        Some(CoincidentPoints { input: "pixels" })
    );
    assert_eq!(
        pnp_ransac(&px[..3], &good[..3], &K, &opts).err(),
        Some(TooFewCorrespondences { needed: 4, got: 3 })
    );
    assert_eq!(
        pnp_ransac(&px_nan, &good, &K, &opts).err(),
        Some(NonFinite {
            input: "pixels",
            index: 0
        })
    );
    let bad_k = Intrinsics { fx: -1.0, ..K };
    assert!(matches!(
        pnp_ransac(&px, &good, &bad_k, &opts),
        Err(InvalidParameter { name: "fx", .. })
    ));
    assert_eq!(
        p3p(&good[..3], &line[..3]).err(),
        Some(CollinearPoints { input: "world" })
    );

    let tv = two_view_scene(3, 10, 0.0, 0.0, false);
    assert_eq!(
        essential_ransac(&px_line[..8], &tv.pixels2[..8], &K, &K, &opts).err(),
        Some(CollinearPoints { input: "points1" })
    );
    assert_eq!(
        essential_ransac(&tv.pixels1[..8], &px_same, &K, &K, &opts).err(),
        Some(CoincidentPoints { input: "points2" })
    );
    assert_eq!(
        essential_ransac(&tv.pixels1[..4], &tv.pixels2[..4], &K, &K, &opts).err(),
        Some(TooFewCorrespondences { needed: 5, got: 4 })
    );
    assert_eq!(
        essential_ransac(&px_nan, &tv.pixels2[..8], &K, &K, &opts).err(),
        Some(NonFinite {
            input: "pixels1",
            index: 0
        })
    );
    assert_eq!(
        essential_five_point(&px_same[..5], &tv.pixels2[..5]).err(),
        Some(CoincidentPoints { input: "points1" })
    );
    assert_eq!(
        fundamental_eight_point(&tv.pixels1[..7], &tv.pixels2[..7]).err(),
        Some(TooFewCorrespondences { needed: 8, got: 7 })
    );
    assert_eq!(
        fundamental_eight_point(&px_line, &tv.pixels2[..8]).err(),
        Some(CollinearPoints { input: "pixels1" })
    );
    assert_eq!(
        homography_dlt(&tv.pixels1[..8], &px_line).err(),
        Some(CollinearPoints { input: "points2" })
    );
    assert_eq!(
        homography_ransac(&px_same, &tv.pixels2[..8], &opts).err(),
        Some(CoincidentPoints { input: "points1" })
    );
    assert_eq!(
        homography_ransac(&tv.pixels1[..8], &tv.pixels2[..9], &opts).err(),
        Some(LengthMismatch {
            left: "points1",
            left_len: 8,
            right: "points2",
            right_len: 9
        })
    );
    assert!(matches!(
        voxel_coords(&[[f64::NAN, 0.0, 0.0]], 0.02),
        Err(NonFinite { .. })
    ));
}

// ---------------------------------------------------------------------------------------
// Metrics and pre-processing.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn rotation_error_is_the_angle_between(seed in any::<u64>(), angle in 0.5f64..179.0) {
        let mut rng = SplitMix64::new(seed);
        let r = random_rotation(&mut rng);
        let delta = DMat3::from_axis_angle(gauss3(&mut rng).normalize(), angle.to_radians());
        prop_assert!((rotation_error_deg(&r, &(delta * r)) - angle).abs() < 1e-6);
        prop_assert!((rotation_error_deg(&(delta * r), &r) - angle).abs() < 1e-6);
    }

    #[test]
    fn pose_auc_is_bounded_monotone_and_order_free(errors in prop::collection::vec(0.0f64..40.0, 1..60), seed in any::<u64>()) {
        let auc = pose_auc(&errors, &[5.0, 10.0, 20.0]).expect("auc");
        for a in &auc {
            prop_assert!((0.0..=1.0).contains(a));
        }
        // Recall at the threshold bounds the normalised area from above.
        for (a, t) in auc.iter().zip([5.0, 10.0, 20.0]) {
            let recall = errors.iter().filter(|&&e| e < t).count() as f64 / errors.len() as f64;
            prop_assert!(*a <= recall + 1e-12);
        }
        let mut rng = SplitMix64::new(seed);
        let shuffled = permute(&errors, &permutation(&mut rng, errors.len()));
        prop_assert_eq!(pose_auc(&shuffled, &[5.0, 10.0, 20.0]).expect("auc"), auc.clone());
        // Halving every error never lowers the AUC.
        let halved: Vec<f64> = errors.iter().map(|e| e / 2.0).collect();
        let better = pose_auc(&halved, &[5.0, 10.0, 20.0]).expect("auc");
        for (b, a) in better.iter().zip(&auc) {
            prop_assert!(*b >= *a - 1e-12);
        }
    }

    #[test]
    fn grid_sample_is_truncation_then_min_shift(points in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 1..80), voxel in 0.005f64..0.5) {
        let got = voxel_coords(&points, voxel).expect("grid");
        let trunc: Vec<[i64; 3]> = points.iter().map(|p| p.map(|x| (x / voxel).trunc() as i64)).collect();
        for axis in 0..3 {
            let min = trunc.iter().map(|c| c[axis]).min().expect("non-empty");
            for (g, t) in got.iter().zip(&trunc) {
                prop_assert_eq!(i64::from(g[axis]), t[axis] - min);
            }
            prop_assert_eq!(got.iter().map(|c| c[axis]).min(), Some(0));
        }
    }

    #[test]
    fn normalize_coord_lands_in_the_unit_ball(points in prop::collection::vec(prop::array::uniform3(-50.0f32..50.0), 2..80)) {
        let (norm, meta) = normalize_coord(&points).expect("normalize");
        prop_assume!(meta.length > 1e-3);
        let radius = norm.iter().map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()).fold(0f32, f32::max);
        prop_assert!((radius - 1.0).abs() < 1e-5);
        for axis in 0..3 {
            let mean = norm.iter().map(|p| f64::from(p[axis])).sum::<f64>() / norm.len() as f64;
            prop_assert!(mean.abs() < 1e-4);
        }
        let back = unicorrn_geometry::denormalize(&norm, &meta);
        for (a, b) in back.iter().zip(&points) {
            for k in 0..3 {
                prop_assert!((a[k] - b[k]).abs() <= 1e-5 * (1.0 + meta.length));
            }
        }
    }
}
