//! Calibrations between the three spaces of DESIGN §1.
//!
//! * [`WideCalibration`]: wide pixels ↔ gaze, a scaled, shifted map with one
//!   radial distortion term, the usual model of a wide-angle lens. In
//!   simulation it is exact; on a rig it is measured.
//! * [`SearchOptics`]: search pixels ↔ gaze, the paper's refinement
//!   `ĝ = θ + α·(t − W/2)`.
//!
//! Pixel coordinates are continuous: pixel `(u, v)` covers `[u, u+1) × [v, v+1)`
//! and its centre is `(u + 0.5, v + 0.5)`.

use crate::geometry::{Gaze, GazeBox};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Degrees of gaze per search pixel on the paper's rig: its α = 0.002 V/px at
/// 4 °/V (±5 V ↔ ±20°). Target sizes "at nominal range" are defined with it.
pub const NOMINAL_ALPHA_DEG_PER_PX: f64 = 0.008;

/// Wide pixels ↔ gaze with radial distortion `d = n·(1 + k1·|n|²)`, where
/// `n = (g − axis_gaze) / norm_deg` is the normalised undistorted position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WideCalibration {
    pub width: u32,
    pub height: u32,
    /// Wide pixel (continuous) on which the optical axis lands.
    pub principal_px: [f64; 2],
    /// Gaze of the optical axis.
    pub axis_gaze: [f64; 2],
    /// Scale at the optical axis.
    pub px_per_deg: f64,
    /// Radial distortion; negative is barrel (the image edges see further out).
    pub k1: f64,
    /// The gaze radius that normalises `n`.
    pub norm_deg: f64,
}

impl Default for WideCalibration {
    fn default() -> Self {
        WideCalibration {
            width: 1440,
            height: 1200,
            principal_px: [720.0, 600.0],
            axis_gaze: [0.0, 0.0],
            px_per_deg: 30.0,
            k1: -0.02,
            norm_deg: 20.0,
        }
    }
}

impl WideCalibration {
    fn scale(&self) -> f64 {
        self.norm_deg * self.px_per_deg
    }

    /// Gaze → continuous wide pixel coordinates.
    pub fn gaze_to_wide(&self, g: Gaze) -> DVec2 {
        let n = (g - DVec2::from(self.axis_gaze)) / self.norm_deg;
        let d = n * (1.0 + self.k1 * n.length_squared());
        DVec2::from(self.principal_px) + d * self.scale()
    }

    /// Continuous wide pixel coordinates → gaze (Newton on the radius).
    pub fn wide_to_gaze(&self, p: DVec2) -> Gaze {
        let d = (p - DVec2::from(self.principal_px)) / self.scale();
        let rd = d.length();
        let n = if rd < 1e-12 {
            d
        } else {
            d * (undistort_radius(rd, self.k1) / rd)
        };
        DVec2::from(self.axis_gaze) + n * self.norm_deg
    }

    /// The gaze of every cell centre of a `cols` × `rows` grid of
    /// `cell`-pixel cells, in scan order. Exact on every fourth cell along
    /// each axis (and the last), bilinear between: the map is smooth, so
    /// the error stays within 0.05 px (an eightieth of a 4-px cell; the
    /// search jitters draws over the whole cell) for the lenses we model,
    /// at a sixteenth of the Newton solves.
    pub fn cell_centre_gazes(&self, cols: usize, rows: usize, cell: usize) -> Vec<Gaze> {
        let mut out = Vec::with_capacity(cols * rows);
        self.visit_cell_centre_gazes(cols, rows, cell, |_, g| out.push(g));
        out
    }

