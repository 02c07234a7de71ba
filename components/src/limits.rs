//! Caps on what a description may ask of the host (DESIGN §6).
//!
//! A rig file, a scene file, a recording's metadata, a controller's reply
//! and a model's declared shapes all size allocations: raster pixels, grid
//! cells, frames, particles, threads. Each is checked against these caps
//! before anything is allocated from it, so a broken or hostile input gets
//! one line that says what is wrong instead of an abort or a hang. The caps
//! are far above the paper's rig (in brackets) and low enough that a run at
//! the caps fits a 2 GB address space; `docs/hardening.md` lists them.

/// The largest |bound| of a field of regard, degrees of gaze [20].
pub const FIELD_MAX_DEG: f64 = 60.0;
/// The largest |coordinate| anywhere in a scene, degrees of gaze (roads
/// and paths may run far beyond the field) [25].
pub const COORD_MAX_DEG: f64 = 1.0e4;
/// The fastest target, degrees of gaze per second [13].
pub const SPEED_MAX_DPS: f64 = 1.0e4;
/// The largest size of a shape or a target's scale factor [3].
pub const SIZE_MAX_DEG: f64 = 1.0e3;
/// The largest |angle| or arc length a motion or shape may start from,
/// degrees (they wrap; beyond this, doubles lose the degree).
pub const ANGLE_MAX_DEG: f64 = 1.0e9;
/// Targets in one scene [60].
pub const TARGETS_MAX: usize = 1_000;
/// Regions, occluders and distractors, each, in one scene [~150].
pub const SHAPES_MAX: usize = 10_000;
/// Polygon and path points in one scene, all together [~1 000].
pub const POINTS_MAX: usize = 1 << 20;

/// The wide camera's largest side, pixels [1440].
pub const WIDE_SIDE_MAX: u32 = 8192;
/// The wide camera's largest image, pixels [1.7 M].
pub const WIDE_PIXELS_MAX: u64 = 16 << 20;
/// The search camera's largest side, pixels [224].
pub const SEARCH_SIDE_MAX: u32 = 4096;
/// The search camera's largest frame, pixels [50 k].
pub const SEARCH_PIXELS_MAX: u64 = 4 << 20;
/// The simulator's painted world (the field and the wide view at the
/// search camera's resolution), pixels [37 M].
pub const WORLD_PIXELS_MAX: u64 = 100 << 20;
/// Cells of a gaze grid at the search's coverage resolution [160 k].
pub const GRID_CELLS_MAX: u64 = 4 << 20;

/// Camera frame rates, frames per second [437]; exposures are at least a
/// microsecond.
pub const FPS_MAX: f64 = 1.0e5;
/// The slowest mirror step or settling time, milliseconds [0.25].
pub const MIRROR_MS_MAX: f64 = 1.0e3;

/// Particles in one stage [64].
pub const STAGE_PARTICLES_MAX: u32 = 100_000;
/// Inference threads of one model [1].
pub const THREADS_MAX: usize = 64;

/// The most characters of hostile input an error repeats.
pub const ECHO_MAX: usize = 100;

/// Input repeated in an error, cut to [`ECHO_MAX`] characters with its
/// length stated where it is longer, its control characters escaped: a
/// 100 kB value named in full buries the message, and a terminal may take
/// an escape sequence in it for a command.
pub fn echo(input: &str) -> String {
    let (kept, cut) = match input.char_indices().nth(ECHO_MAX) {
        None => (input, false),
        Some((at, _)) => (&input[..at], true),
    };
    let mut out: String = kept
        .chars()
        .map(|c| match c.is_control() {
            true => c.escape_default().to_string(),
            false => c.to_string(),
        })
        .collect();
    if cut {
        out += &format!("… ({} bytes)", input.len());
    }
    out
}

/// A number as an error shows it: as Rust writes it where that is short,
/// in exponent form where not (`1e300`, not its 301 digits).
#[derive(Clone, Copy, Debug)]
pub struct Shown(pub f64);

