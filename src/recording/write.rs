//! Writing a run as it goes (DESIGN §8): to an MCAP file, to the live
//! view (`--live`), or both.
//!
//! The Record set's `record_stage` makes each stage's decisions on the
//! search's own JSON channels and its frames on Foxglove's well-known
//! schemas ([`super::images`]), all at rig time, once, and hands them to
//! each output: the file closes the stage's chunks, so a run killed
//! mid-way leaves a file readable up to the last finished stage; the live
//! view offers them to its viewers ([`crate::live`]). Nothing from the
//! host's clock goes in, so the same run gives the same bytes, with
//! viewers or without. The channels and their fields are documented in
//! `docs/recording.md`.

use super::channels::{Chan, live_id};
use super::images::{posterior_image, raw_image, search_annotations, wide_annotations};
use super::messages::{Msg, StageMessages};
use super::recorder::Recorder;
use super::records::{
    FrameRecord, ImageMode, ParticleRow, SegmentationRecord, stage_particles, stage_records,
};
use crate::live::LiveView;
use crate::timing::HostTimes;
use bevy_ecs::prelude::*;
use foxglove::Encode;
use saccade_components::search::{Panorama, PpmGrid, RigGeometry, StageLog, Target};
use saccade_components::{RigClock, RigTime};
use serde::Serialize;
use std::sync::Arc;

/// What a stage's records are made of: the world as the Record set sees
/// it.
#[derive(bevy_ecs::system::SystemParam)]
pub struct StageWorld<'w, 's> {
    clock: Res<'w, RigClock>,
    log: Res<'w, StageLog>,
    pano: Res<'w, Panorama>,
    geom: Res<'w, RigGeometry>,
    grid: Res<'w, PpmGrid>,
    particles: Query<'w, 's, ParticleRow<'static>>,
    targets: Query<'w, 's, &'static Target>,
}

/// Where a stage goes: the file, the live view, either or both.
#[derive(bevy_ecs::system::SystemParam)]
pub struct StageOutputs<'w, 's> {
    recorder: Option<Res<'w, Recorder>>,
    live: Option<Res<'w, LiveView>>,
    /// The sequence number of the last panorama written.
    last_panorama: Local<'s, Option<u64>>,
}

/// One stage to write: its row, the panorama, the map and its particles
/// (index order) and targets (id order).
struct StageView<'a> {
    now: RigTime,
    row: &'a saccade_components::search::StageRow,
    pano: &'a Panorama,
    geom: &'a RigGeometry,
    grid: &'a PpmGrid,
    ps: &'a [ParticleRow<'a>],
    ts: &'a [&'a Target],
}

/// What an output takes of a stage.
struct Takers<'a> {
    /// The file, and which search frames it keeps.
    file: Option<ImageMode>,
    live: Option<&'a LiveView>,
}

impl Takers<'_> {
    /// Who takes a message on `chan`: (the file, the live view).
    fn of(&self, chan: Chan) -> (bool, bool) {
        let live = self.live.is_some_and(|l| l.server.wants(live_id(chan)));
        (self.file.is_some(), live)
    }

    /// Who takes a search frame and its overlay.
    fn of_frame(&self, has_hits: bool) -> (bool, bool) {
        let file = match self.file {
            Some(ImageMode::All) => true,
            Some(ImageMode::Hits) => has_hits,
            Some(ImageMode::None) | None => false,
        };
        let live = self.live.is_some_and(|l| {
            l.takes_frame(has_hits)
                && [Chan::SearchImage, Chan::SearchAnnotations]
                    .iter()
                    .any(|c| l.server.wants(live_id(*c)))
        });
        (file, live)
    }
}

impl StageMessages {
    fn json(&mut self, takers: &Takers, chan: Chan, at: RigTime, v: &impl Serialize) {
        let who = takers.of(chan);
        if who.0 || who.1 {
            let data = serde_json::to_vec(v).expect("records serialise");
            self.decisions.push(Msg::new(chan, at, data, who));
        }
    }

    fn proto<E: Encode>(
        &mut self,
        who: (bool, bool),
        chan: Chan,
        at: RigTime,
        v: impl FnOnce() -> Option<E>,
    ) {
        if !(who.0 || who.1) {
            return;
        }
        if let Some(v) = v() {
            let mut data = Vec::with_capacity(v.encoded_len().unwrap_or(1024));
            v.encode(&mut data).expect("a Vec grows");
            self.images.push(Msg::new(chan, at, data, who));
        }
    }
}

