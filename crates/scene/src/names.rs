//! Checks of names that refer to each other within a scene, made where the text is at hand so
//! that each error names the key and its line: a body name used twice, a term listed twice, a
//! `by_body` entry that names no soil body, two water solvers.

use crate::error::SceneError;
use crate::format::{Material, SceneFile};
use solver::TermConfig;
use std::path::Path;

/// The line (1-based) of the `k`-th `[[table]]` header of `text`, if the table is written
/// that way (not as an inline array).
fn line_of_table(text: &str, table: &str, k: usize) -> Option<usize> {
    let header = format!("[[{table}]]");
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with(&header))
        .nth(k)
        .map(|(n, _)| n + 1)
}

fn error(file: &Path, text: &str, table: &str, k: usize, key: String, message: String) -> SceneError {
    let message = match line_of_table(text, table, k) {
        Some(line) => format!("{message} (line {line})"),
        None => message,
    };
    SceneError::Parse {
        file: file.to_path_buf(),
        key,
        message,
    }
}

/// The name checks of a parsed scene (`text` is its source, for the lines).
pub(crate) fn check(scene: &SceneFile, text: &str, file: &Path) -> Result<(), SceneError> {
    for (k, body) in scene.bodies.iter().enumerate() {
        if let Some(j) = scene.bodies[..k].iter().position(|b| b.name == body.name) {
            return Err(error(
                file,
                text,
                "bodies",
                k,
                format!("bodies[{k}].name"),
                format!(
                    "the body name `{}` is also bodies[{j}]'s; body names must be unique (they name \
                     the counts, the messages and `by_body` entries)",
                    body.name
                ),
            ));
        }
    }
    for (k, term) in scene.terms.iter().enumerate() {
        if let Some(j) = scene.terms[..k].iter().position(|t| t.id() == term.id()) {
            return Err(error(
                file,
                text,
                "terms",
                k,
                format!("terms[{k}].kind"),
                format!(
                    "the term `{}` is listed twice (also terms[{j}]); list each term once",
                    term.id()
                ),
            ));
        }
        let is_solver = |t: &TermConfig| matches!(t, TermConfig::Wcsph(_) | TermConfig::Dfsph(_));
        if is_solver(term)
            && let Some(j) = scene.terms[..k].iter().position(is_solver)
        {
            return Err(error(
                file,
                text,
                "terms",
                k,
                format!("terms[{k}].kind"),
                format!(
                    "the water has two solvers, `{}` (terms[{j}]) and `{}`; a scene uses one:                      `sph.wcsph` (weakly compressible) or `sph.dfsph` (incompressible)",
                    scene.terms[j].id(),
                    term.id()
                ),
            ));
        }
        if let TermConfig::SeepageDrag(p) = term {
            let soil: Vec<&str> = scene
                .bodies
                .iter()
                .filter(|b| b.material == Material::Soil)
                .map(|b| b.name.as_str())
                .collect();
            if let Some(name) = p.by_body.keys().find(|n| !soil.contains(&n.as_str())) {
                return Err(error(
                    file,
                    text,
                    "terms",
                    k,
                    format!("terms[{k}].by_body.{name}"),
                    format!(
                        "`{name}` is not a soil body of the scene; soil bodies: {}",
                        if soil.is_empty() {
                            "none".into()
                        } else {
                            soil.join(", ")
                        }
                    ),
                ));
            }
        }
    }
    Ok(())
}
