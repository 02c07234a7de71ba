//! The built-in search-frame detector.
//!
//! On a 2×2-averaged frame it marks pixels whose colour belongs to no ground
//! (or looks like window glass), closes small gaps, and takes each blob's
//! oriented extent from its second moments. A blob is scored as a car by
//! its size, elongation, fill and the window glass inside it — containers
//! and painted patches in car colours have no windows. A car partly behind
//! foliage or another object is boxed on what shows (the truth scoring
//! matches, DESIGN §9); σ grows on the edges an occluder or the frame edge
//! cuts, for ragged outlines and for faint ones.

mod masks;
#[cfg(test)]
mod tests;

use super::palette::{LabelSet, ground_distance};
use glam::DVec2;
use masks::{blobs, box_filter, close, morph};
use saccade_components::Frame;
use saccade_components::detect::{DetectError, Detection, Detector};

pub struct BuiltinDetector {
    /// Quantised colour (5 bits a channel) → distance to the nearest ground.
    ground: Vec<u8>,
    /// Quantised colour → looks like window glass.
    glass: Vec<bool>,
    /// Quantised colour → looks like foliage (what hides cars outdoors).
    foliage: Vec<bool>,
    threshold: u8,
}

impl BuiltinDetector {
    pub fn new(labels: LabelSet) -> Self {
        let protos = labels.prototypes();
        let mut ground = vec![0u8; 1 << 15];
        let mut glass = vec![false; 1 << 15];
        let mut foliage = vec![false; 1 << 15];
        for q in 0..(1usize << 15) {
            let c = [
                ((q >> 10) & 31) as f32 * 8.0 + 4.0,
                ((q >> 5) & 31) as f32 * 8.0 + 4.0,
                (q & 31) as f32 * 8.0 + 4.0,
            ];
            ground[q] = ground_distance(protos, c).min(255.0) as u8;
            glass[q] = super::palette::is_glass(c);
            let lum = (c[0] + c[1] + c[2]) / 3.0;
            // Leaves are green: black and navy paint lie nearer the tree's
            // colour than any other ground's, but are no foliage.
            let greenish = c[1] > c[0] + 8.0 && c[1] > c[2] + 8.0;
            let green = c[1] > c[0] + 15.0 && c[1] > c[2] + 15.0;
            foliage[q] = (greenish
                && super::palette::nearest(protos, c, 12.0).0.label
                    == saccade_components::Label::Tree)
                || (green && lum < 80.0);
        }
        BuiltinDetector {
            ground,
            glass,
            foliage,
            threshold: 40,
        }
    }
}

#[inline]
fn quantise(c: [u8; 3]) -> usize {
    ((c[0] as usize >> 3) << 10) | ((c[1] as usize >> 3) << 5) | (c[2] as usize >> 3)
}

impl Detector for BuiltinDetector {
    fn name(&self) -> &str {
        "builtin"
    }

    fn detect(&mut self, frames: &[&Frame]) -> Result<Vec<Vec<Detection>>, DetectError> {
        frames
            .iter()
            .map(|f| {
                if f.width < 16 || f.height < 16 || f.rgb.len() != (f.width * f.height * 3) as usize
                {
                    return Err(DetectError {
                        detector: "builtin".into(),
                        message: format!(
                            "frame of {}×{} pixels is too small or malformed",
                            f.width, f.height
                        ),
                    });
                }
                Ok(self.detect_frame(f))
            })
            .collect()
    }
}

/// Per half-resolution pixel: 0 background, 1 non-ground colour, 2 glass.
const BG: u8 = 0;
const FG: u8 = 1;
const GLASS_PX: u8 = 2;

