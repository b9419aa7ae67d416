//! Properties of kNN search and Gaussian kNN pooling, and the fast path against the
//! brute-force reference.
//!
//! Half of the clouds lie on a coarse grid (coordinates in steps of 0.25, exact in f32), so
//! duplicate points, exactly equal distances and axis-aligned planes are common: the cases
//! where a k-d tree's choice among equidistant points would show.

use proptest::prelude::*;
use unicorrn_knn::{Distance, GaussianKnn, KnnError, KnnIndex, knn_reference, pool_reference};
use unicorrn_tensor::{Mat, MatRef, Par};

fn coords(max_rows: usize) -> impl Strategy<Value = Vec<f32>> {
    let grid = prop::collection::vec((0i8..5).prop_map(|v| f32::from(v) * 0.25), 3..=3 * max_rows);
    let uniform = prop::collection::vec(-1.0f32..1.0, 3..=3 * max_rows);
    prop_oneof![grid, uniform].prop_map(|mut v| {
        v.truncate(v.len() / 3 * 3);
        v
    })
}

fn features(n: usize, c: usize, seed: u64) -> Vec<f32> {
    let mut s = seed | 1;
    (0..n * c)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        })
        .collect()
}

fn rows3(v: &[f32]) -> MatRef<'_> {
    MatRef::new(v, v.len() / 3, 3).expect("length is a multiple of 3")
}

