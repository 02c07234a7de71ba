//! What the host accepts of a mirror controller's replies.
//!
//! A controller is a device like any other: what it says is checked
//! before it is used. INFO must describe a ramp and limits the DAC can
//! hold, for this host's session, and becomes a [`MirrorModel`] that
//! passes the model's own checks (the one validation step of DESIGN §6);
//! MOVED must go where it was asked and take no longer than that ramp
//! allows plus a margin; STATUS must name codes inside the limits. Anything
//! else is a fault of the controller, reported in words.

use super::protocol::{Reply, VERSION};
use saccade_components::calibration::MirrorDac;
use saccade_components::{DeviceError, FieldOfRegard, MirrorModel};

/// The slack a MOVED's duration may take beyond the ramp INFO described, on
/// top of a quarter of it: a firmware with position feedback may report
/// the measured time.
pub const MOVE_MARGIN_US: u64 = 1_000;

/// The ramp and limits a controller reported, in its own codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ramp {
    pub step_codes: u16,
    pub step_us: u16,
    pub settle_us: u16,
    pub limits: [u16; 4],
}

impl Ramp {
    /// `step_us · max(1, ceil(d / step_codes)) + settle_us` for a move of
    /// Chebyshev distance `d` codes (the protocol's motion model).
    pub fn move_us(&self, from: [u16; 2], to: [u16; 2]) -> u64 {
        let d = from[0].abs_diff(to[0]).max(from[1].abs_diff(to[1])) as u64;
        let steps = d.div_ceil(self.step_codes.max(1) as u64).max(1);
        self.step_us as u64 * steps + self.settle_us as u64
    }

    /// Checks `codes` lie within the limits INFO gave (and so the DAC).
    pub fn check_codes(&self, codes: [u16; 2], what: &str) -> Result<[u16; 2], DeviceError> {
        let l = self.limits;
        let inside = (l[0]..=l[1]).contains(&codes[0]) && (l[2]..=l[3]).contains(&codes[1]);
        if inside {
            return Ok(codes);
        }
        Err(fault(format!(
            "{what} reports codes {codes:?}, outside the limits {l:?} its INFO gave"
        )))
    }

    /// Checks a MOVED from `from` for `asked`: the same codes, and no
    /// longer than the ramp allows (a quarter and [`MOVE_MARGIN_US`] over).
    pub fn check_moved(
        &self,
        from: [u16; 2],
        asked: [u16; 2],
        codes: [u16; 2],
        us: u32,
    ) -> Result<(), DeviceError> {
        if codes != asked {
            return Err(fault(format!(
                "MOVED reports codes {codes:?} for a MOVE to {asked:?}"
            )));
        }
        let ramp = self.move_us(from, asked);
        let most = ramp + ramp / 4 + MOVE_MARGIN_US;
        if us as u64 > most {
            return Err(fault(format!(
                "MOVED reports a move of {us} µs from {from:?} to {asked:?}, and the ramp INFO \
                 gave allows {ramp} µs (at most {most} µs with the margin)"
            )));
        }
        Ok(())
    }
}

/// Checks an INFO reply to the HELLO of `session` and makes the ramp and
/// the mirror model of it: protocol 2, the rig's DAC, a step of at least
/// one code and one microsecond, limits inside the DAC and ordered; the
/// model must pass [`MirrorModel::validate`] as any other description.
pub fn check_info(
    info: &Reply,
    session: u32,
    dac: &MirrorDac,
) -> Result<(Ramp, MirrorModel), DeviceError> {
    let &Reply::Info {
        version,
        dac_bits,
        step_codes,
        step_us,
        settle_us,
        limits,
        session: echoed,
    } = info
    else {
        return Err(fault(format!("HELLO answered with {info:?}")));
    };
    if version != VERSION || dac_bits as u32 != dac.h.bits {
        return Err(fault(format!(
            "the controller speaks protocol {version} with a {dac_bits}-bit DAC; this driver \
             speaks {VERSION} and the rig file says {} bits (docs/mirror-protocol.md says what \
             changed in version {VERSION})",
            dac.h.bits
        )));
    }
    if echoed != session {
        return Err(fault(format!(
            "INFO names session {echoed:#010x}, and this host's HELLO said {session:#010x}: a \
             reply to another host"
        )));
    }
    if step_codes == 0 || step_us == 0 {
        return Err(fault(format!(
            "INFO describes a ramp of {step_codes} codes every {step_us} µs; both must be at \
             least 1"
        )));
    }
    let top = dac.h.top_code().min(dac.v.top_code());
    let ordered = limits[0] < limits[1] && limits[2] < limits[3];
    if !ordered || limits.iter().any(|&c| c as u32 > top) {
        return Err(fault(format!(
            "INFO gives limits {limits:?}; they must be [h_min, h_max, v_min, v_max] with \
             min < max, within the {dac_bits}-bit DAC (0 to {top})"
        )));
    }
    let h = [dac.h.degrees(limits[0]), dac.h.degrees(limits[1])];
    let v = [dac.v.degrees(limits[2]), dac.v.degrees(limits[3])];
    let model = MirrorModel {
        step_deg: step_codes as f64 * dac.h.resolution_deg().abs(),
        step_ms: step_us as f64 * 1e-3,
        settle_ms: settle_us as f64 * 1e-3,
        limits: FieldOfRegard {
            h: [h[0].min(h[1]), h[0].max(h[1])],
            v: [v[0].min(v[1]), v[0].max(v[1])],
        },
    };
    model
        .validate()
        .map_err(|e| fault(format!("INFO describes a mirror saccade cannot use: {e}")))?;
    let ramp = Ramp {
        step_codes,
        step_us,
        settle_us,
        limits,
    };
    Ok((ramp, model))
}