impl BuiltinDetector {
    fn detect_frame(&self, f: &Frame) -> Vec<Detection> {
        let (w, h) = (f.width as usize, f.height as usize);
        let (hw, hh) = (w / 2, h / 2);
        let mut mask = vec![BG; hw * hh];
        let mut strength = vec![0u8; hw * hh];
        let mut leaves = vec![false; hw * hh];
        for y in 0..hh {
            let r0 = &f.rgb[3 * (2 * y) * w..];
            let r1 = &f.rgb[3 * (2 * y + 1) * w..];
            for x in 0..hw {
                let i = 6 * x;
                let avg = |k: usize| {
                    ((r0[i + k] as u16
                        + r0[i + 3 + k] as u16
                        + r1[i + k] as u16
                        + r1[i + 3 + k] as u16
                        + 2)
                        / 4) as u8
                };
                let q = quantise([avg(0), avg(1), avg(2)]);
                let s = self.ground[q];
                strength[y * hw + x] = s;
                leaves[y * hw + x] = self.foliage[q];
                mask[y * hw + x] = if self.glass[q] {
                    GLASS_PX
                } else if s >= self.threshold && !self.foliage[q] {
                    FG
                } else {
                    BG
                };
            }
        }
        // Cars of any colour: from the layout of their windows.
        let glass: Vec<bool> = mask.iter().map(|&m| m == GLASS_PX).collect();
        // Speckles of bluish asphalt go (opening); then windscreen, side and
        // rear windows merge into one hull (closing).
        let glass = morph(&morph(&glass, hw, hh, false), hw, hh, true);
        let hull = box_filter(&box_filter(&glass, hw, hh, 8, true), hw, hh, 8, false);
        let mut found: Vec<(Detection, bool)> = blobs(&hull, hw, hh, 8)
            .into_iter()
            .filter_map(|b| car_from_glass(&b, &glass, hw, hh))
            .map(|d| (d, false))
            .collect();
        // Cars whose paint differs from the ground: from the blob's extent.
        // Paint blobs include the cleaned glass, not the speckles.
        for (m, &g) in mask.iter_mut().zip(&glass) {
            if *m == GLASS_PX && !g {
                *m = BG;
            }
        }
        let on: Vec<bool> = mask.iter().map(|&m| m != BG).collect();
        let closed = close(&on, hw, hh);
        let paint_blobs = blobs(&closed, hw, hh, 20);
        let mut owner = vec![u32::MAX; hw * hh];
        for (k, b) in paint_blobs.iter().enumerate() {
            for &i in b {
                owner[i] = k as u32;
            }
        }
        for (k, b) in paint_blobs.iter().enumerate() {
            let occluded = Occlusion {
                owner: &owner,
                leaves: &leaves,
                closed: &closed,
                me: k as u32,
                hw,
                hh,
            }
            .edges(b);
            if let Some(d) = score_blob(b, &mask, &strength, occluded, hw, hh) {
                found.push((d, occluded.iter().any(|&o| o)));
            }
        }
        merge_hypotheses(found)
    }
}

/// Where a blob meets an occluder (foliage or another blob): a car cut
/// there may go on unseen, as one cut by the frame edge may. The box stays
/// on what is visible — that is what the pixels show and what scoring
/// matches — and those edges get a large σ.
struct Occlusion<'a> {
    owner: &'a [u32],
    leaves: &'a [bool],
    closed: &'a [bool],
    me: u32,
    hw: usize,
    hh: usize,
}

impl Occlusion<'_> {
    fn hides(&self, x: i64, y: i64) -> bool {
        if x < 0 || y < 0 || x as usize >= self.hw || y as usize >= self.hh {
            return false; // the frame edge is handled as a cut
        }
        let i = y as usize * self.hw + x as usize;
        self.owner[i] != self.me && (self.leaves[i] || self.closed[i])
    }

    /// Per box edge (x−, y−, x+, y+): whether most of the blob's outline
    /// facing that way, looked at 3 pixels out, is occluder.
    fn edges(&self, pts: &[usize]) -> [bool; 4] {
        const STEPS: [(i64, i64); 4] = [(-1, 0), (0, -1), (1, 0), (0, 1)];
        let mut hidden = [0usize; 4];
        let mut outline = [0usize; 4];
        for &i in pts {
            let (x, y) = ((i % self.hw) as i64, (i / self.hw) as i64);
            for (k, (dx, dy)) in STEPS.iter().enumerate() {
                let (nx, ny) = (x + dx, y + dy);
                let inside =
                    nx >= 0 && ny >= 0 && (nx as usize) < self.hw && (ny as usize) < self.hh;
                if !inside || self.owner[ny as usize * self.hw + nx as usize] == self.me {
                    continue; // not on the outline facing this way
                }
                outline[k] += 1;
                hidden[k] += self.hides(x + 3 * dx, y + 3 * dy) as usize;
            }
        }
        std::array::from_fn(|k| outline[k] > 0 && hidden[k] * 10 >= outline[k] * 4)
    }
}