    /// [`Self::cell_centre_gazes`] without the vector: calls `visit(index,
    /// gaze)` for each cell in scan order.
    pub fn visit_cell_centre_gazes(
        &self,
        cols: usize,
        rows: usize,
        cell: usize,
        mut visit: impl FnMut(usize, Gaze),
    ) {
        const STEP: usize = 4;
        let knots = |n: usize| -> Vec<usize> {
            let mut k: Vec<usize> = (0..n).step_by(STEP).collect();
            if n > 0 && k.last() != Some(&(n - 1)) {
                k.push(n - 1);
            }
            k
        };
        let (kx, ky) = (knots(cols), knots(rows));
        let centre = |c: usize, r: usize| (DVec2::new(c as f64, r as f64) + 0.5) * cell as f64;
        let exact: Vec<Gaze> = ky
            .iter()
            .flat_map(|&r| kx.iter().map(move |&c| (c, r)))
            .map(|(c, r)| self.wide_to_gaze(centre(c, r)))
            .collect();
        // Knot interval and weight of each column and row.
        let bracket = |k: &[usize], i: usize| -> (usize, f64) {
            let j = (i / STEP).min(k.len().saturating_sub(2));
            if k.len() < 2 {
                return (0, 0.0);
            }
            (j, (i - k[j]) as f64 / (k[j + 1] - k[j]) as f64)
        };
        let nx = kx.len();
        for r in 0..rows {
            let (j, v) = bracket(&ky, r);
            for c in 0..cols {
                let (i, u) = bracket(&kx, c);
                let at = |dj: usize, di: usize| {
                    let (jj, ii) = ((j + dj).min(ky.len() - 1), (i + di).min(nx - 1));
                    exact[jj * nx + ii]
                };
                let top = at(0, 0).lerp(at(0, 1), u);
                let bottom = at(1, 0).lerp(at(1, 1), u);
                visit(r * cols + c, top.lerp(bottom, v));
            }
        }
    }

    /// The gaze box the whole image sees (sampled along the border).
    pub fn visible_gaze_box(&self) -> GazeBox {
        let (w, h) = (self.width as f64, self.height as f64);
        let steps = 64;
        let border = (0..=steps).flat_map(|i| {
            let s = i as f64 / steps as f64;
            [
                DVec2::new(s * w, 0.0),
                DVec2::new(s * w, h),
                DVec2::new(0.0, s * h),
                DVec2::new(w, s * h),
            ]
        });
        GazeBox::enclosing(border.map(|p| self.wide_to_gaze(p))).expect("border has points")
    }

    /// Checks the calibration is usable: positive sizes and a distortion
    /// that stays one-to-one over the whole image.
    pub fn validate(&self) -> Result<(), String> {
        use crate::limits::{FIELD_MAX_DEG, WIDE_PIXELS_MAX, WIDE_SIDE_MAX, bounded, positive};
        crate::limits::image_size(
            "the wide image",
            self.width,
            self.height,
            WIDE_SIDE_MAX,
            WIDE_PIXELS_MAX,
        )?;
        positive("wide px_per_deg", self.px_per_deg, 1.0e4)?;
        positive("wide norm_deg", self.norm_deg, 1.0e3)?;
        bounded("wide k1", self.k1, 10.0)?;
        let side = WIDE_SIDE_MAX as f64;
        bounded("wide principal_px[0]", self.principal_px[0], 4.0 * side)?;
        bounded("wide principal_px[1]", self.principal_px[1], 4.0 * side)?;
        bounded("wide axis_gaze[0]", self.axis_gaze[0], FIELD_MAX_DEG)?;
        bounded("wide axis_gaze[1]", self.axis_gaze[1], FIELD_MAX_DEG)?;
        let corner = (DVec2::new(self.width as f64, self.height as f64)
            - DVec2::from(self.principal_px))
        .abs()
        .max(DVec2::from(self.principal_px).abs())
            / self.scale();
        let rd = corner.length();
        // One-to-one while the distorted radius still grows: 1 + 3·k1·r² > 0.
        if self.k1 < 0.0 && rd >= 2.0 / (3.0 * (-3.0 * self.k1).sqrt()) {
            return Err(format!(
                "k1 = {} folds the image over at its corners; use a smaller |k1|",
                self.k1
            ));
        }
        // What the image sees must be a place the rig can look at: the
        // simulator paints it, at search resolution.
        let seen = self.visible_gaze_box();
        let reach = 4.0 * FIELD_MAX_DEG;
        if !(seen.min.is_finite() && seen.max.is_finite())
            || seen.min.min_element() < -reach
            || seen.max.max_element() > reach
        {
            return Err(format!(
                "the wide camera would see from ({:.1}°, {:.1}°) to ({:.1}°, {:.1}°); it must see \
                 within ±{reach}° (check px_per_deg, principal_px and k1)",
                seen.min.x, seen.min.y, seen.max.x, seen.max.y
            ));
        }
        Ok(())
    }
}

