//! Turning the output tensors of the detectors users have into detections.
//!
//! Each layout has one decoder that gives candidate boxes in model-input
//! pixels; [`Letterbox`] maps them back to search-frame pixels, a class
//! filter and score threshold keep the targets, and per-frame NMS removes a
//! model's duplicate boxes (YOLO heads emit many per object). Models that
//! report no variance get the documented [`fallback_sigma`].

use glam::DVec2;
use saccade_components::detect::Detection;

/// The output layouts the ONNX backend reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Ultralytics YOLOv8 / YOLO11: one output `[batch, 4 + classes,
    /// anchors]`, rows cx, cy, w, h (input pixels) then per-class scores
    /// already through a sigmoid; no objectness.
    YoloV8,
    /// YOLO-NAS batch format: `num_predictions [batch, 1]`, `pred_boxes
    /// [batch, K, 4]` (x1, y1, x2, y2), `pred_scores [batch, K]`,
    /// `pred_classes [batch, K]`.
    YoloNasBatch,
    /// YOLO-NAS flat format: one output `[N, 7]`, rows batch index, x1, y1,
    /// x2, y2, score, class.
    YoloNasFlat,
    /// saccade's uncertainty detector: `boxes [batch, A, 4]` (x1, y1, x2,
    /// y2), `scores [batch, A]`, `log_var [batch, A, 4]` (log σ² of each
    /// edge, input pixels, Gaussian-YOLOv3 style).
    Gaussian,
}

impl Layout {
    pub const NAMES: [(&'static str, Layout); 4] = [
        ("yolov8", Layout::YoloV8),
        ("yolo-nas", Layout::YoloNasBatch),
        ("yolo-nas-flat", Layout::YoloNasFlat),
        ("gaussian", Layout::Gaussian),
    ];

    pub fn named(name: &str) -> Option<Layout> {
        Self::NAMES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, l)| *l)
    }

    pub fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, l)| *l == self)
            .map_or("?", |(n, _)| n)
    }

    /// The output names a layout needs (empty: one output of any name).
    pub fn outputs(self) -> &'static [&'static str] {
        match self {
            Layout::YoloV8 | Layout::YoloNasFlat => &[],
            Layout::YoloNasBatch => &[
                "num_predictions",
                "pred_boxes",
                "pred_scores",
                "pred_classes",
            ],
            Layout::Gaussian => &["boxes", "scores", "log_var"],
        }
    }
}

/// A box in model-input pixels, before mapping and filtering.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub min: DVec2,
    pub max: DVec2,
    pub score: f64,
    pub class: u32,
    /// σ of each edge (x1, y1, x2, y2), input pixels, if the model has it.
    pub sigma: Option<[f64; 4]>,
}

/// How a frame was fitted into the model's input: scaled by `scale` and
/// shifted by `pad` (input pixels), as ultralytics letterboxes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Letterbox {
    pub scale: f64,
    pub pad: DVec2,
    /// The scaled frame's size in input pixels.
    pub size: (u32, u32),
}

impl Letterbox {
    /// Fits a `w`×`h` frame into an `in_w`×`in_h` input, keeping its aspect
    /// ratio and centring it.
    pub fn fit(w: u32, h: u32, in_w: u32, in_h: u32) -> Letterbox {
        let scale = (in_w as f64 / w as f64).min(in_h as f64 / h as f64);
        let size = (
            ((w as f64 * scale).round() as u32).min(in_w),
            ((h as f64 * scale).round() as u32).min(in_h),
        );
        let pad = DVec2::new(((in_w - size.0) / 2) as f64, ((in_h - size.1) / 2) as f64);
        Letterbox { scale, pad, size }
    }

    /// An input-pixel point in frame pixels.
    pub fn to_frame(&self, p: DVec2) -> DVec2 {
        (p - self.pad) / self.scale
    }
}

/// YOLOv8 output of one frame: `data` is `[4 + classes, anchors]`, row major.
pub fn decode_yolov8(data: &[f32], channels: usize, anchors: usize) -> Vec<Candidate> {
    let at = |c: usize, a: usize| data[c * anchors + a] as f64;
    (0..anchors)
        .filter_map(|a| {
            let (class, score) = (4..channels).map(|c| ((c - 4) as u32, at(c, a))).fold(
                None,
                |best: Option<(u32, f64)>, (k, s)| match best {
                    Some((_, b)) if b >= s => best,
                    _ => Some((k, s)),
                },
            )?;
            let (cx, cy, w, h) = (at(0, a), at(1, a), at(2, a), at(3, a));
            let half = DVec2::new(w, h) * 0.5;
            Some(Candidate {
                min: DVec2::new(cx, cy) - half,
                max: DVec2::new(cx, cy) + half,
                score,
                class,
                sigma: None,
            })
        })
        .collect()
}

