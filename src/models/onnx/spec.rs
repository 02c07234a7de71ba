//! What `--detector learned[:ARGS]` and `--detector onnx:ARGS` ask for.
//!
//! `learned` is the detector shipped inside the program
//! (`models/detector.onnx`, saccade's own uncertainty detector), on the
//! built-in engine unless `backend=ort` says otherwise. `onnx` is a model
//! the user names with `model=`, on ONNX Runtime unless `backend=tract`
//! says otherwise; `onnx` with no model is the shipped detector on ONNX
//! Runtime, as it was before `learned` had a name, so that older
//! recordings still say what they ran.

use super::classes::ClassRef;
use super::decode::{Keep, Layout};
use crate::models::engine::Backend;
use std::path::PathBuf;

/// A detector to load.
#[derive(Clone, Debug, PartialEq)]
pub struct OnnxSpec {
    /// The model file; none for the shipped detector.
    pub model: Option<PathBuf>,
    pub backend: Backend,
    pub layout: Option<Layout>,
    /// The model's classes that are targets (`class=`, `classes=`); none
    /// named is class 0.
    pub classes: Vec<ClassRef>,
    pub min_score: f64,
    pub nms_iou: f64,
    pub threads: usize,
    /// Mirror averaging (test-time augmentation) of a `gaussian` model.
    pub mirror: bool,
}

const LEARNED_USAGE: &str =
    "use learned[:backend=tract|ort][,score=S][,iou=I][,threads=N][,mirror=on|off]";
const ONNX_USAGE: &str = "use onnx:model=FILE.onnx[,backend=ort|tract][,layout=yolov8|yolo-nas|yolo-nas-flat|gaussian][,class=K|classes=A,B,…][,score=S][,iou=I][,threads=N][,mirror=on|off]";

impl OnnxSpec {
    fn new(backend: Backend) -> OnnxSpec {
        OnnxSpec {
            model: None,
            backend,
            layout: None,
            classes: Vec::new(),
            // The search's own floor (`SearchConfig::min_score`): it uses
            // nothing below.
            min_score: 0.2,
            nms_iou: 0.5,
            threads: 1,
            mirror: false,
        }
    }

    /// `learned[:ARGS]`: the shipped detector.
    pub fn learned(args: &str) -> Result<OnnxSpec, String> {
        let mut spec = OnnxSpec::new(Backend::Tract);
        spec.read(args, "learned detector", LEARNED_USAGE, false)?;
        Ok(spec)
    }

    /// `onnx:ARGS`: a model the user names (the shipped one if none).
    pub fn onnx(args: &str) -> Result<OnnxSpec, String> {
        let mut spec = OnnxSpec::new(Backend::Ort);
        spec.read(args, "onnx detector", ONNX_USAGE, true)?;
        Ok(spec)
    }

    /// The model's target classes and thresholds, once `classes` are
    /// resolved to indices.
    pub fn keep(&self, classes: Vec<u32>) -> Keep {
        Keep {
            classes,
            min_score: self.min_score,
            nms_iou: self.nms_iou,
        }
    }

