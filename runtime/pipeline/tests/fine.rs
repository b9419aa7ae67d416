//! Coarse-to-fine crop refinement (spec §8.3): the reference's building blocks on hand
//! values, one planner run against the official code's output, and properties of the
//! planner and of the end-to-end refinement with a fake model.

use proptest::prelude::*;
use unicorrn_model::PlanarImage;
use unicorrn_pipeline::fine::{
    CoarseToFineError, CropPair, CropPrediction, FineError, FineOptions, Window, coarse_to_fine,
    crop, greedy_selection, norm_window, plan_crops, quantile_linear, start_positions,
};

const NET: (usize, usize) = (512, 384);

fn starts(total: usize, window: usize, overlap: f64) -> Vec<usize> {
    start_positions(total, window, overlap).expect("valid axis")
}

#[test]
fn start_positions_follow_the_formula() {
    // last = 1088, n = 2 + 1087 // 256 = 6, linspace step 217.6, rounded.
    assert_eq!(starts(1600, 512, 0.5), [0, 218, 435, 653, 870, 1088]);
    // last = 796, n = 2 + 795 // 192 = 6, step 159.2.
    assert_eq!(starts(1180, 384, 0.5), [0, 159, 318, 478, 637, 796]);
    // last = 516, n = 2 + 515 // 192 = 4, step 172.
    assert_eq!(starts(900, 384, 0.5), [0, 172, 344, 516]);
    // Overlap 0: spacing 512, n = 2 + 1087 // 512 = 4, 362.67 and 725.33 rounded.
    assert_eq!(starts(1600, 512, 0.0), [0, 363, 725, 1088]);
    // last = 1: n = 2 + 0 // 256 = 2.
    assert_eq!(starts(513, 512, 0.5), [0, 1]);
    // last = 257: n = 3, the middle 128.5 rounds half to even.
    assert_eq!(starts(769, 512, 0.5), [0, 128, 257]);
}

#[test]
fn a_window_as_large_as_the_axis_has_one_start() {
    // last = 0: (0 − 1) // 256 = −1 in Python, so n = 1 and linspace(0, 0, 1) = [0].
    assert_eq!(starts(512, 512, 0.5), [0]);
    assert_eq!(starts(384, 384, 0.5), [0]);
    // Spacing 1: −1 // 1 = −1, n = 1.
    assert_eq!(starts(2, 2, 0.5), [0]);
    // Spacing 0.8: −1 // 0.8 = −2, n = 0: no window, as linspace(0, 0, 0).
    assert_eq!(starts(2, 2, 0.6), Vec::<usize>::new());
    // Spacing 0.4: n = −1, where NumPy raises.
    assert!(matches!(
        start_positions(4, 4, 0.9),
        Err(FineError::WindowCount { count, .. }) if count == -1.0
    ));
}

#[test]
fn start_positions_refuse_bad_axes_and_overlaps() {
    assert_eq!(
        start_positions(500, 512, 0.5),
        Err(FineError::AxisShorterThanWindow {
            total: 500,
            window: 512
        })
    );
    for overlap in [1.0, -0.1, f64::NAN] {
        assert!(matches!(
            start_positions(1600, 512, overlap),
            Err(FineError::InvalidOption {
                name: "overlap",
                ..
            })
        ));
    }
    assert!(matches!(
        start_positions(1_000_000, 512, 0.999),
        Err(FineError::WindowCount { .. })
    ));
}

#[test]
fn norm_window_centres_then_shifts_inside_the_image() {
    let image = (1000, 800);
    // Centre (500.3, 350.6): far edges floor(756.3) and floor(542.6), minus the size.
    assert_eq!(
        norm_window([400.3, 300.6, 600.3, 400.6], image, NET),
        Window { x0: 244, y0: 158 }
    );
    // A one-pixel cell centred on 600: the window is [344, 856).
    assert_eq!(
        norm_window([599.5, 300.0, 600.5, 300.0], image, NET),
        Window { x0: 344, y0: 108 }
    );
    // Centred at (100, 100): would start at (−156, −92), shifted to 0.
    assert_eq!(
        norm_window([-100.0, -50.0, 300.0, 250.0], image, NET),
        Window { x0: 0, y0: 0 }
    );
    // Centred at (1000, 800): would end past the image, shifted to start at (488, 416).
    assert_eq!(
        norm_window([900.0, 700.0, 1100.0, 900.0], image, NET),
        Window { x0: 488, y0: 416 }
    );
    // A grid cell of the exact size is left where it is.
    assert_eq!(
        norm_window([218.0, 172.0, 730.0, 556.0], image, NET),
        Window { x0: 218, y0: 172 }
    );
}

