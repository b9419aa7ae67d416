//! The official benchmarks' RANSACs (Open3D's correspondence RANSAC, OpenCV's
//! `solvePnPRansac` with P3P) against the behaviour their sources define: recovery of seeded
//! poses among outliers, the ranking rules, the iteration counts, and named errors.

use glam::{DMat3, DQuat, DVec2, DVec3};
use unicorrn_geometry::{
    GeometryError, Intrinsics, Open3dRansacOptions, Open3dScore, OpencvPnpOptions, RigidTransform,
    SplitMix64, evaluate_registration_open3d, opencv_ransac_update_num_iters, pnp_ransac_opencv,
    rigid_ransac_open3d,
};

fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

fn gauss(rng: &mut SplitMix64) -> f64 {
    let (u1, u2) = (1.0 - rng.next_f64(), rng.next_f64());
    (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
}

fn cube(rng: &mut SplitMix64) -> DVec3 {
    DVec3::new(
        uniform(rng, -1.0, 1.0),
        uniform(rng, -1.0, 1.0),
        uniform(rng, -1.0, 1.0),
    )
}

fn random_pose(rng: &mut SplitMix64) -> RigidTransform {
    let q = DQuat::from_xyzw(gauss(rng), gauss(rng), gauss(rng), gauss(rng)).normalize();
    RigidTransform::new(DMat3::from_quat(q), cube(rng) * 2.0)
}

fn rotation_deg(a: &DMat3, b: &DMat3) -> f64 {
    let m = a.transpose() * *b;
    let c = (0.5 * (m.x_axis.x + m.y_axis.y + m.z_axis.z - 1.0)).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

/// `n` source points in the unit cube, their images under `truth` with noise `sigma`, a
/// fraction of them replaced by random points (returned flags: planted outlier).
fn rigid_scene(
    seed: u64,
    n: usize,
    outliers: f64,
    sigma: f64,
) -> (RigidTransform, Vec<DVec3>, Vec<DVec3>, Vec<bool>) {
    let mut rng = SplitMix64::new(seed);
    let truth = random_pose(&mut rng);
    let (mut src, mut tgt, mut bad) = (vec![], vec![], vec![]);
    for _ in 0..n {
        let p = cube(&mut rng);
        let outlier = rng.next_f64() < outliers;
        let q = if outlier {
            truth.apply(cube(&mut rng))
        } else {
            truth.apply(p) + DVec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sigma
        };
        src.push(p);
        tgt.push(q);
        bad.push(outlier);
    }
    (truth, src, tgt, bad)
}

// ---------------------------------------------------------------------------------------
// Open3D

#[test]
fn open3d_recovers_a_pose_among_outliers_and_runs_every_iteration() {
    for seed in 0..3 {
        let (truth, src, tgt, bad) = rigid_scene(seed, 100, 0.4, 0.003);
        let opts = Open3dRansacOptions::OFFICIAL
            .with_max_iteration(2000)
            .with_seed(seed);
        let est = rigid_ransac_open3d(&src, &tgt, &opts).expect("registration");
        // Confidence 1: no early stop.
        assert_eq!(est.iterations, 2000);
        // No refit: the sampled transform is off by the noise of three points, not more.
        let rot = rotation_deg(&truth.rotation, &est.transform.rotation);
        let trans = (truth.translation - est.transform.translation).length();
        assert!(rot < 1.0 && trans < 0.02, "seed {seed}: {rot}° {trans}");
        let good = bad.iter().filter(|b| !**b).count() as f64;
        assert!(est.score.fitness >= 0.9 * good / 100.0, "{:?}", est.score);
        assert!(est.score.inlier_rmse < 0.05 && est.score.inlier_rmse > 0.0);
        // The correspondence inliers are the planted inliers, bar chance hits.
        let planted_in = est.inliers.iter().filter(|&&i| bad[i]).count();
        assert!(planted_in <= 1, "{planted_in} planted outliers kept");
        assert!(est.inliers.len() as f64 >= 0.9 * good);
        // The reported score is the score of the reported transform.
        let again =
            evaluate_registration_open3d(&src, &tgt, &est.transform, opts.distance_threshold)
                .expect("score");
        assert_eq!(again, est.score);
        assert_eq!(
            est.correspondence_set.len() as f64,
            (est.score.fitness * 100.0).round()
        );
    }
}

#[test]
fn open3d_official_options_try_all_50000_hypotheses() {
    let (_, src, tgt, _) = rigid_scene(7, 12, 0.25, 0.0);
    // The official scripts pass 50000 as the confidence; Open3D clips it to 1.
    let opts = Open3dRansacOptions::OFFICIAL.with_confidence(50_000.0);
    let est = rigid_ransac_open3d(&src, &tgt, &opts).expect("registration");
    assert_eq!(est.iterations, 50_000);
}

#[test]
fn open3d_early_stop_follows_the_correspondence_inlier_ratio() {
    let (_, src, tgt, _) = rigid_scene(3, 50, 0.0, 0.0);
    // Confidence 0: ln(1 − 0) = 0, so the first hypothesis that beats fitness 0 sets the
    // bound to ⌈−0⌉ = 0. Every first sample of exact data matches at least its own points.
    let opts = Open3dRansacOptions::OFFICIAL.with_confidence(0.0);
    assert_eq!(
        rigid_ransac_open3d(&src, &tgt, &opts)
            .expect("registration")
            .iterations,
        1
    );
    // With outliers and confidence 0.99 the bound drops far below the cap.
    let (_, src, tgt, _) = rigid_scene(3, 60, 0.3, 0.0);
    let opts = Open3dRansacOptions::new(0.05).with_confidence(0.99);
    let est = rigid_ransac_open3d(&src, &tgt, &opts).expect("registration");
    // ln(0.01)/ln(1 − 0.7³) ≈ 11; a few more if the best came late or improved in steps.
    assert!(est.iterations < 200, "{}", est.iterations);
}

/// A cloud whose first `n1` correspondences follow `t1` exactly and the other `n2` follow
/// `t2` with noise. The groups' sources lie in separate slabs (`x < −0.1`, `x > 0.1`) and `t2`
/// moves its images 10 m away from `t1`'s, so a hypothesis of one group never matches a point
/// of the other, even through a nearest neighbour.
fn two_groups(
    seed: u64,
    n1: usize,
    n2: usize,
) -> (RigidTransform, RigidTransform, Vec<DVec3>, Vec<DVec3>) {
    let mut rng = SplitMix64::new(seed);
    let t1 = random_pose(&mut rng);
    let t2 = RigidTransform::new(
        random_pose(&mut rng).rotation,
        t1.translation + DVec3::new(10.0, 0.0, 0.0),
    );
    let (mut src, mut tgt) = (vec![], vec![]);
    for i in 0..n1 + n2 {
        let mut p = cube(&mut rng);
        p.x = if i < n1 {
            -0.1 - 0.9 * p.x.abs()
        } else {
            0.1 + 0.9 * p.x.abs()
        };
        src.push(p);
        if i < n1 {
            tgt.push(t1.apply(p));
        } else {
            let noise = DVec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 0.002;
            tgt.push(t2.apply(p) + noise);
        }
    }
    (t1, t2, src, tgt)
}

fn close(a: &RigidTransform, b: &RigidTransform) -> bool {
    rotation_deg(&a.rotation, &b.rotation) < 1.0 && (a.translation - b.translation).length() < 0.05
}

#[test]
fn open3d_equal_fitness_goes_to_the_smaller_rmse() {
    // 30 exact and 30 noisy correspondences: both groups' best hypotheses have fitness 0.5,
    // the exact one an RMSE of ~1e-16. Whichever is drawn first, the exact group must win.
    for seed in 0..6 {
        let (t1, _, src, tgt) = two_groups(seed, 30, 30);
        let opts = Open3dRansacOptions::OFFICIAL
            .with_max_iteration(1500)
            .with_seed(seed);
        let est = rigid_ransac_open3d(&src, &tgt, &opts).expect("registration");
        assert_eq!(est.score.fitness, 0.5, "seed {seed}");
        assert!(
            close(&est.transform, &t1),
            "seed {seed}: {:?}",
            est.transform
        );
        assert!(est.score.inlier_rmse < 1e-9);
    }
}

#[test]
fn open3d_greater_fitness_wins_despite_a_larger_rmse() {
    // 27 exact against 33 noisy: the noisy group covers more of the cloud and wins.
    for seed in 0..6 {
        let (_, t2, src, tgt) = two_groups(seed, 27, 33);
        let opts = Open3dRansacOptions::OFFICIAL
            .with_max_iteration(1500)
            .with_seed(seed);
        let est = rigid_ransac_open3d(&src, &tgt, &opts).expect("registration");
        assert_eq!(est.score.fitness, 33.0 / 60.0, "seed {seed}");
        assert!(close(&est.transform, &t2), "seed {seed}");
        assert!(est.score.inlier_rmse > 1e-4);
    }
}

#[test]
fn open3d_score_and_ranking_on_hand_built_clouds() {
    let cloud = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let score = |t: DVec3| {
        evaluate_registration_open3d(
            &cloud,
            &cloud,
            &RigidTransform::new(DMat3::IDENTITY, t),
            0.5,
        )
        .expect("score")
    };
    let exact = score(DVec3::ZERO);
    assert_eq!(
        exact,
        Open3dScore {
            fitness: 1.0,
            inlier_rmse: 0.0
        }
    );
    // A 0.3 shift along x: every point is 0.3 from its own image (the others are farther).
    let shifted = score(DVec3::new(0.3, 0.0, 0.0));
    assert_eq!(shifted.fitness, 1.0);
    assert!((shifted.inlier_rmse - 0.3).abs() < 1e-12);
    // Equal fitness: the smaller RMSE is better, not the other way, and a tie is not better.
    assert!(exact.is_better_than(&shifted) && !shifted.is_better_than(&exact));
    assert!(!exact.is_better_than(&exact));
    // Shifted by (0, 0, −0.6): (0,0,1) lands 0.4 from the origin; the others are 0.6 from
    // everything. Fitness 1/4 with RMSE 0.4 still beats nothing, loses to any full match.
    let partial = score(DVec3::new(0.0, 0.0, -0.6));
    assert_eq!(partial.fitness, 0.25);
    assert!((partial.inlier_rmse - 0.4).abs() < 1e-12);
    assert!(shifted.is_better_than(&partial) && !partial.is_better_than(&shifted));
    assert!(partial.is_better_than(&Open3dScore::NONE));
    // The bound is strict: a point exactly at the threshold does not match.
    let a = [[0.0, 0.0, 0.0]];
    let b = [[0.5, 0.0, 0.0]];
    let at = |d| evaluate_registration_open3d(&a, &b, &RigidTransform::IDENTITY, d).expect("score");
    assert_eq!(at(0.5), Open3dScore::NONE);
    assert_eq!(at(0.5 + 1e-12).fitness, 1.0);
}

#[test]
fn open3d_bad_input_is_named() {
    let (_, src, tgt, _) = rigid_scene(1, 10, 0.0, 0.0);
    let o = Open3dRansacOptions::OFFICIAL.with_max_iteration(10);
    assert!(matches!(
        rigid_ransac_open3d(&src, &tgt[..9], &o),
        Err(GeometryError::LengthMismatch { .. })
    ));
    assert_eq!(
        rigid_ransac_open3d(&src[..2], &tgt[..2], &o),
        Err(GeometryError::TooFewCorrespondences { needed: 3, got: 2 })
    );
    assert_eq!(
        rigid_ransac_open3d(&src[..4], &tgt[..4], &o.with_ransac_n(5)),
        Err(GeometryError::TooFewCorrespondences { needed: 5, got: 4 })
    );
    let mut nan = src.clone();
    nan[4].z = f64::NAN;
    assert_eq!(
        rigid_ransac_open3d(&nan, &tgt, &o),
        Err(GeometryError::NonFinite {
            input: "source",
            index: 4
        })
    );
    for d in [0.0, -0.05, f64::INFINITY] {
        let mut bad = o;
        bad.distance_threshold = d;
        assert!(matches!(
            rigid_ransac_open3d(&src, &tgt, &bad),
            Err(GeometryError::InvalidParameter {
                name: "distance_threshold",
                ..
            })
        ));
        assert!(evaluate_registration_open3d(&src, &tgt, &RigidTransform::IDENTITY, d).is_err());
    }
    assert!(matches!(
        evaluate_registration_open3d(&src[..0], &tgt, &RigidTransform::IDENTITY, 0.1),
        Err(GeometryError::TooFewCorrespondences { .. })
    ));
}

// ---------------------------------------------------------------------------------------
// OpenCV

const K: Intrinsics = Intrinsics {
    fx: 520.0,
    fy: 500.0,
    cx: 320.0,
    cy: 240.0,
};

/// Pixels over a 640×480 image at depths 2–8 m, seen from a random pose; a fraction of the
/// pixels replaced by random ones (flags: planted outlier).
fn pnp_scene(
    seed: u64,
    n: usize,
    outliers: f64,
    sigma_px: f64,
) -> (RigidTransform, Vec<DVec2>, Vec<DVec3>, Vec<bool>) {
    let mut rng = SplitMix64::new(seed);
    let truth = random_pose(&mut rng);
    let (mut px, mut world, mut bad) = (vec![], vec![], vec![]);
    for _ in 0..n {
        let p = DVec2::new(uniform(&mut rng, 0.0, 640.0), uniform(&mut rng, 0.0, 480.0));
        let cam = K.normalize(p).extend(1.0) * uniform(&mut rng, 2.0, 8.0);
        world.push(truth.inverse().apply(cam));
        let outlier = rng.next_f64() < outliers;
        px.push(if outlier {
            DVec2::new(uniform(&mut rng, 0.0, 640.0), uniform(&mut rng, 0.0, 480.0))
        } else {
            p + DVec2::new(gauss(&mut rng), gauss(&mut rng)) * sigma_px
        });
        bad.push(outlier);
    }
    (truth, px, world, bad)
}

#[test]
fn opencv_recovers_a_pose_among_outliers_and_stops_adaptively() {
    for seed in 0..3 {
        let (truth, px, world, bad) = pnp_scene(seed, 120, 0.3, 0.5);
        let opts = OpencvPnpOptions::OFFICIAL.with_seed(seed);
        let est = pnp_ransac_opencv(&px, &world, &K, &opts).expect("pose");
        let rot = rotation_deg(&truth.rotation, &est.pose.rotation);
        let trans = (truth.translation - est.pose.translation).length();
        assert!(rot < 0.5 && trans < 0.05, "seed {seed}: {rot}° {trans} m");
        // Planted outliers kept only if their random pixel fell within 8 px by chance.
        let planted_in = est.inliers.iter().filter(|&&i| bad[i]).count();
        assert!(planted_in <= 1, "seed {seed}: {planted_in}");
        let good = bad.iter().filter(|b| !**b).count();
        assert!(est.inliers.len() as f64 >= 0.95 * good as f64);
        // The loop ran until the bound the best inlier count sets (or a little past it, if
        // that count came late), far below the cap of 50 000.
        let outliers = (120 - est.inliers.len()) as f64 / 120.0;
        let bound = opencv_ransac_update_num_iters(0.99, outliers, 4, 50_000).expect("bound");
        assert!(
            est.iterations >= bound && est.iterations < 1000,
            "{} vs {bound}",
            est.iterations
        );
        // The refit is at least as good as the sample's pose on the inliers.
        let sq = |pose: &RigidTransform| -> f64 {
            est.inliers
                .iter()
                .filter_map(|&i| {
                    K.project(pose.apply(world[i]))
                        .map(|p| (p - px[i]).length_squared())
                })
                .sum()
        };
        assert!(sq(&est.pose) <= sq(&est.sample_pose));
    }
}

#[test]
fn opencv_stops_after_one_sample_when_everything_is_an_inlier() {
    // No outliers: RANSACUpdateNumIters returns 0 and the loop ends.
    let (truth, px, world, _) = pnp_scene(4, 40, 0.0, 0.0);
    let est = pnp_ransac_opencv(&px, &world, &K, &OpencvPnpOptions::OFFICIAL).expect("pose");
    assert_eq!(est.iterations, 1);
    assert_eq!(est.inliers, (0..40).collect::<Vec<_>>());
    assert!((est.pose.translation - truth.translation).length() < 1e-6);
}

#[test]
fn opencv_four_correspondences_skip_ransac() {
    let (truth, mut px, world, _) = pnp_scene(5, 4, 0.0, 0.0);
    // Even a 20 px error on one of them is kept: OpenCV does not test the threshold here.
    px[3].x += 20.0;
    let est = pnp_ransac_opencv(&px, &world, &K, &OpencvPnpOptions::OFFICIAL).expect("pose");
    assert_eq!(est.iterations, 0);
    assert_eq!(est.inliers, [0, 1, 2, 3]);
    assert_eq!(est.pose, est.sample_pose);
    assert!(rotation_deg(&truth.rotation, &est.pose.rotation) < 10.0);
}

#[test]
fn opencv_needs_a_model_with_four_inliers() {
    // Pixels unrelated to the points: every P3P pose fits its own three, and at 0.5 px no
    // fourth point, so no model is ever accepted.
    let (_, _, world, _) = pnp_scene(6, 8, 0.0, 0.0);
    let (_, px, _, _) = pnp_scene(60, 8, 1.0, 0.0);
    let opts = OpencvPnpOptions::OFFICIAL
        .with_reprojection_error(0.5)
        .with_iterations_count(300);
    assert_eq!(
        pnp_ransac_opencv(&px, &world, &K, &opts),
        Err(GeometryError::NoConsensus { iterations: 300 })
    );
}

#[test]
fn opencv_bad_input_is_named() {
    let (_, px, world, _) = pnp_scene(2, 10, 0.0, 0.0);
    let o = OpencvPnpOptions::OFFICIAL;
    assert!(matches!(
        pnp_ransac_opencv(&px[..9], &world, &K, &o),
        Err(GeometryError::LengthMismatch { .. })
    ));
    assert_eq!(
        pnp_ransac_opencv(&px[..3], &world[..3], &K, &o),
        Err(GeometryError::TooFewCorrespondences { needed: 4, got: 3 })
    );
    let mut nan = px.clone();
    nan[7].y = f64::NAN;
    assert_eq!(
        pnp_ransac_opencv(&nan, &world, &K, &o),
        Err(GeometryError::NonFinite {
            input: "pixels",
            index: 7
        })
    );
    for (opts, name) in [
        (o.with_reprojection_error(0.0), "reprojection_error"),
        (o.with_reprojection_error(-8.0), "reprojection_error"),
        (o.with_confidence(1.0), "confidence"),
        (o.with_iterations_count(0), "iterations_count"),
    ] {
        assert!(
            matches!(pnp_ransac_opencv(&px, &world, &K, &opts), Err(GeometryError::InvalidParameter { name: n, .. }) if n == name),
            "{name}"
        );
    }
    let bad_k = Intrinsics { fx: 0.0, ..K };
    assert!(pnp_ransac_opencv(&px, &world, &bad_k, &o).is_err());
}