/// YOLO-NAS batch output of one frame: the first `count` of `K` rows.
pub fn decode_yolo_nas(
    count: usize,
    boxes: &[f32],
    scores: &[f32],
    classes: &[i64],
) -> Vec<Candidate> {
    (0..count.min(scores.len()))
        .map(|i| Candidate {
            min: DVec2::new(boxes[4 * i] as f64, boxes[4 * i + 1] as f64),
            max: DVec2::new(boxes[4 * i + 2] as f64, boxes[4 * i + 3] as f64),
            score: scores[i] as f64,
            class: classes[i].max(0) as u32,
            sigma: None,
        })
        .collect()
}

/// YOLO-NAS flat output: the rows of `frame` among `[N, 7]`.
pub fn decode_yolo_nas_flat(rows: &[f32], frame: usize) -> Vec<Candidate> {
    rows.chunks_exact(7)
        .filter(|r| r[0] as usize == frame && r[0] >= 0.0)
        .map(|r| Candidate {
            min: DVec2::new(r[1] as f64, r[2] as f64),
            max: DVec2::new(r[3] as f64, r[4] as f64),
            score: r[5] as f64,
            class: r[6].max(0.0) as u32,
            sigma: None,
        })
        .collect()
}

/// saccade's Gaussian output of one frame: `A` boxes, scores and log σ².
pub fn decode_gaussian(boxes: &[f32], scores: &[f32], log_var: &[f32]) -> Vec<Candidate> {
    (0..scores.len())
        .map(|i| {
            let v = |k: usize| (log_var[4 * i + k] as f64 * 0.5).exp();
            Candidate {
                min: DVec2::new(boxes[4 * i] as f64, boxes[4 * i + 1] as f64),
                max: DVec2::new(boxes[4 * i + 2] as f64, boxes[4 * i + 3] as f64),
                score: scores[i] as f64,
                class: 0,
                sigma: Some([v(0), v(1), v(2), v(3)]),
            }
        })
        .collect()
}

/// A batch's `gaussian` outputs, frame after frame: per cell a box (x1, y1,
/// x2, y2, input pixels), a score and the four edges' log σ².
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianOutputs {
    pub boxes: Vec<f32>,
    pub scores: Vec<f32>,
    pub log_var: Vec<f32>,
}

/// The columns and rows of square cells that `cells` cells make over a
/// `w`×`h` input (14 × 14 for saccade's detector), if they tile it.
pub fn cell_grid(cells: usize, (w, h): (u32, u32)) -> Option<(usize, usize)> {
    let (w, h) = (w as usize, h as usize);
    let cols = ((cells * w) as f64 / h as f64).sqrt().round() as usize;
    let rows = cells.checked_div(cols)?;
    (cols * rows == cells && cols * h == rows * w).then_some((cols, rows))
}

/// Mirror averaging (test-time augmentation): `mirrored` are the model's
/// outputs on the left-right mirror of the input that gave `own`, on a grid
/// `cols` cells wide over an input `w` px wide. Each cell takes the mean of
/// its own outputs and its mirror cell's, mirrored back (the x edges swap
/// and reflect, and so do their log σ²). A box that only one view gives
/// scores half in the mean.
pub fn average_mirror_views(
    own: &mut GaussianOutputs,
    mirrored: &GaussianOutputs,
    cols: usize,
    w: f32,
) {
    for i in 0..own.scores.len() {
        let x = i % cols;
        let j = i - x + (cols - 1 - x);
        let (b, m) = (
            &mut own.boxes[4 * i..4 * i + 4],
            &mirrored.boxes[4 * j..4 * j + 4],
        );
        let mirrored_box = [w - m[2], m[1], w - m[0], m[3]];
        for (v, u) in b.iter_mut().zip(mirrored_box) {
            *v = (*v + u) * 0.5;
        }
        let (l, m) = (
            &mut own.log_var[4 * i..4 * i + 4],
            &mirrored.log_var[4 * j..4 * j + 4],
        );
        for (v, u) in l.iter_mut().zip([m[2], m[1], m[0], m[3]]) {
            *v = (*v + u) * 0.5;
        }
        own.scores[i] = (own.scores[i] + mirrored.scores[j]) * 0.5;
    }
}

