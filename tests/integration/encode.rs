//! Encode once, correspond many times: `encode` + `correspond` gives what `forward` gives,
//! bit for bit, in all four directions, on one and two threads, in f32 and bf16; an encoding
//! is not changed by a pair, serves either role, and may come from another thread count.

use unicorrn_model::parity::Side;
use unicorrn_model::{
    Correspondences, Encoding, ForwardOptions, LoadOptions, ModelConfig, ModelError, Precision,
    UniCorrn,
};
use unicorrn_nn::NoProbe;
use unicorrn_tensor::{Mat, Par};
use unicorrn_tests::parity::{DIRECTIONS, Fixture, FixtureDir};

fn models() -> Vec<(Precision, UniCorrn)> {
    let dir = FixtureDir::from_env();
    let text = std::fs::read_to_string(dir.path().join("config.json")).expect("fixture config");
    let cfg = ModelConfig::from_json(&text).expect("fixture config parses");
    let weights = dir.weights();
    [Precision::F32, Precision::Bf16]
        .into_iter()
        .map(|p| {
            let (model, _) =
                UniCorrn::load_with(&cfg, &weights, &LoadOptions::with_precision(p)).expect("load");
            (p, model)
        })
        .collect()
}

fn options(par: Par) -> ForwardOptions {
    ForwardOptions {
        par,
        ..ForwardOptions::default()
    }
}

fn same(got: &Correspondences, want: &Correspondences, what: &str) {
    assert_eq!(got.corr, want.corr, "{what}: corr");
    assert_eq!(
        got.info.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        want.info.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        "{what}: info"
    );
}

fn encodings(model: &UniCorrn, fx: &Fixture, options: &ForwardOptions) -> [Encoding; 2] {
    let (src, tgt) = (fx.side("src"), fx.side("tgt"));
    [
        model
            .encode(src.input(), &options.src_schedule, options.par)
            .expect("encode src"),
        model
            .encode(tgt.input(), &options.tgt_schedule, options.par)
            .expect("encode tgt"),
    ]
}

#[test]
fn encode_then_correspond_is_forward_bit_for_bit() {
    let dir = FixtureDir::from_env();
    let fixtures = dir.directions(&DIRECTIONS);
    for (precision, model) in models() {
        for par in [Par::Seq, Par::threads(2)] {
            let options = options(par);
            for fx in &fixtures {
                let what = format!("{precision:?} {par:?} {}", fx.name());
                let (src, tgt) = (fx.side("src"), fx.side("tgt"));
                let queries = fx.mat("input.query_pos");
                let want = model
                    .forward(
                        src.input(),
                        tgt.input(),
                        queries.as_ref(),
                        &options,
                        &mut NoProbe,
                    )
                    .unwrap_or_else(|e| panic!("{what}: {e}"));

                let [a, b] = encodings(&model, fx, &options);
                let got = model
                    .correspond(&a, &b, queries.as_ref(), &options)
                    .unwrap_or_else(|e| panic!("{what}: {e}"));
                same(&got, &want, &format!("{what}, encode"));
                // The encodings are left as they were: a second pair over them agrees.
                let again = model
                    .correspond(&a, &b, queries.as_ref(), &options)
                    .expect("correspond again");
                same(&again, &want, &format!("{what}, encodings reused"));

                let [pa, pb] = model
                    .encode_pair(src.input(), tgt.input(), &options)
                    .expect("encode pair");
                let paired = model
                    .correspond(&pa, &pb, queries.as_ref(), &options)
                    .expect("correspond paired");
                same(&paired, &want, &format!("{what}, encode_pair"));
            }
        }
    }
}

