//! The five-point essential-matrix solver in the action-matrix formulation of Stewénius,
//! Engels & Nistér ("Recent developments on direct relative orientation", 2006) — the
//! numerically stable variant of Nistér's algorithm.
//!
//! With normalised image points `q₁`, `q₂` and `q₂ᵀ·E·q₁ = 0`, five correspondences leave a
//! 4-dimensional null space: `E = x·X + y·Y + z·Z + W`. The cubic constraints `det E = 0` and
//! `2·E·Eᵀ·E − tr(E·Eᵀ)·E = 0` give 10 equations in the 20 monomials of degree ≤ 3 in
//! `(x, y, z)`. Eliminating the 10 cubic monomials leaves a 10-dimensional quotient basis
//! `[x², xy, xz, y², yz, z², x, y, z, 1]` on which multiplication by `x` is a 10×10 matrix;
//! its real eigenvectors are the monomial vectors of the (up to 10) solutions.

use alloc::vec::Vec;
use glam::{DMat3, DVec2, DVec3};

use crate::degeneracy::check_spread2;
use crate::eigen::{eigenvalues, eigenvector};
use crate::error::{GeometryError, Result};
use crate::linalg::{smallest_right_singular_vectors, solve_linear};
use crate::math;
use crate::point::{Point2, check_pairs, finite2};

/// Exponents `(x, y, z)` of the 20 monomials of degree ≤ 3: the 10 cubics (eliminated
/// first), then the quotient basis.
const MONOMIALS: [(u8, u8, u8); 20] = [
    (3, 0, 0),
    (2, 1, 0),
    (2, 0, 1),
    (1, 2, 0),
    (1, 1, 1),
    (1, 0, 2),
    (0, 3, 0),
    (0, 2, 1),
    (0, 1, 2),
    (0, 0, 3),
    (2, 0, 0),
    (1, 1, 0),
    (1, 0, 1),
    (0, 2, 0),
    (0, 1, 1),
    (0, 0, 2),
    (1, 0, 0),
    (0, 1, 0),
    (0, 0, 1),
    (0, 0, 0),
];

/// A polynomial in `(x, y, z)` of degree ≤ 3, indexed like [`MONOMIALS`].
type Cubic = [f64; 20];
/// A polynomial of degree ≤ 2 on `MONOMIALS[10..]`: `[x², xy, xz, y², yz, z², x, y, z, 1]`.
type Quadratic = [f64; 10];
/// A polynomial of degree ≤ 1 on `MONOMIALS[16..]`: `[x, y, z, 1]`.
type Linear = [f64; 4];

/// `PRODUCT[i][j]`: index of the monomial `MONOMIALS[i]·MONOMIALS[j]` (or 0 above degree 3,
/// never used: the products below stay within degree 3).
const PRODUCT: [[usize; 20]; 20] = {
    let mut table = [[0; 20]; 20];
    let mut i = 0;
    while i < 20 {
        let mut j = 0;
        while j < 20 {
            let (a, b) = (MONOMIALS[i], MONOMIALS[j]);
            let mut k = 0;
            while k < 20 {
                let m = MONOMIALS[k];
                if m.0 == a.0 + b.0 && m.1 == a.1 + b.1 && m.2 == a.2 + b.2 {
                    table[i][j] = k;
                }
                k += 1;
            }
            j += 1;
        }
        i += 1;
    }
    table
};

fn mul_linear(a: &Linear, b: &Linear) -> Quadratic {
    let mut out = [0.0; 10];
    for i in 0..4 {
        for j in 0..4 {
            out[PRODUCT[16 + i][16 + j] - 10] += a[i] * b[j];
        }
    }
    out
}

fn mul_quadratic(q: &Quadratic, l: &Linear) -> Cubic {
    let mut out = [0.0; 20];
    for i in 0..10 {
        for j in 0..4 {
            out[PRODUCT[10 + i][16 + j]] += q[i] * l[j];
        }
    }
    out
}