/// A link or protocol failure: the controller cannot be relied on.
pub fn fault(reason: String) -> DeviceError {
    DeviceError::Disconnected {
        device: "mirror",
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's controller: 164 codes every 250 µs over the whole
    /// 14-bit DAC, for session 7.
    fn info() -> Reply {
        Reply::Info {
            version: VERSION,
            dac_bits: 14,
            step_codes: 164,
            step_us: 250,
            settle_us: 0,
            limits: [0, 16383, 0, 16383],
            session: 7,
        }
    }

    fn refused(reply: Reply) -> String {
        check_info(&reply, 7, &MirrorDac::default())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn the_papers_info_makes_the_papers_mirror() {
        let (ramp, model) = check_info(&info(), 7, &MirrorDac::default()).unwrap();
        assert_eq!(ramp.step_codes, 164);
        // 164 codes × 40° / 16383 = 0.40042°; 0.25 ms; ±20°.
        assert!(
            (model.step_deg - 0.400_415).abs() < 1e-6,
            "{}",
            model.step_deg
        );
        assert_eq!(model.step_ms, 0.25);
        assert_eq!(model.limits.h, [-20.0, 20.0]);
    }

    #[test]
    fn impossible_info_replies_are_faults_in_words() {
        let Reply::Info {
            version,
            dac_bits,
            step_codes,
            step_us,
            settle_us,
            limits,
            session,
        } = info()
        else {
            unreachable!()
        };
        let with = |step_codes, step_us, limits, session, version| Reply::Info {
            version,
            dac_bits,
            step_codes,
            step_us,
            settle_us,
            limits,
            session,
        };
        // A step of 0 codes would have disabled scheduling silently.
        let e = refused(with(0, step_us, limits, session, version));
        assert!(e.contains("ramp of 0 codes"), "{e}");
        let e = refused(with(step_codes, 0, limits, session, version));
        assert!(e.contains("every 0 µs"), "{e}");
        let e = refused(with(
            step_codes,
            step_us,
            [0, 16384, 0, 16383],
            session,
            version,
        ));
        assert!(e.contains("within the 14-bit DAC"), "{e}");
        let e = refused(with(
            step_codes,
            step_us,
            [900, 100, 0, 16383],
            session,
            version,
        ));
        assert!(e.contains("min < max"), "{e}");
        let e = refused(with(step_codes, step_us, limits, 8, version));
        assert!(e.contains("another host"), "{e}");
        let e = refused(with(step_codes, step_us, limits, session, 1));
        assert!(e.contains("speaks protocol 1"), "{e}");
        let e = refused(Reply::Ok);
        assert!(e.contains("HELLO answered with Ok"), "{e}");
    }

    #[test]
    fn a_move_is_checked_against_the_ramp_and_the_codes_asked() {
        let (ramp, _) = check_info(&info(), 7, &MirrorDac::default()).unwrap();
        let (from, to) = ([8192, 8192], [12288, 8192]);
        // 4096 codes: ceil(4096 / 164) = 25 steps = 6250 µs; up to
        // 6250 + 1562 + 1000 µs is taken as measured.
        assert_eq!(ramp.move_us(from, to), 6250);
        assert!(ramp.check_moved(from, to, to, 6250).is_ok());
        assert!(ramp.check_moved(from, to, to, 8812).is_ok());
        let e = ramp
            .check_moved(from, to, to, 8813)
            .unwrap_err()
            .to_string();
        assert!(e.contains("allows 6250 µs (at most 8812 µs"), "{e}");
        // 0xFFFFFFFF µs: 85 899 s of rig time for one gaze.
        assert!(ramp.check_moved(from, to, to, u32::MAX).is_err());
        let e = ramp
            .check_moved(from, to, [12288, 9000], 6250)
            .unwrap_err()
            .to_string();
        assert!(e.contains("for a MOVE to [12288, 8192]"), "{e}");
        assert!(ramp.check_codes([16383, 0], "STATUS").is_ok());
        let e = ramp
            .check_codes([20000, 0], "STATUS")
            .unwrap_err()
            .to_string();
        assert!(e.contains("outside the limits"), "{e}");
    }
}
