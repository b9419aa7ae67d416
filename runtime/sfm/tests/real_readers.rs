//! The outputs read by the real readers: pycolmap and h5py (through `read_outputs.py`, with
//! the python named by `UNICORRN_PYTHON`, default `python3`) and Debian's `colmap` 3.8
//! (`database_merger`, which reads every table through COLMAP's own reader and writes it
//! again through its own writer).
//!
//! Each test is skipped, with a note, when its reader is missing, unless
//! `UNICORRN_REQUIRE_PYTHON=1` / `UNICORRN_REQUIRE_COLMAP=1`, which make it fail.
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

#[cfg(feature = "hloc")]
use common::{Scene, colmap_bits, hloc_bits, mat_bits};
use common::{scratch_dir, write_scene};
use rusqlite::Connection;
#[cfg(feature = "hloc")]
use serde_json::Value;

fn required(var: &str) -> bool {
    std::env::var(var).is_ok_and(|v| v == "1")
}

fn skip(var: &str, why: &str) {
    assert!(!required(var), "{var}=1 but {why}");
    eprintln!("note: skipped, {why} (set {var}=1 to make this a failure)");
}

#[cfg(feature = "hloc")]
fn u32_pairs(v: &Value) -> Vec<[u32; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_u64().unwrap() as u32, p[1].as_u64().unwrap() as u32])
        .collect()
}

#[cfg(feature = "hloc")]
#[test]
fn pycolmap_and_h5py_read_what_was_written() {
    let python = std::env::var("UNICORRN_PYTHON").unwrap_or_else(|_| "python3".into());
    let dir = scratch_dir("python-readers");
    let scene = write_scene(&dir);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_outputs.py");
    let mut cmd = Command::new(&python);
    cmd.arg(&script)
        .arg(&scene.database)
        .arg(&scene.features)
        .arg(&scene.matches);
    for p in &scene.pairs {
        cmd.arg(format!("{}:{}", p.name0, p.name1));
    }
    let out = match cmd.output() {
        Ok(out) => out,
        Err(e) => {
            return skip(
                "UNICORRN_REQUIRE_PYTHON",
                &format!("{python} cannot run: {e}"),
            );
        }
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    if out.status.code() == Some(3) {
        return skip(
            "UNICORRN_REQUIRE_PYTHON",
            &format!("{python}: {}", stderr.trim()),
        );
    }
    assert!(out.status.success(), "read_outputs.py failed: {stderr}");
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!(
        "read with pycolmap {} and h5py {}",
        json["colmap"]["pycolmap"], json["hloc"]["h5py"]
    );
    check_pycolmap(&scene, &json["colmap"]);
    check_h5py(&scene, &json["hloc"]);
}

#[cfg(feature = "hloc")]
fn check_pycolmap(scene: &Scene, colmap: &Value) {
    for image in &scene.images {
        let got = &colmap["images"][image.name];
        assert_eq!(
            got["id"].as_u64(),
            Some(u64::from(image.id)),
            "{}",
            image.name
        );
        assert_eq!(
            u32_pairs(&got["keypoints"]),
            colmap_bits(&image.keypoints),
            "{}",
            image.name
        );
        let camera = &colmap["cameras"][got["camera_id"].as_u64().unwrap().to_string()];
        assert_eq!(camera["model"], image.camera.model.name());
        assert_eq!(camera["width"].as_u64(), Some(image.camera.width));
        assert_eq!(camera["height"].as_u64(), Some(image.camera.height));
        let params: Vec<u64> = image.camera.params.iter().map(|p| p.to_bits()).collect();
        let got_params: Vec<u64> = camera["params"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(got_params, params);
    }
    let pairs = colmap["pairs"].as_array().unwrap();
    for (pair, got) in scene.pairs.iter().zip(pairs) {
        // pycolmap returns matches and geometries in the order they were asked for.
        assert_eq!(
            u32_pairs(&got["matches"]),
            pair.matches,
            "{} {}",
            pair.name0,
            pair.name1
        );
        match &pair.geometry {
            None => assert!(got.get("config").is_none()),
            Some(g) => {
                assert_eq!(got["config"].as_i64(), Some(g.config.code()));
                assert_eq!(u32_pairs(&got["inlier_matches"]), g.inlier_matches);
                let f: Vec<u64> = got["F"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_u64().unwrap()))
                    .collect();
                assert_eq!(f, mat_bits(&g.f.unwrap()));
            }
        }
    }
}

#[cfg(feature = "hloc")]
fn check_h5py(scene: &Scene, hloc: &Value) {
    for image in &scene.images {
        let got = &hloc["features"][image.name];
        assert_eq!(got["keypoints_dtype"], "float32");
        assert_eq!(got["image_size_dtype"], "int64");
        assert_eq!(
            u32_pairs(&got["keypoints"]),
            hloc_bits(&image.keypoints),
            "{}",
            image.name
        );
        assert_eq!(got["image_size"][0].as_u64(), Some(image.size.0));
        assert_eq!(got["image_size"][1].as_u64(), Some(image.size.1));
    }
    let matches = hloc["matches"].as_array().unwrap();
    for (pair, got) in scene.pairs.iter().zip(matches) {
        assert_eq!(got["matches0_dtype"], "int32");
        assert_eq!(got["scores_dtype"], "float16");
        assert_eq!(
            got["matches0_len"].as_u64(),
            Some(pair.num_keypoints0 as u64)
        );
        // hloc's get_matches lists matches by image 0's keypoint.
        let mut expect: Vec<([u32; 2], u16)> = pair
            .matches
            .iter()
            .zip(&pair.scores)
            .map(|(&m, &s)| (m, half::f16::from_f32(s).to_bits()))
            .collect();
        expect.sort_by_key(|(m, _)| m[0]);
        let got_m = u32_pairs(&got["matches"]);
        let got_s: Vec<u16> = got["scores"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u16)
            .collect();
        let got: Vec<([u32; 2], u16)> = got_m.into_iter().zip(got_s).collect();
        assert_eq!(got, expect, "{} {}", pair.name0, pair.name1);
    }
}

type Tables = (
    HashMap<String, (i64, i64, i64, Vec<u8>, Vec<[u32; 2]>)>,
    HashMap<(String, String), Vec<u8>>,
    HashMap<(String, String), (i64, Vec<u8>, Option<Vec<u8>>)>,
);

/// Cameras and keypoints by image name, matches and geometries by the names of the pair in
/// increasing id order: comparable across databases whose ids differ.
fn tables(path: &Path) -> Tables {
    let conn = Connection::open(path).unwrap();
    let mut names = HashMap::new();
    let mut images = HashMap::new();
    let mut s = conn
        .prepare(
            "SELECT images.image_id, images.name, cameras.model, cameras.width, cameras.height, \
             cameras.params, keypoints.cols, keypoints.data FROM images \
             JOIN cameras ON cameras.camera_id = images.camera_id \
             JOIN keypoints ON keypoints.image_id = images.image_id",
        )
        .unwrap();
    let rows = s
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, String>(1)?,
                (r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?),
                (r.get::<_, i64>(6)?, r.get::<_, Vec<u8>>(7)?),
            ))
        })
        .unwrap();
    for row in rows {
        // COLMAP writes 6 columns (x, y and the affine shape); x and y come first.
        let (id, name, (model, w, h, params), (cols, data)) = row.unwrap();
        let xy = data
            .chunks_exact(usize::try_from(cols).unwrap() * 4)
            .map(|row| {
                let at = |i: usize| u32::from_le_bytes(row[i..i + 4].try_into().unwrap());
                [at(0), at(4)]
            })
            .collect();
        names.insert(id, name.clone());
        images.insert(name, (model, w, h, params, xy));
    }
    let pair_names = |pair: i64| {
        let (a, b) = (pair / 2_147_483_647, pair % 2_147_483_647);
        (names[&a].clone(), names[&b].clone())
    };
    let mut matches = HashMap::new();
    let mut s = conn.prepare("SELECT pair_id, data FROM matches").unwrap();
    for row in s
        .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?)))
        .unwrap()
    {
        let (pair, data) = row.unwrap();
        matches.insert(pair_names(pair), data);
    }
    let mut geometries = HashMap::new();
    let mut s = conn
        .prepare("SELECT pair_id, config, data, F FROM two_view_geometries")
        .unwrap();
    for row in s
        .query_map([], |r| {
            Ok((r.get::<_, i64>(0)?, (r.get(1)?, r.get(2)?, r.get(3)?)))
        })
        .unwrap()
    {
        let (pair, rest) = row.unwrap();
        geometries.insert(pair_names(pair), rest);
    }
    (images, matches, geometries)
}

