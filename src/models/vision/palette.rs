//! Colour and texture prototypes of the ground, as the built-in models know
//! it: one or more prototypes per label, fitted to the simulated rig.

use saccade_components::Label;

/// One ground appearance: mean colour and texture (mean absolute deviation
/// within a 4×4 block, DN).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prototype {
    pub label: Label,
    pub colour: [f32; 3],
    pub texture: f32,
}

const fn p(label: Label, colour: [f32; 3], texture: f32) -> Prototype {
    Prototype {
        label,
        colour,
        texture,
    }
}

/// Which labels a scene can hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LabelSet {
    Outdoor,
    Indoor,
}

pub const OUTDOOR: &[Prototype] = &[
    p(Label::Road, [92.0, 92.0, 96.0], 4.5),
    p(Label::Sidewalk, [166.0, 162.0, 154.0], 3.5),
    p(Label::Parking, [74.0, 74.0, 80.0], 4.5),
    p(Label::Parking, [96.0, 96.0, 98.0], 12.0),
    p(Label::Grass, [78.0, 124.0, 54.0], 10.0),
    p(Label::Tree, [40.0, 80.0, 38.0], 12.0),
    p(Label::Building, [148.0, 124.0, 106.0], 10.0),
    p(Label::Building, [124.0, 96.0, 84.0], 4.0),
    p(Label::Building, [190.0, 178.0, 150.0], 4.0),
    p(Label::Building, [170.0, 160.0, 150.0], 4.0),
    p(Label::Water, [54.0, 88.0, 122.0], 4.0),
    p(Label::Sky, [172.0, 200.0, 228.0], 1.0),
];

pub const INDOOR: &[Prototype] = &[
    p(Label::Floor, [164.0, 124.0, 84.0], 7.0),
    p(Label::Floor, [150.0, 46.0, 42.0], 6.0),
    p(Label::Floor, [60.0, 80.0, 130.0], 6.0),
    p(Label::Floor, [170.0, 150.0, 110.0], 6.0),
    p(Label::Wall, [214.0, 208.0, 194.0], 2.0),
    p(Label::Wall, [120.0, 96.0, 72.0], 3.0),
    p(Label::Furniture, [104.0, 74.0, 54.0], 4.0),
    p(Label::Furniture, [80.0, 82.0, 90.0], 4.0),
    p(Label::Furniture, [140.0, 110.0, 80.0], 4.0),
    p(Label::Furniture, [60.0, 48.0, 40.0], 4.0),
];

impl LabelSet {
    pub fn prototypes(self) -> &'static [Prototype] {
        match self {
            LabelSet::Outdoor => OUTDOOR,
            LabelSet::Indoor => INDOOR,
        }
    }
}

/// Squared colour distance.
#[inline]
pub fn colour_distance2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// The nearest prototype to a colour and texture, and its colour distance.
pub fn nearest(protos: &[Prototype], colour: [f32; 3], texture: f32) -> (Prototype, f32) {
    let mut best = (protos[0], f32::MAX, f32::MAX);
    for &pr in protos {
        let c2 = colour_distance2(colour, pr.colour);
        let t = (texture - pr.texture) * 2.0;
        let score = c2 + t * t;
        if score < best.2 {
            best = (pr, c2, score);
        }
    }
    (best.0, best.1.sqrt())
}

/// Distance between colours that counts brightness at a third of its weight:
/// ground textures vary mostly in brightness, paint differs in hue too.
#[inline]
pub fn paint_distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let lum = (d[0] + d[1] + d[2]) / 3.0;
    let chroma = [d[0] - lum, d[1] - lum, d[2] - lum];
    (chroma[0] * chroma[0] + chroma[1] * chroma[1] + chroma[2] * chroma[2] + 3.0 * 0.35 * lum * lum)
        .sqrt()
}

/// Paint distance to the nearest prototype of any label.
pub fn ground_distance(protos: &[Prototype], colour: [f32; 3]) -> f32 {
    protos
        .iter()
        .map(|pr| paint_distance(colour, pr.colour))
        .fold(f32::MAX, f32::min)
}

/// Whether a colour looks like window glass: dark, and a little blue
/// (water and blue paint are much bluer, asphalt is neutral).
pub fn is_glass(c: [f32; 3]) -> bool {
    let lum = (c[0] + c[1] + c[2]) / 3.0;
    let blue = c[2] - c[0];
    lum < 95.0 && (9.0..=40.0).contains(&blue) && c[1] >= c[0]
}
