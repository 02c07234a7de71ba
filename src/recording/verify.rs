//! Comparing a replayed stage with the recorded one, bit for bit: each
//! channel's JSON against the file's, field by field, and the first
//! difference named by stage, channel, item and field.

use super::load::RecordedStage;
use super::records::{
    DetectionRecord, MirrorRecord, ParticleRecord, StageRecords, Stamped, TargetRecord, topic,
};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

/// The first difference between a stage's recorded and replayed records.
pub fn compare_stage(
    stage: u32,
    recorded: &RecordedStage,
    replayed: &StageRecords,
    row: &saccade_components::search::StageRow,
) -> Option<String> {
    compare_channels(stage, recorded, replayed, row, &ALL_CHANNELS)
}

/// The channels of a stage's records, in the order they are written and
/// compared.
pub const ALL_CHANNELS: [&str; 5] = [
    topic::PARTICLES,
    topic::MIRROR,
    topic::DETECTIONS,
    topic::TARGETS,
    topic::STAGE,
];

/// The search's decisions, in the order they are compared: made before
/// Detect (what it sampled, where it pointed the mirror) and after (its
/// targets and its row).
pub const DECISIONS: [&str; 4] = [
    topic::PARTICLES,
    topic::MIRROR,
    topic::TARGETS,
    topic::STAGE,
];

/// The first difference on `only` of a stage's channels.
pub fn compare_channels(
    stage: u32,
    recorded: &RecordedStage,
    replayed: &StageRecords,
    row: &saccade_components::search::StageRow,
    only: &[&str],
) -> Option<String> {
    for &channel in only {
        let (bytes, mine) = match channel {
            topic::PARTICLES => (&recorded.particles, to_json(&replayed.particles)),
            topic::MIRROR => (&recorded.mirror, to_json(&replayed.mirror)),
            topic::DETECTIONS => (&recorded.detections, to_json(&replayed.detections)),
            topic::TARGETS => (&recorded.targets, to_json(&replayed.targets)),
            _ => (&recorded.stage, to_json(row)),
        };
        // The writer wrote these very bytes if nothing differs: the field
        // by field walk below is for finding what does.
        if bytes.as_deref() == Some(mine.as_slice()) {
            continue;
        }
        // A file of an earlier version writes some fields otherwise (a
        // null for what is absent, the particles' origin as serde tags
        // it): read as records and written again, they are this version's
        // bytes if nothing differs.
        let again = bytes.as_deref().and_then(|b| written_again(channel, b));
        if again.as_deref() == Some(mine.as_slice()) {
            continue;
        }
        let theirs = again.as_deref().or(bytes.as_deref()).unwrap_or(b"null");
        let mut mine: Value = serde_json::from_slice(&mine).expect("records read back");
        let mut theirs: Value = match serde_json::from_slice(theirs) {
            Ok(v) => v,
            Err(e) => {
                return Some(format!(
                    "stage {stage}, {channel}: the record does not parse: {e}"
                ));
            }
        };
        if channel == topic::STAGE {
            // Recall is a score against ground truth, not a decision.
            for v in [&mut theirs, &mut mine] {
                if let Some(o) = v.as_object_mut() {
                    o.remove("recall");
                }
            }
        }
        if let Some((path, a, b)) = first_difference(&theirs, &mine, String::new()) {
            let item = describe_item(channel, &theirs, &path);
            return Some(format!(
                "stage {stage}, {channel}{item}, field `{path}`: recorded {a}, replayed {b}"
            ));
        }
    }
    None
}

/// A record as the writer writes it.
fn to_json(v: &impl Serialize) -> Vec<u8> {
    serde_json::to_vec(v).expect("records serialise")
}

/// A channel's recorded bytes read as its records and written as this
/// version writes them; none if they do not read.
fn written_again(channel: &str, bytes: &[u8]) -> Option<Vec<u8>> {
    fn again<T: Serialize + DeserializeOwned>(bytes: &[u8]) -> Option<Vec<u8>> {
        serde_json::from_slice::<T>(bytes).ok().map(|v| to_json(&v))
    }
    match channel {
        topic::PARTICLES => again::<Stamped<ParticleRecord>>(bytes),
        topic::MIRROR => again::<Stamped<MirrorRecord>>(bytes),
        topic::DETECTIONS => again::<Stamped<DetectionRecord>>(bytes),
        topic::TARGETS => again::<Stamped<TargetRecord>>(bytes),
        _ => again::<saccade_components::search::StageRow>(bytes),
    }
}

/// Names the item a path points into: the particle, command, detection or
/// target by its own index or id.
fn describe_item(channel: &str, recorded: &Value, path: &str) -> String {
    let Some(rest) = path.strip_prefix("items[") else {
        return String::new();
    };
    let Some(i) = rest.split(']').next().and_then(|n| n.parse::<usize>().ok()) else {
        return String::new();
    };
    let item = &recorded["items"][i];
    let index = &item["index"];
    match channel {
        topic::PARTICLES => format!(" particle {index}"),
        topic::MIRROR => format!(" command {} (particle {index})", item["order"]),
        topic::DETECTIONS => format!(" detection {i} (particle {index})"),
        topic::TARGETS => format!(" target {}", item["id"]),
        _ => String::new(),
    }
}

/// The first place two JSON values differ: its path and both values.
pub fn first_difference(a: &Value, b: &Value, path: String) -> Option<(String, String, String)> {
    let join = |key: &str| {
        if path.is_empty() {
            key.to_string()
        } else {
            format!("{path}.{key}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, join(k)) {
                            return Some(d);
                        }
                    }
                    None => return Some((join(k), va.to_string(), "nothing".into())),
                }
            }
            y.iter()
                .find(|(k, _)| !x.contains_key(*k))
                .map(|(k, vb)| (join(k), "nothing".into(), vb.to_string()))
        }
        (Value::Array(x), Value::Array(y)) => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                if let Some(d) = first_difference(va, vb, format!("{path}[{i}]")) {
                    return Some(d);
                }
            }
            (x.len() != y.len()).then(|| {
                (
                    path.clone(),
                    format!("{} entries", x.len()),
                    format!("{} entries", y.len()),
                )
            })
        }
        _ => (a != b).then(|| (path, a.to_string(), b.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_first_difference_is_found_with_its_path() {
        let a =
            json!({"stage": 1, "items": [{"index": 4, "score": 0.5}, {"index": 7, "score": 0.25}]});
        let mut b = a.clone();
        b["items"][1]["score"] = json!(0.25000000000000006);
        let (path, x, y) = first_difference(&a, &b, String::new()).unwrap();
        assert_eq!(path, "items[1].score");
        assert_eq!((x.as_str(), y.as_str()), ("0.25", "0.25000000000000006"));
        assert_eq!(describe_item(topic::PARTICLES, &a, &path), " particle 7");
        assert!(first_difference(&a, &a.clone(), String::new()).is_none());
        b["items"].as_array_mut().unwrap().pop();
        let (path, x, y) = first_difference(&a, &b, String::new()).unwrap();
        assert_eq!(
            (path.as_str(), x.as_str(), y.as_str()),
            ("items", "2 entries", "1 entries")
        );
    }

    #[test]
    fn a_float_survives_the_text_round_trip_exactly() {
        for x in [
            0.1f64,
            1.0 / 3.0,
            2.2250738585072014e-308,
            1e300 / 7.0,
            0.8123456789012345,
        ] {
            let v: Value = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
            assert_eq!(v.as_f64().unwrap().to_bits(), x.to_bits());
        }
    }
}
