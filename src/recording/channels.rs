//! The channels a run writes, one table for the file and the live view:
//! a layout made on a recording works on a live run because both carry
//! the same topics with the same schemas, and this table is where they
//! are named.

use super::records::topic;
use foxglove::Encode;
use foxglove::messages::{ImageAnnotations, RawImage};

/// A channel of a run, decisions first, in the order the file defines
/// them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chan {
    Particles,
    Mirror,
    Detections,
    Targets,
    Stage,
    Panorama,
    Segmentation,
    Ppm,
    SearchImage,
    SearchAnnotations,
    WideImage,
    WideAnnotations,
}

/// A channel's schema: its name, encoding and bytes.
pub struct ChanSchema {
    pub name: String,
    /// `jsonschema` or `protobuf`.
    pub encoding: String,
    pub data: Vec<u8>,
}

impl Chan {
    /// Every channel, decisions then images.
    pub const ALL: [Chan; 12] = [
        Chan::Particles,
        Chan::Mirror,
        Chan::Detections,
        Chan::Targets,
        Chan::Stage,
        Chan::Panorama,
        Chan::Segmentation,
        Chan::Ppm,
        Chan::SearchImage,
        Chan::SearchAnnotations,
        Chan::WideImage,
        Chan::WideAnnotations,
    ];
    /// How many are decisions (JSON); the rest are images (protobuf).
    pub const DECISIONS: usize = 7;

    /// Its place in [`Chan::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// An image or an overlay (protobuf, Foxglove's well-known schemas),
    /// not a decision (JSON, the search's own schemas).
    pub fn is_image(self) -> bool {
        self.index() >= Self::DECISIONS
    }

    pub fn topic(self) -> &'static str {
        match self {
            Chan::Particles => topic::PARTICLES,
            Chan::Mirror => topic::MIRROR,
            Chan::Detections => topic::DETECTIONS,
            Chan::Targets => topic::TARGETS,
            Chan::Stage => topic::STAGE,
            Chan::Panorama => topic::PANORAMA,
            Chan::Segmentation => topic::SEGMENTATION,
            Chan::Ppm => topic::PPM,
            Chan::SearchImage => topic::SEARCH_IMAGE,
            Chan::SearchAnnotations => topic::SEARCH_ANNOTATIONS,
            Chan::WideImage => topic::WIDE_IMAGE,
            Chan::WideAnnotations => topic::WIDE_ANNOTATIONS,
        }
    }

    /// The messages' encoding.
    pub fn message_encoding(self) -> &'static str {
        if self.is_image() { "protobuf" } else { "json" }
    }

    /// The schema its messages are written in.
    pub fn schema(self) -> ChanSchema {
        let json = |name: &str| ChanSchema {
            name: name.into(),
            encoding: "jsonschema".into(),
            data: super::schemas::json_schema(name).into_bytes(),
        };
        let proto = |s: foxglove::Schema| ChanSchema {
            name: s.name,
            encoding: s.encoding,
            data: s.data.into_owned(),
        };
        let image = || RawImage::get_schema().expect("RawImage has a schema");
        let notes = || ImageAnnotations::get_schema().expect("ImageAnnotations has a schema");
        match self {
            Chan::Particles => json("saccade.Particles"),
            Chan::Mirror => json("saccade.MirrorCommands"),
            Chan::Detections => json("saccade.Detections"),
            Chan::Targets => json("saccade.Targets"),
            Chan::Stage => json("saccade.Stage"),
            Chan::Panorama => json("saccade.Panorama"),
            Chan::Segmentation => json("saccade.Segmentation"),
            Chan::Ppm | Chan::SearchImage | Chan::WideImage => proto(image()),
            Chan::SearchAnnotations | Chan::WideAnnotations => proto(notes()),
        }
    }
}

/// Every channel as the live view advertises it: its id is its place in
/// [`Chan::ALL`] plus one.
pub fn live_channels() -> Vec<crate::live::ChannelInfo> {
    Chan::ALL
        .iter()
        .map(|c| {
            let s = c.schema();
            crate::live::ChannelInfo {
                id: live_id(*c),
                topic: c.topic().into(),
                encoding: c.message_encoding().into(),
                schema_name: s.name,
                schema_encoding: s.encoding,
                schema: s.data,
            }
        })
        .collect()
}

/// The live view's id of a channel.
pub fn live_id(chan: Chan) -> u32 {
    chan.index() as u32 + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_names_every_topic_once_with_its_kind() {
        let topics: std::collections::BTreeSet<_> = Chan::ALL.iter().map(|c| c.topic()).collect();
        assert_eq!(topics.len(), Chan::ALL.len());
        for (i, c) in Chan::ALL.iter().enumerate() {
            assert_eq!(c.index(), i);
            assert_eq!(c.is_image(), topic::IMAGES.contains(&c.topic()), "{c:?}");
            let s = c.schema();
            assert_eq!(
                s.encoding,
                if c.is_image() {
                    "protobuf"
                } else {
                    "jsonschema"
                }
            );
            assert!(!s.data.is_empty());
        }
    }
}
