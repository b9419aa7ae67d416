//! The model with bf16 Linear layers (`LoadOptions { precision: Bf16 }`) on the tiny fixture
//! set: every direction agrees with the f32 forward within a stated bf16 bound, on every
//! bf16 backend this CPU has (each forced through `LoadOptions::bf16_backend`), the backends
//! agree with each other, and an f32 `load_with` is `load`, bit for bit.

use unicorrn_model::{
    Bf16Backend, Correspondences, ForwardOptions, LoadOptions, Precision, UniCorrn,
};
use unicorrn_nn::NoProbe;
use unicorrn_tensor::Par;
use unicorrn_tests::parity::{DIRECTIONS, Fixture, FixtureDir};

/// Bounds of a bf16 forward against the f32 one on the tiny fixtures (the figures each run
/// prints; see the bounds' derivation at `BOUNDS`).
struct Bound {
    /// Largest match distance: network pixels (image target) or normalised units (cloud).
    corr_max: f64,
    /// Mean match distance.
    corr_mean: f64,
    /// Largest |Δ info|.
    info_max: f64,
}

/// About 3× what the three backends measure on this fixture set (AMX, AVX512-BF16 and
/// portable alike: img2img max 0.25 px, mean 0.11 px of the 128×96 network image; cloud
/// targets max 0.008, mean 0.0035 normalised units; |Δ info| ≤ 0.0037), so that a run-to-run
/// change of summation order never trips them but a wrong product (a transposed tap, an
/// unrounded bias, a skipped layer) does: those move the matches by whole cells.
const BOUNDS: [(&str, Bound); 4] = [
    (
        "img2img",
        Bound {
            corr_max: 0.75,
            corr_mean: 0.35,
            info_max: 0.015,
        },
    ),
    (
        "img2pcd",
        Bound {
            corr_max: 0.025,
            corr_mean: 0.012,
            info_max: 0.015,
        },
    ),
    (
        "pcd2img",
        Bound {
            corr_max: 0.75,
            corr_mean: 0.35,
            info_max: 0.015,
        },
    ),
    (
        "pcd2pcd",
        Bound {
            corr_max: 0.025,
            corr_mean: 0.012,
            info_max: 0.015,
        },
    ),
];

fn options() -> ForwardOptions {
    ForwardOptions {
        par: Par::threads(2),
        ..ForwardOptions::default()
    }
}

fn forward(model: &UniCorrn, fx: &Fixture) -> Correspondences {
    let (src, tgt) = (fx.side("src"), fx.side("tgt"));
    let queries = fx.mat("input.query_pos");
    model
        .forward(
            src.input(),
            tgt.input(),
            queries.as_ref(),
            &options(),
            &mut NoProbe,
        )
        .unwrap_or_else(|e| panic!("{}: {e}", fx.name()))
}

/// (max, mean) match distance and max |Δ info| of `got` against `want`; an image target's
/// normalised coordinates are scaled to `image` (width, height) pixels.
fn deviation(
    got: &Correspondences,
    want: &Correspondences,
    image: (usize, usize),
) -> (f64, f64, f64) {
    assert_eq!(got.corr.rows(), want.corr.rows());
    assert_eq!(got.corr.cols(), want.corr.cols());
    let scale: Vec<f64> = if want.corr.cols() == 2 {
        vec![image.0 as f64, image.1 as f64]
    } else {
        vec![1.0; 3]
    };
    let d: Vec<f64> = (0..want.corr.rows())
        .map(|i| {
            let s: f64 = got
                .corr
                .row(i)
                .iter()
                .zip(want.corr.row(i))
                .zip(&scale)
                .map(|((&a, &b), k)| ((f64::from(a) - f64::from(b)) * k).powi(2))
                .sum();
            s.sqrt()
        })
        .collect();
    let info = got
        .info
        .iter()
        .zip(&want.info)
        .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
        .fold(0.0, f64::max);
    let max = d.iter().copied().fold(0.0, f64::max);
    assert!(
        max.is_finite() && info.is_finite(),
        "non-finite bf16 output"
    );
    (max, d.iter().sum::<f64>() / d.len().max(1) as f64, info)
}