fn axpy<const N: usize>(acc: &mut [f64; N], scale: f64, p: &[f64; N]) {
    for (a, b) in acc.iter_mut().zip(p) {
        *a += scale * b;
    }
}

/// The row of the epipolar constraint `q₂ᵀ·E·q₁ = 0` for row-major `vec(E)`.
pub(crate) fn epipolar_row(q1: DVec2, q2: DVec2) -> [f64; 9] {
    [
        q2.x * q1.x,
        q2.x * q1.y,
        q2.x,
        q2.y * q1.x,
        q2.y * q1.y,
        q2.y,
        q1.x,
        q1.y,
        1.0,
    ]
}

/// Row-major 9-vector → matrix.
pub(crate) fn mat_from_row_major(e: &[f64]) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(e[0], e[3], e[6]),
        DVec3::new(e[1], e[4], e[7]),
        DVec3::new(e[2], e[5], e[8]),
    )
}

/// Every essential matrix (unit Frobenius norm) consistent with five or more
/// correspondences of *normalised* image coordinates (`K⁻¹·pixel`), `q₂ᵀ·E·q₁ = 0`.
/// With more than five, the null space is the least-squares one (the four smallest
/// singular vectors).
///
/// # Errors
/// Length mismatch, fewer than 5, NaN; `CoincidentPoints` / `CollinearPoints` for a
/// degenerate image; [`GeometryError::NoSolution`] when the elimination is singular or no
/// real solution exists.
pub fn essential_five_point<P: Point2>(points1: &[P], points2: &[P]) -> Result<Vec<DMat3>> {
    check_pairs("points1", points1.len(), "points2", points2.len(), 5)?;
    let q1 = finite2(points1, "points1")?;
    let q2 = finite2(points2, "points2")?;
    check_spread2(&q1, "points1")?;
    check_spread2(&q2, "points2")?;
    let idx: Vec<usize> = (0..q1.len()).collect();
    let mut out = Vec::new();
    solve(&q1, &q2, &idx, &mut out);
    if out.is_empty() {
        return Err(GeometryError::NoSolution {
            solver: "five-point",
        });
    }
    Ok(out)
}

/// A fixed Householder reflection `I − 2·v·vᵀ/‖v‖²` with `v = (1, 2, 3, 4)`: orthogonal,
/// and no entry is zero.
const MIX: [[f64; 4]; 4] = {
    let v = [1.0, 2.0, 3.0, 4.0];
    let norm_sq = 30.0;
    let mut m = [[0.0; 4]; 4];
    let mut i = 0;
    while i < 4 {
        let mut j = 0;
        while j < 4 {
            let identity = if i == j { 1.0 } else { 0.0 };
            m[i][j] = identity - 2.0 * v[i] * v[j] / norm_sq;
            j += 1;
        }
        i += 1;
    }
    m
};

/// The null-space basis `X, Y, Z, W` turned by [`MIX`].
///
/// The solver looks for `E = x·X + y·Y + z·Z + W`, so it cannot see a solution without a `W`
/// component (a point at infinity of that chart), and such a solution also makes the
/// elimination's cubic block singular. Exact data can put the true `E` there: noise-free
/// sideways motion (`q₂.y = q₁.y`) makes two columns of the constraint matrix equal, the
/// SVD returned an `X` and a `Z` that differ only in those two entries, and the true `E` was
/// `X − Z` exactly: no solution came out at all. Mixed by a fixed reflection with no zero
/// entry, each vector is a combination of all four, and such an `E` gets a `W` component.
fn generic_basis(svd: &[Vec<f64>]) -> [[f64; 9]; 4] {
    core::array::from_fn(|i| {
        core::array::from_fn(|k| (0..4).map(|j| MIX[i][j] * svd[j][k]).sum::<f64>())
    })
}

