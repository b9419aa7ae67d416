//! Requests over encodings kept from earlier ones: `run_with` answers bit for bit as `run`
//! in every direction and mode, hands back the encodings it made, uses an offered one (the
//! very same `Arc` comes back), and leaves aside one that does not fit its side.
#![allow(
    clippy::std_instead_of_alloc,
    reason = "a test of a std crate: Arc is std's"
)]

use std::path::PathBuf;
use std::sync::Arc;

use unicorrn_model::{ModelConfig, RgbImage, SafetensorsFile, UniCorrn, decode_image, read_ply};
use unicorrn_pipeline::{
    MatchSet, Mode, Queries, Queries2d, Request, Settings, Side, SideEncodings, run, run_with,
};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn asset(name: &str) -> Vec<u8> {
    let path = repo().join("tests/assets").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("sample input {}: {e}", path.display()))
}

fn tiny() -> UniCorrn {
    let dir = std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/fixtures/tiny"));
    let text = std::fs::read_to_string(dir.join("config.json")).expect("fixture config");
    let config = ModelConfig::from_json(&text).expect("fixture config");
    let weights = SafetensorsFile::open(dir.join("weights.safetensors")).expect("weights");
    UniCorrn::load(&config, &weights).expect("clean load").0
}

struct Inputs {
    a: RgbImage,
    b: RgbImage,
    src: Vec<[f32; 3]>,
    tgt: Vec<[f32; 3]>,
}

fn inputs() -> Inputs {
    let cloud = |name| {
        read_ply(&asset(name))
            .expect("ply")
            .iter()
            .map(|p| p.map(|v| v as f32))
            .collect()
    };
    Inputs {
        a: decode_image(&asset("image_a.jpg")).expect("image a"),
        b: decode_image(&asset("image_b.jpg")).expect("image b"),
        src: cloud("modelnet_pair/src.ply"),
        tgt: cloud("modelnet_pair/tgt.ply"),
    }
}

fn image(i: &RgbImage) -> Side<'_> {
    Side::Image {
        width: i.width,
        height: i.height,
        rgb: &i.data,
    }
}

/// One request of every direction and mode the pipelines take (coarse-to-fine's first
/// step is the coarse one; its crops are pairs of their own, not kept).
fn requests(i: &Inputs) -> Vec<(&'static str, Request<'_>)> {
    let pixels = Queries::Pixels(Queries2d::Subpixel(vec![
        [10.5, 20.0],
        [320.0, 236.0],
        [600.0, 400.25],
    ]));
    let points = Queries::SourcePoints { max: 64 };
    let settings = Settings {
        seed: 7,
        ..Settings::default()
    };
    let request = |source, target, queries: &Queries, mode| Request {
        source,
        target,
        queries: queries.clone(),
        mode,
        settings,
    };
    let cycle = Mode::Cycle { radius: Some(8.0) };
    vec![
        (
            "img2img coarse",
            request(image(&i.a), image(&i.b), &pixels, Mode::Coarse),
        ),
        (
            "img2img cycle grid",
            request(
                image(&i.a),
                image(&i.b),
                &Queries::NetworkGrid { step: 16 },
                cycle,
            ),
        ),
        (
            "img2pcd",
            request(image(&i.a), Side::Cloud(&i.tgt), &pixels, Mode::Coarse),
        ),
        (
            "pcd2img",
            request(Side::Cloud(&i.src), image(&i.b), &points, Mode::Coarse),
        ),
        (
            "pcd2pcd coarse",
            request(
                Side::Cloud(&i.src),
                Side::Cloud(&i.tgt),
                &points,
                Mode::Coarse,
            ),
        ),
        (
            "pcd2pcd cycle",
            request(
                Side::Cloud(&i.src),
                Side::Cloud(&i.tgt),
                &points,
                Mode::Cycle { radius: Some(0.1) },
            ),
        ),
    ]
}

fn bits(set: &MatchSet) -> String {
    // Debug prints every float exactly (shortest round-trip form).
    format!("{set:?}")
}