fn nearest_both(
    points: &[f32],
    queries: &[f32],
    k: usize,
    par: Par,
) -> (Vec<u32>, Vec<f32>, Vec<u32>, Vec<f32>) {
    let (n, q) = (points.len() / 3, queries.len() / 3);
    let kk = k.min(n);
    let index = KnnIndex::new(rows3(points)).expect("valid points");
    let (mut fi, mut fd) = (vec![0u32; q * kk], vec![0f32; q * kk]);
    assert_eq!(
        index
            .nearest(rows3(queries), k, Distance::Direct, &mut fi, &mut fd, par)
            .expect("valid query"),
        kk
    );
    let (mut ri, mut rd) = (vec![0u32; q * kk], vec![0f32; q * kk]);
    assert_eq!(
        knn_reference(
            rows3(points),
            rows3(queries),
            k,
            Distance::Direct,
            &mut ri,
            &mut rd
        )
        .expect("valid query"),
        kk
    );
    (fi, fd, ri, rd)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// The k-d tree path returns exactly the brute-force neighbours, order and distances,
    /// and pools to the same bits, with duplicates, ties and k > N.
    #[test]
    fn fast_path_equals_brute_force(points in coords(150), queries in coords(30), k in 1usize..12, c in 1usize..5, seed in any::<u64>()) {
        let (fi, fd, ri, rd) = nearest_both(&points, &queries, k, Par::Seq);
        prop_assert_eq!(&fi, &ri);
        prop_assert_eq!(fd.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), rd.iter().map(|d| d.to_bits()).collect::<Vec<_>>());

        let (n, q) = (points.len() / 3, queries.len() / 3);
        let f = features(n, c, seed);
        let fm = MatRef::new(&f, n, c).unwrap();
        let sampler = GaussianKnn::new(k, 0.3).unwrap();
        let kk = sampler.neighbours(n);
        let index = KnnIndex::new(rows3(&points)).unwrap();
        let (mut fast, mut reference) = (Mat::zeros(q, c), Mat::zeros(q, c));
        let (mut fast_idx, mut ref_idx) = (vec![0u32; q * kk], vec![0u32; q * kk]);
        sampler.pool(&index, fm, rows3(&queries), fast.as_mut(), Some(&mut fast_idx), Par::Seq).unwrap();
        pool_reference(&sampler, rows3(&points), fm, rows3(&queries), reference.as_mut(), Some(&mut ref_idx)).unwrap();
        prop_assert_eq!(&fast_idx, &ri);
        prop_assert_eq!(&ref_idx, &ri);
        prop_assert_eq!(fast.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>(), reference.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>());
    }

    /// The brute force is what it claims: sorted by (distance, index), and no point outside
    /// the result is closer than the last neighbour kept (or as close with a lower index).
    #[test]
    fn reference_is_the_exact_k_nearest(points in coords(60), queries in coords(8), k in 1usize..8) {
        let (n, q) = (points.len() / 3, queries.len() / 3);
        let kk = k.min(n);
        let (mut idx, mut dist) = (vec![0u32; q * kk], vec![0f32; q * kk]);
        knn_reference(rows3(&points), rows3(&queries), k, Distance::Direct, &mut idx, &mut dist).unwrap();
        for j in 0..q {
            let y = &queries[3 * j..3 * j + 3];
            let d_of = |i: usize| {
                let x = &points[3 * i..3 * i + 3];
                let s: f32 = (0..3).map(|a| (y[a] - x[a]) * (y[a] - x[a])).fold(0.0, |acc, t| acc + t);
                s.sqrt()
            };
            let row: Vec<(f32, u32)> = (0..kk).map(|t| (dist[j * kk + t], idx[j * kk + t])).collect();
            for t in 0..kk {
                prop_assert_eq!(row[t].0, d_of(row[t].1 as usize));
                if t > 0 {
                    prop_assert!(row[t - 1] < row[t], "not sorted: {:?}", row);
                }
            }
            let last = row[kk - 1];
            for i in 0..n {
                if !row.iter().any(|r| r.1 as usize == i) {
                    prop_assert!((d_of(i), i as u32) > last, "point {} beats {:?}", i, last);
                }
            }
        }
    }

    /// The normalised weights sum to one up to the 1e-8 term when a point is within σ.
    #[test]
    fn weights_sum_to_one_near_a_point(points in coords(80), pick in any::<prop::sample::Index>(), offset in prop::array::uniform3(-0.05f32..0.05), k in 1usize..8) {
        let n = points.len() / 3;
        let j = pick.index(n);
        let query: Vec<f32> = (0..3).map(|a| points[3 * j + a] + offset[a]).collect();
        let ones = vec![1.0f32; n];
        let sampler = GaussianKnn::new(k, 0.1).unwrap();
        let index = KnnIndex::new(rows3(&points)).unwrap();
        let mut out = Mat::zeros(1, 1);
        sampler.pool(&index, MatRef::new(&ones, n, 1).unwrap(), rows3(&query), out.as_mut(), None, Par::Seq).unwrap();
        // The nearest point is within √3·0.05 < σ: Σw ≥ e^{-0.375}, so the 1e-8 costs < 2e-8.
        let tol = 2e-8 + 4.0 * k as f32 * f32::EPSILON;
        prop_assert!((out.row(0)[0] - 1.0).abs() <= tol, "Σŵ = {}", out.row(0)[0]);
    }

    /// Reordering the points (with their features) does not change the pooled descriptor.
    #[test]
    fn invariant_to_permuting_points(points in prop::collection::vec(-1.0f32..1.0, 3..=240), queries in prop::collection::vec(-1.0f32..1.0, 3..=30), k in 1usize..6, seed in any::<u64>(), shuffle in any::<u64>()) {
        let (points, queries) = (&points[..points.len() / 3 * 3], &queries[..queries.len() / 3 * 3]);
        let (n, q, c) = (points.len() / 3, queries.len() / 3, 3);
        let f = features(n, c, seed);
        let mut perm: Vec<usize> = (0..n).collect();
        let mut s = shuffle | 1;
        for i in (1..n).rev() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            perm.swap(i, (s % (i as u64 + 1)) as usize);
        }
        let pp: Vec<f32> = perm.iter().flat_map(|&i| points[3 * i..3 * i + 3].to_vec()).collect();
        let pf: Vec<f32> = perm.iter().flat_map(|&i| f[c * i..c * i + c].to_vec()).collect();
        let sampler = GaussianKnn::new(k, 0.2).unwrap();
        let (mut a, mut b) = (Mat::zeros(q, c), Mat::zeros(q, c));
        let index = KnnIndex::new(rows3(points)).unwrap();
        sampler.pool(&index, MatRef::new(&f, n, c).unwrap(), rows3(queries), a.as_mut(), None, Par::Seq).unwrap();
        let index = KnnIndex::new(rows3(&pp)).unwrap();
        sampler.pool(&index, MatRef::new(&pf, n, c).unwrap(), rows3(queries), b.as_mut(), None, Par::Seq).unwrap();
        for (x, y) in a.data().iter().zip(b.data()) {
            prop_assert!((x - y).abs() <= 1e-6, "{} vs {}", x, y);
        }
    }

    /// With k = N every point is pooled: compare with the formula evaluated in f64.
    #[test]
    fn k_equal_n_pools_everything(points in coords(12), queries in coords(6), seed in any::<u64>(), sigma in 0.2f32..2.0) {
        let (n, q, c) = (points.len() / 3, queries.len() / 3, 2);
        let f = features(n, c, seed);
        let sampler = GaussianKnn::new(n, sigma).unwrap();
        let index = KnnIndex::new(rows3(&points)).unwrap();
        let mut out = Mat::zeros(q, c);
        sampler.pool(&index, MatRef::new(&f, n, c).unwrap(), rows3(&queries), out.as_mut(), None, Par::Seq).unwrap();
        let s2 = 2.0 * f64::from(sigma) * f64::from(sigma);
        for j in 0..q {
            let w: Vec<f64> = (0..n)
                .map(|i| {
                    let d2: f64 = (0..3).map(|a| (f64::from(queries[3 * j + a]) - f64::from(points[3 * i + a])).powi(2)).sum();
                    (-d2 / s2).exp()
                })
                .collect();
            let total: f64 = w.iter().sum::<f64>() + 1e-8;
            for ch in 0..c {
                let want: f64 = (0..n).map(|i| w[i] / total * f64::from(f[i * c + ch])).sum();
                prop_assert!((f64::from(out.row(j)[ch]) - want).abs() <= 1e-5, "{} vs {}", out.row(j)[ch], want);
            }
        }
    }

    /// A query exactly on a point, with σ far below the spacing, returns that point's features.
    #[test]
    fn tiny_sigma_on_a_point_returns_its_features(points in prop::collection::vec(-1.0f32..1.0, 6..=150), pick in any::<prop::sample::Index>(), k in 1usize..6, seed in any::<u64>()) {
        let points = &points[..points.len() / 3 * 3];
        let n = points.len() / 3;
        let j = pick.index(n);
        let p = &points[3 * j..3 * j + 3];
        let min_gap = (0..n).filter(|&i| i != j).map(|i| (0..3).map(|a| (points[3 * i + a] - p[a]).powi(2)).sum::<f32>().sqrt()).fold(f32::INFINITY, f32::min);
        prop_assume!(min_gap > 1e-4);
        let c = 3;
        let f = features(n, c, seed);
        let sampler = GaussianKnn::new(k, 1e-6).unwrap();
        let index = KnnIndex::new(rows3(points)).unwrap();
        let mut out = Mat::zeros(1, c);
        sampler.pool(&index, MatRef::new(&f, n, c).unwrap(), rows3(p), out.as_mut(), None, Par::Seq).unwrap();
        prop_assert_eq!(out.row(0), &f[c * j..c * j + c]);
    }

    /// The matrix-product form ranks like the direct one up to its cancellation error.
    #[test]
    fn matrix_product_form_is_close_to_direct(points in prop::collection::vec(-1.0f32..1.0, 3..=90), queries in prop::collection::vec(-1.0f32..1.0, 3..=15)) {
        let (points, queries) = (&points[..points.len() / 3 * 3], &queries[..queries.len() / 3 * 3]);
        let (n, q) = (points.len() / 3, queries.len() / 3);
        let index = KnnIndex::new(rows3(points)).unwrap();
        let (mut i1, mut d1) = (vec![0u32; q], vec![0f32; q]);
        let (mut i2, mut d2) = (vec![0u32; q], vec![0f32; q]);
        index.nearest(rows3(queries), 1, Distance::Direct, &mut i1, &mut d1, Par::Seq).unwrap();
        index.nearest(rows3(queries), 1, Distance::MatrixProduct, &mut i2, &mut d2, Par::Seq).unwrap();
        let (mut i3, mut d3) = (vec![0u32; q], vec![0f32; q]);
        knn_reference(rows3(points), rows3(queries), 1, Distance::MatrixProduct, &mut i3, &mut d3).unwrap();
        prop_assert_eq!(&i2, &i3);
        prop_assert_eq!(&d2, &d3);
        for t in 0..q {
            // √(cancellation error ~ 8ε) bounds the difference near 0.
            prop_assert!((d1[t] - d2[t]).abs() <= 1e-3, "{} vs {}", d1[t], d2[t]);
        }
        prop_assert!(n >= 1);
    }
}