#[test]
fn quantiles_match_numpy_linear() {
    // Values printed by `np.nanquantile(np.float32 array, q)`.
    let ten: Vec<f32> = (1..=10).map(|v| v as f32).collect();
    assert_eq!(quantile_linear(&ten, 0.1), Some(1.9));
    assert_eq!(quantile_linear(&ten, 0.9), Some(9.1));
    let with_nan = [7.0f32, 1.0, 3.0, f32::NAN, 2.0];
    assert_eq!(quantile_linear(&with_nan, 0.1), Some(1.3));
    assert_eq!(quantile_linear(&with_nan, 0.9), Some(5.800000000000001));
    assert_eq!(quantile_linear(&with_nan, 0.5), Some(2.5));
    // float32 samples: the difference is float32, the interpolation float64.
    let small = [0.1f32, 0.7, 0.2];
    assert_eq!(quantile_linear(&small, 0.1), Some(0.12000000178813934));
    assert_eq!(quantile_linear(&small, 0.9), Some(0.5999999880790711));
    assert_eq!(quantile_linear(&small, 0.25), Some(0.15000000223517418));
    assert_eq!(quantile_linear(&[4.0], 0.9), Some(4.0));
    assert_eq!(quantile_linear(&[f32::NAN], 0.5), None);
    assert_eq!(quantile_linear(&[], 0.5), None);
}

fn greedy(rows: &[&[f64]], coverage: f64) -> Vec<usize> {
    let points = rows[0].len();
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    greedy_selection(&flat, points, coverage).expect("valid matrix")
}

#[test]
fn greedy_selection_on_hand_matrices() {
    // Total 1.0, target 0.9: row 0 (0.75) then the residual of row 1 (0.25).
    assert_eq!(greedy(&[&[0.5, 0.25], &[0.25, 0.5]], 0.9), [0, 1]);
    // Target 0.9·(3 + 2 + 2) = 6.3: row 0 (4), then row 1's residual [0, 1, 2] (3).
    assert_eq!(
        greedy(&[&[3.0, 1.0, 0.0], &[0.0, 2.0, 2.0], &[1.0, 1.0, 1.0]], 0.9),
        [0, 1]
    );
    // Equal rows: the first wins and covers everything.
    assert_eq!(greedy(&[&[1.0, 1.0], &[1.0, 1.0]], 1.0), [0]);
    // Nothing to cover: the loop never starts.
    assert_eq!(
        greedy(&[&[0.0, 0.0], &[0.0, 0.0]], 0.9),
        Vec::<usize>::new()
    );
}

#[test]
fn greedy_selection_appends_the_zero_row_before_stopping() {
    // Found by running the official `greedy_selection` (coverage 1): after rows 0 and 2,
    // rounding leaves the covered sum a hair under the total while every row is 0, so
    // argmax (row 0) is appended before the zero test stops the loop.
    let w: [&[f64]; 3] = [&[0.7, 0.2, 1.0], &[0.6, 0.4, 0.7], &[0.2, 0.9, 0.4]];
    assert_eq!(greedy(&w, 1.0), [0, 2, 0]);
}

#[test]
fn greedy_selection_refuses_bad_shapes_and_coverages() {
    assert_eq!(
        greedy_selection(&[1.0, 2.0, 3.0], 2, 0.9),
        Err(FineError::WeightShape { len: 3, points: 2 })
    );
    for coverage in [0.0, 1.5, f64::NAN] {
        assert!(matches!(
            greedy_selection(&[1.0], 1, coverage),
            Err(FineError::InvalidOption {
                name: "coverage",
                ..
            })
        ));
    }
    assert_eq!(greedy_selection(&[], 0, 0.9), Ok(vec![]));
}

