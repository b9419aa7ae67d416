//! The layering rules of the workspace, checked over `cargo metadata`.
//!
//! Layers, lowest first: `kernels/` (0), `geometry/` (1), `backbones/` (2), `decoder/` (3),
//! `runtime/` (4); `tests/` may use everything. Every dependency of a crate, normal, build
//! or dev, points only to a lower layer, or to a sibling in the same folder where that
//! folder's README allows it: kernels use only the two GEMM crates (`unicorrn-tensor`,
//! `unicorrn-bf16-gemm`), backbones only `unicorrn-nn`, and a runtime crate only those
//! before it in [`RUNTIME_ORDER`]. The front ends (the server and the CLI) reach the network
//! only through `unicorrn-model` and `unicorrn-pipeline`: no kernel, backbone or decoder crate.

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

/// The kernels' base crates: the other kernels may use them, they use no workspace crate.
const KERNEL_BASES: &[&str] = &["unicorrn-tensor", "unicorrn-bf16-gemm"];

/// The backbones' base crate: the encoders build on it, it builds on no sibling.
const BACKBONE_BASE: &str = "unicorrn-nn";

/// The order inside `runtime/`, lowest first: a runtime crate may depend only on those
/// before it. The wire format comes first because the model, the pipelines and the server
/// all share its rules of where queries may lie.
const RUNTIME_ORDER: &[&str] = &[
    "unicorrn-protocol",
    "unicorrn-sfm",
    "unicorrn-model",
    "unicorrn-pipeline",
    "unicorrn-serve",
    "unicorrn-cli",
    "unicorrn-python",
];

/// The front ends: they reach the network only through `unicorrn-model` and
/// `unicorrn-pipeline` (one request path), never through the kernels, backbones or decoder.
const FRONT_ENDS: &[&str] = &["unicorrn-serve", "unicorrn-cli", "unicorrn-python"];

/// A dependency as `cargo metadata` lists it.
struct Dep {
    name: String,
    /// `normal`, `build` or `dev`.
    kind: String,
}

