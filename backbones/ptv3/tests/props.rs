//! Property tests of the PTv3 encoder: the sparse convolution against brute force, the
//! encoder's equivariance to point order, pooling clusters, refusals of bad input.

use proptest::prelude::*;

use unicorrn_nn::{Bf16Backend, Loader, MemoryWeights, NoProbe, Param, Precision};
use unicorrn_ptv3::{
    ConvSpec, NeighbourMap, OrderSchedule, PointBatch, PtConfig, PtEncoder, PtScratch, SparseConv3d,
};
use unicorrn_tensor::{Mat, Par};

/// Deterministic values in [-1, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

fn conv(kernel: usize, cin: usize, cout: usize, seed: u64) -> (SparseConv3d, Vec<f32>, Vec<f32>) {
    let w = values(cout * kernel.pow(3) * cin, seed);
    let b = values(cout, seed + 1);
    let c = SparseConv3d::from_params(
        Param::owned(vec![cout, kernel, kernel, kernel, cin], w.clone()).expect("shape"),
        Some(Param::owned(vec![cout], b.clone()).expect("shape")),
    )
    .expect("KRSC weight");
    (c, w, b)
}

/// The spec's formula, by brute force over all points: `out_i = b + Σ_taps W_t f_j` over the
/// points `j` of the same cloud at `g_i + d_t`, with spconv-CPU's duplicate rule (for unique
/// voxels: the dense convolution restricted to active sites).
#[allow(clippy::too_many_arguments, reason = "a test oracle")]
fn brute_force(
    grid: &[[i32; 3]],
    batch: &[usize],
    feat: &[f32],
    w: &[f32],
    b: &[f32],
    kernel: usize,
    cin: usize,
    cout: usize,
) -> Vec<f32> {
    let n = grid.len();
    let r = (kernel / 2) as i32;
    let volume = kernel.pow(3);
    let centre = volume / 2;
    let at = |v: [i32; 3], cloud: usize| -> Vec<usize> {
        (0..n)
            .filter(|&j| grid[j] == v && batch[j] == cloud)
            .collect()
    };
    let mut out = vec![0.0f64; n * cout];
    for i in 0..n {
        let is_rep = at(grid[i], batch[i])[0] == i;
        for o in 0..cout {
            out[i * cout + o] = f64::from(b[o]);
        }
        for t in 0..volume {
            let d = [
                (t / (kernel * kernel)) as i32 - r,
                ((t / kernel) % kernel) as i32 - r,
                (t % kernel) as i32 - r,
            ];
            let v = [grid[i][0] + d[0], grid[i][1] + d[1], grid[i][2] + d[2]];
            let members = at(v, batch[i]);
            let sources: Vec<usize> = if t == centre {
                vec![i]
            } else if t > centre {
                members.into_iter().take(1).collect()
            } else if is_rep {
                members
            } else {
                vec![]
            };
            for j in sources {
                for o in 0..cout {
                    let mut acc = 0.0f64;
                    for c in 0..cin {
                        acc +=
                            f64::from(w[(o * volume + t) * cin + c]) * f64::from(feat[j * cin + c]);
                    }
                    out[i * cout + o] += acc;
                }
            }
        }
    }
    out.into_iter().map(|v| v as f32).collect()
}

