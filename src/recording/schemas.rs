//! JSON schemas of the search's own channels, written into every recording
//! so that any MCAP tool can read them (DESIGN §8). `docs/recording.md`
//! describes the same fields in prose.
//!
//! They keep to the part of JSON Schema that Foxglove's schema reader
//! takes (it drops a channel whose schema it cannot read): every property
//! has one `type`, nothing is `null`, no `$ref` or `$defs`, no `oneOf`. So
//! the pair and the frame header are written out where they are used, and
//! a field that can be absent is left out rather than null. They stay
//! valid draft 2020-12 schemas, which `scripts/read_recording.py`
//! validates every message against.

/// The JSON schema (draft 2020-12) of one of our message types.
pub fn json_schema(name: &str) -> String {
    let items = match name {
        "saccade.Particles" => PARTICLE,
        "saccade.MirrorCommands" => MIRROR,
        "saccade.Detections" => DETECTION,
        "saccade.Targets" => TARGET,
        "saccade.Stage" => return stamp(name, STAGE),
        "saccade.Panorama" => return stamp(name, FRAME),
        "saccade.Segmentation" => return stamp(name, SEGMENTATION),
        _ => panic!("no schema named {name}"),
    };
    stamp(
        name,
        &format!(
            r##"{{"type":"object","required":["stage","items"],"properties":{{"stage":{{"type":"integer","minimum":0}},"items":{{"type":"array","items":{items}}}}}}}"##
        ),
    )
}

/// Adds the dialect and the title to an object schema, and writes the
/// pair and the frame header out where they are named (`PAIR_REF`,
/// `FRAME_REF`).
fn stamp(name: &str, body: &str) -> String {
    let frame = &FRAME[1..FRAME.len() - 1];
    let body = body
        .replace(PAIR_REF, &PAIR[1..PAIR.len() - 1])
        .replace(FRAME_REF, frame);
    format!(
        r##"{{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"{name}",{}"##,
        &body[1..]
    )
}

/// Where a schema below takes the pair's keywords, and the frame header's.
const PAIR_REF: &str = r##""$ref":"#/$defs/pair""##;
const FRAME_REF: &str = r##""$ref":"#/$defs/frame""##;

const FRAME: &str = concat!(
    r##"{"type":"object","required":["sequence","exposure_start_ns","exposure_ns","gaze","width","height"],"properties":{"##,
    r##""sequence":{"type":"integer","description":"the camera's frame counter"},"##,
    r##""exposure_start_ns":{"type":"integer","description":"start of the exposure, rig ns; the image message's log time"},"##,
    r##""exposure_ns":{"type":"integer"},"##,
    r##""gaze":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2,"description":"search frames: the mirror's gaze at the start of the exposure; panoramas: the optical axis, degrees"},"##,
    r##""width":{"type":"integer"},"height":{"type":"integer"},"##,
    r##""device_time_ns":{"type":"integer","description":"real cameras: the camera's own timestamp, ns on its clock; exposure_start_ns is it mapped onto the rig clock"}}}"##
);

const PAIR: &str = r##"{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2}"##;

const PARTICLE: &str = concat!(
    r##"{"type":"object","required":["index","gaze","weight","sigma","origin"],"properties":{"##,
    r##""index":{"type":"integer","description":"order of drawing within the stage"},"##,
    r##""gaze":{"$ref":"#/$defs/pair","description":"gaze, degrees (horizontal, vertical)"},"##,
    r##""weight":{"type":"number","description":"particle weight w_k"},"##,
    r##""sigma":{"$ref":"#/$defs/pair","description":"spread of its children, degrees per axis"},"##,
    r##""origin":{"type":"string","description":"what drew it: Proposal, Explore, Route, Scan, Region or Object"},"##,
    r##""part":{"type":"integer","description":"the region's (origin Region) or object's (origin Object) index in the map; absent otherwise"}}}"##
);

const MIRROR: &str = concat!(
    r##"{"type":"object","required":["index","order","gaze","predicted_ns","trigger_ns"],"properties":{"##,
    r##""index":{"type":"integer"},"order":{"type":"integer","description":"place in the stage's visit order"},"##,
    r##""gaze":{"$ref":"#/$defs/pair"},"##,
    r##""predicted_ns":{"type":"integer","description":"trigger time the mirror model predicted, rig ns"},"##,
    r##""trigger_ns":{"type":"integer","description":"trigger time on the rig clock, ns"},"##,
    r##""moved":{"type":"object","description":"the move; absent when the mirror refused the command","required":["from","start_ns","settled_ns"],"properties":{"##,
    r##""from":{"$ref":"#/$defs/pair","description":"where the move started, degrees"},"##,
    r##""to":{"$ref":"#/$defs/pair","description":"where the mirror went, degrees, when not exactly the commanded gaze (a DAC's nearest code)"},"##,
    r##""start_ns":{"type":"integer"},"settled_ns":{"type":"integer","description":"when the mirror was still, rig ns"}}},"##,
    r##""frame":{"$ref":"#/$defs/frame","description":"the frame's header (absent when the frame was dropped); its pixels are on /search/image at exposure_start_ns"},"##,
    r##""down":{"type":"string","description":"present when the mirror went down at this command, ending the run: the error"}}}"##
);

const DETECTION: &str = concat!(
    r##"{"type":"object","required":["index","min","max","score","sigma","class"],"properties":{"##,
    r##""index":{"type":"integer","description":"the particle whose frame it is in"},"##,
    r##""min":{"$ref":"#/$defs/pair","description":"box corner, search pixels"},"##,
    r##""max":{"$ref":"#/$defs/pair"},"##,
    r##""score":{"type":"number","description":"p(z|x)"},"##,
    r##""sigma":{"type":"array","items":{"type":"number"},"minItems":4,"maxItems":4,"description":"σ of x_min, y_min, x_max, y_max, pixels"},"##,
    r##""class":{"type":"integer","description":"0 = car"}}}"##
);