struct Member {
    name: String,
    dir: PathBuf,
    deps: Vec<Dep>,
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
                .map(|d| Dep {
                    name: d["name"].as_str().unwrap_or_default().to_owned(),
                    // `null` is a normal dependency.
                    kind: d["kind"].as_str().unwrap_or("normal").to_owned(),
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

/// Where a crate sits.
#[derive(Clone, Copy, Debug)]
struct Place<'a> {
    name: &'a str,
    folder: &'a str,
    layer: u8,
}

/// Whether `from` may depend on `to` (any kind of dependency); `Err` says why not, naming
/// the edge.
fn check_edge(from: Place<'_>, to: Place<'_>, kind: &str) -> Result<(), String> {
    if FRONT_ENDS.contains(&from.name) && matches!(to.folder, "kernels" | "backbones" | "decoder") {
        return Err(format!(
            "`{}` has a {kind} dependency on `{}` ({}/): the front ends reach the network \
             through unicorrn-model and unicorrn-pipeline only",
            from.name, to.name, to.folder
        ));
    }
    let sibling = from.folder == to.folder;
    let ok = if from.folder == "tests" {
        // The integration tests use everything.
        true
    } else if !sibling {
        to.layer < from.layer
    } else {
        match from.folder {
            "kernels" => KERNEL_BASES.contains(&to.name) && !KERNEL_BASES.contains(&from.name),
            "backbones" => to.name == BACKBONE_BASE && from.name != BACKBONE_BASE,
            "runtime" => {
                let rank = |name| RUNTIME_ORDER.iter().position(|&c| c == name);
                match (rank(from.name), rank(to.name)) {
                    (Some(f), Some(t)) => t < f,
                    _ => {
                        return Err(format!(
                            "`{}` -> `{}`: every runtime crate needs a place in RUNTIME_ORDER",
                            from.name, to.name
                        ));
                    }
                }
            }
            _ => false,
        }
    };
    if ok {
        return Ok(());
    }
    Err(format!(
        "`{}` ({}/, layer {}) has a {kind} dependency on `{}` ({}/, layer {}): dependencies \
         point down the layers, to a sibling only where the folder's README allows it",
        from.name, from.folder, from.layer, to.name, to.folder, to.layer
    ))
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
    for folder in ["kernels", "geometry", "backbones", "decoder", "runtime"] {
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
    let places: BTreeMap<&str, (u8, String)> = members
        .iter()
        .map(|m| (m.name.as_str(), layer_of(&root, &m.dir)))
        .collect();
    let place = |name| {
        places.get(name).map(|(layer, folder)| Place {
            name,
            folder,
            layer: *layer,
        })
    };
    let mut wrong = Vec::new();
    for m in &members {
        assert!(
            m.name.starts_with("unicorrn-"),
            "crate `{}` lacks the unicorrn- prefix",
            m.name
        );
        let from = place(m.name.as_str()).expect("every member has a place");
        for dep in &m.deps {
            // Outside crates are not layered.
            let Some(to) = place(dep.name.as_str()) else {
                continue;
            };
            if let Err(e) = check_edge(from, to, &dep.kind) {
                wrong.push(e);
            }
        }
    }
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
}

#[test]
fn the_edge_rule_rejects_what_it_should() {
    let at = |name, folder, layer| Place {
        name,
        folder,
        layer,
    };
    let tensor = at("unicorrn-tensor", "kernels", 0);
    let rope = at("unicorrn-rope", "kernels", 0);
    let attention = at("unicorrn-attention", "kernels", 0);
    let geometry = at("unicorrn-geometry", "geometry", 1);
    let nn = at("unicorrn-nn", "backbones", 2);
    let vit = at("unicorrn-vit", "backbones", 2);
    let ptv3 = at("unicorrn-ptv3", "backbones", 2);
    let decoder = at("unicorrn-decoder", "decoder", 3);
    let protocol = at("unicorrn-protocol", "runtime", 4);
    let model = at("unicorrn-model", "runtime", 4);
    let pipeline = at("unicorrn-pipeline", "runtime", 4);
    let serve = at("unicorrn-serve", "runtime", 4);
    let cli = at("unicorrn-cli", "runtime", 4);
    let tests = at("unicorrn-tests", "tests", 5);
    for (from, to) in [
        (attention, tensor),
        (geometry, tensor),
        (ptv3, nn),
        (decoder, ptv3),
        (model, protocol),
        (pipeline, model),
        (cli, pipeline),
        (cli, serve),
        (serve, model),
        (cli, geometry),
        (tests, cli),
    ] {
        for kind in ["normal", "dev"] {
            assert_eq!(check_edge(from, to, kind), Ok(()), "{from:?} -> {to:?}");
        }
    }
    for (from, to) in [
        (decoder, model),
        (ptv3, decoder),
        (tensor, geometry),
        (attention, rope),
        (tensor, attention),
        (vit, ptv3),
        (nn, vit),
        (protocol, model),
        (model, pipeline),
        (pipeline, cli),
        (cli, tests),
        (cli, tensor),
        (cli, ptv3),
        (serve, decoder),
        (serve, nn),
    ] {
        for kind in ["normal", "dev"] {
            assert!(check_edge(from, to, kind).is_err(), "{from:?} -> {to:?}");
        }
    }
    // The message names the edge and its kind.
    let e = check_edge(decoder, model, "dev").expect_err("up the layers");
    assert!(
        e.contains("`unicorrn-decoder`")
            && e.contains("dev dependency")
            && e.contains("`unicorrn-model`"),
        "{e}"
    );
    // A runtime crate the order does not know fails instead of passing unchecked.
    let new = at("unicorrn-new", "runtime", 4);
    assert!(check_edge(new, protocol, "normal").is_err());
}

#[test]
fn shared_memory_stays_in_the_runtime() {
    let root = repo_root();
    for m in members() {
        let (_, folder) = layer_of(&root, &m.dir);
        for dep in &m.deps {
            if dep.name == "iceoryx2" {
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
