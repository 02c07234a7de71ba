//! The built-in panorama segmenter: colour-and-texture classification of
//! 4×4-pixel cells against the ground prototypes, a majority filter to clean
//! up, and "panorama objects": compact blobs whose colour belongs to no
//! ground at all, shaped like a car seen from afar.

use super::palette::{LabelSet, ground_distance, is_glass, nearest};
use glam::DVec2;
use saccade_components::segment::{
    LabelMap, PanoramaObject, SegmentError, Segmentation, Segmenter,
};
use saccade_components::{Frame, Label};

pub struct BuiltinSegmenter {
    pub labels: LabelSet,
    /// Colour distance (DN) from every ground prototype that marks a pixel
    /// as belonging to an object.
    pub object_threshold: f32,
}

impl BuiltinSegmenter {
    pub fn new(labels: LabelSet) -> Self {
        BuiltinSegmenter {
            labels,
            object_threshold: 42.0,
        }
    }
}

const CELL: usize = 4;

impl Segmenter for BuiltinSegmenter {
    fn name(&self) -> &str {
        "builtin"
    }

    fn segment(&mut self, pano: &Frame) -> Result<Segmentation, SegmentError> {
        let map = self.label_map(pano)?;
        let objects = find_objects(pano, self.labels.prototypes(), self.object_threshold);
        Ok(Segmentation { map, objects })
    }
}

impl BuiltinSegmenter {
    /// The cleaned-up label map alone, without panorama objects (for
    /// segmenters that find the objects their own way).
    pub fn label_map(&self, pano: &Frame) -> Result<LabelMap, SegmentError> {
        let (w, h) = (pano.width as usize, pano.height as usize);
        if w < 4 * CELL || h < 4 * CELL || pano.rgb.len() != w * h * 3 {
            return Err(SegmentError {
                segmenter: "builtin".into(),
                message: format!("panorama of {w}×{h} pixels is too small or malformed"),
            });
        }
        let map = classify_cells(pano, self.labels.prototypes());
        Ok(majority_filter(&majority_filter(&map)))
    }
}

/// Labels every 4×4 cell by its nearest prototype (colour and texture).
fn classify_cells(pano: &Frame, protos: &[super::palette::Prototype]) -> LabelMap {
    let w = pano.width as usize;
    let (cols, rows) = (w / CELL, pano.height as usize / CELL);
    let mut labels = Vec::with_capacity(cols * rows);
    let mut block = [[0f32; 3]; CELL * CELL];
    for r in 0..rows {
        for c in 0..cols {
            let mut mean = [0f32; 3];
            for dy in 0..CELL {
                let row = &pano.rgb[3 * ((r * CELL + dy) * w + c * CELL)..];
                for dx in 0..CELL {
                    let px = [
                        row[3 * dx] as f32,
                        row[3 * dx + 1] as f32,
                        row[3 * dx + 2] as f32,
                    ];
                    block[dy * CELL + dx] = px;
                    for k in 0..3 {
                        mean[k] += px[k];
                    }
                }
            }
            let n = (CELL * CELL) as f32;
            mean = [mean[0] / n, mean[1] / n, mean[2] / n];
            let texture = block
                .iter()
                .map(|px| {
                    ((px[0] - mean[0]).abs() + (px[1] - mean[1]).abs() + (px[2] - mean[2]).abs())
                        / 3.0
                })
                .sum::<f32>()
                / n;
            labels.push(nearest(protos, mean, texture).0.label);
        }
    }
    LabelMap {
        cols,
        rows,
        cell: CELL,
        labels,
    }
}

/// Each cell takes the most common label of its 3×3 neighbourhood (ties
/// keep the cell's own label).
fn majority_filter(map: &LabelMap) -> LabelMap {
    let mut out = map.clone();
    let mut counts = [0u8; Label::ALL.len()];
    for r in 0..map.rows {
        for c in 0..map.cols {
            counts.fill(0);
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr >= 0 && cc >= 0 && (rr as usize) < map.rows && (cc as usize) < map.cols {
                        counts[map.at(cc as usize, rr as usize).index()] += 1;
                    }
                }
            }
            let own = map.at(c, r);
            let (best, n) = counts
                .iter()
                .enumerate()
                .max_by_key(|&(i, &n)| (n, i == own.index()))
                .map(|(i, &n)| (Label::ALL[i], n))
                .unwrap_or((own, 0));
            if n > counts[own.index()] {
                out.labels[r * map.cols + c] = best;
            }
        }
    }
    out
}

