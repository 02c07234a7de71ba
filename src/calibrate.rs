//! The wide camera's calibration (wide px ↔ gaze) from the rig itself:
//! gaze at a grid of mirror positions, find each search frame in the
//! panorama, and fit the lens model of [`WideCalibration`] to the pairs.
//!
//! A search frame, shrunk to the panorama's scale, is found by normalised
//! cross-correlation in a window around where the current calibration puts
//! it, with a parabola through the peak for the sub-pixel position. The
//! fit is Gauss–Newton over the principal point, the scale and the radial
//! distortion; the axis gaze stays as given (it only renames which gaze
//! lands on the principal point).

use glam::DVec2;
use saccade_components::{
    Frame, Gaze, Mirror, RigTime, SearchCamera, SearchOptics, WideCalibration, WideCamera,
};

/// A gaze and where its frame's centre lies in the panorama.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    pub gaze: Gaze,
    pub wide_px: DVec2,
    /// Normalised cross-correlation at the match, −1 to 1.
    pub score: f64,
}

/// What a calibration found.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibrated {
    pub calibration: WideCalibration,
    pub pairs: Vec<Correspondence>,
    /// Grid gazes whose frame was not found well enough to use.
    pub rejected: usize,
    /// RMS distance, px, of the pairs from the fitted model, and from the
    /// calibration it started from.
    pub rms_px: f64,
    pub rms_before_px: f64,
}

/// Grey levels of a frame.
pub fn grey(f: &Frame) -> Vec<f32> {
    f.rgb
        .chunks_exact(3)
        .map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 3.0)
        .collect()
}

/// A grey image shrunk to `w`×`h` by averaging the source pixels each
/// output pixel covers.
pub fn shrink(src: &[f32], sw: usize, sh: usize, w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        let (y0, y1) = (y * sh / h, ((y + 1) * sh / h).max(y * sh / h + 1));
        for x in 0..w {
            let (x0, x1) = (x * sw / w, ((x + 1) * sw / w).max(x * sw / w + 1));
            let mut sum = 0.0;
            for yy in y0..y1 {
                sum += src[yy * sw + x0..yy * sw + x1].iter().sum::<f32>();
            }
            out[y * w + x] = sum / ((y1 - y0) * (x1 - x0)) as f32;
        }
    }
    out
}

/// Normalised cross-correlation of `t` (`tw`×`th`) with `img` at top-left
/// `(x, y)`.
fn ncc(t: &[f32], tw: usize, th: usize, img: &[f32], iw: usize, x: usize, y: usize) -> f64 {
    let n = (tw * th) as f64;
    let (mut si, mut sii, mut sti) = (0.0f64, 0.0f64, 0.0f64);
    let tm = t.iter().map(|&v| v as f64).sum::<f64>() / n;
    let mut stt = 0.0;
    for j in 0..th {
        let row = &img[(y + j) * iw + x..(y + j) * iw + x + tw];
        for (i, &v) in row.iter().enumerate() {
            let (a, b) = (t[j * tw + i] as f64 - tm, v as f64);
            si += b;
            sii += b * b;
            sti += a * b;
            stt += a * a;
        }
    }
    let var_i = sii - si * si / n;
    if stt <= 1e-9 || var_i <= 1e-9 {
        return -1.0;
    }
    sti / (stt.sqrt() * var_i.sqrt())
}

