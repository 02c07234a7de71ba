//! What the fuzzer feeds, and where: every boundary where input enters
//! saccade, each driven the way the program drives it.
//!
//! The corpus is made here, so a run needs no files: a short recording on
//! a small rig (64×64 search frames, so a replay takes milliseconds), a
//! generated scene of each preset, and the default rig file.

use super::mutate;
use crate::devices::protocol::{Parsed, Parser, Reply, Request};
use crate::devices::serial_mirror::Link;
use crate::devices::{Controller, ControllerConfig, ControllerFaults, LinkPolicy, SerialMirror};
use crate::models::onnx::decode::{Keep, Layout, Letterbox};
use crate::models::onnx::outputs::{Outputs, Values};
use crate::recording::load::Recording;
use crate::run::replay::{ReplayFrom, ReplayOptions, replay};
use crate::sim::{Knobs, Preset, SceneRenderer, generate};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use saccade_components::calibration::MirrorDac;
use saccade_components::search::SearchConfig;
use saccade_components::{Gaze, Mirror, MirrorModel, RigTime, SearchOptics, WideCalibration};
use std::collections::BTreeMap;
use std::io;
use std::sync::Mutex;
use std::time::Duration;

/// The valid inputs the mutators start from.
pub struct Corpus {
    /// A saccade recording of two stages on the small rig, every frame kept.
    pub recording: Vec<u8>,
    /// Its metadata, to write it again with other metadata.
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub scenes: Vec<String>,
    pub rig: String,
    /// A later segment of such a run, and its keyframe as JSON
    /// ([`super::keyframe::corpus`] makes them).
    pub segment: Vec<u8>,
    pub keyframe: serde_json::Value,
}

/// The small rig: a 64×64 search camera with a frame's span near the
/// paper's, a 480×400 wide camera.
pub fn small_rig() -> (WideCalibration, SearchOptics) {
    let wide = WideCalibration {
        width: 480,
        height: 400,
        principal_px: [240.0, 200.0],
        px_per_deg: 12.0,
        ..Default::default()
    };
    let optics = SearchOptics {
        width: 64,
        height: 64,
        alpha_deg_per_px: 0.028,
    };
    (wide, optics)
}

/// The corpus's run: the indoor scene cut to ±6° on the small rig, 24
/// gazes in two stages.
pub fn corpus_run() -> Result<crate::run::RunSetup, String> {
    let mut scene = generate(Preset::PaperIndoor, 3, &Knobs::default())?;
    scene.field.h = [-6.0, 6.0];
    scene.field.v = [-6.0, 6.0];
    let (wide, optics) = small_rig();
    let renderer = std::sync::Arc::new(SceneRenderer::new(scene, wide, optics));
    let config = SearchConfig {
        budget: 24,
        first_stage: 16,
        stage_size: 8,
        ..Default::default()
    };
    Ok(crate::run::RunSetup::on(renderer, config))
}

impl Corpus {
    pub fn build() -> Result<Corpus, String> {
        let path = std::env::temp_dir().join(format!("saccade-fuzz-{}.mcap", std::process::id()));
        let mut setup = corpus_run()?;
        setup.recorder = Some(crate::run::recorder_for(
            &path,
            &setup,
            crate::recording::ImageMode::All,
            Default::default(),
        )?);
        crate::run::run_search(setup, |_| {})?;
        let recording = std::fs::read(&path).map_err(|e| e.to_string())?;
        let _ = std::fs::remove_file(&path);
        let metadata = crate::recording::inspect(&recording)?.metadata;
        let scenes = [(Preset::PaperOutdoor, 1), (Preset::PaperIndoor, 2)]
            .into_iter()
            .map(|(p, s)| {
                generate(p, s, &Knobs::default()).map(|x| crate::sim::scene_file::scene_to_toml(&x))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let rig = toml::to_string(&crate::devices::rig_file::RigFile::default())
            .map_err(|e| e.to_string())?;
        Ok(Corpus {
            recording,
            metadata,
            scenes,
            rig,
            segment: Vec::new(),
            keyframe: serde_json::Value::Null,
        })
    }

    /// The recording written again with `metadata` instead of its own.
    fn with_metadata(&self, metadata: &BTreeMap<String, BTreeMap<String, String>>) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .profile(crate::recording::PROFILE)
            .create(&mut out)
            .expect("a writer on memory");
        for (name, m) in metadata {
            w.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: m.clone(),
            })
            .expect("metadata writes to memory");
        }
        // The corpus's own file, made above: trusted to read.
        for m in mcap::MessageStream::new(&self.recording).expect("the corpus reads") {
            w.write(&m.expect("the corpus reads"))
                .expect("a message writes to memory");
        }
        w.finish().expect("the file closes");
        drop(w);
        out.into_inner()
    }
}

