//! The mappers start from our database: a synthetic scene (four cameras on an arc around a
//! cloud of points, exact projections, matches through the per-image keypoint sets) is
//! reconstructed by Debian's `colmap mapper` (3.8) and by pycolmap's incremental mapper,
//! every image registered.
//!
//! Skipped with a note when the mapper is missing, unless `UNICORRN_REQUIRE_COLMAP=1` /
//! `UNICORRN_REQUIRE_PYTHON=1`.
#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    reason = "a test binary: a panic is a failed test"
)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::scratch_dir;
use unicorrn_sfm::{
    Camera, ColmapDatabase, KeypointSet, Mat3, RelativePose, TwoViewConfig, TwoViewGeometry,
    one_to_one,
};

const NAMES: [&str; 4] = ["arc/0.png", "arc/1.png", "arc/2.png", "arc/3.png"];
const ANGLES_DEG: [f64; 4] = [-30.0, -10.0, 10.0, 30.0];
const W: f64 = 640.0;
const H: f64 = 480.0;
const FOCAL: f64 = 500.0;

fn required(var: &str) -> bool {
    std::env::var(var).is_ok_and(|v| v == "1")
}

fn skip(var: &str, why: &str) {
    assert!(!required(var), "{var}=1 but {why}");
    eprintln!("note: skipped, {why} (set {var}=1 to make this a failure)");
}

fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn apply(r: &Mat3, x: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| (0..3).map(|k| r[i][k] * x[k]).sum())
}

/// The scene, written to `dir/database.db`.
fn write_synthetic(dir: &Path) -> PathBuf {
    // Camera i: x_cam = R_y(θ_i)·X + (0, 0, 6), looking at the origin from 6 units away.
    let t = [0.0, 0.0, 6.0];
    let cams: Vec<Mat3> = ANGLES_DEG.iter().map(|a| rot_y(a.to_radians())).collect();
    let project = |i: usize, x: [f64; 3]| {
        let c = apply(&cams[i], x);
        let c = [c[0] + t[0], c[1] + t[1], c[2] + t[2]];
        [FOCAL * c[0] / c[2] + W / 2.0, FOCAL * c[1] / c[2] + H / 2.0]
    };
    // Points in a ball of radius 1.5 on a deterministic spiral.
    let points: Vec<[f64; 3]> = (0..400)
        .map(|k| {
            let k = f64::from(k);
            let (u, v) = ((k * 0.618_034).fract(), (k * 0.414_214).fract());
            let r = 1.5 * ((k * 0.732_051).fract()).cbrt();
            let (theta, z) = (std::f64::consts::TAU * u, 2.0 * v - 1.0);
            let s = (1.0 - z * z).sqrt();
            [r * s * theta.cos(), r * s * theta.sin(), r * z]
        })
        .collect();
    let path = dir.join("database.db");
    let mut db = ColmapDatabase::create(&path).unwrap();
    let camera = db
        .add_camera(&Camera::pinhole(640, 480, FOCAL, FOCAL, W / 2.0, H / 2.0))
        .unwrap();
    let ids: Vec<u32> = NAMES
        .iter()
        .map(|n| db.add_image(n, camera).unwrap())
        .collect();
    let mut sets: Vec<KeypointSet> = NAMES
        .iter()
        .map(|_| KeypointSet::with_default_radius())
        .collect();
    let k_inv: Mat3 = [
        [1.0 / FOCAL, 0.0, -W / 2.0 / FOCAL],
        [0.0, 1.0 / FOCAL, -H / 2.0 / FOCAL],
        [0.0, 0.0, 1.0],
    ];
    for i in 0..4 {
        for j in i + 1..4 {
            let mut matches = Vec::new();
            for &x in &points {
                let (p, q) = (project(i, x), project(j, x));
                matches.push([sets[i].insert(p).unwrap(), sets[j].insert(q).unwrap()]);
            }
            let scores = vec![1.0; matches.len()];
            let kept: Vec<[u32; 2]> = one_to_one(&matches, &scores)
                .unwrap()
                .into_iter()
                .map(|k| matches[k])
                .collect();
            // cam_j from cam_i: R = R_j R_iᵀ, t' = t − R t; E = [t']ₓ R, F = K⁻ᵀ E K⁻¹.
            let r = mul(&cams[j], &transpose(&cams[i]));
            let rt = apply(&r, t);
            let tt = [t[0] - rt[0], t[1] - rt[1], t[2] - rt[2]];
            let tx: Mat3 = [
                [0.0, -tt[2], tt[1]],
                [tt[2], 0.0, -tt[0]],
                [-tt[1], tt[0], 0.0],
            ];
            let e = mul(&tx, &r);
            let f = mul(&transpose(&k_inv), &mul(&e, &k_inv));
            let half = (ANGLES_DEG[j] - ANGLES_DEG[i]).to_radians() / 2.0;
            let geometry = TwoViewGeometry {
                config: TwoViewConfig::Calibrated,
                inlier_matches: kept.clone(),
                f: Some(f),
                e: Some(e),
                h: None,
                cam2_from_cam1: Some(RelativePose {
                    qvec: [half.cos(), 0.0, half.sin(), 0.0],
                    tvec: tt,
                }),
            };
            // Odd pairs are given the other way round, to go through the swapped writer.
            if (i + j) % 2 == 1 {
                let flipped = TwoViewGeometry {
                    inlier_matches: kept.iter().map(|&[a, b]| [b, a]).collect(),
                    f: Some(transpose(&f)),
                    e: Some(transpose(&e)),
                    cam2_from_cam1: None,
                    ..geometry
                };
                let swapped: Vec<[u32; 2]> = kept.iter().map(|&[a, b]| [b, a]).collect();
                db.add_matches(ids[j], ids[i], &swapped).unwrap();
                db.add_two_view_geometry(ids[j], ids[i], &flipped).unwrap();
            } else {
                db.add_matches(ids[i], ids[j], &kept).unwrap();
                db.add_two_view_geometry(ids[i], ids[j], &geometry).unwrap();
            }
        }
    }
    for (id, set) in ids.iter().zip(&sets) {
        // Exact projections of one point land on one keypoint in every pair.
        assert!(set.len() <= points.len());
        db.set_keypoints(*id, set.points()).unwrap();
    }
    db.finish().unwrap();
    path
}

