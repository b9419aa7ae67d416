//! A caller-owned `Workspace` reused across forwards — every direction in turn, with one
//! and two threads, f32 and bf16 — gives exactly what a fresh one gives: no buffer leaks
//! stale values into the next forward. The model's own kept workspace does the same.

use unicorrn_model::{
    Correspondences, ForwardOptions, LoadOptions, ModelConfig, Precision, UniCorrn, Workspace,
};
use unicorrn_nn::NoProbe;
use unicorrn_tensor::Par;
use unicorrn_tests::parity::{DIRECTIONS, Fixture, FixtureDir};

fn run(model: &UniCorrn, ws: Option<&mut Workspace>, fx: &Fixture, par: Par) -> Correspondences {
    let (src, tgt) = (fx.side("src"), fx.side("tgt"));
    let queries = fx.mat("input.query_pos");
    let options = ForwardOptions {
        par,
        ..ForwardOptions::default()
    };
    let (s, t, q) = (src.input(), tgt.input(), queries.as_ref());
    match ws {
        Some(ws) => model
            .forward_in(ws, s, t, q, &options, &mut NoProbe)
            .map(|(c, _)| c),
        None => model.forward(s, t, q, &options, &mut NoProbe),
    }
    .unwrap_or_else(|e| panic!("{}: {e}", fx.name()))
}

#[test]
fn a_reused_workspace_changes_no_result() {
    let dir = FixtureDir::from_env();
    let text = std::fs::read_to_string(dir.path().join("config.json")).expect("fixture config");
    let cfg = ModelConfig::from_json(&text).expect("fixture config parses");
    let weights = dir.weights();
    let fixtures = dir.directions(&DIRECTIONS);
    for precision in [Precision::F32, Precision::Bf16] {
        let options = LoadOptions::with_precision(precision);
        let (model, _) = UniCorrn::load_with(&cfg, &weights, &options).expect("load");
        for par in [Par::Seq, Par::threads(2)] {
            let fresh: Vec<Correspondences> = fixtures
                .iter()
                .map(|fx| run(&model, Some(&mut Workspace::new()), fx, par))
                .collect();
            let mut ws = Workspace::new();
            // Twice round the four directions: each forward meets buffers sized and filled
            // by another direction.
            for round in 0..2 {
                for (fx, want) in fixtures.iter().zip(&fresh) {
                    let got = run(&model, Some(&mut ws), fx, par);
                    assert_eq!(
                        (&got.corr, &got.info),
                        (&want.corr, &want.info),
                        "{precision:?} {par:?} round {round}: {}",
                        fx.name()
                    );
                    let kept = run(&model, None, fx, par);
                    assert_eq!((&kept.corr, &kept.info), (&want.corr, &want.info));
                }
            }
            model.release_workspace();
            let again = run(&model, None, &fixtures[0], par);
            assert_eq!((&again.corr, &again.info), (&fresh[0].corr, &fresh[0].info));
        }
    }
}
