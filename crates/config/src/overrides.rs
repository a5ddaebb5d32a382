//! Overrides (`dualarm launch FILE --set PROCESS.KEY.PATH=VALUE`): one value of one config
//! file, replaced in the file's text (or added, for a field the file leaves at its default).
//!
//! - [`resolve`] turns the part after the process name into an [`Override`] of one file: the
//!   path walks the process's config, and a key whose value names another file (the planner's
//!   `scenario`, the scenario's `robot`) is followed into that file. The override then belongs
//!   to that file, for every process that reads it.
//! - [`apply`] edits the text: only the value's bytes change, so comments, layout and every
//!   other line (and so every other error's line number) stay as they were, and the text a
//!   process read is the text the launcher records (LAUNCH_CONFIG) and a replay loads.
//! - The launcher passes the overrides to its processes in [`OVERRIDES_ENV`] ([`encode`],
//!   [`decode`]); [`crate::FileSet::with_overrides`] applies them as it reads each file and
//!   names the `--set` in any error located in a value it changed.
//!
//! Values are RON, checked to be exactly one value; whether the value is valid for its key
//! is the process's own config check, as for the file itself.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ron_tree::{self, Kind, Node};
use crate::{FileSet, normalize_path, resolve_path};

/// The environment variable that carries a run's overrides to its processes.
pub const OVERRIDES_ENV: &str = "DUALARM_CONFIG_SET";

/// One value of one file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Override {
    /// The file (normalised, as the loaders name it).
    pub file: PathBuf,
    /// Dotted key path inside that file (`planner.gains.gain_k`, `initial[0]`).
    pub key: String,
    /// RON text of the new value.
    pub value: String,
    /// What the user wrote (`--set planner.scenario.planner.gains.gain_k=0.1`), for errors.
    pub origin: String,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Segment {
    Field(String),
    Index(usize),
}

impl std::fmt::Display for Segment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Segment::Field(n) => write!(f, ".{n}"),
            Segment::Index(i) => write!(f, "[{i}]"),
        }
    }
}

fn key_text(segments: &[Segment]) -> String {
    segments
        .iter()
        .map(|s| s.to_string())
        .collect::<String>()
        .trim_start_matches('.')
        .to_string()
}

