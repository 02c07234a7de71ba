//! Refine (paper §II-C): each detection to gaze (`ĝ = θ + α·(t − W/2)`),
//! NMS over the stage, variance voting for probability searching (MPF
//! merges by distance); the refined looks then update the targets they
//! match, continue targets that moved, or start new ones. A target that a
//! frame should have seen and did not loses confidence; last, targets that
//! left their place join the later tracks that continue them.

use crate::refine::{
    GazeDetection, detection_to_gaze, merge_by_distance, nms_clusters, variance_vote,
};
use crate::track::{
    Look, PLACED_SIGMA_DEG, best_target, continue_moved_target, join_tracks, match_score,
    motion_match_score, update_target, was_missed,
};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemParam;
use glam::DVec2;
use saccade_components::detect::centre_sigma;
use saccade_components::search::*;

/// What Refine reads of the run.
#[derive(SystemParam)]
pub struct RefineRun<'w> {
    cfg: Res<'w, SearchConfig>,
    policy: Res<'w, RefinePolicy>,
    geom: Res<'w, RigGeometry>,
    vacated: Res<'w, Vacated>,
    learned_sigma: Res<'w, LearnedSigma>,
}

/// A particle of this stage with what it saw.
type Seen<'a> = (&'a Particle, &'a Observation, Option<&'a Detections>);

/// Search pixels → gaze, NMS (with variance voting for probability
/// searching, or MPF's merging), then targets created or updated; targets a
/// gaze should have seen but did not lose confidence. Last, targets that
/// left their place join the later tracks that continue them.
pub fn refine_stage(
    run: RefineRun,
    particles: Query<(&Particle, &Observation, Option<&Detections>)>,
    mut targets: Query<(Entity, &mut Target)>,
    mut log: ResMut<StageLog>,
    mut assoc: ResMut<Associations>,
    mut commands: Commands,
) {
    assoc.0.clear();
    let mut ps: Vec<Seen> = particles.iter().collect();
    ps.sort_by_key(|(p, _, _)| p.index);
    let dets = gaze_detections(&ps, &run);
    let looks = refined_looks(&dets, &run);
    let mut es: Vec<(Entity, Mut<Target>)> = targets.iter_mut().collect();
    es.sort_by_key(|(_, t)| t.id);
    let (entities, mut ts): (Vec<Entity>, Vec<Mut<Target>>) = es.into_iter().unzip();
    let mut touched = vec![false; ts.len()];
    let alpha = run.geom.optics.alpha_deg_per_px;
    let mut unmatched = Vec::new();
    for o in looks {
        match best_target(&ts, &touched, |_, t| match_score(t, &o)) {
            Some(k) => {
                touched[k] = true;
                update_target(&mut ts[k], &o, (o.bbox.centre() - o.theta) / alpha);
                assoc.0.extend(o.particles.iter().map(|&p| (p, ts[k].id)));
            }
            None => unmatched.push(o),
        }
    }
    let missed: Vec<bool> = ts
        .iter()
        .enumerate()
        .map(|(k, t)| !touched[k] && was_missed(t, &ps, &run.geom.optics))
        .collect();
    for o in unmatched {
        let id = continue_or_start(
            &run,
            &mut ts,
            &mut touched,
            &missed,
            &o,
            &mut log,
            &mut commands,
        );
        assoc.0.extend(o.particles.iter().map(|&p| (p, id)));
    }
    // Misses: a target whose predicted centre lay well inside a frame that
    // found nothing there loses confidence.
    for (k, t) in ts.iter_mut().enumerate() {
        if missed[k] && !touched[k] {
            t.confidence *= 0.5;
        }
    }
    let mut es: Vec<(Entity, Mut<Target>)> = entities.into_iter().zip(ts).collect();
    join_tracks(&mut es, &run.vacated, run.learned_sigma.0, &mut commands);
    if let Some(row) = log.current_mut() {
        row.detections = dets.len() as u32;
    }
}

/// Every detection of the stage at or above the score floor, in gaze
/// (`ĝ`), in particle order.
fn gaze_detections(ps: &[Seen], run: &RefineRun) -> Vec<GazeDetection> {
    let mut dets = Vec::new();
    for (p, obs, d) in ps {
        let Some(d) = d else { continue };
        let theta = obs.frame.as_ref().map_or(p.gaze, |f| f.gaze);
        for det in &d.0 {
            if det.score >= run.cfg.min_score {
                dets.push(detection_to_gaze(
                    det,
                    theta,
                    &run.geom.optics,
                    obs.trigger,
                    p.index,
                ));
            }
        }
    }
    dets
}

/// The stage's looks: clusters of detections by the method's policy, each
/// refined by variance voting where the method votes, best score first.
fn refined_looks(dets: &[GazeDetection], run: &RefineRun) -> Vec<Look> {
    let policy = *run.policy;
    let clusters = match policy {
        RefinePolicy::MergeByDistance => merge_by_distance(dets, 0.5),
        _ => nms_clusters(dets),
    };
    let mut looks: Vec<Look> = clusters
        .iter()
        .map(|(m, members)| {
            let d = &dets[*m];
            let (bbox, sigma4) = if policy == RefinePolicy::VarianceVoting {
                variance_vote(dets, *m, members, run.cfg.sigma_t)
            } else {
                (d.bbox, d.sigma)
            };
            Look {
                bbox,
                sigma: centre_sigma(sigma4),
                raw_sigma: centre_sigma(d.sigma),
                score: d.score,
                time: d.time,
                theta: d.theta,
                particles: members.iter().map(|&i| dets[i].particle).collect(),
            }
        })
        .collect();
    looks.sort_by(|a, b| b.score.total_cmp(&a.score));
    looks
}

