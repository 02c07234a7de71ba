//! The stage systems: Map, Sample, Steer, Detect, Refine and Reweight
//! (DESIGN §5). Capture, Acquire and Record belong to the source and
//! recording plugins, which do I/O.
//!
//! Every random draw comes from a generator seeded by the run seed, the
//! stage and the purpose; entities are always visited in a stable order
//! (particle index, visit order, target id), never in query order.

use crate::coverage::{CoverageMap, plan_coverage};
use crate::labelling::{UNREACHABLE, connected_regions};
use crate::ppm::{
    object_allocations, object_sigma, region_allocation, round_allocations, sampling_probabilities,
    sub_region_area,
};
use crate::refine::{
    GazeDetection, detection_to_gaze, merge_by_distance, nms_clusters, variance_vote,
};
use crate::reweight::{MISS_LIKELIHOOD, normalise, update_weight};
use crate::sampling::{CdfTable, Component, best_candidate, draw_from_proposal};
use crate::steer::{predicted_triggers, schedule, tour_cost};
use bevy_ecs::prelude::*;
use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use saccade_components::search::*;
use saccade_components::segment::LabelMap;
use saccade_components::{
    CameraTiming, FieldOfRegard, Gaze, GazeBox, RigClock, RigTime, SearchOptics,
};
use std::collections::BTreeMap;

/// The named, chained system sets of one stage.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StageSet {
    Capture,
    Map,
    Sample,
    Steer,
    Acquire,
    Detect,
    Refine,
    Reweight,
    Record,
}

impl StageSet {
    pub const ORDER: [StageSet; 9] = [
        StageSet::Capture,
        StageSet::Map,
        StageSet::Sample,
        StageSet::Steer,
        StageSet::Acquire,
        StageSet::Detect,
        StageSet::Refine,
        StageSet::Reweight,
        StageSet::Record,
    ];
}

