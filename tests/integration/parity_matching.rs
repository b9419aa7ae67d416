//! Parity of the dual-stream matching decoder with the official fixtures: fed the recorded
//! decoder inputs (upsampled features, memory positions, queries) of every direction, it must
//! reproduce every recorded `dec.*`, `out.*` and `derived.*` tensor.

use std::collections::BTreeMap;

use unicorrn_decoder::matching::{
    DecoderInputs, Distance, Memory, PositionStream, QueryDecoder, RunOptions, Source,
};
use unicorrn_nn::Loader;
use unicorrn_tensor::Par;
use unicorrn_tests::parity::{
    FIXTURE_FILES, Fixture, FixtureDir, ParityTable, Recorder, assert_all_pass,
};

fn load_decoder(dir: &FixtureDir) -> QueryDecoder {
    let config = dir.model_config("config.json");
    let cfg = config.decoder().expect("fixture config has a decoder");
    let weights = dir.weights();
    let loader = Loader::new(&weights);
    let decoder = QueryDecoder::load(&loader.root().at("decoder"), &cfg).expect("decoder builds");
    loader
        .finish(&["decoder"])
        .expect("decoder weights load cleanly (none missing, none unused)");
    decoder
}

fn grid(fx: &Fixture, key: &str) -> (usize, usize) {
    let hw = fx.i64(key).data;
    (hw[0] as usize, hw[1] as usize)
}

/// The keys a side needs, by modality (`src` or `tgt`).
fn needed(image: bool, side: &str) -> Vec<String> {
    if image {
        let mut keys = vec![
            format!("fenc.img_up.{side}.feat_f"),
            format!("fenc.img_up.{side}.HW"),
        ];
        if side == "tgt" {
            keys.push("fenc.upscale_patch_coord_map".into());
        }
        keys
    } else {
        ["feat", "coord", "offset"]
            .iter()
            .map(|t| format!("pcd_{side}.up.out.{t}"))
            .collect()
    }
}

fn run(
    decoder: &QueryDecoder,
    fx: &Fixture,
    options: &RunOptions,
    par: Par,
) -> BTreeMap<String, Vec<f32>> {
    let name = fx.name();
    let (src_img, tgt_img) = (name.starts_with("img"), name.contains("2img"));
    let src_feat_key = if src_img {
        "fenc.img_up.src.feat_f".to_owned()
    } else {
        "pcd_src.up.out.feat".to_owned()
    };
    let src_feat = fx.mat(&src_feat_key);
    let src_coord = (!src_img).then(|| fx.mat("pcd_src.up.out.coord"));
    let source = match &src_coord {
        None => {
            let (height, width) = grid(fx, "fenc.img_up.src.HW");
            Source::Image {
                feat: src_feat.as_ref(),
                height,
                width,
            }
        }
        Some(coord) => {
            assert_eq!(fx.i64("pcd_src.up.out.offset").data.len(), 1, "one cloud");
            Source::Points {
                feat: src_feat.as_ref(),
                coord: coord.as_ref(),
            }
        }
    };
    let (mem_feat, mem_coord) = if tgt_img {
        (
            fx.mat("fenc.img_up.tgt.feat_f"),
            fx.mat("fenc.upscale_patch_coord_map"),
        )
    } else {
        assert_eq!(fx.i64("pcd_tgt.up.out.offset").data.len(), 1, "one cloud");
        (
            fx.mat("pcd_tgt.up.out.feat"),
            fx.mat("pcd_tgt.up.out.coord"),
        )
    };
    let memory = if tgt_img {
        let (height, width) = grid(fx, "fenc.img_up.tgt.HW");
        Memory::Image {
            feat: mem_feat.as_ref(),
            coord: mem_coord.as_ref(),
            height,
            width,
        }
    } else {
        Memory::Points {
            feat: mem_feat.as_ref(),
            coord: mem_coord.as_ref(),
        }
    };
    let queries = fx.mat("input.query_pos");
    let inputs = DecoderInputs {
        source,
        memory,
        queries: queries.as_ref(),
    };
    let mut rec = Recorder::default();
    let matches = decoder
        .forward(inputs, options, &mut rec, par)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    if !tgt_img {
        let denorm = fx
            .inner()
            .corr_denorm(&matches.corr)
            .unwrap_or_else(|| panic!("{name}: a cloud target records its normalisation"));
        rec.0.insert("derived.corr_denorm".into(), denorm);
    }
    assert_eq!(matches.info.len(), queries.rows());
    rec.0
}