/// Keeps the best of overlapping hypotheses; two cues agreeing raise its
/// score. The windows say where a whole car would be; a paint blob cut by
/// an occluder says what of it shows, so its box wins.
fn merge_hypotheses(mut found: Vec<(Detection, bool)>) -> Vec<Detection> {
    found.sort_by(|a, b| b.0.score.total_cmp(&a.0.score));
    let mut kept: Vec<(Detection, bool)> = Vec::new();
    for (d, partial) in found {
        let b = saccade_components::GazeBox::new(d.min, d.max);
        match kept
            .iter_mut()
            .find(|k| saccade_components::GazeBox::new(k.0.min, k.0.max).iou(&b) > 0.4)
        {
            Some((k, k_partial)) => {
                let score = 1.0 - (1.0 - k.score) * (1.0 - 0.5 * d.score);
                if partial && !*k_partial {
                    *k = d;
                    *k_partial = true;
                }
                k.score = score;
            }
            None => kept.push((d, partial)),
        }
    }
    kept.into_iter().map(|(d, _)| d).collect()
}

/// Centroid and second-moment sums (not yet divided by the count) of a
/// blob's pixel centres on a grid `hw` wide.
struct Moments {
    mean: DVec2,
    sxx: f64,
    syy: f64,
    sxy: f64,
}

impl Moments {
    fn of(pts: &[usize], hw: usize) -> Moments {
        let xy = |i: usize| DVec2::new((i % hw) as f64 + 0.5, (i / hw) as f64 + 0.5);
        let mean = pts.iter().fold(DVec2::ZERO, |a, &i| a + xy(i)) / pts.len() as f64;
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for &i in pts {
            let d = xy(i) - mean;
            sxx += d.x * d.x;
            syy += d.y * d.y;
            sxy += d.x * d.y;
        }
        Moments {
            mean,
            sxx,
            syy,
            sxy,
        }
    }

    /// Direction of the principal axis, radians.
    fn angle(&self) -> f64 {
        0.5 * (2.0 * self.sxy).atan2(self.sxx - self.syy)
    }
}

/// A car inferred from its windows: windscreen, side windows and rear window
/// form one ring of glass spanning 46 % of the car's length and 86 % of its
/// width, centred on the car.
fn car_from_glass(pts: &[usize], glass: &[bool], hw: usize, hh: usize) -> Option<Detection> {
    let n = pts.len() as f64;
    let xy = |i: usize| DVec2::new((i % hw) as f64 + 0.5, (i / hw) as f64 + 0.5);
    let moments = Moments::of(pts, hw);
    let mean = moments.mean;
    let (s, c) = moments.angle().sin_cos();
    let (axis, across) = (DVec2::new(c, s), DVec2::new(-s, c));
    let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut cut = [false; 4];
    for &i in pts {
        let p = xy(i);
        let d = p - mean;
        let (u, v) = (d.dot(axis), d.dot(across));
        u0 = u0.min(u);
        u1 = u1.max(u);
        v0 = v0.min(v);
        v1 = v1.max(v);
        cut[0] |= p.x < 1.0;
        cut[1] |= p.y < 1.0;
        cut[2] |= p.x > hw as f64 - 1.0;
        cut[3] |= p.y > hh as f64 - 1.0;
    }
    let (glass_len, glass_wid) = ((u1 - u0 + 1.0) * 2.0, (v1 - v0 + 1.0) * 2.0);
    // Windows cover about 56 % of their hull.
    let fill = pts.iter().filter(|&&i| glass[i]).count() as f64 / n;
    let length = glass_len / 0.46;
    let width = glass_wid / 0.86;
    let truncated = cut.iter().any(|&c| c);
    let centre = (mean + axis * (u0 + u1) * 0.5 + across * (v0 + v1) * 0.5) * 2.0;
    let size = plausible(length, 72.0, 180.0, 25.0) * plausible(width, 22.0, 56.0, 10.0);
    let ring = plausible(fill, 0.3, 0.8, 0.2);
    if fill > 0.9 {
        return None; // solid dark-blue paint, not windows
    }
    let shape = plausible(length / width, 2.0, 4.2, 1.0);
    let score = if truncated {
        0.35 * ring
    } else {
        0.2 + 0.78 * size * ring * shape
    };
    if score < 0.25 {
        return None;
    }
    let half = DVec2::new(
        0.5 * (length * c.abs() + width * s.abs()),
        0.5 * (length * s.abs() + width * c.abs()),
    );
    // The 3 % offset of the glass from the car's centre is unknown in sign.
    let mut sigma = [2.0 + 0.03 * length; 4];
    for (k, &is_cut) in cut.iter().enumerate() {
        if is_cut {
            sigma[k] = 40.0;
        }
    }
    Some(Detection {
        min: centre - half,
        max: centre + half,
        score,
        sigma,
        class: 0,
    })
}