/// A generator for one purpose of one stage.
pub fn stage_rng(seed: u64, stage: u32, purpose: u64) -> ChaCha8Rng {
    let mix = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((stage as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(purpose.wrapping_mul(0x1656_67B1_9E37_79F9));
    ChaCha8Rng::seed_from_u64(mix)
}

/// What a label map's geometry fixes for the whole run (the calibration
/// and the field do not change): which cells the mirror reaches, their
/// gazes and their squares on the coverage grid.
pub struct MapCells {
    /// `(cols, rows, cell)` of the label map this was worked out for.
    key: (usize, usize, usize),
    /// Per map cell, its number among the reachable cells, or `UNREACHABLE`.
    cell_of: Vec<u32>,
    /// Gaze of each reachable cell's centre.
    gaze: std::sync::Arc<[Gaze]>,
    /// Coverage square of each reachable cell, or `UNREACHABLE`.
    square: Vec<u32>,
    coverage: CoverageMap,
}

impl MapCells {
    fn new(map: &LabelMap, geom: &RigGeometry) -> MapCells {
        let coverage = CoverageMap::from_points(&geom.field, COVERAGE_CELL_DEG, []);
        let mut cell_of = vec![UNREACHABLE; map.cols * map.rows];
        let mut gaze = Vec::new();
        geom.wide
            .visit_cell_centre_gazes(map.cols, map.rows, map.cell, |i, g| {
                if geom.field.contains(g) {
                    cell_of[i] = gaze.len() as u32;
                    gaze.push(g);
                }
            });
        let square = gaze
            .iter()
            .map(|&g| coverage.index(g).map_or(UNREACHABLE, |i| i as u32))
            .collect();
        MapCells {
            key: (map.cols, map.rows, map.cell),
            cell_of,
            gaze: gaze.into(),
            square,
            coverage,
        }
    }
}

/// Regions and object sub-regions: what a new map replaces.
type MapEntities = Or<(With<Region>, With<ObjectRegion>)>;

/// Which particle fed which target this stage (particle index, target id).
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Associations(pub Vec<(u32, u32)>);

/// Targets the latest panorama showed had left their place (no panorama
/// box held them), by id, with that panorama's time.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Vacated(pub BTreeMap<u32, RigTime>);

// ----- Map ---------------------------------------------------------------

/// Segments a fresh panorama into regions, computes `F(S_r, T)`, the
/// object sub-regions `S_ro` and the stage-0 allocation, and fills the
/// sampling grid. Panorama objects become targets (found before any gaze);
/// targets none of them holds are noted as having left their place
/// (`Vacated`), so that a later track of the same car can absorb them.
#[allow(clippy::too_many_arguments)]
pub fn map_panorama(
    cfg: Res<SearchConfig>,
    geom: Res<RigGeometry>,
    mut pano: ResMut<Panorama>,
    mut segmenter: ResMut<ActiveSegmenter>,
    mut grid: ResMut<PpmGrid>,
    mut log: ResMut<StageLog>,
    mut progress: ResMut<Progress>,
    old: Query<Entity, MapEntities>,
    mut targets: Query<(Entity, &mut Target)>,
    mut vacated: ResMut<Vacated>,
    learned_sigma: Res<LearnedSigma>,
    clock: Res<RigClock>,
    mut cache: Local<Option<MapCells>>,
    mut commands: Commands,
) {
    if !pano.fresh || progress.done {
        return;
    }
    pano.fresh = false;
    let Some(frame) = pano.frame.as_ref() else {
        return;
    };
    let checked = segmenter
        .0
        .segment(frame)
        .map_err(|e| e.to_string())
        .and_then(|mut s| {
            let dropped = s
                .check(frame.width, frame.height)
                .map_err(|e| format!("segmenter {}: {e}", segmenter.0.name()))?;
            Ok((s, dropped))
        });
    let seg = match checked {
        Ok((s, dropped)) => {
            progress.invalid_outputs += dropped as u64;
            s
        }
        Err(e) => {
            progress.error = Some(e);
            progress.done = true;
            return;
        }
    };
    for e in &old {
        commands.entity(e).despawn();
    }
    let map = &seg.map;
    if cache
        .as_ref()
        .is_none_or(|c| c.key != (map.cols, map.rows, map.cell))
    {
        *cache = Some(MapCells::new(map, &geom));
    }
    let fixed = cache.as_ref().expect("just filled");
    let (cell_of, cell_gaze) = (&fixed.cell_of, &fixed.gaze);
    let regions = connected_regions(&map.labels, map.cols, map.rows, cell_of);
    let n_cells = cell_gaze.len().max(1) as f64;
    let p_area: Vec<f64> = regions
        .iter()
        .map(|(_, cells)| cells.len() as f64 / n_cells)
        .collect();
    let prior: Vec<f64> = regions.iter().map(|(l, _)| cfg.priors.get(*l)).collect();
    let f = sampling_probabilities(&p_area, &prior);
    let mut region_of_cell = vec![u32::MAX; cell_gaze.len()];
    for (r, (_, cells)) in regions.iter().enumerate() {
        for &c in cells {
            region_of_cell[c as usize] = r as u32;
        }
    }
    // Panorama objects inside the field, each in the region under its centre.
    let cell_px = (map.cell * map.cell) as f64;
    let deg_per_px = 1.0 / geom.wide.px_per_deg;
    let mut objects: Vec<(usize, Gaze, f64, f64)> = Vec::new(); // region, centre, confidence, σ_o
    if cfg.method.uses_objects() {
        for o in &seg.objects {
            let c_px = (o.min + o.max) * 0.5;
            let (col, row) = (
                (c_px.x / map.cell as f64) as usize,
                (c_px.y / map.cell as f64) as usize,
            );
            if col >= map.cols || row >= map.rows {
                continue;
            }
            let cell = cell_of[row * map.cols + col];
            if cell == UNREACHABLE {
                continue;
            }
            let region = region_of_cell[cell as usize] as usize;
            objects.push((
                region,
                geom.wide.wide_to_gaze(c_px),
                o.confidence,
                object_sigma(o.confidence),
            ));
        }
    }
    // Stage-0 allocation: x_r, then x_ro and x_rm within each region.
    let n0 = cfg.first_stage.min(cfg.budget) as f64;
    let mut prior_mass = vec![0.0; cell_gaze.len()];
    let mut region_entities = Vec::with_capacity(regions.len());
    let mut object_rows = Vec::new();
    for (r, (label, cells)) in regions.iter().enumerate() {
        let x_r = region_allocation(f[r], n0);
        let mine: Vec<usize> = (0..objects.len()).filter(|&i| objects[i].0 == r).collect();
        let s_ro: Vec<f64> = mine
            .iter()
            .map(|&i| sub_region_area(cfg.r, objects[i].3))
            .collect();
        let s_r = cells.len() as f64 * cell_px;
        let (x_ro, x_rm) = object_allocations(x_r, f[r], s_r, 1.0, &s_ro);
        for &c in cells {
            prior_mass[c as usize] += x_rm / cells.len() as f64;
        }
        let entity = commands
            .spawn(Region {
                index: r as u32,
                label: *label,
                cells: cells.clone(),
                p_area: p_area[r],
                prior: prior[r],
                f: f[r],
                x_r,
                x_rm,
            })
            .id();
        region_entities.push(entity);
        for (k, &i) in mine.iter().enumerate() {
            object_rows.push((i, entity, x_ro[k]));
        }
    }
    for (i, parent, x_ro) in object_rows {
        let (_, centre, confidence, sigma_o) = objects[i];
        let radius_px = cfg.r * sigma_o;
        let radius_deg = radius_px * deg_per_px;
        // Spread x_ro over the cells of the disc.
        let reach = radius_deg.max(0.07);
        let c_px = geom.wide.gaze_to_wide(centre) / map.cell as f64;
        let span = (reach * geom.wide.px_per_deg * 1.3 / map.cell as f64).ceil() as i64 + 1;
        let mut inside: Vec<usize> = Vec::new();
        for row in (c_px.y as i64 - span).max(0)..(c_px.y as i64 + span + 1).min(map.rows as i64) {
            for col in
                (c_px.x as i64 - span).max(0)..(c_px.x as i64 + span + 1).min(map.cols as i64)
            {
                let c = cell_of[row as usize * map.cols + col as usize];
                if c != UNREACHABLE && (cell_gaze[c as usize] - centre).length() <= reach {
                    inside.push(c as usize);
                }
            }
        }
        for &c in &inside {
            prior_mass[c] += x_ro / inside.len() as f64;
        }
        commands.spawn(ObjectRegion {
            index: i as u32,
            parent,
            centre,
            radius_px,
            radius_deg,
            sigma_o,
            confidence,
            x_ro,
        });
    }
    // Exploration follows the regions' density F(S_r, T) / |S_r|: the
    // stage-0 allocation hands most of a small region's particles to its
    // panorama objects, which are already targets.
    let mut density = vec![0.0; cell_gaze.len()];
    for (r, (_, cells)) in regions.iter().enumerate() {
        for &c in cells {
            density[c as usize] = f[r] / cells.len() as f64;
        }
    }
    let mut cov = fixed.coverage.clone();
    for (&sq, d) in fixed.square.iter().zip(density) {
        if sq != UNREACHABLE {
            cov.mass[sq as usize] += d;
        }
    }
    if grid.seen.len() != cov.mass.len() {
        grid.seen = vec![1.0; cov.mass.len()];
    }
    grid.cov_origin = cov.origin;
    grid.cov_cell = cov.cell;
    grid.cov_cols = cov.cols;
    grid.cov_rows = cov.rows;
    grid.cov_prior = cov.mass;
    grid.gaze = cell_gaze.clone();
    grid.region = region_of_cell;
    grid.prior = prior_mass;
    grid.half_cell_deg = 0.5 * map.cell as f64 * deg_per_px;
    // Panorama objects as targets, unless one is already known there.
    // Targets no panorama box holds have left their place: one tracked
    // again elsewhere since is joined to its later track, and (with a
    // learned σ) one that could have moved to an unheld box follows it.
    if cfg.method.uses_objects() {
        let now = frame.exposure_start;
        let boxes: Vec<GazeBox> = seg
            .objects
            .iter()
            .map(|o| GazeBox::new(geom.wide.wide_to_gaze(o.min), geom.wide.wide_to_gaze(o.max)))
            .collect();
        let mut es: Vec<(Entity, Mut<Target>)> = targets.iter_mut().collect();
        es.sort_by_key(|(_, t)| t.id);
        vacated.0 = es
            .iter()
            .filter(|(_, t)| has_left(t, &boxes, now))
            .map(|(_, t)| (t.id, now))
            .collect();
        join_tracks(&mut es, &vacated, learned_sigma.0, &mut commands);
        let in_field: Vec<usize> = (0..boxes.len())
            .filter(|&i| geom.field.contains(boxes[i].centre()))
            .collect();
        let moves = if learned_sigma.0 {
            let ts: Vec<&Target> = es.iter().map(|(_, t)| &**t).collect();
            let field_boxes: Vec<GazeBox> = in_field.iter().map(|&i| boxes[i]).collect();
            panorama_moves(&ts, &field_boxes, now)
        } else {
            vec![None; in_field.len()]
        };
        for (&i, moved) in in_field.iter().zip(moves) {
            let (o, b) = (&seg.objects[i], boxes[i]);
            let sigma = DVec2::splat(deg_per_px * (1.0 + 3.0 * object_sigma(o.confidence)));
            if let Some(k) = moved {
                follow_to_panorama(&mut es[k].1, b, sigma, now);
                continue;
            }
            if es.iter().any(|(_, t)| holds(&b, t, now)) {
                continue;
            }
            log.next_target_id += 1;
            let id = log.next_target_id;
            if progress.stage == 0 {
                log.panorama_targets.push((id, b, o.confidence));
            }
            commands.spawn(Target {
                id,
                bbox: b,
                confidence: o.confidence,
                sigma,
                first_sigma: sigma,
                first_seen: now,
                last_seen: now,
                observations: 0,
                velocity: DVec2::ZERO,
                from_panorama: true,
                last_offset_px: None,
            });
        }
    }
    grid.updated = grid.updated.max(clock.now().min(frame.exposure_start));
}

/// Whether a panorama box taken at `now` holds target `t`: it overlaps the
/// target's predicted box (IoU ≥ 0.3).
fn holds(b: &GazeBox, t: &Target, now: RigTime) -> bool {
    t.predicted_box(now).iou(b) >= 0.3
}

/// A target seen before the panorama of `now` that none of its boxes
/// holds has left its place (or is hidden from the wide camera).
fn has_left(t: &Target, boxes: &[GazeBox], now: RigTime) -> bool {
    t.last_seen < now && !boxes.iter().any(|b| holds(b, t, now))
}

/// Folds each target that has left its place into the later track that
/// continues it: one car, one output (`track_joins`, `absorb`).
fn join_tracks(
    es: &mut Vec<(Entity, Mut<Target>)>,
    vacated: &Vacated,
    learned_sigma: bool,
    commands: &mut Commands,
) {
    if vacated.0.is_empty() {
        return;
    }
    let ts: Vec<&Target> = es.iter().map(|(_, t)| &**t).collect();
    let joins = track_joins(&ts, vacated, learned_sigma);
    let mut gone = Vec::with_capacity(joins.len());
    for (old, young) in joins {
        let old_target = es[old].1.clone();
        absorb(&mut es[young].1, &old_target);
        commands.entity(es[old].0).despawn();
        gone.push(old);
    }
    gone.sort_unstable();
    for k in gone.into_iter().rev() {
        es.remove(k);
    }
}

/// The later track of a car takes the earlier target's looks and the better
/// confidence and keeps its own box (the car's latest). One not yet seen
/// moving takes the motion from the earlier box to its own.
fn absorb(young: &mut Target, old: &Target) {
    if young.velocity.length() < 0.5 {
        let dt = (young.last_seen.0 as f64 - old.last_seen.0 as f64) * 1e-9;
        let moved = young.bbox.centre() - old.bbox.centre();
        young.velocity = (moved / dt.max(1e-3)).clamp_length_max(MAX_TARGET_DPS);
    }
    young.confidence = young.confidence.max(old.confidence);
    young.observations += old.observations;
}

/// Pairs (old, young) of one car tracked twice. The old target has left its
/// place and not been seen since; the young one was first seen after it and
/// either has been seen twice and moves, with its motion traced back
/// landing on the old target's box, or (with a learned σ) has not been seen
/// moving and lies within a slow car's reach of the old one
/// (`SLOW_DPS`). Best pairs first; each target in one pair at most.
fn track_joins(ts: &[&Target], vacated: &Vacated, learned_sigma: bool) -> Vec<(usize, usize)> {
    let left = |t: &Target| vacated.0.get(&t.id).is_some_and(|&at| t.last_seen < at);
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, old) in ts.iter().enumerate().filter(|(_, t)| left(t)) {
        for (k, young) in ts.iter().enumerate() {
            if young.first_seen <= old.last_seen || young.observations == 0 {
                continue;
            }
            let tracked = young.observations >= 2 && young.velocity.length() >= 0.5;
            let s = if tracked {
                traces_back_to(young, old)
            } else if learned_sigma && young.velocity.length() < 0.5 {
                strayed_match_score(old, &young.bbox, young.last_seen, SLOW_DPS)
            } else {
                0.0
            };
            if s > 0.0 {
                pairs.push((s, i, k));
            }
        }
    }
    let mut used = vec![false; ts.len()];
    best_first(pairs, |i, k| {
        let free = !used[i] && !used[k];
        if free {
            used[i] = true;
            used[k] = true;
        }
        free
    })
}

/// Scored pairs `(score, a, b)` taken best first (ties in index order)
/// while `claim(a, b)` says both are still free and takes them.
fn best_first(
    mut pairs: Vec<(f64, usize, usize)>,
    mut claim: impl FnMut(usize, usize) -> bool,
) -> Vec<(usize, usize)> {
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    pairs
        .into_iter()
        .filter(|&(_, a, b)| claim(a, b))
        .map(|(_, a, b)| (a, b))
        .collect()
}

/// Whether two boxes are of one size: within 1.5× on each axis.
fn same_size(a: &GazeBox, b: &GazeBox) -> bool {
    let ratio = a.size() / b.size().max(DVec2::splat(1e-6));
    ratio.min_element() >= 1.0 / 1.5 && ratio.max_element() <= 1.5
}

/// How well `young`'s motion, traced back to when `old` was last seen,
/// lands on `old`'s box: 1 on its centre, falling to 0 at half its size
/// plus (0.3·speed + 0.5 °/s) per second traced back (the speed's error).
/// Zero when the two differ in size by more than 1.5× on either axis.
fn traces_back_to(young: &Target, old: &Target) -> f64 {
    if !same_size(&young.bbox, &old.bbox) {
        return 0.0;
    }
    let dt = (young.last_seen.0 as f64 - old.last_seen.0 as f64) * 1e-9;
    let reach = 0.5 * old.bbox.size().max_element() + (0.3 * young.velocity.length() + 0.5) * dt;
    let d = (young.predicted_box(old.last_seen).centre() - old.bbox.centre()).length();
    if d < reach { 1.0 - d / reach } else { 0.0 }
}

/// Which target each panorama box continues, if any: a box that holds no
/// target, and a target that no box holds (it has left its place) and that
/// could have moved there (`motion_match_score`). Pairs are taken best
/// first, each box and target once.
fn panorama_moves(ts: &[&Target], boxes: &[GazeBox], now: RigTime) -> Vec<Option<usize>> {
    let left: Vec<bool> = ts.iter().map(|t| has_left(t, boxes, now)).collect();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, b) in boxes.iter().enumerate() {
        if ts.iter().any(|t| holds(b, t, now)) {
            continue;
        }
        for (k, t) in ts.iter().enumerate().filter(|&(k, _)| left[k]) {
            let s = motion_match_score(t, b, now);
            if s > 0.0 {
                pairs.push((s, i, k));
            }
        }
    }
    let mut moved = vec![None; boxes.len()];
    let mut taken = vec![false; ts.len()];
    best_first(pairs, |i, k| {
        let free = moved[i].is_none() && !taken[k];
        if free {
            moved[i] = Some(k);
            taken[k] = true;
        }
        free
    });
    moved
}

