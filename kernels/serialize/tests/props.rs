//! Properties of the curves, the orders and the pooling clusters.

use std::collections::HashMap;

use proptest::prelude::*;
use unicorrn_serialize::{
    CURVES, Curve, MAX_DEPTH, OffsetsError, Serialization, SerializeError, batch_ids, grid_depth,
    reference, serialize, serialize_at_depth,
};

fn encode(curve: Curve, c: [u32; 3], depth: u32) -> u64 {
    curve.encode(c, depth).expect("depth ≤ 16")
}

fn all_voxels(depth: u32) -> impl Iterator<Item = [u32; 3]> {
    let side = 1u32 << depth;
    (0..side).flat_map(move |x| (0..side).flat_map(move |y| (0..side).map(move |z| [x, y, z])))
}

#[test]
fn every_curve_is_a_bijection_onto_0_to_8_pow_d() {
    for depth in 0..=5 {
        let cells = 1usize << (3 * depth);
        for curve in CURVES {
            let mut hit = vec![false; cells];
            for c in all_voxels(depth) {
                let code = usize::try_from(encode(curve, c, depth)).expect("small");
                assert!(code < cells, "{curve} d {depth} {c:?} → {code}");
                assert!(!hit[code], "{curve} d {depth}: code {code} twice");
                hit[code] = true;
            }
        }
    }
}

#[test]
fn consecutive_hilbert_codes_are_unit_steps() {
    for depth in 1..=5 {
        for curve in [Curve::Hilbert, Curve::HilbertTrans] {
            let mut voxel_at = vec![[0u32; 3]; 1 << (3 * depth)];
            for c in all_voxels(depth) {
                voxel_at[usize::try_from(encode(curve, c, depth)).expect("small")] = c;
            }
            assert_eq!(voxel_at[0], [0, 0, 0], "{curve} starts at the origin");
            for (h, w) in voxel_at.windows(2).enumerate() {
                let dist: u32 = (0..3).map(|a| w[0][a].abs_diff(w[1][a])).sum();
                assert_eq!(dist, 1, "{curve} d {depth}: code {h} → {}", h + 1);
            }
        }
    }
}

/// A point strictly inside `[0, 2^d)^3` for `d ≥ 1`, with its depth.
fn voxel_at_depth(min_depth: u32) -> impl Strategy<Value = ([u32; 3], u32)> {
    (min_depth..=MAX_DEPTH).prop_flat_map(|d| {
        let side = 1u32 << d;
        ([0..side, 0..side, 0..side], Just(d))
    })
}

/// Clouds as `(grid, offsets)`: 1–4 clouds (some possibly empty) of up to 40 points with
/// coordinates below `2^6`, drawn from a small range so that duplicate voxels occur.
fn batch() -> impl Strategy<Value = (Vec<[i32; 3]>, Vec<usize>)> {
    (0u32..=6)
        .prop_flat_map(|d| {
            let side = 1i32 << d;
            prop::collection::vec(
                prop::collection::vec([0..side, 0..side, 0..side], 0..40),
                1..5,
            )
        })
        .prop_filter("at least one point", |clouds| {
            clouds.iter().any(|c| !c.is_empty())
        })
        .prop_map(|clouds| {
            let offsets = clouds
                .iter()
                .scan(0, |end, c| {
                    *end += c.len();
                    Some(*end)
                })
                .collect();
            (clouds.concat(), offsets)
        })
}

fn permutation4() -> impl Strategy<Value = Vec<usize>> {
    Just(vec![0, 1, 2, 3]).prop_shuffle()
}

fn shifted(g: [i32; 3], pooling_depth: u32) -> [i32; 3] {
    g.map(|v| v >> pooling_depth)
}

