//! Scenes in TOML, so users can write their own and keep generated ones.
//!
//! Parse errors name the line, column and field; semantic errors (a scale of
//! zero, a duplicated id) name the field path.

use crate::error::{Error, Result};
use saccade_components::Scene;
use std::path::Path;

/// Parses and validates a scene; errors say where and what.
pub fn parse_scene(text: &str) -> std::result::Result<Scene, String> {
    let scene: Scene = toml::from_str(text).map_err(|e| describe_toml_error(text, &e))?;
    scene.validate()?;
    Ok(scene)
}

fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            let key = text
                .lines()
                .nth(line - 1)
                .and_then(|l| l.split_once('='))
                .map(|(k, _)| format!(" (at `{}`)", k.trim()))
                .unwrap_or_default();
            format!("line {line}, column {column}{key}: {message}")
        }
        None => message,
    }
}

pub fn load_scene(path: &Path) -> Result<Scene> {
    let text = crate::files::read_text(path, crate::files::FileKind::Scene).map_err(|e| {
        Error::SceneFile {
            path: path.to_owned(),
            message: e,
        }
    })?;
    parse_scene(&text).map_err(|message| Error::SceneFile {
        path: path.to_owned(),
        message,
    })
}

pub fn scene_to_toml(scene: &Scene) -> String {
    toml::to_string(scene).expect("a scene always serialises")
}

pub fn save_scene(scene: &Scene, path: &Path) -> Result<()> {
    std::fs::write(path, scene_to_toml(scene)).map_err(|e| Error::Write {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Knobs, Preset, generate};

    #[test]
    fn generated_scenes_survive_a_toml_round_trip() {
        for preset in [Preset::PaperOutdoor, Preset::PaperIndoor] {
            let scene = generate(preset, 9, &Knobs::default()).unwrap();
            let text = scene_to_toml(&scene);
            let back = parse_scene(&text).unwrap();
            assert_eq!(back, scene);
        }
    }

    #[test]
    fn a_bad_value_names_its_line_and_field() {
        let scene = generate(Preset::PaperOutdoor, 1, &Knobs::default()).unwrap();
        let text = scene_to_toml(&scene);
        let broken = text.replacen("size = \"small\"", "size = \"tiny\"", 1);
        assert_ne!(broken, text, "the scene has a small car to break");
        let line = broken.lines().position(|l| l.contains("\"tiny\"")).unwrap() + 1;
        let e = parse_scene(&broken).unwrap_err();
        assert!(e.contains(&format!("line {line}")), "{e}");
        assert!(e.contains("size"), "{e}");
        assert!(e.contains("tiny"), "{e}");
    }

    #[test]
    fn a_missing_field_is_named() {
        let e = parse_scene("name = \"x\"\nbackground = \"grass\"\n").unwrap_err();
        assert!(e.contains("seed"), "{e}");
    }

    #[test]
    fn semantic_errors_name_the_field() {
        let mut scene = generate(Preset::PaperIndoor, 1, &Knobs::default()).unwrap();
        scene.targets[0].scale = 0.0;
        let e = parse_scene(&scene_to_toml(&scene)).unwrap_err();
        assert!(e.contains("targets[0].scale"), "{e}");
    }
}
