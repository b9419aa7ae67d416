//! Properties every RoPE must have, checked for the three variants: rotations preserve
//! norms, attention logits depend only on position differences, position zero is the
//! identity, the inverse undoes the rotation, each axis turns only its own dims, and the
//! matrix apply agrees with rotating one head at a time.

use proptest::prelude::*;
use unicorrn_rope::{Rope3d, RopeContinuous2d, RopeTable, RopeVit2d};
use unicorrn_tensor::{Mat, Par};

const EPS: f64 = f32::EPSILON as f64;

/// One of the three variants with a head dimension it accepts.
#[derive(Clone, Debug)]
enum Variant {
    Vit(usize),
    Continuous(usize),
    ThreeD(usize),
}

impl Variant {
    fn head_dim(&self) -> usize {
        match *self {
            Self::Vit(d) | Self::Continuous(d) | Self::ThreeD(d) => d,
        }
    }

    fn axes(&self) -> usize {
        match self {
            Self::Vit(_) | Self::Continuous(_) => 2,
            Self::ThreeD(_) => 3,
        }
    }

    /// The table of `positions` (each `axes()` long). The ViT takes the rounded absolute
    /// values, since its positions are patch indices.
    fn table(&self, positions: &[Vec<f32>]) -> RopeTable {
        match *self {
            Self::Vit(d) => {
                let p: Vec<[u32; 2]> = positions
                    .iter()
                    .map(|p| [p[0].abs().round() as u32, p[1].abs().round() as u32])
                    .collect();
                RopeVit2d::new(d)
                    .expect("valid by construction")
                    .table(&p, Par::Seq)
                    .expect("valid by construction")
            }
            Self::Continuous(d) => {
                let p: Vec<[f32; 2]> = positions.iter().map(|p| [p[0], p[1]]).collect();
                RopeContinuous2d::new(d)
                    .expect("valid by construction")
                    .table(&p, Par::Seq)
                    .expect("valid by construction")
            }
            Self::ThreeD(d) => {
                let p: Vec<[f32; 3]> = positions.iter().map(|p| [p[0], p[1], p[2]]).collect();
                Rope3d::new(d)
                    .expect("valid by construction")
                    .table(&p, Par::Seq)
                    .expect("valid by construction")
            }
        }
    }

    /// The dims of a head that axis `axis` turns.
    fn axis_dims(&self, axis: usize) -> core::ops::Range<usize> {
        match *self {
            Self::Vit(d) | Self::Continuous(d) => axis * d / 2..(axis + 1) * d / 2,
            Self::ThreeD(d) => {
                Rope3d::new(d).expect("valid by construction").axis_dims()[axis].clone()
            }
        }
    }
}

fn variant() -> impl Strategy<Value = Variant> {
    prop_oneof![
        prop::sample::select(vec![4usize, 8, 16, 64]).prop_map(Variant::Vit),
        prop::sample::select(vec![4usize, 8, 12, 48]).prop_map(Variant::Continuous),
        prop::sample::select(vec![2usize, 4, 8, 10, 12, 16, 48]).prop_map(Variant::ThreeD),
    ]
}

/// Integer-valued positions in `[-16, 16]`: exact in f32 for every variant, and small enough
/// to keep the angles' rounding moderate.
fn position(axes: usize) -> impl Strategy<Value = Vec<f32>> {
    prop::collection::vec((-64i32..=64).prop_map(|v| v as f32 / 4.0), axes)
}

fn values(len: usize) -> impl Strategy<Value = Vec<f32>> {
    prop::collection::vec(-2.0f32..2.0, len)
}

/// A variant, `tokens × heads` head vectors and one position per token.
fn case() -> impl Strategy<Value = (Variant, usize, Vec<Vec<f32>>, Vec<f32>)> {
    (variant(), 1usize..5, 1usize..4).prop_flat_map(|(v, tokens, heads)| {
        let d = v.head_dim();
        let axes = v.axes();
        (
            Just(v),
            Just(heads),
            prop::collection::vec(position(axes), tokens),
            values(tokens * heads * d),
        )
    })
}

fn norm2(x: &[f32]) -> f64 {
    x.iter().map(|&v| f64::from(v) * f64::from(v)).sum()
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x) * f64::from(y))
        .sum()
}

