//! Sample (paper §II-B): stage 0 draws from the PPM's allocation; later
//! stages place the retained particles' children ([`place_children`], the
//! proposal `q`) and draw the rest from the method's exploration source,
//! planned for coverage of the posterior where the method does.

use super::rng::stage_rng;
use crate::coverage::plan_coverage;
use crate::posterior::{COVERAGE_CANDIDATES, DETECTION_PROBABILITY, EDGE_DEG, planning_map};
use crate::ppm::round_allocations;
use crate::sampling::{CdfTable, best_candidate, place_children};
use crate::travel::{free_reach, slack_box, waypoints};
use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemParam;
use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use saccade_components::coverage::CoverageMap;
use saccade_components::search::*;
use saccade_components::{Gaze, GazeBox};

const PURPOSE_SAMPLE: u64 = 1;

/// Places tried for each gaze on the way (the waypoint itself first).
const ROUTE_CANDIDATES: usize = 8;

/// What Sample draws from.
#[derive(SystemParam)]
pub struct SampleFrom<'w, 's> {
    cfg: Res<'w, SearchConfig>,
    policy: Res<'w, SamplerPolicy>,
    geom: Res<'w, RigGeometry>,
    grid: Res<'w, PpmGrid>,
    proposal: Res<'w, Proposal>,
    timing: Option<Res<'w, MirrorTiming>>,
    devices: Query<'w, 's, (&'static Device, &'static DeviceState)>,
    regions: Query<'w, 's, &'static Region>,
    objects: Query<'w, 's, &'static ObjectRegion>,
}

/// Despawns the previous stage's particles and draws this stage's: stage 0
/// from the policy's first source, later stages from the proposal around
/// the retained particles plus the exploration source.
pub fn sample_stage(
    from: SampleFrom,
    mut progress: ResMut<Progress>,
    mut scan: ResMut<ScanCursor>,
    old: Query<Entity, With<Particle>>,
    mut commands: Commands,
) {
    for e in &old {
        commands.entity(e).despawn();
    }
    let Some(n) = stage_size(&from.cfg, &mut progress) else {
        return;
    };
    let (cfg, policy) = (&from.cfg, &from.policy);
    let mut rng = stage_rng(cfg.seed, progress.stage, PURPOSE_SAMPLE);
    let mut drawn: Vec<(Gaze, f64, DVec2, Origin)> = Vec::with_capacity(n);
    if progress.stage > 0 && !from.proposal.components.is_empty() {
        let most = ((n as f64) * policy.proposal_share).floor() as usize;
        let children = place_children(
            &from.proposal.components,
            policy.proportional_children,
            most,
            &mut rng,
        );
        drawn.extend(
            children
                .into_iter()
                .map(|(g, w, s)| (g, w, s, Origin::Proposal)),
        );
    }
    let source = if progress.stage == 0 {
        policy.first
    } else {
        policy.explore
    };
    let rest = n - drawn.len();
    let mut d = Drawing::new(&from, &drawn, &mut scan, &mut rng);
    let fresh = d.draw(source, rest);
    let sigma = DVec2::splat(policy.fixed_sigma.unwrap_or(0.1));
    drawn.extend(fresh.into_iter().map(|(g, origin)| (g, 1.0, sigma, origin)));
    if let Some(timing) = from.timing.as_deref()
        && progress.stage > 0
        && policy.coverage
        && cfg.travel_aware
    {
        let left = cfg.budget.saturating_sub(progress.gazes_used) as usize;
        let cap = saccade_components::limits::STAGE_PARTICLES_MAX as usize;
        let room = left.min(cap).saturating_sub(drawn.len());
        let gazes: Vec<Gaze> = drawn.iter().map(|x| x.0).collect();
        let start = mirror_position(&from.devices);
        let route = d.route(start, &gazes, timing, room, cfg.tour);
        drawn.extend(route.into_iter().map(|g| (g, 1.0, sigma, Origin::Route)));
    }
    for (index, (gaze, weight, sigma, origin)) in drawn.into_iter().enumerate() {
        commands.spawn(Particle {
            gaze: from.geom.field.clamp(gaze),
            weight,
            stage: progress.stage,
            sigma,
            origin,
            index: index as u32,
        });
    }
}

/// Where the mirror is (the tour's start).
fn mirror_position(devices: &Query<(&Device, &DeviceState)>) -> Gaze {
    devices
        .iter()
        .find(|(d, _)| **d == Device::Mirror)
        .and_then(|(_, s)| s.position)
        .unwrap_or(DVec2::ZERO)
}

/// This stage's particle count: the stage's size within what is left of
/// the budget; `None` (and the run done) when nothing is left.
fn stage_size(cfg: &SearchConfig, progress: &mut Progress) -> Option<usize> {
    if progress.done {
        return None;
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
        return None;
    }
    Some(n as usize)
}

