//! Scene files for loam: a TOML format (SI units) describing the solver, the water, the active
//! terms, bodies built from shapes and emitters; a builder that turns a scene into the solver's
//! configuration and initial state with clear errors; and a runner that steps a scene with its
//! emitters.
//!
//! * [`format`]: the serde types of the file (`deny_unknown_fields` everywhere, so a misspelt
//!   key is an error naming the valid ones);
//! * [`shape`] and [`mesh`]: shapes with signed distances (OBJ meshes through the generalized
//!   winding number);
//! * [`build`]: sampling and validation;
//! * [`run`]: the scene runner (emitters, frames).

pub mod build;
pub mod error;
pub mod format;
pub mod mesh;
mod names;
pub mod run;
pub mod shape;
pub mod walls;

pub use build::{BuiltScene, Overrides, build};
pub use error::SceneError;
pub use format::SceneFile;
pub use run::SceneRunner;

use std::path::Path;

/// Parses scene text; errors carry the dotted key path and the TOML line and column.
pub fn parse(text: &str, file: &Path) -> Result<SceneFile, SceneError> {
    let parse_error = |key: String, message: String| SceneError::Parse {
        file: file.to_path_buf(),
        key,
        message,
    };
    let de = toml::Deserializer::parse(text).map_err(|e| parse_error("(syntax)".into(), e.to_string()))?;
    let scene: SceneFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        parse_error(
            if key.is_empty() || key == "." {
                "(top level)".into()
            } else {
                key
            },
            e.into_inner().to_string(),
        )
    })?;
    names::check(&scene, text, file)?;
    Ok(scene)
}

/// Reads, parses and builds a scene file.
pub fn load(file: &Path, overrides: Overrides) -> Result<(SceneFile, BuiltScene), SceneError> {
    let text = std::fs::read_to_string(file).map_err(|cause| SceneError::Io {
        path: file.to_path_buf(),
        cause,
    })?;
    let scene = parse(&text, file)?;
    let built = build(&scene, file, overrides)?;
    Ok((scene, built))
}