/// Solves `ru·(1 + k1·ru²) = rd` for the undistorted radius.
fn undistort_radius(rd: f64, k1: f64) -> f64 {
    let mut ru = rd;
    for _ in 0..12 {
        let f = ru * (1.0 + k1 * ru * ru) - rd;
        let df = 1.0 + 3.0 * k1 * ru * ru;
        if df.abs() < 1e-9 {
            break;
        }
        let step = f / df;
        ru -= step;
        if step.abs() < 1e-14 {
            break;
        }
    }
    ru
}

/// The search camera's geometry: frame size and α, degrees of gaze per pixel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchOptics {
    pub width: u32,
    pub height: u32,
    pub alpha_deg_per_px: f64,
}

impl Default for SearchOptics {
    fn default() -> Self {
        SearchOptics {
            width: 224,
            height: 224,
            alpha_deg_per_px: NOMINAL_ALPHA_DEG_PER_PX,
        }
    }
}

impl SearchOptics {
    /// Checks the frame size against the caps of [`crate::limits`] and that
    /// α makes a frame span between 0.01° and the widest field.
    pub fn validate(&self) -> Result<(), String> {
        use crate::limits::{FIELD_MAX_DEG, SEARCH_PIXELS_MAX, SEARCH_SIDE_MAX};
        crate::limits::image_size(
            "the search frame",
            self.width,
            self.height,
            SEARCH_SIDE_MAX,
            SEARCH_PIXELS_MAX,
        )?;
        let a = self.alpha_deg_per_px;
        crate::limits::positive("search alpha_deg_per_px", a, 1.0)?;
        let span = self.width.max(self.height) as f64 * a;
        if !(0.01..=2.0 * FIELD_MAX_DEG).contains(&span) {
            return Err(format!(
                "a search frame of {}×{} px at α = {a}°/px spans {span}°; it must span 0.01° to {}°",
                self.width,
                self.height,
                2.0 * FIELD_MAX_DEG
            ));
        }
        Ok(())
    }

    /// The paper's coordinate refinement `ĝ = θ + α·(t − (W/2, H/2))`: where a
    /// point `t` of a frame taken at mirror gaze `θ` lies in gaze space.
    pub fn refine_to_gaze(&self, theta: Gaze, t: DVec2) -> Gaze {
        theta + self.alpha_deg_per_px * (t - self.half_size())
    }

    /// The inverse of [`Self::refine_to_gaze`]: where gaze `g` lands in a
    /// frame taken at `theta`.
    pub fn gaze_to_pixel(&self, theta: Gaze, g: Gaze) -> DVec2 {
        self.half_size() + (g - theta) / self.alpha_deg_per_px
    }

    /// The gaze box one frame taken at `theta` covers.
    pub fn footprint(&self, theta: Gaze) -> GazeBox {
        GazeBox::from_centre_size(theta, self.half_size() * 2.0 * self.alpha_deg_per_px)
    }

