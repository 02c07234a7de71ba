//! The ONNX segmenter: `--segmenter onnx:model=FILE.onnx,labels=road;grass;…
//! [,backend=ort|tract][,threads=N]`, on ONNX Runtime unless `backend=tract`
//! says otherwise.
//!
//! The model takes the panorama letterboxed into its `[1, 3, H, W]` input and
//! gives logits `[1, C, h, w]`, one channel per name in `labels` (in order;
//! names are saccade's labels: road, sidewalk, parking, grass, tree,
//! building, water, sky, floor, wall, furniture). Each 4×4-pixel cell of the
//! panorama takes the class with the highest logit where its centre falls. A
//! channel named `car` is not a ground label: cells where it wins become
//! panorama objects (4-connected blobs, confidence = the blob's mean
//! softmax probability of `car`) and take the best ground label beneath.

use super::decode::Letterbox;
use super::input::letterbox_into;
use super::session::{Loaded, load_session};
use crate::models::engine::{Backend, Session};
use saccade_components::segment::{
    LabelMap, PanoramaObject, SegmentError, Segmentation, Segmenter,
};
use saccade_components::{Frame, Label};
use std::path::{Path, PathBuf};

/// Wide pixels per label cell, as the built-in segmenter.
const CELL: usize = 4;

/// What a channel of the model's output stands for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Channel {
    Ground(Label),
    Car,
}

/// What `onnx:ARGS` asks of a segmenter.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmenterSpec {
    pub model: PathBuf,
    pub channels: Vec<Channel>,
    pub backend: Backend,
    pub threads: usize,
}

impl SegmenterSpec {
    pub fn parse(args: &str) -> Result<SegmenterSpec, String> {
        let usage = "use onnx:model=FILE.onnx,labels=NAME;NAME;…[,backend=ort|tract][,threads=N] with one name per output channel \
                     (road, sidewalk, parking, grass, tree, building, water, sky, floor, wall, furniture, car)";
        let (mut model, mut channels, mut threads) = (None, None, 1);
        let mut backend = Backend::Ort;
        for pair in args.split(',').filter(|p| !p.is_empty()) {
            let bad = || format!("onnx segmenter: bad argument `{pair}`; {usage}");
            match pair.split_once('=').ok_or_else(bad)? {
                ("model", v) if !v.is_empty() => model = Some(PathBuf::from(v)),
                ("labels", v) => {
                    let named = v
                        .split(';')
                        .map(|n| {
                            if n == "car" {
                                return Ok(Channel::Car);
                            }
                            Label::ALL
                                .iter()
                                .find(|l| l.name() == n)
                                .map(|l| Channel::Ground(*l))
                                .ok_or_else(|| {
                                    format!("onnx segmenter: unknown label `{n}`; {usage}")
                                })
                        })
                        .collect::<Result<Vec<_>, _>>()?;
                    channels = Some(named);
                }
                ("threads", v) => {
                    threads = super::threads::parse_threads(v).ok_or_else(bad)?;
                }
                ("backend", v) => backend = Backend::named(v).ok_or_else(bad)?,
                _ => return Err(bad()),
            }
        }
        let model = model.ok_or_else(|| format!("onnx segmenter: no model given; {usage}"))?;
        let channels =
            channels.ok_or_else(|| format!("onnx segmenter: no labels given; {usage}"))?;
        if !channels.iter().any(|c| matches!(c, Channel::Ground(_))) {
            return Err(format!(
                "onnx segmenter: labels name no ground label; {usage}"
            ));
        }
        Ok(SegmenterSpec {
            model,
            channels,
            backend,
            threads,
        })
    }
}

/// A segmenter running an ONNX model.
pub struct OnnxSegmenter {
    name: String,
    session: Box<dyn Session>,
    size: (u32, u32),
    channels: Vec<Channel>,
}

