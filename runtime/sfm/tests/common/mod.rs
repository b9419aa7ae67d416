//! A small scene written to all three outputs, shared by the round-trip and reader tests.
#![allow(dead_code, reason = "each test binary uses part of the fixture")]
#![allow(clippy::unwrap_used, reason = "test fixture")]
#![allow(
    unreachable_pub,
    reason = "shared by the test binaries through `mod common`"
)]

use core::sync::atomic::{AtomicUsize, Ordering};
use std::path::{Path, PathBuf};

use unicorrn_sfm::{
    Camera, ColmapDatabase, KeypointSet, Mat3, RelativePose, TwoViewConfig, TwoViewGeometry,
    one_to_one,
};
#[cfg(feature = "hloc")]
use unicorrn_sfm::{HlocFeatures, HlocMatches};

/// A fresh, empty directory under the system temp dir.
pub fn scratch_dir(test: &str) -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("unicorrn-sfm-{test}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One image of the scene.
pub struct SceneImage {
    pub name: &'static str,
    pub size: (u64, u64),
    pub camera: Camera,
    pub id: u32,
    pub keypoints: Vec<[f64; 2]>,
}

/// One pair as written: matches in the pair's order (image 0 first).
pub struct ScenePair {
    pub name0: &'static str,
    pub name1: &'static str,
    pub matches: Vec<[u32; 2]>,
    pub scores: Vec<f32>,
    /// Image 0's keypoint count when the pair was written (`matches0`'s length).
    pub num_keypoints0: usize,
    pub geometry: Option<TwoViewGeometry>,
}

pub struct Scene {
    pub database: PathBuf,
    pub features: PathBuf,
    pub matches: PathBuf,
    pub images: Vec<SceneImage>,
    pub pairs: Vec<ScenePair>,
}

impl Scene {
    pub fn image(&self, name: &str) -> &SceneImage {
        self.images.iter().find(|i| i.name == name).unwrap()
    }
}

/// A deterministic generator (SplitMix64), so the fixture needs no crate.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

const F: Mat3 = [
    [1.0e-7, -3.0e-6, 1.0e-3],
    [2.5e-6, 4.0e-8, -2.0e-2],
    [-9.0e-4, 1.8e-2, 1.0],
];
const E: Mat3 = [[0.0, -0.3, 0.1], [0.3, 0.0, -0.9], [-0.1, 0.9, 0.0]];
const H: Mat3 = [
    [1.02, 0.01, 3.5],
    [-0.02, 0.98, -1.25],
    [1.0e-5, 2.0e-5, 1.0],
];

/// Writes the scene (three images, nested names, one pair given in decreasing id order)
/// to a COLMAP database, features.h5 and matches.h5 in `dir`.
pub fn write_scene(dir: &Path) -> Scene {
    let mut images = vec![
        SceneImage {
            name: "a.jpg",
            size: (640, 480),
            camera: Camera::simple_radial_default(640, 480),
            id: 0,
            keypoints: Vec::new(),
        },
        SceneImage {
            name: "seq/b.jpg",
            size: (320, 240),
            camera: Camera::pinhole(320, 240, 300.0, 301.5, 160.0, 120.0),
            id: 0,
            keypoints: Vec::new(),
        },
        SceneImage {
            name: "seq/deep/c.png",
            size: (500, 400),
            camera: Camera::pinhole(500, 400, 410.25, 410.25, 249.5, 200.5),
            id: 0,
            keypoints: Vec::new(),
        },
    ];
    let database = dir.join("database.db");
    let features = dir.join("features.h5");
    let matches_path = dir.join("matches.h5");
    let mut db = ColmapDatabase::create(&database).unwrap();
    #[cfg(feature = "hloc")]
    let mut h5m = HlocMatches::create(&matches_path).unwrap();
    for image in &mut images {
        let camera = db.add_camera(&image.camera).unwrap();
        image.id = db.add_image(image.name, camera).unwrap();
    }
    let mut sets: Vec<KeypointSet> = images
        .iter()
        .map(|_| KeypointSet::with_default_radius())
        .collect();
    // (image 0, image 1, match count): the second pair is given with the higher id first.
    let plan = [(0usize, 1usize, 60usize), (2, 1, 45), (0, 2, 30)];
    let mut rng = Rng(7);
    let mut pairs = Vec::new();
    for (k, &(i0, i1, n)) in plan.iter().enumerate() {
        let (w0, h0) = images[i0].size;
        let (w1, h1) = images[i1].size;
        let mut raw = Vec::new();
        let mut raw_scores = Vec::new();
        for m in 0..n {
            // Some positions repeat an earlier one within a pixel, so keypoints merge
            // across pairs and within a pair.
            let p0 = if m % 7 == 3 && !sets[i0].is_empty() {
                let prev = sets[i0].points()[(rng.next() as usize) % sets[i0].len()];
                [prev[0] + 0.3, prev[1] - 0.4]
            } else {
                [rng.unit() * w0 as f64, rng.unit() * h0 as f64]
            };
            let p1 = [rng.unit() * w1 as f64, rng.unit() * h1 as f64];
            raw.push([sets[i0].insert(p0).unwrap(), sets[i1].insert(p1).unwrap()]);
            raw_scores.push((rng.unit() as f32 * 0.9 + 0.1).min(1.0));
        }
        let kept = one_to_one(&raw, &raw_scores).unwrap();
        let matches: Vec<[u32; 2]> = kept.iter().map(|&i| raw[i]).collect();
        let scores: Vec<f32> = kept.iter().map(|&i| raw_scores[i]).collect();
        let geometry = match k {
            0 => Some(TwoViewGeometry {
                config: TwoViewConfig::Calibrated,
                inlier_matches: matches.iter().step_by(2).copied().collect(),
                f: Some(F),
                e: Some(E),
                h: Some(H),
                cam2_from_cam1: Some(RelativePose {
                    qvec: [0.9, 0.1, -0.3, 0.3],
                    tvec: [0.5, -0.25, 1.0],
                }),
            }),
            1 => Some(TwoViewGeometry {
                config: TwoViewConfig::Uncalibrated,
                inlier_matches: matches[..matches.len() / 2].to_vec(),
                f: Some(F),
                e: None,
                h: None,
                cam2_from_cam1: None,
            }),
            _ => None,
        };
        let (id0, id1) = (images[i0].id, images[i1].id);
        db.add_matches(id0, id1, &matches).unwrap();
        if let Some(g) = &geometry {
            db.add_two_view_geometry(id0, id1, g).unwrap();
        }
        let num_keypoints0 = sets[i0].len();
        #[cfg(feature = "hloc")]
        h5m.write_pair(
            images[i0].name,
            images[i1].name,
            &matches,
            &scores,
            num_keypoints0,
        )
        .unwrap();
        pairs.push(ScenePair {
            name0: images[i0].name,
            name1: images[i1].name,
            matches,
            scores,
            num_keypoints0,
            geometry,
        });
    }
    #[cfg(feature = "hloc")]
    let mut h5f = HlocFeatures::create(&features).unwrap();
    for (image, set) in images.iter_mut().zip(&sets) {
        image.keypoints = set.points().to_vec();
        db.set_keypoints(image.id, &image.keypoints).unwrap();
        #[cfg(feature = "hloc")]
        h5f.write_image(image.name, &image.keypoints, image.size)
            .unwrap();
    }
    db.finish().unwrap();
    #[cfg(feature = "hloc")]
    {
        h5f.finish().unwrap();
        h5m.finish().unwrap();
    }
    Scene {
        database,
        features,
        matches: matches_path,
        images,
        pairs,
    }
}

/// The f32 bit patterns of keypoints as stored in COLMAP's frame (unchanged).
pub fn colmap_bits(points: &[[f64; 2]]) -> Vec<[u32; 2]> {
    points
        .iter()
        .map(|&[x, y]| [(x as f32).to_bits(), (y as f32).to_bits()])
        .collect()
}

/// The f32 bit patterns of keypoints as stored in hloc's frame (0.5 less).
pub fn hloc_bits(points: &[[f64; 2]]) -> Vec<[u32; 2]> {
    points
        .iter()
        .map(|&[x, y]| [((x - 0.5) as f32).to_bits(), ((y - 0.5) as f32).to_bits()])
        .collect()
}

/// Row-major f64 bit patterns.
pub fn mat_bits(m: &Mat3) -> Vec<u64> {
    m.iter().flatten().map(|v| v.to_bits()).collect()
}
