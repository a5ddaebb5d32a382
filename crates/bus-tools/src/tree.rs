//! A decoded message as a tree (structs, arrays, leaves) for people: `dualarm echo`'s text and
//! JSON, and its `--field PATH` selection. Built from [`dynamic`]'s flat fields and their
//! ordering keys (no second decoder): a key names, from the outermost struct in, a member,
//! then one index per array dimension, then the members of a nested struct, so [`steps`]
//! walks it through the schema. `dualarm export` names its CSV columns from the same steps.
//!
//! Text (`to_text`): one `name: value` line per field, nested structs indented, arrays of
//! numbers on one line (`position: [0.1, 0.2, 0.3]`, a matrix as `[[..], [..]]`), arrays of
//! structs as `- ` items; booleans `true`/`false`, numbers at full precision, texts quoted
//! when they would not read back plainly; a flags member ([`flags`]) with the names of its set
//! bits as a comment (`flags: 96  # GOAL_REACHED|HELD`). JSON (`to_json`): the same tree,
//! non-finite numbers as `null` (JSON has none), a flags member followed by its names
//! (`"flags": 96, "flag_names": "GOAL_REACHED|HELD"`, named as `dualarm export` names them).

use lcmgen::{Member, MemberType, Struct};

use crate::dynamic::{Decoded, Scalar, Types};
use crate::flags;

/// One step of a field's path.
#[derive(Debug, Clone, Copy)]
pub enum Step<'a> {
    /// A member of `owner`.
    Member {
        owner: &'a Struct,
        member: &'a Member,
    },
    /// Index `index` (0-based) of `member`'s dimension `dim` (0 = outermost).
    Index {
        member: &'a Member,
        dim: usize,
        index: usize,
    },
}

/// The path of the field with ordering key `key` in a message of type `type_index`.
pub fn steps<'a>(types: &'a Types, type_index: usize, key: &[u32]) -> Vec<Step<'a>> {
    let structs = types.schema().structs();
    let mut owner = &structs[type_index];
    let mut out = Vec::with_capacity(key.len());
    let mut rest = key.iter();
    while let Some(&m) = rest.next() {
        let Some(member) = owner.members.get(m as usize) else {
            break;
        };
        out.push(Step::Member { owner, member });
        for dim in 0..member.dims.len() {
            let Some(&index) = rest.next() else {
                return out;
            };
            out.push(Step::Index {
                member,
                dim,
                index: index as usize,
            });
        }
        match &member.ty {
            MemberType::Struct(t) => match types.schema().index_of(t) {
                Some(i) => owner = &structs[i],
                None => break,
            },
            MemberType::Primitive(_) => break,
        }
    }
    out
}

/// A message, or a part of one.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Scalar(Scalar),
    Array(Vec<Value>),
    /// Members in declaration order.
    Struct(Vec<(String, Value)>),
    /// A flags member's bits and the names of those set (`|`-joined, [`flags::flag_names`]).
    Flags {
        bits: i64,
        names: String,
    },
}

impl Value {
    fn empty_for(next: Option<&Step<'_>>) -> Value {
        match next {
            Some(Step::Member { .. }) => Value::Struct(Vec::new()),
            Some(Step::Index { .. }) => Value::Array(Vec::new()),
            None => Value::Scalar(Scalar::Int(0)),
        }
    }