/// A replay as `saccade replay --verify --without-scene` runs it, from the
/// frames and from the recorded detections.
pub fn replay_fully(bytes: &[u8]) {
    let Ok(recording) = Recording::read(bytes) else {
        return;
    };
    let recording = std::sync::Arc::new(recording);
    for from in [ReplayFrom::Acquire, ReplayFrom::Detect] {
        let options = ReplayOptions {
            from,
            verify: true,
            without_scene: true,
            ..Default::default()
        };
        let _ = replay(recording.clone(), &options, |_| {});
    }
}

/// A mutated MCAP file (the recording, or raw bytes) through `inspect`
/// and the replay loader, with and without its images; one in five that
/// still loads is replayed.
pub fn mcap_file(rng: &mut ChaCha8Rng, c: &Corpus, input: &mut Vec<u8>) {
    *input = c.recording.clone();
    mutate::mcap(rng, input);
    let _ = crate::recording::inspect(input);
    // As a replay from recorded detections reads it: image chunks left out
    // by the summary's word.
    let _ = Recording::read_with(input, false);
    if Recording::read(input).is_ok() && rng.random_bool(0.2) {
        replay_fully(input);
    }
}

/// The recording with bits flipped inside a chunk's compressed records,
/// every CRC kept: `inspect` and the loader, lean or whole, must find it
/// corrupt, or the case fails.
pub fn mcap_crc(rng: &mut ChaCha8Rng, c: &Corpus, input: &mut Vec<u8>) {
    *input = c.recording.clone();
    let Some(chunk) = mutate::chunk_bits(rng, input) else {
        return;
    };
    let inv = crate::recording::inspect(input).expect("the magic is untouched");
    assert!(
        inv.is_corrupt(),
        "chunk {chunk} flipped, and inspect finds it whole"
    );
    for pixels in [false, true] {
        if let Ok(r) = Recording::read_with(input, pixels) {
            assert!(
                r.is_corrupt(),
                "chunk {chunk} flipped, and the loader finds it whole"
            );
        }
    }
}

/// The recording with one metadata value mutated (the recorded config,
/// rig, scene or models), loaded and replayed.
pub fn replay_metadata(rng: &mut ChaCha8Rng, c: &Corpus, input: &mut Vec<u8>) {
    let mut meta = c.metadata.clone();
    let run = meta
        .entry(crate::recording::RUN_METADATA.into())
        .or_default();
    let keys: Vec<String> = run.keys().cloned().collect();
    let key = &keys[rng.random_range(0..keys.len())];
    let value = run.get_mut(key).expect("a key of the map");
    match key.as_str() {
        "detector" | "segmenter" => {
            *value = mutate::MODEL_SPECS[rng.random_range(0..mutate::MODEL_SPECS.len())].into()
        }
        "scene" => *value = mutate::toml(rng, value),
        _ => match serde_json::from_str::<serde_json::Value>(value) {
            Ok(mut v) => {
                for _ in 0..rng.random_range(1..=3) {
                    mutate::json(rng, &mut v);
                }
                *value = v.to_string();
            }
            Err(_) => *value = "x".into(),
        },
    }
    *input = c.with_metadata(&meta);
    replay_fully(input);
}

/// A mutated scene file through the scene checks; a scene that passes is
/// followed in time, and one in ten is painted and rendered on the small
/// rig.
pub fn scene_file(rng: &mut ChaCha8Rng, c: &Corpus, input: &mut Vec<u8>) {
    let pick = rng.random_range(0..c.scenes.len());
    let text = mutate::toml(rng, &c.scenes[pick]);
    *input = text.clone().into_bytes();
    let Ok(scene) = crate::sim::scene_file::parse_scene(&text) else {
        return;
    };
    for t in [0.0, 1.0, 1e6] {
        let _ = crate::sim::truth_at(&scene, t);
    }
    let (wide, optics) = small_rig();
    if saccade_components::rig::check_world(&scene.field, &wide, &optics).is_ok()
        && rng.random_bool(0.1)
    {
        let r = SceneRenderer::new(scene, wide, optics);
        let g = Gaze::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
        let t = RigTime::from_secs_f64(0.5);
        let _ = r.render_search(
            &saccade_components::MirrorMove::still(g, t),
            t,
            optics_exposure(),
            0,
        );
        let _ = r.render_wide(t, optics_exposure(), 0);
    }
}