    pub fn half_size(&self) -> DVec2 {
        DVec2::new(self.width as f64, self.height as f64) * 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_centre_gazes_match_the_exact_map() {
        for k1 in [0.0, -0.02, 0.1] {
            let cal = WideCalibration {
                k1,
                ..Default::default()
            };
            // 4-px cells over the whole image; 359 columns leave a short
            // last knot interval.
            let (cols, rows, cell) = (359, 300, 4);
            let fast = cal.cell_centre_gazes(cols, rows, cell);
            assert_eq!(fast.len(), cols * rows);
            let mut worst: f64 = 0.0;
            for r in 0..rows {
                for c in 0..cols {
                    let p = (DVec2::new(c as f64, r as f64) + 0.5) * cell as f64;
                    let err = (fast[r * cols + c] - cal.wide_to_gaze(p)).length();
                    worst = worst.max(err * cal.px_per_deg);
                }
            }
            // 0.022 px measured for k1 = −0.02 and 0.1; exact when k1 = 0.
            assert!(worst < 0.05, "k1 {k1}: {worst} px");
        }
    }

    #[test]
    fn wide_round_trip_within_half_a_pixel_everywhere() {
        let cal = WideCalibration::default();
        cal.validate().unwrap();
        let mut worst: f64 = 0.0;
        for v in (0..=cal.height).step_by(40) {
            for u in (0..=cal.width).step_by(40) {
                let p = DVec2::new(u as f64, v as f64);
                let back = cal.gaze_to_wide(cal.wide_to_gaze(p));
                worst = worst.max((back - p).length());
            }
        }
        assert!(worst < 0.5, "worst round-trip error {worst} px");
        assert!(
            worst < 1e-6,
            "Newton should converge tightly, got {worst} px"
        );
    }

    #[test]
    fn wide_centre_maps_to_axis_and_scale_holds_near_it() {
        let cal = WideCalibration::default();
        let c = cal.gaze_to_wide(DVec2::ZERO);
        assert_eq!(c, DVec2::new(720.0, 600.0));
        // 0.1° off axis: 3 px at 30 px/°, distortion negligible (k1·n² = 5e-7).
        let p = cal.gaze_to_wide(DVec2::new(0.1, 0.0));
        assert!((p.x - 723.0).abs() < 1e-5);
    }

    #[test]
    fn barrel_distortion_widens_the_view() {
        let cal = WideCalibration::default();
        let seen = cal.visible_gaze_box();
        // Without distortion the image would span ±24° × ±20°.
        assert!(seen.max.x > 24.0 && seen.max.y > 20.0);
        assert!(seen.max.x < 27.0 && seen.max.y < 23.0);
    }

    #[test]
    fn folding_distortion_is_rejected() {
        let cal = WideCalibration {
            k1: -0.5,
            ..Default::default()
        };
        assert!(cal.validate().unwrap_err().contains("k1"));
    }

    #[test]
    fn refinement_matches_hand_computation() {
        // θ = (1, 2), t = (150, 100), α = 0.008, W = H = 224:
        // ĝ = (1 + 0.008·38, 2 + 0.008·(−12)) = (1.304, 1.904).
        let optics = SearchOptics::default();
        let g = optics.refine_to_gaze(DVec2::new(1.0, 2.0), DVec2::new(150.0, 100.0));
        assert!((g - DVec2::new(1.304, 1.904)).length() < 1e-12);
        let back = optics.gaze_to_pixel(DVec2::new(1.0, 2.0), g);
        assert!((back - DVec2::new(150.0, 100.0)).length() < 1e-9);
    }

    #[test]
    fn one_search_frame_spans_about_1_8_degrees() {
        let fp = SearchOptics::default().footprint(DVec2::ZERO);
        assert!((fp.size().x - 1.792).abs() < 1e-12);
    }
}

/// Gaze ↔ DAC code of one mirror axis: the controller's DAC spans
/// `volts` over `2^bits − 1` codes, and the galvo turns `deg_per_volt`
/// (mechanical-to-optical gain included) around `zero_deg` at 0 V. The
/// paper's rig: ±5 V ↔ ±20°, 14 bits.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DacAxis {
    pub bits: u32,
    /// DAC output at code 0 and at the top code, volts.
    pub volts: [f64; 2],
    pub deg_per_volt: f64,
    pub zero_deg: f64,
}

impl Default for DacAxis {
    fn default() -> Self {
        DacAxis {
            bits: 14,
            volts: [-5.0, 5.0],
            deg_per_volt: 4.0,
            zero_deg: 0.0,
        }
    }
}

impl DacAxis {
    pub fn top_code(&self) -> u32 {
        (1u32 << self.bits) - 1
    }

    /// Degrees per DAC code.
    pub fn resolution_deg(&self) -> f64 {
        (self.volts[1] - self.volts[0]) * self.deg_per_volt / self.top_code() as f64
    }

