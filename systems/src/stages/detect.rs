//! Detect: the answers of the active detector's worker thread for the
//! stage's frames, which Acquire handed it as it took them (so a real rig
//! detects while the mirror moves; [`saccade_components::worker`]). Each
//! frame comes back with its answer and goes back into its observation. A
//! frame still in an observation (a source that hands nothing over) is
//! handed over here, in visit order; either way the detector sees one
//! frame a call, in visit order, and nothing reads an answer before all
//! are in.
//!
//! A detector is a device like any other: detections it gives that no
//! search can use (not finite, a score outside [0, 1]) are dropped and
//! counted, and a detector that answers for another number of frames, fails
//! or panics stops the run with the reason.

use bevy_ecs::prelude::*;
use saccade_components::detect::Detection;
use saccade_components::search::*;

/// Collects the detector's answers for the stage's frames.
pub fn detect_stage(
    mut detector: ResMut<ActiveDetector>,
    mut progress: ResMut<Progress>,
    mut particles: Query<(Entity, &Visit, &mut Observation)>,
    mut commands: Commands,
) {
    let mut seen: Vec<_> = particles.iter_mut().collect();
    seen.sort_by_key(|(_, v, _)| v.order);
    let worker = &mut detector.0;
    for (_, v, o) in seen.iter_mut() {
        if let Some(frame) = o.frame.take() {
            worker.hand(v.order, frame);
        }
    }
    let answers = worker.collect();
    let name = worker.name().to_string();
    for (tag, frame, answer) in answers {
        let Some((e, _, o)) = seen.iter_mut().find(|(_, v, _)| v.order == tag) else {
            // A frame of a particle that is gone: nothing to give it to.
            continue;
        };
        o.frame = frame;
        match answer {
            Ok(mut lists) if lists.len() == 1 => {
                let mut dets = lists.remove(0);
                let before = dets.len();
                dets.retain(Detection::is_valid);
                progress.invalid_outputs += (before - dets.len()) as u64;
                commands.entity(*e).insert(Detections(dets));
            }
            Ok(lists) => {
                progress.error.get_or_insert_with(|| {
                    format!(
                        "detector {name}: {} lists of detections for 1 frame",
                        lists.len()
                    )
                });
                progress.done = true;
            }
            Err(err) => {
                progress.error.get_or_insert_with(|| err.to_string());
                progress.done = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;
    use saccade_components::{Gaze, RigTime};

    /// A detector that answers each frame with `dets` (their score set
    /// to the frame's sequence number over 10 when `by_sequence`), or
    /// with `lists` lists whatever the frames; counts the frames it sees.
    #[derive(Default)]
    struct Scripted {
        dets: Vec<saccade_components::detect::Detection>,
        lists: Option<usize>,
        by_sequence: bool,
        frames: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    }

    impl saccade_components::detect::Detector for Scripted {
        fn name(&self) -> &str {
            "scripted"
        }

        fn detect(
            &mut self,
            frames: &[&saccade_components::Frame],
        ) -> Result<
            Vec<Vec<saccade_components::detect::Detection>>,
            saccade_components::detect::DetectError,
        > {
            use std::sync::atomic::Ordering;
            self.frames.fetch_add(frames.len(), Ordering::Relaxed);
            let Some(lists) = self.lists else {
                let of = |f: &saccade_components::Frame| {
                    let mut dets = self.dets.clone();
                    for d in dets.iter_mut().filter(|_| self.by_sequence) {
                        d.score = f.sequence as f64 / 10.0;
                    }
                    dets
                };
                return Ok(frames.iter().map(|f| of(f)).collect());
            };
            Ok(vec![self.dets.clone(); lists])
        }
    }

    /// A world of two observed particles and `detector`; runs Detect.
    fn detect_with(detector: Scripted) -> World {
        let mut world = World::new();
        world.insert_resource(ActiveDetector::new(Box::new(detector)));
        world.insert_resource(Progress::default());
        let frame = crate::testing::frame(4, 4, Gaze::ZERO);
        for order in 0..2 {
            world.spawn((
                Visit {
                    order,
                    predicted: RigTime::ZERO,
                },
                Observation {
                    trigger: RigTime::ZERO,
                    frame: Some(frame.clone()),
                    pointing: None,
                    down: None,
                },
            ));
        }
        world.run_system_once(detect_stage).unwrap();
        world
    }

    #[test]
    fn detect_drops_and_counts_what_no_search_can_use() {
        use saccade_components::detect::Detection;
        let good = Detection {
            min: DVec2::new(1.0, 1.0),
            max: DVec2::new(3.0, 2.0),
            score: 0.8,
            sigma: [1.0; 4],
            class: 0,
        };
        let nan = Detection {
            score: f64::NAN,
            ..good.clone()
        };
        let inverted = Detection {
            min: good.max,
            max: good.min,
            ..good.clone()
        };
        let infinite = Detection {
            sigma: [f64::INFINITY; 4],
            ..good.clone()
        };
        let mut world = detect_with(Scripted {
            dets: vec![good.clone(), nan, inverted, infinite],
            ..Default::default()
        });
        let kept: Vec<usize> = world
            .query::<&Detections>()
            .iter(&world)
            .map(|d| d.0.len())
            .collect();
        assert_eq!(kept, [1, 1], "the good detection of each frame");
        let progress = world.resource::<Progress>();
        assert_eq!(progress.invalid_outputs, 6);
        assert!(progress.error.is_none());
        // Two lists for one frame: the run stops with the reason.
        let world = detect_with(Scripted {
            dets: vec![good],
            lists: Some(2),
            ..Default::default()
        });
        let e = world.resource::<Progress>().error.clone().unwrap();
        assert!(e.contains("2 lists of detections for 1 frame"), "{e}");
    }

    #[test]
    fn detect_hands_over_only_the_frames_acquire_did_not_and_keeps_visit_order() {
        use std::sync::atomic::Ordering;
        let good = Detection {
            min: DVec2::ZERO,
            max: DVec2::ONE,
            score: 0.5,
            sigma: [1.0; 4],
            class: 0,
        };
        let scripted = Scripted {
            dets: vec![good],
            by_sequence: true,
            ..Default::default()
        };
        let calls = scripted.frames.clone();
        let mut world = World::new();
        let mut detector = ActiveDetector::new(Box::new(scripted));
        let mut particles = Vec::new();
        for order in [2, 0, 1] {
            let mut frame = crate::testing::frame(4, 4, Gaze::ZERO);
            frame.sequence = order as u64;
            let frame = if order == 1 {
                // As Acquire does: the frame goes to the detector's thread.
                detector.0.hand(order, frame);
                None
            } else {
                Some(frame)
            };
            let visit = Visit {
                order,
                predicted: RigTime::ZERO,
            };
            let seen = Observation {
                trigger: RigTime::ZERO,
                frame,
                pointing: None,
                down: None,
            };
            particles.push(world.spawn((visit, seen)).id());
        }
        world.insert_resource(detector);
        world.insert_resource(Progress::default());
        world.run_system_once(detect_stage).unwrap();
        assert_eq!(calls.load(Ordering::Relaxed), 3, "each frame once");
        for (e, order) in particles.iter().zip([2, 0, 1]) {
            let d = world.get::<Detections>(*e).expect("detected");
            assert_eq!(d.0[0].score, order as f64 / 10.0);
            // Every frame is back in its observation.
            let o = world.get::<Observation>(*e).unwrap();
            assert_eq!(o.frame.as_ref().map(|f| f.sequence), Some(order as u64));
        }
    }
}
