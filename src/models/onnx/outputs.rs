//! A model's outputs as plain tensors, whichever engine ran it, and each
//! layout's candidates read from them.
//!
//! A model is a device like any other: its output shapes and values are
//! not trusted. Every length a decoder slices by is checked against the
//! batch with checked arithmetic, so an output of the wrong shape is an
//! error naming it, never a panic; the values themselves (NaN, infinite
//! boxes) are dropped later, where detections enter the search.

use super::decode::{self, Candidate, GaussianOutputs, Layout};

pub use crate::models::engine::{Outputs, Values};

/// A `gaussian` model's outputs on a batch of `n`.
pub fn gaussian_outputs(outputs: &Outputs, n: usize) -> Result<GaussianOutputs, String> {
    let (bs, boxes) = outputs.f32("boxes")?;
    let (_, scores) = outputs.f32("scores")?;
    let (_, log_var) = outputs.f32("log_var")?;
    let a = dim(bs, 1, "boxes")?;
    let per_box = product(&[n, 4, a], "boxes")?;
    let per_score = product(&[n, a], "scores")?;
    enough(boxes.len(), per_box, "boxes", n)?;
    enough(scores.len(), per_score, "scores", n)?;
    enough(log_var.len(), per_box, "log_var", n)?;
    Ok(GaussianOutputs {
        boxes: boxes[..per_box].to_vec(),
        scores: scores[..per_score].to_vec(),
        log_var: log_var[..per_box].to_vec(),
    })
}

/// Each frame's candidates, decoded from a batch of `n` in `layout`.
pub fn candidates(
    layout: Layout,
    outputs: &Outputs,
    n: usize,
) -> Result<Vec<Vec<Candidate>>, String> {
    let mut per_frame: Vec<Vec<Candidate>> = Vec::with_capacity(n.min(1 << 16));
    match layout {
        Layout::YoloV8 => {
            let name = outputs.first()?;
            let (shape, d) = outputs.f32(name)?;
            let (c, a) = (dim(shape, 1, name)?, dim(shape, 2, name)?);
            if c < 5 {
                return Err(format!(
                    "output `{name}` has shape {shape:?}: YOLOv8 needs 4 box rows and a class"
                ));
            }
            let frame = product(&[c, a], name)?;
            enough(d.len(), product(&[n, frame], name)?, name, n)?;
            for i in 0..n {
                let own = &d[i * frame..(i + 1) * frame];
                per_frame.push(decode::decode_yolov8(own, c, a));
            }
        }
        Layout::YoloNasBatch => {
            let (_, count) = outputs.i64("num_predictions")?;
            let (_, classes) = outputs.i64("pred_classes")?;
            let (bs, boxes) = outputs.f32("pred_boxes")?;
            let (_, scores) = outputs.f32("pred_scores")?;
            let k = dim(bs, 1, "pred_boxes")?;
            let (k4, nk) = (
                product(&[4, k], "pred_boxes")?,
                product(&[n, k], "pred_scores")?,
            );
            enough(count.len(), n, "num_predictions", n)?;
            enough(
                boxes.len(),
                product(&[n, k4], "pred_boxes")?,
                "pred_boxes",
                n,
            )?;
            enough(scores.len(), nk, "pred_scores", n)?;
            enough(classes.len(), nk, "pred_classes", n)?;
            for i in 0..n {
                per_frame.push(decode::decode_yolo_nas(
                    usize::try_from(count[i].max(0)).unwrap_or(usize::MAX),
                    &boxes[i * k4..(i + 1) * k4],
                    &scores[i * k..(i + 1) * k],
                    &classes[i * k..(i + 1) * k],
                ));
            }
        }
        Layout::YoloNasFlat => {
            let name = outputs.first()?;
            let (_, rows) = outputs.f32(name)?;
            for i in 0..n {
                per_frame.push(decode::decode_yolo_nas_flat(rows, i));
            }
        }
        Layout::Gaussian => return Ok(split_gaussian(&gaussian_outputs(outputs, n)?, n)),
    }
    Ok(per_frame)
}

