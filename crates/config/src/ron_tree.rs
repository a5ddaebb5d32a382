//! A structural view of RON text: every value with its byte span, struct fields by name,
//! sequence elements by index. Comments and whitespace are skipped, never interpreted; the
//! text itself is not changed. What it is for: editing one value in place (`--set`, see
//! [`crate::overrides`]) so that comments, layout and every other line stay as they were, and
//! walking two files key by key (`dualarm config-diff`). Deserializing stays serde's.

use std::ops::Range;

/// One value of the text.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// Bytes of the value, from its first character to its last.
    pub span: Range<usize>,
    pub kind: Kind,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    /// `(a: 1, b: 2)` or `Name(a: 1)`; also `()`. `close` is the offset of `)`.
    Struct {
        name: Option<String>,
        fields: Vec<Field>,
        close: usize,
    },
    /// `(1, 2)`, `Deg(90)`, `Some(x)`: elements without names.
    Tuple {
        name: Option<String>,
        elements: Vec<Node>,
        close: usize,
    },
    /// `[1, 2]`.
    List { elements: Vec<Node>, close: usize },
    /// `{"a": 1}`.
    Map { entries: Vec<(Node, Node)> },
    /// A number, string, character, `true`/`false`, or a unit variant (`None`, `XY`).
    Leaf,
}

/// A named field of a struct.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    /// Where the name starts (for line numbers).
    pub name_at: usize,
    pub value: Node,
}

/// Why the text is not RON this scanner understands: the byte offset and what was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at byte {at}: {message}")]
pub struct ScanError {
    pub at: usize,
    pub message: String,
}

/// The one value of `text` (attributes such as `#![enable(...)]` before it are skipped).
pub fn parse(text: &str) -> Result<Node, ScanError> {
    let mut s = Scanner {
        b: text.as_bytes(),
        i: 0,
    };
    s.skip();
    while s.b[s.i..].starts_with(b"#!") {
        while s.i < s.b.len() && s.b[s.i] != b']' {
            s.i += 1;
        }
        s.i += 1;
        s.skip();
    }
    let node = s.value()?;
    s.skip();
    if s.i < s.b.len() {
        return Err(s.error("nothing after the value"));
    }
    Ok(node)
}

impl Node {
    /// The field `name` of a struct (through a one-element wrapper such as `Some(...)`).
    pub fn field(&self, name: &str) -> Option<&Node> {
        match &self.unwrapped().kind {
            Kind::Struct { fields, .. } => fields.iter().find(|f| f.name == name).map(|f| &f.value),
            _ => None,
        }
    }

    /// Element `i` of a list or tuple (through a one-element wrapper such as `Deg([...])`).
    pub fn element(&self, i: usize) -> Option<&Node> {
        match &self.kind {
            Kind::List { elements, .. } => elements.get(i),
            Kind::Tuple { elements, .. } if elements.len() == 1 => elements[0].element(i),
            Kind::Tuple { elements, .. } => elements.get(i),
            _ => None,
        }
    }

    /// The value inside `Some(x)`, `Name(x)` with one element; `self` otherwise.
    pub fn unwrapped(&self) -> &Node {
        match &self.kind {
            Kind::Tuple { elements, .. } if elements.len() == 1 => elements[0].unwrapped(),
            _ => self,
        }
    }

    /// The string's contents if this is a plain `"..."` string without escapes.
    pub fn as_plain_string<'t>(&self, text: &'t str) -> Option<&'t str> {
        let s = &text[self.span.clone()];
        (self.kind == Kind::Leaf && s.len() >= 2 && s.starts_with('"') && s.ends_with('"'))
            .then(|| &s[1..s.len() - 1])
            .filter(|inner| !inner.contains('\\') && !inner.contains('"'))
    }
}

struct Scanner<'t> {
    b: &'t [u8],
    i: usize,
}