/// Everything one stage's draws use: the map, the regions and objects in
/// index order, the gazes chosen so far, the coverage planner's map, the
/// stage's generator.
struct Drawing<'a> {
    grid: &'a PpmGrid,
    geom: &'a RigGeometry,
    regions: Vec<&'a Region>,
    objects: Vec<&'a ObjectRegion>,
    scan: &'a mut ScanCursor,
    chosen: Vec<Gaze>,
    /// The posterior with the gazes chosen so far counted as seen, for
    /// methods that plan for coverage.
    planner: Option<CoverageMap>,
    rng: &'a mut ChaCha8Rng,
}

impl<'a> Drawing<'a> {
    fn new(
        from: &'a SampleFrom,
        drawn: &[(Gaze, f64, DVec2, Origin)],
        scan: &'a mut ScanCursor,
        rng: &'a mut ChaCha8Rng,
    ) -> Drawing<'a> {
        let mut regions: Vec<&Region> = from.regions.iter().collect();
        regions.sort_by_key(|r| r.index);
        let mut objects: Vec<&ObjectRegion> = from.objects.iter().collect();
        objects.sort_by_key(|o| o.index);
        let chosen: Vec<Gaze> = drawn.iter().map(|d| d.0).collect();
        let size = from.geom.optics.footprint(DVec2::ZERO).size();
        let planner = (from.policy.coverage && !from.grid.posterior.is_empty()).then(|| {
            let mut map = planning_map(&from.grid.posterior);
            for g in &chosen {
                count_seen(&mut map, *g, size);
            }
            map
        });
        Drawing {
            grid: &from.grid,
            geom: &from.geom,
            regions,
            objects,
            scan,
            chosen,
            planner,
            rng,
        }
    }

    /// Gazes on the long hops of the tour of `gazes` from `start`, at most
    /// `room`: each the best of [`ROUTE_CANDIDATES`] places near its
    /// waypoint by the unseen mass its frame holds, counted as seen.
    fn route(
        &mut self,
        start: Gaze,
        gazes: &[Gaze],
        timing: &MirrorTiming,
        room: usize,
        tour_search: TourSearch,
    ) -> Vec<Gaze> {
        let cam = saccade_components::CameraTiming {
            fps: 1e9 / timing.frame_period_ns as f64,
            exposure_ms: timing.exposure_ns as f64 * 1e-6,
        };
        let reach = free_reach(&timing.model, &cam);
        let order = crate::steer::schedule(&timing.model, &cam, start, gazes, tour_search);
        let tour: Vec<Gaze> = order.iter().map(|&i| gazes[i]).collect();
        let points = waypoints(start, &tour, reach, room);
        let mut map = match self.planner.take() {
            Some(map) => map,
            None => planning_map(&self.grid.posterior),
        };
        let size = self.frame_size();
        let field = self.geom.field;
        let mut out = Vec::new();
        for p in points {
            let (lo, hi) = slack_box(p, reach);
            let mut best = field.clamp(p);
            let mut most = map.mass_in(GazeBox::from_centre_size(best, size));
            for _ in 1..ROUTE_CANDIDATES {
                let c = field.clamp(DVec2::new(
                    self.rng.random_range(lo.x..=hi.x),
                    self.rng.random_range(lo.y..=hi.y),
                ));
                let m = map.mass_in(GazeBox::from_centre_size(c, size));
                if m > most {
                    (best, most) = (c, m);
                }
            }
            count_seen(&mut map, best, size);
            out.push(best);
        }
        self.planner = Some(map);
        out
    }

    /// The search frame's footprint, degrees.
    fn frame_size(&self) -> DVec2 {
        self.geom.optics.footprint(DVec2::ZERO).size()
    }

    /// `n` gazes from `source`.
    fn draw(&mut self, source: ParticleSource, n: usize) -> Vec<(Gaze, Origin)> {
        match source {
            ParticleSource::Uniform => self.uniform(n),
            ParticleSource::Scan => self.scan(n),
            ParticleSource::Posterior => self.posterior(n),
            ParticleSource::PpmMap => self.ppm_map(n),
            ParticleSource::PpmAllocation => self.allocation(n),
        }
    }

    /// `n` gazes uniform over the field.
    fn uniform(&mut self, n: usize) -> Vec<(Gaze, Origin)> {
        let field = self.geom.field.as_box();
        (0..n)
            .map(|_| {
                let g = DVec2::new(
                    self.rng.random_range(field.min.x..field.max.x),
                    self.rng.random_range(field.min.y..field.max.y),
                );
                (g, Origin::Explore)
            })
            .collect()
    }

    /// The next `n` positions of a boustrophedon scan of frame-sized tiles.
    fn scan(&mut self, n: usize) -> Vec<(Gaze, Origin)> {
        let field = self.geom.field.as_box();
        let step = self.frame_size();
        let cols = (field.size().x / step.x).ceil() as u32;
        let rows = (field.size().y / step.y).ceil() as u32;
        (0..n)
            .map(|_| {
                let k = self.scan.0 % (cols * rows);
                self.scan.0 += 1;
                let (r, c) = (k / cols, k % cols);
                let c = if r % 2 == 1 { cols - 1 - c } else { c };
                let g = field.min + step * (DVec2::new(c as f64, r as f64) + 0.5);
                (g, Origin::Scan)
            })
            .collect()
    }

    /// `n` gazes planned greedily over the posterior (each the best of
    /// `COVERAGE_CANDIDATES` draws by the unseen mass its frame holds).
    fn posterior(&mut self, n: usize) -> Vec<(Gaze, Origin)> {
        let mut post = match self.planner.take() {
            Some(map) => map,
            None => planning_map(&self.grid.posterior),
        };
        let Some(table) = CdfTable::new(&post.mass) else {
            return self.uniform(n);
        };
        let squares = post.clone();
        let size = self.frame_size();
        let rng = &mut *self.rng;
        let gazes = plan_coverage(
            &mut post,
            n,
            COVERAGE_CANDIDATES,
            size,
            EDGE_DEG,
            DETECTION_PROBABILITY,
            || square_draw(&squares, &table, rng),
        );
        self.planner = Some(post);
        gazes.into_iter().map(|g| (g, Origin::Explore)).collect()
    }

    /// `n` gazes from the PPM as a static map, spread by best candidate.
    fn ppm_map(&mut self, n: usize) -> Vec<(Gaze, Origin)> {
        let Some(table) = CdfTable::new(&self.grid.prior) else {
            return self.uniform(n);
        };
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let (grid, rng) = (self.grid, &mut *self.rng);
            let g = best_candidate(|| cell_draw(grid, &table, rng), &self.chosen, 6);
            self.chosen.push(g);
            out.push((g, Origin::Explore));
        }
        out
    }

    /// The stage-0 allocation: `x_ro` per object (at least one each while
    /// particles last) within its sub-region, `x_rm` per region; the rest,
    /// if any, uniform.
    fn allocation(&mut self, n: usize) -> Vec<(Gaze, Origin)> {
        let mut alloc: Vec<f64> = self.objects.iter().map(|o| o.x_ro).collect();
        alloc.extend(self.regions.iter().map(|r| r.x_rm));
        let n_obj = self.objects.len().min(n);
        let mut counts = round_allocations(&alloc, (n - n_obj) as u32);
        for c in counts.iter_mut().take(n_obj) {
            *c += 1;
        }
        let mut out = Vec::with_capacity(n);
        for (k, &count) in counts.iter().enumerate().take(self.objects.len()) {
            for _ in 0..count {
                out.push(self.in_object(k));
            }
        }
        for k in 0..self.regions.len() {
            let count = counts[self.objects.len() + k] as usize;
            if count > 0 && !self.regions[k].cells.is_empty() {
                out.extend(self.in_region(k, count));
            }
        }
        if out.len() < n {
            out.extend(self.uniform(n - out.len()));
        }
        out
    }

    /// A gaze uniform over object `k`'s disc, counted as seen.
    fn in_object(&mut self, k: usize) -> (Gaze, Origin) {
        let o = self.objects[k];
        let phi = self.rng.random_range(0.0..std::f64::consts::TAU);
        let rad = o.radius_deg * self.rng.random::<f64>().sqrt();
        let g = o.centre + DVec2::new(phi.cos(), phi.sin()) * rad;
        self.chosen.push(g);
        let size = self.frame_size();
        if let Some(map) = self.planner.as_mut() {
            count_seen(map, g, size);
        }
        (g, Origin::Object(o.index))
    }

    /// `count` gazes in region `k`'s cells: planned for coverage where the
    /// method does, else spread by best candidate.
    fn in_region(&mut self, k: usize, count: usize) -> Vec<(Gaze, Origin)> {
        let r = self.regions[k];
        let (grid, rng) = (self.grid, &mut *self.rng);
        let mut from_region = || {
            let c = r.cells[rng.random_range(0..r.cells.len())] as usize;
            jitter(grid, c, rng)
        };
        let size = self.geom.optics.footprint(DVec2::ZERO).size();
        if let Some(map) = self.planner.as_mut() {
            let gazes = plan_coverage(
                map,
                count,
                COVERAGE_CANDIDATES,
                size,
                EDGE_DEG,
                DETECTION_PROBABILITY,
                from_region,
            );
            return gazes
                .into_iter()
                .map(|g| (g, Origin::Region(r.index)))
                .collect();
        }
        let mut out = Vec::with_capacity(count);
        for _ in 0..count {
            let g = best_candidate(&mut from_region, &self.chosen, 6);
            self.chosen.push(g);
            out.push((g, Origin::Region(r.index)));
        }
        out
    }
}