/// The solver on the correspondences `idx` (≥ 5); pushes solutions into `out`.
pub(crate) fn solve(q1: &[DVec2], q2: &[DVec2], idx: &[usize], out: &mut Vec<DMat3>) {
    let rows: Vec<f64> = idx
        .iter()
        .flat_map(|&i| epipolar_row(q1[i], q2[i]))
        .collect();
    // The SVD's orthonormal null-space basis: a Gauss-Jordan basis of a minimal sample is
    // cheaper but loses digits when its pivot block is ill-conditioned.
    let Some(svd_basis) = smallest_right_singular_vectors(&rows, 9, 4) else {
        return;
    };
    let basis = generic_basis(&svd_basis);
    // Entries of E as linear polynomials x·X + y·Y + z·Z + W.
    let e: [Linear; 9] =
        core::array::from_fn(|k| [basis[0][k], basis[1][k], basis[2][k], basis[3][k]]);
    let at = |r: usize, c: usize| &e[3 * r + c];

    let mut equations: Vec<Cubic> = Vec::with_capacity(10);
    // det E, expanded along the first row.
    let minor = |r1: usize, c1: usize, r2: usize, c2: usize| {
        let mut m = mul_linear(at(r1, c1), at(r2, c2));
        axpy(&mut m, -1.0, &mul_linear(at(r1, c2), at(r2, c1)));
        m
    };
    let mut det = mul_quadratic(&minor(1, 1, 2, 2), at(0, 0));
    axpy(&mut det, -1.0, &mul_quadratic(&minor(1, 0, 2, 2), at(0, 1)));
    axpy(&mut det, 1.0, &mul_quadratic(&minor(1, 0, 2, 1), at(0, 2)));
    equations.push(det);
    // E·Eᵀ (quadratic) and its trace.
    let eet: [Quadratic; 9] = core::array::from_fn(|k| {
        let (r, c) = (k / 3, k % 3);
        let mut acc = [0.0; 10];
        for j in 0..3 {
            axpy(&mut acc, 1.0, &mul_linear(at(r, j), at(c, j)));
        }
        acc
    });
    let mut trace = eet[0];
    axpy(&mut trace, 1.0, &eet[4]);
    axpy(&mut trace, 1.0, &eet[8]);
    // 2·E·Eᵀ·E − tr(E·Eᵀ)·E = 0, entry by entry.
    for r in 0..3 {
        for c in 0..3 {
            let mut eq = mul_quadratic(&trace, at(r, c));
            for a in eq.iter_mut() {
                *a = -*a;
            }
            for j in 0..3 {
                axpy(&mut eq, 2.0, &mul_quadratic(&eet[3 * r + j], at(j, c)));
            }
            equations.push(eq);
        }
    }

    // Gauss-Jordan: [C_cubic | C_rest] → [I | B], i.e. solve C_cubic·B = C_rest.
    let mut a: Vec<f64> = equations
        .iter()
        .flat_map(|p| p[..10].iter().copied())
        .collect();
    let mut b: Vec<f64> = equations
        .iter()
        .flat_map(|p| p[10..].iter().copied())
        .collect();
    if !solve_linear(&mut a, &mut b, 10, 10) {
        return;
    }
    // Action matrix of x on [x², xy, xz, y², yz, z², x, y, z, 1]: x times the first six
    // basis monomials are the cubics x³, x²y, x²z, xy², xyz, xz² (rows 0-5 of the reduced
    // system, `cubic = −B·basis`); x·x, x·y, x·z, x·1 stay in the basis.
    let mut action = [0.0; 100];
    for row in 0..6 {
        for col in 0..10 {
            action[row * 10 + col] = -b[row * 10 + col];
        }
    }
    for (row, target) in [(6, 0), (7, 1), (8, 2), (9, 6)] {
        action[row * 10 + target] = 1.0;
    }
    let Some(values) = eigenvalues(&action, 10) else {
        return;
    };
    for (re, im) in values {
        // Complex pairs are not real solutions (up to rounding of a near-double root).
        if im.abs() > 1e-8 * (1.0 + re.abs()) {
            continue;
        }
        let Some(v) = eigenvector(&action, 10, re) else {
            continue;
        };
        if v[9].abs() < 1e-12 {
            continue;
        }
        let (x, y, z) = (v[6] / v[9], v[7] / v[9], v[8] / v[9]);
        let m: Vec<f64> = (0..9)
            .map(|k| x * basis[0][k] + y * basis[1][k] + z * basis[2][k] + basis[3][k])
            .collect();
        let norm = math::sqrt(m.iter().map(|v| v * v).sum::<f64>());
        if norm.is_finite() && norm > 0.0 {
            out.push(mat_from_row_major(&m) * (1.0 / norm));
        }
    }
}

