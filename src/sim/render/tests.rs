//! The renderer against scenes whose answer is known.

use super::*;
use saccade_components::{
    CameraTiming, FieldOfRegard, Label, Motion, Rgb, SizeClass, Target, TargetClass,
};

fn lone_target_scene(with_target: bool, heading_deg: f64) -> Scene {
    Scene {
        name: "lone".into(),
        seed: 5,
        field: FieldOfRegard::default(),
        background: Label::Road,
        regions: vec![],
        targets: if with_target {
            vec![Target {
                id: 1,
                class: TargetClass::Car,
                size: SizeClass::Medium,
                scale: 1.0,
                colour: Rgb([176, 26, 28]),
                shade: 1.0,
                motion: Motion::Static {
                    position: [0.31, -0.12],
                    heading_deg,
                },
            }]
        } else {
            vec![]
        },
        occluders: vec![],
        distractors: vec![],
    }
}

fn renderer(scene: Scene) -> SceneRenderer {
    SceneRenderer::new(scene, WideCalibration::default(), SearchOptics::default())
}

/// Pixels whose bytes differ between two frames.
fn changed(a: &Frame, b: &Frame) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for y in 0..a.height {
        for x in 0..a.width {
            if a.pixel(x, y) != b.pixel(x, y) {
                out.push((x, y));
            }
        }
    }
    out
}

#[test]
fn a_lone_target_lands_inside_its_search_frame_box() {
    let with = renderer(lone_target_scene(true, 20.0));
    let without = renderer(lone_target_scene(false, 20.0));
    let theta = DVec2::new(0.2, 0.0);
    let still = MirrorMove::still(theta, RigTime(7_000));
    let e = CameraTiming::SEARCH.exposure();
    let a = with.render_search(&still, RigTime(7_000), e, 3);
    let b = without.render_search(&still, RigTime(7_000), e, 3);
    let gbox = with.scene.targets[0].gaze_box_at(0.007);
    let o = &with.optics;
    // Anti-aliasing (½ px) and one blur pass (1 px) may spill 2 px.
    let px = GazeBox::new(
        o.gaze_to_pixel(theta, gbox.min),
        o.gaze_to_pixel(theta, gbox.max),
    )
    .expanded(2.0);
    let diff = changed(&a, &b);
    let outside: Vec<_> = diff
        .iter()
        .filter(|&&(x, y)| !px.contains(DVec2::new(x as f64 + 0.5, y as f64 + 0.5)))
        .collect();
    assert!(
        outside.is_empty(),
        "{} changed pixels outside the box, e.g. {:?}",
        outside.len(),
        &outside[..outside.len().min(5)]
    );
    // And the target really is there: its outline area, 101 × 43 px.
    assert!(
        diff.len() as f64 > 0.9 * 101.0 * 43.0,
        "only {} pixels changed",
        diff.len()
    );
}

#[test]
fn a_lone_target_lands_inside_its_panorama_box() {
    let with = renderer(lone_target_scene(true, 0.0));
    let without = renderer(lone_target_scene(false, 0.0));
    let e = CameraTiming::WIDE.exposure();
    let a = with.render_wide(RigTime::ZERO, e, 0);
    let b = without.render_wide(RigTime::ZERO, e, 0);
    let gbox = with.scene.targets[0].gaze_box_at(0.0);
    let lo = with.wide.gaze_to_wide(gbox.min);
    let hi = with.wide.gaze_to_wide(gbox.max);
    let px = GazeBox::new(lo, hi).expanded(2.5);
    let diff = changed(&a, &b);
    assert!(
        diff.iter()
            .all(|&(x, y)| px.contains(DVec2::new(x as f64 + 0.5, y as f64 + 0.5)))
    );
    // Small in the panorama: 101 px × 0.008 °/px × 30 px/° ≈ 24 px long.
    let (w, h) = ((hi.x - lo.x), (hi.y - lo.y));
    assert!(
        (w - 24.24).abs() < 0.5 && (h - 10.32).abs() < 0.5,
        "{w} × {h}"
    );
    assert!(diff.len() as f64 > 0.8 * w * h);
}

#[test]
fn renders_are_pure_functions_of_pointing_and_time() {
    let r = renderer(lone_target_scene(true, 0.0));
    let still = MirrorMove::still(DVec2::new(0.3, 0.0), RigTime(1_000_000));
    let e = CameraTiming::SEARCH.exposure();
    let a = r.render_search(&still, RigTime(1_000_000), e, 1);
    let b = r.render_search(&still, RigTime(1_000_000), e, 1);
    let c = r.render_search(&still, RigTime(1_000_000), e, 2);
    assert_eq!(a, b);
    assert_ne!(a.rgb, c.rgb, "another frame gets other sensor noise");
}

/// Sum of absolute horizontal differences: falls when the image blurs.
fn sharpness(f: &Frame) -> f64 {
    let mut s = 0.0;
    for y in 0..f.height {
        for x in 1..f.width {
            s += (f.pixel(x, y)[0] as f64 - f.pixel(x - 1, y)[0] as f64).abs();
        }
    }
    s
}

#[test]
fn a_mirror_moving_during_the_exposure_blurs_the_frame() {
    let mut r = renderer(lone_target_scene(true, 0.0));
    r.search_sensor = SensorModel::IDEAL;
    let e = CameraTiming::SEARCH.exposure();
    let t = RigTime(2_000_000);
    let still = MirrorMove::still(DVec2::new(0.3, -0.1), t);
    // Sweeps 0.2° (25 px) during the exposure.
    let sweeping = MirrorMove {
        from: DVec2::new(0.2, -0.1),
        to: DVec2::new(0.4, -0.1),
        start: t,
        settled: t + e,
    };
    let sharp = sharpness(&r.render_search(&still, t, e, 0));
    let blurred = sharpness(&r.render_search(&sweeping, t, e, 0));
    assert!(blurred < 0.7 * sharp, "sharp {sharp}, blurred {blurred}");
}

#[test]
fn a_fast_target_smears_along_its_motion() {
    let mut scene = lone_target_scene(true, 0.0);
    scene.targets[0].motion = Motion::Path {
        points: vec![[-5.0, -0.12], [5.0, -0.12]],
        speed_dps: 40.0, // 0.032° = 4 px during 0.8 ms
        start_deg: 5.31,
        closed: false,
    };
    let mut r = renderer(scene);
    r.search_sensor = SensorModel::IDEAL;
    let e = CameraTiming::SEARCH.exposure();
    let still = MirrorMove::still(DVec2::new(0.3, -0.12), RigTime::ZERO);
    let f = r.render_search(&still, RigTime::ZERO, e, 0);
    // The front edge row through the centre: a ramp several pixels wide
    // instead of a one-pixel step.
    let y = 112;
    let ramp = (100..224)
        .filter(|&x| {
            let v = f.pixel(x, y)[0] as i32;
            v > 100 && v < 165
        })
        .count();
    assert!(ramp >= 3, "edge ramp of {ramp} px");
}
