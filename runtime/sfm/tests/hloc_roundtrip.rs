//! hloc's features.h5 and matches.h5 read back through libhdf5: layout, dtypes, pair keys,
//! resume and refusals.
#![cfg(feature = "hloc")]
#![allow(clippy::unwrap_used, reason = "tests")]

mod common;

use common::{hloc_bits, scratch_dir, write_scene};
use hdf5_metno::File;
use hdf5_metno::types::{FloatSize, IntSize, TypeDescriptor};
use unicorrn_sfm::{HlocFeatures, HlocMatches, SfmError, names_to_pair};

#[test]
fn names_to_pair_is_hlocs() {
    assert_eq!(names_to_pair("a.jpg", "b.jpg"), "a.jpg/b.jpg");
    assert_eq!(
        names_to_pair("seq/deep/c.png", "seq/b.jpg"),
        "seq-deep-c.png/seq-b.jpg"
    );
}

#[test]
fn the_scene_reads_back_exactly() {
    let dir = scratch_dir("hloc-scene");
    let scene = write_scene(&dir);

    let features = File::open(&scene.features).unwrap();
    // Nested names are nested groups, as h5py's create_group makes them.
    assert_eq!(features.member_names().unwrap(), ["a.jpg", "seq"]);
    assert_eq!(
        features.group("seq").unwrap().member_names().unwrap(),
        ["b.jpg", "deep"]
    );
    for image in &scene.images {
        let group = features.group(image.name).unwrap();
        let kp = group.dataset("keypoints").unwrap();
        assert_eq!(
            kp.dtype().unwrap().to_descriptor().unwrap(),
            TypeDescriptor::Float(FloatSize::U4)
        );
        assert_eq!(kp.shape(), [image.keypoints.len(), 2]);
        let flat: Vec<f32> = kp.read_raw().unwrap();
        let bits: Vec<[u32; 2]> = flat
            .chunks_exact(2)
            .map(|c| [c[0].to_bits(), c[1].to_bits()])
            .collect();
        assert_eq!(bits, hloc_bits(&image.keypoints), "{}", image.name);
        let size = group.dataset("image_size").unwrap();
        assert_eq!(
            size.dtype().unwrap().to_descriptor().unwrap(),
            TypeDescriptor::Integer(IntSize::U8)
        );
        let size: Vec<i64> = size.read_raw().unwrap();
        assert_eq!(size, [image.size.0 as i64, image.size.1 as i64]);
    }

    let matches = File::open(&scene.matches).unwrap();
    for pair in &scene.pairs {
        let group = matches
            .group(&names_to_pair(pair.name0, pair.name1))
            .unwrap();
        let m0 = group.dataset("matches0").unwrap();
        let s0 = group.dataset("matching_scores0").unwrap();
        assert_eq!(
            m0.dtype().unwrap().to_descriptor().unwrap(),
            TypeDescriptor::Integer(IntSize::U4)
        );
        assert_eq!(
            s0.dtype().unwrap().to_descriptor().unwrap(),
            TypeDescriptor::Float(FloatSize::U2)
        );
        let m0: Vec<i32> = m0.read_raw().unwrap();
        let s0: Vec<half::f16> = s0.read_raw().unwrap();
        assert_eq!(m0.len(), pair.num_keypoints0);
        let mut expect_m = vec![-1; pair.num_keypoints0];
        let mut expect_s = vec![half::f16::ZERO; pair.num_keypoints0];
        for (&[a, b], &s) in pair.matches.iter().zip(&pair.scores) {
            expect_m[a as usize] = b as i32;
            expect_s[a as usize] = half::f16::from_f32(s);
        }
        assert_eq!(m0, expect_m);
        let bits = |v: &[half::f16]| v.iter().map(|h| h.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&s0), bits(&expect_s));
    }
}

#[test]
fn files_resume_where_they_stopped() {
    let dir = scratch_dir("hloc-resume");
    let scene = write_scene(&dir);
    let features = HlocFeatures::open_existing(&scene.features).unwrap();
    assert_eq!(
        features.image_names().unwrap(),
        ["a.jpg", "seq/b.jpg", "seq/deep/c.png"]
    );
    for image in &scene.images {
        let back = features.keypoints(image.name).unwrap();
        let expect: Vec<[f64; 2]> = image
            .keypoints
            .iter()
            .map(|&[x, y]| {
                [
                    f64::from((x - 0.5) as f32) + 0.5,
                    f64::from((y - 0.5) as f32) + 0.5,
                ]
            })
            .collect();
        assert_eq!(back, expect);
    }
    let mut matches = HlocMatches::open_existing(&scene.matches).unwrap();
    for pair in &scene.pairs {
        assert!(matches.has_pair(pair.name0, pair.name1));
        assert!(matches.has_pair(pair.name1, pair.name0), "either order");
    }
    assert!(!matches.has_pair("a.jpg", "nope.jpg"));
    let mut keys = matches.pair_keys().unwrap();
    let mut expect: Vec<String> = scene
        .pairs
        .iter()
        .map(|p| names_to_pair(p.name0, p.name1))
        .collect();
    expect.sort();
    keys.sort();
    assert_eq!(keys, expect);
    // Writing a pair again replaces it.
    matches
        .write_pair("a.jpg", "seq/b.jpg", &[[1, 0]], &[0.5], 3)
        .unwrap();
    matches.finish().unwrap();
    let file = File::open(&scene.matches).unwrap();
    let m0: Vec<i32> = file
        .dataset("a.jpg/seq-b.jpg/matches0")
        .unwrap()
        .read_raw()
        .unwrap();
    assert_eq!(m0, [-1, 0, -1]);
}

#[test]
fn refusals_name_what_was_refused() {
    let dir = scratch_dir("hloc-refusals");
    let path = dir.join("matches.h5");
    let mut m = HlocMatches::create(&path).unwrap();
    assert!(matches!(
        HlocMatches::create(&path),
        Err(SfmError::AlreadyExists { .. })
    ));
    assert!(matches!(
        m.write_pair("a", "a", &[], &[], 0),
        Err(SfmError::SelfPair { .. })
    ));
    assert!(matches!(
        m.write_pair("a", "b", &[[0, 0]], &[], 1),
        Err(SfmError::LengthMismatch { .. })
    ));
    let e = m
        .write_pair("a", "b", &[[0, 0], [0, 1]], &[0.5, 0.5], 1)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "pair a ↔ b: keypoint 0 of \"a\" is matched twice"
    );
    let e = m.write_pair("a", "b", &[[2, 0]], &[0.5], 2).unwrap_err();
    assert_eq!(
        e.to_string(),
        "pair a ↔ b: keypoint 2 of \"a\" does not exist (it has 2)"
    );
    m.write_pair("a", "b", &[], &[], 0).unwrap();
    m.finish().unwrap();
    let mut f = HlocFeatures::create(dir.join("features.h5")).unwrap();
    assert!(matches!(
        f.write_image("", &[], (1, 1)),
        Err(SfmError::InvalidValue { .. })
    ));
    let e = f
        .write_image("x", &[[1.0, 1.0], [f64::NAN, 0.0]], (1, 1))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "image \"x\": keypoint 1 at (NaN, 0) is not finite in float32"
    );
    f.write_image("empty.jpg", &[], (4, 3)).unwrap();
    assert_eq!(f.keypoints("empty.jpg").unwrap(), Vec::<[f64; 2]>::new());
    f.finish().unwrap();
}