impl std::fmt::Display for Shown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let plain = self.0.to_string();
        if plain.len() <= 24 {
            f.write_str(&plain)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Checks `x` is a finite number of at most `max` in magnitude; `what`
/// names the field in the error.
pub fn bounded(what: &str, x: f64, max: f64) -> Result<(), String> {
    if x.is_finite() && x.abs() <= max {
        Ok(())
    } else {
        Err(format!(
            "{what} must be a number within ±{max}, found {}",
            Shown(x)
        ))
    }
}

/// Checks `x` is a finite number in `(0, max]`.
pub fn positive(what: &str, x: f64, max: f64) -> Result<(), String> {
    if x.is_finite() && x > 0.0 && x <= max {
        Ok(())
    } else {
        Err(format!(
            "{what} must be > 0 and at most {max}, found {}",
            Shown(x)
        ))
    }
}

/// Checks every point is finite and within ±[`COORD_MAX_DEG`].
pub fn points_within(what: &str, points: &[[f64; 2]]) -> Result<(), String> {
    let max = COORD_MAX_DEG;
    match points
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite() && c.abs() <= max))
    {
        None => Ok(()),
        Some(k) => Err(format!(
            "{what}[{k}] must be two numbers within ±{max}°, found {:?}",
            points[k]
        )),
    }
}

/// Checks a count is at most `max`.
pub fn count(what: &str, n: usize, max: usize) -> Result<(), String> {
    if n <= max {
        Ok(())
    } else {
        Err(format!("{what}: {n} is more than the {max} allowed"))
    }
}

/// Checks a `w`×`h` image is non-empty and within both caps.
pub fn image_size(
    what: &str,
    w: u32,
    h: u32,
    side_max: u32,
    pixels_max: u64,
) -> Result<(), String> {
    let pixels = w as u64 * h as u64;
    if w == 0 || h == 0 {
        return Err(format!("{what} must be at least 1×1 pixels, found {w}×{h}"));
    }
    if w > side_max || h > side_max || pixels > pixels_max {
        return Err(format!(
            "{what} is {w}×{h} pixels; at most {side_max} a side and {} Mpx are allowed",
            pixels_max >> 20
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hostile_input_is_echoed_short() {
        assert_eq!(echo("r=40"), "r=40");
        let long = "x".repeat(100_000);
        let e = echo(&long);
        assert_eq!(e, format!("{}… (100000 bytes)", "x".repeat(100)));
        // Cut on a character, not inside one.
        let e = echo(&"é".repeat(150));
        assert!(
            e.starts_with(&"é".repeat(100)) && e.ends_with("(300 bytes)"),
            "{e}"
        );
        // An escape sequence is shown, not sent to the terminal.
        assert_eq!(echo("a\u{1b}[2Jb\n"), "a\\u{1b}[2Jb\\n");
        assert_eq!(Shown(1e300).to_string(), "1e300");
        assert_eq!(Shown(-2.5e-300).to_string(), "-2.5e-300");
        assert_eq!(Shown(0.25).to_string(), "0.25");
        assert_eq!(Shown(123456.0).to_string(), "123456");
        assert_eq!(Shown(f64::NAN).to_string(), "NaN");
        assert!(
            positive("r", 1e300, 1e4)
                .unwrap_err()
                .ends_with("found 1e300")
        );
    }

    #[test]
    fn checks_refuse_what_is_not_finite_or_out_of_range() {
        assert!(bounded("x", 3.0, 5.0).is_ok());
        assert!(bounded("x", -5.0, 5.0).is_ok());
        for bad in [f64::NAN, f64::INFINITY, -6.0] {
            let e = bounded("x", bad, 5.0).unwrap_err();
            assert!(e.starts_with("x must be"), "{e}");
        }
        assert!(positive("p", 1.0, 1.0).is_ok());
        assert!(positive("p", 0.0, 1.0).is_err());
        assert!(positive("p", f64::NAN, 1.0).is_err());
        assert!(
            count("targets", 3, 2)
                .unwrap_err()
                .contains("3 is more than the 2")
        );
    }

    #[test]
    fn image_sizes_are_capped_by_side_and_by_area() {
        assert!(image_size("wide", 1440, 1200, WIDE_SIDE_MAX, WIDE_PIXELS_MAX).is_ok());
        assert!(image_size("wide", 0, 1200, WIDE_SIDE_MAX, WIDE_PIXELS_MAX).is_err());
        let e = image_size("wide", 200_000, 1200, WIDE_SIDE_MAX, WIDE_PIXELS_MAX).unwrap_err();
        assert!(e.contains("200000×1200"), "{e}");
        // 8192 × 8192 is within the side cap but 64 Mpx.
        assert!(image_size("wide", 8192, 8192, WIDE_SIDE_MAX, WIDE_PIXELS_MAX).is_err());
    }
}
