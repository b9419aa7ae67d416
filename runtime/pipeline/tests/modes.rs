//! The official coarse-to-fine variants on the tiny fixture model, checked against what
//! `inference_engine.py` does: `conf_coarse_to_fine` is `coarse_to_fine` over the queries its
//! confidence rule picks, the sub-pixel scale crops `1/s` of the network size and upsamples
//! them, and keypoint selection samples the cell centres of the network image.

use std::path::PathBuf;

use unicorrn_model::{
    ForwardOptions, Input, ModelConfig, PlanarImage, SafetensorsFile, UniCorrn, decode_image,
    normalize_imagenet, resize_bilinear,
};
use unicorrn_nn::NoProbe;
use unicorrn_pipeline::fine::{FineOptions, crop, plan_crops};
use unicorrn_pipeline::{
    Coords, KEYPOINT_TEMPERATURE, MatchSet, Mode, PipelineError, PreparedImage, Queries, Queries2d,
    Refinement, Request, Selection, Settings, Side, keypoint_grid, match_coarse,
    match_coarse_to_fine, prepare_image, run, sample_by_confidence, sample_keypoints,
    select_by_confidence,
};
use unicorrn_tensor::Mat;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn fixture_dir() -> PathBuf {
    std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/fixtures/tiny"))
}

fn tiny() -> UniCorrn {
    let dir = fixture_dir();
    let text = std::fs::read_to_string(dir.join("config.json"))
        .unwrap_or_else(|e| panic!("fixture config in {}: {e}", dir.display()));
    let config = ModelConfig::from_json(&text).expect("fixture config");
    let weights = dir.join("weights.safetensors");
    let file = SafetensorsFile::open(&weights)
        .unwrap_or_else(|e| panic!("fixture {}: {e}", weights.display()));
    UniCorrn::load(&config, &file).expect("clean load").0
}

fn photo(name: &str) -> unicorrn_model::RgbImage {
    let path = repo().join("tests/assets").join(name);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    decode_image(&bytes).expect("sample photo")
}

fn prepared(model: &UniCorrn, img: &unicorrn_model::RgbImage) -> PreparedImage {
    prepare_image(img.width, img.height, &img.data, model.network_size()).expect("prepare")
}

/// A grid of integer queries over most of `img`.
fn grid(img: &unicorrn_model::RgbImage, step: usize) -> Queries2d {
    let mut q = Vec::new();
    for y in (step / 2..img.height).step_by(step) {
        for x in (step / 2..img.width).step_by(step) {
            q.push([x as i32, y as i32]);
        }
    }
    Queries2d::Integer(q)
}

fn pixels(c: &Coords) -> &[[f64; 2]] {
    match c {
        Coords::Pixels(p) => p,
        Coords::Points(_) => panic!("expected pixels"),
    }
}

fn side(i: &unicorrn_model::RgbImage) -> Side<'_> {
    Side::Image {
        width: i.width,
        height: i.height,
        rgb: &i.data,
    }
}

fn refinement(selection: Selection, subpixel_scale: usize) -> Refinement {
    Refinement {
        selection,
        subpixel_scale,
        ..Refinement::default()
    }
}

/// `conf_coarse_to_fine` is `coarse_to_fine` on the queries its rule selects, with their
/// coarse predictions (queries are independent in the decoder, so the coarse step over the
/// selected ones gives the same predictions), and each match names its query in the full
/// list. Thresholds are put at the coarse confidences' quantiles to take every branch.
#[test]
fn confident_refinement_is_coarse_to_fine_over_the_selected_queries() {
    let model = tiny();
    let (ia, ib) = (photo("image_a.jpg"), photo("image_b.jpg"));
    let (a, b) = (prepared(&model, &ia), prepared(&model, &ib));
    let queries = grid(&ia, 24);
    let Queries2d::Integer(all) = &queries else {
        unreachable!()
    };
    let opts = ForwardOptions::default();
    let coarse = match_coarse(&model, &a, &b, &queries, &opts).unwrap();
    let mut sorted = coarse.confidence.clone();
    sorted.sort_by(f32::total_cmp);
    let n = sorted.len();
    let median = sorted[n / 2];
    // (threshold, top_k): above-count n/2-ish against top_k: the mask, the top-k branch
    // (top_k below the count) and the half-top-k branch (count below top_k / 2).
    let above = coarse.confidence.iter().filter(|&&c| c > median).count();
    let cases = [(median, above), (median, above / 2), (median, 4 * above)];
    for (threshold, top_k) in cases {
        let chosen = select_by_confidence(&coarse.confidence, threshold, top_k);
        let selection = Selection::Confidence { threshold, top_k };
        let conf = match_coarse_to_fine(&model, &a, &b, &queries, &refinement(selection, 1), &opts)
            .unwrap();
        let subset = Queries2d::Integer(chosen.iter().map(|&i| all[i]).collect());
        let plain = match_coarse_to_fine(
            &model,
            &a,
            &b,
            &subset,
            &refinement(Selection::All, 1),
            &opts,
        )
        .unwrap();
        assert!(!conf.is_empty(), "top_k {top_k}: nothing refined");
        assert_eq!(
            pixels(&conf.queries),
            pixels(&plain.queries),
            "top_k {top_k}"
        );
        assert_eq!(
            pixels(&conf.matches),
            pixels(&plain.matches),
            "top_k {top_k}"
        );
        assert_eq!(conf.confidence, plain.confidence, "top_k {top_k}");
        let mapped: Vec<usize> = plain.index.iter().map(|&i| chosen[i]).collect();
        assert_eq!(conf.index, mapped, "top_k {top_k}");
        for (&i, q) in conf.index.iter().zip(pixels(&conf.queries)) {
            assert_eq!([f64::from(all[i][0]), f64::from(all[i][1])], *q);
        }
    }
}