impl OnnxSegmenter {
    pub fn load(
        spec: &SegmenterSpec,
        runtime_flag: Option<&Path>,
    ) -> Result<OnnxSegmenter, String> {
        let shown = spec.model.display().to_string();
        let at = |m: String| format!("onnx segmenter model {shown}: {m}");
        let bytes = crate::files::read(&spec.model, crate::files::FileKind::Model).map_err(at)?;
        let Loaded { session, size, .. } =
            load_session(spec.backend, &bytes, spec.threads, runtime_flag).map_err(at)?;
        let [out] = session.outputs() else {
            return Err(at(format!(
                "expected one output [1, C, h, w] of logits, found {} outputs",
                session.outputs().len()
            )));
        };
        if out.shape.len() != 4 {
            return Err(at(format!(
                "expected one output [1, C, h, w] of logits, found {}",
                out.describe()
            )));
        }
        let channels = out.shape[1];
        if channels != spec.channels.len() as i64 {
            return Err(at(format!(
                "its output has {channels} channels and labels= names {}; name one label per channel, in order",
                spec.channels.len()
            )));
        }
        Ok(OnnxSegmenter {
            name: format!("onnx {shown} on {}", spec.backend.name()),
            session,
            size,
            channels: spec.channels.clone(),
        })
    }

    fn run(&mut self, pano: &Frame) -> Result<Segmentation, String> {
        let (w, h) = self.size;
        let fit = Letterbox::fit(pano.width, pano.height, w, h);
        let mut data = vec![0f32; 3 * (w * h) as usize];
        letterbox_into(pano, &fit, (w, h), &mut data);
        let outputs = self.session.run([1, 3, h as usize, w as usize], data)?;
        let name = self.session.outputs()[0].name.clone();
        let (shape, logits) = outputs.f32(&name)?;
        let dims: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
        let [_, c, oh, ow] = dims[..] else {
            return Err(format!(
                "the output has shape {shape:?}; expected [1, C, h, w]"
            ));
        };
        let values = c.checked_mul(oh).and_then(|v| v.checked_mul(ow));
        if c == 0 || oh == 0 || ow == 0 || values.is_none_or(|v| logits.len() < v) {
            return Err(format!(
                "the output has shape {shape:?} and {} values; expected [1, C, h, w] with none of them 0",
                logits.len()
            ));
        }
        Ok(label_cells(
            logits,
            (c, oh, ow),
            &self.channels,
            &fit,
            (w, h),
            (pano.width, pano.height),
        ))
    }
}

/// The label map and car blobs of `[C, oh, ow]` logits for a panorama of
/// `pano` pixels fitted by `fit` into an input of `input` pixels.
pub fn label_cells(
    logits: &[f32],
    (c, oh, ow): (usize, usize, usize),
    channels: &[Channel],
    fit: &Letterbox,
    input: (u32, u32),
    pano: (u32, u32),
) -> Segmentation {
    let (cols, rows) = (pano.0 as usize / CELL, pano.1 as usize / CELL);
    let mut labels = Vec::with_capacity(cols * rows);
    let mut car = vec![0f32; cols * rows];
    let at = |k: usize, y: usize, x: usize| logits[(k * oh + y) * ow + x];
    for r in 0..rows {
        for col in 0..cols {
            // The cell centre in input pixels, then in output pixels.
            let p =
                (glam::DVec2::new(col as f64, r as f64) + 0.5) * CELL as f64 * fit.scale + fit.pad;
            let x = ((p.x / input.0 as f64 * ow as f64) as usize).min(ow - 1);
            let y = ((p.y / input.1 as f64 * oh as f64) as usize).min(oh - 1);
            let mut best = (f32::MIN, Label::Road);
            let (mut max, mut car_logit) = (f32::MIN, None);
            for (k, ch) in channels.iter().enumerate().take(c) {
                let v = at(k, y, x);
                max = max.max(v);
                match ch {
                    Channel::Ground(l) if v > best.0 => best = (v, *l),
                    Channel::Car => car_logit = Some(v),
                    _ => {}
                }
            }
            labels.push(best.1);
            if let Some(v) = car_logit.filter(|&v| v >= max) {
                let z: f32 = (0..c).map(|k| (at(k, y, x) - max).exp()).sum();
                car[r * cols + col] = (v - max).exp() / z;
            }
        }
    }
    let objects = car_blobs(&car, cols, rows);
    Segmentation {
        map: LabelMap {
            cols,
            rows,
            cell: CELL,
            labels,
        },
        objects,
    }
}