/// A target that moved takes the panorama's box and σ, and the velocity
/// that brought it there; with no look of its own there yet, it is due a
/// gaze (like a fresh panorama target).
fn follow_to_panorama(t: &mut Target, b: GazeBox, sigma: DVec2, now: RigTime) {
    let dt = (now.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    t.velocity = ((b.centre() - t.bbox.centre()) / dt).clamp_length_max(MAX_TARGET_DPS);
    t.bbox = b;
    t.sigma = sigma;
    t.last_seen = now;
    t.last_offset_px = None;
}

/// The fastest a target is expected to move, degrees per second.
const MAX_TARGET_DPS: f64 = 12.0;
/// Up to this gap a target that left its place may have moved at any speed
/// up to `MAX_TARGET_DPS`; beyond it only `SLOW_DPS` from its prediction:
/// a slow car, or one whose velocity is known.
const MOTION_GAP_S: f64 = 0.5;
const SLOW_DPS: f64 = 4.0;
/// A box whose centre σ is below this (degrees) is placed well enough to
/// follow a moving target from it.
const PLACED_SIGMA_DEG: f64 = 0.05;

/// How well a box seen at `time` continues a target that has left its
/// place: the same size (within 1.5×) and its centre no farther from the
/// prediction than the target could have strayed since last seen; nearer
/// is better (at most 0.3). Zero when it cannot be the same target.
fn motion_match_score(t: &Target, bbox: &GazeBox, time: RigTime) -> f64 {
    let dt = (time.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    let stray = if dt <= MOTION_GAP_S {
        MAX_TARGET_DPS
    } else {
        SLOW_DPS
    };
    strayed_match_score(t, bbox, time, stray)
}

/// `motion_match_score` for a target that strays at most `stray` °/s.
fn strayed_match_score(t: &Target, bbox: &GazeBox, time: RigTime, stray: f64) -> f64 {
    let dt = (time.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    if dt < 0.0 {
        return 0.0;
    }
    // A loosely placed box (a fragment, a half-hidden car) does not say
    // where the car went, and a car seen still twice is parked: a miss
    // there is the detector's, not the car's.
    let parked = t.observations >= 2 && t.velocity.length() < 0.5;
    if t.sigma.max_element() > PLACED_SIGMA_DEG || parked {
        return 0.0;
    }
    if !same_size(bbox, &t.bbox) {
        return 0.0;
    }
    let reach = stray * dt + 0.5 * t.bbox.size().max_element();
    let d = (t.predicted_box(time).centre() - bbox.centre()).length();
    if d < reach {
        0.3 * (1.0 - d / reach)
    } else {
        0.0
    }
}

// ----- Sample ------------------------------------------------------------

const PURPOSE_SAMPLE: u64 = 1;

/// Despawns the previous stage's particles and draws this stage's: stage 0
/// from the policy's first source, later stages from the proposal around
/// the retained particles plus the exploration source.
#[allow(clippy::too_many_arguments)]
pub fn sample_stage(
    cfg: Res<SearchConfig>,
    policy: Res<SamplerPolicy>,
    geom: Res<RigGeometry>,
    grid: Res<PpmGrid>,
    proposal: Res<Proposal>,
    mut progress: ResMut<Progress>,
    mut scan: ResMut<ScanCursor>,
    regions: Query<&Region>,
    objects: Query<&ObjectRegion>,
    old: Query<Entity, With<Particle>>,
    mut commands: Commands,
) {
    for e in &old {
        commands.entity(e).despawn();
    }
    if progress.done {
        return;
    }
    let left = cfg.budget.saturating_sub(progress.gazes_used);
    let size = if progress.stage == 0 {
        cfg.first_stage
    } else {
        cfg.stage_size
    };
    let n = size.min(left);
    if n == 0 {
        progress.done = true;
        return;
    }
    let mut rng = stage_rng(cfg.seed, progress.stage, PURPOSE_SAMPLE);
    let mut drawn: Vec<(Gaze, f64, DVec2, Origin)> = Vec::with_capacity(n as usize);
    let default_sigma = DVec2::splat(policy.fixed_sigma.unwrap_or(0.1));
    if progress.stage > 0 && !proposal.components.is_empty() {
        let most = ((n as f64) * policy.proposal_share).floor() as usize;
        for (gaze, w, sigma) in proposal_children(&proposal.components, &policy, most, &mut rng) {
            drawn.push((gaze, w, sigma, Origin::Proposal));
        }
    }
    let source = if progress.stage == 0 {
        policy.first
    } else {
        policy.explore
    };
    let rest = n as usize - drawn.len();
    let mut regions: Vec<&Region> = regions.iter().collect();
    regions.sort_by_key(|r| r.index);
    let mut objects: Vec<&ObjectRegion> = objects.iter().collect();
    objects.sort_by_key(|o| o.index);
    let chosen: Vec<Gaze> = drawn.iter().map(|d| d.0).collect();
    let mut planner = (policy.coverage && !grid.cov_prior.is_empty()).then(|| {
        let mut map = posterior_map(&grid);
        let size = geom.optics.footprint(DVec2::ZERO).size();
        for g in &chosen {
            map.scale_in(
                GazeBox::from_centre_size(*g, size).expanded(-EDGE_DEG),
                1.0 - DETECTION_PROBABILITY,
            );
        }
        map
    });
    let fresh = draw_from_source(
        source,
        rest,
        &grid,
        &regions,
        &objects,
        &geom,
        &mut scan,
        &chosen,
        planner.as_mut(),
        &mut rng,
    );
    for (g, origin) in fresh {
        drawn.push((g, 1.0, default_sigma, origin));
    }
    let field = geom.field;
    for (index, (gaze, weight, sigma, origin)) in drawn.into_iter().enumerate() {
        commands.spawn(Particle {
            gaze: field.clamp(gaze),
            weight,
            stage: progress.stage,
            sigma,
            origin,
            index: index as u32,
        });
    }
}

/// Children of the retained particles: one each (two for a wide spread), or
/// in proportion to weight (MPF), at most `most`.
fn proposal_children(
    components: &[ProposalComponent],
    policy: &SamplerPolicy,
    most: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(Gaze, f64, DVec2)> {
    let comps: Vec<Component> = components
        .iter()
        .map(|c| Component {
            centre: c.gaze,
            weight: c.weight,
            sigma: c.sigma,
        })
        .collect();
    let mut out = Vec::new();
    if policy.proportional_children {
        if let Some(table) = CdfTable::new(&comps.iter().map(|c| c.weight).collect::<Vec<_>>()) {
            for _ in 0..most {
                let (i, g) = draw_from_proposal(&comps, &table, rng);
                out.push((g, comps[i].weight, comps[i].sigma));
            }
        }
        return out;
    }
    for c in &comps {
        let children = if c.sigma.max_element() > 0.15 { 2 } else { 1 };
        for k in 0..children {
            if out.len() >= most {
                return out;
            }
            // The first child goes to the refined centre itself; others spread.
            let g = if k == 0 {
                c.centre
            } else {
                c.centre + crate::sampling::normal2(rng) * c.sigma
            };
            out.push((g, c.weight, c.sigma));
        }
    }
    out
}

/// `n` gazes from one source, spread by best candidate where it applies.
#[allow(clippy::too_many_arguments)]
fn draw_from_source(
    source: Source,
    n: usize,
    grid: &PpmGrid,
    regions: &[&Region],
    objects: &[&ObjectRegion],
    geom: &RigGeometry,
    scan: &mut ScanCursor,
    already: &[Gaze],
    mut planner: Option<&mut CoverageMap>,
    rng: &mut ChaCha8Rng,
) -> Vec<(Gaze, Origin)> {
    let size = geom.optics.footprint(DVec2::ZERO).size();
    let field = geom.field.as_box();
    let mut chosen: Vec<Gaze> = already.to_vec();
    let mut out = Vec::with_capacity(n);
    match source {
        Source::Uniform => return uniform_draws(n, &field, rng),
        Source::Scan => {
            let step = geom.optics.footprint(DVec2::ZERO).size();
            let cols = (field.size().x / step.x).ceil() as u32;
            let rows = (field.size().y / step.y).ceil() as u32;
            for _ in 0..n {
                let k = scan.0 % (cols * rows);
                scan.0 += 1;
                let (r, c) = (k / cols, k % cols);
                let c = if r % 2 == 1 { cols - 1 - c } else { c }; // boustrophedon
                let g = field.min + step * (DVec2::new(c as f64, r as f64) + 0.5);
                out.push((g, Origin::Scan));
            }
        }
        Source::Posterior => {
            let mut own;
            let post = match planner {
                Some(map) => map,
                None => {
                    own = posterior_map(grid);
                    &mut own
                }
            };
            let Some(table) = CdfTable::new(&post.mass) else {
                return uniform_draws(n, &field, rng);
            };
            let squares = post.clone();
            let gazes = plan_coverage(
                post,
                n,
                COVERAGE_CANDIDATES,
                size,
                EDGE_DEG,
                DETECTION_PROBABILITY,
                || square_draw(&squares, &table, rng),
            );
            out.extend(gazes.into_iter().map(|g| (g, Origin::Explore)));
        }
        Source::PpmMap => {
            let Some(table) = CdfTable::new(&grid.prior) else {
                return uniform_draws(n, &field, rng);
            };
            for _ in 0..n {
                let g = best_candidate(|| cell_draw(grid, &table, rng), &chosen, 6);
                chosen.push(g);
                out.push((g, Origin::Explore));
            }
        }
        Source::PpmAllocation => {
            // x_ro per object (at least one each while particles last), x_rm per region.
            let mut alloc: Vec<f64> = objects.iter().map(|o| o.x_ro).collect();
            alloc.extend(regions.iter().map(|r| r.x_rm));
            let n_obj = objects.len().min(n);
            let mut counts = round_allocations(&alloc, (n - n_obj) as u32);
            for c in counts.iter_mut().take(n_obj) {
                *c += 1;
            }
            for (k, o) in objects.iter().enumerate() {
                for _ in 0..counts[k] {
                    let phi = rng.random_range(0.0..std::f64::consts::TAU);
                    let rad = o.radius_deg * rng.random::<f64>().sqrt();
                    let g = o.centre + DVec2::new(phi.cos(), phi.sin()) * rad;
                    chosen.push(g);
                    if let Some(map) = planner.as_deref_mut() {
                        map.scale_in(
                            GazeBox::from_centre_size(g, size).expanded(-EDGE_DEG),
                            1.0 - DETECTION_PROBABILITY,
                        );
                    }
                    out.push((g, Origin::Object(o.index)));
                }
            }
            for (k, r) in regions.iter().enumerate() {
                let count = counts[objects.len() + k];
                if count == 0 || r.cells.is_empty() {
                    continue;
                }
                let mut from_region = || {
                    let c = r.cells[rng.random_range(0..r.cells.len())] as usize;
                    jitter(grid, c, rng)
                };
                if let Some(map) = planner.as_deref_mut() {
                    let gazes = plan_coverage(
                        map,
                        count as usize,
                        COVERAGE_CANDIDATES,
                        size,
                        EDGE_DEG,
                        DETECTION_PROBABILITY,
                        from_region,
                    );
                    out.extend(gazes.into_iter().map(|g| (g, Origin::Region(r.index))));
                    continue;
                }
                for _ in 0..count {
                    let g = best_candidate(&mut from_region, &chosen, 6);
                    chosen.push(g);
                    out.push((g, Origin::Region(r.index)));
                }
            }
            if out.len() < n {
                out.extend(uniform_draws(n - out.len(), &field, rng));
            }
        }
    }
    out
}

/// The coverage planner's map: the binned prior times what is still unseen,
/// a share of it spread to the neighbourhood.
fn posterior_map(grid: &PpmGrid) -> CoverageMap {
    let mut map = CoverageMap {
        origin: grid.cov_origin,
        cell: grid.cov_cell,
        cols: grid.cov_cols,
        rows: grid.cov_rows,
        mass: grid
            .cov_prior
            .iter()
            .zip(&grid.seen)
            .map(|(p, s)| p * s)
            .collect(),
    };
    map.spread(SPREAD_CELLS, SPREAD_SHARE);
    map
}

/// A gaze uniformly within a square drawn by mass.
fn square_draw(map: &CoverageMap, table: &CdfTable, rng: &mut ChaCha8Rng) -> Gaze {
    let i = table.sample(rng);
    let corner = map.origin + DVec2::new((i % map.cols) as f64, (i / map.cols) as f64) * map.cell;
    corner + DVec2::new(rng.random::<f64>(), rng.random::<f64>()) * map.cell
}

/// `n` gazes uniform over the field.
fn uniform_draws(n: usize, field: &GazeBox, rng: &mut ChaCha8Rng) -> Vec<(Gaze, Origin)> {
    (0..n)
        .map(|_| {
            let g = DVec2::new(
                rng.random_range(field.min.x..field.max.x),
                rng.random_range(field.min.y..field.max.y),
            );
            (g, Origin::Explore)
        })
        .collect()
}

fn cell_draw(grid: &PpmGrid, table: &CdfTable, rng: &mut ChaCha8Rng) -> Gaze {
    let c = table.sample(rng);
    jitter(grid, c, rng)
}

fn jitter(grid: &PpmGrid, cell: usize, rng: &mut ChaCha8Rng) -> Gaze {
    let h = grid.half_cell_deg;
    grid.gaze[cell] + DVec2::new(rng.random_range(-h..=h), rng.random_range(-h..=h))
}

// ----- Steer -------------------------------------------------------------

/// Orders the stage's gazes to minimise rig time and predicts each trigger;
/// logs the saving against the sampled order.
pub fn steer_stage(
    timing: Res<MirrorTiming>,
    clock: Res<RigClock>,
    progress: Res<Progress>,
    devices: Query<(&Device, &DeviceState)>,
    particles: Query<(Entity, &Particle)>,
    mut log: ResMut<StageLog>,
    mut commands: Commands,
) {
    let mut ps: Vec<(Entity, &Particle)> = particles.iter().collect();
    if ps.is_empty() {
        return;
    }
    ps.sort_by_key(|(_, p)| p.index);
    let start = devices
        .iter()
        .find(|(d, _)| **d == Device::Mirror)
        .and_then(|(_, s)| s.position)
        .unwrap_or(DVec2::ZERO);
    let cam = CameraTiming {
        fps: 1e9 / timing.frame_period_ns as f64,
        exposure_ms: timing.exposure_ns as f64 * 1e-6,
    };
    let gazes: Vec<Gaze> = ps.iter().map(|(_, p)| p.gaze).collect();
    let order = schedule(&timing.model, &cam, start, &gazes);
    let sampled: Vec<usize> = (0..gazes.len()).collect();
    let before = tour_cost(&timing.model, &cam, start, &gazes, &sampled);
    let after = tour_cost(&timing.model, &cam, start, &gazes, &order);
    let predicted = predicted_triggers(&timing.model, &cam, start, &gazes, &order);
    for (rank, (&i, t)) in order.iter().zip(predicted).enumerate() {
        commands.entity(ps[i].0).insert(Visit {
            order: rank as u32,
            predicted: clock.now() + t,
        });
    }
    log.rows.push(StageRow {
        stage: progress.stage,
        particles: gazes.len() as u32,
        sampled_order_s: before as f64 * 1e-9,
        scheduled_s: after as f64 * 1e-9,
        ..Default::default()
    });
}

// ----- Detect ------------------------------------------------------------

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
                dets.retain(saccade_components::detect::Detection::is_valid);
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

// ----- Refine ------------------------------------------------------------

/// A refined object of this stage.
#[derive(Clone, Debug)]
struct StageObject {
    bbox: GazeBox,
    sigma: DVec2,
    /// The detector's own σ of the cluster's best detection, before voting.
    raw_sigma: DVec2,
    score: f64,
    time: RigTime,
    theta: Gaze,
    particles: Vec<u32>,
}

/// Search pixels → gaze, NMS (with variance voting for probability
/// searching, or MPF's merging), then targets created or updated; targets a
/// gaze should have seen but did not lose confidence. Last, targets that
/// left their place join the later tracks that continue them.
#[allow(clippy::too_many_arguments)]
pub fn refine_stage(
    cfg: Res<SearchConfig>,
    policy: Res<RefinePolicy>,
    geom: Res<RigGeometry>,
    particles: Query<(&Particle, &Observation, Option<&Detections>)>,
    mut targets: Query<(Entity, &mut Target)>,
    vacated: Res<Vacated>,
    learned_sigma: Res<LearnedSigma>,
    mut log: ResMut<StageLog>,
    mut assoc: ResMut<Associations>,
    mut commands: Commands,
) {
    assoc.0.clear();
    let mut ps: Vec<(&Particle, &Observation, Option<&Detections>)> = particles.iter().collect();
    ps.sort_by_key(|(p, _, _)| p.index);
    let mut dets: Vec<GazeDetection> = Vec::new();
    for (p, obs, d) in &ps {
        let Some(d) = d else { continue };
        let theta = obs.frame.as_ref().map_or(p.gaze, |f| f.gaze);
        for det in &d.0 {
            if det.score >= cfg.min_score {
                dets.push(detection_to_gaze(
                    det,
                    theta,
                    &geom.optics,
                    obs.trigger,
                    p.index,
                ));
            }
        }
    }
    let clusters = match *policy {
        RefinePolicy::MergeByDistance => merge_by_distance(&dets, 0.5),
        _ => nms_clusters(&dets),
    };
    let mut objects: Vec<StageObject> = clusters
        .iter()
        .map(|(m, members)| {
            let d = &dets[*m];
            let (bbox, sigma4) = if *policy == RefinePolicy::VarianceVoting {
                variance_vote(&dets, *m, members, cfg.sigma_t)
            } else {
                (d.bbox, d.sigma)
            };
            let sigma = saccade_components::detect::centre_sigma(sigma4);
            StageObject {
                bbox,
                sigma,
                raw_sigma: saccade_components::detect::centre_sigma(d.sigma),
                score: d.score,
                time: d.time,
                theta: d.theta,
                particles: members.iter().map(|&i| dets[i].particle).collect(),
            }
        })
        .collect();
    objects.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut es: Vec<(Entity, Mut<Target>)> = targets.iter_mut().collect();
    es.sort_by_key(|(_, t)| t.id);
    let (entities, mut ts): (Vec<Entity>, Vec<Mut<Target>>) = es.into_iter().unzip();
    let mut touched = vec![false; ts.len()];
    let mut unmatched = Vec::new();
    for o in objects {
        match best_target(&ts, &touched, |_, t| match_score(t, &o)) {
            Some(k) => {
                touched[k] = true;
                let offset = (o.bbox.centre() - o.theta) / geom.optics.alpha_deg_per_px;
                update_target(&mut ts[k], &o, offset);
                assoc.0.extend(o.particles.iter().map(|&p| (p, ts[k].id)));
            }
            None => unmatched.push(o),
        }
    }
    // A target missed where it was expected and an unmatched look of its
    // size within reach of its speed are one target that moved, when the
    // detector's σ is learned and says the look is well placed.
    let missed: Vec<bool> = ts
        .iter()
        .enumerate()
        .map(|(k, t)| !touched[k] && was_missed(t, &ps, &geom.optics))
        .collect();
    for o in unmatched {
        let placed = learned_sigma.0 && o.sigma.max_element() <= PLACED_SIGMA_DEG;
        let moved = |k: usize, t: &Target| {
            if placed && missed[k] {
                motion_match_score(t, &o.bbox, o.time)
            } else {
                0.0
            }
        };
        let offset = (o.bbox.centre() - o.theta) / geom.optics.alpha_deg_per_px;
        match best_target(&ts, &touched, moved) {
            Some(k) => {
                touched[k] = true;
                continue_moved_target(&mut ts[k], &o, offset);
                assoc.0.extend(o.particles.iter().map(|&p| (p, ts[k].id)));
            }
            None => {
                log.next_target_id += 1;
                let id = log.next_target_id;
                assoc.0.extend(o.particles.iter().map(|&p| (p, id)));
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
            }
        }
    }
    // Misses: a target whose predicted centre lay well inside a frame that
    // found nothing there loses confidence.
    for (k, t) in ts.iter_mut().enumerate() {
        if missed[k] && !touched[k] {
            t.confidence *= 0.5;
        }
    }
    let mut es: Vec<(Entity, Mut<Target>)> = entities.into_iter().zip(ts).collect();
    join_tracks(&mut es, &vacated, learned_sigma.0, &mut commands);
    if let Some(row) = log.rows.last_mut() {
        row.detections = dets.len() as u32;
    }
}

/// The untouched target that a look scores best for (above 0), the
/// first one on a tie.
fn best_target(
    ts: &[Mut<Target>],
    touched: &[bool],
    score: impl Fn(usize, &Target) -> f64,
) -> Option<usize> {
    ts.iter()
        .enumerate()
        .filter(|(k, _)| !touched[*k])
        .map(|(k, t)| (k, score(k, t)))
        .filter(|(_, s)| *s > 0.0)
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
        .map(|(k, _)| k)
}

/// Whether a frame of this stage held the target's predicted centre well
/// inside it (and so should have seen it).
fn was_missed(
    t: &Target,
    ps: &[(&Particle, &Observation, Option<&Detections>)],
    optics: &SearchOptics,
) -> bool {
    ps.iter().any(|(p, obs, _)| {
        obs.frame.is_some()
            && optics
                .footprint(p.gaze)
                .expanded(-0.25 * t.bbox.size().max_element().min(0.8))
                .contains(t.predicted_box(obs.trigger).centre())
    })
}

/// A missed target takes the look that continues it: the look's box, not
/// the one held (it moved), and a speed of at most `MAX_TARGET_DPS`.
fn continue_moved_target(t: &mut Target, o: &StageObject, offset: DVec2) {
    take_box(t, o, offset);
    t.velocity = t.velocity.clamp_length_max(MAX_TARGET_DPS);
    count_look(t, o);
}

/// How well a stage object matches a target: IoU with the target's
/// predicted box, or for a moving target nearness of centres.
fn match_score(t: &Target, o: &StageObject) -> f64 {
    let predicted = t.predicted_box(o.time);
    let iou = predicted.iou(&o.bbox);
    if iou >= 0.3 {
        return iou;
    }
    let reach = 0.5 * o.bbox.size().max_element();
    let d = (predicted.centre() - o.bbox.centre()).length();
    if t.velocity.length() > 0.5 && d < reach {
        0.3 * (1.0 - d / reach)
    } else {
        0.0
    }
}

/// Below this speed a target stays put, degrees per second.
const STILL_DEG_PER_S: f64 = 0.05;

/// A target takes a new observation: the box is the latest state (fused
/// with the prediction when close in time) unless the target stays put and
/// the new look is less certain than the box held, confidence is the best
/// look's score, and two observations far enough apart give a velocity.
fn update_target(t: &mut Target, o: &StageObject, offset: DVec2) {
    // A less certain look at a target that stays put (cut by the frame's
    // edge, half hidden, blurred) confirms it but keeps the box of the most
    // certain look.
    let still = t.velocity.length() < STILL_DEG_PER_S;
    let keeps_box = still && t.observations > 0 && o.sigma.max_element() > t.sigma.max_element();
    if !keeps_box {
        take_box(t, o, offset);
    }
    count_look(t, o);
}

/// A look confirms the target: the best score so far, the latest time.
fn count_look(t: &mut Target, o: &StageObject) {
    t.confidence = t.confidence.max(o.score);
    t.last_seen = t.last_seen.max(o.time);
    t.observations += 1;
}

/// The target's velocity, box and σ from the look `o`.
fn take_box(t: &mut Target, o: &StageObject, offset: DVec2) {
    let dt = (o.time.0 as f64 - t.last_seen.0 as f64) * 1e-9;
    let old_centre = t.predicted_box(o.time).centre();
    let new_centre = o.bbox.centre();
    if t.observations > 0 && dt > 0.02 {
        let moved = new_centre - t.bbox.centre();
        let v = moved / dt;
        let noise = 3.0 * (t.sigma.length() + o.sigma.length());
        if moved.length() > noise && v.length() < 25.0 {
            t.velocity = if t.velocity == DVec2::ZERO {
                v
            } else {
                (t.velocity + v) * 0.5
            };
        } else if moved.length() <= noise {
            t.velocity *= 0.5;
        }
    }
    let (centre, sigma) = if dt.abs() < 0.05 && t.observations > 0 {
        let wa = 1.0 / t.sigma.max(DVec2::splat(1e-4)).powf(2.0);
        let wb = 1.0 / o.sigma.max(DVec2::splat(1e-4)).powf(2.0);
        (
            (old_centre * wa + new_centre * wb) / (wa + wb),
            (1.0 / (wa + wb)).powf(0.5),
        )
    } else {
        (new_centre, o.sigma)
    };
    t.bbox = GazeBox::from_centre_size(centre, o.bbox.size());
    t.sigma = sigma;
    t.last_offset_px = Some(offset);
}

// ----- Reweight ----------------------------------------------------------

/// The probability that a gaze that found nothing would have found a target
/// well inside its frame; cells there keep `1 − P_D` of their posterior,
/// cells near the frame's edge (where a target is only partly seen) half.
const DETECTION_PROBABILITY: f64 = 0.95;
/// How far inside the frame's edge a target counts as well inside, degrees.
const EDGE_DEG: f64 = 0.2;
/// How fast seen cells return to their prior as targets move in, seconds.
const RELAX_S: f64 = 8.0;
/// Cells of the coverage planner, degrees, and candidates per planned gaze.
const COVERAGE_CELL_DEG: f64 = 0.2;
const COVERAGE_CANDIDATES: usize = 24;
/// Share of the planning mass spread over a neighbourhood of ±1°.
const SPREAD_CELLS: usize = 5;
const SPREAD_SHARE: f64 = 0.3;
/// Targets less sure than this get no more gazes.
const DROP_CONFIDENCE: f64 = 0.05;

/// `w_k = w_{k−1}·p(z|x)`, duplicate removal (one retained particle per
/// target), normalisation, and the next stage's proposal: the retained
/// particles moved to their targets' refined (predicted) centres with their
/// σ. Lowers the posterior where gazes found nothing.
#[allow(clippy::too_many_arguments)]
pub fn reweight_stage(
    cfg: Res<SearchConfig>,
    policy: Res<SamplerPolicy>,
    geom: Res<RigGeometry>,
    clock: Res<RigClock>,
    assoc: Res<Associations>,
    mut particles: Query<(&mut Particle, &Observation, Option<&Detections>)>,
    targets: Query<&Target>,
    mut proposal: ResMut<Proposal>,
    mut grid: ResMut<PpmGrid>,
    mut progress: ResMut<Progress>,
    mut log: ResMut<StageLog>,
) {
    let mut ps: Vec<(Mut<Particle>, &Observation, Option<&Detections>)> =
        particles.iter_mut().collect();
    ps.sort_by_key(|(p, _, _)| p.index);
    for (p, _, d) in ps.iter_mut() {
        let likelihood = d
            .and_then(|d| {
                d.0.iter()
                    .map(|x| x.score)
                    .filter(|s| *s >= cfg.min_score)
                    .reduce(f64::max)
            })
            .unwrap_or(MISS_LIKELIHOOD);
        p.weight = update_weight(p.weight, likelihood);
    }
    if policy.explore == Source::Posterior && !grid.seen.is_empty() {
        relax_posterior(&mut grid, clock.now());
        // Every frame lowers what it saw: what it found is tracked as targets.
        for (p, obs, _) in &ps {
            if obs.frame.is_some() {
                lower_posterior(&mut grid, geom.optics.footprint(p.gaze));
            }
        }
    }
    // One retained particle per target: the heaviest that fed it.
    let mut ts: Vec<&Target> = targets.iter().collect();
    ts.sort_by_key(|t| t.id);
    let mut comps: Vec<ProposalComponent> = Vec::new();
    let lookahead = RigTime(clock.now().0 + 60_000_000);
    // The heaviest particle weight that fed each target (ps is sorted by
    // index, so each association is found by bisection: O(n log n)).
    let mut fed: BTreeMap<u32, f64> = BTreeMap::new();
    for (pi, id) in &assoc.0 {
        if let Ok(k) = ps.binary_search_by_key(pi, |(p, _, _)| p.index) {
            let w = fed.entry(*id).or_insert(0.0);
            *w = w.max(ps[k].0.weight);
        }
    }
    for t in &ts {
        let fed = fed.get(&t.id).copied();
        // Not yet looked at: a panorama target, or one moved to a panorama box.
        let fresh_panorama = t.last_offset_px.is_none();
        if fed.is_none() && !fresh_panorama && t.velocity.length() < 0.5 {
            continue;
        }
        if (policy.settle && is_settled(t)) || t.confidence < DROP_CONFIDENCE {
            continue;
        }
        let weight = fed.unwrap_or(0.0).max(t.confidence * 0.5);
        let motion = t.velocity.length() * 0.03;
        let sigma = match policy.fixed_sigma {
            Some(s) => DVec2::splat(s),
            None => (t.sigma + DVec2::splat(motion)).max(DVec2::splat(0.01)),
        };
        comps.push(ProposalComponent {
            gaze: geom.field.clamp(t.predicted_box(lookahead).centre()),
            weight,
            sigma,
            target: t.id,
        });
    }
    let ws = normalise(&comps.iter().map(|c| c.weight).collect::<Vec<_>>());
    for (c, w) in comps.iter_mut().zip(ws) {
        c.weight = w;
    }
    proposal.components = comps;
    if let Some(row) = log.rows.last_mut() {
        row.targets = ts.len() as u32;
        row.rig_time_s = clock.now().as_secs_f64();
    }
    progress.stage += 1;
    if progress.gazes_used >= cfg.budget {
        progress.done = true;
    }
}

/// A continuous run forgets a target unseen for this long that it no longer
/// trusts, rig seconds.
pub const FORGET_S: f64 = 10.0;

/// Whether a continuous run should forget `t` at `now`: its prediction has
/// left the field of regard (it drove away), or it has gone unseen for
/// `FORGET_S` with its confidence below the point where it gets gazes.
pub fn is_gone(t: &Target, now: RigTime, field: &FieldOfRegard) -> bool {
    let unseen_s = now.since(t.last_seen).as_secs_f64();
    let left = t.velocity.length() > 0.0 && !field.contains(t.predicted_box(now).centre());
    left || (unseen_s >= FORGET_S && t.confidence < DROP_CONFIDENCE)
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

/// Still, and seen centred with a small σ (or seen four times): no more
/// gazes needed.
pub fn is_settled(t: &Target) -> bool {
    let still = t.velocity.length() < 0.5;
    let centred = t.last_offset_px.is_some_and(|o| o.length() < 30.0);
    still
        && ((t.observations >= 1 && centred && t.sigma.max_element() < 0.03) || t.observations >= 4)
}

fn lower_posterior(grid: &mut PpmGrid, footprint: GazeBox) {
    let mut seen = CoverageMap {
        origin: grid.cov_origin,
        cell: grid.cov_cell,
        cols: grid.cov_cols,
        rows: grid.cov_rows,
        mass: std::mem::take(&mut grid.seen),
    };
    // The rim (partly seen targets) halves, the inside keeps 1 − P_D.
    seen.scale_in(footprint, 0.5);
    seen.scale_in(
        footprint.expanded(-EDGE_DEG),
        2.0 * (1.0 - DETECTION_PROBABILITY),
    );
    grid.seen = seen.mass;
}

fn relax_posterior(grid: &mut PpmGrid, now: RigTime) {
    let dt = now.since(grid.updated).as_secs_f64();
    if dt <= 0.0 {
        return;
    }
    let keep = (-dt / RELAX_S).exp();
    for s in grid.seen.iter_mut() {
        *s = 1.0 - (1.0 - *s) * keep;
    }
    grid.updated = now;
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;

    fn target(confidence: f64, velocity: DVec2, last_seen_s: f64) -> Target {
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
        let frame = saccade_components::Frame {
            width: 4,
            height: 4,
            rgb: vec![0; 48],
            exposure_start: RigTime::ZERO,
            exposure: saccade_components::RigDuration(0),
            gaze: Gaze::ZERO,
            sequence: 0,
            device_time_ns: None,
        };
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

    #[test]
    fn a_continuous_run_forgets_targets_that_left_or_faded() {
        let field = FieldOfRegard::default(); // ±20°
        let now = RigTime::from_secs_f64(40.0);
        // Static and trusted: kept however long unseen.
        assert!(!is_gone(&target(0.9, DVec2::ZERO, 1.0), now, &field));
        // Static, distrusted, unseen 39 s ≥ 10 s: forgotten; unseen 5 s: kept.
        assert!(is_gone(&target(0.04, DVec2::ZERO, 1.0), now, &field));
        assert!(!is_gone(&target(0.04, DVec2::ZERO, 35.0), now, &field));
        // Moving at 0.5°/s from 19° for 1 s reaches 19.5°: still in;
        // for 3 s, 20.5°: it left the field.
        let moving = target(0.9, DVec2::new(0.5, 0.0), 39.0);
        assert!(!is_gone(&moving, now, &field));
        let moving = target(0.9, DVec2::new(0.5, 0.0), 37.0);
        assert!(is_gone(&moving, now, &field));
    }

    #[test]
    fn a_still_target_keeps_the_box_of_its_most_certain_look() {
        let look = |sigma: f64, dx: f64, at: f64| StageObject {
            bbox: GazeBox::from_centre_size(DVec2::new(19.0 + dx, 0.0), DVec2::new(0.4, 0.3)),
            sigma: DVec2::splat(sigma),
            raw_sigma: DVec2::splat(sigma),
            score: 0.5,
            time: RigTime::from_secs_f64(at),
            theta: DVec2::new(19.0, 0.0),
            particles: vec![],
        };
        // σ 0.03° > the held 0.01°: the box stays, confidence stays the
        // better score (0.6 against 0.5), one observation more.
        let mut t = target(0.6, DVec2::ZERO, 1.0);
        let held = t.bbox;
        update_target(&mut t, &look(0.03, 0.05, 2.0), DVec2::ZERO);
        assert_eq!(
            (t.bbox, t.sigma, t.observations),
            (held, DVec2::splat(0.01), 4)
        );
        assert_eq!(t.confidence, 0.6);
        assert_eq!(t.last_seen, RigTime::from_secs_f64(2.0));
        // σ 0.005°, more certain, 1 s later: its box (centre 19.05°,
        // 0.4 × 0.3) and σ.
        update_target(&mut t, &look(0.005, 0.05, 3.0), DVec2::ZERO);
        assert!((t.bbox.centre().x - 19.05).abs() < 1e-9);
        assert!((t.bbox.size() - DVec2::new(0.4, 0.3)).length() < 1e-9);
        assert_eq!(t.sigma, DVec2::splat(0.005));
        // A moving target always takes the latest look.
        let mut m = target(0.6, DVec2::new(0.5, 0.0), 1.0);
        update_target(&mut m, &look(0.03, 0.5, 2.0), DVec2::ZERO);
        assert!((m.bbox.centre().x - 19.5).abs() < 1e-9);
    }

    /// A second track of the car held at 19° (0.4° square, last seen at
    /// 1 s): at `x` when last seen at 2 s, moving at 2 °/s along x.
    fn later_track(x: f64) -> Target {
        Target {
            id: 2,
            bbox: GazeBox::from_centre_size(DVec2::new(x, 0.0), DVec2::splat(0.4)),
            first_seen: RigTime::from_secs_f64(1.5),
            last_seen: RigTime::from_secs_f64(2.0),
            observations: 2,
            ..target(0.8, DVec2::new(2.0, 0.0), 2.0)
        }
    }

    #[test]
    fn a_later_track_traced_back_onto_a_target_continues_it() {
        let old = target(0.6, DVec2::ZERO, 1.0);
        // 21° − 2 °/s · 1 s lands on 19°: a full match.
        assert!((traces_back_to(&later_track(21.0), &old) - 1.0).abs() < 1e-9);
        // Landing on 19.3°, within 0.2° + (0.3 · 2 + 0.5) °/s · 1 s = 1.3°:
        // 1 − 0.3 / 1.3.
        let s = traces_back_to(&later_track(21.3), &old);
        assert!((s - (1.0 - 0.3 / 1.3)).abs() < 1e-9, "{s}");
        // Landing 1.4° away, or twice the size: another car.
        assert_eq!(traces_back_to(&later_track(22.4), &old), 0.0);
        let big = Target {
            bbox: GazeBox::from_centre_size(DVec2::new(21.0, 0.0), DVec2::new(0.8, 0.4)),
            ..later_track(21.0)
        };
        assert_eq!(traces_back_to(&big, &old), 0.0);
    }

    #[test]
    fn only_a_target_that_left_its_place_joins_a_later_track() {
        let old = target(0.6, DVec2::ZERO, 1.0);
        let young = later_track(21.0);
        let left_at = |at: f64| Vacated(BTreeMap::from([(1, RigTime::from_secs_f64(at))]));
        assert_eq!(
            track_joins(&[&old, &young], &left_at(1.2), false),
            vec![(0, 1)]
        );
        // Still held by the panorama, or seen again after it: no join.
        assert!(track_joins(&[&old, &young], &Vacated::default(), false).is_empty());
        assert!(track_joins(&[&old, &young], &left_at(0.9), false).is_empty());
        // A later target seen once, one that stays put, or one first seen
        // before the old one was last seen is not a track of the same car.
        let once = Target {
            observations: 1,
            ..later_track(21.0)
        };
        let still = Target {
            velocity: DVec2::ZERO,
            ..later_track(19.0)
        };
        let early = Target {
            first_seen: RigTime::from_secs_f64(0.5),
            ..later_track(21.0)
        };
        for y in [once, still, early] {
            assert!(track_joins(&[&old, &y], &left_at(1.2), false).is_empty());
        }
    }

    /// The car held at 19° (0.4° square, σ 0.01°), seen once at 1 s.
    fn seen_once() -> Target {
        Target {
            observations: 1,
            ..target(0.6, DVec2::ZERO, 1.0)
        }
    }

    fn square_at(x: f64) -> GazeBox {
        GazeBox::from_centre_size(DVec2::new(x, 0.0), DVec2::splat(0.4))
    }

    fn look_at(x: f64, at: f64) -> StageObject {
        StageObject {
            bbox: square_at(x),
            sigma: DVec2::splat(0.01),
            raw_sigma: DVec2::splat(0.01),
            score: 0.8,
            time: RigTime::from_secs_f64(at),
            theta: DVec2::new(x, 0.0),
            particles: vec![],
        }
    }

    #[test]
    fn a_box_within_reach_of_a_targets_speed_may_continue_it() {
        let t = seen_once();
        let at = RigTime::from_secs_f64;
        // 0.2 s later: within 12 °/s · 0.2 s + 0.5 · 0.4° = 2.6°. 1.3° away
        // is halfway: 0.3 · (1 − 1.3 / 2.6) = 0.15; 2.7° is out of reach.
        let s = motion_match_score(&t, &square_at(20.3), at(1.2));
        assert!((s - 0.15).abs() < 1e-9, "{s}");
        assert_eq!(motion_match_score(&t, &square_at(21.7), at(1.2)), 0.0);
        // 0.5 s later the reach is 6.2°: 0.3 · (1 − 2.7 / 6.2). Past the
        // 0.5 s gap only 4 °/s: 4 · 0.6 + 0.2 = 2.6° at 0.6 s.
        let s = motion_match_score(&t, &square_at(21.7), at(1.5));
        assert!((s - 0.3 * (1.0 - 2.7 / 6.2)).abs() < 1e-9, "{s}");
        assert_eq!(motion_match_score(&t, &square_at(21.7), at(1.6)), 0.0);
        // At a slow car's 4 °/s, 0.2 s gives 1.0°: 1.3° is out of reach.
        assert_eq!(
            strayed_match_score(&t, &square_at(20.3), at(1.2), SLOW_DPS),
            0.0
        );
        // Twice the size, before the last look, a car seen still twice
        // (parked) or a loosely placed one (σ 0.06°): never.
        let wide = GazeBox::from_centre_size(DVec2::new(20.3, 0.0), DVec2::new(0.8, 0.4));
        assert_eq!(motion_match_score(&t, &wide, at(1.2)), 0.0);
        assert_eq!(motion_match_score(&t, &square_at(19.1), at(0.9)), 0.0);
        let parked = Target {
            observations: 2,
            ..seen_once()
        };
        let loose = Target {
            sigma: DVec2::splat(0.06),
            ..seen_once()
        };
        for t in [parked, loose] {
            assert_eq!(motion_match_score(&t, &square_at(20.3), at(1.2)), 0.0);
        }
    }

    #[test]
    fn a_missed_target_continued_by_a_look_takes_its_box_and_speed() {
        let mut t = seen_once();
        continue_moved_target(&mut t, &look_at(20.3, 1.2), DVec2::ZERO);
        // 1.3° in 0.2 s: 6.5 °/s, under the 12 °/s cap.
        assert!((t.bbox.centre().x - 20.3).abs() < 1e-9);
        assert!((t.velocity.x - 6.5).abs() < 1e-6, "{}", t.velocity);
        assert_eq!((t.confidence, t.observations), (0.8, 2));
        assert_eq!(t.last_seen, RigTime::from_secs_f64(1.2));
    }

    #[test]
    fn a_panorama_box_no_target_holds_moves_a_target_that_left() {
        let now = RigTime::from_secs_f64(1.2);
        let gone = seen_once();
        let held = Target {
            id: 2,
            bbox: square_at(10.0),
            ..seen_once()
        };
        // The box at 10° holds target 2; the one at 20.3° holds none and
        // target 1 left 19° and can reach it (score 0.15).
        let boxes = [square_at(10.0), square_at(20.3)];
        assert_eq!(
            panorama_moves(&[&gone, &held], &boxes, now),
            vec![None, Some(0)]
        );
        // A box on 19° still holds it: it has not left.
        let boxes = [square_at(19.0), square_at(20.3)];
        assert_eq!(
            panorama_moves(&[&gone, &held], &boxes, now),
            vec![None, None]
        );
        // A parked car does not move.
        let parked = Target {
            observations: 2,
            ..seen_once()
        };
        let boxes = [square_at(10.0), square_at(20.3)];
        assert_eq!(
            panorama_moves(&[&parked, &held], &boxes, now),
            vec![None, None]
        );
        // Following takes the box, 1.3° / 0.2 s = 6.5 °/s, and awaits a look.
        let mut t = seen_once();
        follow_to_panorama(&mut t, square_at(20.3), DVec2::splat(0.02), now);
        assert!((t.velocity.x - 6.5).abs() < 1e-6, "{}", t.velocity);
        assert_eq!((t.last_seen, t.last_offset_px), (now, None));
    }

    /// A target of the car's size seen once, still, at `x` at 2 s.
    fn seen_once_later(x: f64) -> Target {
        Target {
            id: 2,
            bbox: square_at(x),
            confidence: 0.8,
            first_seen: RigTime::from_secs_f64(2.0),
            last_seen: RigTime::from_secs_f64(2.0),
            observations: 1,
            ..target(0.8, DVec2::ZERO, 2.0)
        }
    }

    #[test]
    fn with_a_learned_sigma_a_later_look_in_a_slow_cars_reach_joins() {
        let old = seen_once();
        let left = Vacated(BTreeMap::from([(1, RigTime::from_secs_f64(1.2))]));
        // 1 s later a slow car reaches 4 °/s · 1 s + 0.2° = 4.2°: 2° away
        // joins (with a learned σ only), 4.5° away does not.
        let near = seen_once_later(21.0);
        assert_eq!(track_joins(&[&old, &near], &left, true), vec![(0, 1)]);
        assert!(track_joins(&[&old, &near], &left, false).is_empty());
        assert!(track_joins(&[&old, &seen_once_later(23.5)], &left, true).is_empty());
        // The later target takes the motion 2° / 1 s, the better
        // confidence and the looks; its box stays.
        let mut y = near.clone();
        absorb(&mut y, &old);
        assert!(
            (y.velocity - DVec2::new(2.0, 0.0)).length() < 1e-9,
            "{}",
            y.velocity
        );
        assert_eq!((y.confidence, y.observations, y.bbox), (0.8, 2, near.bbox));
        // A track already moving keeps its own velocity.
        let mut moving = later_track(21.0);
        absorb(&mut moving, &old);
        assert_eq!(moving.velocity, DVec2::new(2.0, 0.0));
    }
}
