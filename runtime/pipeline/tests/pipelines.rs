//! The pipelines against the official pre-processing and the tiny fixture model: clouds as
//! the official datasets prepare them, queries as the official helpers scale them, and the
//! cycle filters' keep rules.

use std::path::PathBuf;

use unicorrn_geometry::voxel_coords;
use unicorrn_model::{
    ForwardOptions, Input, ModelConfig, SafetensorsFile, UniCorrn, read_npy, read_ply,
};
use unicorrn_nn::NoProbe;
use unicorrn_pipeline::{
    CloudRole, Coords, InputName, PipelineError, Queries2d, VOXEL_SIZE, grid_queries, match_coarse,
    match_cycle, prepare_cloud, prepare_cloud_f64, prepare_image, register,
};
use unicorrn_tensor::Mat;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn asset(name: &str) -> Vec<u8> {
    let path = repo().join("tests/assets").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("sample input {}: {e}", path.display()))
}

fn fixture_dir() -> PathBuf {
    std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/fixtures/tiny"))
}

fn fixture(name: &str) -> SafetensorsFile {
    let path = fixture_dir().join(name);
    SafetensorsFile::open(&path).unwrap_or_else(|e| panic!("fixture {}: {e}", path.display()))
}

fn tiny() -> UniCorrn {
    let dir = fixture_dir();
    let text = std::fs::read_to_string(dir.join("config.json"))
        .unwrap_or_else(|e| panic!("fixture config in {}: {e}", dir.display()));
    let config = ModelConfig::from_json(&text).expect("fixture config");
    UniCorrn::load(&config, &fixture("weights.safetensors"))
        .expect("clean load")
        .0
}

fn f32s(file: &SafetensorsFile, key: &str) -> (Vec<usize>, Vec<f32>) {
    let raw = file
        .raw(key)
        .unwrap_or_else(|| panic!("fixture tensor {key}"));
    let data = raw
        .bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (raw.shape.to_vec(), data)
}

fn narrow(p: &[[f64; 3]]) -> Vec<[f32; 3]> {
    p.iter().map(|q| q.map(|v| v as f32)).collect()
}

#[test]
fn registration_clouds_are_normalised_then_gridded_as_the_official_dataset() {
    for side in ["src", "tgt"] {
        let raw = narrow(&read_ply(&asset(&format!("modelnet_pair/{side}.ply"))).unwrap());
        let cloud =
            prepare_cloud(InputName::Cloud, &raw, CloudRole::Registration, VOXEL_SIZE).unwrap();
        let read = |name: String| read_npy(&asset(&name)).unwrap();
        let want_points = read(format!("modelnet_pair/{side}_pcd.npy"));
        let want_grid = read(format!("modelnet_pair/{side}_grid_coord.npy"));
        let worst = cloud
            .batch
            .coord()
            .iter()
            .zip(&want_points)
            .flat_map(|(a, b)| (0..3).map(move |k| (f64::from(a[k]) - b[k]).abs()))
            .fold(0.0f64, f64::max);
        assert!(
            worst <= 4.0 * f64::from(f32::EPSILON),
            "{side}: points off by {worst}"
        );
        let grid: Vec<[f64; 3]> = cloud
            .batch
            .grid()
            .iter()
            .map(|g| g.map(f64::from))
            .collect();
        assert_eq!(grid, want_grid, "{side}: grid coordinates");
        assert_eq!(cloud.batch.offsets(), &[raw.len()]);
    }
}

#[test]
fn localisation_clouds_are_gridded_raw_then_normalised() {
    let raw = narrow(&read_ply(&asset("modelnet_pair/src.ply")).unwrap());
    let cloud = prepare_cloud(InputName::Cloud, &raw, CloudRole::Localisation, VOXEL_SIZE).unwrap();
    assert_eq!(
        cloud.batch.grid(),
        voxel_coords(&raw, VOXEL_SIZE).unwrap().as_slice()
    );
    let reg = prepare_cloud(InputName::Cloud, &raw, CloudRole::Registration, VOXEL_SIZE).unwrap();
    assert_eq!(cloud.batch.coord(), reg.batch.coord());
    assert_ne!(
        cloud.batch.grid(),
        reg.batch.grid(),
        "the two roles grid different frames"
    );
    // Queries move into the normalised frame and back.
    let back = cloud.denormalize(&cloud.normalize(&raw[..10]));
    for (a, b) in back.iter().zip(&raw) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-5, "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn degenerate_clouds_are_refused_by_name() {
    let cases: [(&str, Vec<[f32; 3]>); 4] = [
        ("no points", vec![]),
        ("one point", vec![[1.0, 2.0, 3.0]]),
        (
            "point 1 is not finite",
            vec![[0.0; 3], [f32::NAN, 0.0, 0.0], [1.0; 3]],
        ),
        ("coincide", vec![[0.5; 3]; 5]),
    ];
    for (said, points) in cases {
        for role in [CloudRole::Registration, CloudRole::Localisation] {
            match prepare_cloud(InputName::SourceCloud, &points, role, VOXEL_SIZE) {
                Err(
                    e @ PipelineError::Input {
                        input: InputName::SourceCloud,
                        ..
                    },
                ) => {
                    assert!(e.to_string().contains(said), "{said}: {e}");
                }
                other => panic!("{said}: expected a named error, got {other:?}"),
            }
        }
    }
}