/// A look no target matched: it continues a target missed where it was
/// expected when the two are one target that moved (the detector's σ is
/// learned and says the look is well placed, and it lies within reach of
/// the target's speed), or starts a new target. The target's id.
fn continue_or_start(
    run: &RefineRun,
    ts: &mut [Mut<Target>],
    touched: &mut [bool],
    missed: &[bool],
    o: &Look,
    log: &mut StageLog,
    commands: &mut Commands,
) -> u32 {
    let placed = run.learned_sigma.0 && o.sigma.max_element() <= PLACED_SIGMA_DEG;
    let moved = |k: usize, t: &Target| {
        if placed && missed[k] {
            motion_match_score(t, &o.bbox, o.time)
        } else {
            0.0
        }
    };
    let offset = (o.bbox.centre() - o.theta) / run.geom.optics.alpha_deg_per_px;
    if let Some(k) = best_target(ts, touched, moved) {
        touched[k] = true;
        continue_moved_target(&mut ts[k], o, offset);
        return ts[k].id;
    }
    log.next_target_id += 1;
    let id = log.next_target_id;
    commands.spawn(Target {
        id,
        bbox: o.bbox,
        confidence: o.score,
        sigma: o.sigma,
        first_sigma: o.raw_sigma,
        first_seen: o.time,
        last_seen: o.time,
        observations: 1,
        velocity: DVec2::ZERO,
        from_panorama: false,
        last_offset_px: Some(offset),
    });
    id
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::detect::Detection;
    use saccade_components::{Gaze, RigTime};

    /// A particle of stage 0 at `gaze` whose frame held `dets`.
    fn seen(world: &mut World, index: u32, gaze: Gaze, dets: Vec<Detection>) {
        world.spawn((
            Particle {
                gaze,
                weight: 1.0,
                stage: 0,
                sigma: DVec2::splat(0.1),
                origin: Origin::Explore,
                index,
            },
            Observation {
                trigger: RigTime::from_secs_f64(0.01 * index as f64),
                frame: Some(crate::testing::frame(224, 224, gaze)),
                pointing: None,
                down: None,
            },
            Detections(dets),
        ));
    }

    /// A 100×40-px car centred `dx` px right of a frame's centre.
    fn car(dx: f64, score: f64) -> Detection {
        Detection {
            min: DVec2::new(62.0 + dx, 92.0),
            max: DVec2::new(162.0 + dx, 132.0),
            score,
            sigma: [2.0; 4],
            class: 0,
        }
    }

    #[test]
    fn two_looks_at_one_car_make_one_target_and_a_new_car_another() {
        let mut world = crate::testing::world(SearchConfig::default());
        world
            .resource_mut::<StageLog>()
            .rows
            .push(StageRow::default());
        // Two frames on one car, 10 px apart (0.08°), and one far away;
        // a detection under the score floor (0.2) is ignored.
        seen(
            &mut world,
            0,
            DVec2::new(1.0, 1.0),
            vec![car(0.0, 0.9), car(-60.0, 0.1)],
        );
        seen(&mut world, 1, DVec2::new(1.08, 1.0), vec![car(-10.0, 0.7)]);
        seen(&mut world, 2, DVec2::new(-8.0, 5.0), vec![car(0.0, 0.6)]);
        world.run_system_once(refine_stage).unwrap();
        let mut ts: Vec<Target> = world.query::<&Target>().iter(&world).cloned().collect();
        ts.sort_by_key(|t| t.id);
        assert_eq!(ts.len(), 2, "{ts:?}");
        // The best look first: the pair voted into one box at (1°, 1°).
        assert_eq!(
            (ts[0].id, ts[0].confidence, ts[0].observations),
            (1, 0.9, 1)
        );
        assert!((ts[0].bbox.centre() - DVec2::new(1.0, 1.0)).length() < 1e-9);
        assert!((ts[1].bbox.centre() - DVec2::new(-8.0, 5.0)).length() < 1e-9);
        let assoc = &world.resource::<Associations>().0;
        assert_eq!(assoc, &[(0, 1), (1, 1), (2, 2)]);
        assert_eq!(world.resource::<StageLog>().rows[0].detections, 3);
    }

    #[test]
    fn a_target_a_frame_should_have_seen_loses_half_its_confidence() {
        let mut world = crate::testing::world(SearchConfig::default());
        let mut t = crate::testing::target(0.8, DVec2::ZERO, 0.0);
        t.bbox =
            saccade_components::GazeBox::from_centre_size(DVec2::new(3.0, 3.0), DVec2::splat(0.4));
        world.spawn(t);
        seen(&mut world, 0, DVec2::new(3.0, 3.0), vec![]);
        world.run_system_once(refine_stage).unwrap();
        let t = world.query::<&Target>().single(&world).unwrap();
        assert_eq!(t.confidence, 0.4);
    }
}