    fn insert(&mut self, path: &[Step<'_>], leaf: &Value) {
        let Some((first, rest)) = path.split_first() else {
            *self = leaf.clone();
            return;
        };
        match (first, self) {
            (Step::Member { member, .. }, Value::Struct(fields)) => {
                if fields.last().is_none_or(|(n, _)| *n != member.name) {
                    fields.push((member.name.clone(), Value::empty_for(rest.first())));
                }
                if let Some((_, child)) = fields.last_mut() {
                    child.insert(rest, leaf);
                }
            }
            (Step::Index { index, .. }, Value::Array(items)) => {
                while items.len() <= *index {
                    items.push(Value::empty_for(rest.first()));
                }
                items[*index].insert(rest, leaf);
            }
            // Keys come from the decoder that walked the same schema: no other shape occurs.
            _ => {}
        }
    }

    /// Members of `s` that had no leaf (arrays of length 0) as empty arrays, in order.
    fn fill(&mut self, types: &Types, s: &Struct) {
        let Value::Struct(fields) = self else { return };
        let mut taken = std::mem::take(fields);
        for m in &s.members {
            let value = match taken.iter().position(|(n, _)| *n == m.name) {
                Some(i) => taken.remove(i).1,
                None => Value::Array(Vec::new()),
            };
            fields.push((m.name.clone(), value));
        }
        for ((_, value), m) in fields.iter_mut().zip(&s.members) {
            if let MemberType::Struct(t) = &m.ty
                && let Some(i) = types.schema().index_of(t)
            {
                value.fill_elements(types, &types.schema().structs()[i], m.dims.len());
            }
        }
    }

    fn fill_elements(&mut self, types: &Types, s: &Struct, depth: usize) {
        if depth == 0 {
            self.fill(types, s);
        } else if let Value::Array(items) = self {
            for item in items {
                item.fill_elements(types, s, depth - 1);
            }
        }
    }
}

/// The whole message as a tree.
pub fn tree(types: &Types, decoded: &Decoded) -> Value {
    let mut root = Value::Struct(Vec::new());
    for f in &decoded.fields {
        let path = steps(types, decoded.type_index, &f.key);
        let bits = match (path.last(), &f.value) {
            (Some(Step::Member { owner, member }), Scalar::Int(v)) => {
                flags::flag_bits(types, owner, member).map(|named| (*v, named))
            }
            _ => None,
        };
        let leaf = match bits {
            Some((bits, named)) => Value::Flags {
                bits,
                names: flags::flag_names(bits, &named),
            },
            None => Value::Scalar(f.value.clone()),
        };
        root.insert(&path, &leaf);
    }
    root.fill(types, &types.schema().structs()[decoded.type_index]);
    root
}

/// Why a `--field` path selects nothing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectError {
    #[error("--field {path}: {why}")]
    Syntax { path: String, why: String },
    #[error("--field {path}: no field `{name}` (there are: {available})")]
    NoField {
        path: String,
        name: String,
        available: String,
    },
    #[error("--field {path}: index {index} beyond the {len} elements of this message")]
    OutOfRange {
        path: String,
        index: usize,
        len: usize,
    },
    #[error("--field {path}: `{at}` has no {what}")]
    NotContainer {
        path: String,
        at: String,
        what: &'static str,
    },
}

/// One part of a `--field` path.
#[derive(Debug, Clone, PartialEq)]
pub enum Selector {
    Name(String),
    Index(usize),
}

/// Parses `arms[0].position`, `arms.0.position` or `jacobian[5][1]`.
pub fn parse_field_path(path: &str) -> Result<Vec<Selector>, SelectError> {
    let syntax = |why: &str| SelectError::Syntax {
        path: path.to_string(),
        why: why.to_string(),
    };
    let mut out = Vec::new();
    for part in path.split('.') {
        let (name, mut brackets) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if name.is_empty() && brackets.is_empty() {
            return Err(syntax("an empty name"));
        }
        if !name.is_empty() {
            match name.parse::<usize>() {
                Ok(i) => out.push(Selector::Index(i)),
                Err(_) if name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') => {
                    out.push(Selector::Name(name.to_string()))
                }
                Err(_) => return Err(syntax(&format!("`{name}` is no field name"))),
            }
        }
        while !brackets.is_empty() {
            let close = brackets
                .find(']')
                .ok_or_else(|| syntax("a `[` without its `]`"))?;
            let index = brackets[1..close]
                .trim()
                .parse::<usize>()
                .map_err(|_| syntax(&format!("`{}` is no index", &brackets[1..close])))?;
            out.push(Selector::Index(index));
            brackets = &brackets[close + 1..];
            if !brackets.is_empty() && !brackets.starts_with('[') {
                return Err(syntax("text after `]` (use `.` before a member)"));
            }
        }
    }
    if out.is_empty() {
        return Err(syntax("an empty path"));
    }
    Ok(out)
}