#[test]
fn kept_encodings_answer_as_a_fresh_run() {
    let model = tiny();
    let inputs = inputs();
    for (name, request) in requests(&inputs) {
        let want = run(&model, &request).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (first, made) = run_with(&model, &request, SideEncodings::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            bits(&first.matches),
            bits(&want.matches),
            "{name}: first run"
        );
        let (Some(source), Some(target)) = (&made.source, &made.target) else {
            panic!("{name}: both encodings are handed back, got {made:?}");
        };
        let (again, kept) =
            run_with(&model, &request, made.clone()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            bits(&again.matches),
            bits(&want.matches),
            "{name}: over kept encodings"
        );
        let same = |a: &Option<Arc<_>>, b: &Arc<_>| a.as_ref().is_some_and(|a| Arc::ptr_eq(a, b));
        assert!(
            same(&kept.source, source),
            "{name}: the offered source encoding is used"
        );
        assert!(
            same(&kept.target, target),
            "{name}: the offered target encoding is used"
        );
        // One side offered, the other made.
        let half = SideEncodings {
            source: None,
            target: made.target.clone(),
        };
        let (one, _) = run_with(&model, &request, half).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            bits(&one.matches),
            bits(&want.matches),
            "{name}: target kept"
        );
    }
}

#[test]
fn an_offered_encoding_is_used_and_one_that_does_not_fit_is_not() {
    let model = tiny();
    let inputs = inputs();
    let all = requests(&inputs);
    let (_, img2img) = &all[0];
    let (_, pcd2pcd) = &all[4];

    // Image A's encoding offered as the target's, for a target of A's size but other
    // pixels (A upside down): the answer is A's to A, so the target's encoder did not run.
    // (Offering another input's encoding is the caller's error; the server checks content
    // hashes so that it never does.)
    let (_, made) = run_with(&model, img2img, SideEncodings::default()).expect("img2img");
    let row = inputs.a.width * 3;
    let flipped: Vec<u8> = inputs
        .a
        .data
        .chunks_exact(row)
        .rev()
        .flatten()
        .copied()
        .collect();
    let a_to_flipped = Request {
        target: Side::Image {
            width: inputs.a.width,
            height: inputs.a.height,
            rgb: &flipped,
        },
        ..img2img.clone()
    };
    let a_to_a = Request {
        target: img2img.source,
        ..img2img.clone()
    };
    let want = run(&model, &a_to_a).expect("a to a");
    let other = run(&model, &a_to_flipped).expect("a to flipped a");
    assert_ne!(
        bits(&other.matches),
        bits(&want.matches),
        "the flip changes the answer"
    );
    let offered = SideEncodings {
        source: None,
        target: made.source.clone(),
    };
    let (got, _) = run_with(&model, &a_to_flipped, offered).expect("offered a as the target");
    assert_eq!(bits(&got.matches), bits(&want.matches));

    // A cloud's encoding is serialized by its side's seed: the source's (seed) does not fit
    // the target side (seed + 1), and an image's does not fit a cloud.
    let want = run(&model, pcd2pcd).expect("pcd2pcd");
    let (_, clouds) = run_with(&model, pcd2pcd, SideEncodings::default()).expect("pcd2pcd");
    let misfits = SideEncodings {
        source: made.source.clone(),
        target: clouds.source.clone(),
    };
    let (got, kept) = run_with(&model, pcd2pcd, misfits).expect("misfits");
    assert_eq!(bits(&got.matches), bits(&want.matches));
    let kept_target = kept.target.expect("a target encoding");
    assert!(!Arc::ptr_eq(
        &kept_target,
        clouds.source.as_ref().expect("source")
    ));
    assert_eq!(
        kept_target.schedule(),
        clouds.target.as_ref().and_then(|e| e.schedule())
    );
}