/// The sub-pixel scale as `get_overlapping_crops` / `crops_inference` run it with
/// `subpixel_scale = s`: crops of `(W/s, H/s)`, upsampled `s` times, queries `· s`, the
/// normalised predictions times the crop size plus the crop corner; the most confident
/// crop pair wins. Rebuilt here from the planner for every refined query.
#[test]
fn a_subpixel_scale_refines_in_upsampled_crops_of_a_fraction_of_the_network_size() {
    let model = tiny();
    let (ia, ib) = (photo("image_a.jpg"), photo("image_b.jpg"));
    let (a, b) = (prepared(&model, &ia), prepared(&model, &ib));
    let queries = grid(&ia, 10);
    let opts = ForwardOptions::default();
    let s = 2;
    let set = match_coarse_to_fine(
        &model,
        &a,
        &b,
        &queries,
        &refinement(Selection::All, s),
        &opts,
    )
    .unwrap();
    assert!(!set.is_empty());

    let (nw, nh) = model.network_size();
    let window = (nw / s, nh / s);
    let coarse = match_coarse(&model, &a, &b, &queries, &opts).unwrap();
    let rounded: Vec<[f64; 2]> = pixels(&coarse.matches)
        .iter()
        .map(|p| p.map(|v| f64::from((v as f32).round_ties_even())))
        .collect();
    let q = queries.to_f64();
    let pairs = plan_crops(
        &q,
        &rounded,
        (ia.width, ia.height),
        (ib.width, ib.height),
        window,
        &FineOptions::default(),
    )
    .unwrap();
    let (full_a, full_b) = (normalize_imagenet(&ia), normalize_imagenet(&ib));
    let upsampled = |img: &PlanarImage| {
        resize_bilinear(img, nh, nw)
            .unwrap()
            .into_vit()
            .expect("finite crop")
    };
    // Per query value: the best (info, match) over the pairs whose first crop holds it.
    let mut best: Vec<Option<(f32, [f64; 2])>> = vec![None; q.len()];
    for pair in &pairs {
        let (x0, y0) = (pair.img1.x0 as f64, pair.img1.y0 as f64);
        let inside: Vec<usize> = (0..q.len())
            .filter(|&i| {
                let [x, y] = q[i];
                x0 <= x && x < x0 + window.0 as f64 && y0 <= y && y < y0 + window.1 as f64
            })
            .collect();
        if inside.is_empty() {
            continue;
        }
        let c1 = upsampled(&crop(&full_a, pair.img1, window).unwrap());
        let c2 = upsampled(&crop(&full_b, pair.img2, window).unwrap());
        let local: Vec<f32> = inside
            .iter()
            .flat_map(|&i| [(q[i][0] - x0) as f32 * 2.0, (q[i][1] - y0) as f32 * 2.0])
            .collect();
        let local = Mat::from_vec(local, inside.len(), 2).unwrap();
        let out = model
            .forward(
                Input::Image(&c1),
                Input::Image(&c2),
                local.as_ref(),
                &opts,
                &mut NoProbe,
            )
            .unwrap();
        for (row, &i) in inside.iter().enumerate() {
            let r = out.corr.row(row);
            let m = [
                f64::from(r[0] * window.0 as f32) + pair.img2.x0 as f64,
                f64::from(r[1] * window.1 as f32) + pair.img2.y0 as f64,
            ];
            let info = out.info[row];
            if best[i].is_none_or(|(b, _)| info > b) {
                best[i] = Some((info, m));
            }
        }
    }
    for ((&i, m), &c) in set
        .index
        .iter()
        .zip(pixels(&set.matches))
        .zip(&set.confidence)
    {
        let (info, want) = best[i].expect("a refined query lies in some crop");
        assert_eq!((c, *m), (info, want), "query {i}");
    }
    let refined = best.iter().filter(|b| b.is_some()).count();
    assert_eq!(set.len(), refined);
}

