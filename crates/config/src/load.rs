//! Loading RON files with errors that name file, line, column and key.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::overrides::{Applied, Override, apply_all};

/// A configuration problem, located as precisely as the source allows.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ConfigError {
    /// The file (as given to the loader).
    pub file: PathBuf,
    /// 1-based line and column, when known.
    pub line: Option<usize>,
    pub column: Option<usize>,
    /// Dotted key path, e.g. `gains.m` or `arms[1].joints[3].d`; empty for file-level errors.
    pub key: String,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(col) = self.column {
                write!(f, ":{col}")?;
            }
        }
        if self.key.is_empty() {
            write!(f, ": {}", self.message)
        } else {
            write!(f, ": key `{}`: {}", self.key, self.message)
        }
    }
}

impl ConfigError {
    /// A file-level error (missing file, unreadable, ...).
    pub fn file(file: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        ConfigError {
            file: file.into(),
            line: None,
            column: None,
            key: String::new(),
            message: message.into(),
        }
    }
}

/// A file's path and text, kept so that later errors can be located and the text can be
/// republished verbatim (LAUNCH_CONFIG).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedFile {
    pub path: PathBuf,
    pub text: String,
}

impl LoadedFile {
    /// Reads a regular file. Anything else (a FIFO, a device, a directory) is an error, not
    /// a wait: it is opened without blocking and checked before a byte is read.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        use std::io::Read as _;
        use std::os::unix::fs::OpenOptionsExt as _;
        let path = path.as_ref();
        let cannot = |e: std::io::Error| ConfigError::file(path, format!("cannot read: {e}"));
        // O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer.
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(path)
            .map_err(cannot)?;
        let kind = file.metadata().map_err(cannot)?.file_type();
        if !kind.is_file() {
            return Err(ConfigError::file(
                path,
                format!("not a regular file ({})", file_kind(kind)),
            ));
        }
        let mut text = String::new();
        file.read_to_string(&mut text).map_err(cannot)?;
        Ok(LoadedFile {
            path: path.to_path_buf(),
            text,
        })
    }

    /// Starts a validator for semantic checks on what was parsed from this file.
    pub fn validator(&self) -> Validator<'_> {
        Validator {
            file: self,
            errors: Vec::new(),
        }
    }

    /// Resolves a path written inside this file (relative to the file's folder).
    pub fn resolve(&self, relative: impl AsRef<Path>) -> PathBuf {
        resolve_path(&self.path, relative)
    }
}

/// What a file that is not a regular file is, for errors.
pub fn file_kind(kind: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if kind.is_dir() {
        "a directory"
    } else if kind.is_fifo() {
        "a FIFO"
    } else if kind.is_socket() {
        "a socket"
    } else if kind.is_char_device() {
        "a character device"
    } else if kind.is_block_device() {
        "a block device"
    } else if kind.is_file() {
        "a regular file"
    } else {
        "not a file"
    }
}

/// Resolves `relative` against the folder of `config_file` (absolute paths stay).
pub fn resolve_path(config_file: impl AsRef<Path>, relative: impl AsRef<Path>) -> PathBuf {
    let relative = relative.as_ref();
    if relative.is_absolute() {
        return relative.to_path_buf();
    }
    match config_file.as_ref().parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(relative),
        _ => relative.to_path_buf(),
    }
}

