//! Parity of the PTv3 point encoder with the official fixtures: serialization (codes, orders
//! up to ties, curve rows, depths, offsets), pooling (inverses, grid and mean coordinates),
//! patch padding, the position cache, and every recorded feature tensor — for every cloud of
//! img2pcd, pcd2img and pcd2pcd, with and without shuffling.

use unicorrn_nn::{Loader, NoProbe, Probe};
use unicorrn_ptv3::{EncodedCloud, OrderSchedule, Positions, PtEncoder, PtScratch};
use unicorrn_tensor::{MatRef, Par};
use unicorrn_tests::parity::{Fixture, FixtureDir, ParityTable, assert_all_pass};

/// Collects every intermediate under its fixture name (`prefix.name`); the ViT parity uses it too.
pub(crate) struct Recorder {
    pub(crate) prefix: String,
    pub(crate) tensors: Vec<(String, Vec<f32>)>,
}

impl Probe for Recorder {
    fn record(&mut self, name: &str, tensor: MatRef<'_>) {
        self.tensors.push((
            format!("{}.{name}", self.prefix),
            tensor.to_mat().into_vec(),
        ));
    }
}

fn load_encoder(dir: &FixtureDir, config_file: &str) -> (PtEncoder, usize) {
    let config = dir.model_config(config_file);
    let pt = config.ptv3().expect("fixture config has a point encoder");
    let weights = dir.weights();
    let loader = Loader::new(&weights);
    let encoder =
        PtEncoder::load(&loader.root().at("pcd_encoder"), &pt).expect("consistent config");
    let report = loader
        .finish(&["pcd_encoder"])
        .expect("point encoder weights load cleanly");
    let blocks: usize = pt.depths.iter().sum();
    assert_eq!(
        report.loaded(),
        3 + 4 * (pt.stages() - 1) + 18 * blocks,
        "{report}"
    );
    (encoder, pt.stages())
}

fn widen(v: &[usize]) -> Vec<i64> {
    v.iter().map(|&x| x as i64).collect()
}

/// Our `serialized_order` equals the reference's up to the order of points with equal codes:
/// both are permutations and read the same code sequence.
fn orders_agree_up_to_ties(code: &[u64], ours: &[usize], reference: &[i64]) -> bool {
    let n = code.len();
    let mut seen = vec![false; n];
    for &r in reference {
        match usize::try_from(r).ok().and_then(|r| seen.get_mut(r)) {
            Some(s) if !*s => *s = true,
            _ => return false,
        }
    }
    ours.len() == n
        && reference.len() == n
        && ours
            .iter()
            .zip(reference)
            .all(|(&a, &b)| code[a] == code[b as usize])
}

pub(crate) fn compare_levels(
    table: &mut ParityTable,
    fx: &Fixture,
    prefix: &str,
    encoded: &EncodedCloud,
    blocks_with_k: &[(usize, String)],
) {
    let tag = |name: &str| format!("{}/{prefix}.{name}", fx.name());
    let last = encoded.levels.len() - 1;
    for (s, level) in encoded.levels.iter().enumerate() {
        let key = |name: &str| format!("{prefix}.stage{s}.{name}");
        let n = level.grid.len();
        let rows = level.serialization.rows();
        let code: Vec<i64> = rows
            .iter()
            .flat_map(|r| r.code().iter().map(|&c| c as i64))
            .collect();
        table.compare_exact(
            tag(&format!("stage{s}.serialized_code")),
            &code,
            &fx.i64(&key("serialized_code")),
        );
        let reference_order = fx.i64(&key("serialized_order"));
        for (r, row) in rows.iter().enumerate() {
            let ok = orders_agree_up_to_ties(
                row.code(),
                row.order(),
                &reference_order.data[r * n..(r + 1) * n],
            );
            let (a, b) = if ok {
                (vec![0], vec![0])
            } else {
                (vec![0], vec![1])
            };
            table.compare_exact(
                tag(&format!("stage{s}.serialized_order[{r}] (up to ties)")),
                &a,
                &unicorrn_tests::parity::Recorded {
                    shape: vec![1],
                    data: b,
                },
            );
        }
        table.compare_exact(
            tag(&format!("stage{s}.order_perm")),
            &widen(&level.order_perm()),
            &fx.i64(&key("order_perm")),
        );
        table.compare_exact(
            tag(&format!("stage{s}.serialized_depth")),
            &[i64::from(level.serialization.depth())],
            &fx.i64(&key("serialized_depth")),
        );
        table.compare_exact(
            tag(&format!("stage{s}.offset")),
            &widen(&level.offsets),
            &fx.i64(&key("offset")),
        );
        if s > 0 {
            let grid: Vec<i64> = level.grid.iter().flatten().map(|&v| i64::from(v)).collect();
            table.compare_exact(
                tag(&format!("stage{s}.grid_coord")),
                &grid,
                &fx.i64(&key("grid_coord")),
            );
            let coord: Vec<f32> = level.coord.iter().flatten().copied().collect();
            table.compare(
                tag(&format!("stage{s}.coord")),
                &coord,
                &fx.f32(&key("coord")),
            );
            table.compare_exact(
                tag(&format!("stage{s}.pooling_inverse")),
                &widen(level.pooling_inverse.as_deref().unwrap_or(&[])),
                &fx.i64(&key("pooling_inverse")),
            );
        }
        if fx.has(&key("pad")) {
            let patches = level.patches.as_ref().expect("the level ran attention");
            table.compare_exact(
                tag(&format!("stage{s}.pad")),
                &widen(patches.pad()),
                &fx.i64(&key("pad")),
            );
            table.compare_exact(
                tag(&format!("stage{s}.unpad")),
                &widen(patches.unpad()),
                &fx.i64(&key("unpad")),
            );
            table.compare_exact(
                tag(&format!("stage{s}.cu_seqlens")),
                &widen(patches.cu_seqlens()),
                &fx.i64(&key("cu_seqlens")),
            );
        }
        if s == last {
            for r in 0..4 {
                let cache_key = key(&format!("cache.pos_{r}"));
                if let Some(Positions::Grid(p)) = encoded.positions.get(s, r) {
                    let ours: Vec<i64> = p.iter().flatten().map(|&v| i64::from(v)).collect();
                    table.compare_exact(
                        tag(&format!("stage{s}.cache.pos_{r}")),
                        &ours,
                        &fx.i64(&cache_key),
                    );
                }
            }
        }
    }
    for (s, name) in blocks_with_k {
        let key = format!("{prefix}.{name}.attn.K");
        if fx.has(&key) {
            let k = encoded.levels[*s].patches.as_ref().map_or(0, |p| p.size());
            table.compare_exact(tag(&format!("{name}.attn.K")), &[k as i64], &fx.i64(&key));
        }
    }
}

