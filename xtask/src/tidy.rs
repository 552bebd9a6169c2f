//! `tidy`: every citation in the code and the docs points at something the repository holds.
//!
//! * `ERRATA N` (also `ERRATA 1–3`, `ERRATA 13, 14 and 16`) needs a `### ERRATA N` entry in
//!   `docs/ERRATA.md`;
//! * a reference key `[Akinci 2012]` needs a `**[Akinci 2012]**` entry in `docs/REFERENCES.md`;
//! * `VALIDATION §N.M` (also `§3–4`, `§5, §7.1`) needs a `§N.M` heading in `docs/VALIDATION.md`;
//! * a path `docs/<name>.md` needs the file.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Folders and top-level files searched for citations.
const SEARCHED: &[&str] = &[
    "crates",
    "tests",
    "benches",
    "xtask",
    "scenes",
    "docs",
    "README.md",
    "Cargo.toml",
];
/// File endings searched.
const ENDINGS: &[&str] = &[".rs", ".wgsl", ".toml", ".md"];

/// What the docs define.
#[derive(Debug, Default)]
pub struct Defined {
    errata: BTreeSet<u32>,
    references: BTreeSet<String>,
    sections: BTreeSet<String>,
    docs: BTreeSet<String>,
}

impl Defined {
    /// Reads the definitions from the `docs` folder.
    pub fn read(docs: &Path) -> Result<Self, String> {
        let read = |name: &str| {
            std::fs::read_to_string(docs.join(name)).map_err(|e| format!("{}: {e}", docs.join(name).display()))
        };
        let mut d = Defined::default();
        for line in read("ERRATA.md")?.lines() {
            if let Some(rest) = line.strip_prefix("### ERRATA ") {
                d.errata.extend(leading_number(rest));
            }
        }
        for line in read("REFERENCES.md")?.lines() {
            if let Some(rest) = line.trim_start_matches("- ").strip_prefix("**[")
                && let Some(end) = rest.find("]**")
            {
                d.references.insert(rest[..end].to_owned());
            }
        }
        for line in read("VALIDATION.md")?.lines() {
            if line.starts_with('#')
                && let Some(rest) = line.trim_start_matches('#').trim_start().strip_prefix('§')
            {
                d.sections.insert(section_id(rest).0);
            }
        }
        for entry in std::fs::read_dir(docs).map_err(|e| format!("{}: {e}", docs.display()))? {
            let entry = entry.map_err(|e| e.to_string())?;
            d.docs.insert(entry.file_name().to_string_lossy().into_owned());
        }
        Ok(d)
    }
}

/// Checks every searched file under `root` against the definitions in `docs`; returns one
/// line per missing target (`file:line: ERRATA N is not in docs/ERRATA.md`).
pub fn check(root: &Path, docs: &Path) -> Result<Vec<String>, String> {
    let defined = Defined::read(docs)?;
    let mut files = Vec::new();
    for name in SEARCHED {
        collect(&root.join(name), &mut files);
    }
    let mut problems = Vec::new();
    for file in files {
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        let shown = file.strip_prefix(root).unwrap_or(&file).display().to_string();
        for (k, line) in text.lines().enumerate() {
            for missing in check_line(line, &defined) {
                problems.push(format!("{shown}:{}: {missing}", k + 1));
            }
        }
    }
    Ok(problems)
}

fn collect(path: &Path, out: &mut Vec<PathBuf>) {
    if path.is_file() {
        if ENDINGS.iter().any(|e| path.to_string_lossy().ends_with(e)) {
            out.push(path.to_owned());
        }
        return;
    }
    let Ok(entries) = std::fs::read_dir(path) else { return };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.file_name()
            .is_some_and(|n| n == "target" || n == "proptest-regressions")
        {
            continue;
        }
        collect(&p, out);
    }
}

/// The citations of one line that the docs lack.
fn check_line(line: &str, d: &Defined) -> Vec<String> {
    let mut missing = Vec::new();
    for rest in after_each(line, "ERRATA ") {
        for n in number_list(rest) {
            if !d.errata.contains(&n) {
                missing.push(format!("ERRATA {n} is not in docs/ERRATA.md"));
            }
        }
    }
    for rest in after_each(line, "VALIDATION §") {
        for id in section_list(rest) {
            if !d.sections.contains(&id) {
                missing.push(format!("VALIDATION §{id} is not a section of docs/VALIDATION.md"));
            }
        }
    }
    for key in reference_keys(line) {
        if !d.references.contains(&key) {
            missing.push(format!("[{key}] is not in docs/REFERENCES.md"));
        }
    }
    for rest in after_each(line, "docs/") {
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_' || *c == '.')
            .collect();
        let name = name.trim_end_matches('.');
        let outside = line.contains(&format!("shared/docs/{name}")) || line.contains(&format!("../docs/{name}"));
        if name.ends_with(".md") && !outside && !d.docs.contains(name) {
            missing.push(format!("docs/{name} does not exist"));
        }
    }
    missing
}

/// The text after each occurrence of `marker`.
fn after_each<'a>(line: &'a str, marker: &str) -> impl Iterator<Item = &'a str> {
    line.match_indices(marker).map(move |(i, _)| &line[i + marker.len()..])
}