fn options() -> ron::Options {
    // IMPLICIT_SOME: optional settings can be written without `Some(...)`.
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

/// Reads and deserializes `path`. The returned [`LoadedFile`] keeps the text for
/// [`Validator`] and for republishing.
pub fn load<T: DeserializeOwned>(path: impl AsRef<Path>) -> Result<(T, LoadedFile), ConfigError> {
    let file = LoadedFile::read(path)?;
    let value = load_str(&file.path, &file.text)?;
    Ok((value, file))
}

/// Deserializes RON `text` that came from `path` (used for error messages only).
pub fn load_str<T: DeserializeOwned>(path: impl AsRef<Path>, text: &str) -> Result<T, ConfigError> {
    let path = path.as_ref();
    let spanned = |e: ron::error::SpannedError, key: String| ConfigError {
        file: path.to_path_buf(),
        line: Some(e.span.start.line),
        column: Some(e.span.start.col),
        key,
        message: e.code.to_string(),
    };
    let mut de = ron::Deserializer::from_str_with_options(text, &options())
        .map_err(|e| spanned(e, String::new()))?;
    let value: T = match serde_path_to_error::deserialize(&mut de) {
        Ok(v) => v,
        Err(e) => {
            let key = clean_path(&e.path().to_string());
            let code = e.into_inner();
            return Err(spanned(de.span_error(code), key));
        }
    };
    de.end()
        .map_err(|code| spanned(de.span_error(code), String::new()))?;
    Ok(value)
}

/// serde_path_to_error writes `?` for an unknown position and `.` before fields.
fn clean_path(p: &str) -> String {
    if p == "." || p == "?" {
        String::new()
    } else {
        p.to_string()
    }
}

/// Collects semantic errors for one file; each error is located by its key path.
pub struct Validator<'a> {
    file: &'a LoadedFile,
    errors: Vec<ConfigError>,
}

impl<'a> Validator<'a> {
    /// Records an error at `key` (dotted path, `[i]` for sequence elements).
    pub fn error(&mut self, key: impl Into<String>, message: impl Into<String>) {
        let key = key.into();
        let pos = locate_key(&self.file.text, &key);
        self.errors.push(ConfigError {
            file: self.file.path.clone(),
            line: pos.map(|p| p.0),
            column: pos.map(|p| p.1),
            key,
            message: message.into(),
        });
    }

    /// Checks `ok`; otherwise records `message` at `key`.
    pub fn check(&mut self, ok: bool, key: impl Into<String>, message: impl FnOnce() -> String) {
        if !ok {
            self.error(key, message());
        }
    }

    /// A finite number, else an error at `key`.
    pub fn finite(&mut self, key: &str, value: f64) -> bool {
        let ok = value.is_finite();
        self.check(ok, key, || format!("must be a finite number, got {value}"));
        ok
    }

    /// `value > 0` (and finite).
    pub fn positive(&mut self, key: &str, value: f64) -> bool {
        let ok = value.is_finite() && value > 0.0;
        self.check(ok, key, || format!("must be > 0, got {value}"));
        ok
    }

    /// `lo <= value <= hi` (and finite).
    pub fn in_range(&mut self, key: &str, value: f64, lo: f64, hi: f64) -> bool {
        let ok = value.is_finite() && value >= lo && value <= hi;
        self.check(ok, key, || format!("must be in [{lo}, {hi}], got {value}"));
        ok
    }

    /// A duration in seconds within `range`, else an error at `key`.
    pub fn seconds(
        &mut self,
        key: &str,
        value: f64,
        range: crate::SecondsRange,
    ) -> Option<std::time::Duration> {
        match range.check(value) {
            Ok(d) => Some(d),
            Err(why) => {
                self.error(key, why);
                None
            }
        }
    }

    /// Checks a module's channel names, each at its key: a usable LCM channel name (not
    /// empty, at most 63 bytes, no whitespace or control characters), not one the runtime
    /// reserves, and every one distinct (an output on an input would feed a module its own
    /// messages; one channel per arm is how a message is matched to its arm).
    pub fn channel_names<K: Into<String> + Clone>(&mut self, channels: &[(K, &str)]) {
        const RESERVED: [&str; 4] = [
            "MODULE_STATUS",
            "STACK_CONTROL",
            "LAUNCH_STATUS",
            "LAUNCH_CONFIG",
        ];
        for (i, (key, name)) in channels.iter().enumerate() {
            let problem = if name.is_empty() {
                Some("a channel name must not be empty".to_string())
            } else if name.len() > 63 {
                Some(format!("`{name}` is longer than 63 bytes (LCM's limit)"))
            } else if name.chars().any(|c| c.is_control() || c.is_whitespace()) {
                Some(format!(
                    "`{name}` contains whitespace or control characters"
                ))
            } else if RESERVED.contains(name) {
                Some(format!("`{name}` is reserved for the runtime"))
            } else if channels[..i].iter().any(|(_, other)| other == name) {
                Some(format!(
                    "channel `{name}` is used twice; every channel must be distinct"
                ))
            } else {
                None
            };
            if let Some(problem) = problem {
                self.error(key.clone(), problem);
            }
        }
    }