/// 4-connected blobs of cells where `car` won, as panorama objects.
fn car_blobs(car: &[f32], cols: usize, rows: usize) -> Vec<PanoramaObject> {
    let mut seen = vec![false; car.len()];
    let mut out = Vec::new();
    for start in 0..car.len() {
        if car[start] == 0.0 || seen[start] {
            continue;
        }
        seen[start] = true;
        let mut stack = vec![start];
        let (mut lo, mut hi, mut sum, mut n) = ((usize::MAX, usize::MAX), (0, 0), 0.0, 0);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % cols, i / cols);
            lo = (lo.0.min(x), lo.1.min(y));
            hi = (hi.0.max(x), hi.1.max(y));
            sum += car[i] as f64;
            n += 1;
            let near = [
                (x > 0).then(|| i - 1),
                (x + 1 < cols).then(|| i + 1),
                (y > 0).then(|| i - cols),
                (y + 1 < rows).then(|| i + cols),
            ];
            for j in near.into_iter().flatten() {
                if car[j] > 0.0 && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        let px = |c: usize| (c * CELL) as f64;
        out.push(PanoramaObject {
            min: glam::DVec2::new(px(lo.0), px(lo.1)),
            max: glam::DVec2::new(px(hi.0 + 1), px(hi.1 + 1)),
            confidence: sum / n as f64,
        });
    }
    out
}

impl Segmenter for OnnxSegmenter {
    fn name(&self) -> &str {
        &self.name
    }

    fn segment(&mut self, panorama: &Frame) -> Result<Segmentation, SegmentError> {
        self.run(panorama).map_err(|message| SegmentError {
            segmenter: self.name.clone(),
            message,
        })
    }

    fn engine(&self) -> Option<&str> {
        Some(self.session.backend().name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_take_the_best_ground_label_and_car_wins_become_objects() {
        // 2 channels (road, tree) + car on a 4×4 output; an 16×16 panorama
        // fitted 1:1 into a 16×16 input: each output pixel is 4×4 px, one
        // cell. Top half road, bottom half tree, car wins at (1, 1).
        let (c, oh, ow) = (3, 4, 4);
        let mut logits = vec![0f32; c * oh * ow];
        for y in 0..4 {
            for x in 0..4 {
                let k = if y < 2 { 0 } else { 1 };
                logits[(k * oh + y) * ow + x] = 2.0;
            }
        }
        logits[(2 * oh + 1) * ow + 1] = 5.0;
        let channels = [
            Channel::Ground(Label::Road),
            Channel::Ground(Label::Tree),
            Channel::Car,
        ];
        let fit = Letterbox::fit(16, 16, 16, 16);
        let s = label_cells(&logits, (c, oh, ow), &channels, &fit, (16, 16), (16, 16));
        assert_eq!((s.map.cols, s.map.rows), (4, 4));
        assert_eq!(s.map.at(3, 0), Label::Road);
        assert_eq!(s.map.at(0, 3), Label::Tree);
        // Under the car the best ground label is road.
        assert_eq!(s.map.at(1, 1), Label::Road);
        assert_eq!(s.objects.len(), 1);
        let o = &s.objects[0];
        assert_eq!(
            (o.min.to_array(), o.max.to_array()),
            ([4.0, 4.0], [8.0, 8.0])
        );
        // softmax of (2, 0, 5) at the car: e^5 / (e^2 + 1 + e^5).
        let want = 5f64.exp() / (2f64.exp() + 1.0 + 5f64.exp());
        assert!((o.confidence - want).abs() < 1e-6);
    }

    #[test]
    fn labels_must_be_known_and_include_the_ground() {
        assert!(SegmenterSpec::parse("model=m.onnx,labels=road;car").is_ok());
        let e = SegmenterSpec::parse("model=m.onnx,labels=road;lava").unwrap_err();
        assert!(e.contains("unknown label `lava`"), "{e}");
        let e = SegmenterSpec::parse("model=m.onnx,labels=car").unwrap_err();
        assert!(e.contains("no ground label"), "{e}");
        let e = SegmenterSpec::parse("labels=road").unwrap_err();
        assert!(e.contains("no model given"), "{e}");
    }
}