fn leading_number(s: &str) -> Option<u32> {
    let digits: String = s.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

/// `13, 14 and 16`, `1–3`: every number the list names (ranges expanded).
fn number_list(s: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(n) = leading_number(rest) {
        rest = &rest[n.to_string().len()..];
        let mut last = n;
        for dash in ["–", "-"] {
            if let Some(after) = rest.strip_prefix(dash)
                && let Some(m) = leading_number(after)
            {
                last = m;
                rest = &after[m.to_string().len()..];
            }
        }
        out.extend(n..=last.max(n));
        match [", ", " and ", " or "].iter().find_map(|sep| rest.strip_prefix(sep)) {
            Some(after) if leading_number(after).is_some() => rest = after,
            _ => break,
        }
    }
    out
}

/// A section id at the start of `s` (`2.6` of `2.6 3D dam break`) and the rest.
fn section_id(s: &str) -> (String, &str) {
    let len = s
        .char_indices()
        .take_while(|(i, c)| c.is_ascii_digit() || (*c == '.' && s[i + 1..].starts_with(|d: char| d.is_ascii_digit())))
        .count();
    (s[..len].to_owned(), &s[len..])
}

/// `3–4`, `5, §7.1`: the section ids a citation names (both ends of a range).
fn section_list(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let (first, mut rest) = section_id(s);
    if first.is_empty() {
        return out;
    }
    out.push(first);
    while let Some(after) = rest.strip_prefix('–').or_else(|| rest.strip_prefix(", §")) {
        let (id, r) = section_id(after);
        if id.is_empty() {
            break;
        }
        out.push(id);
        rest = r;
    }
    out
}

/// Reference keys, `[Name YYYY]` such as `[Di Felice 1994]`: capitalised words, a space, a year.
fn reference_keys(line: &str) -> Vec<String> {
    let mut keys = Vec::new();
    for (i, _) in line.match_indices('[') {
        let Some(len) = line[i + 1..].find(']') else { continue };
        let inner = &line[i + 1..i + 1 + len];
        let Some((names, year)) = inner.rsplit_once(' ') else {
            continue;
        };
        // By `get`: the text after the space may start with a multi-byte character (`N,…`).
        let year_ok = match (year.get(..4), year.get(4..)) {
            (Some(digits), Some(suffix)) => {
                digits.chars().all(|c| c.is_ascii_digit()) && suffix.chars().all(|c| c.is_ascii_lowercase())
            }
            _ => false,
        };
        let names_ok = !names.is_empty()
            && names
                .split(' ')
                .all(|w| w.starts_with(|c: char| c.is_uppercase()) && w.chars().all(|c| c.is_alphabetic() || c == '-'));
        if year_ok && names_ok {
            keys.push(inner.to_owned());
        }
    }
    keys
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
    }

    #[test]
    fn the_repository_passes() {
        let problems = check(&root(), &root().join("docs")).unwrap();
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }

    /// Removing one cited entry from a copy of `docs/ERRATA.md` makes the check fail, naming
    /// the entry and every file that cites it.
    #[test]
    fn a_removed_errata_entry_is_found() {
        let docs = std::env::temp_dir().join(format!("loam-tidy-{}", std::process::id()));
        std::fs::create_dir_all(&docs).unwrap();
        for entry in std::fs::read_dir(root().join("docs")).unwrap() {
            let p = entry.unwrap().path();
            std::fs::copy(&p, docs.join(p.file_name().unwrap())).unwrap();
        }
        let errata = std::fs::read_to_string(docs.join("ERRATA.md")).unwrap();
        assert!(errata.contains("### ERRATA 16 "));
        std::fs::write(docs.join("ERRATA.md"), errata.replace("### ERRATA 16 ", "### removed ")).unwrap();
        let problems = check(&root(), &docs).unwrap();
        std::fs::remove_dir_all(&docs).unwrap();
        assert!(!problems.is_empty());
        assert!(
            problems
                .iter()
                .all(|p| p.ends_with("ERRATA 16 is not in docs/ERRATA.md")),
            "{problems:?}"
        );
        assert!(problems.iter().any(|p| p.starts_with("crates/seepage/src/term.rs:")));
    }

    #[test]
    fn citation_lists_and_ranges_are_read() {
        assert_eq!(number_list("13, 14 and 16): x"), vec![13, 14, 16]);
        assert_eq!(number_list("1–3: H"), vec![1, 2, 3]);
        assert_eq!(number_list("8 and 15, computed"), vec![8, 15]);
        assert_eq!(section_list("5, §7.1): x"), vec!["5", "7.1"]);
        assert_eq!(section_list("3–4): x"), vec!["3", "4"]);
        assert_eq!(section_list("2.2."), vec!["2.2"]);
        assert_eq!(
            reference_keys("see [Akinci 2012], [Di Felice 1994] and [`Solver`] or [0, 1]"),
            vec!["Akinci 2012", "Di Felice 1994"]
        );
        // Usage text in brackets with a multi-byte character where a year would start.
        assert!(reference_keys("loam-bench-gpu [--sizes N,…] [--reps K]").is_empty());
    }
}