/// Queries on a 16-pixel grid of a 1180×900 image, matched by a rounded affine map.
fn affine_scene() -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let mut queries = Vec::new();
    for y in (0..900).step_by(16) {
        for x in (0..1180).step_by(16) {
            queries.push([f64::from(x), f64::from(y)]);
        }
    }
    let coarse = queries
        .iter()
        .map(|q| {
            [
                (0.75 * q[0] + 0.1 * q[1] + 37.5).round_ties_even(),
                (-0.05 * q[0] + 0.9 * q[1] + 12.25).round_ties_even(),
            ]
        })
        .collect();
    (queries, coarse)
}

#[test]
fn plan_crops_matches_the_official_planner() {
    // Expected pairs printed by the official `select_pairs_of_crops` (NumPy 2.4) on the
    // same scene: windows 384×512, overlap 0.5, coverage 0.9, img2 1000×800.
    let expected = [
        (308, 192, 244, 139),
        (580, 510, 488, 416),
        (11, 481, 0, 416),
        (40, 20, 0, 0),
        (616, 59, 488, 0),
        (668, 344, 488, 256),
        (223, 516, 206, 416),
        (0, 172, 3, 131),
        (445, 0, 322, 0),
        (0, 344, 21, 290),
        (668, 0, 488, 0),
    ];
    let expected: Vec<CropPair> = expected
        .iter()
        .map(|&(a, b, c, d)| CropPair {
            img1: Window { x0: a, y0: b },
            img2: Window { x0: c, y0: d },
        })
        .collect();
    let (queries, coarse) = affine_scene();
    assert_eq!(queries.len(), 4218);
    let plan = plan_crops(
        &queries,
        &coarse,
        (1180, 900),
        (1000, 800),
        NET,
        &FineOptions::default(),
    )
    .expect("plan");
    assert_eq!(plan, expected);
}

#[test]
fn plan_crops_refuses_bad_inputs() {
    let q = vec![[10.0, 10.0]; 12];
    let opts = FineOptions::default();
    assert_eq!(
        plan_crops(&q, &q, (1000, 800), (500, 800), NET, &opts),
        Err(FineError::ImageSmallerThanWindow {
            image: 2,
            size: (500, 800),
            window: NET
        })
    );
    assert_eq!(
        plan_crops(&q, &q[..11], (1000, 800), (1000, 800), NET, &opts),
        Err(FineError::LengthMismatch {
            queries: 12,
            coarse: 11
        })
    );
    let mut bad = q.clone();
    bad[7] = [f64::NAN, 1.0];
    assert!(matches!(
        plan_crops(&q, &bad, (1000, 800), (1000, 800), NET, &opts),
        Err(FineError::BadCoordinate {
            what: "coarse",
            index: 7,
            ..
        })
    ));
    bad[7] = [1.0, f64::INFINITY];
    assert!(matches!(
        plan_crops(&bad, &q, (1000, 800), (1000, 800), NET, &opts),
        Err(FineError::BadCoordinate {
            what: "queries",
            index: 7,
            ..
        })
    ));
    assert_eq!(
        plan_crops(&q, &q, (1000, 800), (1000, 800), (0, 384), &opts),
        Err(FineError::EmptyWindow { window: (0, 384) })
    );
    // Fewer than 10 correspondences anywhere: no pair.
    assert_eq!(
        plan_crops(&q[..9], &q[..9], (1000, 800), (1000, 800), NET, &opts),
        Ok(vec![])
    );
}

/// A normalised-looking image whose planes hold x, y and the image id, so a fake model
/// can read where a crop came from.
fn coordinate_image(width: usize, height: usize, id: f32) -> PlanarImage {
    let plane = width * height;
    let mut data = vec![id; 3 * plane];
    for y in 0..height {
        for x in 0..width {
            data[y * width + x] = x as f32;
            data[plane + y * width + x] = y as f32;
        }
    }
    PlanarImage {
        width,
        height,
        data,
    }
}