#[test]
fn colmap_reads_what_was_written() {
    let colmap = std::env::var("UNICORRN_COLMAP").unwrap_or_else(|_| "colmap".into());
    if Command::new(&colmap).arg("help").output().is_err() {
        return skip(
            "UNICORRN_REQUIRE_COLMAP",
            &format!("{colmap} is not on PATH"),
        );
    }
    let dir = scratch_dir("colmap-reader");
    let scene = write_scene(&dir);
    let run = |args: &[&dyn AsRef<std::ffi::OsStr>]| {
        let out = Command::new(&colmap)
            .args(args.iter().map(|a| a.as_ref()))
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let empty = dir.join("empty.db");
    let merged = dir.join("merged.db");
    let (ok, log) = run(&[&"database_creator", &"--database_path", &empty]);
    assert!(ok, "database_creator: {log}");
    let (ok, log) = run(&[
        &"database_merger",
        &"--database_path1",
        &scene.database,
        &"--database_path2",
        &empty,
        &"--merged_database_path",
        &merged,
    ]);
    assert!(ok, "colmap could not read the database: {log}");
    let ours = tables(&scene.database);
    let theirs = tables(&merged);
    assert_eq!(ours.0.len(), scene.images.len());
    assert_eq!(theirs.0, ours.0, "cameras and keypoints");
    assert_eq!(ours.1.len(), scene.pairs.len());
    assert_eq!(theirs.1, ours.1, "matches");
    assert_eq!(theirs.2, ours.2, "two-view geometries");

    // The same reader refuses a malformed database: a keypoint blob one float short.
    let broken = dir.join("broken.db");
    std::fs::copy(&scene.database, &broken).unwrap();
    Connection::open(&broken)
        .unwrap()
        .execute(
            "UPDATE keypoints SET data = substr(data, 1, length(data) - 4) WHERE image_id = 1",
            [],
        )
        .unwrap();
    let (ok, _) = run(&[
        &"database_merger",
        &"--database_path1",
        &broken,
        &"--database_path2",
        &empty,
        &"--merged_database_path",
        &dir.join("merged-broken.db"),
    ]);
    assert!(!ok, "colmap accepted a truncated keypoint blob");
}