/// Checks that every row's order sorts its codes (ties by index) and inverts to `inverse`.
fn assert_rows_sorted(s: &Serialization) {
    for row in s.rows() {
        let (code, order, inverse) = (row.code(), row.order(), row.inverse());
        assert_eq!(order.len(), s.len());
        for w in order.windows(2) {
            assert!(
                (code[w[0]], w[0]) < (code[w[1]], w[1]),
                "{} order",
                row.curve()
            );
        }
        for (j, &p) in order.iter().enumerate() {
            assert_eq!(inverse[p], j, "{} inverse", row.curve());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn fast_encoders_match_the_literal_reference((c, d) in voxel_at_depth(0)) {
        for curve in CURVES {
            prop_assert_eq!(Some(encode(curve, c, d)), reference::encode(curve, c, d), "{}", curve);
        }
    }

    #[test]
    fn dropping_the_last_level_drops_the_last_three_bits((c, d) in voxel_at_depth(1)) {
        for curve in CURVES {
            prop_assert_eq!(
                encode(curve, c, d) >> 3,
                encode(curve, c.map(|v| v >> 1), d - 1),
                "{}", curve
            );
        }
    }

    #[test]
    fn hilbert_code_neighbours_are_space_neighbours((c, d) in voxel_at_depth(1)) {
        // Among the 6 unit neighbours inside the grid, one has code h + 1 and one h − 1
        // (except at the ends of the curve), for every depth up to 16.
        let last = (1u64 << (3 * d)) - 1;
        for curve in [Curve::Hilbert, Curve::HilbertTrans] {
            let h = encode(curve, c, d);
            let (mut next, mut prev) = (0, 0);
            for axis in 0..3 {
                for step in [-1i64, 1] {
                    let v = i64::from(c[axis]) + step;
                    if !(0..1i64 << d).contains(&v) {
                        continue;
                    }
                    let mut n = c;
                    n[axis] = u32::try_from(v).expect("in range");
                    let hn = encode(curve, n, d);
                    next += usize::from(hn == h.wrapping_add(1));
                    prev += usize::from(hn == h.wrapping_sub(1));
                }
            }
            prop_assert_eq!(next, usize::from(h < last), "{} h {}", curve, h);
            prop_assert_eq!(prev, usize::from(h > 0), "{} h {}", curve, h);
        }
    }

    #[test]
    fn morton_grows_along_every_axis((c, d) in voxel_at_depth(1), axis in 0usize..3) {
        prop_assume!(c[axis] + 1 < 1 << d);
        let mut n = c;
        n[axis] += 1;
        prop_assert!(encode(Curve::Z, n, d) > encode(Curve::Z, c, d));
        prop_assert!(encode(Curve::ZTrans, n, d) > encode(Curve::ZTrans, c, d));
    }

    #[test]
    fn codes_orders_and_batches((grid, offsets) in batch()) {
        let s = serialize(&grid, &offsets, &CURVES).expect("valid batch");
        let max = grid.iter().flatten().copied().max().expect("non-empty");
        prop_assert_eq!(s.depth(), i32::BITS - max.leading_zeros());
        prop_assert_eq!(s.len(), grid.len());
        let d = s.depth();
        let batch = batch_ids(&offsets, grid.len()).expect("valid offsets");
        prop_assert_eq!(&s.batch(), &batch);
        for (row, curve) in s.rows().iter().zip(CURVES) {
            prop_assert_eq!(row.curve(), curve);
            for (p, g) in grid.iter().enumerate() {
                let want = (batch[p] as u64) << (3 * d) | encode(curve, g.map(|v| v as u32), d);
                prop_assert_eq!(row.code()[p], want);
            }
            // Clouds are contiguous and in batch order along every curve.
            for w in row.order().windows(2) {
                prop_assert!(batch[w[0]] <= batch[w[1]]);
            }
        }
        assert_rows_sorted(&s);

        // Batching does not change a cloud's own order at the same depth.
        let mut start = 0;
        for &end in &offsets {
            if end > start {
                let alone = serialize_at_depth(&grid[start..end], &[end - start], &CURVES, d)
                    .expect("valid cloud");
                for (row, row_alone) in s.rows().iter().zip(alone.rows()) {
                    let along: Vec<usize> = row.order()[start..end].iter().map(|p| p - start).collect();
                    prop_assert_eq!(&along[..], row_alone.order());
                }
            }
            start = end;
        }
    }

    #[test]
    fn pooling_clusters_points_sharing_batch_and_parent_voxel(
        (grid, offsets) in batch(),
        perm0 in permutation4(),
        perm1 in permutation4(),
    ) {
        let mut s = serialize(&grid, &offsets, &CURVES).expect("valid batch");
        s.permute_rows(&perm0).expect("a permutation");
        let pool = s.pool();
        let pooling_depth = u32::from(s.depth() >= 1);
        prop_assert_eq!(pool.pooling_depth(), pooling_depth);
        let batch = s.batch();
        let cluster = pool.cluster();

        // Same cluster ⇔ same (batch, grid >> pooling_depth).
        let mut by_key: HashMap<(usize, [i32; 3]), usize> = HashMap::new();
        let mut by_cluster: HashMap<usize, (usize, [i32; 3])> = HashMap::new();
        for (p, g) in grid.iter().enumerate() {
            let key = (batch[p], shifted(*g, pooling_depth));
            prop_assert_eq!(*by_key.entry(key).or_insert(cluster[p]), cluster[p]);
            prop_assert_eq!(*by_cluster.entry(cluster[p]).or_insert(key), key);
        }
        prop_assert_eq!(pool.clusters(), by_key.len());

        // Cluster ids follow the shifted row-0 code (after the shuffle).
        let code0 = s.rows()[0].code();
        for p in 0..grid.len() {
            for q in 0..grid.len() {
                let shift = 3 * pooling_depth;
                prop_assert_eq!(cluster[p] < cluster[q], code0[p] >> shift < code0[q] >> shift);
            }
        }

        // CSR members: exactly the cluster's points, ascending; the head is the first.
        prop_assert_eq!(pool.idx_ptr().len(), pool.clusters() + 1);
        for c in 0..pool.clusters() {
            let want: Vec<usize> = (0..grid.len()).filter(|&p| cluster[p] == c).collect();
            prop_assert_eq!(pool.members(c).expect("cluster exists"), &want[..]);
            prop_assert_eq!(pool.heads()[c], want[0]);
        }

        // The coarse level is what serializing the coarse grid at depth − pooling_depth gives,
        // with the parent's (shuffled) curves, and its row 0 is already sorted.
        let coarse_grid = pool.coarse_grid(&grid).expect("parent grid");
        let curves: Vec<Curve> = s.curves().collect();
        let coarse = pool.coarse();
        let fresh = serialize_at_depth(&coarse_grid, coarse.offsets(), &curves, s.depth() - pooling_depth)
            .expect("coarse grid is valid");
        prop_assert_eq!(coarse, &fresh);
        let identity: Vec<usize> = (0..pool.clusters()).collect();
        prop_assert_eq!(coarse.rows()[0].order(), &identity[..]);
        prop_assert_eq!(coarse.batch(), pool.heads().iter().map(|&h| batch[h]).collect::<Vec<_>>());

        // After the pooling's own shuffle, row r follows curves[perm0[perm1[r]]].
        let mut coarse = pool.into_coarse();
        coarse.permute_rows(&perm1).expect("a permutation");
        for (r, curve) in coarse.curves().enumerate() {
            prop_assert_eq!(curve, CURVES[perm0[perm1[r]]]);
        }
    }

    #[test]
    fn pooling_down_to_depth_zero_leaves_one_point_per_cloud((grid, offsets) in batch()) {
        let mut s = serialize(&grid, &offsets, &CURVES).expect("valid batch");
        for _ in 0..s.depth() {
            s = s.pool().into_coarse();
            assert_rows_sorted(&s);
        }
        prop_assert_eq!(s.depth(), 0);
        // At depth 0 all points of a cloud share the voxel: one more pooling merges them.
        s = s.pool().into_coarse();
        let nonempty = offsets.iter().scan(0, |start, &end| {
            let n = end - *start;
            *start = end;
            Some(n)
        }).filter(|&n| n > 0).count();
        prop_assert_eq!(s.len(), nonempty);
        // Then pooling changes nothing more.
        let again = s.pool().into_coarse();
        prop_assert_eq!(&again, &s);
    }

    #[test]
    fn duplicate_voxels_tie_in_index_order(g in [0i32..8, 0..8, 0..8], n in 2usize..6) {
        let s = serialize(&vec![g; n], &[n], &CURVES).expect("valid");
        let identity: Vec<usize> = (0..n).collect();
        for row in s.rows() {
            prop_assert_eq!(row.order(), &identity[..]);
        }
        prop_assert_eq!(s.pool().clusters(), 1);
    }
}

/// Mostly valid grid coordinates, sometimes anything (negative, ≥ 2^16).
fn coordinate() -> impl Strategy<Value = i32> {
    prop_oneof![4 => 0i32..300, 1 => 65_000i32..66_000, 1 => any::<i32>()]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Arbitrary coordinates, offsets, curves, depths and permutations: a result or a named
    /// error, never a panic.
    #[test]
    fn untrusted_input_never_panics(
        grid in prop::collection::vec([coordinate(), coordinate(), coordinate()], 0..12),
        offsets in prop::collection::vec(prop_oneof![0usize..14, any::<usize>()], 0..5),
        curves in prop::collection::vec(prop::sample::select(CURVES.to_vec()), 0..6),
        depth in 0u32..40,
        perm in prop::collection::vec(0usize..8, 0..7),
    ) {
        for result in [
            serialize(&grid, &offsets, &curves),
            serialize_at_depth(&grid, &offsets, &curves, depth),
        ] {
            match result {
                Ok(mut s) => {
                    prop_assert_eq!(s.len(), grid.len());
                    prop_assert!(s.depth() <= MAX_DEPTH);
                    let pool = s.pool();
                    prop_assert!(pool.clusters() >= 1 && pool.clusters() <= grid.len());
                    if s.permute_rows(&perm).is_ok() {
                        prop_assert_eq!(perm.len(), curves.len());
                    }
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
        }
        let _ = grid_depth(&grid);
        let _ = batch_ids(&offsets, grid.len());
    }
}

#[test]
fn out_of_range_grids_are_named_errors() {
    assert_eq!(
        serialize(&[[1, 2, 3], [0, 65_536, 0]], &[2], &CURVES),
        Err(SerializeError::DepthTooLarge {
            depth: 17,
            max_coordinate: 65_536
        })
    );
    assert_eq!(
        serialize(&[[1, 2, 3], [0, 0, -1], [-2, 0, 0]], &[3], &CURVES),
        Err(SerializeError::NegativeCoordinate {
            point: 1,
            axis: 2,
            value: -1
        })
    );
    assert_eq!(
        serialize(&[[1, 2, 3]], &[], &CURVES),
        Err(SerializeError::NoClouds)
    );
    assert_eq!(
        serialize(&[[1, 2, 3]], &[0, 2], &CURVES),
        Err(SerializeError::Offsets(OffsetsError::Total {
            last: 2,
            points: 1
        }))
    );
    assert_eq!(
        serialize_at_depth(&[[1, 2, 3]], &[1], &CURVES, 17),
        Err(SerializeError::DepthTooLarge {
            depth: 17,
            max_coordinate: 3
        })
    );
}