#[test]
fn crop_cuts_all_planes_without_resizing() {
    let img = coordinate_image(40, 30, 7.0);
    let c = crop(&img, Window { x0: 5, y0: 9 }, (8, 6)).expect("inside");
    assert_eq!((c.width, c.height, c.data.len()), (8, 6, 144));
    assert_eq!(c.data[0], 5.0);
    assert_eq!(c.data[48], 9.0);
    // Plane x at crop pixel (7, 5) is 5 + 7; plane y there is 9 + 5.
    assert_eq!(c.data[47], 12.0);
    assert_eq!(c.data[48 + 47], 14.0);
    assert!(c.data[96..].iter().all(|&v| v == 7.0));
    assert!(matches!(
        crop(&img, Window { x0: 33, y0: 0 }, (8, 6)),
        Err(FineError::CropOutside { .. })
    ));
    assert!(matches!(
        crop(
            &img,
            Window {
                x0: usize::MAX,
                y0: 0
            },
            (8, 6)
        ),
        Err(FineError::CropOutside { .. })
    ));
    let broken = PlanarImage {
        width: 40,
        height: 30,
        data: vec![0.0; 10],
    };
    assert!(matches!(
        crop(&broken, Window { x0: 0, y0: 0 }, (8, 6)),
        Err(FineError::ImageData { actual: 10, .. })
    ));
}

/// Translation of the fake scene, in whole pixels.
const SHIFT: [f64; 2] = [37.0, -21.0];

/// Integer queries on a `step` grid of `size`, their coarse matches `q + SHIFT`.
fn shifted_scene(size: (usize, usize), step: usize) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let mut queries = Vec::new();
    for y in (0..size.1).step_by(step) {
        for x in (0..size.0).step_by(step) {
            queries.push([x as f64, y as f64]);
        }
    }
    let coarse = queries
        .iter()
        .map(|q| [q[0] + SHIFT[0], q[1] + SHIFT[1]])
        .collect();
    (queries, coarse)
}

/// Info a crop pair gives a query: higher nearer the first crop's centre.
fn centrality(local: [f64; 2], window: (usize, usize)) -> f32 {
    let dx = local[0] - window.0 as f64 / 2.0;
    let dy = local[1] - window.1 as f64 / 2.0;
    -((dx * dx + dy * dy) as f32)
}

/// A fake network: reads each crop's origin from its coordinate planes and predicts
/// `query + SHIFT`, normalised in the second crop.
fn translating_model(
    window: (usize, usize),
    calls: &mut Vec<(Window, Window, usize)>,
) -> impl FnMut(&PlanarImage, &PlanarImage, &[[f64; 2]]) -> Result<CropPrediction, String> + '_ {
    move |c1: &PlanarImage, c2: &PlanarImage, local: &[[f64; 2]]| {
        assert_eq!((c1.width, c1.height), window);
        assert_eq!((c2.width, c2.height), window);
        let plane = window.0 * window.1;
        let o1 = [f64::from(c1.data[0]), f64::from(c1.data[plane])];
        let o2 = [f64::from(c2.data[0]), f64::from(c2.data[plane])];
        assert_eq!((c1.data[2 * plane], c2.data[2 * plane]), (1.0, 2.0));
        calls.push((
            Window {
                x0: o1[0] as usize,
                y0: o1[1] as usize,
            },
            Window {
                x0: o2[0] as usize,
                y0: o2[1] as usize,
            },
            local.len(),
        ));
        let corr = local
            .iter()
            .map(|q| {
                [
                    ((q[0] + o1[0] + SHIFT[0] - o2[0]) / window.0 as f64) as f32,
                    ((q[1] + o1[1] + SHIFT[1] - o2[1]) / window.1 as f64) as f32,
                ]
            })
            .collect();
        let info = local.iter().map(|&q| centrality(q, window)).collect();
        Ok((corr, info))
    }
}