/// Sampson distance of a correspondence to the epipolar geometry `F` (or `E` in normalised
/// coordinates): the first-order geometric distance, in the units of the points.
pub fn sampson_distance(f: &DMat3, p1: DVec2, p2: DVec2) -> f64 {
    math::sqrt(sampson_sq(f, p1, p2))
}

pub(crate) fn sampson_sq(f: &DMat3, p1: DVec2, p2: DVec2) -> f64 {
    let (x1, x2) = (p1.extend(1.0), p2.extend(1.0));
    let fx1 = *f * x1;
    let ftx2 = f.transpose() * x2;
    let num = x2.dot(fx1);
    let den = fx1.x * fx1.x + fx1.y * fx1.y + ftx2.x * ftx2.x + ftx2.y * ftx2.y;
    if den > 0.0 {
        num * num / den
    } else if num == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

/// The normalised image coordinates of `points` in two cameras, the first at the origin and
/// the second at `x ↦ r·x + t`: the synthetic scenes of the solver tests.
#[cfg(test)]
pub(crate) fn two_views(r: DMat3, t: DVec3, points: &[DVec3]) -> (Vec<DVec2>, Vec<DVec2>) {
    let project = |p: DVec3| p.truncate() / p.z;
    (
        points.iter().map(|&p| project(p)).collect(),
        points.iter().map(|&p| project(r * p + t)).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{frobenius, skew, so3_exp};

    fn max_abs(m: &DMat3) -> f64 {
        m.to_cols_array().iter().fold(0.0, |a, b| a.max(b.abs()))
    }

    #[test]
    fn polynomial_products_track_exponents() {
        // (2x + 3)·(y − z) = 2xy − 2xz + 3y − 3z
        let q = mul_linear(&[2.0, 0.0, 0.0, 3.0], &[0.0, 1.0, -1.0, 0.0]);
        assert_eq!(q, [0.0, 2.0, -2.0, 0.0, 0.0, 0.0, 0.0, 3.0, -3.0, 0.0]);
        // (xy + 1)·z = xyz + z
        let c = mul_quadratic(
            &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            &[0.0, 0.0, 1.0, 0.0],
        );
        assert_eq!(c[4], 1.0);
        assert_eq!(c[18], 1.0);
        assert_eq!(c.iter().filter(|&&v| v != 0.0).count(), 2);
    }

    #[test]
    fn five_points_recover_the_true_essential_matrix() {
        let r = so3_exp(DVec3::new(0.1, -0.2, 0.05));
        let t = DVec3::new(0.8, 0.1, -0.3);
        let e_true = skew(t) * r;
        let e_true = e_true * (1.0 / frobenius(&e_true));
        let pts = [
            DVec3::new(0.2, 0.1, 4.0),
            DVec3::new(-1.0, 0.5, 5.0),
            DVec3::new(0.7, -0.8, 3.0),
            DVec3::new(-0.3, -0.4, 6.0),
            DVec3::new(1.1, 0.9, 4.5),
        ];
        let (q1, q2) = two_views(r, t, &pts);
        let sols = essential_five_point(&q1, &q2).expect("solutions");
        assert!(sols.len() <= 10);
        let best = sols
            .iter()
            .map(|e| max_abs(&(*e - e_true)).min(max_abs(&(*e + e_true))))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-9, "{best}");
        for e in &sols {
            for (a, b) in q1.iter().zip(&q2) {
                assert!(sampson_distance(e, *a, *b) < 1e-9);
            }
        }
    }
}
