//! `unicorrn match-pairs` on a small directory with the tiny fixture model: every pair of the
//! plan in the JSON lines, each image encoded once, the COLMAP database and hloc files
//! consistent with the lines (every written match is a kept match, merged within the
//! radius), read back by the real readers (pycolmap and h5py through
//! `runtime/sfm/tests/read_outputs.py`, Debian's `colmap` 3.8), and a resumed run that skips
//! what is written.

#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a test binary: a panic is a failed test, and files are what it checks"
)]

mod support;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use support::{TempDir, asset, fixture, repo};
use unicorrn_model::{RgbImage, decode_image, write_png};
use unicorrn_sfm::{ColmapDatabase, HlocFeatures, HlocMatches};

fn unicorrn(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unicorrn"))
        .args(args)
        .output()
        .expect("spawn the unicorrn binary")
}

fn ok(args: &[&str]) -> (String, String) {
    let out = unicorrn(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "`unicorrn {}` failed: {stderr}",
        args.join(" ")
    );
    (String::from_utf8(out.stdout).unwrap(), stderr)
}

/// Four images: the two sample photos, image A upside down (PNG) and B in a subdirectory.
fn image_dir(dir: &TempDir) -> std::path::PathBuf {
    let images = dir.path("images");
    std::fs::create_dir_all(images.join("sub")).unwrap();
    std::fs::copy(asset("image_a.jpg"), images.join("a.jpg")).unwrap();
    std::fs::copy(asset("image_b.jpg"), images.join("b.jpg")).unwrap();
    std::fs::copy(asset("image_b.jpg"), images.join("sub/d.jpg")).unwrap();
    let a = decode_image(&std::fs::read(asset("image_a.jpg")).unwrap()).unwrap();
    let row = a.width * 3;
    let flipped = RgbImage {
        data: a.data.chunks_exact(row).rev().flatten().copied().collect(),
        ..a
    };
    write_png(&images.join("c.png"), &flipped).unwrap();
    images
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn pair_names(lines: &[Value]) -> Vec<(String, String)> {
    lines
        .iter()
        .map(|l| {
            (
                l["image_a"].as_str().unwrap().to_owned(),
                l["image_b"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

fn xy(v: &Value) -> [f64; 2] {
    [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()]
}

fn close(a: [f64; 2], b: [f64; 2], radius: f64) -> bool {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() <= radius + 1e-3
}

#[test]
fn match_pairs_writes_every_output_and_resumes() {
    let dir = TempDir::new("match-pairs");
    let images = image_dir(&dir);
    let (db, hloc, jsonl) = (
        dir.path("sfm.db"),
        dir.path("hloc"),
        dir.path("pairs.jsonl"),
    );
    let weights = fixture("weights.safetensors");
    let args: Vec<String> = [
        images.to_str().unwrap(),
        "--sequential",
        "2",
        "--preset",
        "tiny",
        "--weights",
        weights.to_str().unwrap(),
        "--grid-step",
        "48",
        "--database",
        db.to_str().unwrap(),
        "--hloc",
        hloc.to_str().unwrap(),
        "--output",
        jsonl.to_str().unwrap(),
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .collect();
    let mut argv = vec!["match-pairs"];
    argv.extend(args.iter().map(String::as_str));
    let (_, stderr) = ok(&argv);
    // a.jpg b.jpg c.png sub/d.jpg, each with the next two.
    assert!(
        stderr.contains("4 images, 5 pairs: 0 already written, 5 to match"),
        "{stderr}"
    );
    assert!(stderr.contains("4 image encodings, 6 reused"), "{stderr}");
    let written = lines(&jsonl);
    let names = pair_names(&written);
    let want: Vec<(String, String)> = [
        ("a.jpg", "b.jpg"),
        ("a.jpg", "c.png"),
        ("b.jpg", "c.png"),
        ("b.jpg", "sub/d.jpg"),
        ("c.png", "sub/d.jpg"),
    ]
    .iter()
    .map(|(a, b)| ((*a).to_owned(), (*b).to_owned()))
    .collect();
    assert_eq!(names, want);

    // The database: every pair, each written match within the merge radius (1 px) of a
    // line's query and match, inliers among the matches.
    let database = ColmapDatabase::open_existing(&db).unwrap();
    let held: BTreeSet<(String, String)> = database.matched_pairs().unwrap().into_iter().collect();
    assert_eq!(held, want.iter().cloned().collect());
    let features = HlocFeatures::open_existing(hloc.join("features.h5")).unwrap();
    let matches = HlocMatches::open_existing(hloc.join("matches.h5")).unwrap();
    for line in &written {
        let (a, b) = (
            line["image_a"].as_str().unwrap(),
            line["image_b"].as_str().unwrap(),
        );
        assert!(matches.has_pair(a, b), "{a} {b} in matches.h5");
        let ka = database.keypoints(database.image_id(a).unwrap()).unwrap();
        let kb = database.keypoints(database.image_id(b).unwrap()).unwrap();
        // hloc's keypoints, read back into the pipelines' frame, are the database's
        // (both stored as f32).
        let ha = features.keypoints(a).unwrap();
        assert_eq!(ha.len(), ka.len());
        for (h, k) in ha.iter().zip(&ka) {
            assert!(
                (h[0] - k[0]).abs() < 1e-3 && (h[1] - k[1]).abs() < 1e-3,
                "{h:?} {k:?}"
            );
        }
        let kept = line["matches"].as_array().unwrap();
        for m in kept {
            let (q, t) = (xy(&m["query"]), xy(&m["match"]));
            assert!(
                ka.iter().any(|k| close(*k, q, 1.0)),
                "{a}: query {q:?} has a keypoint"
            );
            assert!(
                kb.iter().any(|k| close(*k, t, 1.0)),
                "{b}: match {t:?} has a keypoint"
            );
        }
        assert!(line["geometry"].is_object() || line["unverified"].is_string());
    }
    drop((database, features, matches));

    // Resumed: nothing left to match, nothing rewritten.
    let before = (std::fs::read(&jsonl).unwrap(), std::fs::read(&db).unwrap());
    let (_, stderr) = ok(&argv);
    assert!(stderr.contains("5 already written, 0 to match"), "{stderr}");
    assert_eq!(
        before,
        (std::fs::read(&jsonl).unwrap(), std::fs::read(&db).unwrap())
    );

    // A line lost from the JSON lines: that pair alone is matched again, and written there
    // only (the database and hloc hold it), with the same matches as before.
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let kept: Vec<&str> = text.lines().take(4).collect();
    std::fs::write(&jsonl, format!("{}\n", kept.join("\n"))).unwrap();
    let (_, stderr) = ok(&argv);
    assert!(stderr.contains("4 already written, 1 to match"), "{stderr}");
    let again = lines(&jsonl);
    assert_eq!(pair_names(&again), want);
    assert_eq!(again[4]["matches"], written[4]["matches"]);

    real_readers(&db, &hloc, &want);
}

/// pycolmap and h5py read the database and the h5 files (when the python named by
/// `UNICORRN_PYTHON` has them; required with `UNICORRN_REQUIRE_PYTHON=1`), and COLMAP 3.8
/// merges the database (when `colmap` is on PATH; required with `UNICORRN_REQUIRE_COLMAP=1`).
fn real_readers(db: &Path, hloc: &Path, pairs: &[(String, String)]) {
    let python = std::env::var("UNICORRN_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = repo().join("runtime/sfm/tests/read_outputs.py");
    let mut cmd = Command::new(&python);
    cmd.arg(&script)
        .arg(db)
        .arg(hloc.join("features.h5"))
        .arg(hloc.join("matches.h5"));
    for (a, b) in pairs {
        cmd.arg(format!("{a}:{b}"));
    }
    let out = cmd.output().unwrap();
    if out.status.code() == Some(3) {
        assert!(
            std::env::var("UNICORRN_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "{python} lacks pycolmap or h5py, and UNICORRN_REQUIRE_PYTHON=1"
        );
        eprintln!("skipped the real readers: {python} lacks pycolmap or h5py");
    } else {
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let seen: Value = serde_json::from_slice(&out.stdout).unwrap();
        let database = ColmapDatabase::open_existing(db).unwrap();
        for image in seen["colmap"]["images"].as_object().unwrap().keys() {
            let ours: Vec<[u32; 2]> = database
                .keypoints(database.image_id(image).unwrap())
                .unwrap()
                .iter()
                .map(|k| [(k[0] as f32).to_bits(), (k[1] as f32).to_bits()])
                .collect();
            let theirs: Vec<[u32; 2]> = seen["colmap"]["images"][image]["keypoints"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| [p[0].as_u64().unwrap() as u32, p[1].as_u64().unwrap() as u32])
                .collect();
            assert_eq!(theirs, ours, "pycolmap's keypoints of {image}");
        }
        assert_eq!(
            seen["colmap"]["pairs"].as_array().unwrap().len(),
            pairs.len()
        );
        assert_eq!(
            seen["hloc"]["matches"].as_array().unwrap().len(),
            pairs.len()
        );
    }

    let colmap = std::env::var("UNICORRN_COLMAP").unwrap_or_else(|_| "colmap".into());
    if Command::new(&colmap).arg("help").output().is_err() {
        assert!(
            std::env::var("UNICORRN_REQUIRE_COLMAP").as_deref() != Ok("1"),
            "{colmap} is not on PATH, and UNICORRN_REQUIRE_COLMAP=1"
        );
        eprintln!("skipped colmap: {colmap} is not on PATH");
        return;
    }
    let dir = db.parent().unwrap();
    let (empty, merged) = (dir.join("empty.db"), dir.join("merged.db"));
    let run = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(&colmap).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "colmap {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&[
        "database_creator".as_ref(),
        "--database_path".as_ref(),
        empty.as_os_str(),
    ]);
    run(&[
        "database_merger".as_ref(),
        "--database_path1".as_ref(),
        db.as_os_str(),
        "--database_path2".as_ref(),
        empty.as_os_str(),
        "--merged_database_path".as_ref(),
        merged.as_os_str(),
    ]);
    let merged = ColmapDatabase::open_existing(&merged).unwrap();
    assert_eq!(merged.matched_pairs().unwrap().len(), pairs.len());
}

#[test]
fn match_pairs_refuses_bad_plans_by_name() {
    let dir = TempDir::new("match-pairs-bad");
    let images = image_dir(&dir);
    let weights = fixture("weights.safetensors");
    let base = |extra: &[&str]| {
        let mut args = vec![
            "match-pairs".to_owned(),
            images.to_str().unwrap().to_owned(),
            "--preset".into(),
            "tiny".into(),
            "--weights".into(),
            weights.to_str().unwrap().to_owned(),
        ];
        args.extend(extra.iter().map(|s| (*s).to_owned()));
        unicorrn(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let out = base(&[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--sequential K or --exhaustive"));
    let pairs = dir.write(
        "pairs.txt",
        b"# hloc pairs\na.jpg b.jpg\n\na.jpg nope.jpg\n",
    );
    let out = base(&["--pairs", pairs.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("line 4: no image \"nope.jpg\""), "{stderr}");
    let out = base(&["--exhaustive", "--verify", "essential"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs --camera"));
    // A listed pair, to standard output: one JSON line.
    let pairs = dir.write("one.txt", b"sub/d.jpg a.jpg\n");
    let (stdout, _) = ok(&[
        "match-pairs",
        images.to_str().unwrap(),
        "--pairs",
        pairs.to_str().unwrap(),
        "--preset",
        "tiny",
        "--weights",
        weights.to_str().unwrap(),
        "--camera",
        "500,500,320,240",
        "--grid-step",
        "64",
    ]);
    let line: Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(
        (line["image_a"].as_str(), line["image_b"].as_str()),
        (Some("sub/d.jpg"), Some("a.jpg"))
    );
    assert!(
        line["geometry"]["config"] == "calibrated" || line["unverified"].is_string(),
        "{line}"
    );
}