/// The part of `value` that `path` (as given on the command line) names.
pub fn select<'v>(
    value: &'v Value,
    selectors: &[Selector],
    path: &str,
) -> Result<&'v Value, SelectError> {
    let mut at = value;
    let mut walked = String::new();
    for s in selectors {
        at = match (s, at) {
            (Selector::Name(name), Value::Struct(fields)) => fields
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| v)
                .ok_or_else(|| SelectError::NoField {
                    path: path.to_string(),
                    name: name.clone(),
                    available: fields
                        .iter()
                        .map(|(n, _)| n.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                })?,
            (Selector::Index(index), Value::Array(items)) => {
                items.get(*index).ok_or(SelectError::OutOfRange {
                    path: path.to_string(),
                    index: *index,
                    len: items.len(),
                })?
            }
            (s, _) => {
                return Err(SelectError::NotContainer {
                    path: path.to_string(),
                    at: if walked.is_empty() {
                        "the message".to_string()
                    } else {
                        walked
                    },
                    what: match s {
                        Selector::Name(_) => "members",
                        Selector::Index(_) => "elements",
                    },
                });
            }
        };
        match s {
            Selector::Name(n) if walked.is_empty() => walked.push_str(n),
            Selector::Name(n) => {
                walked.push('.');
                walked.push_str(n);
            }
            Selector::Index(i) => walked.push_str(&format!("[{i}]")),
        }
    }
    Ok(at)
}

/// A text as it reads back: plain when it is a simple word, else JSON-quoted.
fn quote_text(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/'))
        && !matches!(s, "true" | "false" | "null" | "~")
        && s.parse::<f64>().is_err();
    if plain {
        s.to_string()
    } else {
        serde_json::Value::String(s.to_string()).to_string()
    }
}

fn scalar_text(s: &Scalar) -> String {
    match s {
        Scalar::Bool(b) => b.to_string(),
        Scalar::Str(t) => quote_text(t),
        other => other.to_string(),
    }
}

/// Whether an array prints on one line: numbers, texts and arrays of them.
fn compact(v: &Value) -> bool {
    match v {
        Value::Scalar(_) | Value::Flags { .. } => true,
        Value::Array(items) => items.iter().all(compact),
        Value::Struct(_) => false,
    }
}

fn inline(v: &Value) -> String {
    match v {
        Value::Scalar(s) => scalar_text(s),
        Value::Flags { bits, .. } => bits.to_string(),
        Value::Array(items) => {
            let parts: Vec<String> = items.iter().map(inline).collect();
            format!("[{}]", parts.join(", "))
        }
        Value::Struct(_) => String::new(),
    }
}

/// The end of a line that shows `v`: the names of a flags value's set bits as a comment.
fn line_end(v: &Value) -> String {
    match v {
        Value::Flags { names, .. } if !names.is_empty() => format!("  # {names}\n"),
        _ => "\n".to_string(),
    }
}

fn write_struct(fields: &[(String, Value)], indent: usize, first_prefix: &str, out: &mut String) {
    for (k, (name, value)) in fields.iter().enumerate() {
        let pad = if k == 0 {
            first_prefix.to_string()
        } else {
            " ".repeat(indent)
        };
        match value {
            v if compact(v) => out.push_str(&format!("{pad}{name}: {}{}", inline(v), line_end(v))),
            Value::Struct(inner) => {
                out.push_str(&format!("{pad}{name}:\n"));
                write_struct(inner, indent + 2, &" ".repeat(indent + 2), out);
            }
            Value::Array(items) => {
                out.push_str(&format!("{pad}{name}:\n"));
                write_items(items, indent + 2, out);
            }
            Value::Scalar(_) | Value::Flags { .. } => {}
        }
    }
}

fn write_items(items: &[Value], indent: usize, out: &mut String) {
    let dash = format!("{}- ", " ".repeat(indent));
    for item in items {
        match item {
            v if compact(v) => out.push_str(&format!("{dash}{}\n", inline(v))),
            Value::Struct(fields) if fields.is_empty() => out.push_str(&format!("{dash}{{}}\n")),
            Value::Struct(fields) => write_struct(fields, indent + 2, &dash, out),
            Value::Array(inner) => {
                out.push_str(&format!("{dash}\n"));
                write_items(inner, indent + 2, out);
            }
            Value::Scalar(_) | Value::Flags { .. } => {}
        }
    }
}

