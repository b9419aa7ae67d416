//! The official ModelNet sample pair (`tests/assets/modelnet_pair/`, copied from
//! `shared/assets/`): rigid registration of its ground-truth correspondences, and the grid
//! and normalisation pre-processing against the stored arrays, read with the runtime's own
//! NPY and PLY readers.

use glam::DVec3;
use unicorrn_geometry::metrics::{rotation_error_deg, translation_error};
use unicorrn_geometry::{
    RansacOptions, RigidTransform, denormalize, kabsch, normalize_coord, rigid_ransac, voxel_coords,
};
use unicorrn_model::{parse_npy, read_ply};

fn data(name: &str) -> Vec<u8> {
    let path = unicorrn_tests::repo_root()
        .join("tests/assets/modelnet_pair")
        .join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// An `.npy` array of the pair: its shape and its values as f64.
fn npy(name: &str) -> (Vec<usize>, Vec<f64>) {
    let bytes = data(name);
    let array = parse_npy(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    (array.shape.clone(), array.values_f64())
}

fn npy_points_f32(name: &str) -> Vec<[f32; 3]> {
    let (shape, v) = npy(name);
    assert_eq!(shape.last(), Some(&3));
    v.chunks_exact(3)
        .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
        .collect()
}

/// The points of a PLY of the pair, as the f32 it stores.
fn ply_points_f32(name: &str) -> Vec<[f32; 3]> {
    let points = read_ply(&data(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    points.iter().map(|p| p.map(|v| v as f32)).collect()
}

/// All numbers in the JSON value following `"key":` (flattening nested arrays), parsed
/// from their text: exact, where `serde_json` without `float_roundtrip` may be one ulp off
/// (the test compares the f32 statistics exactly).
fn json_numbers(json: &str, key: &str) -> Vec<f64> {
    let rest = json
        .split(&format!("\"{key}\""))
        .nth(1)
        .expect("key present");
    let rest = rest
        .trim_start()
        .strip_prefix(':')
        .expect("colon")
        .trim_start();
    let mut depth = 0;
    let mut end = rest.len();
    for (i, ch) in rest.char_indices() {
        match ch {
            '[' => depth += 1,
            ']' => {
                depth -= 1;
                if depth == 0 {
                    end = i;
                    break;
                }
            }
            ',' | '}' if depth == 0 => {
                end = i;
                break;
            }
            _ => {}
        }
    }
    rest[..end]
        .split(|c: char| c == ',' || c == '[' || c == ']' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("number"))
        .collect()
}

struct Meta {
    src_centroid: DVec3,
    src_length: f64,
    tgt_centroid: DVec3,
    tgt_length: f64,
    tgt2src: Vec<f64>,
}

fn meta() -> Meta {
    let json = String::from_utf8(data("meta.json")).expect("utf8");
    let v3 = |k: &str| {
        let v = json_numbers(&json, k);
        DVec3::new(v[0], v[1], v[2])
    };
    Meta {
        src_centroid: v3("src_centroid"),
        src_length: json_numbers(&json, "src_length")[0],
        tgt_centroid: v3("tgt_centroid"),
        tgt_length: json_numbers(&json, "tgt_length")[0],
        tgt2src: json_numbers(&json, "tgt2src_transform"),
    }
}

fn transform_from_row_major(m: &[f64]) -> RigidTransform {
    let mut rows = [[0.0; 4]; 4];
    for (i, row) in rows.iter_mut().enumerate() {
        row.copy_from_slice(&m[4 * i..4 * i + 4]);
    }
    RigidTransform::from_matrix4(&rows).expect("finite")
}

/// The 50 correspondences de-normalised with their own cloud's centroid and length:
/// (targets in the tgt frame, queries in the src frame).
fn correspondences(meta: &Meta) -> (Vec<DVec3>, Vec<DVec3>) {
    let denorm = |name: &str, c: DVec3, l: f64| -> Vec<DVec3> {
        npy(name)
            .1
            .chunks_exact(3)
            .map(|p| DVec3::new(p[0], p[1], p[2]) * l + c)
            .collect()
    };
    (
        denorm("targets.npy", meta.tgt_centroid, meta.tgt_length),
        denorm("queries.npy", meta.src_centroid, meta.src_length),
    )
}

#[test]
fn kabsch_on_ground_truth_correspondences_recovers_tgt2src() {
    let meta = meta();
    let (shape, stored) = npy("tgt2src_transform.npy");
    assert_eq!(shape, [1, 4, 4]);
    let gt = transform_from_row_major(&stored);
    // meta.json carries the same matrix.
    assert!(
        meta.tgt2src
            .iter()
            .zip(&stored)
            .all(|(a, b)| (a - b).abs() < 1e-7)
    );

    let (targets, queries) = correspondences(&meta);
    assert_eq!(targets.len(), 50);
    let residual_rmse = (targets
        .iter()
        .zip(&queries)
        .map(|(t, q)| (gt.apply(*t) - *q).length_squared())
        .sum::<f64>()
        / 50.0)
        .sqrt();
    assert!(
        (residual_rmse - 2.6e-3).abs() < 0.3e-3,
        "README says ~2.6e-3, got {residual_rmse}"
    );

    let est = kabsch(&targets, &queries, None).expect("kabsch");
    let rre = rotation_error_deg(&gt.rotation, &est.rotation);
    let rte = translation_error(gt.translation, est.translation);
    assert!(rre <= 0.1, "RRE {rre}°");
    assert!(rte <= 1e-3, "RTE {rte}");

    // RANSAC on the same pairs (all inliers at 1 cm) lands on the same answer.
    let ransac =
        rigid_ransac(&targets, &queries, &RansacOptions::new(0.01).with_seed(5)).expect("ransac");
    assert!(
        ransac.inliers.len() >= 45,
        "{} inliers",
        ransac.inliers.len()
    );
    assert!(rotation_error_deg(&gt.rotation, &ransac.model.rotation) <= 0.1);
    assert!(translation_error(gt.translation, ransac.model.translation) <= 1e-3);
}

#[test]
fn grid_sample_reproduces_the_stored_grid_coords() {
    for (pcd, grid) in [
        ("src_pcd.npy", "src_grid_coord.npy"),
        ("tgt_pcd.npy", "tgt_grid_coord.npy"),
    ] {
        let points = npy_points_f32(pcd);
        let (shape, expected) = npy(grid);
        assert_eq!(shape, [points.len(), 3]);
        let got = voxel_coords(&points, 0.02).expect("grid");
        let mismatches = got
            .iter()
            .flatten()
            .zip(&expected)
            .filter(|(g, e)| f64::from(**g) != **e)
            .count();
        assert_eq!(mismatches, 0, "{pcd}: {mismatches} coordinates differ");
        // No de-duplication: the target cloud has two points sharing a cell with another.
        let mut unique = got.clone();
        unique.sort_unstable();
        unique.dedup();
        let expected_duplicates = if pcd == "tgt_pcd.npy" { 2 } else { 0 };
        assert_eq!(got.len() - unique.len(), expected_duplicates, "{pcd}");
    }
}

#[test]
fn normalize_coord_of_the_raw_cloud_gives_the_stored_frame() {
    let meta = meta();
    let raw = ply_points_f32("src.ply");
    let stored = npy_points_f32("src_pcd.npy");
    assert_eq!(raw.len(), stored.len());
    let (norm, got) = normalize_coord(&raw).expect("normalize");
    // The raw cloud is the de-normalised f32 cloud; the f32 statistics come back exactly,
    // and the normalised points to within one f32 ulp.
    assert_eq!(got.centroid.map(f64::from), meta.src_centroid.to_array());
    assert_eq!(f64::from(got.length), meta.src_length);
    let max_dev = norm
        .iter()
        .zip(&stored)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
        .fold(0f32, f32::max);
    assert!(max_dev <= 1.2e-7, "normalised cloud differs by {max_dev}");
    let max_radius = norm
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
        .fold(0f32, f32::max);
    assert!((max_radius - 1.0).abs() < 1e-6);
    // And denormalize inverts it back onto the raw cloud.
    let back = denormalize(&norm, &got);
    let max_back = back
        .iter()
        .zip(&raw)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
        .fold(0f32, f32::max);
    assert!(max_back < 2e-6, "round trip differs by {max_back}");
}