/// A smooth bump: 1 inside `[lo, hi]`, falling off over `soft` outside.
fn plausible(v: f64, lo: f64, hi: f64, soft: f64) -> f64 {
    if v < lo {
        (1.0 - (lo - v) / soft).max(0.0)
    } else if v > hi {
        (1.0 - (v - hi) / soft).max(0.0)
    } else {
        1.0
    }
}

/// Scores one blob and turns it into a detection in full-resolution pixels.
fn score_blob(
    pts: &[usize],
    mask: &[u8],
    strength: &[u8],
    occluded: [bool; 4],
    hw: usize,
    hh: usize,
) -> Option<Detection> {
    let n = pts.len() as f64;
    let xy = |i: usize| DVec2::new((i % hw) as f64 + 0.5, (i / hw) as f64 + 0.5);
    let Moments {
        mean,
        sxx,
        syy,
        sxy,
    } = Moments::of(pts, hw);
    let (mut glass, mut fg, mut contrast) = (0usize, 0usize, 0.0f64);
    let (mut lo, mut hi) = (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN));
    for &i in pts {
        lo = lo.min(xy(i) - 0.5);
        hi = hi.max(xy(i) + 0.5);
        match mask[i] {
            GLASS_PX => glass += 1,
            FG => {
                fg += 1;
                contrast += strength[i] as f64;
            }
            _ => {}
        }
    }
    let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) * 0.25 + sxy * sxy).sqrt();
    // Full-resolution extents: a uniform rectangle of side a has variance a²/12.
    let length = 2.0 * (12.0 * (tr * 0.5 + disc)).sqrt();
    let width = 2.0 * (12.0 * (tr * 0.5 - disc).max(0.0)).sqrt();
    let (s, c) = angle.sin_cos();
    let centre = mean * 2.0;
    let half = DVec2::new(
        0.5 * (length * c.abs() + width * s.abs()),
        0.5 * (length * s.abs() + width * c.abs()),
    );
    let frame_cut = [
        lo.x <= 0.5,
        lo.y <= 0.5,
        hi.x >= hw as f64 - 0.5,
        hi.y >= hh as f64 - 0.5,
    ];
    let hidden = occluded.iter().any(|&o| o);
    let truncated = hidden || frame_cut.iter().any(|&c| c);
    // The box: the oriented extent, kept within what the blob covers; a
    // blob cut by an occluder is no whole rectangle, so its own extent.
    let (bmin, bmax) = if hidden {
        (lo * 2.0, hi * 2.0)
    } else {
        ((centre - half).max(lo * 2.0), (centre + half).min(hi * 2.0))
    };
    let fill = (n * 4.0 / (length * width).max(1.0)).min(1.0);
    let glass_share = glass as f64 / n;
    let contrast = if fg > 0 { contrast / fg as f64 } else { 0.0 };
    let aspect = length / width.max(1.0);
    let size = if truncated {
        plausible(width, 18.0, 60.0, 15.0)
    } else {
        plausible(length, 70.0, 175.0, 30.0) * plausible(width, 20.0, 60.0, 15.0)
    };
    let shape = if truncated {
        0.7
    } else {
        plausible(aspect, 1.9, 4.0, 1.2)
    };
    let windows = plausible(glass_share, 0.08, 0.45, 0.08);
    if width < 14.0 || (!truncated && length < 45.0) {
        return None; // lines, dashes and specks
    }
    let score = (0.25 + 0.75 * windows) * size * (0.4 + 0.6 * shape) * (0.6 + 0.4 * fill);
    if score < 0.15 {
        return None;
    }
    // σ per edge: base 1.5 px; ragged outlines and faint blobs are less sure;
    // an edge cut by the frame could be anywhere beyond it.
    let base = 1.5 * (1.0 + 3.0 * (1.0 - fill)) * (1.0 + (60.0 - contrast).max(0.0) / 60.0);
    let mut sigma = [base; 4];
    for k in 0..4 {
        if frame_cut[k] {
            sigma[k] = 40.0;
        } else if occluded[k] {
            sigma[k] = sigma[k].max(12.0);
        }
    }
    Some(Detection {
        min: bmin,
        max: bmax,
        score: score.clamp(0.0, 1.0),
        sigma,
        class: 0,
    })
}
