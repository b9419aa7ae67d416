//! End-to-end parity of the assembled model with the official fixtures: built from the
//! fixture's config and weights (a clean load of every key), fed only the `input.*` tensors
//! (and the recorded `randperm`s, reference mode), it must reproduce every tensor the seven
//! fixture files record — backbones, fusion, upsamplers, decoder, outputs — with serialized
//! orders compared up to ties and integer tensors exactly.

use std::collections::BTreeSet;

use unicorrn_decoder::matching::PositionStream;
use unicorrn_model::{
    ForwardOptions, Input, ModelConfig, ModelError, SideTrace, Trace, UniCorrn, Workspace,
};
use unicorrn_nn::NoProbe;
use unicorrn_ptv3::{PointBatch, Positions};
use unicorrn_tensor::{Mat, Par};
use unicorrn_tests::parity::{
    FIXTURE_FILES, Fixture, FixtureDir, ParityTable, Recorder, assert_all_pass,
};
use unicorrn_vit::PatchEmbed;

use crate::parity_ptv3::compare_levels;

fn run(
    model: &UniCorrn,
    fx: &Fixture,
    options: &ForwardOptions,
) -> (Recorder, Trace, Mat, Vec<f32>) {
    let (src, tgt) = (fx.side("src"), fx.side("tgt"));
    let queries = fx.mat("input.query_pos");
    let mut rec = Recorder::default();
    let (out, trace) = model
        .forward_in(
            &mut Workspace::new(),
            src.input(),
            tgt.input(),
            queries.as_ref(),
            options,
            &mut rec,
        )
        .unwrap_or_else(|e| panic!("{}: {e}", fx.name()));
    (rec, trace, out.corr, out.info)
}