#[test]
fn the_official_query_grid_is_top_left_aligned_and_row_major() {
    let g = grid_queries(512, 384, 4).unwrap();
    assert_eq!(g.len(), 12288);
    assert_eq!(&g[..3], &[[0, 0], [4, 0], [8, 0]]);
    assert_eq!(g[128], [0, 4]);
    assert_eq!(g[12287], [508, 380]);
    assert_eq!(grid_queries(10, 7, 3).unwrap().len(), 3 * 2);
    assert!(grid_queries(10, 7, 0).is_err());
    assert!(grid_queries(2, 7, 3).is_err());
}

/// The fixture's raw images through the whole preparation and the coarse step reproduce
/// `derived.corr_px` (network pixels), via queries given in the raw images' pixels.
#[test]
fn coarse_matching_from_the_raw_images_reproduces_the_fixture() {
    let fx = fixture("img2img.safetensors");
    let model = tiny();
    let raw = |key: &str| {
        let t = fx
            .raw(key)
            .unwrap_or_else(|| panic!("fixture tensor {key}"));
        (t.shape[1], t.shape[0], t.bytes.to_vec())
    };
    let (wa, ha, a) = raw("input.src_img_raw_u8");
    let (wb, hb, b) = raw("input.tgt_img_raw_u8");
    let pa = prepare_image(wa, ha, &a, (128, 96)).unwrap();
    let pb = prepare_image(wb, hb, &b, (128, 96)).unwrap();
    let (_, q) = f32s(&fx, "input.query_pos");
    let (sx, sy) = (wa as f64 / 128.0, ha as f64 / 96.0);
    let queries: Vec<[f64; 2]> = q
        .chunks_exact(2)
        .map(|c| [f64::from(c[0]) * sx, f64::from(c[1]) * sy])
        .collect();
    let set = match_coarse(
        &model,
        &pa,
        &pb,
        &Queries2d::Subpixel(queries),
        &ForwardOptions::default(),
    )
    .unwrap();
    let (_, want) = f32s(&fx, "derived.corr_px");
    let Coords::Pixels(got) = &set.matches else {
        panic!("pixels")
    };
    let (bx, by) = (wb as f64 / 128.0, hb as f64 / 96.0);
    let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let worst = got
        .iter()
        .zip(want.chunks_exact(2))
        .map(|(g, w)| {
            ((g[0] / bx - f64::from(w[0])).abs()).max((g[1] / by - f64::from(w[1])).abs())
        })
        .fold(0.0f64, f64::max);
    println!("corr_px max abs error {worst:e} (scale {scale})");
    assert!(worst <= 1e-4 * f64::from(scale), "corr_px off by {worst}");
    let (_, conf) = f32s(&fx, "derived.confidence");
    for (g, w) in set.confidence.iter().zip(&conf) {
        assert!((g - w).abs() <= 1e-4 * w.abs().max(1.0), "{g} vs {w}");
    }
}

#[test]
fn bidirectional_matching_decodes_the_same_forward_as_one_way() {
    let fx = fixture("img2img.safetensors");
    let model = tiny();
    let img = |key: &str| {
        let (s, d) = f32s(&fx, key);
        unicorrn_vit::Image::new(d, s[2], s[3]).unwrap()
    };
    let (a, b) = (img("input.src_img"), img("input.tgt_img"));
    let q = Mat::from_vec(vec![10.0, 20.0, 64.0, 48.0, 100.0, 5.0], 3, 2).unwrap();
    let opts = ForwardOptions::default();
    let one = model
        .forward(
            Input::Image(&a),
            Input::Image(&b),
            q.as_ref(),
            &opts,
            &mut NoProbe,
        )
        .unwrap();
    let (fwd, back) = model
        .forward_bidirectional(&a, &b, q.as_ref(), &opts)
        .unwrap();
    assert_eq!(fwd, one);
    assert_eq!(back.corr.rows(), 3);
    assert!(back.corr.data().iter().all(|v| v.is_finite()));
}

