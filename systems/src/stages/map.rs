//! Map (paper §II-A): a fresh panorama becomes the PPM. The segmenter's
//! label map is cut into connected regions `S_r`, each gets its sampling
//! probability `F(S_r, T)` and its stage-0 particles `x_r`, split between
//! its panorama objects' sub-regions `S_ro` (`x_ro`) and the rest (`x_rm`);
//! the sampling grid and the coverage posterior are filled from them.
//! Panorama objects become targets, found before any gaze.
//!
//! The segmenter runs in the background of the search (DESIGN §2): a
//! panorama is segmented when it is taken, and its map takes effect at the
//! rig time the host would have finished it ([`super::segment`]);
//! meanwhile the search goes on with the map it has.

use crate::labelling::{UNREACHABLE, connected_regions};
use crate::posterior::COVERAGE_CELL_DEG;
use crate::ppm::{
    disc_cells, object_allocations, object_sigma, region_allocation, sampling_probabilities,
    spread_evenly, sub_region_area,
};
use crate::track::{follow_to_panorama, has_left, holds, join_tracks, panorama_moves};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemParam;
use glam::DVec2;
use saccade_components::coverage::CoverageMap;
use saccade_components::search::*;
use saccade_components::segment::{LabelMap, Segmentation};
use saccade_components::{Gaze, GazeBox, HostCharge, RigClock, RigTime};

/// What Map reads of the run.
#[derive(SystemParam)]
pub struct MapRun<'w> {
    cfg: Res<'w, SearchConfig>,
    geom: Res<'w, RigGeometry>,
    learned_sigma: Res<'w, LearnedSigma>,
}

/// What Map changes: the panorama it used, the map, the log, and the
/// clock when the search waits for its first map.
#[derive(SystemParam)]
pub struct MapState<'w> {
    pano: ResMut<'w, Panorama>,
    grid: ResMut<'w, PpmGrid>,
    log: ResMut<'w, StageLog>,
    progress: ResMut<'w, Progress>,
    vacated: ResMut<'w, Vacated>,
    clock: ResMut<'w, RigClock>,
    charge: ResMut<'w, HostCharge>,
}

/// Regions and object sub-regions: what a new map replaces.
type MapEntities = Or<(With<Region>, With<ObjectRegion>)>;

/// Turns a segmented panorama whose time has come into the PPM: its label
/// map into regions, `F(S_r, T)`, the object sub-regions `S_ro` and the
/// stage-0 allocation, and the sampling grid. Panorama objects become
/// targets; targets none of them holds are noted as having left their
/// place (`Vacated`), so that a later track of the same car can absorb
/// them.
pub fn map_panorama(
    run: MapRun,
    mut state: MapState,
    old: Query<Entity, MapEntities>,
    mut targets: Query<(Entity, &mut Target)>,
    mut cache: Local<Option<MapCells>>,
    mut commands: Commands,
) {
    let Some((seg, now)) = due_segmentation(&mut state) else {
        return;
    };
    for e in &old {
        commands.entity(e).despawn();
    }
    let map = &seg.map;
    if cache
        .as_ref()
        .is_none_or(|c| c.key != (map.cols, map.rows, map.cell))
    {
        *cache = Some(MapCells::new(map, &run.geom));
    }
    let cells = cache.as_ref().expect("just filled");
    let layout = RegionLayout::of(map, cells, &run.cfg.priors);
    let objects = if run.cfg.method.uses_objects() {
        objects_by_region(&seg, cells, &layout, &run.geom)
    } else {
        Vec::new()
    };
    let prior_mass = spawn_regions(&run, map, cells, &layout, &objects, &mut commands);
    fill_grid(&mut state.grid, map, cells, &layout, prior_mass, &run.geom);
    if run.cfg.method.uses_objects() {
        let mut es: Vec<(Entity, Mut<Target>)> = targets.iter_mut().collect();
        es.sort_by_key(|(_, t)| t.id);
        panorama_targets(&run, &mut state, &seg, now, &mut es, &mut commands);
    }
    let clock_now = state.clock.now();
    let posterior = &mut state.grid.posterior;
    posterior.updated = posterior.updated.max(clock_now.min(now));
}