fn optics_exposure() -> saccade_components::RigDuration {
    saccade_components::CameraTiming::SEARCH.exposure()
}

/// A mutated rig file through the rig checks; one in twenty that passes
/// with simulated devices paints a scene on its cameras.
pub fn rig_file(rng: &mut ChaCha8Rng, c: &Corpus, input: &mut Vec<u8>) {
    let text = mutate::toml(rng, &c.rig);
    *input = text.clone().into_bytes();
    let Ok(rig) = toml::from_str::<crate::devices::rig_file::RigFile>(&text) else {
        return;
    };
    if !rig.problems().is_empty() || !rng.random_bool(0.05) {
        return;
    }
    let Ok(mut scene) = generate(Preset::PaperIndoor, 1, &Knobs::default()) else {
        return;
    };
    scene.field = rig.mirror.limits;
    let r = SceneRenderer::new(scene, rig.wide_calibration.clone(), rig.search_optics);
    let t = RigTime::ZERO;
    let _ = r.render_search(
        &saccade_components::MirrorMove::still(Gaze::ZERO, t),
        t,
        optics_exposure(),
        0,
    );
}

/// A float of the kinds a broken model gives: NaN, infinities, huge.
fn wild_f32(rng: &mut ChaCha8Rng) -> f32 {
    match rng.random_range(0..8) {
        0 => f32::NAN,
        1 => f32::INFINITY,
        2 => f32::NEG_INFINITY,
        3 => f32::MAX,
        4 => -1e30,
        _ => rng.random_range(-300.0..300.0),
    }
}

fn wild_dim(rng: &mut ChaCha8Rng) -> i64 {
    match rng.random_range(0..6) {
        0 => -1,
        1 => 0,
        2 => i64::MAX,
        3 => 1 << 33,
        _ => rng.random_range(1..12),
    }
}

/// Output tensors of wild shapes and values through each layout's decoder
/// and the step that makes detections of them; the panorama and
/// segmenter decoders on wild logits.
pub fn onnx_outputs(rng: &mut ChaCha8Rng, _: &Corpus, input: &mut Vec<u8>) {
    let names = [
        "boxes",
        "scores",
        "log_var",
        "num_predictions",
        "pred_boxes",
        "pred_scores",
        "pred_classes",
        "out",
    ];
    let mut outputs = Outputs::default();
    input.clear();
    for _ in 0..rng.random_range(0..6) {
        let name = names[rng.random_range(0..names.len())];
        let shape: Vec<i64> = (0..rng.random_range(0..4)).map(|_| wild_dim(rng)).collect();
        let len = rng.random_range(0..200);
        let values = if rng.random_bool(0.8) {
            Values::F32((0..len).map(|_| wild_f32(rng)).collect())
        } else {
            Values::I64(
                (0..len)
                    .map(|_| mutate::INTERESTING[rng.random_range(0..22)] as i64)
                    .collect(),
            )
        };
        input.extend(name.as_bytes());
        outputs.push(name, shape, values);
    }
    let layout = [
        Layout::YoloV8,
        Layout::YoloNasBatch,
        Layout::YoloNasFlat,
        Layout::Gaussian,
    ][rng.random_range(0..4)];
    let n = rng.random_range(0..4);
    if let Ok(per_frame) = crate::models::onnx::outputs::candidates(layout, &outputs, n) {
        let keep = Keep {
            classes: vec![rng.random_range(0..3)],
            min_score: rng.random_range(0.0..1.0),
            nms_iou: rng.random_range(0.0..1.0),
        };
        let fit = Letterbox::fit(rng.random_range(0..300), rng.random_range(0..300), 224, 224);
        for c in per_frame {
            let dets = crate::models::onnx::decode::finish(c, &keep, &fit, (224, 224));
            let _ = dets.iter().filter(|d| d.is_valid()).count();
        }
    }
    let (rows, cols) = (rng.random_range(0..8), rng.random_range(0..8));
    let raw: Vec<f32> = (0..5 * rows * cols).map(|_| wild_f32(rng)).collect();
    let objects = crate::models::onnx::panorama::decode_objects(&raw, rows, cols, 0.05, 0.5);
    let _ = objects.iter().filter(|o| o.is_valid()).count();
}