/// `a.b[2].c` (also `a.b.2.c`) into segments.
fn parse_key(key: &str) -> Result<Vec<Segment>, String> {
    let mut out = Vec::new();
    for part in key.split('.') {
        let (name, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
        if name.is_empty() && rest.is_empty() {
            return Err(format!("empty key segment in `{key}`"));
        }
        if let Ok(i) = name.parse::<usize>() {
            out.push(Segment::Index(i));
        } else if !name.is_empty() {
            if !name.bytes().all(|c| c.is_ascii_alphanumeric() || c == b'_')
                || name.as_bytes()[0].is_ascii_digit()
            {
                return Err(format!("`{name}` is not a key name (in `{key}`)"));
            }
            out.push(Segment::Field(name.to_string()));
        }
        while !rest.is_empty() {
            let Some(end) = rest.find(']') else {
                return Err(format!("`[` without `]` in `{key}`"));
            };
            let i = rest[1..end]
                .parse::<usize>()
                .map_err(|_| format!("`{}` is not an index (in `{key}`)", &rest[1..end]))?;
            out.push(Segment::Index(i));
            rest = &rest[end + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(format!("`{rest}` after `]` in `{key}`"));
            }
        }
    }
    Ok(out)
}

/// Where a key leads in one parsed text.
enum Target<'n> {
    /// An existing value.
    Value(&'n Node),
    /// A field the struct `parent` does not have yet.
    Missing { parent: &'n Node, name: &'n str },
}

fn walk<'n>(root: &'n Node, segments: &'n [Segment]) -> Result<Target<'n>, String> {
    let mut node = root;
    for (k, seg) in segments.iter().enumerate() {
        let next = match seg {
            Segment::Field(name) => node.field(name),
            Segment::Index(i) => node.element(*i),
        };
        node = match (next, seg) {
            (Some(n), _) => n,
            (None, Segment::Field(name))
                if k + 1 == segments.len()
                    && matches!(node.unwrapped().kind, Kind::Struct { .. }) =>
            {
                return Ok(Target::Missing {
                    parent: node.unwrapped(),
                    name,
                });
            }
            (None, _) => {
                let at = key_text(&segments[..k]);
                let what = match seg {
                    Segment::Field(n) => format!("no key `{n}`"),
                    Segment::Index(i) => format!("no element [{i}]"),
                };
                return Err(if at.is_empty() {
                    format!("{what} at the top of the file")
                } else {
                    format!("{what} under `{at}`")
                });
            }
        };
    }
    Ok(Target::Value(node))
}

/// `text` with the value at `key` replaced by `value` (or, for a struct field the text
/// leaves out, added after the struct's last field); the byte range of the new value.
pub fn apply(text: &str, key: &str, value: &str) -> Result<(String, Range<usize>), String> {
    check_value(value)?;
    let segments = parse_key(key)?;
    if segments.is_empty() {
        return Err("an empty key".into());
    }
    let root = ron_tree::parse(text).map_err(|e| format!("the file does not scan: {e}"))?;
    let (at, insert) = match walk(&root, &segments)? {
        Target::Value(node) => (node.span.clone(), value.to_string()),
        Target::Missing { parent, name } => {
            let Kind::Struct { fields, close, .. } = &parent.kind else {
                unreachable!("walk returns Missing for structs only")
            };
            match fields.last() {
                None => (*close..*close, format!("{name}: {value}")),
                Some(last) => {
                    let end = last.value.span.end;
                    // A trailing comma, not one inside a comment before the `)`.
                    let comma = ron_tree::next_code_byte(text, end)
                        .filter(|&(at, c)| c == b',' && at < *close)
                        .map(|(at, _)| at + 1);
                    match comma {
                        Some(c) => (c..c, format!(" {name}: {value},")),
                        None => (end..end, format!(", {name}: {value}")),
                    }
                }
            }
        }
    };
    let mut out = String::with_capacity(text.len() + insert.len());
    out.push_str(&text[..at.start]);
    let start = out.len() + insert.find(value).unwrap_or(0);
    out.push_str(&insert);
    out.push_str(&text[at.end..]);
    Ok((out, start..start + value.len()))
}

/// A value must be one RON value on one line (a value that closes the struct around it and
/// opens another, or a second value after it, is refused here, not left to the parser).
fn check_value(value: &str) -> Result<(), String> {
    if value.trim().is_empty() {
        return Err("an empty value".into());
    }
    if value.contains('\n') || value.contains('\r') {
        return Err("a value on more than one line".into());
    }
    let node =
        ron_tree::parse(value).map_err(|e| format!("`{value}` is not one RON value ({e})"))?;
    // A comment before or after the value would comment out the rest of the file's line.
    if value.trim() != &value[node.span.clone()] {
        return Err(format!("`{value}` is not one RON value"));
    }
    Ok(())
}

/// `--set` text `PROCESS.KEY.PATH=VALUE` split into process, key path and value.
pub fn split_set(spec: &str) -> Result<(&str, &str, &str), String> {
    let (path, value) = spec
        .split_once('=')
        .ok_or("expected PROCESS.KEY.PATH=VALUE (no `=`)")?;
    let (process, key) = path
        .split_once('.')
        .ok_or("expected PROCESS.KEY.PATH=VALUE (no key after the process name)")?;
    if process.is_empty() || key.is_empty() {
        return Err("expected PROCESS.KEY.PATH=VALUE".into());
    }
    Ok((process, key, value.trim()))
}

/// The override of `key` (walked from `config`, a process's config file, following keys
/// whose value names another file) to `value`. `files` reads the files (with the overrides
/// resolved before this one applied).
pub fn resolve(
    files: &mut FileSet,
    config: &Path,
    key: &str,
    value: &str,
    origin: &str,
) -> Result<Override, String> {
    check_value(value)?;
    let segments = parse_key(key)?;
    let mut file = normalize_path(config);
    let mut first = 0;
    loop {
        let loaded = files.read(&file).map_err(|e| e.to_string())?;
        let root = ron_tree::parse(&loaded.text)
            .map_err(|e| format!("{}: does not scan: {e}", file.display()))?;
        let mut node = &root;
        let mut follow = None;
        for k in first..segments.len() {
            if k > first
                && let Some(name) = node.as_plain_string(&loaded.text)
            {
                let next = resolve_path(&file, name);
                if next.extension().is_some_and(|x| x == "ron") && next.is_file() {
                    follow = Some((normalize_path(next), k));
                    break;
                }
            }
            let missing = match walk(node, &segments[k..k + 1]) {
                Ok(Target::Value(n)) => {
                    node = n;
                    continue;
                }
                // A field left at its default: added, if it is the last key.
                Ok(Target::Missing { .. }) if k + 1 == segments.len() => break,
                Ok(Target::Missing { name, .. }) => format!("no key `{name}`"),
                Err(e) => e,
            };
            let at = key_text(&segments[first..k]);
            let missing = missing.replace(" at the top of the file", "");
            let e = if at.is_empty() {
                format!("{missing} at the top of the file")
            } else {
                format!(
                    "{} under `{at}`",
                    missing.split(" under ").next().unwrap_or(&missing)
                )
            };
            return Err(format!("{}: {e}", file.display()));
        }
        if let Some((next, k)) = follow {
            (file, first) = (next, k);
            continue;
        }
        return Ok(Override {
            file,
            key: key_text(&segments[first..]),
            value: value.to_string(),
            origin: origin.to_string(),
        });
    }
}

/// The overrides as the value of [`OVERRIDES_ENV`].
pub fn encode(overrides: &[Override]) -> String {
    ron::to_string(overrides).expect("plain strings serialize")
}

/// [`OVERRIDES_ENV`]'s value back into overrides.
pub fn decode(text: &str) -> Result<Vec<Override>, String> {
    ron::from_str(text).map_err(|e| format!("{OVERRIDES_ENV}: {e}"))
}

/// An override applied to a file's text: where its value now is, for errors.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    pub file: PathBuf,
    pub key: String,
    pub origin: String,
    /// 1-based lines of the new value.
    pub lines: Range<usize>,
}