    /// Adds errors found elsewhere (e.g. in a file this one names).
    pub fn extend(&mut self, errors: impl IntoIterator<Item = ConfigError>) {
        self.errors.extend(errors);
    }

    pub fn is_ok(&self) -> bool {
        self.errors.is_empty()
    }

    /// The first error (the others are in [`Validator::into_errors`]), or Ok.
    pub fn finish(self) -> Result<(), ConfigError> {
        match self.errors.into_iter().next() {
            None => Ok(()),
            Some(e) => Err(e),
        }
    }

    pub fn into_errors(self) -> Vec<ConfigError> {
        self.errors
    }
}

/// Best-effort position (line, column; 1-based) of a dotted key path in RON text: each
/// field name is searched as `name:` after the previous one, and `[i]` selects the i-th
/// element of the sequence that follows. Comments and strings are skipped.
pub fn locate_key(text: &str, key: &str) -> Option<(usize, usize)> {
    let bytes = text.as_bytes();
    let mut pos = 0usize;
    let mut found = None;
    for segment in split_key(key) {
        match segment {
            Segment::Field(name) => {
                let at = find_field(bytes, pos, name)?;
                found = Some(at);
                pos = at + name.len();
            }
            Segment::Index(i) => {
                let at = find_element(bytes, pos, i)?;
                found = Some(at);
                pos = at;
            }
        }
    }
    found.map(|at| line_col(text, at))
}

enum Segment<'k> {
    Field(&'k str),
    Index(usize),
}

fn split_key(key: &str) -> Vec<Segment<'_>> {
    let mut out = Vec::new();
    for part in key.split('.').filter(|s| !s.is_empty()) {
        let (name, rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if !name.is_empty() {
            out.push(Segment::Field(name));
        }
        for idx in rest.split('[').filter(|s| !s.is_empty()) {
            if let Ok(i) = idx.trim_end_matches(']').parse() {
                out.push(Segment::Index(i));
            }
        }
    }
    out
}

/// Iterates over byte offsets of code (not comments, not string contents).
fn code_offsets(bytes: &[u8], start: usize) -> impl Iterator<Item = usize> + '_ {
    let mut i = start;
    std::iter::from_fn(move || {
        loop {
            if i >= bytes.len() {
                return None;
            }
            match bytes[i] {
                b'/' if bytes.get(i + 1) == Some(&b'/') => {
                    while i < bytes.len() && bytes[i] != b'\n' {
                        i += 1;
                    }
                }
                b'/' if bytes.get(i + 1) == Some(&b'*') => {
                    i += 2;
                    while i + 1 < bytes.len() && !(bytes[i] == b'*' && bytes[i + 1] == b'/') {
                        i += 1;
                    }
                    i += 2;
                }
                b'"' => {
                    // The opening quote is code (a string can be a sequence element); what
                    // follows up to the closing quote is not.
                    let at = i;
                    i += 1;
                    while i < bytes.len() && bytes[i] != b'"' {
                        if bytes[i] == b'\\' {
                            i += 1;
                        }
                        i += 1;
                    }
                    i += 1;
                    return Some(at);
                }
                _ => {
                    let at = i;
                    i += 1;
                    return Some(at);
                }
            }
        }
    })
}

