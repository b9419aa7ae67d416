//! Real roots of low-degree polynomials.

use crate::math;

/// Real roots of `a·x³ + b·x² + c·x + d` (falls back to the quadratic when `a == 0`), each
/// polished by two Newton steps. Returns the roots and their count.
pub(crate) fn cubic_real_roots(a: f64, b: f64, c: f64, d: f64) -> ([f64; 3], usize) {
    let mut roots = [0.0; 3];
    if a == 0.0 {
        let (r, n) = quadratic_real_roots(b, c, d);
        roots[..2].copy_from_slice(&r);
        return (roots, n);
    }
    let (p, q, r) = (b / a, c / a, d / a);
    // Cardano / Viète on the depressed form of x³ + p·x² + q·x + r.
    let big_q = (p * p - 3.0 * q) / 9.0;
    let big_r = (2.0 * p * p * p - 9.0 * p * q + 27.0 * r) / 54.0;
    let q3 = big_q * big_q * big_q;
    let n = if big_r * big_r < q3 {
        let theta = math::acos((big_r / math::sqrt(q3)).clamp(-1.0, 1.0));
        let m = -2.0 * math::sqrt(big_q);
        let tau = core::f64::consts::TAU;
        for (k, root) in roots.iter_mut().enumerate() {
            *root = m * math::cos((theta + tau * k as f64) / 3.0) - p / 3.0;
        }
        3
    } else {
        let s = math::cbrt(big_r.abs() + math::sqrt(big_r * big_r - q3));
        let big_a = if big_r > 0.0 { -s } else { s };
        let big_b = if big_a == 0.0 { 0.0 } else { big_q / big_a };
        roots[0] = big_a + big_b - p / 3.0;
        1
    };
    for root in &mut roots[..n] {
        for _ in 0..2 {
            let f = ((*root + p) * *root + q) * *root + r;
            let df = (3.0 * *root + 2.0 * p) * *root + q;
            if df != 0.0 {
                let step = f / df;
                if step.is_finite() {
                    *root -= step;
                }
            }
        }
    }
    (roots, n)
}

/// Real roots of `a·x² + b·x + c` (linear when `a == 0`), in the cancellation-free form.
pub(crate) fn quadratic_real_roots(a: f64, b: f64, c: f64) -> ([f64; 2], usize) {
    if a == 0.0 {
        return if b == 0.0 {
            ([0.0; 2], 0)
        } else {
            ([-c / b, 0.0], 1)
        };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return ([0.0; 2], 0);
    }
    let q = -0.5
        * (b + if b < 0.0 {
            -math::sqrt(disc)
        } else {
            math::sqrt(disc)
        });
    if q == 0.0 {
        return ([0.0, 0.0], 2);
    }
    ([q / a, c / q], 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted(r: ([f64; 3], usize)) -> alloc::vec::Vec<f64> {
        let mut v = r.0[..r.1].to_vec();
        v.sort_by(f64::total_cmp);
        v
    }

    #[test]
    fn cubic_with_three_and_one_real_roots() {
        // 2(x − 1)(x + 2)(x − 3.5)
        let r = sorted(cubic_real_roots(2.0, -5.0, -11.0, 14.0));
        assert_eq!(r.len(), 3);
        for (got, want) in r.iter().zip([-2.0, 1.0, 3.5]) {
            assert!((got - want).abs() < 1e-12, "{r:?}");
        }
        // (x − 2)(x² + 1)
        let r = sorted(cubic_real_roots(1.0, -2.0, 1.0, -2.0));
        assert_eq!(r.len(), 1);
        assert!((r[0] - 2.0).abs() < 1e-12);
        // Degenerate leading coefficient: x² − 1.
        assert_eq!(sorted(cubic_real_roots(0.0, 1.0, 0.0, -1.0)).len(), 2);
    }

    #[test]
    fn quadratic_is_stable() {
        let (r, n) = quadratic_real_roots(1.0, -1e8, 1.0);
        assert_eq!(n, 2);
        let small = r[0].min(r[1]);
        assert!((small - 1e-8).abs() < 1e-20);
        assert_eq!(quadratic_real_roots(1.0, 0.0, 1.0).1, 0);
    }
}