/// Counts a frame of `size` at `g` as seen on the planner's map.
fn count_seen(map: &mut CoverageMap, g: Gaze, size: DVec2) {
    map.scale_in(
        GazeBox::from_centre_size(g, size).expanded(-EDGE_DEG),
        1.0 - DETECTION_PROBABILITY,
    );
}

/// A gaze uniformly within a square drawn by mass.
fn square_draw(map: &CoverageMap, table: &CdfTable, rng: &mut ChaCha8Rng) -> Gaze {
    let corner = map.corner(table.sample(rng));
    corner + DVec2::new(rng.random::<f64>(), rng.random::<f64>()) * map.cell
}

fn cell_draw(grid: &PpmGrid, table: &CdfTable, rng: &mut ChaCha8Rng) -> Gaze {
    let c = table.sample(rng);
    jitter(grid, c, rng)
}

/// A gaze uniform over map cell `cell`.
fn jitter(grid: &PpmGrid, cell: usize, rng: &mut ChaCha8Rng) -> Gaze {
    let h = grid.half_cell_deg;
    grid.gaze[cell] + DVec2::new(rng.random_range(-h..=h), rng.random_range(-h..=h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::system::RunSystemOnce;
    use saccade_components::Label;

    /// A world whose map is two regions of four cells each, one object
    /// sub-region, and stage 0 to draw.
    fn stage_0(budget: u32) -> World {
        let mut world = crate::testing::world(SearchConfig {
            budget,
            first_stage: 8,
            ..Default::default()
        });
        let gaze: Vec<Gaze> = (0..8)
            .map(|i| DVec2::new(-7.0 + 2.0 * i as f64, 3.0))
            .collect();
        let mut grid = world.resource_mut::<PpmGrid>();
        grid.gaze = gaze.into();
        grid.prior = vec![1.0; 8];
        grid.half_cell_deg = 0.5;
        let parent = world.spawn_empty().id();
        for (index, (label, cells, x_rm)) in [(Label::Road, 0..4, 4.0), (Label::Grass, 4..8, 2.0)]
            .into_iter()
            .enumerate()
        {
            world.spawn(Region {
                index: index as u32,
                label,
                cells: cells.collect(),
                p_area: 0.5,
                prior: 0.5,
                f: 0.5,
                x_r: x_rm,
                x_rm,
            });
        }
        world.spawn(ObjectRegion {
            index: 0,
            parent,
            centre: DVec2::new(5.0, 5.0),
            radius_px: 10.0,
            radius_deg: 0.3,
            sigma_o: 0.2,
            confidence: 0.8,
            x_ro: 2.0,
        });
        world
    }

    fn drawn(world: &mut World) -> Vec<Particle> {
        let mut ps: Vec<Particle> = world.query::<&Particle>().iter(world).cloned().collect();
        ps.sort_by_key(|p| p.index);
        ps
    }

    #[test]
    fn stage_0_follows_the_allocation_and_repeats_itself() {
        let mut world = stage_0(100);
        world.run_system_once(sample_stage).unwrap();
        let ps = drawn(&mut world);
        assert_eq!(ps.len(), 8, "first_stage");
        // x_ro 2 : x_rm 4 : 2 of 8 draws, the object one at least.
        let count = |o: Origin| ps.iter().filter(|p| p.origin == o).count();
        let (obj, road, grass) = (
            count(Origin::Object(0)),
            count(Origin::Region(0)),
            count(Origin::Region(1)),
        );
        assert_eq!(obj + road + grass, 8);
        assert!(obj >= 1 && road > grass, "{obj} {road} {grass}");
        for p in &ps {
            if p.origin == Origin::Object(0) {
                assert!((p.gaze - DVec2::new(5.0, 5.0)).length() <= 0.3 + 1e-12);
            }
            assert!(saccade_components::FieldOfRegard::default().contains(p.gaze));
        }
        let mut again = stage_0(100);
        again.run_system_once(sample_stage).unwrap();
        assert_eq!(drawn(&mut again), ps, "the same seed draws the same gazes");
    }

    #[test]
    fn a_spent_budget_ends_the_run() {
        let mut world = stage_0(10);
        world.resource_mut::<Progress>().gazes_used = 10;
        world.run_system_once(sample_stage).unwrap();
        assert!(world.resource::<Progress>().done);
        assert!(drawn(&mut world).is_empty());
    }
}