/// Where the centre of template `t` best matches `img` within `radius` px
/// of `around`, with the peak's score; sub-pixel by a parabola per axis.
pub fn locate(
    t: &[f32],
    (tw, th): (usize, usize),
    img: &[f32],
    (iw, ih): (usize, usize),
    around: DVec2,
    radius: i64,
) -> Option<(DVec2, f64)> {
    let half = DVec2::new(tw as f64, th as f64) / 2.0;
    let c = (around - half).round();
    let (x_lo, x_hi) = (
        (c.x as i64 - radius).max(0),
        (c.x as i64 + radius).min(iw as i64 - tw as i64),
    );
    let (y_lo, y_hi) = (
        (c.y as i64 - radius).max(0),
        (c.y as i64 + radius).min(ih as i64 - th as i64),
    );
    if x_lo > x_hi || y_lo > y_hi {
        return None;
    }
    let (cols, rows) = ((x_hi - x_lo + 1) as usize, (y_hi - y_lo + 1) as usize);
    let mut scores = vec![-1.0; cols * rows];
    for j in 0..rows {
        for i in 0..cols {
            scores[j * cols + i] = ncc(t, tw, th, img, iw, x_lo as usize + i, y_lo as usize + j);
        }
    }
    let best =
        (0..scores.len()).max_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(b.cmp(&a)))?;
    let (bi, bj) = (best % cols, best / cols);
    let at = |i: usize, j: usize| scores[j * cols + i];
    let vertex = |l: f64, m: f64, r: f64| {
        let d = l - 2.0 * m + r;
        if d.abs() < 1e-12 {
            0.0
        } else {
            (0.5 * (l - r) / d).clamp(-0.5, 0.5)
        }
    };
    let dx = if bi > 0 && bi + 1 < cols {
        vertex(at(bi - 1, bj), at(bi, bj), at(bi + 1, bj))
    } else {
        0.0
    };
    let dy = if bj > 0 && bj + 1 < rows {
        vertex(at(bi, bj - 1), at(bi, bj), at(bi, bj + 1))
    } else {
        0.0
    };
    let top_left = DVec2::new(
        (x_lo + bi as i64) as f64 + dx,
        (y_lo + bj as i64) as f64 + dy,
    );
    // A pixel's centre is at +0.5: the template's centre in continuous px.
    Some((top_left + half, scores[best]))
}

/// RMS distance of the pairs from `cal`'s prediction, px.
pub fn rms_px(cal: &WideCalibration, pairs: &[Correspondence]) -> f64 {
    let n = pairs.len().max(1) as f64;
    (pairs
        .iter()
        .map(|p| (cal.gaze_to_wide(p.gaze) - p.wide_px).length_squared())
        .sum::<f64>()
        / n)
        .sqrt()
}

fn with(cal: &WideCalibration, x: [f64; 4]) -> WideCalibration {
    WideCalibration {
        principal_px: [x[0], x[1]],
        px_per_deg: x[2],
        k1: x[3],
        ..cal.clone()
    }
}

/// Gauss–Newton over principal point, scale and k1 from `guess`.
pub fn fit_wide_calibration(guess: &WideCalibration, pairs: &[Correspondence]) -> WideCalibration {
    let mut x = [
        guess.principal_px[0],
        guess.principal_px[1],
        guess.px_per_deg,
        guess.k1,
    ];
    let steps = [1e-3, 1e-3, 1e-5, 1e-7];
    for _ in 0..20 {
        let cal = with(guess, x);
        // Normal equations JᵀJ δ = −Jᵀr, Jacobian by central differences.
        let mut jtj = [[0.0; 4]; 4];
        let mut jtr = [0.0; 4];
        for p in pairs {
            let r = cal.gaze_to_wide(p.gaze) - p.wide_px;
            let cols: Vec<DVec2> = (0..4)
                .map(|k| {
                    let (mut a, mut b) = (x, x);
                    a[k] += steps[k];
                    b[k] -= steps[k];
                    (with(guess, a).gaze_to_wide(p.gaze) - with(guess, b).gaze_to_wide(p.gaze))
                        / (2.0 * steps[k])
                })
                .collect();
            for i in 0..4 {
                jtr[i] += cols[i].dot(r);
                for j in 0..4 {
                    jtj[i][j] += cols[i].dot(cols[j]);
                }
            }
        }
        let Some(delta) = solve4(jtj, jtr.map(|v| -v)) else {
            break;
        };
        for k in 0..4 {
            x[k] += delta[k];
        }
        if delta.iter().zip(steps).all(|(d, s)| d.abs() < s * 1e-3) {
            break;
        }
    }
    with(guess, x)
}