/// Blobs of non-ground colour, on a 2×2-averaged grid, kept when shaped
/// like a car at panorama scale.
fn find_objects(
    pano: &Frame,
    protos: &[super::palette::Prototype],
    threshold: f32,
) -> Vec<PanoramaObject> {
    let w = pano.width as usize;
    let (hw, hh) = (w / 2, pano.height as usize / 2);
    let mut strength = vec![0f32; hw * hh];
    for y in 0..hh {
        for x in 0..hw {
            let mut c = [0f32; 3];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let i = 3 * ((2 * y + dy) * w + 2 * x + dx);
                for (ck, &v) in c.iter_mut().zip(&pano.rgb[i..i + 3]) {
                    *ck += v as f32 * 0.25;
                }
            }
            // Glass counts as object: it joins a car's front and back.
            strength[y * hw + x] = if is_glass(c) {
                threshold
            } else {
                ground_distance(protos, c)
            };
        }
    }
    let mut seen = vec![false; hw * hh];
    let mut objects = Vec::new();
    let mut stack = Vec::new();
    for start in 0..hw * hh {
        if seen[start] || strength[start] < threshold {
            continue;
        }
        // Flood fill one blob (8-connected).
        let mut pts: Vec<(usize, usize, f32)> = Vec::new();
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % hw, i / hw);
            pts.push((x, y, strength[i]));
            if pts.len() > 2000 {
                break;
            }
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx as usize >= hw || ny as usize >= hh {
                        continue;
                    }
                    let j = ny as usize * hw + nx as usize;
                    if !seen[j] && strength[j] >= threshold {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        stack.clear();
        if let Some(obj) = blob_to_object(&pts, threshold) {
            objects.push(obj);
        }
    }
    objects
}

/// Shape test and confidence of one blob (half-resolution pixels).
fn blob_to_object(pts: &[(usize, usize, f32)], threshold: f32) -> Option<PanoramaObject> {
    let n = pts.len() as f64;
    if !(10.0..=400.0).contains(&n) {
        return None;
    }
    let mean = pts
        .iter()
        .fold(DVec2::ZERO, |a, p| a + DVec2::new(p.0 as f64, p.1 as f64))
        / n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let d = DVec2::new(p.0 as f64, p.1 as f64) - mean;
        sxx += d.x * d.x;
        syy += d.y * d.y;
        sxy += d.x * d.y;
    }
    let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
    let tr = sxx + syy;
    let disc = ((sxx - syy).powi(2) * 0.25 + sxy * sxy).sqrt();
    let (l1, l2) = (tr * 0.5 + disc, (tr * 0.5 - disc).max(0.0));
    // A uniform rectangle of side a has variance a²/12 along it.
    let length = (12.0 * l1).sqrt() + 1.0;
    let width = (12.0 * l2).sqrt() + 1.0;
    if !(6.0..=28.0).contains(&length) || !(2.0..=12.0).contains(&width) {
        return None;
    }
    let aspect = length / width;
    if aspect < 1.4 {
        return None;
    }
    let fill = n / (length * width);
    let contrast = pts.iter().map(|p| p.2 as f64).sum::<f64>() / n;
    let shape = (1.0 - (aspect - 2.8).abs() / 3.0).clamp(0.0, 1.0);
    let strength = ((contrast - threshold as f64) / 80.0).clamp(0.0, 1.0);
    let confidence =
        (0.25 + 0.35 * strength + 0.25 * shape + 0.15 * fill.min(1.0)).clamp(0.05, 0.95);
    let (min, max) = pts.iter().fold(
        (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN)),
        |(lo, hi), p| {
            let q = DVec2::new(p.0 as f64, p.1 as f64);
            (lo.min(q), hi.max(q))
        },
    );
    // Back to full-resolution wide pixels, edges included.
    Some(PanoramaObject {
        min: min * 2.0 - 0.5,
        max: (max + 1.0) * 2.0 + 0.5,
        confidence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Knobs, Preset, SceneRenderer, generate, truth_at};
    use saccade_components::{CameraTiming, GazeBox, RigTime, SearchOptics, WideCalibration};

    #[test]
    fn segments_roads_and_finds_most_visible_cars_in_the_panorama() {
        let scene = generate(Preset::PaperOutdoor, 0, &Knobs::default()).unwrap();
        let r = SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default());
        let pano = r.render_wide(RigTime::ZERO, CameraTiming::WIDE.exposure(), 0);
        let seg = BuiltinSegmenter::new(LabelSet::Outdoor)
            .segment(&pano)
            .unwrap();
        // Label accuracy against the painted ground, on cell centres.
        let (mut right, mut all) = (0, 0);
        for row in 0..seg.map.rows {
            for col in 0..seg.map.cols {
                let g = r.wide.wide_to_gaze(seg.map.cell_centre(col, row));
                let c = r.world.coarse.coords(g).round();
                if c.x < 0.0
                    || c.y < 0.0
                    || c.x as usize >= r.world.coarse.width
                    || c.y as usize >= r.world.coarse.height
                {
                    continue;
                }
                let truth =
                    r.world.coarse_labels[c.y as usize * r.world.coarse.width + c.x as usize];
                all += 1;
                if truth == seg.map.at(col, row) {
                    right += 1;
                }
            }
        }
        let accuracy = right as f64 / all as f64;
        assert!(accuracy > 0.8, "cell accuracy {accuracy}");
        // Objects: some visible cars are found, and not from ground truth.
        let truths = truth_at(&r.scene, 0.0);
        let found = truths
            .iter()
            .filter(|t| {
                let lo = r.wide.gaze_to_wide(t.gaze_box.min);
                let hi = r.wide.gaze_to_wide(t.gaze_box.max);
                let tb = GazeBox::new(lo, hi);
                seg.objects
                    .iter()
                    .any(|o| GazeBox::new(o.min, o.max).iou(&tb) >= 0.3)
            })
            .count();
        assert!(
            found >= 3,
            "found {found} of {} cars; objects {:?}",
            truths.len(),
            seg.objects
        );
        assert!(
            found < truths.len(),
            "the panorama alone should not find every car"
        );
    }
}
