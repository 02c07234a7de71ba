//! A frame as a model's input: letterboxed into the input's size with
//! bilinear sampling, RGB in [0, 1], channels first, padded with grey 114
//! as ultralytics does; and its left-right mirror for mirror averaging.

use super::decode::Letterbox;
use saccade_components::Frame;

/// Writes `frame` letterboxed into a `w`×`h` input, RGB in [0, 1], channels
/// first; padding is grey 114 as in ultralytics. Bilinear sampling.
///
/// A frame of the input's own size (the search camera's 224×224 and the
/// shipped detector's input) is copied plane by plane through a table of
/// the 256 values `v / 255`, which gives the same bits as dividing each
/// pixel and runs a frame in a few tens of microseconds.
pub fn letterbox_into(frame: &Frame, fit: &Letterbox, (w, h): (u32, u32), out: &mut [f32]) {
    let plane = (w * h) as usize;
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let identity = fit.scale == 1.0 && fit.size == (frame.width, frame.height);
    if identity && fit.size == (w, h) {
        let unit: [f32; 256] = std::array::from_fn(|v| v as f32 / 255.0);
        for (c, out) in out.chunks_exact_mut(plane).take(3).enumerate() {
            for (o, px) in out.iter_mut().zip(frame.rgb.chunks_exact(3)) {
                *o = unit[px[c] as usize];
            }
        }
        return;
    }
    out.fill(114.0 / 255.0);
    let (x0, y0) = (fit.pad.x as usize, fit.pad.y as usize);
    for y in 0..fit.size.1 as usize {
        for x in 0..fit.size.0 as usize {
            let rgb = if identity {
                let i = 3 * (y * fw + x);
                [frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2]].map(|v| v as f32)
            } else {
                let sx = ((x as f64 + 0.5) / fit.scale - 0.5).clamp(0.0, (fw - 1) as f64);
                let sy = ((y as f64 + 0.5) / fit.scale - 0.5).clamp(0.0, (fh - 1) as f64);
                bilinear(frame, sx, sy)
            };
            let o = (y0 + y) * w as usize + x0 + x;
            for (c, v) in rgb.iter().enumerate() {
                out[c * plane + o] = v / 255.0;
            }
        }
    }
}

fn bilinear(f: &Frame, x: f64, y: f64) -> [f32; 3] {
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(f.width - 1), (y0 + 1).min(f.height - 1));
    let (tx, ty) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let p = |x, y| f.pixel(x, y).map(|v| v as f32);
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    std::array::from_fn(|k| {
        let top = a[k] + (b[k] - a[k]) * tx;
        let bottom = c[k] + (d[k] - c[k]) * tx;
        top + (bottom - top) * ty
    })
}

/// The model's input `data` mirrored left-right, rows `w` wide.
pub fn mirror_rows(data: &[f32], w: usize) -> Vec<f32> {
    let mut out = data.to_vec();
    out.chunks_exact_mut(w).for_each(|row| row.reverse());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_of_the_input_size_is_copied_exactly() {
        let rgb: Vec<u8> = (0..3 * 6).map(|i| (i * 37 % 256) as u8).collect();
        let frame = Frame {
            width: 3,
            height: 2,
            rgb: rgb.clone(),
            exposure_start: saccade_components::RigTime::ZERO,
            exposure: saccade_components::RigDuration(0),
            gaze: glam::DVec2::ZERO,
            sequence: 0,
            device_time_ns: None,
        };
        let fit = Letterbox::fit(3, 2, 3, 2);
        let mut out = vec![-1.0; 3 * 6];
        letterbox_into(&frame, &fit, (3, 2), &mut out);
        for p in 0..6 {
            for c in 0..3 {
                // The same bits as dividing, pixel by pixel.
                let want = rgb[3 * p + c] as f32 / 255.0;
                assert_eq!(out[c * 6 + p].to_bits(), want.to_bits());
            }
        }
    }

    #[test]
    fn letterboxing_scales_and_pads_with_grey() {
        let frame = Frame {
            width: 2,
            height: 1,
            rgb: vec![255, 0, 0, 0, 0, 255],
            exposure_start: saccade_components::RigTime::ZERO,
            exposure: saccade_components::RigDuration(0),
            gaze: glam::DVec2::ZERO,
            sequence: 0,
            device_time_ns: None,
        };
        let fit = Letterbox::fit(2, 1, 4, 4);
        assert_eq!(
            (fit.scale, fit.pad, fit.size),
            (2.0, glam::DVec2::new(0.0, 1.0), (4, 2))
        );
        let mut out = vec![0.0; 3 * 16];
        letterbox_into(&frame, &fit, (4, 4), &mut out);
        let grey = 114.0 / 255.0;
        // Row 0 is padding; row 1 starts with the red pixel.
        assert_eq!(out[0], grey);
        assert_eq!((out[4], out[16 + 4], out[32 + 4]), (1.0, 0.0, 0.0));
        // The right end of the row is the blue pixel.
        assert_eq!((out[7], out[32 + 7]), (0.0, 1.0));
    }
}
