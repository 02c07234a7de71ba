//! Reweight (paper §II-B): each particle's weight `w_k = w_{k−1}·p(z|x)`,
//! the posterior lowered where frames looked, one retained particle per
//! target (duplicates removed), normalised, and the next stage's proposal:
//! the retained particles moved to their targets' refined (predicted)
//! centres with the next σ. A continuous run then forgets targets that are
//! gone.

use crate::posterior::{lower_posterior, relax_posterior};
use crate::reweight::{likelihood, next_sigma, normalise, update_weight};
use crate::track::{DROP_CONFIDENCE, is_gone, is_settled};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemParam;
use saccade_components::search::*;
use saccade_components::{RigClock, RigTime};
use std::collections::BTreeMap;

/// What Reweight reads of the run.
#[derive(SystemParam)]
pub struct ReweightRun<'w> {
    cfg: Res<'w, SearchConfig>,
    policy: Res<'w, SamplerPolicy>,
    geom: Res<'w, RigGeometry>,
    clock: Res<'w, RigClock>,
    assoc: Res<'w, Associations>,
}

/// What Reweight changes.
#[derive(SystemParam)]
pub struct ReweightState<'w> {
    proposal: ResMut<'w, Proposal>,
    grid: ResMut<'w, PpmGrid>,
    progress: ResMut<'w, Progress>,
    log: ResMut<'w, StageLog>,
}

/// A particle of this stage with what it saw.
type Weighed<'a> = (Mut<'a, Particle>, &'a Observation, Option<&'a Detections>);

/// `w_k = w_{k−1}·p(z|x)`, duplicate removal (one retained particle per
/// target), normalisation, and the next stage's proposal: the retained
/// particles moved to their targets' refined (predicted) centres with
/// their σ. Lowers the posterior where gazes found nothing.
pub fn reweight_stage(
    run: ReweightRun,
    mut state: ReweightState,
    mut particles: Query<(&mut Particle, &Observation, Option<&Detections>)>,
    targets: Query<&Target>,
) {
    let mut ps: Vec<Weighed> = particles.iter_mut().collect();
    ps.sort_by_key(|(p, _, _)| p.index);
    for (p, _, d) in ps.iter_mut() {
        let scores = d.iter().flat_map(|d| d.0.iter().map(|x| x.score));
        p.weight = update_weight(p.weight, likelihood(scores, run.cfg.min_score));
    }
    let posterior = &mut state.grid.posterior;
    if run.policy.explore == ParticleSource::Posterior && !posterior.is_empty() {
        relax_posterior(posterior, run.clock.now());
        // Every frame lowers what it saw: what it found is tracked as targets.
        for (p, obs, _) in &ps {
            if obs.frame.is_some() {
                lower_posterior(posterior, run.geom.optics.footprint(p.gaze));
            }
        }
    }
    let mut ts: Vec<&Target> = targets.iter().collect();
    ts.sort_by_key(|t| t.id);
    state.proposal.components = retained(&run, &ps, &ts);
    if let Some(row) = state.log.current_mut() {
        row.targets = ts.len() as u32;
        row.rig_time_s = run.clock.now().as_secs_f64();
    }
    state.progress.stage += 1;
    if state.progress.gazes_used >= run.cfg.budget {
        state.progress.done = true;
    }
}

/// The next stage's proposal, normalised: per target, the heaviest
/// particle that fed it (a panorama target not yet looked at, or one that
/// moves, needs none), moved to the target's centre predicted 60 ms ahead;
/// settled and distrusted targets get none.
fn retained(run: &ReweightRun, ps: &[Weighed], ts: &[&Target]) -> Vec<ProposalComponent> {
    let lookahead = RigTime(run.clock.now().0 + 60_000_000);
    // The heaviest particle weight that fed each target (ps is sorted by
    // index, so each association is found by bisection: O(n log n)).
    let mut fed: BTreeMap<u32, f64> = BTreeMap::new();
    for (pi, id) in &run.assoc.0 {
        if let Ok(k) = ps.binary_search_by_key(pi, |(p, _, _)| p.index) {
            let w = fed.entry(*id).or_insert(0.0);
            *w = w.max(ps[k].0.weight);
        }
    }
    let mut comps: Vec<ProposalComponent> = Vec::new();
    for t in ts {
        let fed = fed.get(&t.id).copied();
        let fresh_panorama = t.last_offset_px.is_none();
        if fed.is_none() && !fresh_panorama && t.velocity.length() < 0.5 {
            continue;
        }
        if (run.policy.settle && is_settled(t)) || t.confidence < DROP_CONFIDENCE {
            continue;
        }
        comps.push(ProposalComponent {
            gaze: run.geom.field.clamp(t.predicted_box(lookahead).centre()),
            weight: fed.unwrap_or(0.0).max(t.confidence * 0.5),
            sigma: next_sigma(t.sigma, t.velocity.length(), run.policy.fixed_sigma),
            target: t.id,
        });
    }
    let ws = normalise(&comps.iter().map(|c| c.weight).collect::<Vec<_>>());
    for (c, w) in comps.iter_mut().zip(ws) {
        c.weight = w;
    }
    comps
}