#[test]
fn many_identical_points_keep_the_lowest_indices() {
    // 1000 copies of one point (far more than kiddo's bucket of 32) among others.
    let mut points = Vec::new();
    for i in 0..1200 {
        let p = if i % 6 == 5 {
            [i as f32 * 0.01, 1.0, 0.0]
        } else {
            [0.5, 0.5, 0.5]
        };
        points.extend_from_slice(&p);
    }
    let queries = [0.5f32, 0.5, 0.5, 0.5, 0.5, 0.6, 3.0, 1.0, 0.0];
    let (fi, fd, ri, rd) = nearest_both(&points, &queries, 4, Par::Seq);
    assert_eq!(fi, ri);
    assert_eq!(fd, rd);
    assert_eq!(&fi[..4], &[0, 1, 2, 3]);
    assert_eq!(&fi[4..8], &[0, 1, 2, 3]);
    // A plane of points: every one of the kept is the lowest index at its distance.
    let plane: Vec<f32> = (0..900)
        .flat_map(|i| [(i % 30) as f32 * 0.1, (i / 30) as f32 * 0.1, 0.0])
        .collect();
    let (fi, _, ri, _) = nearest_both(&plane, &[1.05, 1.05, 0.0, 0.0, 0.0, 1.0], 6, Par::Seq);
    assert_eq!(fi, ri);
}