#[test]
fn cycle_filters_keep_exactly_what_returns_within_the_radius() {
    let model = tiny();
    let fx = fixture("img2img.safetensors");
    let raw = |key: &str| {
        let t = fx.raw(key).unwrap();
        (t.shape[1], t.shape[0], t.bytes.to_vec())
    };
    let (w, h, a) = raw("input.src_img_raw_u8");
    let (_, _, b) = raw("input.tgt_img_raw_u8");
    let (pa, pb) = (
        prepare_image(w, h, &a, (128, 96)).unwrap(),
        prepare_image(w, h, &b, (128, 96)).unwrap(),
    );
    let opts = ForwardOptions::default();
    let all = match_cycle(&model, &pa, &pb, None, 16, f64::INFINITY, &opts).unwrap();
    assert_eq!(all.len(), (128 / 16) * (96 / 16));
    assert_eq!(all.index, (0..all.len()).collect::<Vec<_>>());
    let none = match_cycle(&model, &pa, &pb, None, 16, 0.0, &opts).unwrap();
    assert!(none.is_empty());
    let mid = match_cycle(&model, &pa, &pb, None, 16, 20.0, &opts).unwrap();
    assert!(mid.index.iter().all(|i| all.index.contains(i)));
    for (k, &i) in mid.index.iter().enumerate() {
        assert_eq!(mid.matches.get(k), all.matches.get(i));
    }

    let pcd = fixture("pcd2pcd.safetensors");
    let cloud = |key: &str| {
        let (_, d) = f32s(&pcd, key);
        d.chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect::<Vec<[f32; 3]>>()
    };
    let src = prepare_cloud(
        InputName::SourceCloud,
        &cloud("input.src_points"),
        CloudRole::Registration,
        VOXEL_SIZE,
    )
    .unwrap();
    let tgt = prepare_cloud(
        InputName::TargetCloud,
        &cloud("input.tgt_points"),
        CloudRole::Registration,
        VOXEL_SIZE,
    )
    .unwrap();
    let queries: Vec<[f64; 3]> = cloud("input.src_points")[..40]
        .iter()
        .map(|p| p.map(f64::from))
        .collect();
    let kept_all = register(&model, &src, &tgt, &queries, None, &opts).unwrap();
    assert_eq!(kept_all.len(), 40);
    let wide = register(&model, &src, &tgt, &queries, Some(f64::INFINITY), &opts).unwrap();
    assert_eq!(wide, kept_all);
    let tight = register(&model, &src, &tgt, &queries, Some(0.0), &opts).unwrap();
    assert!(tight.index.iter().all(|&i| i < 40));
    assert!(tight.len() < 40, "a zero radius keeps only exact returns");
}

/// The official code keeps an f64 cloud f64 through normalisation and gridding: a cloud of
/// f32 values is prepared exactly as the f32 path prepares it, and a georeferenced copy
/// (500 km out, where f32's spacing is 3 cm) keeps its shape in the model's input and comes
/// back to its own coordinates, where rounding to f32 first would move points by centimetres.
#[test]
fn f64_clouds_are_normalised_and_gridded_in_f64() {
    let pts = read_ply_asset("modelnet_pair/src.ply");
    let f32_values = narrow(&pts);
    let exact: Vec<[f64; 3]> = f32_values.iter().map(|p| p.map(f64::from)).collect();
    for role in [CloudRole::Registration, CloudRole::Localisation] {
        let a = prepare_cloud(InputName::SourceCloud, &f32_values, role, VOXEL_SIZE).unwrap();
        let b = prepare_cloud_f64(InputName::SourceCloud, &exact, role, VOXEL_SIZE).unwrap();
        assert!(!b.is_wide());
        assert_eq!(a.batch.coord(), b.batch.coord());
        assert_eq!(a.batch.grid(), b.batch.grid());
        assert_eq!(a.meta, b.meta);
    }

    let far: Vec<[f64; 3]> = exact
        .iter()
        .map(|p| [p[0] + 500_000.123_456, p[1] + 4_000_000.5, p[2] + 0.25])
        .collect();
    let wide = prepare_cloud_f64(
        InputName::SourceCloud,
        &far,
        CloudRole::Registration,
        VOXEL_SIZE,
    )
    .unwrap();
    assert!(wide.is_wide());
    let rounded = prepare_cloud(
        InputName::SourceCloud,
        &narrow(&far),
        CloudRole::Registration,
        VOXEL_SIZE,
    )
    .unwrap();
    let divisor = f64::from(wide.meta.length) + 1e-8;
    let shape_error = |cloud: &unicorrn_pipeline::PreparedCloud| {
        let c = cloud.batch.coord();
        (1..c.len())
            .map(|i| {
                (0..3)
                    .map(|a| {
                        let want = (far[i][a] - far[0][a]) / divisor;
                        (f64::from(c[i][a] - c[0][a]) - want).abs()
                    })
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    };
    // f32 rounding of normalised values (≤ 1) against a quantised cloud.
    assert!(shape_error(&wide) < 1e-6, "{}", shape_error(&wide));
    assert!(shape_error(&rounded) > 1e-3, "{}", shape_error(&rounded));
    // The grid is the normalised f64 points' cells.
    let (normalised, _) = unicorrn_geometry::normalize_coord_f64(&far).unwrap();
    assert_eq!(
        wide.batch.grid(),
        voxel_coords(&normalised, VOXEL_SIZE).unwrap()
    );
    // Back to the cloud's own frame in f64: within a micron of the file's coordinates.
    let back = wide.denormalize_f64(wide.batch.coord());
    let worst = back
        .iter()
        .zip(&far)
        .map(|(b, p)| (0..3).map(|a| (b[a] - p[a]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "{worst}");
    // Queries given in f64 normalise to exactly the cloud's own model input.
    assert_eq!(wide.normalize_f64(&far), wide.batch.coord());
}

fn read_ply_asset(name: &str) -> Vec<[f64; 3]> {
    read_ply(&asset(name)).expect("sample cloud")
}