/// Solves a 4×4 system by Gaussian elimination with partial pivoting.
fn solve4(mut a: [[f64; 4]; 4], mut b: [f64; 4]) -> Option<[f64; 4]> {
    for c in 0..4 {
        let p = (c..4).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let pivot = a[c];
        for r in c + 1..4 {
            let f = a[r][c] / pivot[c];
            for (v, p) in a[r].iter_mut().zip(pivot).skip(c) {
                *v -= f * p;
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 4];
    for r in (0..4).rev() {
        let s: f64 = (r + 1..4).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

/// The grid's gazes: `cols`×`rows` evenly over ±`span` degrees.
pub fn grid(cols: usize, rows: usize, span: DVec2) -> Vec<Gaze> {
    let at = |i: usize, n: usize, s: f64| {
        if n < 2 {
            0.0
        } else {
            -s + 2.0 * s * i as f64 / (n - 1) as f64
        }
    };
    (0..rows)
        .flat_map(|j| (0..cols).map(move |i| DVec2::new(at(i, cols, span.x), at(j, rows, span.y))))
        .collect()
}

/// Calibrates the wide camera against the mirror and search camera.
pub fn calibrate(
    mirror: &mut dyn Mirror,
    camera: &mut dyn SearchCamera,
    wide: &mut dyn WideCamera,
    guess: &WideCalibration,
    optics: &SearchOptics,
    gazes: &[Gaze],
) -> Result<Calibrated, String> {
    let pano = wide.capture(RigTime::ZERO).map_err(|e| e.to_string())?;
    let (iw, ih) = (pano.width as usize, pano.height as usize);
    let img = grey(&pano);
    // The search frame's size in panorama pixels.
    let scale = optics.alpha_deg_per_px * guess.px_per_deg;
    let (tw, th) = (
        (optics.width as f64 * scale).round().max(8.0) as usize,
        (optics.height as f64 * scale).round().max(8.0) as usize,
    );
    let mut now = RigTime(1_000_000);
    let mut pairs = Vec::new();
    let mut rejected = 0;
    for &g in gazes {
        let out = crate::source::rig::acquire_gaze(mirror, camera, &mut now, g)
            .map_err(|e| e.to_string())?;
        let Ok(frame) = out.frame else {
            rejected += 1;
            continue;
        };
        let t = shrink(
            &grey(&frame),
            frame.width as usize,
            frame.height as usize,
            tw,
            th,
        );
        let around = guess.gaze_to_wide(out.mirror.to);
        match locate(&t, (tw, th), &img, (iw, ih), around, 60) {
            Some((px, score)) if score >= 0.6 => pairs.push(Correspondence {
                gaze: out.mirror.to,
                wide_px: px,
                score,
            }),
            _ => rejected += 1,
        }
    }
    if pairs.len() < 6 {
        return Err(format!(
            "only {} of {} grid gazes were found in the panorama (6 are needed): is the \
             calibration's guess within 60 px, and is the scene textured?",
            pairs.len(),
            gazes.len()
        ));
    }
    let found = pairs.len();
    let (calibration, pairs) = robust_fit(guess, pairs);
    rejected += found - pairs.len();
    Ok(Calibrated {
        rms_px: rms_px(&calibration, &pairs),
        rms_before_px: rms_px(guess, &pairs),
        calibration,
        pairs,
        rejected,
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Fits the model to the pairs, leaving out false matches (a frame found
/// on a look-alike patch of a repetitive scene): first the guess moved by
/// the median offset, which mismatches do not sway, keeps pairs within
/// 25 px; then each refit keeps pairs within four median residuals (at
/// least 2 px) of the last.
pub fn robust_fit(
    guess: &WideCalibration,
    pairs: Vec<Correspondence>,
) -> (WideCalibration, Vec<Correspondence>) {
    let offset = |p: &Correspondence| p.wide_px - guess.gaze_to_wide(p.gaze);
    let shift = DVec2::new(
        median(pairs.iter().map(|p| offset(p).x).collect()),
        median(pairs.iter().map(|p| offset(p).y).collect()),
    );
    let mut cal = WideCalibration {
        principal_px: (DVec2::from(guess.principal_px) + shift).to_array(),
        ..guess.clone()
    };
    let residual =
        |c: &WideCalibration, p: &Correspondence| (c.gaze_to_wide(p.gaze) - p.wide_px).length();
    let mut limit = 25.0;
    let mut kept: Vec<Correspondence> = Vec::new();
    for _ in 0..5 {
        let next: Vec<Correspondence> = pairs
            .iter()
            .copied()
            .filter(|p| residual(&cal, p) <= limit)
            .collect();
        if next.len() < 6 || next == kept {
            break;
        }
        kept = next;
        cal = fit_wide_calibration(&cal, &kept);
        limit = (4.0 * median(kept.iter().map(|p| residual(&cal, p)).collect())).max(2.0);
    }
    if kept.len() < 6 {
        return (fit_wide_calibration(guess, &pairs), pairs);
    }
    (cal, kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_known_lens_from_exact_pairs() {
        let truth = WideCalibration::default();
        let pairs: Vec<Correspondence> = grid(6, 5, DVec2::new(18.0, 15.0))
            .into_iter()
            .map(|g| Correspondence {
                gaze: g,
                wide_px: truth.gaze_to_wide(g),
                score: 1.0,
            })
            .collect();
        let guess = WideCalibration {
            principal_px: [740.0, 580.0],
            px_per_deg: 28.0,
            k1: 0.0,
            ..truth.clone()
        };
        let fit = fit_wide_calibration(&guess, &pairs);
        assert!(rms_px(&fit, &pairs) < 1e-6, "{}", rms_px(&fit, &pairs));
        assert!((fit.px_per_deg - 30.0).abs() < 1e-6);
        assert!((fit.k1 + 0.02).abs() < 1e-6);
    }

    #[test]
    fn a_shifted_patch_is_found_to_a_fraction_of_a_pixel() {
        // A smooth blob image; the template is its window at (40.5, 30.5).
        let (iw, ih) = (100, 80);
        let img: Vec<f32> = (0..iw * ih)
            .map(|i| {
                let (x, y) = ((i % iw) as f32, (i / iw) as f32);
                (x * 0.31).sin() * 40.0 + (y * 0.23).cos() * 30.0 + ((x + y) * 0.07).sin() * 20.0
            })
            .collect();
        let (tw, th) = (16, 12);
        let t: Vec<f32> = (0..th)
            .flat_map(|j| (0..tw).map(move |i| (i, j)))
            .map(|(i, j)| img[(22 + j) * iw + 30 + i])
            .collect();
        // Its centre is at (30 + 8, 22 + 6) in continuous pixels.
        let (p, score) = locate(&t, (tw, th), &img, (iw, ih), DVec2::new(45.0, 25.0), 20).unwrap();
        assert!((p - DVec2::new(38.0, 28.0)).length() < 0.15, "{p}");
        assert!(score > 0.999);
    }

    #[test]
    fn the_simulators_lens_is_recovered_from_its_own_frames() {
        use crate::sim::{
            Knobs, Preset, SceneRenderer, SimFaults, SimMirror, SimSearchCamera, SimWideCamera,
            generate,
        };
        use saccade_components::{CameraTiming, MirrorModel};
        let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).unwrap();
        let truth = WideCalibration::default();
        let optics = SearchOptics::default();
        let r = std::sync::Arc::new(SceneRenderer::new(scene, truth.clone(), optics));
        let faults = SimFaults::default();
        let mut mirror = SimMirror::new(MirrorModel::default(), &faults, 0);
        let mut cam = SimSearchCamera::new(r.clone(), CameraTiming::SEARCH, &faults, 0);
        let mut wide = SimWideCamera::new(r, CameraTiming::WIDE);
        // A guess 20 px off with the wrong scale and distortion.
        let guess = WideCalibration {
            principal_px: [735.0, 588.0],
            px_per_deg: 29.0,
            k1: -0.005,
            ..truth.clone()
        };
        let gazes = grid(7, 5, DVec2::new(14.0, 10.0));
        let out = calibrate(&mut mirror, &mut cam, &mut wide, &guess, &optics, &gazes).unwrap();
        let worst = |c: &WideCalibration| {
            grid(9, 7, DVec2::new(15.0, 11.0))
                .iter()
                .map(|&g| (c.gaze_to_wide(g) - truth.gaze_to_wide(g)).length())
                .fold(0.0, f64::max)
        };
        assert!(
            out.pairs.len() >= 25,
            "{} found, {} rejected",
            out.pairs.len(),
            out.rejected
        );
        assert!(worst(&guess) > 15.0, "the guess is off: {}", worst(&guess));
        assert!(
            worst(&out.calibration) < 1.0,
            "fitted within a pixel everywhere: {} (rms {} px)",
            worst(&out.calibration),
            out.rms_px
        );
    }

    #[test]
    fn shrinking_averages_blocks() {
        let src = [1.0, 3.0, 5.0, 7.0, 1.0, 3.0, 5.0, 7.0];
        assert_eq!(shrink(&src, 4, 2, 2, 1), vec![2.0, 6.0]);
    }
}