fn is_ident(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

/// `name:` (a struct field), or `"name":` (a map key; the offset is the opening quote's).
fn find_field(bytes: &[u8], start: usize, name: &str) -> Option<usize> {
    let n = name.as_bytes();
    for at in code_offsets(bytes, start) {
        let end = if bytes[at] == b'"' {
            let inner = at + 1;
            (bytes[inner..].starts_with(n) && bytes.get(inner + n.len()) == Some(&b'"'))
                .then_some(inner + n.len() + 1)
        } else {
            (bytes[at..].starts_with(n) && (at == 0 || !is_ident(bytes[at - 1])))
                .then_some(at + n.len())
        };
        if let Some(end) = end {
            let mut j = end;
            while j < bytes.len() && bytes[j].is_ascii_whitespace() {
                j += 1;
            }
            if bytes.get(j) == Some(&b':') {
                return Some(at);
            }
        }
    }
    None
}

/// Offset of the `index`-th element of the first sequence (`[...]`) at or after `start`.
fn find_element(bytes: &[u8], start: usize, index: usize) -> Option<usize> {
    let mut depth = 0i32;
    let mut count = 0usize;
    let mut expecting = false;
    for at in code_offsets(bytes, start) {
        let b = bytes[at];
        if b.is_ascii_whitespace() {
            continue;
        }
        if depth == 0 {
            if b == b'[' {
                depth = 1;
                expecting = true;
            }
            continue;
        }
        if depth == 1 && expecting && b != b']' && b != b',' {
            if count == index {
                return Some(at);
            }
            expecting = false;
        }
        match b {
            b'[' | b'(' | b'{' => depth += 1,
            b']' | b')' | b'}' => {
                depth -= 1;
                if depth == 0 {
                    return None;
                }
            }
            b',' if depth == 1 => {
                count += 1;
                expecting = true;
            }
            _ => {}
        }
    }
    None
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |nl| offset - nl - 1) + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        k: f64,
        m: f64,
        #[serde(default)]
        note: Option<String>,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Top {
        name: String,
        gains: Gains,
        points: Vec<(f64, f64)>,
    }

    const GOOD: &str = "(\n    name: \"x\",\n    gains: (k: 2, m: 0.2, note: \"n\"),\n    points: [(0, 1), (2, 3), (4, 5)],\n)\n";

    #[test]
    fn parses_integers_as_floats_and_implicit_some() {
        let t: Top = load_str("a.ron", GOOD).unwrap();
        assert_eq!(t.gains.k, 2.0);
        assert_eq!(t.gains.note.as_deref(), Some("n"));
        assert_eq!(t.points[2], (4.0, 5.0));
    }

    #[test]
    fn unknown_key_names_file_line_column_and_key() {
        let text = GOOD.replace("m: 0.2", "mm: 0.2");
        let e = load_str::<Top>("cfg/a.ron", &text).unwrap_err();
        assert_eq!(e.file, PathBuf::from("cfg/a.ron"));
        assert_eq!(e.line, Some(3));
        assert!(e.column.is_some());
        assert!(e.key.starts_with("gains"), "{e}");
        assert!(e.message.contains("mm"), "{e}");
        assert!(e.to_string().starts_with("cfg/a.ron:3:"), "{e}");
    }

    #[test]
    fn syntax_error_has_line_and_column() {
        let text = GOOD.replace("k: 2,", "k: 2,,");
        let e = load_str::<Top>("a.ron", &text).unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert!(e.column.unwrap() > 10, "{e}");
    }

    #[test]
    fn wrong_type_names_key() {
        let text = GOOD.replace("k: 2", "k: \"two\"");
        let e = load_str::<Top>("a.ron", &text).unwrap_err();
        assert_eq!(e.key, "gains.k", "{e}");
        assert_eq!(e.line, Some(3));
    }

    #[test]
    fn trailing_characters_are_an_error() {
        let e = load_str::<Top>("a.ron", &format!("{GOOD} )")).unwrap_err();
        assert!(e.line.is_some(), "{e}");
    }

    #[test]
    fn missing_file_is_named() {
        let e = load::<Top>("/nonexistent/x.ron").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.ron"), "{e}");
        assert!(e.message.contains("cannot read"));
    }

    #[test]
    fn a_fifo_or_a_directory_is_an_error_not_a_wait() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("launch.ron");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
        // No writer ever opens it: a blocking open or read would hang this test.
        let e = load::<Top>(&fifo).unwrap_err();
        assert!(e.message.contains("not a regular file (a FIFO)"), "{e}");
        assert!(e.to_string().starts_with(fifo.to_str().unwrap()), "{e}");
        let e = load::<Top>(dir.path()).unwrap_err();
        assert!(e.message.contains("a directory"), "{e}");
    }

    #[test]
    fn validator_locates_keys() {
        let file = LoadedFile {
            path: "a.ron".into(),
            text: GOOD.to_string(),
        };
        let mut v = file.validator();
        v.in_range("gains.m", 1.5, 0.0, 1.0);
        v.error("points[2]", "bad point");
        v.error("points[0]", "bad point");
        let errs = v.into_errors();
        assert_eq!((errs[0].line, errs[0].column), (Some(3), Some(19)));
        assert!(errs[0].message.contains("1.5"));
        assert_eq!((errs[1].line, errs[1].column), (Some(4), Some(30)));
        assert_eq!((errs[2].line, errs[2].column), (Some(4), Some(14)));
    }

    #[test]
    fn channel_names_are_checked_and_distinct() {
        let file = LoadedFile {
            path: "a.ron".into(),
            text: "(a: \"X\", b: \"X\")".into(),
        };
        let mut v = file.validator();
        v.channel_names(&[
            ("a", "X"),
            ("b", "X"),
            ("c", ""),
            ("d", "MODULE_STATUS"),
            ("e", "A B"),
            ("f", "OK"),
        ]);
        let keys: Vec<String> = v.into_errors().into_iter().map(|e| e.key).collect();
        assert_eq!(keys, ["b", "c", "d", "e"]);
    }

    #[test]
    fn locate_finds_string_elements() {
        let text = "(after: [\"a\", \"b,c\", \"d\"])";
        assert_eq!(locate_key(text, "after[2]"), Some((1, 22)));
        assert_eq!(locate_key(text, "after[1]"), Some((1, 15)));
    }

    #[test]
    fn locate_finds_quoted_map_keys() {
        let text = "(routes: {\n  \"A\": \"x\",\n  \"EE_STATE\": \"EE_STATE:\"})";
        assert_eq!(locate_key(text, "routes.EE_STATE"), Some((3, 3)));
        assert_eq!(locate_key(text, "routes.A"), Some((2, 3)));
    }

    #[test]
    fn locate_skips_comments_and_strings() {
        let text = "// m: 1\n(name: \"m: x\", /* m: */ m: 3)";
        assert_eq!(locate_key(text, "m"), Some((2, 25)));
    }

    #[test]
    fn resolve_is_relative_to_the_file() {
        assert_eq!(
            resolve_path("config/a/b.ron", "../c.ron"),
            PathBuf::from("config/a/../c.ron")
        );
        assert_eq!(resolve_path("b.ron", "c.ron"), PathBuf::from("c.ron"));
        assert_eq!(
            resolve_path("x/b.ron", "/abs.ron"),
            PathBuf::from("/abs.ron")
        );
    }
}