/// The YAML-like text of a message or of a selected part (no trailing separator).
pub fn to_text(value: &Value) -> String {
    let mut out = String::new();
    match value {
        Value::Struct(fields) => write_struct(fields, 0, "", &mut out),
        Value::Array(items) if !compact(value) => write_items(items, 0, &mut out),
        v => {
            out.push_str(&inline(v));
            out.push_str(&line_end(v));
        }
    }
    out
}

/// The member beside a flags member that holds its names: `flags` → `flag_names`,
/// `arm_flags` → `arm_flag_names` (the names `dualarm export` gives the columns).
pub fn names_member(flags_member: &str) -> String {
    format!("{}_names", flags_member.trim_end_matches('s'))
}

/// The JSON of a message or of a selected part.
pub fn to_json(value: &Value) -> serde_json::Value {
    use serde_json::Value as J;
    match value {
        Value::Scalar(Scalar::Int(v)) => J::from(*v),
        Value::Scalar(Scalar::F32(v)) => {
            serde_json::Number::from_f64(f64::from(*v)).map_or(J::Null, J::Number)
        }
        Value::Scalar(Scalar::F64(v)) => {
            serde_json::Number::from_f64(*v).map_or(J::Null, J::Number)
        }
        Value::Scalar(Scalar::Bool(v)) => J::Bool(*v),
        Value::Scalar(Scalar::Str(s)) => J::String(s.clone()),
        Value::Flags { bits, .. } => J::from(*bits),
        Value::Array(items) => J::Array(items.iter().map(to_json).collect()),
        Value::Struct(fields) => {
            let mut object = serde_json::Map::new();
            for (n, v) in fields {
                object.insert(n.clone(), to_json(v));
                if let Value::Flags { names, .. } = v {
                    object.insert(names_member(n), J::String(names.clone()));
                }
            }
            J::Object(object)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::Message;
    use lcmtypes::dualarm::{EeArmState, EeState, ModuleStatus};

    fn state() -> EeState {
        let arm = |k: f64| EeArmState {
            arm_name: format!("arm{k}"),
            arm_seq: 7,
            position: [k, k + 0.5, -k],
            orientation: [1.0, 0.0, 0.0, 0.0],
            num_joints: 2,
            joint_position: vec![0.1 * k, 0.2 * k],
            jacobian: std::array::from_fn(|r| vec![r as f64 + k, -(r as f64) - k]),
            ..Default::default()
        };
        EeState {
            utime: 123,
            stack_id: 5,
            instance: 6,
            seq: -4,
            host_utime: 9,
            num_arms: 2,
            arms: vec![arm(1.0), arm(2.0)],
        }
    }

    fn tree_of(msg: &impl Message) -> Value {
        let types = Types::stack().unwrap();
        tree(types, &types.decode(&msg.encode().unwrap()).unwrap())
    }

    #[test]
    fn the_tree_keeps_the_structure_and_the_declaration_order() {
        let t = tree_of(&state());
        let Value::Struct(fields) = &t else { panic!() };
        let names: Vec<&str> = fields.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "utime",
                "stack_id",
                "instance",
                "seq",
                "host_utime",
                "num_arms",
                "arms"
            ]
        );
        let path = parse_field_path("arms[1].jacobian[5]").unwrap();
        assert_eq!(
            select(&t, &path, "").unwrap(),
            &Value::Array(vec![
                Value::Scalar(Scalar::F64(7.0)),
                Value::Scalar(Scalar::F64(-7.0))
            ])
        );
        let dotted = parse_field_path("arms.0.position").unwrap();
        assert_eq!(inline(select(&t, &dotted, "").unwrap()), "[1.0, 1.5, -1.0]");
    }

    #[test]
    fn zero_length_arrays_are_shown_empty() {
        let status = ModuleStatus {
            name: "planner".into(),
            ..Default::default()
        };
        let text = to_text(&tree_of(&status));
        assert!(text.contains("counter_name: []\n"), "{text}");
        assert!(text.contains("counter_value: []\n"), "{text}");
        assert!(text.contains("last_error: \"\"\n"), "{text}");
        assert!(text.contains("held: false\n"), "{text}");
    }

    #[test]
    fn text_is_a_field_per_line_with_compact_arrays() {
        let text = to_text(&tree_of(&state()));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "utime: 123");
        assert_eq!(lines[3], "seq: -4");
        assert_eq!(lines[6], "arms:");
        assert_eq!(lines[7], "  - arm_name: arm1");
        assert!(lines.contains(&"    position: [1.0, 1.5, -1.0]"), "{text}");
        assert!(
            lines.contains(&"    jacobian: [[1.0, -1.0], [2.0, -2.0], [3.0, -3.0], [4.0, -4.0], [5.0, -5.0], [6.0, -6.0]]"),
            "{text}"
        );
        assert_eq!(lines.iter().filter(|l| l.starts_with("  - ")).count(), 2);
    }

    #[test]
    fn json_is_the_same_tree() {
        let j = to_json(&tree_of(&state()));
        assert_eq!(j["seq"], -4);
        assert_eq!(j["arms"][1]["position"][1], 2.5);
        assert_eq!(j["arms"][0]["jacobian"][5][1], -6.0);
        let text = j.to_string();
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(back, j);
        let nan = to_json(&Value::Scalar(Scalar::F64(f64::NAN)));
        assert_eq!(nan, serde_json::Value::Null);
    }

    #[test]
    fn flags_show_the_names_of_their_set_bits() {
        use lcmtypes::dualarm::PlannerStatus;
        let status = PlannerStatus {
            flags: PlannerStatus::FLAG_GOAL_REACHED | PlannerStatus::FLAG_HELD,
            ..Default::default()
        };
        let t = tree_of(&status);
        let text = to_text(&t);
        assert!(
            text.lines().any(|l| l == "flags: 96  # GOAL_REACHED|HELD"),
            "{text}"
        );
        let j = to_json(&t);
        assert_eq!(j["flags"], 96);
        assert_eq!(j["flag_names"], "GOAL_REACHED|HELD");
        // A selected flags member alone: the bits, the names as a comment in text.
        let path = parse_field_path("flags").unwrap();
        let picked = select(&t, &path, "flags").unwrap();
        assert_eq!(to_text(picked), "96  # GOAL_REACHED|HELD\n");
        assert_eq!(to_json(picked), serde_json::json!(96));
        // No bit set: no comment, empty names.
        let t = tree_of(&PlannerStatus::default());
        assert!(to_text(&t).lines().any(|l| l == "flags: 0"));
        assert_eq!(to_json(&t)["flag_names"], "");
        // A nested struct's flags named after another struct's constants (arm_status_t).
        let mut state = state();
        state.arms[1].arm_flags = 16 | 1024;
        let t = tree_of(&state);
        let text = to_text(&t);
        assert!(text.lines().any(|l| l == "    arm_flags: 0"), "{text}");
        assert!(
            text.lines()
                .any(|l| l == "    arm_flags: 1040  # FAULT|BIT10"),
            "{text}"
        );
        assert_eq!(to_json(&t)["arms"][1]["arm_flag_names"], "FAULT|BIT10");
        // Not flags: an integer stays a plain number.
        assert!(!text.contains("seq: -4  #"), "{text}");
    }

    #[test]
    fn bad_paths_say_what_is_wrong() {
        let t = tree_of(&state());
        for (path, expected) in [
            ("arms[2]", "index 2 beyond the 2 elements"),
            ("armz", "no field `armz` (there are: utime, stack_id"),
            ("seq.x", "`seq` has no members"),
            ("[0]", "`the message` has no elements"),
            ("arms[0", "a `[` without its `]`"),
            ("arms[x]", "`x` is no index"),
            ("", "an empty name"),
            ("arms[0]position", "text after `]`"),
        ] {
            let err = parse_field_path(path)
                .and_then(|p| select(&t, &p, path).map(|_| ()))
                .unwrap_err()
                .to_string();
            assert!(err.contains(expected), "{path}: {err}");
            assert!(err.starts_with(&format!("--field {path}:")), "{err}");
        }
    }

    #[test]
    fn texts_are_quoted_when_they_would_not_read_back() {
        assert_eq!(quote_text("left_arm"), "left_arm");
        assert_eq!(quote_text(""), "\"\"");
        assert_eq!(quote_text("a: b"), "\"a: b\"");
        assert_eq!(quote_text("12"), "\"12\"");
        assert_eq!(quote_text("two\nlines"), "\"two\\nlines\"");
    }
}