#[test]
fn many_pairs_encode_each_image_once_and_answer_as_single_requests() {
    use unicorrn_pipeline::{PairError, PairOptions, PairPlan, match_pairs};

    let model = tiny();
    let inputs = inputs();
    let row = inputs.a.width * 3;
    let flipped = RgbImage {
        data: inputs
            .a
            .data
            .chunks_exact(row)
            .rev()
            .flatten()
            .copied()
            .collect(),
        ..inputs.a.clone()
    };
    let images = [inputs.a.clone(), inputs.b.clone(), flipped];
    let settings = Settings {
        seed: 3,
        ..Settings::default()
    };
    for (mode, queries) in [
        (Mode::Coarse, Queries::PixelGrid { step: 64 }),
        (
            Mode::Cycle { radius: Some(40.0) },
            Queries::NetworkGrid { step: 16 },
        ),
    ] {
        let options = |budget_bytes| PairOptions {
            queries: queries.clone(),
            mode,
            settings,
            budget_bytes,
        };
        let pairs = PairPlan::Exhaustive.pairs(images.len()).expect("pairs");
        assert_eq!(pairs, [(0, 1), (0, 2), (1, 2)]);
        let load = |i: usize| -> Result<RgbImage, String> { Ok(images[i].clone()) };
        let mut matcher = match_pairs(&model, load, pairs.clone(), options(usize::MAX));
        let results: Vec<_> = matcher.by_ref().collect();
        let stats = matcher.stats();
        assert_eq!(
            (stats.pairs, stats.encodings, stats.reused),
            (3, 3, 3),
            "{mode:?}"
        );
        for (got, &(i, j)) in results.iter().zip(&pairs) {
            let got = got.as_ref().unwrap_or_else(|e| panic!("pair {i} {j}: {e}"));
            let want = run(
                &model,
                &Request {
                    source: image(&images[i]),
                    target: image(&images[j]),
                    queries: queries.clone(),
                    mode,
                    settings,
                },
            )
            .expect("single request");
            assert_eq!(
                bits(&got.matches),
                bits(&want.matches),
                "{mode:?} pair {i} {j}"
            );
        }
        assert_eq!(
            results
                .iter()
                .map(|r| r.as_ref().map(|p| p.encoded).ok())
                .collect::<Vec<_>>(),
            [
                Some([true, true]),
                Some([false, true]),
                Some([false, false])
            ]
        );
        // No budget: every pair encodes both of its images, and answers the same.
        let mut matcher = match_pairs(&model, load, pairs.clone(), options(0));
        let again: Vec<_> = matcher.by_ref().collect();
        assert_eq!(matcher.stats().encodings, 6);
        for (a, b) in again.iter().zip(&results) {
            let (a, b) = (a.as_ref().expect("pair"), b.as_ref().expect("pair"));
            assert_eq!(bits(&a.matches), bits(&b.matches));
        }
    }
    // An image that cannot be loaded is its pairs' error, and the run goes on.
    let load = |i: usize| -> Result<RgbImage, String> {
        match i {
            1 => Err("unreadable".to_owned()),
            _ => Ok(images[i].clone()),
        }
    };
    let options = PairOptions {
        queries: Queries::PixelGrid { step: 64 },
        mode: Mode::Coarse,
        settings,
        budget_bytes: usize::MAX,
    };
    let pairs = PairPlan::Sequential(1).pairs(3).expect("pairs");
    assert_eq!(pairs, [(0, 1), (1, 2)]);
    let outcomes: Vec<Option<PairError>> =
        match_pairs(&model, load, vec![(0, 1), (0, 2), (1, 2)], options)
            .map(|r| r.err())
            .collect();
    let unreadable = Some(PairError::Load {
        image: 1,
        reason: "unreadable".to_owned(),
    });
    assert_eq!(outcomes, [unreadable.clone(), None, unreadable]);
    let err = PairPlan::Listed(vec![(0, 1), (2, 2)])
        .pairs(3)
        .expect_err("self pair");
    assert!(
        err.to_string()
            .contains("pair 1 matches image 2 with itself"),
        "{err}"
    );
    let err = PairPlan::Listed(vec![(0, 3)])
        .pairs(3)
        .expect_err("past the end");
    assert!(err.to_string().contains("image 3 of 3"), "{err}");
}