#[test]
fn an_encoding_does_not_depend_on_the_thread_count() {
    let dir = FixtureDir::from_env();
    let fixtures = dir.directions(&DIRECTIONS);
    let (_, model) = models().swap_remove(0);
    for fx in &fixtures {
        let one = options(Par::Seq);
        let two = options(Par::threads(2));
        let [a1, b1] = encodings(&model, fx, &one);
        let [a2, b2] = encodings(&model, fx, &two);
        let queries = fx.mat("input.query_pos");
        let want = model
            .correspond(&a1, &b1, queries.as_ref(), &one)
            .expect("one thread");
        let mixed = model
            .correspond(&a2, &b1, queries.as_ref(), &one)
            .expect("mixed");
        same(
            &mixed,
            &want,
            &format!("{}: source encoded on 2 threads", fx.name()),
        );
        let both = model
            .correspond(&a2, &b2, queries.as_ref(), &one)
            .expect("two threads");
        same(
            &both,
            &want,
            &format!("{}: both encoded on 2 threads", fx.name()),
        );
    }
}

#[test]
fn one_image_encoding_serves_either_role() {
    let dir = FixtureDir::from_env();
    let Some(fx) = dir.direction("img2img") else {
        return;
    };
    let (_, model) = models().swap_remove(0);
    let options = options(Par::Seq);
    let (src, tgt) = (fx.side("src"), fx.side("tgt"));
    let [a, b] = encodings(&model, &fx, &options);
    // The target image as the source of a new pair: its encoding is the one it had as target.
    let queries = fx.mat("input.query_pos");
    let want = model
        .forward(
            tgt.input(),
            src.input(),
            queries.as_ref(),
            &options,
            &mut NoProbe,
        )
        .expect("forward swapped");
    let got = model
        .correspond(&b, &a, queries.as_ref(), &options)
        .expect("correspond swapped");
    same(&got, &want, "img2img swapped");

    let (Side::Image(s), Side::Image(t)) = (&src, &tgt) else {
        panic!("img2img has two images");
    };
    let (fwd, back) = model
        .forward_bidirectional(s, t, queries.as_ref(), &options)
        .expect("bidirectional");
    let (efwd, eback) = model
        .correspond_bidirectional(&a, &b, queries.as_ref(), &options)
        .expect("bidirectional over encodings");
    same(&efwd, &fwd, "bidirectional, forward");
    same(&eback, &back, "bidirectional, back");

    // Its size: the backbone tokens, f32.
    let (rows, cols) = a.image_grid().expect("an image encoding");
    assert_eq!(a.kind(), "img");
    assert_eq!(a.schedule(), None);
    let dim = a.bytes() / (rows * cols * 4);
    assert_eq!(a.bytes(), rows * cols * dim * 4);
    assert!(dim > 0);
}

#[test]
fn a_cloud_encoding_knows_its_schedule_and_size() {
    let dir = FixtureDir::from_env();
    let Some(fx) = dir.direction("pcd2pcd") else {
        return;
    };
    let (_, model) = models().swap_remove(0);
    let options = options(Par::Seq);
    let [a, b] = encodings(&model, &fx, &options);
    assert_eq!(a.kind(), "pcd");
    assert_eq!(a.schedule(), Some(&options.src_schedule));
    assert_eq!(b.schedule(), Some(&options.tgt_schedule));
    let points = a.points().expect("a cloud encoding");
    // At least its input coordinates and grid (12 bytes each) and the output features.
    assert!(
        a.bytes() > points * 24,
        "{} bytes for {points} points",
        a.bytes()
    );
    assert_eq!(a.image_grid(), None);
}

#[test]
fn mismatched_encodings_and_queries_are_refused_by_name() {
    let dir = FixtureDir::from_env();
    let Some(fx) = dir.direction("img2pcd") else {
        return;
    };
    let (_, model) = models().swap_remove(0);
    let options = options(Par::Seq);
    let [image, cloud] = encodings(&model, &fx, &options);
    let points = Mat::zeros(4, 3);
    let err = model
        .correspond(&image, &cloud, points.as_ref(), &options)
        .expect_err("points for an image source");
    assert!(
        matches!(
            err,
            ModelError::Input {
                input: "queries",
                ..
            }
        ),
        "{err}"
    );
    let pixels = Mat::zeros(4, 2);
    let err = model
        .correspond_bidirectional(&image, &cloud, pixels.as_ref(), &options)
        .expect_err("a cloud in bidirectional");
    assert!(err.to_string().contains("two image encodings"), "{err}");
}