#[test]
fn point_encoder_matches_the_official_fixtures() {
    let dir = FixtureDir::from_env();
    let mut table = ParityTable::new();
    let mut scratch = PtScratch::new();
    let mut clouds = 0;
    let mut features = 0;
    for (config_file, suffix) in [("config.json", ""), ("config_noshuffle.json", "_noshuffle")] {
        let (encoder, stages) = load_encoder(&dir, config_file);
        let blocks_with_k: Vec<(usize, String)> = (0..stages)
            .flat_map(|s| {
                (0..encoder.config().depths[s]).map(move |i| (s, format!("enc.enc{s}.block{i}")))
            })
            .collect();
        for direction in ["img2pcd", "pcd2img", "pcd2pcd"] {
            let Some(fx) = dir.direction(&format!("{direction}{suffix}")) else {
                continue;
            };
            for side in ["src", "tgt"] {
                if !fx.has(&format!("input.{side}_points")) {
                    continue;
                }
                let prefix = format!("pcd_{side}");
                let mut rec = Recorder {
                    prefix: prefix.clone(),
                    tensors: Vec::new(),
                };
                let encoded = encoder
                    .forward(
                        &fx.cloud(side),
                        &fx.schedule(&prefix, stages),
                        &mut scratch,
                        Par::Seq,
                        &mut rec,
                    )
                    .unwrap();
                for (name, ours) in &rec.tensors {
                    if fx.has(name) {
                        table.compare(format!("{}/{name}", fx.name()), ours, &fx.f32(name));
                        features += 1;
                    }
                }
                compare_levels(&mut table, &fx, &prefix, &encoded, &blocks_with_k);
                clouds += 1;
            }
        }
    }
    assert_eq!(clouds, 8, "expected 4 clouds with and 4 without shuffling");
    assert!(
        features >= 8 + 3 * 10,
        "only {features} feature tensors compared"
    );
    assert_all_pass(&table);
}

#[test]
fn two_threads_and_repeated_runs_agree() {
    let dir = FixtureDir::from_env();
    let (encoder, _) = load_encoder(&dir, "config.json");
    let fx = dir.direction("pcd2pcd").expect("pcd2pcd fixture");
    let b = fx.cloud("tgt");
    let schedule = OrderSchedule::Seeded(11);
    let mut s = PtScratch::new();
    let run = |s: &mut PtScratch, par| {
        encoder
            .forward(&b, &schedule, s, par, &mut NoProbe)
            .unwrap()
            .levels
            .last()
            .unwrap()
            .feat
            .clone()
    };
    let first = run(&mut s, Par::Seq);
    let again = run(&mut s, Par::Seq);
    assert_eq!(
        first, again,
        "same input and seed must give the same output"
    );
    let threaded = run(&mut s, Par::threads(2));
    let diff = first
        .data()
        .iter()
        .zip(threaded.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(diff < 1e-4, "threads changed the output by {diff}");
}