/// Writes this stage to the recording and offers it to the live view.
pub fn record_stage(mut out: StageOutputs, world: StageWorld) {
    let recorder = out.recorder.as_deref().filter(|r| r.is_open());
    if recorder.is_some_and(Recorder::take_repeat) {
        *out.last_panorama = None;
    }
    let live = out.live.as_deref();
    if recorder.is_none() && live.is_none() {
        return;
    }
    let Some(row) = world.log.rows.last() else {
        return;
    };
    let times = recorder
        .map(|r| &r.times)
        .or(live.map(|l| &l.times))
        .expect("an output");
    let ps = stage_particles(row.stage, &world.particles);
    let mut ts: Vec<&Target> = world.targets.iter().collect();
    ts.sort_by_key(|t| t.id);
    let view = StageView {
        now: world.clock.now(),
        row,
        pano: &world.pano,
        geom: &world.geom,
        grid: &world.grid,
        ps: &ps,
        ts: &ts,
    };
    let takers = Takers {
        file: recorder.map(Recorder::images),
        live,
    };
    HostTimes::time(&times.recording_ns, || {
        let msgs = stage_messages(&takers, &view, &mut out.last_panorama);
        if let Some(recorder) = recorder {
            recorder.write_stage(&msgs);
        }
        if let Some(live) = live {
            publish(live, msgs, view.now);
        }
    });
}

/// Makes a stage's messages for the outputs that take them.
fn stage_messages(who: &Takers, v: &StageView, last_panorama: &mut Option<u64>) -> StageMessages {
    let mut m = StageMessages::default();
    let (now, ps, ts) = (v.now, v.ps, v.ts);
    let new_panorama = v
        .pano
        .frame
        .as_ref()
        .filter(|f| *last_panorama != Some(f.sequence));
    if let Some(frame) = new_panorama {
        let at = frame.exposure_start;
        // A frame without its pixels (a replay from recorded detections
        // reads none) is no image; its overlay still is.
        m.proto(who.of(Chan::WideImage), Chan::WideImage, at, || {
            (!frame.rgb.is_empty()).then(|| raw_image(frame, "wide"))
        });
        m.proto(
            who.of(Chan::WideAnnotations),
            Chan::WideAnnotations,
            at,
            || Some(wide_annotations(frame, v.geom, ps, ts)),
        );
    }
    m.proto(who.of(Chan::Ppm), Chan::Ppm, now, || {
        posterior_image(v.grid, now)
    });
    // Search frames in visit order.
    let mut visits: Vec<_> = ps
        .iter()
        .filter_map(|(p, v, o, d)| Some(((*v)?.order, p, (*o)?.frame.as_ref()?, *d)))
        .collect();
    visits.sort_by_key(|(order, ..)| *order);
    for (_, p, frame, d) in visits {
        let hits = d.map(|d| d.0.as_slice()).unwrap_or(&[]);
        let who = who.of_frame(!hits.is_empty());
        let at = frame.exposure_start;
        m.proto(who, Chan::SearchImage, at, || {
            (!frame.rgb.is_empty()).then(|| raw_image(frame, &format!("search/{}", p.index)))
        });
        m.proto(who, Chan::SearchAnnotations, at, || {
            Some(search_annotations(frame, hits))
        });
    }
    if let Some(frame) = new_panorama {
        *last_panorama = Some(frame.sequence);
        let at = frame.exposure_start;
        m.json(who, Chan::Panorama, at, &FrameRecord::of(frame));
        if let Some(seg) = &v.pano.segmentation {
            let record = SegmentationRecord::of(frame, seg);
            m.json(who, Chan::Segmentation, at, &record);
        }
    }
    let records = stage_records(v.row.stage, ps, ts);
    m.json(who, Chan::Particles, now, &records.particles);
    m.json(who, Chan::Mirror, now, &records.mirror);
    m.json(who, Chan::Detections, now, &records.detections);
    m.json(who, Chan::Targets, now, &records.targets);
    m.json(who, Chan::Stage, now, v.row);
    m
}

/// Offers a stage's messages to the live view's viewers, then the rig
/// clock's time.
fn publish(live: &LiveView, msgs: StageMessages, now: RigTime) {
    for m in msgs
        .images
        .into_iter()
        .chain(msgs.decisions)
        .filter(|m| m.live)
    {
        live.server
            .publish(live_id(m.chan), m.at.0, Arc::new(m.data));
    }
    live.server.time(now.0);
}