impl Scanner<'_> {
    fn error(&self, message: &str) -> ScanError {
        ScanError {
            at: self.i,
            message: message.to_string(),
        }
    }

    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    /// Skips whitespace and comments (`//` to the end of the line, nested `/* */`).
    fn skip(&mut self) {
        loop {
            while self.peek().is_some_and(|c| c.is_ascii_whitespace()) {
                self.i += 1;
            }
            if self.b[self.i..].starts_with(b"//") {
                while self.peek().is_some_and(|c| c != b'\n') {
                    self.i += 1;
                }
            } else if self.b[self.i..].starts_with(b"/*") {
                let mut depth = 0usize;
                while self.i < self.b.len() {
                    if self.b[self.i..].starts_with(b"/*") {
                        depth += 1;
                        self.i += 2;
                    } else if self.b[self.i..].starts_with(b"*/") {
                        depth -= 1;
                        self.i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else {
                        self.i += 1;
                    }
                }
            } else {
                return;
            }
        }
    }

    fn ident(&mut self) -> Option<String> {
        let start = self.i;
        if self.b[start..].starts_with(b"r#") {
            self.i += 2;
        }
        if !self
            .peek()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == b'_')
        {
            self.i = start;
            return None;
        }
        while self
            .peek()
            .is_some_and(|c| c.is_ascii_alphanumeric() || c == b'_')
        {
            self.i += 1;
        }
        Some(String::from_utf8_lossy(&self.b[start..self.i]).into_owned())
    }

    fn value(&mut self) -> Result<Node, ScanError> {
        self.skip();
        let start = self.i;
        let Some(c) = self.peek() else {
            return Err(self.error("a value"));
        };
        let kind = match c {
            b'"' => {
                self.string()?;
                Kind::Leaf
            }
            b'\'' => {
                self.i += 1;
                if self.peek() == Some(b'\\') {
                    self.i += 1;
                }
                self.i += 1;
                while self.peek().is_some_and(|c| c != b'\'') {
                    self.i += 1;
                }
                if self.peek() != Some(b'\'') {
                    return Err(self.error("the end of a character"));
                }
                self.i += 1;
                Kind::Leaf
            }
            b'[' => {
                self.i += 1;
                let (elements, close) = self.sequence(b']')?;
                Kind::List { elements, close }
            }
            b'{' => {
                self.i += 1;
                let mut entries = Vec::new();
                loop {
                    self.skip();
                    if self.peek() == Some(b'}') {
                        self.i += 1;
                        break;
                    }
                    let key = self.value()?;
                    self.skip();
                    if self.peek() != Some(b':') {
                        return Err(self.error("`:` after a map key"));
                    }
                    self.i += 1;
                    let value = self.value()?;
                    entries.push((key, value));
                    if !self.separator(b'}')? {
                        break;
                    }
                }
                Kind::Map { entries }
            }
            b'(' => self.parenthesised(None)?,
            b'r' if self.b[self.i..].starts_with(b"r\"")
                || self.b[self.i..].starts_with(b"r#\"") =>
            {
                self.raw_string()?;
                Kind::Leaf
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let name = self.ident().expect("starts like an identifier");
                let after = self.i;
                self.skip();
                if self.peek() == Some(b'(') {
                    self.parenthesised(Some(name))?
                } else {
                    self.i = after;
                    Kind::Leaf
                }
            }
            c if c.is_ascii_digit() || c == b'-' || c == b'+' || c == b'.' => {
                self.i += 1;
                while let Some(c) = self.peek() {
                    let exponent_sign = (c == b'-' || c == b'+')
                        && matches!(self.b[self.i - 1], b'e' | b'E')
                        && !self.b[start..self.i].starts_with(b"0x");
                    if c.is_ascii_alphanumeric() || c == b'.' || c == b'_' || exponent_sign {
                        self.i += 1;
                    } else {
                        break;
                    }
                }
                Kind::Leaf
            }
            _ => return Err(self.error("a value")),
        };
        Ok(Node {
            span: start..self.i,
            kind,
        })
    }

    fn string(&mut self) -> Result<(), ScanError> {
        self.i += 1;
        while let Some(c) = self.peek() {
            self.i += 1;
            match c {
                b'\\' => self.i += 1,
                b'"' => return Ok(()),
                _ => {}
            }
        }
        Err(self.error("the end of a string"))
    }

    fn raw_string(&mut self) -> Result<(), ScanError> {
        self.i += 1;
        let hashes = self.b[self.i..].iter().take_while(|&&c| c == b'#').count();
        self.i += hashes + 1;
        let mut end = vec![b'"'];
        end.extend(std::iter::repeat_n(b'#', hashes));
        while self.i < self.b.len() {
            if self.b[self.i..].starts_with(&end) {
                self.i += end.len();
                return Ok(());
            }
            self.i += 1;
        }
        Err(self.error("the end of a raw string"))
    }

    /// After an element: `,` (true: more may follow) or the closing byte (false, consumed).
    fn separator(&mut self, close: u8) -> Result<bool, ScanError> {
        self.skip();
        match self.peek() {
            Some(b',') => {
                self.i += 1;
                Ok(true)
            }
            Some(c) if c == close => {
                self.i += 1;
                Ok(false)
            }
            _ => Err(self.error(&format!("`,` or `{}`", close as char))),
        }
    }

    /// Elements up to `close`; the offset of `close`.
    fn sequence(&mut self, close: u8) -> Result<(Vec<Node>, usize), ScanError> {
        let mut elements = Vec::new();
        loop {
            self.skip();
            if self.peek() == Some(close) {
                let at = self.i;
                self.i += 1;
                return Ok((elements, at));
            }
            elements.push(self.value()?);
            self.skip();
            if self.peek() == Some(close) {
                continue;
            }
            if !self.separator(close)? {
                return Ok((elements, self.i - 1));
            }
        }
    }

    /// `(` at the cursor: a struct if the first element is `name:`, else a tuple.
    fn parenthesised(&mut self, name: Option<String>) -> Result<Kind, ScanError> {
        self.i += 1;
        let mut fields = Vec::new();
        let mut elements = Vec::new();
        loop {
            self.skip();
            if self.peek() == Some(b')') {
                let close = self.i;
                self.i += 1;
                return Ok(if elements.is_empty() {
                    Kind::Struct {
                        name,
                        fields,
                        close,
                    }
                } else {
                    Kind::Tuple {
                        name,
                        elements,
                        close,
                    }
                });
            }
            let element_start = self.i;
            let named = match self.ident() {
                Some(field) => {
                    self.skip();
                    if self.peek() == Some(b':') && self.b.get(self.i + 1) != Some(&b':') {
                        self.i += 1;
                        Some(field)
                    } else {
                        self.i = element_start;
                        None
                    }
                }
                None => None,
            };
            match named {
                Some(field) if elements.is_empty() => {
                    let value = self.value()?;
                    fields.push(Field {
                        name: field,
                        name_at: element_start,
                        value,
                    });
                }
                None if fields.is_empty() => elements.push(self.value()?),
                _ => return Err(self.error("named fields and plain elements mixed")),
            }
            self.skip();
            if self.peek() == Some(b')') {
                continue;
            }
            if !self.separator(b')')? {
                unreachable!("a `)` is handled above");
            }
        }
    }
}