fn rotated(table: &RopeTable, token: usize, head: &[f32]) -> Vec<f32> {
    let mut out = head.to_vec();
    table
        .apply_to_head(token, &mut out)
        .expect("valid by construction");
    out
}

/// For the ViT, positions are made non-negative, as [`Variant::table`] does.
fn effective(v: &Variant, p: &[f32]) -> Vec<f32> {
    match v {
        Variant::Vit(_) => p.iter().map(|c| c.abs().round()).collect(),
        _ => p.to_vec(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn every_head_keeps_its_norm((v, heads, pos, x) in case()) {
        let d = v.head_dim();
        let table = v.table(&pos);
        let mut m = Mat::from_vec(x.clone(), pos.len(), heads * d).unwrap();
        table.apply(m.as_mut(), heads, Par::Seq).unwrap();
        for (before, after) in x.chunks(d).zip(m.data().chunks(d)) {
            let (n0, n1) = (norm2(before), norm2(after));
            prop_assert!((n0 - n1).abs() <= 16.0 * EPS * n0 + 1e-30, "{} vs {}", n0, n1);
        }
    }

    #[test]
    fn logits_depend_only_on_the_position_difference(
        v in variant(),
        q in values(64),
        k in values(64),
        p in position(3),
        p2 in position(3),
        c in position(3),
    ) {
        let d = v.head_dim();
        let axes = v.axes();
        let (q, k) = (&q[..d], &k[..d]);
        let (p, p2, c) = (effective(&v, &p[..axes]), effective(&v, &p2[..axes]), effective(&v, &c[..axes]));
        let moved = |p: &[f32]| -> Vec<f32> { p.iter().zip(&c).map(|(a, b)| a + b).collect() };
        let base = v.table(&[p.clone(), p2.clone()]);
        let shifted = v.table(&[moved(&p), moved(&p2)]);
        let l0 = dot(&rotated(&base, 0, q), &rotated(&base, 1, k));
        let l1 = dot(&rotated(&shifted, 0, q), &rotated(&shifted, 1, k));
        // Angles of positions up to 32 carry relative rounding ~eps each; the dot adds d·eps.
        let scale = norm2(q).sqrt() * norm2(k).sqrt();
        let tol = scale * EPS * (8.0 * 4.0 * 32.0 + 4.0 * d as f64) + 1e-30;
        prop_assert!((l0 - l1).abs() <= tol, "{} vs {} (tol {})", l0, l1, tol);
    }

    #[test]
    fn position_zero_is_the_identity((v, heads, pos, x) in case()) {
        let zeros = vec![vec![0.0; v.axes()]; pos.len()];
        let table = v.table(&zeros);
        let mut m = Mat::from_vec(x.clone(), pos.len(), heads * v.head_dim()).unwrap();
        table.apply(m.as_mut(), heads, Par::Seq).unwrap();
        prop_assert_eq!(m.data(), &x[..]);
    }

    #[test]
    fn the_inverse_restores_x((v, heads, pos, x) in case()) {
        let d = v.head_dim();
        let table = v.table(&pos);
        let mut m = Mat::from_vec(x.clone(), pos.len(), heads * d).unwrap();
        table.apply(m.as_mut(), heads, Par::Seq).unwrap();
        let mut back = m.clone();
        table.apply_inverse(back.as_mut(), heads, Par::Seq).unwrap();
        for (a, b) in x.iter().zip(back.data()) {
            prop_assert!((a - b).abs() <= 8.0 * f32::EPSILON * 2.0, "{} vs {}", a, b);
        }
        // For float positions, rotating by −p is the inverse too.
        if !matches!(v, Variant::Vit(_)) {
            let negated: Vec<Vec<f32>> = pos.iter().map(|p| p.iter().map(|c| -c).collect()).collect();
            v.table(&negated).apply(m.as_mut(), heads, Par::Seq).unwrap();
            for (a, b) in x.iter().zip(m.data()) {
                prop_assert!((a - b).abs() <= 8.0 * f32::EPSILON * 2.0, "{} vs {}", a, b);
            }
        }
    }

    #[test]
    fn each_axis_turns_only_its_dims(
        (v, heads, pos, x) in case(),
        axis in 0usize..3,
        delta in 1i32..40,
    ) {
        let d = v.head_dim();
        let axis = axis % v.axes();
        let table = v.table(&pos);
        let moved: Vec<Vec<f32>> = pos
            .iter()
            .map(|p| {
                let mut p = effective(&v, p);
                p[axis] += delta as f32 / 4.0;
                p
            })
            .collect();
        let other = v.table(&moved);
        let (mut a, mut b) = (
            Mat::from_vec(x.clone(), pos.len(), heads * d).unwrap(),
            Mat::from_vec(x, pos.len(), heads * d).unwrap(),
        );
        table.apply(a.as_mut(), heads, Par::Seq).unwrap();
        other.apply(b.as_mut(), heads, Par::Seq).unwrap();
        let dims = v.axis_dims(axis);
        for (ha, hb) in a.data().chunks(d).zip(b.data().chunks(d)) {
            for i in 0..d {
                if !dims.contains(&i) {
                    prop_assert_eq!(ha[i].to_bits(), hb[i].to_bits(), "dim {} of {:?}", i, v);
                }
            }
        }
    }

    #[test]
    fn a_strided_block_changes_only_itself(
        (v, heads, pos, x) in case(),
        left in 0usize..5,
        right in 0usize..5,
        fill in values(1),
    ) {
        let d = v.head_dim();
        let (n, width) = (pos.len(), heads * d);
        let cols = left + width + right;
        let mut wide = Mat::zeros(n, cols);
        for t in 0..n {
            let row = wide.row_mut(t);
            row.fill(fill[0]);
            row[left..left + width].copy_from_slice(&x[t * width..(t + 1) * width]);
        }
        let table = v.table(&pos);
        let mut view = wide.as_mut();
        table.apply(view.columns_mut(left, width).unwrap(), heads, Par::Seq).unwrap();
        let mut packed = Mat::from_vec(x, n, width).unwrap();
        table.apply(packed.as_mut(), heads, Par::Seq).unwrap();
        for t in 0..n {
            let row = wide.row(t);
            prop_assert!(row[..left].iter().chain(&row[left + width..]).all(|&c| c.to_bits() == fill[0].to_bits()));
            prop_assert_eq!(&row[left..left + width], packed.row(t));
        }
    }

    #[test]
    fn many_heads_equal_one_head_at_a_time((v, heads, pos, x) in case()) {
        let d = v.head_dim();
        let (n, width) = (pos.len(), heads * d);
        let table = v.table(&pos);
        let mut all = Mat::from_vec(x.clone(), n, width).unwrap();
        table.apply(all.as_mut(), heads, Par::Seq).unwrap();
        let mut one = Mat::from_vec(x.clone(), n, width).unwrap();
        for h in 0..heads {
            let mut view = one.as_mut();
            table.apply(view.columns_mut(h * d, d).unwrap(), 1, Par::Seq).unwrap();
        }
        prop_assert_eq!(all.data(), one.data());
        for t in 0..n {
            for h in 0..heads {
                let head = &x[t * width + h * d..t * width + (h + 1) * d];
                prop_assert_eq!(&rotated(&table, t, head)[..], &all.row(t)[h * d..(h + 1) * d]);
            }
        }
    }

    #[test]
    fn rope3d_with_d8_ignores_z(
        (xs, z1, z2) in (prop::collection::vec(position(2), 1..6), values(6), values(6)),
        x in values(5 * 8),
    ) {
        let rope = Rope3d::new(8).unwrap();
        let at = |z: &[f32]| -> Vec<[f32; 3]> {
            xs.iter().zip(z).map(|(p, &z)| [p[0], p[1], z * 100.0]).collect()
        };
        let (a, b) = (rope.table(&at(&z1), Par::Seq).unwrap(), rope.table(&at(&z2), Par::Seq).unwrap());
        prop_assert_eq!(&a, &b);
        let n = xs.len();
        let mut m = Mat::from_vec(x[..n * 8].to_vec(), n, 8).unwrap();
        let mut m2 = m.clone();
        a.apply(m.as_mut(), 1, Par::Seq).unwrap();
        b.apply(m2.as_mut(), 1, Par::Seq).unwrap();
        prop_assert_eq!(m, m2);
    }
}