const TARGET: &str = concat!(
    r##"{"type":"object","required":["id","min","max","confidence","sigma"],"properties":{"##,
    r##""id":{"type":"integer"},"min":{"$ref":"#/$defs/pair","description":"gaze box, degrees"},"##,
    r##""max":{"$ref":"#/$defs/pair"},"confidence":{"type":"number"},"##,
    r##""sigma":{"$ref":"#/$defs/pair","description":"σ of the box centre, degrees"},"##,
    r##""first_seen_ns":{"type":"integer"},"last_seen_ns":{"type":"integer"},"##,
    r##""observations":{"type":"integer"},"velocity":{"$ref":"#/$defs/pair","description":"degrees per second"},"##,
    r##""from_panorama":{"type":"boolean"}}}"##
);

const SEGMENTATION: &str = concat!(
    r##"{"type":"object","required":["sequence","exposure_start_ns","cols","rows","cell","labels","objects"],"properties":{"##,
    r##""sequence":{"type":"integer","description":"the panorama's frame counter"},"##,
    r##""exposure_start_ns":{"type":"integer","description":"the panorama's exposure start, rig ns"},"##,
    r##""cols":{"type":"integer"},"rows":{"type":"integer"},"##,
    r##""cell":{"type":"integer","description":"wide pixels per cell side"},"##,
    r##""labels":{"type":"array","items":{"type":"integer","minimum":0,"maximum":10},"description":"one label per cell, row by row: road, sidewalk, parking, grass, tree, building, water, sky, floor, wall, furniture = 0..10"},"##,
    r##""objects":{"type":"array","items":{"type":"object","required":["min","max","confidence"],"properties":{"min":{"$ref":"#/$defs/pair","description":"box corner, wide pixels"},"max":{"$ref":"#/$defs/pair"},"confidence":{"type":"number"}}}}}}"##
);

const STAGE: &str = concat!(
    r##"{"type":"object","required":["stage","particles","detections","targets","rig_time_s"],"properties":{"##,
    r##""stage":{"type":"integer"},"particles":{"type":"integer"},"detections":{"type":"integer"},"##,
    r##""targets":{"type":"integer"},"rig_time_s":{"type":"number","description":"rig clock at the end of the stage"},"##,
    r##""sampled_order_s":{"type":"number"},"scheduled_s":{"type":"number"},"##,
    r##""recall":{"type":"number","description":"recall after the stage; absent without ground truth"},"##,
    r##""host":{"type":"object","description":"rig ns the host's work added to the stage (absent on a free host; docs/timing.md)","properties":{"##,
    r##""planning_ns":{"type":"integer"},"detection_ns":{"type":"integer"},"map_wait_ns":{"type":"integer"},"##,
    r##""detector_ns_per_frame":{"type":"integer","description":"measured, with --host-time measured"},"##,
    r##""segmenter_ns":{"type":"integer","description":"measured, with --host-time measured"}}}}}"##
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_with_its_title() {
        for name in [
            "saccade.Particles",
            "saccade.MirrorCommands",
            "saccade.Detections",
            "saccade.Targets",
            "saccade.Stage",
            "saccade.Panorama",
            "saccade.Segmentation",
        ] {
            let v: serde_json::Value =
                serde_json::from_str(&json_schema(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(v["title"], name);
            assert_eq!(v["type"], "object", "{name}");
            if let Err(e) = in_viewers_subset(&v, name) {
                panic!("{name}: {e}");
            }
        }
    }

    /// What Foxglove's JSON-schema reader takes: one `type` for every
    /// property and array item, none of them `null`, and no references or
    /// alternatives.
    fn in_viewers_subset(v: &serde_json::Value, path: &str) -> Result<(), String> {
        let o = v.as_object().ok_or(format!("{path}: not an object"))?;
        for bad in ["$ref", "$defs", "oneOf", "anyOf", "allOf"] {
            if o.contains_key(bad) {
                return Err(format!("{path}: has {bad}"));
            }
        }
        let ty = o
            .get("type")
            .and_then(|t| t.as_str())
            .ok_or(format!("{path}: no single type"))?;
        let types = ["object", "array", "string", "number", "integer", "boolean"];
        if !types.contains(&ty) {
            return Err(format!("{path}: type {ty}"));
        }
        if ty == "array" {
            let items = o
                .get("items")
                .ok_or(format!("{path}: an array without items"))?;
            in_viewers_subset(items, &format!("{path}[]"))?;
        }
        if let Some(props) = o.get("properties").and_then(|p| p.as_object()) {
            for (k, p) in props {
                in_viewers_subset(p, &format!("{path}.{k}"))?;
            }
        }
        Ok(())
    }

    #[test]
    fn the_subset_check_refuses_what_the_viewer_cannot_read() {
        for bad in [
            r#"{"type":"object","properties":{"a":{"description":"untyped"}}}"#,
            r#"{"type":"object","properties":{"a":{"type":["number","null"]}}}"#,
            r##"{"type":"object","properties":{"a":{"$ref":"#/$defs/pair"}}}"##,
            r#"{"type":"array","items":{"oneOf":[{"type":"null"}]}}"#,
        ] {
            let v: serde_json::Value = serde_json::from_str(bad).unwrap();
            assert!(in_viewers_subset(&v, "x").is_err(), "{bad}");
        }
    }
}