/// Every leaf of `text` as (dotted key path, value text), in file order: struct fields as
/// `.name`, list and tuple elements as `[i]`, map entries as `[key]`. A unit wrapper around
/// numbers (`Deg([90, 10])`) stays on each leaf (`initial[0][1]` = `Deg(10)`), so a value
/// is never shown without its unit; `Some(x)` is `x`.
pub fn flatten(text: &str) -> Result<Vec<(String, String)>, ScanError> {
    let root = parse(text)?;
    let mut out = Vec::new();
    flatten_into(text, &root, String::new(), None, &mut out);
    Ok(out)
}

fn flatten_into(
    text: &str,
    node: &Node,
    key: String,
    unit: Option<&str>,
    out: &mut Vec<(String, String)>,
) {
    let leaf = |out: &mut Vec<(String, String)>, n: &Node| {
        let value = &text[n.span.clone()];
        out.push((
            key.clone(),
            match unit {
                Some(u) => format!("{u}({value})"),
                None => value.to_string(),
            },
        ));
    };
    match &node.kind {
        Kind::Leaf => leaf(out, node),
        Kind::Struct { fields, .. } if fields.is_empty() => leaf(out, node),
        Kind::Struct { fields, .. } => {
            for f in fields {
                let k = if key.is_empty() {
                    f.name.clone()
                } else {
                    format!("{key}.{}", f.name)
                };
                flatten_into(text, &f.value, k, unit, out);
            }
        }
        Kind::Tuple { name, elements, .. } if elements.len() == 1 => {
            let unit = match name.as_deref() {
                None | Some("Some") => unit,
                Some(n) => Some(n),
            };
            flatten_into(text, &elements[0], key, unit, out);
        }
        Kind::Tuple { elements, .. } | Kind::List { elements, .. } => {
            if elements.is_empty() {
                leaf(out, node);
            }
            for (i, e) in elements.iter().enumerate() {
                flatten_into(text, e, format!("{key}[{i}]"), unit, out);
            }
        }
        Kind::Map { entries } => {
            if entries.is_empty() {
                leaf(out, node);
            }
            for (k, v) in entries {
                let name = &text[k.span.clone()];
                flatten_into(text, v, format!("{key}[{name}]"), unit, out);
            }
        }
    }
}