    /// Reads `key=value` pairs separated by commas; after `classes=`, bare
    /// words are further classes (`classes=car,truck`).
    fn read(&mut self, args: &str, what: &str, usage: &str, own: bool) -> Result<(), String> {
        let mut in_classes = false;
        for pair in args.split(',').filter(|p| !p.is_empty()) {
            let Some((k, v)) = pair.split_once('=') else {
                if in_classes {
                    self.classes.push(ClassRef::parse(pair));
                    continue;
                }
                return Err(format!("{what}: `{pair}` is not key=value; {usage}"));
            };
            in_classes = false;
            let bad = |is: &str| format!("{what}: {k}={v} is not {is}; {usage}");
            let unit = |is: &str| {
                v.parse::<f64>()
                    .ok()
                    .filter(|s| (0.0..=1.0).contains(s))
                    .ok_or_else(|| bad(is))
            };
            match k {
                "backend" => self.backend = Backend::named(v).ok_or_else(|| bad("tract or ort"))?,
                "score" => self.min_score = unit("a score in [0, 1]")?,
                "iou" => self.nms_iou = unit("an IoU in [0, 1]")?,
                "threads" => {
                    self.threads = super::threads::parse_threads(v)
                        .ok_or_else(|| bad(super::threads::THREADS))?
                }
                "mirror" => {
                    self.mirror = match v {
                        "on" => true,
                        "off" => false,
                        _ => return Err(bad("on or off")),
                    }
                }
                "model" if own => {
                    if v.is_empty() {
                        return Err(format!("{what}: model= names no file; {usage}"));
                    }
                    self.model = Some(PathBuf::from(v));
                }
                "layout" if own => {
                    self.layout = Some(
                        Layout::named(v)
                            .ok_or_else(|| format!("{what}: unknown layout `{v}`; {usage}"))?,
                    )
                }
                "class" if own => {
                    let i = v.parse().map_err(|_| bad("a class index"))?;
                    self.classes = vec![ClassRef::Index(i)];
                }
                "classes" if own => {
                    if v.is_empty() {
                        return Err(bad("a list of classes"));
                    }
                    self.classes = vec![ClassRef::parse(v)];
                    in_classes = true;
                }
                "model" | "layout" | "class" | "classes" => {
                    return Err(format!(
                        "{what}: {k}= is for a model of your own: the learned detector is the \
                         shipped model; use onnx:model=FILE.onnx,{k}=…"
                    ));
                }
                _ => return Err(format!("{what}: unknown argument `{k}`; {usage}")),
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn onnx_arguments_parse_and_bad_ones_say_how_to_write_them() {
        let s = OnnxSpec::onnx("model=m.onnx,layout=yolov8,class=2,score=0.4,iou=0.6,threads=2")
            .unwrap();
        assert_eq!(s.model, Some(PathBuf::from("m.onnx")));
        assert_eq!(s.layout, Some(Layout::YoloV8));
        assert_eq!(s.classes, vec![ClassRef::Index(2)]);
        assert_eq!((s.min_score, s.nms_iou, s.threads), (0.4, 0.6, 2));
        assert_eq!(s.backend, Backend::Ort, "users' models run on ONNX Runtime");
        let s = OnnxSpec::onnx("model=m.onnx,classes=car,truck,score=0.3,backend=tract").unwrap();
        assert_eq!(
            s.classes,
            vec![ClassRef::Name("car".into()), ClassRef::Name("truck".into())]
        );
        assert_eq!((s.min_score, s.backend), (0.3, Backend::Tract));
        assert_eq!(OnnxSpec::onnx("").unwrap().model, None, "the shipped model");
        assert!(!OnnxSpec::onnx("").unwrap().mirror, "off by default");
        assert!(OnnxSpec::onnx("mirror=on").unwrap().mirror);
        for bad in [
            "model=",
            "model=m.onnx,score=2",
            "mirror=yes",
            "model=m.onnx,layout=ssd",
            "model",
            "backend=cuda",
            "car,classes=car",
        ] {
            let e = OnnxSpec::onnx(bad).unwrap_err();
            assert!(e.contains("use onnx:model=FILE.onnx"), "{bad}: {e}");
        }
    }

    #[test]
    fn learned_runs_the_shipped_model_on_the_built_in_engine() {
        let s = OnnxSpec::learned("").unwrap();
        assert_eq!(
            (s.model.clone(), s.backend, s.mirror),
            (None, Backend::Tract, false)
        );
        let s = OnnxSpec::learned("backend=ort,threads=2,mirror=on").unwrap();
        assert_eq!((s.backend, s.threads, s.mirror), (Backend::Ort, 2, true));
        let e = OnnxSpec::learned("model=m.onnx").unwrap_err();
        assert!(e.contains("use onnx:model=FILE.onnx,model="), "{e}");
        let e = OnnxSpec::learned("threads=0").unwrap_err();
        assert!(e.contains("use learned[:backend=tract|ort]"), "{e}");
    }
}