#[test]
fn coarse_to_fine_recovers_a_translation_and_keeps_the_most_central_crop() {
    let (size1, size2, window) = ((300, 220), (320, 240), (96, 64));
    let img1 = coordinate_image(size1.0, size1.1, 1.0);
    let img2 = coordinate_image(size2.0, size2.1, 2.0);
    let (queries, coarse) = shifted_scene(size1, 6);
    let opts = FineOptions::default();
    let plan = plan_crops(&queries, &coarse, size1, size2, window, &opts).expect("plan");
    assert!(!plan.is_empty());

    let mut calls = Vec::new();
    let mut model = translating_model(window, &mut calls);
    let fine =
        coarse_to_fine(&img1, &img2, &queries, &coarse, window, &opts, &mut model).expect("fine");
    drop(model);

    // The model saw exactly the planned crops, in order (none is empty here).
    let inside = |w: Window, q: [f64; 2]| {
        (w.x0 as f64) <= q[0]
            && q[0] < (w.x0 + window.0) as f64
            && (w.y0 as f64) <= q[1]
            && q[1] < (w.y0 + window.1) as f64
    };
    let expected_calls: Vec<(Window, Window, usize)> = plan
        .iter()
        .map(|p| {
            (
                p.img1,
                p.img2,
                queries.iter().filter(|&&q| inside(p.img1, q)).count(),
            )
        })
        .filter(|c| c.2 > 0)
        .collect();
    assert_eq!(calls, expected_calls);

    // Every query inside some first crop is refined once, and nothing else.
    let covered: Vec<usize> = (0..queries.len())
        .filter(|&i| plan.iter().any(|p| inside(p.img1, queries[i])))
        .collect();
    let mut got = fine.query_index.clone();
    got.sort_unstable();
    assert_eq!(got, covered);
    assert!(
        fine.queries.windows(2).all(|w| w[0][1] <= w[1][1]),
        "sorted by y"
    );
    for i in 0..fine.len() {
        let q = fine.queries[i];
        assert_eq!(q, queries[fine.query_index[i]]);
        let m = fine.matches[i];
        assert!((m[0] - q[0] - SHIFT[0]).abs() < 1e-3 && (m[1] - q[1] - SHIFT[1]).abs() < 1e-3);
        // The winner is the most central first crop (the first on ties).
        let best = plan
            .iter()
            .filter(|p| inside(p.img1, q))
            .map(|p| centrality([q[0] - p.img1.x0 as f64, q[1] - p.img1.y0 as f64], window))
            .fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(fine.info[i], best);
    }
}

#[test]
fn on_equal_confidence_the_first_crop_pair_wins() {
    let (size, window) = ((260, 190), (96, 64));
    let img1 = coordinate_image(size.0, size.1, 1.0);
    let img2 = coordinate_image(size.0, size.1, 2.0);
    let (queries, coarse) = shifted_scene(size, 5);
    let opts = FineOptions::default();
    let plan = plan_crops(&queries, &coarse, size, size, window, &opts).expect("plan");
    assert!(plan.len() > 1, "the test needs overlapping pairs");
    // Every pair gives info 1 and tags its matches with its own call number.
    let mut call = 0u16;
    let mut tagging =
        |_: &PlanarImage, _: &PlanarImage, l: &[[f64; 2]]| -> Result<CropPrediction, String> {
            call += 1;
            Ok((
                vec![[f32::from(call) / window.0 as f32, 0.0]; l.len()],
                vec![1.0; l.len()],
            ))
        };
    let fine =
        coarse_to_fine(&img1, &img2, &queries, &coarse, window, &opts, &mut tagging).expect("fine");
    let inside = |w: Window, q: [f64; 2]| {
        (w.x0 as f64) <= q[0]
            && q[0] < (w.x0 + window.0) as f64
            && (w.y0 as f64) <= q[1]
            && q[1] < (w.y0 + window.1) as f64
    };
    // Call numbers of the pairs that ran (pairs with no query inside are skipped).
    let mut ran = Vec::new();
    for p in &plan {
        if queries.iter().any(|&q| inside(p.img1, q)) {
            ran.push(*p);
        }
    }
    let mut overlapped = 0;
    for (q, m) in fine.queries.iter().zip(&fine.matches) {
        let first = ran
            .iter()
            .position(|p| inside(p.img1, *q))
            .expect("refined, so inside a pair");
        overlapped += usize::from(ran.iter().filter(|p| inside(p.img1, *q)).count() > 1);
        assert_eq!(
            *m,
            [
                (first + 1) as f64 + ran[first].img2.x0 as f64,
                ran[first].img2.y0 as f64
            ]
        );
    }
    assert!(
        overlapped > 0,
        "some query must be refined by several pairs"
    );
}

