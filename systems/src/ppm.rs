//! The panoramic probability map (paper §II-A): region sampling
//! probabilities `F(S_r, T)`, object sub-regions `S_ro` and the stage-0
//! particle allocation `x_r`, `x_ro`, `x_rm`, and how they spread over
//! the map's cells.

use crate::labelling::UNREACHABLE;
use saccade_components::{Gaze, WideCalibration};

/// `F(S_r, T) = P(S_r)·P(T|S_r) / Σ_j P(S_j)·P(T|S_j)`, for every region.
/// All zeros if no region can hold a target.
pub fn sampling_probabilities(p_area: &[f64], prior: &[f64]) -> Vec<f64> {
    let mass: Vec<f64> = p_area.iter().zip(prior).map(|(a, p)| a * p).collect();
    let total: f64 = mass.iter().sum();
    if total <= 0.0 {
        return vec![0.0; mass.len()];
    }
    mass.iter().map(|m| m / total).collect()
}

/// `x_r = F(S_r, T) × N`: the particles of region `S_r`.
pub fn region_allocation(f: f64, n: f64) -> f64 {
    f * n
}

/// `S_ro = π(r·σ_o)²`, in the units of `r` squared.
pub fn sub_region_area(r: f64, sigma_o: f64) -> f64 {
    std::f64::consts::PI * (r * sigma_o).powi(2)
}

/// σ_o of a panorama object. The paper takes the segmenter's confidence as
/// the uncertainty; read literally, surer objects would get wider
/// sub-regions, the opposite of its stated intent ("refining targets with
/// small uncertainty, expanding the search for targets with high
/// uncertainty"), so σ_o = 1 − confidence, kept in [0.05, 1].
pub fn object_sigma(confidence: f64) -> f64 {
    (1.0 - confidence).clamp(0.05, 1.0)
}

/// `x_ro = F(S_ro)·S_ro / (F(S_ro)·S_ro + F(S_r)·S_rm) · x_r` and
/// `x_rm = x_r − Σ x_ro`, with `S_rm = S_r − Σ S_ro`. With several objects
/// in one region the denominator sums all of them, which reduces to the
/// paper's equation for one object.
pub fn object_allocations(x_r: f64, f_r: f64, s_r: f64, f_o: f64, s_ro: &[f64]) -> (Vec<f64>, f64) {
    let s_rm = (s_r - s_ro.iter().sum::<f64>()).max(0.0);
    let denom = f_o * s_ro.iter().sum::<f64>() + f_r * s_rm;
    if denom <= 0.0 {
        return (vec![0.0; s_ro.len()], x_r);
    }
    let x_ro: Vec<f64> = s_ro.iter().map(|s| f_o * s / denom * x_r).collect();
    let x_rm = x_r - x_ro.iter().sum::<f64>();
    (x_ro, x_rm)
}

/// Adds `x` spread evenly over `cells` to `mass`: `x_rm` over its region's
/// cells, `x_ro` over its sub-region's ([`disc_cells`]).
pub fn spread_evenly(mass: &mut [f64], cells: &[u32], x: f64) {
    for &c in cells {
        mass[c as usize] += x / cells.len() as f64;
    }
}

/// The map cells of a sub-region `S_ro`: the reachable cells (`cell_of`,
/// numbered into `gaze`) of a `cols`-wide grid of `cell`-pixel cells whose
/// centre lies within `reach` degrees of `centre`. Only the square of the
/// wide image around the centre that can hold such cells is searched.
pub fn disc_cells(
    centre: Gaze,
    reach: f64,
    wide: &WideCalibration,
    (cols, rows, cell): (usize, usize, usize),
    cell_of: &[u32],
    gaze: &[Gaze],
) -> Vec<u32> {
    let c_px = wide.gaze_to_wide(centre) / cell as f64;
    let span = (reach * wide.px_per_deg * 1.3 / cell as f64).ceil() as i64 + 1;
    let mut inside = Vec::new();
    for row in (c_px.y as i64 - span).max(0)..(c_px.y as i64 + span + 1).min(rows as i64) {
        for col in (c_px.x as i64 - span).max(0)..(c_px.x as i64 + span + 1).min(cols as i64) {
            let c = cell_of[row as usize * cols + col as usize];
            if c != UNREACHABLE && (gaze[c as usize] - centre).length() <= reach {
                inside.push(c);
            }
        }
    }
    inside
}

