//! Small worlds and hand-made entities for the systems' tests.

use bevy_ecs::prelude::*;
use glam::DVec2;
use saccade_components::search::*;
use saccade_components::{
    FieldOfRegard, Frame, Gaze, GazeBox, RigDuration, RigTime, SearchOptics, WideCalibration,
};

/// A `w`×`h` black frame taken at `gaze`.
pub fn frame(w: u32, h: u32, gaze: Gaze) -> Frame {
    Frame {
        width: w,
        height: h,
        rgb: vec![0; (3 * w * h) as usize],
        exposure_start: RigTime::ZERO,
        exposure: RigDuration(0),
        gaze,
        sequence: 0,
        device_time_ns: None,
    }
}

/// The paper's rig geometry.
pub fn geometry() -> RigGeometry {
    RigGeometry {
        optics: SearchOptics::default(),
        wide: WideCalibration::default(),
        field: FieldOfRegard::default(),
    }
}

/// A target of id 1: a 0.4° square at (19°, 0°), σ 0.01°, seen three
/// times, last at `last_seen_s`.
pub fn target(confidence: f64, velocity: DVec2, last_seen_s: f64) -> Target {
    Target {
        id: 1,
        bbox: GazeBox::from_centre_size(DVec2::new(19.0, 0.0), DVec2::splat(0.4)),
        confidence,
        sigma: DVec2::splat(0.01),
        first_sigma: DVec2::splat(0.01),
        first_seen: RigTime::ZERO,
        last_seen: RigTime::from_secs_f64(last_seen_s),
        observations: 3,
        velocity,
        from_panorama: false,
        last_offset_px: None,
    }
}

/// A world with the resources every stage reads.
pub fn world(config: SearchConfig) -> World {
    let mut world = World::new();
    let (sampler, refine) = config.method.policies(config.exploration);
    world.insert_resource(config);
    world.insert_resource(sampler);
    world.insert_resource(refine);
    world.insert_resource(geometry());
    world.insert_resource(saccade_components::RigClock::default());
    world.init_resource::<Progress>();
    world.init_resource::<StageLog>();
    world.init_resource::<PpmGrid>();
    world.init_resource::<Proposal>();
    world.init_resource::<ScanCursor>();
    world.init_resource::<Associations>();
    world.init_resource::<Vacated>();
    world.init_resource::<LearnedSigma>();
    world.init_resource::<saccade_components::HostCost>();
    world.init_resource::<saccade_components::HostCharge>();
    world
}

/// The car of [`target`] seen once at 1 s.
pub fn seen_once() -> Target {
    Target {
        observations: 1,
        ..target(0.6, DVec2::ZERO, 1.0)
    }
}

/// A 0.4° square centred at (`x`, 0°).
pub fn square_at(x: f64) -> GazeBox {
    GazeBox::from_centre_size(DVec2::new(x, 0.0), DVec2::splat(0.4))
}
