//! A segment's keyframe, hostile: the state a segment of a long recording
//! starts from ([`crate::recording::keyframe`]) with its numbers replaced
//! by extremes, written into the segment with every CRC right (as a forger
//! would), loaded and replayed. A keyframe whose parts do not fit together
//! must be refused with a line, never restored into a search that then
//! panics.

use super::mutate;
use super::targets::{Corpus, replay_fully};
use crate::recording::keyframe::{KEYFRAME, KEYFRAME_MEDIA, Keyframe};
use crate::recording::segments::{SegmentLimits, segment_path};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use saccade_components::RigDuration;

/// The second segment of the corpus's run ([`super::targets::corpus_run`]) recorded
/// with a segment begun at every stage, and its keyframe as JSON.
pub fn corpus() -> Result<(Vec<u8>, serde_json::Value), String> {
    let path = std::env::temp_dir().join(format!("saccade-fuzz-seg-{}.mcap", std::process::id()));
    let mut setup = super::targets::corpus_run()?;
    let limits = SegmentLimits {
        bytes: 1,
        rig: RigDuration(0),
    };
    let images = crate::recording::ImageMode::All;
    setup.recorder = Some(crate::run::recorder_for(&path, &setup, images, limits)?);
    crate::run::run_search(setup, |_| {})?;
    let second = segment_path(&path, 1);
    let segment = std::fs::read(&second).map_err(|e| e.to_string());
    for i in 0..8 {
        let _ = std::fs::remove_file(segment_path(&path, i));
    }
    let segment = segment?;
    let recording = crate::recording::load::Recording::read(&segment)?;
    let keyframe = recording
        .segment
        .and_then(|s| s.keyframe)
        .ok_or("the second segment has no keyframe")?;
    let value = serde_json::to_value(&*keyframe).map_err(|e| e.to_string())?;
    Ok((segment, value))
}

/// The segment with its keyframe mutated (one to three numbers or values
/// replaced), through the loader and a replay from it.
pub fn keyframe(rng: &mut ChaCha8Rng, c: &Corpus, input: &mut Vec<u8>) {
    let mut v = c.keyframe.clone();
    for _ in 0..rng.random_range(1..=3) {
        mutate::json(rng, &mut v);
    }
    *input = serde_json::to_vec(&v).expect("a value serialises");
    let Ok(k) = serde_json::from_slice::<Keyframe>(input) else {
        return;
    };
    let file = with_keyframe(&c.segment, &k);
    replay_fully(&file);
}

/// `segment` written again with `k` as its keyframe, every CRC right.
pub fn with_keyframe(segment: &[u8], k: &Keyframe) -> Vec<u8> {
    // The corpus's own file, made above: trusted to read.
    let inv = crate::recording::inspect(segment).expect("the corpus reads");
    let mut out = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .profile(crate::recording::PROFILE)
        .create(&mut out)
        .expect("a writer on memory");
    for (name, m) in &inv.metadata {
        w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: m.clone(),
        })
        .expect("metadata writes to memory");
    }
    w.attach(&mcap::Attachment {
        log_time: k.clock.0,
        create_time: k.clock.0,
        name: KEYFRAME.into(),
        media_type: KEYFRAME_MEDIA.into(),
        data: k.encode().into(),
    })
    .expect("an attachment writes to memory");
    for m in mcap::MessageStream::new(segment).expect("the corpus reads") {
        w.write(&m.expect("the corpus reads"))
            .expect("a message writes to memory");
    }
    w.finish().expect("the file closes");
    drop(w);
    out.into_inner()
}