/// Rounds real allocations to whole particles summing to `n` (largest
/// remainder; ties go to the lower index).
pub fn round_allocations(xs: &[f64], n: u32) -> Vec<u32> {
    let total: f64 = xs.iter().sum();
    if total <= 0.0 || xs.is_empty() {
        return vec![0; xs.len()];
    }
    let scaled: Vec<f64> = xs.iter().map(|x| x / total * n as f64).collect();
    let mut out: Vec<u32> = scaled.iter().map(|x| x.floor() as u32).collect();
    let mut left = n - out.iter().sum::<u32>();
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&a, &b| {
        let (ra, rb) = (scaled[a] - scaled[a].floor(), scaled[b] - scaled[b].floor());
        rb.total_cmp(&ra).then(a.cmp(&b))
    });
    for i in order {
        if left == 0 {
            break;
        }
        out[i] += 1;
        left -= 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    #[test]
    fn x_ro_spreads_evenly_over_the_cells_of_its_disc() {
        // A wide camera of 1 px a degree with no distortion, 1-px cells, a
        // 5 × 5 grid all reachable: a disc of 1° around (2.5°, 2.5°) holds
        // the centre cell and its four neighbours (their centres 1° away),
        // not the diagonal ones (√2°).
        let wide = WideCalibration {
            width: 5,
            height: 5,
            principal_px: [0.0, 0.0],
            axis_gaze: [0.0, 0.0],
            px_per_deg: 1.0,
            k1: 0.0,
            norm_deg: 1.0,
        };
        let cell_of: Vec<u32> = (0..25).collect();
        let gaze: Vec<Gaze> = (0..25)
            .map(|i| DVec2::new((i % 5) as f64 + 0.5, (i / 5) as f64 + 0.5))
            .collect();
        let mut cells = disc_cells(DVec2::splat(2.5), 1.0, &wide, (5, 5, 1), &cell_of, &gaze);
        cells.sort_unstable();
        assert_eq!(cells, [7, 11, 12, 13, 17]);
        let mut mass = vec![0.0; 25];
        spread_evenly(&mut mass, &cells, 2.0);
        assert_eq!(mass[12], 0.4);
        assert_eq!(mass.iter().sum::<f64>(), 2.0);
        // An unreachable cell is never part of it.
        let mut blocked = cell_of.clone();
        blocked[12] = UNREACHABLE;
        let cells = disc_cells(DVec2::splat(2.5), 1.0, &wide, (5, 5, 1), &blocked, &gaze);
        assert!(!cells.contains(&12) && cells.len() == 4);
    }

    #[test]
    fn f_of_s_r_t_by_hand() {
        // Road: 30 % of the image, P(T|road) = 0.85; grass: 70 %, 0.03.
        // F(road) = 0.255 / (0.255 + 0.021) = 0.923913…
        let f = sampling_probabilities(&[0.3, 0.7], &[0.85, 0.03]);
        assert!((f[0] - 0.255 / 0.276).abs() < 1e-12);
        assert!((f[0] + f[1] - 1.0).abs() < 1e-12);
        assert_eq!(sampling_probabilities(&[1.0], &[0.0]), vec![0.0]);
    }

    #[test]
    fn x_r_is_f_times_n() {
        assert!((region_allocation(0.25, 64.0) - 16.0).abs() < 1e-12);
    }

    #[test]
    fn s_ro_by_hand() {
        // r = 50, σ_o = 0.2: π·10² = 314.159…
        assert!((sub_region_area(50.0, 0.2) - 100.0 * std::f64::consts::PI).abs() < 1e-9);
        assert_eq!(object_sigma(0.8), 0.19999999999999996);
        assert_eq!(object_sigma(1.0), 0.05);
    }

    #[test]
    fn x_ro_and_x_rm_by_hand() {
        // x_r = 20, F(S_r) = 0.5, S_r = 1000 px², one object S_ro = 100 px²,
        // F(S_ro) = 1: x_ro = 100 / (100 + 0.5·900) · 20 = 3.6363…, x_rm = 16.3636…
        let (x_ro, x_rm) = object_allocations(20.0, 0.5, 1000.0, 1.0, &[100.0]);
        assert!((x_ro[0] - 2000.0 / 550.0).abs() < 1e-12);
        assert!((x_rm - (20.0 - 2000.0 / 550.0)).abs() < 1e-12);
    }

    #[test]
    fn rounding_keeps_the_total() {
        assert_eq!(round_allocations(&[2.5, 2.5, 5.0], 10), vec![3, 2, 5]);
        assert_eq!(
            round_allocations(&[0.2, 0.3, 0.5], 7).iter().sum::<u32>(),
            7
        );
    }
}
