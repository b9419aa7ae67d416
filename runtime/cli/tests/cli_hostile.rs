//! Hostile input to the `unicorrn` binary (issue 13): option values refused at parse time,
//! results that would hold NaN or infinity refused by stage, `convert` never replacing what
//! is not a regular file, exact two-view data solved, and one rule for where pixel queries
//! may lie. Each case checks the exit code and that stderr names the problem.
//!
//! The small input files are `tests/hostile/cli-*` at the repository root.

#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a test binary: a panic is a failed test, and files are what it checks"
)]

use std::path::Path;
use std::process::{Command, Output};

mod support;
use support::{TempDir, asset, fixture, hostile, s};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unicorrn"))
        .args(args)
        .output()
        .expect("spawn the unicorrn binary")
}

fn describe(args: &[&str], out: &Output) -> String {
    format!(
        "`unicorrn {}` exited with {:?}\nstdout:\n{}\nstderr:\n{}",
        args.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Asserts exit `code`, no panic, nothing on stdout, and every needle in stderr.
fn fails(args: &[&str], code: i32, needles: &[&str]) {
    let out = run(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{}", describe(args, &out));
    assert!(!stderr.contains("panicked"), "{}", describe(args, &out));
    assert!(out.stdout.is_empty(), "{}", describe(args, &out));
    for n in needles {
        assert!(
            stderr.contains(n),
            "stderr lacks `{n}`\n{}",
            describe(args, &out)
        );
    }
}

fn ok_json(args: &[&str]) -> serde_json::Value {
    let out = run(args);
    assert!(out.status.success(), "{}", describe(args, &out));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("not JSON ({e})"))
}

/// The tiny model with the fixture weights.
fn tiny() -> Vec<String> {
    vec![
        "--preset".into(),
        "tiny".into(),
        "--weights".into(),
        s(&fixture("weights.safetensors")).into(),
    ]
}

// ---------------------------------------------------------------------------------------
// Class 6: option values are checked at parse time (exit 2), naming the flag and value.

#[test]
fn float_options_must_be_finite_and_in_range() {
    let (a, b) = (asset("image_a.jpg"), asset("image_b.jpg"));
    let (a, b) = (s(&a), s(&b));
    let src = hostile("cli-small-cloud.xyz");
    let src = s(&src);
    let csv = hostile("cli-essential-sideways.csv");
    let csv = s(&csv);
    // (arguments, the flag, the value as clap echoes it)
    let cases: [(Vec<&str>, &str, &str); 14] = [
        (
            vec!["match", a, b, "--mode", "cycle", "--cycle-radius", "nan"],
            "--cycle-radius",
            "nan",
        ),
        (
            vec!["match", a, b, "--cycle-radius", "-1"],
            "--cycle-radius",
            "-1",
        ),
        (
            vec!["match", a, b, "--cycle-radius", "0"],
            "--cycle-radius",
            "0",
        ),
        (
            vec!["match", a, b, "--min-confidence", "nan"],
            "--min-confidence",
            "nan",
        ),
        (
            vec!["match", a, b, "--min-confidence", "1e39"],
            "--min-confidence",
            "1e39",
        ),
        (
            vec!["match", a, b, "--threshold", "nan"],
            "--threshold",
            "nan",
        ),
        (
            vec!["match", a, b, "--threshold", "inf"],
            "--threshold",
            "inf",
        ),
        (
            vec!["locate", a, src, "--grid-size", "0"],
            "--voxel-size",
            "0",
        ),
        (
            vec!["locate", a, src, "--threshold", "-8"],
            "--threshold",
            "-8",
        ),
        (
            vec!["register", src, src, "--cycle-radius", "-0.02"],
            "--cycle-radius",
            "-0.02",
        ),
        (
            vec!["register", src, src, "--voxel-size", "NaN"],
            "--voxel-size",
            "NaN",
        ),
        (
            vec!["register", src, src, "--threshold", "infinity"],
            "--threshold",
            "infinity",
        ),
        (
            vec![
                "solve",
                "essential",
                csv,
                "--intrinsics",
                "500,500,320,240",
                "--threshold",
                "nan",
            ],
            "--threshold",
            "nan",
        ),
        (
            vec!["request", "--timeout", "1e300", "match", a, b],
            "--timeout",
            "1e300",
        ),
    ];
    for (args, flag, value) in cases {
        fails(&args, 2, &[flag, value]);
    }
}

/// Intrinsics are read once, as the command line is parsed (exit 2, before any file is
/// read): the message names the flag, the value and what is wrong with it.
#[test]
fn intrinsics_are_checked_as_the_command_line_is_parsed() {
    let (a, b) = (asset("image_a.jpg"), asset("image_b.jpg"));
    let (a, b) = (s(&a), s(&b));
    let src = hostile("cli-small-cloud.xyz");
    let src = s(&src);
    let cases: [(Vec<&str>, &str, &str); 4] = [
        (vec!["match", a, b], "500,500,320", "found 3"),
        (
            vec!["locate", a, src],
            "500,x,320,240",
            "`fy` is not a number",
        ),
        (vec!["solve", "pnp", src], "-500,500,320,240", "`fx`"),
        (vec!["match", a, b], "500,500,nan,240", "`cx`"),
    ];
    for (mut args, value, reason) in cases {
        args.extend(["--intrinsics", value]);
        fails(&args, 2, &["--intrinsics", value, reason]);
    }
}

#[test]
fn count_options_must_be_at_least_one() {
    let (a, b) = (asset("image_a.jpg"), asset("image_b.jpg"));
    let (a, b) = (s(&a), s(&b));
    let src = hostile("cli-small-cloud.xyz");
    let src = s(&src);
    let cases: [(Vec<&str>, &str, &str); 8] = [
        (vec!["--threads", "0", "match", a, b], "--threads", "0"),
        (vec!["match", a, b, "--grid", "0"], "--grid", "0"),
        (
            vec!["match", a, b, "--query-chunk", "0"],
            "--query-chunk",
            "0",
        ),
        (vec!["match", a, b, "--grid", "-3"], "--grid", "-3"),
        (
            vec!["register", src, src, "--max-queries", "0"],
            "--max-queries",
            "0",
        ),
        (vec!["serve", "--max-clients", "0"], "--max-clients", "0"),
        (vec!["serve", "--max-queries", "0"], "--max-queries", "0"),
        (
            vec!["serve", "--max-request-mib", "0"],
            "--max-request-mib",
            "0",
        ),
    ];
    for (args, flag, value) in cases {
        fails(&args, 2, &[flag, value]);
    }
}

// ---------------------------------------------------------------------------------------
// Class 6: a cloud whose normalisation would overflow is refused by name, with the bound.

#[test]
fn a_cloud_too_far_out_is_refused_naming_the_cloud_and_the_bound() {
    let far = hostile("cli-far-cloud.xyz");
    let near = hostile("cli-small-cloud.xyz");
    let mut args: Vec<String> = vec!["register".into(), s(&near).into(), s(&far).into()];
    args.extend(tiny());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    fails(
        &args,
        1,
        &[
            "cli-far-cloud.xyz",
            "target cloud",
            "point 0",
            "1e20",
            "1e18",
        ],
    );
    let mut args: Vec<String> = vec!["register".into(), s(&far).into(), s(&near).into()];
    args.extend(tiny());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    fails(&args, 1, &["cli-far-cloud.xyz", "source cloud", "1e18"]);
    let image = asset("image_a.jpg");
    let mut args: Vec<String> = vec!["locate".into(), s(&image).into(), s(&far).into()];
    args.extend(tiny());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    fails(&args, 1, &["cli-far-cloud.xyz", "target cloud", "1e18"]);
}

// ---------------------------------------------------------------------------------------
// Class 10: one rule for pixel queries, [0, W] × [0, H] (edges included).

#[test]
fn a_query_past_the_right_edge_is_refused_naming_the_file_and_query() {
    let (a, b) = (asset("image_a.jpg"), asset("image_b.jpg"));
    let tmp = TempDir::new("past");
    let integer = tmp.path("integer.txt");
    std::fs::write(&integer, "0,0\n5,5\n641,100\n").unwrap();
    let cases = [
        (hostile("cli-query-past-width.txt"), "query 1", "640.25"),
        (integer, "query 2", "641"),
    ];
    for (q, index, value) in &cases {
        for mode in ["coarse", "cycle"] {
            let mut args: Vec<String> = vec![
                "match".into(),
                s(&a).into(),
                s(&b).into(),
                "--queries".into(),
                s(q).into(),
                "--mode".into(),
                mode.into(),
            ];
            args.extend(tiny());
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let name = q.file_name().unwrap().to_str().unwrap();
            fails(&args, 1, &[name, index, value, "640"]);
        }
    }
}

#[test]
fn queries_on_the_edges_are_matched() {
    let (a, b) = (asset("image_a.jpg"), asset("image_b.jpg"));
    let tmp = TempDir::new("edges");
    // image_a.jpg is 640 × 472. The corners (0, 0) and (W, H) as integers; the largest f64
    // below W and -0.0 as sub-pixel positions.
    let integer = tmp.path("integer.txt");
    std::fs::write(&integer, "0,0\n640,472\n").unwrap();
    let below_w = f64::from_bits(640f64.to_bits() - 1);
    let subpixel = tmp.path("subpixel.txt");
    std::fs::write(
        &subpixel,
        format!("{below_w:?},471.5\n-0.0,0.5\n640.0,0.25\n"),
    )
    .unwrap();
    for (q, n) in [(integer, 2), (subpixel, 3)] {
        let mut args: Vec<String> = vec![
            "--quiet".into(),
            "match".into(),
            s(&a).into(),
            s(&b).into(),
            "--queries".into(),
            s(&q).into(),
        ];
        args.extend(tiny());
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let doc = ok_json(&args);
        let matches = doc["matches"].as_array().expect("matches");
        assert_eq!(matches.len(), n, "{doc}");
        for m in matches {
            assert!(
                m["match"].as_array().unwrap().iter().all(|v| v.is_f64()),
                "a null in {m}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// Class 8: exact, noise-free two-view data.

#[test]
fn solve_essential_on_exact_data_of_several_motions() {
    let cases = [
        ("cli-essential-sideways.csv", [1.0, 0.0, 0.0]),
        ("cli-essential-forward.csv", [0.0, 0.0, 1.0]),
        ("cli-essential-turn.csv", [1.0, 0.0, 0.0]),
    ];
    for (name, direction) in cases {
        let file = hostile(name);
        let doc = ok_json(&[
            "solve",
            "essential",
            s(&file),
            "--intrinsics",
            "500,500,320,240",
        ]);
        let t: Vec<f64> = doc["translation"]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: no translation in {doc}"))
            .iter()
            .map(|v| v.as_f64().expect("a number"))
            .collect();
        let err: f64 = t
            .iter()
            .zip(direction)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        assert!(
            err < 1e-6,
            "{name}: translation {t:?}, expected {direction:?}"
        );
        assert_eq!(doc["num_inliers"], 40, "{name}: {doc}");
    }
}

/// The correspondence table is read with a byte limit, like every other input file: a
/// directory or an endless device is refused by name.
#[test]
fn solve_refuses_a_directory_and_an_endless_device_by_name() {
    let dir = std::env::temp_dir();
    fails(
        &[
            "solve",
            "essential",
            s(&dir),
            "--intrinsics",
            "500,500,320,240",
        ],
        1,
        &["correspondence table", "is a directory"],
    );
    fails(
        &["solve", "rigid", "/dev/zero"],
        1,
        &["correspondence table /dev/zero", "limit"],
    );
}

// ---------------------------------------------------------------------------------------
// Class 7: `convert IN OUT` replaces OUT only when it is a regular file.

fn convert(input: &Path, output: &Path) -> Output {
    run(&["--quiet", "convert", s(input), s(output)])
}

/// The bytes of the fixture checkpoint converted to a new file.
fn reference_conversion(tmp: &TempDir) -> Vec<u8> {
    let out = tmp.path("reference.safetensors");
    let _ = std::fs::remove_file(&out);
    let run = convert(&fixture("checkpoint.pth"), &out);
    assert!(run.status.success(), "{}", describe(&["convert"], &run));
    std::fs::read(&out).unwrap()
}

#[cfg(unix)]
fn mode(p: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::metadata(p).unwrap().permissions().mode() & 0o7777
}

#[cfg(unix)]
#[test]
fn convert_refuses_a_directory_a_fifo_and_a_device_by_name() {
    use std::os::unix::fs::FileTypeExt as _;
    let pth = fixture("checkpoint.pth");
    let tmp = TempDir::new("convert-kinds");
    let dir = tmp.path("a-directory");
    std::fs::create_dir(&dir).unwrap();
    fails(
        &["convert", s(&pth), s(&dir)],
        1,
        &["a-directory", "is a directory", "refusing"],
    );
    assert!(dir.is_dir());
    let fifo = tmp.path("a-fifo");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success(), "mkfifo");
    fails(&["convert", s(&pth), s(&fifo)], 1, &["a-fifo", "FIFO"]);
    assert!(
        std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo()
    );
    fails(
        &["convert", s(&pth), "/dev/null"],
        1,
        &["/dev/null", "character device"],
    );
    assert!(
        std::fs::metadata("/dev/null")
            .unwrap()
            .file_type()
            .is_char_device()
    );
    // A link to a device is refused too, naming both.
    let link = tmp.path("link-to-null");
    std::os::unix::fs::symlink("/dev/null", &link).unwrap();
    fails(
        &["convert", s(&pth), s(&link)],
        1,
        &["link-to-null", "/dev/null", "character device"],
    );
    // And a link to nothing.
    let dangling = tmp.path("dangling");
    std::os::unix::fs::symlink(tmp.path("nowhere"), &dangling).unwrap();
    fails(
        &["convert", s(&pth), s(&dangling)],
        1,
        &["dangling", "symbolic link"],
    );
    // No temporary file is left behind by any refusal.
    let left: Vec<_> = std::fs::read_dir(&tmp.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial") || n.starts_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[cfg(unix)]
#[test]
fn convert_writes_through_a_symlink_and_keeps_the_link() {
    let pth = fixture("checkpoint.pth");
    let tmp = TempDir::new("convert-link");
    let real = tmp.path("real.safetensors");
    std::fs::write(&real, b"old contents").unwrap();
    let link = tmp.path("link.safetensors");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let out = convert(&pth, &link);
    assert!(out.status.success(), "{}", describe(&["convert"], &out));
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink(),
        "the link was replaced by a file"
    );
    assert!(
        std::fs::read(&real).unwrap() == reference_conversion(&tmp),
        "the link's target holds the converted weights"
    );
}

#[cfg(unix)]
#[test]
fn convert_gives_a_new_file_the_umask_permissions_and_keeps_a_replaced_files() {
    use std::os::unix::fs::PermissionsExt as _;
    let pth = fixture("checkpoint.pth");
    let tmp = TempDir::new("convert-mode");
    for (umask, expected) in [("027", 0o640), ("002", 0o664)] {
        let out_path = tmp.path(&format!("new-{umask}.safetensors"));
        // The shell sets the umask, then runs the binary in its place.
        let out = Command::new("sh")
            .arg("-c")
            .arg(format!("umask {umask} && exec \"$0\" \"$@\""))
            .arg(env!("CARGO_BIN_EXE_unicorrn"))
            .args(["--quiet", "convert", s(&pth), s(&out_path)])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", describe(&["convert"], &out));
        assert_eq!(mode(&out_path), expected, "umask {umask}");
    }
    let existing = tmp.path("existing.safetensors");
    std::fs::write(&existing, b"old").unwrap();
    std::fs::set_permissions(&existing, std::fs::Permissions::from_mode(0o604)).unwrap();
    let out = convert(&pth, &existing);
    assert!(out.status.success(), "{}", describe(&["convert"], &out));
    assert_eq!(mode(&existing), 0o604, "a replaced file keeps its mode");
    assert!(std::fs::read(&existing).unwrap() == reference_conversion(&tmp));
}

#[test]
fn convert_into_a_missing_directory_names_the_output() {
    let pth = fixture("checkpoint.pth");
    let tmp = TempDir::new("convert-nodir");
    let out = tmp.path("no/such/dir/w.safetensors");
    fails(
        &["convert", s(&pth), s(&out)],
        1,
        &["cannot write", "no/such/dir/w.safetensors"],
    );
}