/// Continuous runs (no gaze budget) forget the targets that are gone, so
/// that hours of traffic do not pile up in the world; a bounded run keeps
/// every target, each being one of its outputs.
pub fn forget_targets(
    cfg: Res<SearchConfig>,
    geom: Res<RigGeometry>,
    clock: Res<RigClock>,
    targets: Query<(Entity, &Target)>,
    mut commands: Commands,
) {
    if !cfg.is_continuous() {
        return;
    }
    for (e, t) in &targets {
        if is_gone(t, clock.now(), &geom.field) {
            commands.entity(e).despawn();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;
    use saccade_components::detect::Detection;

    fn particle(world: &mut World, index: u32, score: Option<f64>) {
        let dets = score.map(|score| {
            Detections(vec![Detection {
                min: DVec2::ZERO,
                max: DVec2::ONE,
                score,
                sigma: [1.0; 4],
                class: 0,
            }])
        });
        let mut e = world.spawn((
            Particle {
                gaze: DVec2::new(index as f64, 0.0),
                weight: 0.5,
                stage: 0,
                sigma: DVec2::splat(0.1),
                origin: Origin::Explore,
                index,
            },
            Observation {
                trigger: RigTime::ZERO,
                frame: None,
                pointing: None,
                down: None,
            },
        ));
        if let Some(d) = dets {
            e.insert(d);
        }
    }

    #[test]
    fn weights_follow_p_z_x_and_each_target_keeps_its_heaviest_particle() {
        let mut world = crate::testing::world(SearchConfig {
            budget: 3,
            ..Default::default()
        });
        particle(&mut world, 0, Some(0.8));
        particle(&mut world, 1, Some(0.4));
        particle(&mut world, 2, None);
        let mut t = crate::testing::target(0.8, DVec2::ZERO, 0.0);
        t.last_offset_px = Some(DVec2::splat(50.0));
        t.observations = 1;
        world.spawn(t);
        world.resource_mut::<Associations>().0 = vec![(0, 1), (1, 1)];
        world.run_system_once(reweight_stage).unwrap();
        let mut w: Vec<(u32, f64)> = world
            .query::<&Particle>()
            .iter(&world)
            .map(|p| (p.index, p.weight))
            .collect();
        w.sort_by_key(|x| x.0);
        // 0.5 · 0.8, 0.5 · 0.4, 0.5 · 0.02 (a miss).
        assert_eq!(w, [(0, 0.4), (1, 0.2), (2, 0.01)]);
        // One component for target 1, at its centre, the whole weight.
        let comps = &world.resource::<Proposal>().components;
        assert_eq!(comps.len(), 1);
        assert_eq!((comps[0].target, comps[0].weight), (1, 1.0));
        assert_eq!(comps[0].gaze, DVec2::new(19.0, 0.0));
        assert_eq!(comps[0].sigma, DVec2::splat(0.01));
        let progress = world.resource::<Progress>();
        assert_eq!(progress.stage, 1);
        assert!(!progress.done, "no gaze of the budget spent");
    }

    #[test]
    fn a_continuous_run_forgets_what_is_gone_and_a_bounded_one_keeps_it() {
        for (budget, left) in [(SearchConfig::CONTINUOUS, 1), (400, 2)] {
            let mut world = crate::testing::world(SearchConfig {
                budget,
                ..Default::default()
            });
            world.insert_resource(RigClock::default());
            let mut gone = crate::testing::target(0.01, DVec2::ZERO, 0.0);
            gone.id = 2;
            world.spawn(crate::testing::target(0.9, DVec2::ZERO, 0.0));
            world.spawn(gone);
            world
                .resource_mut::<RigClock>()
                .advance_to(RigTime::from_secs_f64(20.0));
            world.run_system_once(forget_targets).unwrap();
            assert_eq!(world.query::<&Target>().iter(&world).count(), left);
        }
    }
}