fn sparse_grid(max_points: usize, extent: i32) -> impl Strategy<Value = Vec<[i32; 3]>> {
    prop::collection::vec(prop::array::uniform3(0..extent), 2..max_points)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// On unique voxels the sparse convolution is the dense 3D convolution read at the
    /// active sites; with duplicates it follows spconv-CPU's rule.
    #[test]
    fn sparse_conv_equals_brute_force(
        grid in sparse_grid(40, 5),
        kernel in prop::sample::select(vec![1usize, 3, 5]),
        split in 0usize..40,
        dedup in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let mut grid = grid;
        if dedup {
            let mut seen = std::collections::HashSet::new();
            grid.retain(|g| seen.insert(*g));
        }
        prop_assume!(grid.len() >= 2);
        let n = grid.len();
        let split = split % n;
        let offsets = if split == 0 { vec![n] } else { vec![split, n] };
        let batch: Vec<usize> = (0..n).map(|i| usize::from(split != 0 && i >= split)).collect();
        let (cin, cout) = (3, 4);
        let (c, w, b) = conv(kernel, cin, cout, seed);
        let feat = values(n * cin, seed ^ 0xABCD);
        let map = NeighbourMap::build(&grid, &offsets, kernel).unwrap();
        let mut out = Mat::zeros(n, cout);
        c.forward(
            Mat::from_vec(feat.clone(), n, cin).unwrap().as_ref(),
            &map,
            out.as_mut(),
            &mut Default::default(),
            Par::Seq,
        ).unwrap();
        let want = brute_force(&grid, &batch, &feat, &w, &b, kernel, cin, cout);
        let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        for (got, want) in out.data().iter().zip(&want) {
            prop_assert!((got - want).abs() <= 1e-5 * scale * kernel.pow(3) as f32,
                "{got} vs {want}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// A bf16 convolution (every tap packed, the gather and scatter-add in f32) is within
    /// the bf16 bound of the brute-force f32 result on every backend: each product moves
    /// by at most `2⁻⁷ + 2⁻¹⁶` of `|w x|` (both inputs rounded), plus f32 summation.
    #[test]
    fn bf16_sparse_conv_is_within_the_bf16_bound(
        grid in sparse_grid(40, 5),
        kernel in prop::sample::select(vec![1usize, 3]),
        seed in any::<u64>(),
    ) {
        let n = grid.len();
        let (cin, cout) = (5, 6);
        let (c, w, b) = conv(kernel, cin, cout, seed);
        let feat = values(n * cin, seed ^ 0xABCD);
        let map = NeighbourMap::build(&grid, &[n], kernel).unwrap();
        let batch = vec![0; n];
        let want = brute_force(&grid, &batch, &feat, &w, &b, kernel, cin, cout);
        let abs = |v: &[f32]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
        let magnitude = brute_force(&grid, &batch, &abs(&feat), &abs(&w), &abs(&b), kernel, cin, cout);
        let x = Mat::from_vec(feat.clone(), n, cin).unwrap();
        for backend in Bf16Backend::ALL.into_iter().filter(|b| b.is_supported()) {
            let bf16 = c.clone().into_bf16(backend).unwrap();
            prop_assert_eq!(bf16.precision(), Precision::Bf16);
            let mut out = Mat::zeros(n, cout);
            bf16.forward(x.as_ref(), &map, out.as_mut(), &mut Default::default(), Par::threads(2)).unwrap();
            let terms = (kernel.pow(3) * cin + 2) as f32;
            for ((got, want), m) in out.data().iter().zip(&want).zip(&magnitude) {
                let bound = (2f32.powi(-7) + 2f32.powi(-16) + terms * 2f32.powi(-23)) * m * 1.05 + 1e-6;
                prop_assert!((got - want).abs() <= bound, "{backend}: {got} vs {want} (bound {bound})");
            }
        }
    }
}

#[test]
fn a_bf16_load_packs_the_sparse_conv_and_keeps_the_stem_f32() {
    let (cin, cout, kernel) = (4, 8, 3usize);
    let mut weights = MemoryWeights::new();
    let w = values(cout * kernel.pow(3) * cin, 3);
    let shape = vec![cout, kernel, kernel, kernel, cin];
    weights.insert(
        "conv.weight",
        Param::owned(shape.clone(), w.clone()).unwrap(),
    );
    weights.insert(
        "conv.bias",
        Param::owned(vec![cout], values(cout, 4)).unwrap(),
    );
    weights.insert("stem.weight", Param::owned(shape, w).unwrap());
    let loader = Loader::bf16(&weights, Bf16Backend::Portable);
    let spec = |bias| ConvSpec {
        in_channels: cin,
        out_channels: cout,
        kernel,
        bias,
    };
    let conv = SparseConv3d::load(&loader.root().at("conv"), spec(true));
    let stem = SparseConv3d::load_f32(&loader.root().at("stem"), spec(false));
    loader.finish(&[]).unwrap();
    assert_eq!(conv.precision(), Precision::Bf16);
    assert_eq!(stem.precision(), Precision::F32);
    let f32_conv = {
        let loader = Loader::new(&weights);
        let c = SparseConv3d::load(&loader.root().at("conv"), spec(true));
        let _ = SparseConv3d::load(&loader.root().at("stem"), spec(false));
        loader.finish(&[]).unwrap();
        c
    };
    assert_eq!(f32_conv.precision(), Precision::F32);
    let grid: Vec<[i32; 3]> = (0..30).map(|i| [i % 4, (i / 4) % 3, i / 12]).collect();
    let map = NeighbourMap::build(&grid, &[30], kernel).unwrap();
    let x = Mat::from_vec(values(30 * cin, 9), 30, cin).unwrap();
    let run = |c: &SparseConv3d| {
        let mut out = Mat::zeros(30, cout);
        c.forward(
            x.as_ref(),
            &map,
            out.as_mut(),
            &mut Default::default(),
            Par::Seq,
        )
        .unwrap();
        out
    };
    let (a, b) = (run(&conv), run(&f32_conv));
    assert_ne!(a, b, "the bf16 taps must have run");
    for (p, q) in a.data().iter().zip(b.data()) {
        assert!((p - q).abs() <= 0.05 * (1.0 + q.abs()), "{p} vs {q}");
    }
}

/// A small config: 3 stages, widths 16/16/32, head width 16, patches smaller than the clouds.
fn tiny_config() -> PtConfig {
    PtConfig {
        in_channels: 3,
        depths: vec![1, 2, 1],
        channels: vec![16, 16, 32],
        heads: vec![1, 1, 2],
        patch_sizes: vec![16, 16, 8],
        mlp_ratio: 2.0,
        qkv_bias: true,
        shuffle_orders: true,
        strides: vec![2, 2],
        down_norm: unicorrn_ptv3::DownNorm::Layer,
    }
}

fn shapes(c: &PtConfig) -> Vec<(String, Vec<usize>)> {
    let mut s = vec![
        (
            "pcd_encoder.embedding.stem.conv.weight".to_owned(),
            vec![c.channels[0], 5, 5, 5, c.in_channels],
        ),
        (
            "pcd_encoder.embedding.stem.norm.weight".into(),
            vec![c.channels[0]],
        ),
        (
            "pcd_encoder.embedding.stem.norm.bias".into(),
            vec![c.channels[0]],
        ),
    ];
    for st in 0..c.stages() {
        let w = c.channels[st];
        let p = format!("pcd_encoder.enc.enc{st}");
        if st > 0 {
            s.push((format!("{p}.down.proj.weight"), vec![w, c.channels[st - 1]]));
            s.push((format!("{p}.down.proj.bias"), vec![w]));
            s.push((format!("{p}.down.norm.0.weight"), vec![w]));
            s.push((format!("{p}.down.norm.0.bias"), vec![w]));
        }
        let h = c.mlp_hidden(st);
        for i in 0..c.depths[st] {
            let b = format!("{p}.block{i}");
            for (name, shape) in [
                ("cpe.0.weight", vec![w, 3, 3, 3, w]),
                ("cpe.0.bias", vec![w]),
                ("cpe.1.weight", vec![w, w]),
                ("cpe.1.bias", vec![w]),
                ("cpe.2.weight", vec![w]),
                ("cpe.2.bias", vec![w]),
                ("norm1.0.weight", vec![w]),
                ("norm1.0.bias", vec![w]),
                ("attn.qkv.weight", vec![3 * w, w]),
                ("attn.qkv.bias", vec![3 * w]),
                ("attn.proj.weight", vec![w, w]),
                ("attn.proj.bias", vec![w]),
                ("norm2.0.weight", vec![w]),
                ("norm2.0.bias", vec![w]),
                ("mlp.0.fc1.weight", vec![h, w]),
                ("mlp.0.fc1.bias", vec![h]),
                ("mlp.0.fc2.weight", vec![w, h]),
                ("mlp.0.fc2.bias", vec![w]),
            ] {
                s.push((format!("{b}.{name}"), shape));
            }
        }
    }
    s
}

fn encoder() -> PtEncoder {
    let c = tiny_config();
    let weights = MemoryWeights::random(&shapes(&c), 3);
    let loader = Loader::new(&weights);
    let e = PtEncoder::load(&loader.root().at("pcd_encoder"), &c).expect("consistent config");
    loader
        .finish(&["pcd_encoder"])
        .expect("the shapes are the model's");
    e
}

/// Unique voxels of two clouds; coordinates = grid · 0.1 + jitter.
fn clouds() -> impl Strategy<Value = (Vec<[i32; 3]>, usize)> {
    (
        prop::collection::hash_set(prop::array::uniform3(0..8i32), 40..90),
        prop::collection::hash_set(prop::array::uniform3(0..8i32), 30..60),
    )
        .prop_map(|(a, b)| {
            let n = a.len();
            let mut g: Vec<[i32; 3]> = a.into_iter().collect();
            g.sort_unstable();
            let mut h: Vec<[i32; 3]> = b.into_iter().collect();
            h.sort_unstable();
            g.extend(h);
            (g, n)
        })
}

fn make_batch(grid: &[[i32; 3]], split: usize) -> PointBatch {
    let jitter = values(grid.len() * 3, 5);
    let coord = grid
        .iter()
        .enumerate()
        .map(|(i, g)| [0, 1, 2].map(|a| g[a] as f32 * 0.1 + 0.01 * jitter[3 * i + a]))
        .collect();
    PointBatch::from_points(coord, grid.to_vec(), vec![split, grid.len()]).expect("valid clouds")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(6))]

    /// With a fixed order schedule, permuting the input points (within each cloud) permutes
    /// level 0's features the same way and leaves the pooled levels unchanged (their points
    /// are numbered along the curves, not by input index).
    #[test]
    fn permuting_points_permutes_the_output((grid, split) in clouds(), seed in any::<u64>()) {
        let e = encoder();
        let schedule = OrderSchedule::Seeded(seed);
        let n = grid.len();
        // A permutation within each cloud: reverse cloud 0, rotate cloud 1.
        let mut perm: Vec<usize> = (0..split).rev().collect();
        perm.extend((split..n).map(|i| split + (i - split + 7) % (n - split)));
        let permuted: Vec<[i32; 3]> = perm.iter().map(|&p| grid[p]).collect();
        let a = make_batch(&grid, split);
        let coord_b: Vec<[f32; 3]> = perm.iter().map(|&p| a.coord()[p]).collect();
        let b = PointBatch::from_points(coord_b, permuted, vec![split, n]).unwrap();
        let mut s = PtScratch::new();
        let out_a = e.forward(&a, &schedule, &mut s, Par::Seq, &mut NoProbe).unwrap();
        let out_b = e.forward(&b, &schedule, &mut s, Par::Seq, &mut NoProbe).unwrap();
        let (fa, fb) = (&out_a.levels[0].feat, &out_b.levels[0].feat);
        for (i, &p) in perm.iter().enumerate() {
            for (x, y) in fb.row(i).iter().zip(fa.row(p)) {
                prop_assert!((x - y).abs() <= 1e-4 * x.abs().max(1.0), "level 0: {x} vs {y}");
            }
        }
        for (la, lb) in out_a.levels.iter().zip(&out_b.levels).skip(1) {
            prop_assert_eq!(&la.grid, &lb.grid);
            for (x, y) in la.feat.data().iter().zip(lb.feat.data()) {
                prop_assert!((x - y).abs() <= 1e-4 * x.abs().max(1.0), "pooled: {x} vs {y}");
            }
        }
    }

    /// Pooling clusters exactly the points of one cloud that share `grid >> 1`, and the
    /// coarse grid is that shared value.
    #[test]
    fn pooling_clusters_points_sharing_the_coarse_voxel((grid, split) in clouds(), seed in any::<u64>()) {
        let e = encoder();
        let out = e
            .forward(&make_batch(&grid, split), &OrderSchedule::Seeded(seed), &mut PtScratch::new(), Par::Seq, &mut NoProbe)
            .unwrap();
        for s in 1..out.levels.len() {
            let (fine, coarse) = (&out.levels[s - 1], &out.levels[s]);
            let inverse = coarse.pooling_inverse.as_ref().unwrap();
            let cloud = |offsets: &[usize], i: usize| offsets.iter().position(|&o| i < o).unwrap();
            for p in 0..fine.grid.len() {
                let key = |q: usize| (cloud(&fine.offsets, q), fine.grid[q].map(|v| v >> 1));
                prop_assert_eq!(coarse.grid[inverse[p]], fine.grid[p].map(|v| v >> 1));
                prop_assert_eq!(cloud(&coarse.offsets, inverse[p]), cloud(&fine.offsets, p));
                for q in 0..p {
                    prop_assert_eq!(inverse[p] == inverse[q], key(p) == key(q));
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Arbitrary (often invalid) batches: construction either refuses by name or gives a batch
    /// the encoder runs on without panicking.
    #[test]
    fn arbitrary_batches_never_panic(
        grid in prop::collection::vec(prop::array::uniform3(-2i32..70_000), 0..12),
        cuts in prop::collection::vec(0usize..14, 0..3),
        nan in prop::option::of(0usize..36),
    ) {
        let n = grid.len();
        let mut coord: Vec<[f32; 3]> = grid.iter().map(|g| g.map(|v| v as f32 * 0.01)).collect();
        if let Some(k) = nan.filter(|&k| k < 3 * n) {
            coord[k / 3][k % 3] = f32::NAN;
        }
        let mut offsets = cuts;
        offsets.sort_unstable();
        offsets.push(n);
        if let Ok(batch) = PointBatch::from_points(coord, grid.iter().map(|g| g.map(|v| v % 40)).collect(), offsets) {
            let out = encoder().forward(&batch, &OrderSchedule::Seeded(1), &mut PtScratch::new(), Par::Seq, &mut NoProbe);
            prop_assert!(out.is_ok(), "{out:?}");
        }
        let _ = PointBatch::from_points(vec![[0.0; 3]; n], grid, vec![n]);
    }
}

#[test]
fn seeded_runs_repeat_bit_for_bit_and_bad_schedules_are_named() {
    let e = encoder();
    let grid: Vec<[i32; 3]> = (0..60).map(|i| [i % 5, (i / 5) % 4, i / 20]).collect();
    let batch = make_batch(&grid, 35);
    let mut s = PtScratch::new();
    let run = |s: &mut PtScratch, schedule| {
        e.forward(&batch, &schedule, s, Par::Seq, &mut NoProbe)
            .map(|o| o.levels.last().unwrap().feat.clone())
    };
    let a = run(&mut s, OrderSchedule::Seeded(3)).unwrap();
    assert_eq!(a, run(&mut s, OrderSchedule::Seeded(3)).unwrap());
    assert!(run(&mut s, OrderSchedule::Explicit(vec![[0, 1, 2, 3]])).is_err());
    assert!(run(&mut s, OrderSchedule::Explicit(vec![[0, 1, 2, 2]; 3])).is_err());
    assert!(run(&mut s, OrderSchedule::identity(3)).is_ok());
    // Features of the wrong width are refused, not a panic.
    let wrong = PointBatch::new(
        batch.coord().to_vec(),
        grid.clone(),
        vec![35, 60],
        Mat::zeros(60, 4),
    )
    .unwrap();
    assert!(
        e.forward(
            &wrong,
            &OrderSchedule::Seeded(0),
            &mut s,
            Par::Seq,
            &mut NoProbe
        )
        .is_err()
    );
}

/// `REPLACE_BN_NORM: False` (the stage-1 release config): the stem's and poolings' norms
/// are `BatchNorm1d` in eval mode. The strict load takes their running statistics (and
/// lets the int64 `num_batches_tracked` pass), a LayerNorm build refuses them as unused,
/// and the stem computes `GELU((x − mean) / sqrt(var + 1e-3) · w + b)` of its convolution.
#[test]
fn the_batch_norm_build_loads_running_statistics_and_normalises_with_them() {
    let mut c = tiny_config();
    c.down_norm = unicorrn_ptv3::DownNorm::Batch;
    let mut weights = MemoryWeights::random(&shapes(&c), 3);
    let mut norms = vec![("pcd_encoder.embedding.stem.norm".to_owned(), c.channels[0])];
    for st in 1..c.stages() {
        norms.push((
            format!("pcd_encoder.enc.enc{st}.down.norm.0"),
            c.channels[st],
        ));
    }
    for (i, (path, w)) in norms.iter().enumerate() {
        let mean = values(*w, 20 + i as u64);
        let var: Vec<f32> = values(*w, 40 + i as u64)
            .iter()
            .map(|v| 0.5 + v.abs())
            .collect();
        weights.insert(
            format!("{path}.running_mean"),
            Param::owned(vec![*w], mean).unwrap(),
        );
        weights.insert(
            format!("{path}.running_var"),
            Param::owned(vec![*w], var).unwrap(),
        );
    }
    let loader = Loader::new(&weights);
    let e = PtEncoder::load(&loader.root().at("pcd_encoder"), &c).expect("consistent config");
    loader
        .finish(&["pcd_encoder"])
        .expect("the statistics are taken");

    let mut layer = c.clone();
    layer.down_norm = unicorrn_ptv3::DownNorm::Layer;
    let loader = Loader::new(&weights);
    let _ = PtEncoder::load(&loader.root().at("pcd_encoder"), &layer).expect("consistent config");
    let refused = loader.finish(&["pcd_encoder"]).unwrap_err().to_string();
    assert!(
        refused.contains("pcd_encoder.embedding.stem.norm.running_mean")
            && refused.contains("pcd_encoder.enc.enc1.down.norm.0.running_var"),
        "{refused}"
    );

    struct Grab(Vec<(String, Vec<f32>)>);
    impl unicorrn_nn::Probe for Grab {
        fn record(&mut self, name: &str, tensor: unicorrn_tensor::MatRef<'_>) {
            if name.starts_with("embedding") {
                self.0.push((
                    name.to_owned(),
                    tensor.iter_rows().flatten().copied().collect(),
                ));
            }
        }
    }
    let grid: Vec<[i32; 3]> = (0..60).map(|i| [i % 5, (i / 5) % 4, i / 20]).collect();
    let batch = make_batch(&grid, 30);
    let mut grab = Grab(Vec::new());
    e.forward(
        &batch,
        &OrderSchedule::Seeded(1),
        &mut PtScratch::new(),
        Par::Seq,
        &mut grab,
    )
    .unwrap();
    let get = |name: &str| {
        grab.0
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.clone())
            .expect(name)
    };
    let (conv, out) = (get("embedding.conv"), get("embedding"));
    let stat = |name: &str| {
        weights
            .get(&format!("pcd_encoder.embedding.stem.norm.{name}"))
            .unwrap()
            .data()
            .to_vec()
    };
    let (w, b, mean, var) = (
        stat("weight"),
        stat("bias"),
        stat("running_mean"),
        stat("running_var"),
    );
    // The norm by its definition, in f64; then the encoder's own (exact) GELU.
    let width = c.channels[0];
    let mut want: Vec<f32> = conv
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            let ch = i % width;
            let bn = (f64::from(x) - f64::from(mean[ch])) / (f64::from(var[ch]) + 1e-3).sqrt()
                * f64::from(w[ch])
                + f64::from(b[ch]);
            bn as f32
        })
        .collect();
    unicorrn_tensor::gelu_inplace(&mut want);
    for (i, (&y, &want)) in out.iter().zip(&want).enumerate() {
        assert!(
            (y - want).abs() <= 1e-5 * want.abs().max(1.0),
            "{i}: {y} vs {want}"
        );
    }
}
