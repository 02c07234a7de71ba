//! PNG charts for `saccade bench`: line charts of a mean with a band of ±1
//! sd, and scatter plots, with axes, ticks and a legend. Text is set in
//! DejaVu Sans (`assets/fonts`, shipped with its licence), so the charts
//! look the same on every machine without a system font.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use image::{Rgb, RgbImage};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// One line of a chart: `(x, mean, sd)` points in x order.
pub struct Series {
    pub name: String,
    pub colour: [u8; 3],
    pub points: Vec<(f64, f64, f64)>,
    /// Draw points only (a scatter), no line or band.
    pub scatter: bool,
}

pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    /// Both axes in decades (log10), ticks at powers of ten.
    pub log_axes: bool,
    pub series: Vec<Series>,
}

/// Colours for up to eight series.
pub const PALETTE: [[u8; 3]; 8] = [
    [214, 39, 40],
    [31, 119, 180],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];

const W: u32 = 900;
const H: u32 = 560;
const LEFT: f64 = 80.0;
const RIGHT: f64 = 190.0;
const TOP: f64 = 50.0;
const BOTTOM: f64 = 60.0;

struct Canvas {
    img: RgbImage,
    font: FontRef<'static>,
}

impl Canvas {
    fn blend(&mut self, x: i64, y: i64, c: [u8; 3], a: f32) {
        if x < 0 || y < 0 || x >= self.img.width() as i64 || y >= self.img.height() as i64 {
            return;
        }
        let p = self.img.get_pixel_mut(x as u32, y as u32);
        for (v, c) in p.0.iter_mut().zip(c) {
            *v = (*v as f32 * (1.0 - a) + c as f32 * a).round() as u8;
        }
    }

    fn text(&mut self, s: &str, x: f64, y: f64, size: f32, anchor: f64) -> f64 {
        let scale = PxScale::from(size);
        let scaled = self.font.as_scaled(scale);
        let width: f32 = s
            .chars()
            .map(|c| scaled.h_advance(scaled.glyph_id(c)))
            .sum();
        let mut pen = x as f32 - width * anchor as f32;
        let base = y as f32 + scaled.ascent() * 0.5;
        let mut outlines = Vec::new();
        for c in s.chars() {
            let id = scaled.glyph_id(c);
            let glyph = id.with_scale_and_position(scale, point(pen, base));
            pen += scaled.h_advance(id);
            if let Some(o) = self.font.outline_glyph(glyph) {
                outlines.push(o);
            }
        }
        for o in outlines {
            let b = o.px_bounds();
            o.draw(|gx, gy, cov| {
                self.blend(
                    b.min.x as i64 + gx as i64,
                    b.min.y as i64 + gy as i64,
                    [0, 0, 0],
                    cov,
                );
            });
        }
        width as f64
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3], width: f64) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) * 2.0)
            .ceil()
            .max(1.0) as usize;
        let r = width / 2.0;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            self.dot(x, y, r, c, 1.0);
        }
    }

    fn dot(&mut self, x: f64, y: f64, r: f64, c: [u8; 3], a: f32) {
        let rr = r.ceil() as i64 + 1;
        for dy in -rr..=rr {
            for dx in -rr..=rr {
                let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                let d = ((px as f64 - x).powi(2) + (py as f64 - y).powi(2)).sqrt();
                let cov = (r + 0.5 - d).clamp(0.0, 1.0) as f32;
                if cov > 0.0 {
                    self.blend(px, py, c, cov * a);
                }
            }
        }
    }
}

/// "Nice" tick positions over `lo..hi`, about six of them.
pub fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// Ticks of a log axis over `lo..hi` (positive): the powers of ten, and
/// 2 and 5 times them where the range spans less than three decades.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let steps: &[f64] = if b - a < 3 { &[1.0, 2.0, 5.0] } else { &[1.0] };
    (a..=b)
        .flat_map(|e| steps.iter().map(move |m| m * 10f64.powi(e)))
        .filter(|t| *t >= lo * (1.0 - 1e-9) && *t <= hi * (1.0 + 1e-9))
        .collect()
}

fn label(v: f64) -> String {
    if v != 0.0 && (v.abs() < 0.01 || v.abs() >= 1e6) {
        format!("{v:e}")
    } else if v == v.round() {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').to_string()
    }
}