/// σ of each edge for a model that reports no variance: a twentieth of the
/// box's side for a sure detection, growing to a quarter as the score falls
/// to 0, and at least half a pixel.
pub fn fallback_sigma(min: DVec2, max: DVec2, score: f64) -> [f64; 4] {
    let k = 0.05 + 0.2 * (1.0 - score.clamp(0.0, 1.0));
    let (w, h) = (max.x - min.x, max.y - min.y);
    let (sx, sy) = ((k * w).max(0.5), (k * h).max(0.5));
    [sx, sy, sx, sy]
}

fn iou(a: &Detection, b: &Detection) -> f64 {
    let lo = a.min.max(b.min);
    let hi = a.max.min(b.max);
    let inter = (hi - lo).max(DVec2::ZERO);
    let area = |d: &Detection| (d.max.x - d.min.x).max(0.0) * (d.max.y - d.min.y).max(0.0);
    let i = inter.x * inter.y;
    let u = area(a) + area(b) - i;
    if u > 0.0 { i / u } else { 0.0 }
}

/// What to keep of a model's candidates.
#[derive(Clone, Debug, PartialEq)]
pub struct Keep {
    /// The model's classes that are our targets (COCO car = 2, truck = 7),
    /// all reported as class 0 and suppressed together: a box that is a
    /// car to one cell and a truck to the next is one target.
    pub classes: Vec<u32>,
    pub min_score: f64,
    /// Boxes overlapping a better one by more than this are duplicates.
    pub nms_iou: f64,
}

