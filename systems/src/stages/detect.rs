//! Detect: the active detector on the stage's frames, in visit order, as
//! one batch. A detector is a device like any other: detections it gives
//! that no search can use (not finite, a score outside [0, 1]) are dropped
//! and counted, and a detector that answers for another number of frames
//! stops the run with the reason.

use bevy_ecs::prelude::*;
use saccade_components::detect::Detection;
use saccade_components::search::*;

/// Runs the detector on the stage's frames as one batch.
pub fn detect_stage(
    mut detector: ResMut<ActiveDetector>,
    mut progress: ResMut<Progress>,
    particles: Query<(Entity, &Visit, &Observation)>,
    mut commands: Commands,
) {
    let mut seen: Vec<(Entity, &Visit, &Observation)> = particles
        .iter()
        .filter(|(_, _, o)| o.frame.is_some())
        .collect();
    if seen.is_empty() {
        return;
    }
    seen.sort_by_key(|(_, v, _)| v.order);
    let frames: Vec<&saccade_components::Frame> = seen
        .iter()
        .filter_map(|(_, _, o)| o.frame.as_ref())
        .collect();
    match detector.0.detect(&frames) {
        Ok(all) if all.len() == frames.len() => {
            for ((e, _, _), mut dets) in seen.iter().zip(all) {
                let before = dets.len();
                dets.retain(Detection::is_valid);
                progress.invalid_outputs += (before - dets.len()) as u64;
                commands.entity(*e).insert(Detections(dets));
            }
        }
        Ok(all) => {
            progress.error = Some(format!(
                "detector {}: {} lists of detections for {} frames",
                detector.0.name(),
                all.len(),
                frames.len()
            ));
            progress.done = true;
        }
        Err(e) => {
            progress.error = Some(e.to_string());
            progress.done = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;
    use saccade_components::{Gaze, RigTime};

    /// A detector that answers each frame with `dets`, or with `lists`
    /// lists whatever the frames.
    struct Scripted {
        dets: Vec<saccade_components::detect::Detection>,
        lists: Option<usize>,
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
            Ok(vec![self.dets.clone(); self.lists.unwrap_or(frames.len())])
        }
    }

    /// A world of two observed particles and `detector`; runs Detect.
    fn detect_with(detector: Scripted) -> World {
        let mut world = World::new();
        world.insert_resource(ActiveDetector(Box::new(detector)));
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
            lists: None,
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
        // One list for two frames: the run stops with the reason.
        let world = detect_with(Scripted {
            dets: vec![good],
            lists: Some(1),
        });
        let e = world.resource::<Progress>().error.clone().unwrap();
        assert!(e.contains("1 lists of detections for 2 frames"), "{e}");
    }
}
