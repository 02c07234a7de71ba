//! The images a stage writes, on Foxglove's well-known schemas: the
//! frames as they came, the PPM posterior scaled to be seen, and the
//! overlays (particles and targets on the panorama, detection boxes on a
//! search frame) in the frames' own pixels, so a viewer draws them
//! without knowing the rig.

use super::records::ParticleRow;
use foxglove::messages::{
    Color, ImageAnnotations, Point2, PointsAnnotation, RawImage, Timestamp,
    points_annotation::Type as PointsType,
};
use saccade_components::search::{PpmGrid, RigGeometry, Target};
use saccade_components::{Frame, GazeBox, RigTime};

/// The probability searching posterior (prior density × what gazes left
/// unseen) on its square gaze grid, as a 32-bit float image.
pub fn posterior_image(grid: &PpmGrid, at: RigTime) -> Option<RawImage> {
    let post = &grid.posterior;
    let (cols, rows) = (post.prior.cols, post.prior.rows);
    if post.is_empty() || post.prior.mass.len() != cols * rows {
        return None;
    }
    // Scaled to its own largest cell: a cell holds about 1e-4 of the mass,
    // which an image viewer shows as black; where the mass lies is what
    // the image is for.
    let mass = post.map().mass;
    let top = mass.iter().copied().fold(0.0, f64::max);
    let scale = if top > 0.0 && top.is_finite() {
        1.0 / top
    } else {
        0.0
    };
    let mut data = Vec::with_capacity(4 * cols * rows);
    for m in mass {
        data.extend_from_slice(&((m * scale) as f32).to_le_bytes());
    }
    Some(RawImage {
        timestamp: stamp(at),
        frame_id: "ppm".into(),
        width: cols as u32,
        height: rows as u32,
        encoding: "32FC1".into(),
        step: 4 * cols as u32,
        data: data.into(),
    })
}

fn stamp(t: RigTime) -> Option<Timestamp> {
    Some(Timestamp::new(
        (t.0 / 1_000_000_000) as u32,
        (t.0 % 1_000_000_000) as u32,
    ))
}

pub fn raw_image(frame: &Frame, frame_id: &str) -> RawImage {
    RawImage {
        timestamp: stamp(frame.exposure_start),
        frame_id: frame_id.into(),
        width: frame.width,
        height: frame.height,
        encoding: "rgb8".into(),
        step: 3 * frame.width,
        data: frame.rgb.clone().into(),
    }
}

fn outline(
    t: RigTime,
    min: [f64; 2],
    max: [f64; 2],
    color: Color,
    thickness: f64,
) -> PointsAnnotation {
    let p = |x: f64, y: f64| Point2 { x, y };
    PointsAnnotation {
        timestamp: stamp(t),
        r#type: PointsType::LineLoop as i32,
        points: vec![
            p(min[0], min[1]),
            p(max[0], min[1]),
            p(max[0], max[1]),
            p(min[0], max[1]),
        ],
        outline_color: Some(color),
        outline_colors: Vec::new(),
        fill_color: None,
        thickness,
        metadata: Vec::new(),
    }
}

const GREEN: Color = Color {
    r: 0.2,
    g: 1.0,
    b: 0.3,
    a: 1.0,
};
const YELLOW: Color = Color {
    r: 1.0,
    g: 0.9,
    b: 0.1,
    a: 1.0,
};

/// Detection boxes on a search frame.
pub fn search_annotations(
    frame: &Frame,
    hits: &[saccade_components::detect::Detection],
) -> ImageAnnotations {
    ImageAnnotations {
        timestamp: stamp(frame.exposure_start),
        points: hits
            .iter()
            .map(|d| {
                outline(
                    frame.exposure_start,
                    d.min.to_array(),
                    d.max.to_array(),
                    GREEN,
                    2.0,
                )
            })
            .collect(),
        ..Default::default()
    }
}

/// Particles (points) and targets (boxes) on the panorama, in its pixels.
pub fn wide_annotations(
    frame: &Frame,
    geom: &RigGeometry,
    ps: &[ParticleRow],
    ts: &[&Target],
) -> ImageAnnotations {
    let to_px = |g: saccade_components::Gaze| {
        let p = geom.wide.gaze_to_wide(g);
        Point2 { x: p.x, y: p.y }
    };
    let mut points = vec![PointsAnnotation {
        timestamp: stamp(frame.exposure_start),
        r#type: PointsType::Points as i32,
        points: ps.iter().map(|(p, ..)| to_px(p.gaze)).collect(),
        outline_color: Some(YELLOW),
        outline_colors: Vec::new(),
        fill_color: Some(YELLOW),
        thickness: 4.0,
        metadata: Vec::new(),
    }];
    for t in ts {
        let b: GazeBox = t.bbox;
        let (a, c) = (to_px(b.min), to_px(b.max));
        points.push(outline(
            frame.exposure_start,
            [a.x, a.y],
            [c.x, c.y],
            GREEN,
            2.0,
        ));
    }
    ImageAnnotations {
        timestamp: stamp(frame.exposure_start),
        points,
        ..Default::default()
    }
}
