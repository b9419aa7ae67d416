//! Every fixture set's configs through the typed config (`read_config`, as `--config` reads
//! them): each parses, passes its checks and the check against its set's weights, and reads
//! as the model the set was made with.

#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a failed test")]

use std::path::PathBuf;

use unicorrn_model::{ModelConfig, Preset, SafetensorsFile, read_config};

/// The folder of fixture sets: the parent of `UNICORRN_FIXTURE_DIR`, else
/// `../shared/fixtures` beside the repository.
fn fixture_sets() -> PathBuf {
    std::env::var_os(unicorrn_tests::parity::FIXTURE_ENV)
        .and_then(|dir| PathBuf::from(dir).parent().map(PathBuf::from))
        .unwrap_or_else(|| unicorrn_tests::repo_root().join("../shared/fixtures"))
}

/// The sections the model is built from, side by side with the preset's (with the set's
/// `MODAL_NORM`).
fn assert_reads_as(
    config: &ModelConfig,
    want: &ModelConfig,
    (shuffle, modal_norm): (bool, bool),
    name: &str,
) {
    let mut pt = want.ptv3().unwrap();
    pt.shuffle_orders = shuffle;
    assert_eq!(config.ptv3().unwrap(), pt, "{name}");
    assert_eq!(config.image_size(), want.image_size(), "{name}");
    assert_eq!(config.vit(), want.vit(), "{name}");
    let mut fusion = want.fusion().unwrap();
    fusion.modal_norm = modal_norm;
    assert_eq!(config.fusion().unwrap(), fusion, "{name}");
    assert_eq!(config.upsamplers(), want.upsamplers(), "{name}");
    assert_eq!(config.decoder(), want.decoder(), "{name}");
}

#[test]
fn every_fixture_config_loads_as_the_model_of_its_set() {
    let root = fixture_sets();
    let tiny = Preset::Tiny.config().unwrap();
    let mut seen = Vec::new();
    let mut sets: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("fixture sets in {}: {e}", root.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|p| p.join("config.json").is_file() && p.join("weights.safetensors").is_file())
        .collect();
    sets.sort();
    for set in &sets {
        let set_name = set.file_name().unwrap().to_string_lossy().into_owned();
        let weights = SafetensorsFile::open(set.join("weights.safetensors")).unwrap();
        let mut files: Vec<PathBuf> = std::fs::read_dir(set)
            .unwrap()
            .map(|entry| entry.unwrap().path())
            .filter(|p| {
                let n = p.file_name().unwrap().to_string_lossy();
                n.starts_with("config") && n.ends_with(".json")
            })
            .collect();
        files.sort();
        for file in files {
            let name = format!("{set_name}/{}", file.file_name().unwrap().to_string_lossy());
            let config = read_config(&file).unwrap_or_else(|e| panic!("{name}: {e}"));
            config.check().unwrap_or_else(|e| panic!("{name}: {e}"));
            config
                .check_weights(&weights)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let shuffle = !name.contains("noshuffle");
            // The shipped sets are also compared with the model they were made with; any
            // other set made the same way must load and fit its weights (checked above).
            match set_name.as_str() {
                // The tiny preset is the tiny set's config, every field of it.
                "tiny" if shuffle => assert_eq!(config, tiny, "{name}"),
                "tiny" => assert_reads_as(&config, &tiny, (shuffle, true), &name),
                "tiny-stage1" => assert_reads_as(&config, &tiny, (shuffle, false), &name),
                _ => {}
            }
            // Stage 1 was trained without the fusion's modal norms (its weights lack those
            // tensors, and the model is built without them).
            match set_name.as_str() {
                "tiny" => assert_eq!(config.feat_encoder.modal_norm, Some(true), "{name}"),
                "tiny-stage1" => assert_eq!(config.feat_encoder.modal_norm, Some(false), "{name}"),
                _ => {}
            }
            seen.push(name);
        }
    }
    // By default the shipped sets must all be there; with `UNICORRN_FIXTURE_DIR`, its set.
    let wanted: Vec<String> = match std::env::var_os(unicorrn_tests::parity::FIXTURE_ENV) {
        Some(dir) => {
            let set = PathBuf::from(dir);
            let set = set.file_name().unwrap_or_default().to_string_lossy();
            vec![format!("{set}/config.json")]
        }
        None => [
            "tiny/config.json",
            "tiny/config_noshuffle.json",
            "tiny-stage1/config.json",
        ]
        .map(String::from)
        .to_vec(),
    };
    for want in &wanted {
        assert!(
            seen.iter().any(|s| s == want),
            "{want} not found in {}: {seen:?}",
            root.display()
        );
    }
}

#[test]
fn both_presets_load_and_pass_their_checks() {
    for preset in [Preset::LargeStage2, Preset::Tiny] {
        let config = preset.config().unwrap();
        config.check().unwrap_or_else(|e| panic!("{preset:?}: {e}"));
    }
    let large = Preset::LargeStage2.config().unwrap();
    assert_eq!(large.image_size().unwrap(), (512, 384));
    assert_eq!(large.vit().unwrap(), unicorrn_vit::VitConfig::LARGE);
    assert_eq!(large.ptv3().unwrap(), unicorrn_ptv3::PtConfig::large());
}

#[test]
fn a_typo_in_a_yaml_config_is_refused_naming_the_file_and_the_field() {
    let dir = std::env::temp_dir().join(format!("unicorrn-configs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("typo.yml");
    let tiny: serde_json::Value =
        serde_json::from_str(include_str!("../../runtime/model/presets/tiny.json")).unwrap();
    // The tiny config as YAML, one field misspelt (`NUM_HEAD` for `NUM_HEADS`).
    let mut yaml = String::new();
    write_yaml(&tiny, 0, &mut yaml);
    let yaml = yaml.replacen("  NUM_HEADS: 1\n", "  NUM_HEAD: 1\n", 1);
    assert!(yaml.contains("NUM_HEAD: 1"), "{yaml}");
    std::fs::write(&path, &yaml).unwrap();
    let e = read_config(&path).map(|_| ()).unwrap_err().to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        e.contains("typo.yml") && e.contains("`DECODER.NUM_HEAD`"),
        "{e}"
    );
}

/// A JSON object as block-mapping YAML with flow lists (the official configs' style).
fn write_yaml(v: &serde_json::Value, indent: usize, out: &mut String) {
    let pad = " ".repeat(indent);
    for (k, v) in v.as_object().unwrap() {
        match v {
            serde_json::Value::Object(_) => {
                out.push_str(&format!("{pad}{k}:\n"));
                write_yaml(v, indent + 2, out);
            }
            other => out.push_str(&format!("{pad}{k}: {other}\n")),
        }
    }
}