/// Draws `chart` as a 900×560 image.
pub fn draw(chart: &Chart) -> RgbImage {
    let mut c = Canvas {
        img: RgbImage::from_pixel(W, H, Rgb([255, 255, 255])),
        font: FontRef::try_from_slice(FONT).expect("the shipped font parses"),
    };
    let (x0, x1) = chart.x_range;
    let (y0, y1) = chart.y_range;
    let (pl, pr, pt, pb) = (LEFT, W as f64 - RIGHT, TOP, H as f64 - BOTTOM);
    let log = chart.log_axes;
    let t = |v: f64| if log { v.max(1e-300).log10() } else { v };
    let sx = |x: f64| pl + (t(x) - t(x0)) / (t(x1) - t(x0)).max(1e-12) * (pr - pl);
    let sy = |y: f64| pb - (t(y) - t(y0)) / (t(y1) - t(y0)).max(1e-12) * (pb - pt);
    let axis_ticks = |lo, hi| {
        if log {
            log_ticks(lo, hi)
        } else {
            ticks(lo, hi)
        }
    };
    for t in axis_ticks(y0, y1) {
        c.line((pl, sy(t)), (pr, sy(t)), [225, 225, 225], 1.0);
        c.text(&label(t), pl - 8.0, sy(t), 14.0, 1.0);
    }
    for t in axis_ticks(x0, x1) {
        c.line((sx(t), pt), (sx(t), pb), [235, 235, 235], 1.0);
        c.text(&label(t), sx(t), pb + 16.0, 14.0, 0.5);
    }
    c.line((pl, pb), (pr, pb), [0, 0, 0], 1.5);
    c.line((pl, pt), (pl, pb), [0, 0, 0], 1.5);
    c.text(&chart.title, (pl + pr) / 2.0, 22.0, 20.0, 0.5);
    c.text(&chart.x_label, (pl + pr) / 2.0, H as f64 - 18.0, 16.0, 0.5);
    c.text(&chart.y_label, 12.0, pt - 22.0, 16.0, 0.0);
    for s in &chart.series {
        let pts: Vec<(f64, f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.1.is_finite())
            .map(|&(x, m, sd)| (sx(x), sy(m), if sd.is_finite() { sd } else { 0.0 }))
            .collect();
        if s.scatter {
            // Points outside the axes are left out, not drawn on the legend.
            for &(x, y, _) in pts
                .iter()
                .filter(|p| (pl..=pr).contains(&p.0) && (pt..=pb).contains(&p.1))
            {
                c.dot(x, y, 3.0, s.colour, 0.8);
            }
            continue;
        }
        // The ±1 sd band, column by column between points.
        let finite: Vec<(f64, f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.1.is_finite())
            .map(|&(x, m, sd)| (x, m, if sd.is_finite() { sd } else { 0.0 }))
            .collect();
        let windows = finite.len().saturating_sub(1);
        for (k, w) in finite.windows(2).enumerate().filter(|_| !log) {
            let (a, b) = (w[0], w[1]);
            let (xa, xb) = (sx(a.0).round() as i64, sx(b.0).round() as i64);
            // Each column once: a window stops short of the next one's first.
            let end = if k + 1 == windows { xb + 1 } else { xb };
            for x in xa..end {
                let t = if xb > xa {
                    (x - xa) as f64 / (xb - xa) as f64
                } else {
                    0.0
                };
                let (m, sd) = (a.1 + (b.1 - a.1) * t, a.2 + (b.2 - a.2) * t);
                let (top, bottom) = (sy((m + sd).min(y1)), sy((m - sd).max(y0)));
                for y in top.round() as i64..=bottom.round() as i64 {
                    c.blend(x, y, s.colour, 0.12);
                }
            }
        }
        for w in pts.windows(2) {
            c.line((w[0].0, w[0].1), (w[1].0, w[1].1), s.colour, 2.5);
        }
        // Dense curves (a point every few pixels) read better without dots.
        if pts.len() <= 16 {
            for &(x, y, _) in &pts {
                c.dot(x, y, 3.5, s.colour, 1.0);
            }
        }
    }
    for (i, s) in chart.series.iter().enumerate() {
        let y = pt + 10.0 + 26.0 * i as f64;
        let x = pr + 20.0;
        if s.scatter {
            c.dot(x + 12.0, y, 3.5, s.colour, 1.0);
        } else {
            c.line((x, y), (x + 24.0, y), s.colour, 3.0);
        }
        c.text(&s.name, x + 32.0, y, 15.0, 0.0);
    }
    c.img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers_inside_the_range() {
        assert_eq!(
            ticks(0.0, 1.0),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(ticks(0.0, 800.0), vec![0.0, 200.0, 400.0, 600.0, 800.0]);
        assert_eq!(
            ticks(-15.0, 15.0),
            vec![-15.0, -10.0, -5.0, 0.0, 5.0, 10.0, 15.0]
        );
    }

    #[test]
    fn log_ticks_are_decades_or_their_1_2_5_steps() {
        assert_eq!(
            log_ticks(100.0, 100_000.0),
            vec![100.0, 1000.0, 10_000.0, 100_000.0]
        );
        assert_eq!(log_ticks(1.0, 10.0), vec![1.0, 2.0, 5.0, 10.0]);
    }

    #[test]
    fn a_chart_draws_its_series_in_their_colours() {
        let chart = Chart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x_range: (0.0, 10.0),
            y_range: (0.0, 1.0),
            log_axes: false,
            series: vec![Series {
                name: "a".into(),
                colour: [214, 39, 40],
                points: vec![(0.0, 0.5, 0.1), (10.0, 0.5, 0.1)],
                scatter: false,
            }],
        };
        let img = draw(&chart);
        assert_eq!(img.dimensions(), (W, H));
        // The line at y = 0.5 runs through the middle of the plot area.
        let y = (TOP + (H as f64 - BOTTOM)) / 2.0;
        let p = img.get_pixel(((LEFT + W as f64 - RIGHT) / 2.0) as u32, y.round() as u32);
        assert_eq!(p.0, [214, 39, 40]);
    }
}