/// The segmentation whose time has come, and its panorama's time. The
/// search waits for its first map (it has nothing to search with before;
/// `docs/timing.md` says why it does not start without one): the whole of
/// it, or with `--first-map regions` its label map alone, whose objects
/// then follow as a later map does. Later maps wait for the search's
/// clock.
fn due_segmentation(state: &mut MapState) -> Option<(std::sync::Arc<Segmentation>, RigTime)> {
    let ready = state.pano.pending?;
    if state.progress.done {
        return None;
    }
    let first = state.grid.gaze.is_empty();
    let now = state.clock.now();
    if let Some(early) = state.pano.early.take().filter(|_| first && ready > now) {
        wait_for(state, early);
        let seg = state.pano.segmentation.as_ref()?;
        let at = state.pano.frame.as_ref()?.exposure_start;
        let regions = Segmentation {
            map: seg.map.clone(),
            objects: Vec::new(),
        };
        return Some((std::sync::Arc::new(regions), at));
    }
    if ready > now {
        if !first {
            return None;
        }
        wait_for(state, ready);
    }
    state.pano.pending = None;
    let seg = state.pano.segmentation.clone()?;
    let at = state.pano.frame.as_ref()?.exposure_start;
    Some((seg, at))
}

/// The search waits for its first map until `at`, charged as the map's
/// wait.
fn wait_for(state: &mut MapState, at: RigTime) {
    let now = state.clock.now();
    if at > now {
        state.charge.map_wait_ns += at.since(now).0;
        state.clock.advance_to(at);
    }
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

/// The regions `S_r` of a map with `P(S_r)`, `P(T|S_r)` and `F(S_r, T)`,
/// and the region of each reachable cell.
struct RegionLayout {
    regions: Vec<(saccade_components::Label, Vec<u32>)>,
    p_area: Vec<f64>,
    prior: Vec<f64>,
    f: Vec<f64>,
    region_of_cell: Vec<u32>,
}

impl RegionLayout {
    fn of(map: &LabelMap, cells: &MapCells, priors: &Priors) -> RegionLayout {
        let regions = connected_regions(&map.labels, map.cols, map.rows, &cells.cell_of);
        let n_cells = cells.gaze.len().max(1) as f64;
        let p_area: Vec<f64> = regions
            .iter()
            .map(|(_, cells)| cells.len() as f64 / n_cells)
            .collect();
        let prior: Vec<f64> = regions.iter().map(|(l, _)| priors.get(*l)).collect();
        let f = sampling_probabilities(&p_area, &prior);
        let mut region_of_cell = vec![u32::MAX; cells.gaze.len()];
        for (r, (_, cells)) in regions.iter().enumerate() {
            for &c in cells {
                region_of_cell[c as usize] = r as u32;
            }
        }
        RegionLayout {
            regions,
            p_area,
            prior,
            f,
            region_of_cell,
        }
    }
}

/// A panorama object inside the field: its region, centre, confidence and
/// σ_o.
struct MapObject {
    region: usize,
    centre: Gaze,
    confidence: f64,
    sigma_o: f64,
}

/// The panorama objects whose centre lies on a reachable cell, each in the
/// region under its centre.
fn objects_by_region(
    seg: &Segmentation,
    cells: &MapCells,
    layout: &RegionLayout,
    geom: &RigGeometry,
) -> Vec<MapObject> {
    let map = &seg.map;
    let mut objects = Vec::new();
    for o in &seg.objects {
        let c_px = (o.min + o.max) * 0.5;
        let (col, row) = (
            (c_px.x / map.cell as f64) as usize,
            (c_px.y / map.cell as f64) as usize,
        );
        if col >= map.cols || row >= map.rows {
            continue;
        }
        let cell = cells.cell_of[row * map.cols + col];
        if cell == UNREACHABLE {
            continue;
        }
        objects.push(MapObject {
            region: layout.region_of_cell[cell as usize] as usize,
            centre: geom.wide.wide_to_gaze(c_px),
            confidence: o.confidence,
            sigma_o: object_sigma(o.confidence),
        });
    }
    objects
}

/// The stage-0 allocation: `x_r` per region, split into `x_ro` for its
/// objects and `x_rm` for the rest; spawns the regions and object
/// sub-regions, and returns each reachable cell's share of the particles.
fn spawn_regions(
    run: &MapRun,
    map: &LabelMap,
    cells: &MapCells,
    layout: &RegionLayout,
    objects: &[MapObject],
    commands: &mut Commands,
) -> Vec<f64> {
    let cfg = &run.cfg;
    let n0 = cfg.first_stage.min(cfg.budget) as f64;
    let cell_px = (map.cell * map.cell) as f64;
    let mut prior_mass = vec![0.0; cells.gaze.len()];
    let mut object_rows = Vec::new();
    for (r, (label, region_cells)) in layout.regions.iter().enumerate() {
        let f = layout.f[r];
        let x_r = region_allocation(f, n0);
        let mine: Vec<usize> = (0..objects.len())
            .filter(|&i| objects[i].region == r)
            .collect();
        let s_ro: Vec<f64> = mine
            .iter()
            .map(|&i| sub_region_area(cfg.r, objects[i].sigma_o))
            .collect();
        let s_r = region_cells.len() as f64 * cell_px;
        let (x_ro, x_rm) = object_allocations(x_r, f, s_r, 1.0, &s_ro);
        spread_evenly(&mut prior_mass, region_cells, x_rm);
        let entity = commands
            .spawn(Region {
                index: r as u32,
                label: *label,
                cells: region_cells.clone(),
                p_area: layout.p_area[r],
                prior: layout.prior[r],
                f,
                x_r,
                x_rm,
            })
            .id();
        for (k, &i) in mine.iter().enumerate() {
            object_rows.push((i, entity, x_ro[k]));
        }
    }
    let deg_per_px = 1.0 / run.geom.wide.px_per_deg;
    for (i, parent, x_ro) in object_rows {
        let o = &objects[i];
        let radius_px = cfg.r * o.sigma_o;
        let radius_deg = radius_px * deg_per_px;
        let reach = radius_deg.max(0.07);
        let dims = (map.cols, map.rows, map.cell);
        let inside = disc_cells(
            o.centre,
            reach,
            &run.geom.wide,
            dims,
            &cells.cell_of,
            &cells.gaze,
        );
        spread_evenly(&mut prior_mass, &inside, x_ro);
        commands.spawn(ObjectRegion {
            index: i as u32,
            parent,
            centre: o.centre,
            radius_px,
            radius_deg,
            sigma_o: o.sigma_o,
            confidence: o.confidence,
            x_ro,
        });
    }
    prior_mass
}

/// Fills the sampling grid: the cells' gazes, regions and stage-0 mass,
/// and the coverage posterior's prior, the regions' density
/// `F(S_r, T) / |S_r|` (the stage-0 allocation hands most of a small
/// region's particles to its panorama objects, which are targets already).
fn fill_grid(
    grid: &mut PpmGrid,
    map: &LabelMap,
    cells: &MapCells,
    layout: &RegionLayout,
    prior_mass: Vec<f64>,
    geom: &RigGeometry,
) {
    let mut density = vec![0.0; cells.gaze.len()];
    for (r, (_, region_cells)) in layout.regions.iter().enumerate() {
        for &c in region_cells {
            density[c as usize] = layout.f[r] / region_cells.len() as f64;
        }
    }
    let mut cov = cells.coverage.clone();
    for (&sq, d) in cells.square.iter().zip(density) {
        if sq != UNREACHABLE {
            cov.mass[sq as usize] += d;
        }
    }
    grid.posterior.set_prior(cov);
    grid.gaze = cells.gaze.clone();
    grid.region = layout.region_of_cell.clone();
    grid.prior = prior_mass;
    let deg_per_px = 1.0 / geom.wide.px_per_deg;
    grid.half_cell_deg = 0.5 * map.cell as f64 * deg_per_px;
}

/// Panorama objects as targets, unless one is already known there.
/// Targets no panorama box holds have left their place: one tracked again
/// elsewhere since is joined to its later track, and (with a learned σ)
/// one that could have moved to an unheld box follows it.
fn panorama_targets(
    run: &MapRun,
    state: &mut MapState,
    seg: &Segmentation,
    now: RigTime,
    es: &mut Vec<(Entity, Mut<Target>)>,
    commands: &mut Commands,
) {
    let (geom, learned_sigma) = (&run.geom, run.learned_sigma.0);
    let deg_per_px = 1.0 / geom.wide.px_per_deg;
    let boxes: Vec<GazeBox> = seg
        .objects
        .iter()
        .map(|o| GazeBox::new(geom.wide.wide_to_gaze(o.min), geom.wide.wide_to_gaze(o.max)))
        .collect();
    state.vacated.0 = es
        .iter()
        .filter(|(_, t)| has_left(t, &boxes, now))
        .map(|(_, t)| (t.id, now))
        .collect();
    join_tracks(es, &state.vacated, learned_sigma, commands);
    let in_field: Vec<usize> = (0..boxes.len())
        .filter(|&i| geom.field.contains(boxes[i].centre()))
        .collect();
    let moves = if learned_sigma {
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
        state.log.next_target_id += 1;
        let id = state.log.next_target_id;
        if state.progress.stage == 0 {
            state.log.panorama_targets.push((id, b, o.confidence));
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::stages::segment::segment_panorama;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::segment::{PanoramaObject, SegmentError, Segmenter};
    use saccade_components::{Label, WideCalibration};

    /// A segmenter whose map is road on the left half, grass on the right,
    /// with one panorama object on the road.
    struct Halves;

    impl Segmenter for Halves {
        fn name(&self) -> &str {
            "halves"
        }

        fn segment(&mut self, p: &saccade_components::Frame) -> Result<Segmentation, SegmentError> {
            let (cols, rows) = (p.width as usize / 4, p.height as usize / 4);
            let labels = (0..cols * rows)
                .map(|i| {
                    if i % cols < cols / 2 {
                        Label::Road
                    } else {
                        Label::Grass
                    }
                })
                .collect();
            Ok(Segmentation {
                map: LabelMap {
                    cols,
                    rows,
                    cell: 4,
                    labels,
                },
                objects: vec![PanoramaObject {
                    min: DVec2::new(36.0, 56.0),
                    max: DVec2::new(44.0, 60.0),
                    confidence: 0.8,
                }],
            })
        }
    }

    /// A world on a 160×120 wide camera at 4 px a degree (no distortion)
    /// whose panorama is fresh.
    pub(crate) fn world() -> World {
        let mut world = crate::testing::world(SearchConfig::default());
        world.resource_mut::<RigGeometry>().wide = WideCalibration {
            width: 160,
            height: 120,
            principal_px: [80.0, 60.0],
            axis_gaze: [0.0, 0.0],
            px_per_deg: 4.0,
            k1: 0.0,
            norm_deg: 20.0,
        };
        world.insert_resource(ActiveSegmenter(Box::new(Halves)));
        world.insert_resource(Panorama {
            frame: Some(crate::testing::frame(160, 120, DVec2::ZERO)),
            fresh: true,
            segmentation: None,
            pending: None,
            early: None,
        });
        world
    }

    #[test]
    fn a_panorama_becomes_regions_an_object_and_the_stage_0_allocation() {
        let mut world = world();
        world.run_system_once(segment_panorama).unwrap();
        world.run_system_once(map_panorama).unwrap();
        let mut regions: Vec<Region> = world.query::<&Region>().iter(&world).cloned().collect();
        regions.sort_by_key(|r| r.index);
        assert_eq!(regions.len(), 2);
        // Equal areas: F = P(T|S) share, 0.85 / (0.85 + 0.03) for the road.
        let road = regions.iter().find(|r| r.label == Label::Road).unwrap();
        assert!((road.f - 0.85 / 0.88).abs() < 1e-12, "{}", road.f);
        assert!((road.x_r - 64.0 * road.f).abs() < 1e-9);
        let objects: Vec<ObjectRegion> = world
            .query::<&ObjectRegion>()
            .iter(&world)
            .cloned()
            .collect();
        assert_eq!(objects.len(), 1);
        // x_ro + x_rm = x_r; the grid holds all 64 stage-0 particles.
        assert!((objects[0].x_ro + road.x_rm - road.x_r).abs() < 1e-9);
        let grid = world.resource::<PpmGrid>();
        assert!((grid.prior.iter().sum::<f64>() - 64.0).abs() < 1e-9);
        assert!(!grid.posterior.is_empty());
        // The object is a target found before any gaze, at (−10°, −0.5°).
        let t = world.query::<&Target>().single(&world).unwrap();
        assert!(t.from_panorama && t.observations == 0);
        assert!((t.bbox.centre() - DVec2::new(-10.0, -0.5)).length() < 1e-9);
        assert!(!world.resource::<Panorama>().fresh, "used once");
    }

    #[test]
    fn a_used_panorama_is_not_mapped_again() {
        let mut world = world();
        world.resource_mut::<Panorama>().fresh = false;
        world.run_system_once(segment_panorama).unwrap();
        world.run_system_once(map_panorama).unwrap();
        assert_eq!(world.query::<&Region>().iter(&world).count(), 0);
    }
}