#[test]
fn threads_give_the_same_answer() {
    let points: Vec<f32> = features(4000, 3, 7)
        .iter()
        .map(|v| (v * 8.0).round() * 0.25)
        .collect();
    let queries: Vec<f32> = features(1500, 3, 9);
    let (seq, _, reference, _) = nearest_both(&points, &queries, 4, Par::Seq);
    let (par, _, _, _) = nearest_both(&points, &queries, 4, Par::threads(2));
    assert_eq!(seq, reference);
    assert_eq!(par, reference);
}

#[test]
fn k_above_n_is_clamped_and_bad_input_is_named() {
    let points = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0];
    let (fi, _, ri, _) = nearest_both(&points, &[0.9, 0.0, 0.0], 5, Par::Seq);
    assert_eq!(fi, [1, 0]);
    assert_eq!(ri, [1, 0]);
    let index = KnnIndex::new(rows3(&points)).unwrap();
    let (mut i, mut d) = ([0u32; 4], [0f32; 4]);
    // The query at the origin, its `k` nearest into `i` and `d`.
    let mut nearest = |k| {
        index.nearest(
            rows3(&[0.0, 0.0, 0.0]),
            k,
            Distance::Direct,
            &mut i,
            &mut d,
            Par::Seq,
        )
    };
    assert!(matches!(nearest(4), Err(KnnError::Tensor(_))));
    assert_eq!(nearest(0), Err(KnnError::ZeroK));
    let bad = [0.0f32, 0.0, 0.0, f32::INFINITY, 0.0, 0.0];
    assert_eq!(
        KnnIndex::new(rows3(&bad)).unwrap_err(),
        KnnError::InvalidCoordinate {
            tensor: "points",
            row: 1
        }
    );
}
