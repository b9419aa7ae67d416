//! The layering rules of the workspace, checked over `cargo metadata`.
//!
//! Layers, lowest first: `kernels/` (0), `geometry/` (1), `backbones/` (2), `decoder/` (3),
//! `runtime/` (4); `tests/` may use everything. A crate's normal and build dependencies may
//! point only to lower layers, or to a sibling in the same folder where that folder's README
//! allows it (backbones and runtime build on their own base crates; kernels use only the
//! two GEMM crates, `unicorrn-tensor` and `unicorrn-bf16-gemm`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use unicorrn_tests::repo_root;

/// The top level is fixed by design (dotfiles and Cargo.lock aside).
const TOP_LEVEL: &[&str] = &[
    "Cargo.toml",
    "kernels",
    "geometry",
    "backbones",
    "decoder",
    "runtime",
    "fuzz",
    "tests",
    "README.md",
];

struct Member {
    name: String,
    dir: PathBuf,
    deps: Vec<(String, Option<String>)>,
}

fn members() -> Vec<Member> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let root = repo_root();
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(&root)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    meta["packages"]
        .as_array()
        .expect("packages array")
        .iter()
        .map(|p| {
            let manifest = PathBuf::from(p["manifest_path"].as_str().expect("manifest path"));
            let deps = p["dependencies"]
                .as_array()
                .expect("dependencies array")
                .iter()
                .map(|d| {
                    (
                        d["name"].as_str().unwrap_or_default().to_owned(),
                        d["kind"].as_str().map(str::to_owned),
                    )
                })
                .collect();
            Member {
                name: p["name"].as_str().expect("package name").to_owned(),
                dir: manifest
                    .parent()
                    .expect("manifest has a directory")
                    .to_path_buf(),
                deps,
            }
        })
        .collect()
}

/// `(layer, folder)` of a crate directory relative to the root.
fn layer_of(root: &Path, dir: &Path) -> (u8, String) {
    let rel = dir.strip_prefix(root).expect("member inside the workspace");
    let folder = rel
        .components()
        .next()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .unwrap_or_default();
    let layer = match folder.as_str() {
        "kernels" => 0,
        "geometry" => 1,
        "backbones" => 2,
        "decoder" => 3,
        "runtime" => 4,
        "tests" => 5,
        other => panic!("crate in unexpected folder `{other}`: {}", dir.display()),
    };
    (layer, folder)
}

#[test]
fn top_level_is_exactly_the_designed_set() {
    let root = repo_root();
    for entry in std::fs::read_dir(&root).expect("read repo root") {
        let name = entry
            .expect("dir entry")
            .file_name()
            .to_string_lossy()
            .into_owned();
        if name.starts_with('.') || name == "Cargo.lock" || name == "target" {
            continue;
        }
        assert!(
            TOP_LEVEL.contains(&name.as_str()),
            "unexpected top-level entry `{name}`"
        );
    }
    for folder in ["kernels", "backbones", "runtime"] {
        assert!(
            root.join(folder).join("README.md").is_file(),
            "{folder}/ needs a README stating its contract"
        );
    }
}

#[test]
fn dependencies_point_down_the_layers() {
    let root = repo_root();
    let members = members();
    let by_name: BTreeMap<&str, &Member> = members.iter().map(|m| (m.name.as_str(), m)).collect();
    for m in &members {
        assert!(
            m.name.starts_with("unicorrn-"),
            "crate `{}` lacks the unicorrn- prefix",
            m.name
        );
        let (layer, folder) = layer_of(&root, &m.dir);
        for (dep, kind) in &m.deps {
            if kind.as_deref() == Some("dev") {
                continue;
            }
            let Some(target) = by_name.get(dep.as_str()) else {
                continue;
            };
            let (dep_layer, dep_folder) = layer_of(&root, &target.dir);
            let ok = if folder == "kernels" {
                // The two GEMM crates are the kernels' base and depend on no workspace crate.
                let bases = ["unicorrn-tensor", "unicorrn-bf16-gemm"];
                bases.contains(&dep.as_str()) && !bases.contains(&m.name.as_str())
            } else {
                dep_layer < layer || (dep_layer == layer && dep_folder == folder && layer != 5)
            };
            assert!(
                ok,
                "`{}` ({folder}) must not depend on `{dep}` ({dep_folder})",
                m.name
            );
        }
    }
}

#[test]
fn shared_memory_stays_in_the_runtime() {
    let root = repo_root();
    for m in members() {
        let (_, folder) = layer_of(&root, &m.dir);
        for (dep, _) in &m.deps {
            if dep == "iceoryx2" {
                assert_eq!(
                    folder, "runtime",
                    "`{}` uses iceoryx2 outside runtime/",
                    m.name
                );
            }
        }
    }
}

#[test]
fn crates_follow_the_house_rules() {
    let root = repo_root();
    for m in members() {
        let manifest = std::fs::read_to_string(m.dir.join("Cargo.toml")).expect("read manifest");
        assert!(
            manifest.contains("[lints]\nworkspace = true"),
            "`{}` must inherit the workspace lints",
            m.name
        );
        let lib = m.dir.join("src/lib.rs");
        let Ok(src) = std::fs::read_to_string(&lib) else {
            continue;
        };
        let (_, folder) = layer_of(&root, &m.dir);
        if folder == "kernels" {
            assert!(
                src.contains("#![no_std]"),
                "kernel `{}` must be #![no_std]",
                m.name
            );
        }
        assert!(
            src.contains("#![forbid(unsafe_code)]") || src.contains("#![deny(unsafe_code)]"),
            "`{}` must forbid unsafe code (or deny it and allow it where documented)",
            m.name
        );
        for file in rust_files(&m.dir.join("src")) {
            let text = std::fs::read_to_string(&file).expect("read source");
            let unsafe_blocks =
                text.matches("unsafe {").count() + text.matches("unsafe impl").count();
            let safety_notes = text.matches("// SAFETY:").count();
            assert!(
                safety_notes >= unsafe_blocks,
                "{}: {unsafe_blocks} unsafe block(s) but {safety_notes} `// SAFETY:` comment(s)",
                file.display()
            );
        }
    }
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(rust_files(&p));
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
    out
}
