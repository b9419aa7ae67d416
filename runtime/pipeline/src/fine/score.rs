//! Step 2 (`_score_cell`, `_weight_pixels`): the partner window of every grid window that
//! holds enough correspondences, and how central each correspondence is in both.

use super::numeric::quantile_sorted;
use super::windows::norm_window;
use super::{MIN_CORRESPONDENCES, MIN_SPREAD, Window};

/// A window that scored: its own corner, its partner's, and a weight per correspondence.
pub(super) struct ScoredCell {
    pub(super) own: Window,
    pub(super) partner: Window,
    pub(super) weights: Vec<f64>,
}

/// `_score_cell`: for each window of one image holding ≥ 10 of the `own` points, the
/// partner window (network size, in the partner image of `partner_size`) centred on the
/// float32 mean of their partners, and the weights `exp(−2|Δown|²)·exp(−2|Δpartner|²)`
/// of the points inside the own window (0 elsewhere), `Δ` in window units.
pub(super) fn score_cells(
    cells: &[Window],
    own: &[[f64; 2]],
    partner: &[[f64; 2]],
    partner_size: (usize, usize),
    window: (usize, usize),
) -> Vec<ScoredCell> {
    let (w, h) = (window.0 as f64, window.1 as f64);
    let mut scored = Vec::new();
    for &cell in cells {
        let (l, t) = (cell.x0 as f64, cell.y0 as f64);
        let (r, b) = ((cell.x0 + window.0) as f64, (cell.y0 + window.1) as f64);
        let inside: Vec<usize> = (0..own.len())
            .filter(|&i| {
                let [x, y] = own[i];
                l <= x && x < r && t <= y && y < b
            })
            .collect();
        if inside.len() < MIN_CORRESPONDENCES {
            continue;
        }
        let own32 = as_f32(own, &inside);
        let partner32 = as_f32(partner, &inside);
        // `np.nanmean` in float32: a float32 running sum, divided in float64, stored in float32.
        let count = inside.len() as f64;
        let centre = [0, 1].map(|a| {
            let sum = partner32.iter().fold(0.0f32, |s, p| s + p[a]);
            f64::from((f64::from(sum) / count) as f32)
        });
        let spread_own = robust_spread(&own32);
        let spread_partner = robust_spread(&partner32);
        // Partner cell size `cell_size · spread₂ / spread₁`; with the size forced only its
        // rounding reaches the window, through `norm_window`'s arithmetic.
        let size = [
            (w * spread_partner[0]) / spread_own[0],
            (h * spread_partner[1]) / spread_own[1],
        ];
        let partner_cell = [
            centre[0] - size[0] / 2.0,
            centre[1] - size[1] / 2.0,
            centre[0] + size[0] / 2.0,
            centre[1] + size[1] / 2.0,
        ];
        let partner_window = norm_window(partner_cell, partner_size, window);
        let mut weights = vec![0.0f64; own.len()];
        for &i in &inside {
            weights[i] =
                centrality(cell, window, own[i]) * centrality(partner_window, window, partner[i]);
        }
        scored.push(ScoredCell {
            own: cell,
            partner: partner_window,
            weights,
        });
    }
    scored
}

/// `_weight_pixels` for one point: `exp(−2·|(centre − p)/(w, h)|²)`.
fn centrality(cell: Window, window: (usize, usize), p: [f64; 2]) -> f64 {
    let cx = (cell.x0 as f64 + (cell.x0 + window.0) as f64) / 2.0;
    let cy = (cell.y0 as f64 + (cell.y0 + window.1) as f64) / 2.0;
    let dx = (cx - p[0]) / window.0 as f64;
    let dy = (cy - p[1]) / window.1 as f64;
    (-2.0 * (dx * dx + dy * dy)).exp()
}

/// `clip(q90 − q10, 20)` per axis, on float32 samples.
fn robust_spread(points: &[[f32; 2]]) -> [f64; 2] {
    [0, 1].map(|a| {
        let mut v: Vec<f32> = points.iter().map(|p| p[a]).collect();
        v.sort_by(f32::total_cmp);
        let lo = quantile_sorted(&v, 0.1).unwrap_or(0.0);
        let hi = quantile_sorted(&v, 0.9).unwrap_or(0.0);
        (hi - lo).max(MIN_SPREAD)
    })
}

/// The float32 copies `_score_cell` makes of the selected points.
fn as_f32(points: &[[f64; 2]], selected: &[usize]) -> Vec<[f32; 2]> {
    selected
        .iter()
        .map(|&i| points[i].map(|v| v as f32))
        .collect()
}