#[test]
fn an_encoding_is_shareable() {
    fn shareable<T: Send + Sync + Clone>() {}
    shareable::<Encoding>();
}

/// The official batch dimension: every direction's fixture pair in one `forward_batch`,
/// plus a cloud pair handed over as one official offset batch per side (taken apart by
/// `PointBatch::clouds`), equal the pairs' own forwards bit for bit; a failing pair is named.
#[test]
fn a_batch_of_pairs_is_each_pair_alone_bit_for_bit() {
    use unicorrn_model::BatchPair;
    let dir = FixtureDir::from_env();
    let fixtures = dir.directions(&DIRECTIONS);
    let (_, model) = models().swap_remove(0);
    let options = options(Par::threads(2));
    let sides: Vec<(Side, Side, Mat)> = fixtures
        .iter()
        .map(|fx| (fx.side("src"), fx.side("tgt"), fx.mat("input.query_pos")))
        .collect();
    // The pcd2pcd pair's two clouds as one offset batch, then taken apart again.
    let pcd = fixtures
        .iter()
        .position(|fx| fx.name() == "pcd2pcd")
        .expect("a pcd2pcd fixture");
    let (Side::Cloud(src_cloud), Side::Cloud(tgt_cloud)) = (&sides[pcd].0, &sides[pcd].1) else {
        panic!("pcd2pcd has clouds on both sides")
    };
    let joined = {
        let (a, b) = (src_cloud, tgt_cloud);
        let coord = [a.coord(), b.coord()].concat();
        let grid = [a.grid(), b.grid()].concat();
        unicorrn_ptv3::PointBatch::from_points(coord, grid, vec![a.len(), a.len() + b.len()])
            .expect("two valid clouds")
    };
    let apart = joined.clouds();
    assert_eq!(apart.len(), 2);
    assert_eq!((&apart[0], &apart[1]), (src_cloud, tgt_cloud));

    let mut pairs: Vec<BatchPair<'_>> = sides
        .iter()
        .map(|(s, t, q)| BatchPair {
            src: s.input(),
            tgt: t.input(),
            queries: q.as_ref(),
        })
        .collect();
    pairs.push(BatchPair {
        src: unicorrn_model::Input::Cloud(&apart[1]),
        tgt: unicorrn_model::Input::Cloud(&apart[0]),
        queries: sides[pcd].2.as_ref(),
    });
    let got = model.forward_batch(&pairs, &options).expect("batch");
    assert_eq!(got.len(), pairs.len());
    for (i, (p, g)) in pairs.iter().zip(&got).enumerate() {
        let want = model
            .forward(p.src, p.tgt, p.queries, &options, &mut NoProbe)
            .expect("alone");
        same(g, &want, &format!("pair {i}"));
    }

    // A joined offset batch is still refused by the one-pair forward, and a pair with
    // queries of the wrong width is named by its index.
    let err = model
        .forward(
            unicorrn_model::Input::Cloud(&joined),
            unicorrn_model::Input::Cloud(tgt_cloud),
            sides[pcd].2.as_ref(),
            &options,
            &mut NoProbe,
        )
        .unwrap_err();
    assert!(err.to_string().contains("batch of 2"), "{err}");
    let wrong = Mat::zeros(3, 4);
    pairs[1].queries = wrong.as_ref();
    match model.forward_batch(&pairs, &options) {
        Err(ModelError::Pair { pair, error }) => {
            assert_eq!(pair, 1, "{error}");
        }
        Err(other) => panic!("expected pair 1 to fail, got {other}"),
        Ok(_) => panic!("expected pair 1 to fail"),
    }
}