/// A live viewer's ops, valid ones mutated (ids and channels at the
/// extremes, fields dropped, bytes flipped) and hundreds of
/// subscriptions, into the op parser and a viewer's subscriptions.
pub fn live_viewer(rng: &mut ChaCha8Rng, _: &Corpus, input: &mut Vec<u8>) {
    input.clear();
    let mut messages = Vec::new();
    for _ in 0..rng.random_range(1..8) {
        let n = rng.random_range(0..300u32);
        let ids: Vec<u64> = (0..n)
            .map(|_| rng.random_range(0..u64::from(u32::MAX) + 2))
            .collect();
        let mut op = if rng.random_bool(0.7) {
            let subs: Vec<_> = ids
                .iter()
                .map(|&id| serde_json::json!({"id": id, "channelId": id % 16}))
                .collect();
            serde_json::json!({"op": "subscribe", "subscriptions": subs})
        } else {
            serde_json::json!({"op": "unsubscribe", "subscriptionIds": ids})
        };
        if rng.random_bool(0.5) {
            mutate::json(rng, &mut op);
        }
        let mut bytes = serde_json::to_vec(&op).expect("JSON serialises");
        if rng.random_bool(0.3) {
            mutate::bytes(rng, &mut bytes);
        }
        input.extend(&bytes);
        input.push(b'\n');
        messages.push(bytes);
    }
    crate::live::viewer_ops(&messages);
}

/// Random and mutated frames into the controller's parser and state
/// machine, and into the host's reply decoder.
pub fn protocol(rng: &mut ChaCha8Rng, _: &Corpus, input: &mut Vec<u8>) {
    let config = ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default())
        .expect("the paper's rig");
    let faults = ControllerFaults {
        drop_every: rng.random_bool(0.2).then(|| rng.random_range(0..4)),
        corrupt_every: rng.random_bool(0.2).then(|| rng.random_range(0..4)),
        silent_after: None,
        fault_at_move: rng.random_bool(0.2).then(|| rng.random_range(0..4)),
    };
    let mut controller = Controller::new(config, faults);
    input.clear();
    for seq in 0..rng.random_range(1..20u8) {
        let req = match rng.random_range(0..5) {
            0 => Request::Hello {
                session: rng.random(),
            },
            1 => Request::Move {
                codes: [rng.random(), rng.random()],
            },
            2 => Request::Trigger {
                delay_us: rng.random(),
            },
            3 => Request::Status,
            _ => Request::ClearFault,
        };
        let mut bytes = req.encode(seq);
        if rng.random_bool(0.5) {
            mutate::bytes(rng, &mut bytes);
        }
        input.extend(&bytes);
        let out = controller.feed(&bytes);
        let mut p = Parser::default();
        p.push(&out);
        while let Some(Parsed::Frame(f)) = p.next_frame() {
            let _ = Reply::decode(f.kind, &f.payload);
        }
    }
    let mut p = Parser::default();
    p.push(input);
    while let Some(parsed) = p.next_frame() {
        if let Parsed::Frame(f) = parsed {
            let _ = Reply::decode(f.kind, &f.payload);
        }
    }
}

/// A link to a real controller whose replies are sometimes changed into
/// impossible ones (re-framed with a good CRC, so they must be judged on
/// their content), for the host driver.
struct HostileLink(Mutex<HostileState>);

struct HostileState {
    controller: Controller,
    rng: ChaCha8Rng,
    out: std::collections::VecDeque<u8>,
    chance: f64,
}