#[test]
fn bf16_model_agrees_with_f32_on_every_backend() {
    let dir = FixtureDir::from_env();
    let cfg = dir.model_config("config.json");
    let weights = dir.weights();
    let image = cfg.image_size().expect("image size");
    let (f32_model, _) = UniCorrn::load(&cfg, &weights).expect("f32 load");
    assert_eq!(f32_model.precision(), Precision::F32);
    let fixtures = dir.directions(&DIRECTIONS);
    let reference: Vec<Correspondences> =
        fixtures.iter().map(|fx| forward(&f32_model, fx)).collect();

    let backends: Vec<Bf16Backend> = Bf16Backend::ALL
        .into_iter()
        .filter(|b| b.is_supported())
        .collect();
    assert!(backends.contains(&Bf16Backend::Portable));
    let mut first: Option<Vec<Correspondences>> = None;
    for &backend in &backends {
        let options = LoadOptions {
            precision: Precision::Bf16,
            bf16_backend: Some(backend),
        };
        let (model, report) = UniCorrn::load_with(&cfg, &weights, &options).expect("bf16 load");
        assert!(report.problems.is_empty(), "{report}");
        assert_eq!(
            (model.precision(), model.bf16_backend()),
            (Precision::Bf16, Some(backend))
        );
        let outputs: Vec<Correspondences> = fixtures.iter().map(|fx| forward(&model, fx)).collect();
        for ((name, bound), (got, want)) in BOUNDS.iter().zip(outputs.iter().zip(&reference)) {
            let (max, mean, info) = deviation(got, want, image);
            println!("{backend} {name}: corr max {max:.4} mean {mean:.4}, |Δ info| max {info:.4}");
            assert!(
                max <= bound.corr_max && mean <= bound.corr_mean && info <= bound.info_max,
                "{backend} {name}: bf16 off f32 by corr max {max} mean {mean}, info {info}"
            );
            assert!(max > 0.0, "{backend} {name}: the bf16 path must have run");
        }
        // Backends differ only in the f32 summation order of each product, but a last-bit
        // difference can flip the bf16 rounding of the next layer's input, so they differ by
        // about half the bf16 error itself (measured: 0.13 px, 0.004 units, 0.003 info).
        match &first {
            None => first = Some(outputs),
            Some(base) => {
                for ((name, _), (got, want)) in BOUNDS.iter().zip(outputs.iter().zip(base)) {
                    let (max, _, info) = deviation(got, want, image);
                    println!(
                        "{backend} vs {}: {name} corr max {max:.2e}, info {info:.2e}",
                        backends[0]
                    );
                    let limit = if got.corr.cols() == 2 { 0.4 } else { 0.012 };
                    assert!(
                        max <= limit && info <= 0.01,
                        "{backend} {name}: {max} {info}"
                    );
                }
            }
        }
    }
    // The bf16 loads released the pages of every packed weight of the (memory-mapped)
    // checkpoint that the f32 model still borrows: they fault back in, unchanged.
    for (fx, want) in fixtures.iter().zip(&reference) {
        let again = forward(&f32_model, fx);
        assert_eq!(
            (&again.corr, &again.info),
            (&want.corr, &want.info),
            "{}",
            fx.name()
        );
    }
}

#[test]
fn an_f32_load_with_options_is_the_plain_load() {
    let dir = FixtureDir::from_env();
    let cfg = dir.model_config("config.json");
    let weights = dir.weights();
    let (plain, _) = UniCorrn::load(&cfg, &weights).expect("load");
    let (with, _) =
        UniCorrn::load_with(&cfg, &weights, &LoadOptions::default()).expect("load_with");
    assert_eq!(with.bf16_backend(), None);
    for d in DIRECTIONS {
        let fx = dir.direction(d).expect("fixture");
        let (a, b) = (forward(&plain, &fx), forward(&with, &fx));
        assert_eq!(a.corr, b.corr, "{d}");
        assert_eq!(a.info, b.info, "{d}");
    }
}