/// Applies every override of `file` to `text`, in order.
pub fn apply_all(
    file: &Path,
    text: &str,
    overrides: &[Override],
) -> Result<(String, Vec<Applied>), (String, String)> {
    let mut text = text.to_string();
    let mut applied = Vec::new();
    for o in overrides.iter().filter(|o| o.file == file) {
        let (next, at) = apply(&text, &o.key, &o.value).map_err(|e| (o.origin.clone(), e))?;
        text = next;
        applied.push(Applied {
            file: file.to_path_buf(),
            key: o.key.clone(),
            origin: o.origin.clone(),
            lines: ron_tree::line_of(&text, at.start)..ron_tree::line_of(&text, at.end) + 1,
        });
    }
    Ok((text, applied))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "// gains\n(\n    gains: (gain_k: 0.05, exponent_k: 15), // K\n    initial: [Deg([90, 10]), Deg([-90, 10])],\n    options: (goal_tolerance: 0.01),\n    empty: (),\n)\n";

    #[test]
    fn a_value_is_replaced_in_place_and_nothing_else_changes() {
        let (out, at) = apply(TEXT, "gains.gain_k", "0.1").unwrap();
        assert_eq!(out, TEXT.replace("gain_k: 0.05", "gain_k: 0.1"));
        assert_eq!(&out[at], "0.1");
        let (out, _) = apply(TEXT, "initial[1]", "Deg([-80, 20])").unwrap();
        assert_eq!(out, TEXT.replace("Deg([-90, 10])", "Deg([-80, 20])"));
        let (out, _) = apply(TEXT, "initial.0.1", "11").unwrap();
        assert_eq!(out, TEXT.replace("[90, 10]", "[90, 11]"));
    }

    #[test]
    fn a_field_left_at_its_default_is_added_on_the_same_line() {
        let (out, at) = apply(TEXT, "options.max_speed", "2.5").unwrap();
        assert_eq!(
            out,
            TEXT.replace(
                "(goal_tolerance: 0.01)",
                "(goal_tolerance: 0.01, max_speed: 2.5)"
            )
        );
        assert_eq!(&out[at], "2.5");
        let (out, _) = apply(TEXT, "empty.x", "1").unwrap();
        assert!(out.contains("empty: (x: 1),"));
        let (out, _) = apply(TEXT, "clearance", "(enabled: true)").unwrap();
        assert!(
            out.contains("empty: (), clearance: (enabled: true),\n)"),
            "{out}"
        );
        assert_eq!(out.lines().count(), TEXT.lines().count());
        // A comma inside a comment after the last field is not the trailing comma.
        let (out, _) = apply("(a: 1 // b, c\n)", "d", "2").unwrap();
        assert_eq!(out, "(a: 1, d: 2 // b, c\n)");
        let (out, _) = apply("(a: 1, // b, c\n)", "d", "2").unwrap();
        assert_eq!(out, "(a: 1, d: 2, // b, c\n)");
    }

    #[test]
    fn wrong_keys_and_values_are_errors() {
        assert!(
            apply(TEXT, "gains.nope.x", "1")
                .unwrap_err()
                .contains("no key `nope` under `gains`")
        );
        assert!(
            apply(TEXT, "initial[5]", "1")
                .unwrap_err()
                .contains("no element [5]")
        );
        assert!(apply(TEXT, "gains.gain_k", "0.1), x: (2").is_err());
        assert!(apply(TEXT, "gains.gain_k", "1 2").is_err());
        assert!(apply(TEXT, "gains.gain_k", "0.1 // rest of the line").is_err());
        assert!(apply(TEXT, "gains.gain_k", "/* x */ 0.1").is_err());
        assert!(apply(TEXT, "gains.gain_k", "").is_err());
        assert!(apply(TEXT, "gains..gain_k", "1").is_err());
        assert!(apply(TEXT, "gains[x]", "1").is_err());
    }

    #[test]
    fn split_set_needs_a_process_a_key_and_a_value() {
        assert_eq!(
            split_set("planner.scenario.gains.k=0.1").unwrap(),
            ("planner", "scenario.gains.k", "0.1")
        );
        assert!(split_set("planner=1").is_err());
        assert!(split_set("planner.k").is_err());
    }

    #[test]
    fn resolve_follows_a_key_that_names_another_file() {
        let dir = tempfile::tempdir().unwrap();
        let conf = dir.path().join("planner");
        std::fs::create_dir_all(&conf).unwrap();
        std::fs::create_dir_all(dir.path().join("scenarios")).unwrap();
        std::fs::write(
            conf.join("p.ron"),
            "(scenario: \"../scenarios/s.ron\", max_state_age: 0.05)",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("scenarios/s.ron"),
            "(name: \"s\", planner: (gains: (gain_k: 0.05)))",
        )
        .unwrap();
        let mut files = FileSet::new();
        let o = resolve(
            &mut files,
            &conf.join("p.ron"),
            "scenario.planner.gains.gain_k",
            "0.1",
            "--set x",
        )
        .unwrap();
        assert_eq!(o.file, normalize_path(dir.path().join("scenarios/s.ron")));
        assert_eq!(o.key, "planner.gains.gain_k");
        let o = resolve(&mut files, &conf.join("p.ron"), "max_state_age", "0.1", "o").unwrap();
        assert_eq!(
            (o.file, o.key.as_str()),
            (normalize_path(conf.join("p.ron")), "max_state_age")
        );
        // The string itself may be replaced (another scenario), and a missing key is named.
        let o = resolve(
            &mut files,
            &conf.join("p.ron"),
            "scenario",
            "\"../x.ron\"",
            "o",
        )
        .unwrap();
        assert_eq!(o.key, "scenario");
        let e = resolve(
            &mut files,
            &conf.join("p.ron"),
            "scenario.planner.nope.k",
            "1",
            "o",
        )
        .unwrap_err();
        assert!(
            e.contains("s.ron") && e.contains("no key `nope` under `planner`"),
            "{e}"
        );
    }

    #[test]
    fn a_file_set_reads_the_changed_text_and_names_the_set_in_its_errors() {
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct Gains {
            gain_k: f64,
        }
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct File {
            gains: Gains,
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.ron");
        std::fs::write(&path, "// c\n(\n    gains: (gain_k: 0.05),\n)\n").unwrap();
        let set = |key: &str, value: &str| {
            FileSet::with_overrides(vec![Override {
                file: path.clone(),
                key: key.into(),
                value: value.into(),
                origin: format!("--set p.{key}={value}"),
            }])
        };
        let mut files = set("gains.gain_k", "0.1");
        let (f, loaded) = files.load::<File>(&path).unwrap();
        assert_eq!(f.gains.gain_k, 0.1);
        assert!(loaded.text.contains("gain_k: 0.1") && loaded.text.starts_with("// c"));
        for (key, value) in [("gains.gain_k", "\"x\""), ("gains.gain_m", "1")] {
            let e = set(key, value).load::<File>(&path).unwrap_err().to_string();
            assert!(
                e.contains(&format!("(the value set by --set p.{key}={value})")),
                "{e}"
            );
            assert!(e.contains("a.ron:3:"), "{e}");
        }
        let e = set("nope.x", "1")
            .load::<File>(&path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--set p.nope.x=1: no key `nope`"), "{e}");
        // An error elsewhere in the file is not blamed on the set.
        std::fs::write(&path, "(\n    gains: (gain_k: 0.05),\n    extra: 1,\n)\n").unwrap();
        let e = set("gains.gain_k", "0.2")
            .load::<File>(&path)
            .unwrap_err()
            .to_string();
        assert!(!e.contains("set by"), "{e}");
    }

    #[test]
    fn overrides_survive_the_environment() {
        let o = vec![Override {
            file: "/a/b.ron".into(),
            key: "x[0].y".into(),
            value: "\"q\\\"\"".into(),
            origin: "--set p.x[0].y=\"q\\\"\"".into(),
        }];
        assert_eq!(decode(&encode(&o)).unwrap(), o);
        assert!(decode("garbage").is_err());
    }
}