#[test]
fn a_subpixel_scale_must_divide_the_network_size_and_lets_smaller_images_refine() {
    let model = tiny();
    let (nw, nh) = model.network_size();
    let opts = ForwardOptions::default();
    // An image smaller than the network size but not than half of it.
    let (w, h) = (nw * 3 / 4, nh * 3 / 4);
    let big = photo("image_a.jpg");
    let rgb: Vec<u8> = (0..h)
        .flat_map(|y| big.data[y * big.width * 3..][..w * 3].to_vec())
        .collect();
    let a = prepare_image(w, h, &rgb, (nw, nh)).unwrap();
    let b = prepared(&model, &photo("image_b.jpg"));
    let queries = Queries2d::Integer(
        (0..h as i32)
            .step_by(3)
            .flat_map(|y| (0..w as i32).step_by(3).map(move |x| [x, y]))
            .collect(),
    );
    let whole = match_coarse_to_fine(
        &model,
        &a,
        &b,
        &queries,
        &refinement(Selection::All, 1),
        &opts,
    );
    assert!(matches!(whole, Err(PipelineError::Fine(_))), "{whole:?}");
    let half = match_coarse_to_fine(
        &model,
        &a,
        &b,
        &queries,
        &refinement(Selection::All, 2),
        &opts,
    )
    .unwrap_or_else(|e| panic!("scale 2 must fit a {w}×{h} image: {e}"));
    assert!(!half.is_empty());
    let odd = 7;
    let err = match_coarse_to_fine(
        &model,
        &a,
        &b,
        &queries,
        &refinement(Selection::All, odd),
        &opts,
    )
    .unwrap_err();
    assert!(err.to_string().contains("sub-pixel scale of 7"), "{err}");
}

/// Keypoint selection: the cell centres of the network image matched at the network size,
/// `count` of them drawn by `softmax(info / 0.2)` with the exponential-key rule, scaled to
/// image A's pixels in f32; the request path matches exactly those.
#[test]
fn keypoints_are_sampled_cell_centres_scaled_to_the_source_image() {
    let model = tiny();
    let (ia, ib) = (photo("image_a.jpg"), photo("image_b.jpg"));
    let (a, b) = (prepared(&model, &ia), prepared(&model, &ib));
    let opts = ForwardOptions::default();
    let (cell, count, seed) = (8, 40, 11);
    let sampled = sample_keypoints(&model, &a, &b, cell, count, seed, &opts).unwrap();
    let Queries2d::Subpixel(sampled) = sampled else {
        panic!("keypoints are sub-pixel queries")
    };
    let network = model.network_size();
    let grid = keypoint_grid(network, cell);
    let q = Mat::from_vec(grid.iter().flatten().copied().collect(), grid.len(), 2).unwrap();
    let na = a.network.clone();
    let nb = b.network.clone();
    let out = model
        .forward(
            Input::Image(&na),
            Input::Image(&nb),
            q.as_ref(),
            &opts,
            &mut NoProbe,
        )
        .unwrap();
    let picked = sample_by_confidence(&out.info, count, KEYPOINT_TEMPERATURE, seed);
    // The Python scale `W1 / W` is an f64, cast to f32 by torch.
    let (sx, sy) = (
        (ia.width as f64 / network.0 as f64) as f32,
        (ia.height as f64 / network.1 as f64) as f32,
    );
    let want: Vec<[f64; 2]> = picked
        .iter()
        .map(|&i| [f64::from(grid[i][0] * sx), f64::from(grid[i][1] * sy)])
        .collect();
    assert_eq!(sampled, want);

    let response = run(
        &model,
        &Request {
            source: side(&ia),
            target: side(&ib),
            queries: Queries::Keypoints { cell, count, seed },
            mode: Mode::Coarse,
            settings: Settings::default(),
        },
    )
    .unwrap();
    let direct: MatchSet = match_coarse(&model, &a, &b, &Queries2d::Subpixel(want), &opts).unwrap();
    assert_eq!(pixels(&response.matches.queries), pixels(&direct.queries));
    assert_eq!(pixels(&response.matches.matches), pixels(&direct.matches));
    assert_eq!(response.matches.confidence, direct.confidence);
}