#[test]
fn coarse_to_fine_reports_model_and_shape_failures() {
    let (size, window) = ((200, 150), (96, 64));
    let img1 = coordinate_image(size.0, size.1, 1.0);
    let img2 = coordinate_image(size.0, size.1, 2.0);
    let (queries, coarse) = shifted_scene(size, 8);
    let opts = FineOptions::default();

    let mut failing = |_: &PlanarImage,
                       _: &PlanarImage,
                       _: &[[f64; 2]]|
     -> Result<CropPrediction, String> { Err("out of memory".to_owned()) };
    let err = coarse_to_fine(&img1, &img2, &queries, &coarse, window, &opts, &mut failing)
        .expect_err("fails");
    assert_eq!(
        err,
        CoarseToFineError::Model {
            pair: 0,
            error: "out of memory".to_owned()
        }
    );
    assert_eq!(err.to_string(), "crop pair 0: out of memory");

    let mut short =
        |_: &PlanarImage, _: &PlanarImage, q: &[[f64; 2]]| -> Result<CropPrediction, String> {
            Ok((vec![[0.5, 0.5]; q.len() - 1], vec![0.0; q.len()]))
        };
    assert!(matches!(
        coarse_to_fine(&img1, &img2, &queries, &coarse, window, &opts, &mut short),
        Err(CoarseToFineError::Fine(FineError::PredictionCount {
            pair: 0,
            ..
        }))
    ));

    let mut never =
        |_: &PlanarImage, _: &PlanarImage, _: &[[f64; 2]]| -> Result<CropPrediction, String> {
            panic!("no crop pair exists, so the model must not run")
        };
    assert_eq!(
        coarse_to_fine(
            &img1,
            &img2,
            &queries[..5],
            &coarse[..5],
            window,
            &opts,
            &mut never
        ),
        Err(CoarseToFineError::Fine(FineError::NoCropPair {
            queries: 5
        }))
    );
    let broken = PlanarImage {
        width: 200,
        height: 150,
        data: vec![0.0; 3],
    };
    assert!(matches!(
        coarse_to_fine(&img1, &broken, &queries, &coarse, window, &opts, &mut never),
        Err(CoarseToFineError::Fine(FineError::ImageData {
            image: 2,
            ..
        }))
    ));
}

/// Random scenes: integer queries anywhere near image 1, coarse matches near image 2.
/// Window, image sizes, queries, coarse matches and options of one random scene.
type Scene = (
    (usize, usize),
    (usize, usize),
    (usize, usize),
    Vec<[f64; 2]>,
    Vec<[f64; 2]>,
    FineOptions,
);