/// Every file a process read for its configuration, each read once: a module config names a
/// scenario, the scenario names a robot description, and two loaders asking for the same
/// file get the same text. Paths are normalised lexically (`a/b/../c.ron` is `a/c.ron`).
/// The launcher republishes these texts (LAUNCH_CONFIG); [`FileSet::from_texts`] serves them
/// back from a log instead of the disk, so a replay loads exactly what the run loaded.
#[derive(Debug, Default, Clone)]
pub struct FileSet {
    files: Vec<LoadedFile>,
    recorded: Option<Vec<LoadedFile>>,
    /// `--set` overrides, applied to a file's text as it is read from the disk.
    overrides: Vec<Override>,
    applied: Vec<Applied>,
}

/// `a/./b/../c` → `a/c` without touching the file system (`..` at the start is kept).
pub fn normalize_path(path: impl AsRef<Path>) -> PathBuf {
    use std::path::Component;
    let mut out: Vec<Component<'_>> = Vec::new();
    for c in path.as_ref().components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir) => {}
                _ => out.push(c),
            },
            _ => out.push(c),
        }
    }
    let p: PathBuf = out.iter().collect();
    if p.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        p
    }
}

impl FileSet {
    pub fn new() -> Self {
        FileSet::default()
    }

    /// A set that reads only from `texts` (path, text), never from the disk.
    pub fn from_texts(texts: impl IntoIterator<Item = (PathBuf, String)>) -> Self {
        let recorded = texts
            .into_iter()
            .map(|(path, text)| LoadedFile {
                path: normalize_path(path),
                text,
            })
            .collect();
        FileSet {
            recorded: Some(recorded),
            ..FileSet::default()
        }
    }