/// Candidates of one frame → its detections in frame pixels: class filter,
/// threshold, mapping through the letterbox, clipping to the frame, σ
/// (the model's or the fallback), then greedy NMS by score.
pub fn finish(
    cands: Vec<Candidate>,
    keep: &Keep,
    fit: &Letterbox,
    frame: (u32, u32),
) -> Vec<Detection> {
    let size = DVec2::new(frame.0 as f64, frame.1 as f64);
    let mut dets: Vec<Detection> = cands
        .into_iter()
        .filter(|c| keep.classes.contains(&c.class) && c.score >= keep.min_score)
        .filter_map(|c| {
            let min = fit.to_frame(c.min).clamp(DVec2::ZERO, size);
            let max = fit.to_frame(c.max).clamp(DVec2::ZERO, size);
            if max.x - min.x < 1.0 || max.y - min.y < 1.0 {
                return None;
            }
            let sigma = match c.sigma {
                Some(s) => s.map(|v| v / fit.scale),
                None => fallback_sigma(min, max, c.score),
            };
            Some(Detection {
                min,
                max,
                score: c.score,
                sigma,
                class: 0,
            })
        })
        .collect();
    // Stable: equal scores keep the model's order.
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Detection> = Vec::new();
    for d in dets {
        if kept.iter().all(|k| iou(k, &d) <= keep.nms_iou) {
            kept.push(d);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEEP_CAR: Keep = Keep {
        classes: Vec::new(),
        min_score: 0.25,
        nms_iou: 0.5,
    };

    fn keep_car() -> Keep {
        Keep {
            classes: vec![2],
            ..KEEP_CAR
        }
    }

    fn yolov8_anchors() -> Vec<f32> {
        // The tensor tests/data/onnx/yolov8.onnx emits, [7, 6].
        let anchors: [[f32; 7]; 6] = [
            [224., 224., 100., 60., 0.1, 0.0, 0.9],
            [230., 226., 104., 62., 0.0, 0.0, 0.8],
            [100., 100., 40., 40., 0.95, 0.0, 0.1],
            [400., 60., 80., 40., 0.0, 0.0, 0.5],
            [50., 400., 30., 30., 0.0, 0.0, 0.2],
            [300., 300., 60., 60., 0.0, 0.7, 0.3],
        ];
        (0..7)
            .flat_map(|c| anchors.iter().map(move |a| a[c]))
            .collect()
    }

    #[test]
    fn letterbox_of_a_square_frame_into_a_larger_square_only_scales() {
        let fit = Letterbox::fit(224, 224, 448, 448);
        assert_eq!(
            (fit.scale, fit.pad, fit.size),
            (2.0, DVec2::ZERO, (448, 448))
        );
        assert_eq!(
            fit.to_frame(DVec2::new(174.0, 194.0)),
            DVec2::new(87.0, 97.0)
        );
        // 640×480 into 640×640: scale 1, 80 px of padding above and below.
        let wide = Letterbox::fit(640, 480, 640, 640);
        assert_eq!((wide.scale, wide.pad), (1.0, DVec2::new(0.0, 80.0)));
        assert_eq!(
            wide.to_frame(DVec2::new(10.0, 100.0)),
            DVec2::new(10.0, 20.0)
        );
    }

    #[test]
    fn yolov8_keeps_the_best_class_and_nms_removes_the_duplicate() {
        let cands = decode_yolov8(&yolov8_anchors(), 7, 6);
        assert_eq!(cands.len(), 6);
        // Anchor 0: cx 224, cy 224, w 100, h 60, best class 2 at 0.9.
        assert_eq!(cands[0].min, DVec2::new(174.0, 194.0));
        assert_eq!(cands[0].max, DVec2::new(274.0, 254.0));
        assert_eq!((cands[0].class, cands[0].score as f32), (2, 0.9));
        // Anchor 2's best class is 0 (a person), anchor 5's is 1.
        assert_eq!((cands[2].class, cands[5].class), (0, 1));
        let fit = Letterbox::fit(224, 224, 448, 448);
        let dets = finish(cands, &keep_car(), &fit, (224, 224));
        // Anchor 1 overlaps anchor 0 (IoU ≈ 0.83) and is dropped; 2 and 5
        // are not cars; 4 is below 0.25. Left: anchors 0 and 3.
        assert_eq!(dets.len(), 2);
        assert_eq!(
            (dets[0].min, dets[0].max),
            (DVec2::new(87.0, 97.0), DVec2::new(137.0, 127.0))
        );
        assert_eq!(
            (dets[1].min, dets[1].max),
            (DVec2::new(180.0, 20.0), DVec2::new(220.0, 40.0))
        );
        assert_eq!(dets[0].class, 0);
    }

    #[test]
    fn the_fallback_sigma_grows_as_the_score_falls() {
        let (min, max) = (DVec2::new(0.0, 0.0), DVec2::new(40.0, 20.0));
        // score 1: k = 0.05 → 2 px and 1 px.
        assert_eq!(fallback_sigma(min, max, 1.0), [2.0, 1.0, 2.0, 1.0]);
        // score 0.5: k = 0.05 + 0.1 = 0.15 → 6 px and 3 px.
        let s = fallback_sigma(min, max, 0.5);
        assert!((s[0] - 6.0).abs() < 1e-12 && (s[1] - 3.0).abs() < 1e-12);
        // A 2-px box still gets half a pixel.
        assert_eq!(fallback_sigma(min, DVec2::new(2.0, 2.0), 1.0)[0], 0.5);
    }

    #[test]
    fn yolo_nas_batch_and_flat_give_the_same_cars() {
        let boxes = [
            174., 194., 274., 254., 10., 10., 50., 50., 360., 40., 440., 80., 0., 0., 0., 0.,
        ];
        let scores = [0.9, 0.8, 0.6, 0.0];
        let classes = [2, 0, 2, 0];
        let cands = decode_yolo_nas(3, &boxes, &scores, &classes);
        assert_eq!(cands.len(), 3);
        let fit = Letterbox::fit(224, 224, 448, 448);
        let batch = finish(cands, &keep_car(), &fit, (224, 224));
        assert_eq!(batch.len(), 2);
        assert_eq!(batch[1].min, DVec2::new(180.0, 20.0));
        let rows = [
            0., 174., 194., 274., 254., 0.9, 2., //
            1., 360., 40., 440., 80., 0.6, 2., //
            1., 10., 10., 50., 50., 0.8, 0.,
        ];
        let f0 = finish(
            decode_yolo_nas_flat(&rows, 0),
            &keep_car(),
            &fit,
            (224, 224),
        );
        let f1 = finish(
            decode_yolo_nas_flat(&rows, 1),
            &keep_car(),
            &fit,
            (224, 224),
        );
        assert_eq!((f0.len(), f1.len()), (1, 1));
        assert_eq!(f0[0].min, batch[0].min);
        assert_eq!(f1[0].max, DVec2::new(220.0, 40.0));
    }

    #[test]
    fn gaussian_log_variance_becomes_sigma_in_frame_pixels() {
        let boxes = [80., 90., 140., 130., 10., 10., 30., 30.];
        let scores = [0.85, 0.1];
        let log_var = [4f32.ln(), 9f32.ln(), 0.0, 16f32.ln(), 0., 0., 0., 0.];
        let cands = decode_gaussian(&boxes, &scores, &log_var);
        let keep = Keep {
            classes: vec![0],
            ..KEEP_CAR
        };
        let dets = finish(
            cands,
            &keep,
            &Letterbox::fit(224, 224, 224, 224),
            (224, 224),
        );
        assert_eq!(dets.len(), 1);
        // σ = sqrt(exp(log σ²)): 2, 3, 1, 4 px.
        for (s, want) in dets[0].sigma.iter().zip([2.0, 3.0, 1.0, 4.0]) {
            assert!((s - want).abs() < 1e-6, "{:?}", dets[0].sigma);
        }
    }

    #[test]
    fn square_cells_tiling_the_input_form_a_grid() {
        assert_eq!(cell_grid(196, (224, 224)), Some((14, 14)));
        assert_eq!(cell_grid(8, (64, 32)), Some((4, 2)));
        assert_eq!(cell_grid(195, (224, 224)), None);
        assert_eq!(cell_grid(0, (224, 224)), None);
    }

    #[test]
    fn a_cell_averages_with_its_mirror_cell_mirrored_back() {
        // Two frames of a 2 × 1 grid over an input 32 px wide.
        let outputs = |boxes: [f32; 16], scores: [f32; 4], log_var: [f32; 16]| GaussianOutputs {
            boxes: boxes.to_vec(),
            scores: scores.to_vec(),
            log_var: log_var.to_vec(),
        };
        let own = outputs(
            [
                2., 4., 10., 12., 20., 4., 30., 12., 0., 0., 8., 8., 16., 0., 24., 8.,
            ],
            [0.8, 0.2, 0.5, 0.1],
            [
                1., 2., 3., 4., 0., 0., 0., 0., 0., 0., 0., 0., 2., 2., 2., 2.,
            ],
        );
        let mirrored = outputs(
            [
                4., 6., 14., 10., 22., 4., 28., 14., 0., 0., 0., 0., 8., 2., 16., 6.,
            ],
            [0.4, 0.6, 0.3, 0.7],
            [
                0., 0., 0., 0., 5., 6., 7., 8., 4., 0., 0., 0., 0., 0., 0., 0.,
            ],
        );
        let mut avg = own.clone();
        average_mirror_views(&mut avg, &mirrored, 2, 32.0);
        // Frame 0, cell 0 with mirror cell 1: (22, 4, 28, 14) mirrored is
        // (4, 4, 10, 14); the mean with (2, 4, 10, 12) is (3, 4, 10, 13).
        assert_eq!(&avg.boxes[0..4], &[3., 4., 10., 13.]);
        assert_eq!(avg.scores[0], (0.8 + 0.6) * 0.5);
        // log σ² (5, 6, 7, 8) mirrored is (7, 6, 5, 8): mean (4, 4, 4, 6).
        assert_eq!(&avg.log_var[0..4], &[4., 4., 4., 6.]);
        // Cell 1 with cell 0: (4, 6, 14, 10) mirrored is (18, 6, 28, 10).
        assert_eq!(&avg.boxes[4..8], &[19., 5., 29., 11.]);
        // Frame 1 pairs with frame 1: cell 0 with (8, 2, 16, 6) → (16, 2, 24, 6).
        assert_eq!(&avg.boxes[8..12], &[8., 1., 16., 7.]);
        assert_eq!(avg.scores[2], (0.5 + 0.7) * 0.5);
        // Cell 1 with (0, 0, 0, 0) → (32, 0, 32, 0); log σ² (4, 0, 0, 0) → (0, 0, 4, 0).
        assert_eq!(&avg.boxes[12..16], &[24., 0., 28., 4.]);
        assert_eq!(&avg.log_var[12..16], &[1., 1., 3., 1.]);
    }
}
