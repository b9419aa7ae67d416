//! The keypoint set's invariants, on random streams of positions.
#![allow(clippy::unwrap_used, reason = "tests")]

use proptest::prelude::*;
use unicorrn_sfm::{KeypointSet, one_to_one};

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Positions clustered so that many fall within a radius of each other, including on
/// negative coordinates and across cell borders.
fn positions() -> impl Strategy<Value = Vec<[f64; 2]>> {
    prop::collection::vec((-20.0..20.0f64, -20.0..20.0f64), 1..300)
        .prop_map(|v| v.into_iter().map(|(x, y)| [x, y]).collect())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Each position is within the radius of the keypoint it gets, which is the nearest
    /// keypoint at that moment; a new keypoint is more than the radius from every earlier
    /// one, so all keypoints are pairwise more than the radius apart; and keypoints are
    /// the positions that created them, in order.
    #[test]
    fn insert_keeps_its_invariants(points in positions(), radius in 0.05..5.0f64) {
        let mut set = KeypointSet::new(radius).unwrap();
        let mut creators = Vec::new();
        for &p in &points {
            let before: Vec<[f64; 2]> = set.points().to_vec();
            let index = set.insert(p).unwrap() as usize;
            let kp = set.points()[index];
            prop_assert!(dist(kp, p) <= radius, "{p:?} got {kp:?} at {}", dist(kp, p));
            if index == before.len() {
                // Appended: nothing earlier was within reach, and it sits at p exactly.
                prop_assert_eq!(kp, p);
                prop_assert!(before.iter().all(|&q| dist(q, p) > radius));
                creators.push(p);
            } else {
                // Merged: no earlier keypoint is nearer (ties go to the lower index).
                let d = dist(kp, p);
                for (j, &q) in before.iter().enumerate() {
                    let dq = dist(q, p);
                    prop_assert!(dq > d || (dq == d && j >= index));
                }
                prop_assert_eq!(set.len(), before.len());
            }
        }
        prop_assert_eq!(set.points(), &creators[..]);
        let kps = set.points();
        for i in 0..kps.len() {
            for j in i + 1..kps.len() {
                prop_assert!(dist(kps[i], kps[j]) > radius);
            }
        }
        // Inserting a keypoint again finds it.
        for (i, &kp) in kps.to_vec().iter().enumerate() {
            prop_assert_eq!(set.insert(kp).unwrap() as usize, i);
            prop_assert_eq!(set.nearest(kp), Some(i as u32));
        }
    }

    /// The grid finds exactly what a brute-force search finds.
    #[test]
    fn nearest_matches_brute_force(points in positions(), probes in positions(), radius in 0.05..5.0f64) {
        let mut set = KeypointSet::new(radius).unwrap();
        for &p in &points {
            set.insert(p).unwrap();
        }
        for &p in &probes {
            let brute = set
                .points()
                .iter()
                .enumerate()
                .filter(|(_, q)| dist(**q, p) <= radius)
                .min_by(|a, b| dist(*a.1, p).total_cmp(&dist(*b.1, p)).then(a.0.cmp(&b.0)))
                .map(|(i, _)| i as u32);
            prop_assert_eq!(set.nearest(p), brute);
        }
    }

    /// `from_points` restores a set that behaves as the one that wrote the points.
    #[test]
    fn from_points_restores(points in positions(), probes in positions(), radius in 0.05..5.0f64) {
        let mut set = KeypointSet::new(radius).unwrap();
        for &p in &points {
            set.insert(p).unwrap();
        }
        let mut restored = KeypointSet::from_points(radius, set.points()).unwrap();
        for &p in &probes {
            prop_assert_eq!(set.insert(p).unwrap(), restored.insert(p).unwrap());
        }
    }

    /// The kept matches are one-to-one, and each is the best match of both its keypoints.
    #[test]
    fn one_to_one_is_one_to_one(
        raw in prop::collection::vec((0u32..15, 0u32..15, 0.0f32..1.0), 0..80)
    ) {
        let matches: Vec<[u32; 2]> = raw.iter().map(|&(a, b, _)| [a, b]).collect();
        let scores: Vec<f32> = raw.iter().map(|&(_, _, s)| s).collect();
        let kept = one_to_one(&matches, &scores).unwrap();
        prop_assert!(kept.windows(2).all(|w| w[0] < w[1]));
        for side in 0..2 {
            let mut seen = std::collections::HashSet::new();
            for &i in &kept {
                prop_assert!(seen.insert(matches[i][side]));
                let best = (0..matches.len())
                    .filter(|&j| matches[j][side] == matches[i][side])
                    .all(|j| scores[j] < scores[i] || (scores[j] == scores[i] && j >= i));
                prop_assert!(best);
            }
        }
    }
}