impl io::Read for HostileLink {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let s = self.0.get_mut().expect("not poisoned");
        if s.out.is_empty() {
            return Err(io::ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(s.out.len());
        for (b, x) in buf.iter_mut().zip(s.out.drain(..n)) {
            *b = x;
        }
        Ok(n)
    }
}

impl io::Write for HostileLink {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        let s = self.0.get_mut().expect("not poisoned");
        let replies = s.controller.feed(bytes);
        let mut p = Parser::default();
        p.push(&replies);
        while let Some(Parsed::Frame(f)) = p.next_frame() {
            let Some(mut reply) = Reply::decode(f.kind, &f.payload) else {
                continue;
            };
            if s.rng.random_bool(s.chance) {
                reply = impossible(&mut s.rng, reply);
            }
            s.out.extend(reply.encode(f.seq));
        }
        Ok(bytes.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Link for HostileLink {
    fn set_read_timeout(&mut self, _: Duration) -> io::Result<()> {
        Ok(())
    }
}

/// A reply with one field set to what no controller can mean.
fn impossible(rng: &mut ChaCha8Rng, mut reply: Reply) -> Reply {
    let wild16 = |rng: &mut ChaCha8Rng| mutate::INTERESTING[rng.random_range(0..22)] as u16;
    let wild32 = |rng: &mut ChaCha8Rng| mutate::INTERESTING[rng.random_range(0..22)] as u32;
    match &mut reply {
        Reply::Info {
            version,
            dac_bits,
            step_codes,
            step_us,
            settle_us,
            limits,
            session,
        } => match rng.random_range(0..6) {
            0 => *step_codes = 0,
            1 => (*step_us, *settle_us) = (wild16(rng), wild16(rng)),
            2 => limits[rng.random_range(0..4)] = wild16(rng),
            3 => *session ^= 1,
            4 => (*version, *dac_bits) = (1, rng.random()),
            _ => return Reply::Ok,
        },
        Reply::Moved { codes, duration_us } => match rng.random_range(0..3) {
            0 => *duration_us = wild32(rng),
            1 => codes[0] = wild16(rng),
            _ => return Reply::Triggered { count: 1 },
        },
        Reply::Status { codes, .. } => *codes = [wild16(rng), wild16(rng)],
        _ => {}
    }
    reply
}

/// The host driver connecting to, and moving, a controller whose replies
/// are sometimes impossible: every one must be an error, never a panic,
/// a hang or a move the ramp cannot make.
pub fn mirror_host(rng: &mut ChaCha8Rng, _: &Corpus, input: &mut Vec<u8>) {
    let config = ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default())
        .expect("the paper's rig");
    let seed: u64 = rng.random();
    input.clear();
    input.extend(seed.to_le_bytes());
    let link = HostileLink(Mutex::new(HostileState {
        controller: Controller::new(config, ControllerFaults::default()),
        rng: rand::SeedableRng::seed_from_u64(seed),
        out: Default::default(),
        chance: rng.random_range(0.0..0.5),
    }));
    let policy = LinkPolicy {
        timeout: Duration::from_millis(1),
        attempts: 2,
        hello_patience: Duration::ZERO,
    };
    let Ok(mut mirror) = SerialMirror::connect(Box::new(link), MirrorDac::default(), policy) else {
        return;
    };
    let mut t = RigTime::ZERO;
    for _ in 0..8 {
        let g = Gaze::new(rng.random_range(-25.0..25.0), rng.random_range(-25.0..25.0));
        if let Ok(m) = mirror.move_to(g, t) {
            let longest = mirror.model().move_duration(m.from, m.to);
            assert!(
                m.settled.0 - m.start.0 <= 2 * longest.0 + 2_000_000,
                "a move the ramp cannot make was accepted: {m:?}"
            );
            t = m.settled;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn hostile(chance: f64, seed: u64) -> Box<HostileLink> {
        let config = ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default())
            .expect("the paper's rig");
        Box::new(HostileLink(Mutex::new(HostileState {
            controller: Controller::new(config, ControllerFaults::default()),
            rng: ChaCha8Rng::seed_from_u64(seed),
            out: Default::default(),
            chance,
        })))
    }

    fn policy() -> LinkPolicy {
        LinkPolicy {
            timeout: Duration::from_millis(1),
            attempts: 2,
            hello_patience: Duration::ZERO,
        }
    }

    #[test]
    fn the_host_target_moves_when_no_reply_is_changed() {
        let mut m = SerialMirror::connect(hostile(0.0, 1), MirrorDac::default(), policy()).unwrap();
        for i in 0..8 {
            m.move_to(Gaze::new(i as f64, -(i as f64)), RigTime::ZERO)
                .unwrap();
        }
    }
}