/// Recorded neighbour indices that differ from ours.
fn knn_mismatches(fx: &Fixture, ours: &BTreeMap<String, Vec<f32>>) -> Option<usize> {
    let key = "dec.src_desc_knn_idx";
    let reference = fx.has(key).then(|| fx.i64(key))?;
    let ours = ours.get(key)?;
    Some(
        ours.iter()
            .zip(&reference.data)
            .filter(|(a, b)| **a as i64 != **b)
            .count()
            + ours.len().abs_diff(reference.data.len()),
    )
}

/// Every tensor name of a fixture file, from its safetensors header.
fn compare(
    table: &mut ParityTable,
    fx: &Fixture,
    keys: &[String],
    label: &str,
    ours: &BTreeMap<String, Vec<f32>>,
) {
    for key in keys.iter().cloned() {
        if !(key.starts_with("dec.") || key.starts_with("out.") || key.starts_with("derived.")) {
            continue;
        }
        let row = format!("{}{label}: {key}", fx.name());
        if key == "dec.src_desc_knn_idx" {
            let theirs = fx.i64(&key);
            let ours: Vec<i64> = ours
                .get(&key)
                .map_or_else(Vec::new, |v| v.iter().map(|&i| i as i64).collect());
            table.compare_exact(row, &ours, &theirs);
            continue;
        }
        let empty = Vec::new();
        table.compare(row, ours.get(&key).unwrap_or(&empty), &fx.f32(&key));
    }
}

#[test]
fn matching_decoder_matches_the_official_fixtures() {
    let dir = FixtureDir::from_env();
    let decoder = load_decoder(&dir);
    let mut table = ParityTable::new();
    let mut ran = 0;
    for file in FIXTURE_FILES {
        let Some(fx) = dir.direction(file) else {
            println!("note: fixture `{file}` absent, skipped");
            continue;
        };
        let missing: Vec<String> = needed(file.starts_with("img"), "src")
            .into_iter()
            .chain(needed(file.contains("2img"), "tgt"))
            .chain(["input.query_pos".to_owned()])
            .filter(|k| !fx.has(k))
            .collect();
        if !missing.is_empty() {
            println!("note: `{file}` lacks decoder inputs {missing:?}; skipped");
            continue;
        }
        ran += 1;
        // The reference's form first: the position embedding pooled as a value stream.
        let mut options = RunOptions {
            position_stream: PositionStream::Values,
            ..RunOptions::default()
        };
        let mut ours = run(&decoder, &fx, &options, Par::Seq);
        if let Some(n) = knn_mismatches(&fx, &ours).filter(|&n| n > 0) {
            println!(
                "note: `{file}`: {n} kNN indices differ with direct distances (near-ties); \
                 comparing with the matrix-product distances the fixtures were made with"
            );
            options.knn_distance = Distance::MatrixProduct;
            ours = run(&decoder, &fx, &options, Par::Seq);
        }
        let keys = fx.keys();
        compare(&mut table, &fx, &keys, "", &ours);
        // The same with small chunks, two threads and the position stream taken from the
        // pooled coordinates (the default): equal up to rounding.
        let options = RunOptions {
            query_chunk: 7,
            position_stream: PositionStream::FromCoordinates,
            ..options
        };
        let fast = run(&decoder, &fx, &options, Par::threads(2));
        compare(
            &mut table,
            &fx,
            &keys,
            " (chunk 7, pooled positions, 2 threads)",
            &fast,
        );
        if !file.starts_with("img") && options.knn_distance == Distance::Direct {
            // The CPU reference's own distance form (`torch.cdist`'s matrix product).
            let options = RunOptions {
                knn_distance: Distance::MatrixProduct,
                position_stream: PositionStream::Values,
                ..RunOptions::default()
            };
            let cdist = run(&decoder, &fx, &options, Par::Seq);
            compare(&mut table, &fx, &keys, " (matrix-product kNN)", &cdist);
        }
    }
    println!("{}", table.render());
    assert!(ran >= 4, "only {ran} fixture files had the decoder inputs");
    assert_all_pass(&table);
}