fn transpose(m: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}

#[test]
fn colmap_mapper_registers_every_image() {
    let colmap = std::env::var("UNICORRN_COLMAP").unwrap_or_else(|_| "colmap".into());
    if Command::new(&colmap).arg("help").output().is_err() {
        return skip(
            "UNICORRN_REQUIRE_COLMAP",
            &format!("{colmap} is not on PATH"),
        );
    }
    let dir = scratch_dir("colmap-mapper");
    let db = write_synthetic(&dir);
    let (images, out) = (dir.join("images"), dir.join("sparse"));
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    let mapped = Command::new(&colmap)
        .arg("mapper")
        .arg("--database_path")
        .arg(&db)
        .arg("--image_path")
        .arg(&images)
        .arg("--output_path")
        .arg(&out)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&mapped.stderr).into_owned()
        + &String::from_utf8_lossy(&mapped.stdout);
    assert!(mapped.status.success(), "colmap mapper failed: {log}");
    let analysed = Command::new(&colmap)
        .arg("model_analyzer")
        .arg("--path")
        .arg(out.join("0"))
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&analysed.stderr).into_owned()
        + &String::from_utf8_lossy(&analysed.stdout);
    assert!(
        analysed.status.success(),
        "model_analyzer: {report}\nmapper: {log}"
    );
    let registered = report
        .lines()
        .find_map(|l| l.split("Registered images:").nth(1))
        .map(|n| n.trim().to_string());
    assert_eq!(registered.as_deref(), Some("4"), "{report}");
}

#[test]
fn pycolmap_mapper_registers_every_image() {
    let python = std::env::var("UNICORRN_PYTHON").unwrap_or_else(|_| "python3".into());
    let dir = scratch_dir("pycolmap-mapper");
    let db = write_synthetic(&dir);
    let (images, out) = (dir.join("images"), dir.join("sparse"));
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/map_database.py");
    let run = Command::new(&python)
        .arg(&script)
        .arg(&db)
        .arg(&images)
        .arg(&out)
        .output();
    let run = match run {
        Ok(run) => run,
        Err(e) => {
            return skip(
                "UNICORRN_REQUIRE_PYTHON",
                &format!("{python} cannot run: {e}"),
            );
        }
    };
    let stderr = String::from_utf8_lossy(&run.stderr);
    if run.status.code() == Some(3) {
        return skip(
            "UNICORRN_REQUIRE_PYTHON",
            &format!("{python}: {}", stderr.trim()),
        );
    }
    assert!(run.status.success(), "map_database.py failed: {stderr}");
    let json: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let recs = json["reconstructions"].as_array().unwrap();
    assert_eq!(recs.len(), 1, "{json}");
    assert_eq!(recs[0]["images"], serde_json::json!(NAMES), "{json}");
    assert!(recs[0]["points3D"].as_u64().unwrap() > 300, "{json}");
}