    /// The nearest code to `deg`, or `None` outside the DAC's span.
    pub fn code(&self, deg: f64) -> Option<u16> {
        let volts = (deg - self.zero_deg) / self.deg_per_volt;
        let c = (volts - self.volts[0]) / (self.volts[1] - self.volts[0]) * self.top_code() as f64;
        let c = c.round();
        (c >= 0.0 && c <= self.top_code() as f64 && c.is_finite()).then_some(c as u16)
    }

    /// The gaze a code points at.
    pub fn degrees(&self, code: u16) -> f64 {
        let volts =
            self.volts[0] + (self.volts[1] - self.volts[0]) * code as f64 / self.top_code() as f64;
        self.zero_deg + volts * self.deg_per_volt
    }

    pub fn validate(&self, axis: &str) -> Result<(), String> {
        if !(1..=16).contains(&self.bits) {
            return Err(format!(
                "{axis} DAC bits must be 1 to 16, found {}",
                self.bits
            ));
        }
        let finite = self.volts.iter().all(|v| v.is_finite() && v.abs() <= 1e3)
            && self.deg_per_volt.is_finite()
            && self.deg_per_volt.abs() <= 1e3
            && self.zero_deg.is_finite()
            && self.zero_deg.abs() <= crate::limits::FIELD_MAX_DEG;
        if !finite {
            return Err(format!(
                "{axis} DAC needs finite volts within ±1000 V, deg_per_volt within ±1000 and \
                 zero_deg within ±{}°, found {:?}, {}, {}",
                crate::limits::FIELD_MAX_DEG,
                self.volts,
                self.deg_per_volt,
                self.zero_deg
            ));
        }
        if !(self.volts[1] > self.volts[0] && self.deg_per_volt != 0.0) {
            return Err(format!(
                "{axis} DAC needs volts [low, high] with low < high and deg_per_volt ≠ 0, found {:?}, {}",
                self.volts, self.deg_per_volt
            ));
        }
        Ok(())
    }
}

/// Both axes of the mirror's DAC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MirrorDac {
    pub h: DacAxis,
    pub v: DacAxis,
}

impl MirrorDac {
    pub fn codes(&self, g: crate::Gaze) -> Option<[u16; 2]> {
        Some([self.h.code(g.x)?, self.v.code(g.y)?])
    }

    pub fn gaze(&self, codes: [u16; 2]) -> crate::Gaze {
        crate::Gaze::new(self.h.degrees(codes[0]), self.v.degrees(codes[1]))
    }

    pub fn validate(&self) -> Result<(), String> {
        self.h.validate("horizontal")?;
        self.v.validate("vertical")
    }
}

#[cfg(test)]
mod dac_tests {
    use super::*;

    #[test]
    fn the_papers_dac_maps_plus_minus_20_degrees_onto_14_bits() {
        let a = DacAxis::default();
        // −20° → −5 V → code 0; +20° → +5 V → 16383; 0° → 8191.5 → 8192.
        assert_eq!(a.code(-20.0), Some(0));
        assert_eq!(a.code(20.0), Some(16383));
        assert_eq!(a.code(0.0), Some(8192));
        // 10° → 2.5 V → 7.5 / 10 · 16383 = 12287.25 → 12287.
        assert_eq!(a.code(10.0), Some(12287));
        assert_eq!(a.code(20.01), None, "outside the DAC's span");
        // One code is 40° / 16383 = 0.0024416°.
        assert!((a.resolution_deg() - 40.0 / 16383.0).abs() < 1e-15);
        // 12287 → −5 + 10 · 12287 / 16383 V = 2.49985 V → 9.99939°.
        assert!((a.degrees(12287) - 9.999_389_611_182_323).abs() < 1e-9);
    }

    #[test]
    fn a_gaze_goes_to_codes_and_back_within_half_a_code() {
        let dac = MirrorDac::default();
        let g = crate::Gaze::new(-7.3, 4.21);
        let back = dac.gaze(dac.codes(g).unwrap());
        assert!((back - g).abs().max_element() <= 0.5 * dac.h.resolution_deg() + 1e-12);
    }
}