/// Each frame's candidates of a batch of `n` (whose lengths
/// [`gaussian_outputs`] checked).
pub fn split_gaussian(out: &GaussianOutputs, n: usize) -> Vec<Vec<Candidate>> {
    let a = out.scores.len() / n.max(1);
    (0..n)
        .map(|i| {
            decode::decode_gaussian(
                &out.boxes[i * 4 * a..(i + 1) * 4 * a],
                &out.scores[i * a..(i + 1) * a],
                &out.log_var[i * 4 * a..(i + 1) * 4 * a],
            )
        })
        .collect()
}

/// Dimension `k` of an output's shape.
fn dim(shape: &[i64], k: usize, name: &str) -> Result<usize, String> {
    shape
        .get(k)
        .and_then(|&d| usize::try_from(d).ok())
        .ok_or_else(|| format!("output `{name}` has shape {shape:?}, with no dimension {k}"))
}

/// The product of `factors`, or an error naming the output it sizes.
fn product(factors: &[usize], name: &str) -> Result<usize, String> {
    factors
        .iter()
        .try_fold(1usize, |p, &f| p.checked_mul(f))
        .ok_or_else(|| format!("output `{name}` declares more values than memory holds"))
}

fn enough(len: usize, want: usize, name: &str, n: usize) -> Result<(), String> {
    if len < want {
        Err(format!(
            "output `{name}` holds {len} values, and a batch of {n} needs {want}"
        ))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gaussian(a: usize, frames: usize, short: bool) -> Outputs {
        let mut o = Outputs::default();
        let n = frames * a;
        o.push(
            "boxes",
            vec![frames as i64, a as i64, 4],
            Values::F32(vec![1.0; 4 * n]),
        );
        let scores = if short { n - 1 } else { n };
        o.push(
            "scores",
            vec![frames as i64, a as i64],
            Values::F32(vec![0.5; scores]),
        );
        o.push(
            "log_var",
            vec![frames as i64, a as i64, 4],
            Values::F32(vec![0.0; 4 * n]),
        );
        o
    }

    #[test]
    fn a_batch_decodes_frame_by_frame() {
        let per_frame = candidates(Layout::Gaussian, &gaussian(3, 2, false), 2).unwrap();
        assert_eq!(per_frame.len(), 2);
        assert!(per_frame.iter().all(|c| c.len() == 3));
    }

    #[test]
    fn outputs_of_the_wrong_shape_are_errors_naming_them() {
        let e = candidates(Layout::Gaussian, &gaussian(3, 2, true), 2).unwrap_err();
        assert!(e.contains("`scores` holds 5 values"), "{e}");
        let e = candidates(Layout::YoloNasBatch, &gaussian(3, 2, false), 2).unwrap_err();
        assert!(e.contains("no output `num_predictions`"), "{e}");
        // A dimension that overflows when multiplied by the batch.
        let mut o = Outputs::default();
        o.push(
            "out",
            vec![1, i64::MAX, i64::MAX],
            Values::F32(vec![0.0; 8]),
        );
        let e = candidates(Layout::YoloV8, &o, 1).unwrap_err();
        assert!(e.contains("more values than memory holds"), "{e}");
        let mut o = Outputs::default();
        o.push("boxes", vec![1, 2, 4], Values::I64(vec![0; 8]));
        let e = candidates(Layout::Gaussian, &o, 1).unwrap_err();
        assert!(e.contains("not float32"), "{e}");
        // No rows at all, and anchors beyond counting: an error, not a
        // loop over the anchors.
        let mut o = Outputs::default();
        o.push("out", vec![1, 0, i64::MAX], Values::F32(vec![]));
        let e = candidates(Layout::YoloV8, &o, 2).unwrap_err();
        assert!(e.contains("4 box rows and a class"), "{e}");
    }
}