    /// A set that applies `overrides` to each file it reads from the disk (the texts it
    /// keeps, and so LAUNCH_CONFIG's, are the changed ones).
    pub fn with_overrides(overrides: Vec<Override>) -> Self {
        FileSet {
            overrides: overrides
                .into_iter()
                .map(|o| Override {
                    file: normalize_path(&o.file),
                    ..o
                })
                .collect(),
            ..FileSet::default()
        }
    }

    /// `e` with the `--set` named when it is located in a value an override changed (its
    /// key, under it, or on its lines).
    pub fn attribute(&self, mut e: ConfigError) -> ConfigError {
        let file = normalize_path(&e.file);
        let hit = self.applied.iter().find(|a| {
            a.file == file
                && (e.key == a.key
                    || e.key.starts_with(&format!("{}.", a.key))
                    || e.key.starts_with(&format!("{}[", a.key))
                    || e.line.is_some_and(|l| a.lines.contains(&l)))
        });
        if let Some(a) = hit
            && !e
                .message
                .ends_with(&format!("(the value set by {})", a.origin))
        {
            e.message = format!("{} (the value set by {})", e.message, a.origin);
        }
        e
    }

    /// Reads `path` (once) and deserializes it.
    pub fn load<T: DeserializeOwned>(
        &mut self,
        path: impl AsRef<Path>,
    ) -> Result<(T, LoadedFile), ConfigError> {
        let file = self.read(path)?;
        let value = load_str(&file.path, &file.text).map_err(|e| self.attribute(e))?;
        Ok((value, file))
    }

    /// Reads `path` (once) and returns its text.
    pub fn read(&mut self, path: impl AsRef<Path>) -> Result<LoadedFile, ConfigError> {
        let path = normalize_path(path);
        if let Some(f) = self.files.iter().find(|f| f.path == path) {
            return Ok(f.clone());
        }
        let file = match &self.recorded {
            Some(recorded) => recorded
                .iter()
                .find(|f| f.path == path)
                .cloned()
                .ok_or_else(|| {
                    ConfigError::file(&path, "not among the recorded configuration files")
                })?,
            None => {
                let mut file = LoadedFile::read(&path)?;
                let (text, applied) = apply_all(&path, &file.text, &self.overrides)
                    .map_err(|(origin, e)| ConfigError::file(&path, format!("{origin}: {e}")))?;
                file.text = text;
                self.applied.extend(applied);
                file
            }
        };
        self.files.push(file.clone());
        Ok(file)
    }

    /// The files read so far, in the order they were first read.
    pub fn files(&self) -> &[LoadedFile] {
        &self.files
    }
}

#[cfg(test)]
mod fileset_tests {
    use super::*;

    #[test]
    fn a_file_is_read_once_and_listed_once() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.ron");
        std::fs::write(&p, "(x: 1)").unwrap();
        let mut set = FileSet::new();
        let first = set.read(&p).unwrap();
        std::fs::write(&p, "(x: 2)").unwrap();
        let again = set
            .read(dir.path().join("sub").join("..").join(".").join("a.ron"))
            .unwrap();
        assert_eq!(first.text, again.text, "cached text, not re-read");
        assert_eq!(set.files().len(), 1);
    }

    #[test]
    fn recorded_texts_are_served_instead_of_the_disk() {
        let mut set =
            FileSet::from_texts([(PathBuf::from("config/x/../a.ron"), "(x: 1)".to_string())]);
        assert_eq!(set.read("config/a.ron").unwrap().text, "(x: 1)");
        let e = set.read("config/b.ron").unwrap_err();
        assert!(e.to_string().contains("config/b.ron"), "{e}");
    }

    #[test]
    fn normalize_is_lexical() {
        assert_eq!(normalize_path("a/./b/../c.ron"), PathBuf::from("a/c.ron"));
        assert_eq!(normalize_path("../a/../../b"), PathBuf::from("../../b"));
        assert_eq!(normalize_path("/x/../y"), PathBuf::from("/y"));
    }
}