fn scene() -> impl Strategy<Value = Scene> {
    (
        (16usize..80, 16usize..60),
        (0usize..150, 0usize..120, 0usize..150, 0usize..120),
        0.0f64..0.8,
        0.05f64..=1.0,
    )
        .prop_flat_map(|(window, (e1x, e1y, e2x, e2y), overlap, coverage)| {
            let size1 = (window.0 + e1x, window.1 + e1y);
            let size2 = (window.0 + e2x, window.1 + e2y);
            let pts = prop::collection::vec(
                (
                    -10i32..(size1.0 as i32 + 10),
                    -10i32..(size1.1 as i32 + 10),
                    -10i32..(size2.0 as i32 + 10),
                    -10i32..(size2.1 as i32 + 10),
                ),
                0..300,
            );
            (
                Just((window, size1, size2, FineOptions { coverage, overlap })),
                pts,
            )
        })
        .prop_map(|((window, size1, size2, opts), pts)| {
            let q = pts
                .iter()
                .map(|p| [f64::from(p.0), f64::from(p.1)])
                .collect();
            let c = pts
                .iter()
                .map(|p| [f64::from(p.2), f64::from(p.3)])
                .collect();
            (window, size1, size2, q, c, opts)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn planned_windows_lie_inside_both_images((window, size1, size2, q, c, opts) in scene()) {
        let plan = plan_crops(&q, &c, size1, size2, window, &opts).expect("valid scene");
        for p in plan {
            prop_assert!(p.img1.x0 + window.0 <= size1.0 && p.img1.y0 + window.1 <= size1.1);
            prop_assert!(p.img2.x0 + window.0 <= size2.0 && p.img2.y0 + window.1 <= size2.1);
            let img1 = coordinate_image(size1.0, size1.1, 1.0);
            let cut = crop(&img1, p.img1, window).expect("planned crops are inside");
            prop_assert_eq!((cut.width, cut.height), window);
        }
    }

    #[test]
    fn a_lower_coverage_plans_a_prefix((window, size1, size2, q, c, opts) in scene(), low in 0.01f64..1.0) {
        // The greedy choices do not depend on the target, only where they stop.
        let low = FineOptions { coverage: low * opts.coverage, ..opts };
        let full = plan_crops(&q, &c, size1, size2, window, &opts).expect("valid scene");
        let part = plan_crops(&q, &c, size1, size2, window, &low).expect("valid scene");
        prop_assert!(part.len() <= full.len());
        prop_assert_eq!(&full[..part.len()], &part[..]);
    }

    #[test]
    fn refined_matches_are_input_queries_shifted((window, size1, _s2, q, _c, opts) in scene()) {
        let size2 = (size1.0 + 40, size1.1 + 40);
        let c: Vec<[f64; 2]> = q.iter().map(|p| [p[0] + SHIFT[0], p[1] + SHIFT[1]]).collect();
        let img1 = coordinate_image(size1.0, size1.1, 1.0);
        let img2 = coordinate_image(size2.0, size2.1, 2.0);
        let mut calls = Vec::new();
        let mut model = translating_model(window, &mut calls);
        match coarse_to_fine(&img1, &img2, &q, &c, window, &opts, &mut model) {
            Err(CoarseToFineError::Fine(FineError::NoCropPair { .. })) => {}
            Err(e) => prop_assert!(false, "unexpected error {e}"),
            Ok(fine) => {
                let mut seen = std::collections::HashSet::new();
                for i in 0..fine.len() {
                    let qi = fine.queries[i];
                    prop_assert_eq!(qi, q[fine.query_index[i]]);
                    prop_assert!(seen.insert((qi[0] as i64, qi[1] as i64)), "one row per query value");
                    let m = fine.matches[i];
                    prop_assert!((m[0] - qi[0] - SHIFT[0]).abs() < 1e-3);
                    prop_assert!((m[1] - qi[1] - SHIFT[1]).abs() < 1e-3);
                }
                prop_assert!(fine.queries.windows(2).all(|w| w[0][1] <= w[1][1]));
            }
        }
    }

    #[test]
    fn arbitrary_inputs_never_panic(
        size1 in (0usize..90, 0usize..90),
        size2 in (0usize..90, 0usize..90),
        window in (0usize..70, 0usize..70),
        pts in prop::collection::vec(
            prop::array::uniform4(prop_oneof![
                -1e30f64..1e30,
                -100.0f64..100.0,
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(-0.0),
            ]),
            0..40,
        ),
        drop_one in any::<bool>(),
        coverage in prop_oneof![-1.0f64..2.0, Just(f64::NAN)],
        overlap in prop_oneof![-1.0f64..1.5, Just(0.5), Just(0.999_999)],
    ) {
        let q: Vec<[f64; 2]> = pts.iter().map(|p| [p[0], p[1]]).collect();
        let mut c: Vec<[f64; 2]> = pts.iter().map(|p| [p[2], p[3]]).collect();
        if drop_one { c.pop(); }
        let opts = FineOptions { coverage, overlap };
        let _ = plan_crops(&q, &c, size1, size2, window, &opts);
        let img1 = coordinate_image(size1.0, size1.1, 1.0);
        let img2 = coordinate_image(size2.0, size2.1, 2.0);
        let mut model = |_: &PlanarImage, _: &PlanarImage, l: &[[f64; 2]]| -> Result<CropPrediction, String> {
            Ok((vec![[f32::NAN, 2.0]; l.len()], vec![f32::NAN; l.len()]))
        };
        let _ = coarse_to_fine(&img1, &img2, &q, &c, window, &opts, &mut model);
        let _ = crop(&img1, Window { x0: size2.0, y0: size2.1 }, window);
    }
}