/// The first byte of code at or after `at` (whitespace and comments skipped), and its offset.
pub fn next_code_byte(text: &str, at: usize) -> Option<(usize, u8)> {
    let mut s = Scanner {
        b: text.as_bytes(),
        i: at,
    };
    s.skip();
    s.peek().map(|c| (s.i, c))
}

/// 1-based line of byte `at`.
pub fn line_of(text: &str, at: usize) -> usize {
    text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&c| c == b'\n')
        .count()
        + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = r#"// a comment (with: parens)
(
    name: "x", /* block (x: 1) */
    gains: (gain_k: 0.05, exponent_k: 15),
    initial: [Deg([90, 10]), Deg([-90, 10])],
    task: (axes: XY, hold_z: false),
    obstacles: [(centre: [0.5, 0.65], radius: 0.05)],
    margin: Deg(2),
    maybe: Some((a: -1e-3)),
    map: {"k": 1},
)
"#;

    fn at<'t>(text: &'t str, n: &Node) -> &'t str {
        &text[n.span.clone()]
    }

    #[test]
    fn fields_elements_and_wrappers_have_their_spans() {
        let root = parse(TEXT).unwrap();
        assert_eq!(at(TEXT, root.field("name").unwrap()), "\"x\"");
        let gains = root.field("gains").unwrap();
        assert_eq!(at(TEXT, gains.field("exponent_k").unwrap()), "15");
        let initial = root.field("initial").unwrap();
        assert_eq!(at(TEXT, initial.element(1).unwrap()), "Deg([-90, 10])");
        assert_eq!(
            at(TEXT, initial.element(1).unwrap().element(0).unwrap()),
            "-90"
        );
        assert_eq!(at(TEXT, root.field("margin").unwrap()), "Deg(2)");
        let obstacle = root.field("obstacles").unwrap().element(0).unwrap();
        assert_eq!(at(TEXT, obstacle.field("radius").unwrap()), "0.05");
        assert_eq!(
            at(TEXT, root.field("maybe").unwrap().field("a").unwrap()),
            "-1e-3"
        );
        assert_eq!(
            at(TEXT, root.field("task").unwrap().field("axes").unwrap()),
            "XY"
        );
        assert!(root.field("missing").is_none());
        assert_eq!(root.field("name").unwrap().as_plain_string(TEXT), Some("x"));
    }

    #[test]
    fn every_config_file_of_the_repository_scans() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut n = 0;
        for dir in ["config", "launch"] {
            for entry in walk(&root.join(dir)) {
                let text = std::fs::read_to_string(&entry).unwrap();
                parse(&text).unwrap_or_else(|e| panic!("{}: {e}", entry.display()));
                n += 1;
            }
        }
        assert!(n > 20, "{n} files");
    }

    fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else if p.extension().is_some_and(|x| x == "ron") {
                out.push(p);
            }
        }
        out
    }

    #[test]
    fn flatten_names_every_leaf_with_its_unit() {
        let leaves = flatten(TEXT).unwrap();
        let get = |k: &str| {
            leaves
                .iter()
                .find(|(key, _)| key == k)
                .map(|(_, v)| v.as_str())
        };
        assert_eq!(get("gains.gain_k"), Some("0.05"));
        assert_eq!(get("initial[1][0]"), Some("Deg(-90)"));
        assert_eq!(get("margin"), Some("Deg(2)"));
        assert_eq!(get("maybe.a"), Some("-1e-3"));
        assert_eq!(get("obstacles[0].centre[1]"), Some("0.65"));
        assert_eq!(get("map[\"k\"]"), Some("1"));
        assert_eq!(get("task.axes"), Some("XY"));
        assert_eq!(leaves.len(), 15, "{leaves:?}");
    }

    #[test]
    fn broken_text_is_an_error_with_its_offset() {
        for bad in [
            "(a: 1",
            "(a: 1,, b: 2)",
            "(a: \"x)",
            "[1 2]",
            "(a: 1, 2)",
            "(a: 1) x",
        ] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }
}
