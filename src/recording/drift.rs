//! Model drift: how far a replay's recomputed model outputs (detections,
//! segmentations) moved from the recorded ones.
//!
//! Inference engines give CPU-dependent floats: the same model and code on
//! another processor moves a score in its last bits. A replay
//! `--from acquire --verify` that stopped there would say nothing about the
//! search, so the models' outputs are compared apart from the search's
//! decisions: a difference in them is drift, measured here; the first
//! search decision that changed because of it is reported separately; and
//! the exit code tells drift from a divergence of the search itself.

use super::records::{DetectionRecord, SegmentationRecord};
use serde::Serialize;

/// How the replayed models' outputs differ from the recorded ones.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Drift {
    /// The first stage whose model outputs differ.
    pub first_stage: Option<u32>,
    /// Search frames whose detections differ.
    pub frames: u32,
    /// Recorded detections compared, and of them: matched by a replayed one
    /// with some field changed, matched by none.
    pub detections: u32,
    pub moved: u32,
    pub lost: u32,
    /// Replayed detections no recorded one matches.
    pub new: u32,
    /// The largest change of a matched detection's score, of a box edge
    /// (search pixels) and of an edge's σ (pixels).
    pub max_score: f64,
    pub max_box_px: f64,
    pub max_sigma_px: f64,
    /// Panoramas whose segmentation differs, label cells changed in them,
    /// and the largest change of a panorama object's confidence.
    pub segmentations: u32,
    pub cells: u64,
    pub max_confidence: f64,
    /// The first search decision that differs from the recording after the
    /// models drifted (stage, channel, item, field), if one does.
    pub first_decision: Option<String>,
}

impl Drift {
    /// Whether any model output has differed.
    pub fn any(&self) -> bool {
        self.first_stage.is_some()
    }

    /// Adds the detections of one frame of stage `stage`; whether they
    /// differ.
    pub fn add_detections(
        &mut self,
        stage: u32,
        recorded: &[DetectionRecord],
        replayed: &[DetectionRecord],
    ) -> bool {
        self.detections += recorded.len() as u32;
        if recorded == replayed {
            return false;
        }
        self.first_stage.get_or_insert(stage);
        self.frames += 1;
        let mut taken = vec![false; replayed.len()];
        for r in recorded {
            // The replayed detection of the same frame nearest to it.
            let nearest = replayed
                .iter()
                .enumerate()
                .filter(|(i, d)| !taken[*i] && d.index == r.index && d.class == r.class)
                .map(|(i, d)| (i, box_distance(r, d)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match nearest {
                Some((i, dist)) if dist <= MATCH_PX => {
                    taken[i] = true;
                    let d = &replayed[i];
                    if d != r {
                        self.moved += 1;
                    }
                    self.max_score = self.max_score.max((d.score - r.score).abs());
                    self.max_box_px = self.max_box_px.max(dist);
                    let sigma = (0..4).map(|k| (d.sigma[k] - r.sigma[k]).abs());
                    self.max_sigma_px = sigma.fold(self.max_sigma_px, f64::max);
                }
                _ => self.lost += 1,
            }
        }
        self.new += taken.iter().filter(|t| !**t).count() as u32;
        true
    }

    /// Adds a panorama's segmentation; whether it differs.
    pub fn add_segmentation(
        &mut self,
        stage: u32,
        recorded: &SegmentationRecord,
        replayed: &SegmentationRecord,
    ) -> bool {
        if recorded == replayed {
            return false;
        }
        self.first_stage.get_or_insert(stage);
        self.segmentations += 1;
        let same_grid = (recorded.cols, recorded.rows, recorded.cell)
            == (replayed.cols, replayed.rows, replayed.cell);
        self.cells += if same_grid {
            let pairs = recorded.labels.iter().zip(&replayed.labels);
            pairs.filter(|(a, b)| a != b).count() as u64
        } else {
            recorded.labels.len().max(replayed.labels.len()) as u64
        };
        for (a, b) in recorded.objects.iter().zip(&replayed.objects) {
            self.max_confidence = self.max_confidence.max((a.confidence - b.confidence).abs());
        }
        true
    }

    /// One paragraph for people: what moved, and what it changed.
    pub fn describe(&self) -> String {
        let Some(first) = self.first_stage else {
            return "no model output differs from the recording".into();
        };
        let mut out = format!(
            "the models' outputs differ from the recorded ones from stage {first}: {} of {} \
             detections moved, in {} frames ({} lost, {} new; largest change: score {:.3e}, box \
             edge {:.3e} px, σ {:.3e} px)",
            self.moved,
            self.detections,
            self.frames,
            self.lost,
            self.new,
            self.max_score,
            self.max_box_px,
            self.max_sigma_px
        );
        if self.segmentations > 0 {
            out += &format!(
                "; {} panorama segmentations differ ({} label cells, object confidence by up to \
                 {:.3e})",
                self.segmentations, self.cells, self.max_confidence
            );
        }
        out += &match &self.first_decision {
            Some(d) => format!(". The first search decision that changed: {d}"),
            None => ". No search decision changed".into(),
        };
        out
    }
}

/// Two detections of one frame this close (the largest difference of a box
/// edge, pixels) are the same detection, moved.
pub const MATCH_PX: f64 = 8.0;

/// The largest difference of a box edge, pixels.
fn box_distance(a: &DetectionRecord, b: &DetectionRecord) -> f64 {
    (0..2)
        .map(|k| (a.min[k] - b.min[k]).abs().max((a.max[k] - b.max[k]).abs()))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(index: u32, x: f64, score: f64) -> DetectionRecord {
        DetectionRecord {
            index,
            min: [x, 10.0],
            max: [x + 20.0, 30.0],
            score,
            sigma: [1.0; 4],
            class: 0,
        }
    }

    #[test]
    fn drift_counts_moved_lost_and_new_detections_with_the_largest_changes() {
        let mut d = Drift::default();
        let same = [det(0, 5.0, 0.9)];
        assert!(!d.add_detections(0, &same, &same));
        assert!(!d.any());
        let recorded = [det(0, 5.0, 0.9), det(0, 100.0, 0.8), det(1, 50.0, 0.7)];
        // The first moved by 0.25 px and its score by 0.01; the second is
        // lost; particle 1's is unchanged; one new detection in particle 1.
        let replayed = [det(0, 5.25, 0.91), det(1, 50.0, 0.7), det(1, 150.0, 0.6)];
        assert!(d.add_detections(3, &recorded, &replayed));
        assert_eq!(d.first_stage, Some(3));
        assert_eq!((d.detections, d.moved, d.lost, d.new), (4, 1, 1, 1));
        assert!((d.max_box_px - 0.25).abs() < 1e-12);
        assert!((d.max_score - 0.01).abs() < 1e-12);
        assert!(
            d.describe()
                .contains("1 of 4 detections moved, in 1 frames")
        );
        assert!(d.describe().contains("No search decision changed"));
    }
}