/// Compares one fixture file; returns the recorded keys nothing compared.
fn check(
    model: &UniCorrn,
    stages: usize,
    encoder_blocks: &[(usize, String)],
    _dir: &FixtureDir,
    fx: &Fixture,
    table: &mut ParityTable,
) -> Vec<String> {
    let name = fx.name().to_owned();
    let (mut rec, trace, corr, info) = run(model, fx, &fx.reference_options(stages));
    // The outputs returned equal the ones recorded.
    assert_eq!(
        rec.0.get("out.corr_predictions"),
        Some(&corr.clone().into_vec())
    );
    assert_eq!(rec.0.get("out.info_predictions"), Some(&info));
    if let Some(denorm) = fx.inner().corr_denorm(&corr) {
        rec.0.insert("derived.corr_denorm".into(), denorm);
    }

    // Two threads, small chunks and the position stream from pooled coordinates (the
    // default), with no probe (so the two sides of a pair run side by side, as in
    // production): the same outputs up to rounding.
    let fast = ForwardOptions {
        par: Par::threads(2),
        query_chunk: 7,
        position_stream: PositionStream::FromCoordinates,
        ..fx.reference_options(stages)
    };
    let (src, tgt) = (fx.side("src"), fx.side("tgt"));
    let queries = fx.mat("input.query_pos");
    let plain = model
        .forward(
            src.input(),
            tgt.input(),
            queries.as_ref(),
            &fast,
            &mut NoProbe,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    // One thread computes every number in the same order: the same bits.
    let one = model
        .forward(
            src.input(),
            tgt.input(),
            queries.as_ref(),
            &ForwardOptions {
                par: Par::Seq,
                ..fast.clone()
            },
            &mut NoProbe,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(one.corr.data(), plain.corr.data(), "{name}: 1 vs 2 threads");
    assert_eq!(one.info, plain.info, "{name}: 1 vs 2 threads");
    let outputs = [
        ("out.corr_predictions", plain.corr.into_vec()),
        ("out.info_predictions", plain.info),
    ];
    for (key, got) in outputs {
        let label = format!("{name}/{key} (2 threads, chunk 7, pooled positions)");
        table.compare(label, &got, &fx.f32(key));
    }

    let mut covered = BTreeSet::new();
    let mut structural_prefixes = Vec::new();
    for (side, t) in [("src", &trace.src), ("tgt", &trace.tgt)] {
        match t {
            SideTrace::Image { tokens, upsampled } => {
                let pos: Vec<i64> = PatchEmbed::positions(tokens.0, tokens.1)
                    .iter()
                    .flat_map(|p| [i64::from(p[0]), i64::from(p[1])])
                    .collect();
                exact(
                    table,
                    &mut covered,
                    fx,
                    format!("img_{side}.patch_embed.pos"),
                    &pos,
                );
                exact(
                    table,
                    &mut covered,
                    fx,
                    format!("fenc.img_up.{side}.HW"),
                    &[upsampled.0 as i64, upsampled.1 as i64],
                );
            }
            SideTrace::Cloud(cloud) => {
                let prefix = format!("pcd_{side}");
                if fx.has(&format!("{prefix}.stage0.serialized_code")) {
                    compare_levels(table, fx, &prefix, cloud, encoder_blocks);
                    structural_prefixes.push(prefix.clone());
                }
                // The position cache after fusion and upsampling, any level, either type.
                for (s, _) in cloud.levels.iter().enumerate() {
                    for r in 0..4 {
                        let key = format!("{prefix}.stage{s}.cache.pos_{r}");
                        if !fx.has(&key) {
                            continue;
                        }
                        match cloud.positions.get(s, r) {
                            Some(Positions::Grid(g)) => {
                                let ours: Vec<i64> =
                                    g.iter().flatten().map(|&v| i64::from(v)).collect();
                                exact(table, &mut covered, fx, key, &ours);
                            }
                            Some(Positions::Coord(c)) => {
                                let ours: Vec<f32> = c.iter().flatten().copied().collect();
                                table.compare(format!("{name}/{key}"), &ours, &fx.f32(&key));
                                covered.insert(key);
                            }
                            None => {
                                let ours: [i64; 0] = [];
                                exact(table, &mut covered, fx, key, &ours);
                            }
                        }
                    }
                }
                let last = cloud.levels.len() - 1;
                let parent = &cloud.levels[last - 1];
                let coord: Vec<f32> = parent.coord.iter().flatten().copied().collect();
                rec.0.insert(format!("{prefix}.up.out.coord"), coord);
                let off: Vec<i64> = parent.offsets.iter().map(|&o| o as i64).collect();
                exact(
                    table,
                    &mut covered,
                    fx,
                    format!("{prefix}.up.out.offset"),
                    &off,
                );
                let k = parent.patches.as_ref().map_or(0, |p| p.size()) as i64;
                for i in 0..model_upsampler_depth(fx, &prefix) {
                    exact(
                        table,
                        &mut covered,
                        fx,
                        format!("{prefix}.up.dec.dec0.block{i}.attn.K"),
                        &[k],
                    );
                }
            }
        }
    }

    let mut uncovered = Vec::new();
    for key in fx.keys() {
        if key.starts_with("input.") || key.ends_with(".randperm") || covered.contains(&key) {
            continue;
        }
        if let Some(ours) = rec.0.get(&key) {
            if key == "dec.src_desc_knn_idx" {
                let ours: Vec<i64> = ours.iter().map(|&i| i as i64).collect();
                table.compare_exact(format!("{name}/{key}"), &ours, &fx.i64(&key));
            } else {
                table.compare(format!("{name}/{key}"), ours, &fx.f32(&key));
            }
            continue;
        }
        let by_levels = structural_prefixes.iter().any(|p| {
            key.strip_prefix(p.as_str())
                .is_some_and(|rest| rest.starts_with(".stage") || rest.starts_with(".enc."))
        });
        if !by_levels {
            uncovered.push(key);
        }
    }
    uncovered
}

/// Compares an integer tensor exactly when the fixture records it.
fn exact(
    table: &mut ParityTable,
    covered: &mut BTreeSet<String>,
    fx: &Fixture,
    key: String,
    ours: &[i64],
) {
    if fx.has(&key) {
        table.compare_exact(format!("{}/{key}", fx.name()), ours, &fx.i64(&key));
        covered.insert(key);
    }
}

/// Upsampler blocks recorded for `prefix` (their patch size is the parent level's).
fn model_upsampler_depth(fx: &Fixture, prefix: &str) -> usize {
    (0..)
        .take_while(|i| fx.has(&format!("{prefix}.up.dec.dec0.block{i}.attn.K")))
        .count()
}

#[test]
fn model_matches_the_official_fixtures_end_to_end() {
    end_to_end(&FixtureDir::from_env());
}

/// The stage-1 set (`MODAL_NORM: False`: no modality norms in the fusion encoder), beside
/// the default one: the whole model against its fixtures too.
#[test]
fn the_stage1_model_matches_its_official_fixtures_end_to_end() {
    end_to_end(&FixtureDir::sibling("tiny-stage1"));
}

fn end_to_end(dir: &FixtureDir) {
    let mut table = ParityTable::new();
    let mut files = 0;
    let mut uncovered = Vec::new();
    for (config_file, suffix) in [("config.json", ""), ("config_noshuffle.json", "_noshuffle")] {
        let cfg = dir.model_config(config_file);
        let weights = dir.weights();
        let (model, report) = UniCorrn::load(&cfg, &weights).expect("a clean load of every key");
        assert!(
            report.problems.is_empty() && report.loaded() > 100,
            "{report}"
        );
        let pt = cfg.ptv3().expect("the set's PTv3 config");
        let encoder_blocks: Vec<(usize, String)> = (0..pt.stages())
            .flat_map(|s| (0..pt.depths[s]).map(move |i| (s, format!("enc.enc{s}.block{i}"))))
            .collect();
        for file in FIXTURE_FILES
            .iter()
            .filter(|f| f.ends_with("_noshuffle") == suffix.ends_with("_noshuffle"))
        {
            let fx = dir
                .direction(file)
                .unwrap_or_else(|| panic!("fixture `{file}` missing"));
            assert_eq!(
                fx.meta("config"),
                Some(config_file),
                "{file}: made with another config"
            );
            uncovered.extend(
                check(&model, pt.stages(), &encoder_blocks, dir, &fx, &mut table)
                    .into_iter()
                    .map(|k| format!("{file}/{k}")),
            );
            files += 1;
        }
    }
    assert_eq!(files, 7, "expected all seven fixture files");
    assert!(
        uncovered.is_empty(),
        "recorded but never compared: {uncovered:?}"
    );
    assert_all_pass(&table);
}

#[test]
fn correspondences_do_not_depend_on_the_query_chunk() {
    let dir = FixtureDir::from_env();
    let cfg = dir.model_config("config.json");
    let weights = dir.weights();
    let (model, _) = UniCorrn::load(&cfg, &weights).unwrap();
    let stages = cfg.ptv3().unwrap().stages();
    for file in ["img2img", "img2pcd", "pcd2img", "pcd2pcd"] {
        let fx = dir.direction(file).expect("fixture");
        let (src, tgt) = (fx.side("src"), fx.side("tgt"));
        let queries = fx.mat("input.query_pos");
        let q = queries.rows();
        let decode = |chunk: usize| {
            let options = ForwardOptions {
                query_chunk: chunk,
                ..fx.reference_options(stages)
            };
            model
                .forward(
                    src.input(),
                    tgt.input(),
                    queries.as_ref(),
                    &options,
                    &mut NoProbe,
                )
                .unwrap()
        };
        let reference = decode(1024);
        for chunk in [1, 7, q - 1, q] {
            let other = decode(chunk);
            // Equal but for the matmul kernels' row blocking (a chunk of one row takes
            // another summation order): a few ulps of the largest value.
            for (what, ours, theirs) in [
                ("corr", other.corr.data(), reference.corr.data()),
                ("info", &other.info[..], &reference.info[..]),
            ] {
                let diff = max_diff(ours, theirs);
                let scale = theirs.iter().fold(1.0f32, |m, v| m.max(v.abs()));
                println!(
                    "{file}: {what}, chunk {chunk} vs 1024: max |diff| {diff:e} (scale {scale})"
                );
                assert!(
                    diff <= 2e-6 * scale,
                    "{file}: chunk {chunk} changed {what} by {diff} (scale {scale})"
                );
            }
        }
    }
}

/// Largest absolute difference, infinite when the lengths differ.
fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return f32::INFINITY;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn dims_that_disagree_with_the_weights_are_a_named_load_error() {
    let dir = FixtureDir::from_env();
    let mut json = dir.config();
    let ratio = json["BACKBONE"]["IMAGE"]["MLP_RATIO"].as_f64().unwrap();
    json["BACKBONE"]["IMAGE"]["MLP_RATIO"] = (2.0 * ratio).into();
    let cfg = ModelConfig::from_json(&json.to_string()).unwrap();
    let weights = dir.weights();
    match UniCorrn::load(&cfg, &weights) {
        Err(e @ ModelError::Load(_)) => {
            let text = e.to_string();
            assert!(
                text.contains("img_encoder.enc_blocks.0.mlp.fc1.weight"),
                "the error should name the mis-shaped tensor: {text}"
            );
        }
        other => panic!("expected a load error, got {:?}", other.map(|_| ())),
    }
    // A missing field is a config error naming it, as soon as the config is read.
    let mut json = dir.config();
    json["DECODER"].as_object_mut().unwrap().remove("K");
    let err = ModelConfig::from_json(&json.to_string()).unwrap_err();
    assert!(
        err.field == "DECODER.K" && err.problem == "missing",
        "{err}"
    );
    // A field out of bounds parses, and the load refuses it as a config error.
    let mut json = dir.config();
    json["DECODER"]["K"] = 100_000.into();
    let cfg = ModelConfig::from_json(&json.to_string()).unwrap();
    let err = UniCorrn::load(&cfg, &weights).map(|_| ()).unwrap_err();
    assert!(
        matches!(err, ModelError::Config(_)) && err.to_string().contains("DECODER.K"),
        "{err}"
    );
}

#[test]
fn bad_inputs_are_named_input_errors() {
    let dir = FixtureDir::from_env();
    let cfg = dir.model_config("config.json");
    let weights = dir.weights();
    let (model, _) = UniCorrn::load(&cfg, &weights).unwrap();
    let fx = dir.direction("pcd2pcd").expect("fixture");
    let one = fx.cloud("src");
    let n = one.len();
    let two =
        PointBatch::from_points(one.coord().to_vec(), one.grid().to_vec(), vec![n / 2, n]).unwrap();
    let tgt = fx.cloud("tgt");
    let queries = fx.mat("input.query_pos");
    let err = model
        .forward(
            Input::Cloud(&two),
            Input::Cloud(&tgt),
            queries.as_ref(),
            &ForwardOptions::default(),
            &mut NoProbe,
        )
        .unwrap_err();
    assert!(
        matches!(err, ModelError::Input { input: "src", .. }),
        "{err}"
    );
    // Pixel queries for a cloud source.
    let pixels = Mat::zeros(3, 2);
    let err = model
        .forward(
            Input::Cloud(&one),
            Input::Cloud(&tgt),
            pixels.as_ref(),
            &ForwardOptions::default(),
            &mut NoProbe,
        )
        .unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::Input {
                input: "queries",
                ..
            }
        ) && err.to_string().contains("3 columns"),
        "{err}"
    );
}
