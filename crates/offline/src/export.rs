//! `dualarm export FILE.lcmlog --csv DIR`: one CSV file per channel, for analysis in other
//! tools (pandas, a spreadsheet), with a sidecar of units.
//!
//! Format (docs/formats.md#csv-export): `DIR/<CHANNEL>.csv` (characters other than
//! `A-Z a-z 0-9 _ - .` in a channel name become `_`) and `DIR/<CHANNEL>.units.csv` (`column,unit`
//! per column of the CSV, in order; empty unit: a count, a ratio, a text). The first column is
//! `log_utime`, the log's receive time (µs since the epoch); then one column per leaf field of
//! the message type in declaration order, named by one rule ([`column_name`]): the member
//! path joined by `_`, every array index a 1-based label after its array's name (joints
//! `position_j1`, matrices `jacobian_r1_c2`, vectors `position_x` and quaternions
//! `orientation_w`, arms and agents by number `arms1_position_x` `goal_distance1`, formation
//! components and edges with the planner's own names `e12_x` `clearance_agent1_agent2`),
//! `flags` as `flag_bits` with a `flag_names` column beside it (`|`-joined), `mode` as
//! `arm_mode`, and MODULE_STATUS's counters as one column per counter, `counter_<name>`.
//! Variable-length arrays get the columns of their longest occurrence; shorter messages leave
//! the extra cells empty. Numbers are written at full precision (they parse back to the same
//! bits), booleans as 0/1, text quoted when it holds a comma, a quote, a line break or edge
//! spaces (RFC 4180). Placeholder messages (`seq` −1: a status before the first state of a
//! run) are left out and counted. `--channels REGEX` keeps the channels it matches whole,
//! `--fields REGEX` the columns whose names it matches anywhere (`log_utime` always stays).
//!
//! The planner's component and edge names come from the run's scenario, recovered from the
//! log's LAUNCH_CONFIG; without one they are numbered (`e1`, `clearance1`). Messages are
//! decoded by fingerprint with the schema embedded from `lcmtypes/*.lcm`; a message of no
//! stack type, or one that does not decode, is counted and skipped, and one of the previous
//! message set (before stack ids) is named as such, counted and skipped.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, anyhow};
use dualarm_bus_tools::dynamic::{self, Decoded, Scalar, Types};
use dualarm_bus_tools::flags;
use dualarm_bus_tools::tree::{self, Step};
use lcmgen::{Dimension, Member, Struct};
pub use regex::Regex;

use crate::recorded;

/// A `--channels` or `--fields` value as a regex (clap's value parser: an invalid one is a
/// usage error naming the flag).
pub fn parse_regex(text: &str) -> Result<Regex, String> {
    Regex::new(text).map_err(|e| e.to_string())
}

/// What to export.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// Channels whose whole name this matches [default: every channel].
    pub channels: Option<Regex>,
    /// Columns whose name this matches anywhere [default: every column]; `log_utime` stays.
    pub fields: Option<Regex>,
}

/// What one channel's CSV file got.
#[derive(Debug, Clone, Default)]
pub struct ChannelExport {
    pub file: PathBuf,
    pub type_name: String,
    pub rows: usize,
    pub columns: usize,
    /// Messages of another type than the channel's first, or of no stack type.
    pub skipped: usize,
    pub undecodable: usize,
    /// Messages of the previous message set (before stack ids): not exported.
    pub older_format: usize,
    /// Placeholder messages (seq −1) left out.
    pub placeholders: usize,
}

/// The planner's names of its formation components (`12_x`) and edges (`agent1_obstacle1`),
/// from the run's scenario; empty when the log carries none.
#[derive(Debug, Clone, Default)]
pub struct Naming {
    pub components: Vec<String>,
    pub edges: Vec<String>,
}

impl Naming {
    /// The names of the scenario recorded in the log, or why there are none.
    pub fn from_log(log: &Path) -> anyhow::Result<Naming> {
        let scenario = recorded::RunConfig::from_log(log)?.scenario()?;
        let planner = scenario
            .planner()
            .map_err(|e| anyhow!("the recorded scenario's planner: {e}"))?;
        Ok(Naming {
            components: dualarm_planner::names::component_suffixes(&planner),
            edges: dualarm_planner::names::edge_names(&planner)
                .iter()
                .map(|e| e.replace('-', "_"))
                .collect(),
        })
    }
}

/// A member's column name: `flags` and `..._flags` hold bits (`flag_bits`, `arm_flag_bits`),
/// `mode` becomes `arm_mode` (both plain names are pandas DataFrame attributes).
fn member_column(member: &Member) -> String {
    if flags::is_flags(member) {
        format!("{}_bits", member.name.trim_end_matches('s'))
    } else if member.name == "mode" {
        "arm_mode".to_string()
    } else {
        member.name.clone()
    }
}

/// A dimension sized by one element per arm, agent, process or file (numbered after the
/// name, `arms1`), as opposed to a matrix's rows.
fn counted(dim: &Dimension) -> bool {
    matches!(dim, Dimension::Variable { member } if member != "num_joints")
}

/// The label of index `index` of dimension `dim` of `member` (with its `_` when it starts
/// with a letter).
fn index_label(member: &Member, dim: usize, index: usize, naming: &Naming) -> String {
    let n = index + 1;
    let matrix = member.dims.len() == 2 && !counted(&member.dims[0]);
    if matrix {
        return format!("_{}{n}", if dim == 0 { 'r' } else { 'c' });
    }
    match &member.dims[dim] {
        Dimension::Variable { member: size } => match size.as_str() {
            "num_joints" => format!("_j{n}"),
            "num_components" => naming
                .components
                .get(index)
                .cloned()
                .unwrap_or_else(|| n.to_string()),
            "num_edges" => naming
                .edges
                .get(index)
                .map_or_else(|| n.to_string(), |e| format!("_{e}")),
            _ => n.to_string(),
        },
        Dimension::Fixed { size: 3, .. } => format!("_{}", ["x", "y", "z"][index]),
        Dimension::Fixed { size: 4, .. } if member.name == "orientation" => {
            format!("_{}", ["w", "x", "y", "z"][index])
        }
        Dimension::Fixed { .. } => format!("_{n}"),
    }
}

/// The column of a field: its path's members joined by `_`, each array index a 1-based
/// label after its array's name (see the module docs).
pub fn column_name(steps: &[Step<'_>], naming: &Naming) -> String {
    let mut out = String::new();
    for step in steps {
        match *step {
            Step::Member { member, .. } => {
                if !out.is_empty() {
                    out.push('_');
                }
                out.push_str(&member_column(member));
            }
            Step::Index { member, dim, index } => {
                out.push_str(&index_label(member, dim, index, naming))
            }
        }
    }
    out
}

/// The unit of a field, from the first word of its `.lcm` comment (`// m, formation error`,
/// `// s since ...`, `// the same in metres`); the Jacobian's rows 1-3 are m/rad, 4-6 rad/rad.
pub fn unit(steps: &[Step<'_>]) -> &'static str {
    const UNITS: [&str; 7] = ["us", "s", "m", "m/s", "rad", "rad/s", "m^2"];
    let Some(member) = steps.iter().rev().find_map(|s| match s {
        Step::Member { member, .. } => Some(*member),
        Step::Index { .. } => None,
    }) else {
        return "";
    };
    if member.name == "jacobian" {
        let row = steps.iter().find_map(|s| match s {
            Step::Index {
                member: m,
                dim: 0,
                index,
            } if std::ptr::eq(*m, member) => Some(*index),
            _ => None,
        });
        return if row.is_some_and(|r| r < 3) {
            "m/rad"
        } else {
            "1"
        };
    }
    let doc = member.doc.first().map(String::as_str).unwrap_or("");
    let word = doc
        .split(|c: char| c == ',' || c.is_whitespace())
        .next()
        .unwrap_or("");
    UNITS
        .into_iter()
        .find(|u| *u == word)
        .or_else(|| doc.contains("in metres").then_some("m"))
        .unwrap_or("")
}

/// A column: its header, unit, and order among the channel's columns.
#[derive(Debug, Clone)]
struct Column {
    name: String,
    unit: &'static str,
}

/// Where a cell comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source<'a> {
    /// A field, by its ordering key.
    Field(&'a [u32]),
    /// The decoded names of a flags field's bits.
    FlagNames(&'a [u32]),
    /// A MODULE_STATUS counter, by its name.
    Counter(&'a str),
}

/// Something per column, by source (looked up without allocating).
#[derive(Debug, Clone)]
struct BySource<T> {
    fields: HashMap<Vec<u32>, T>,
    flag_names: HashMap<Vec<u32>, T>,
    counters: HashMap<String, T>,
}

impl<T> Default for BySource<T> {
    fn default() -> Self {
        BySource {
            fields: HashMap::new(),
            flag_names: HashMap::new(),
            counters: HashMap::new(),
        }
    }
}

impl<T> BySource<T> {
    fn get(&self, source: Source<'_>) -> Option<&T> {
        match source {
            Source::Field(k) => self.fields.get(k),
            Source::FlagNames(k) => self.flag_names.get(k),
            Source::Counter(n) => self.counters.get(n),
        }
    }

    fn insert(&mut self, source: Source<'_>, value: T) {
        match source {
            Source::Field(k) => self.fields.insert(k.to_vec(), value),
            Source::FlagNames(k) => self.flag_names.insert(k.to_vec(), value),
            Source::Counter(n) => self.counters.insert(n.to_string(), value),
        };
    }

    fn map<U>(&self, f: impl Fn(&T) -> U) -> BySource<U> {
        BySource {
            fields: self.fields.iter().map(|(k, v)| (k.clone(), f(v))).collect(),
            flag_names: self
                .flag_names
                .iter()
                .map(|(k, v)| (k.clone(), f(v)))
                .collect(),
            counters: self
                .counters
                .iter()
                .map(|(k, v)| (k.clone(), f(v)))
                .collect(),
        }
    }
}

/// The counters of a type with `counter_name[n]` and `counter_value[n]`: those members'
/// positions.
fn counter_members(s: &Struct) -> Option<(u32, u32)> {
    let at = |n: &str| s.members.iter().position(|m| m.name == n).map(|i| i as u32);
    Some((at("counter_name")?, at("counter_value")?))
}

/// What a field's key gives, worked out once per type and key.
#[derive(Debug, Clone)]
struct FieldColumn {
    column: Column,
    /// The bit names, for a flags field.
    bits: Option<(Vec<(i64, String)>, Column)>,
}

/// Column names and units by (type, key): one walk of the schema per distinct field.
struct Namer<'a> {
    types: &'a Types,
    naming: &'a Naming,
    known: HashMap<usize, HashMap<Vec<u32>, FieldColumn>>,
}

impl<'a> Namer<'a> {
    fn new(types: &'a Types, naming: &'a Naming) -> Self {
        Namer {
            types,
            naming,
            known: HashMap::new(),
        }
    }

    fn field(&mut self, type_index: usize, key: &[u32]) -> &FieldColumn {
        let (types, naming) = (self.types, self.naming);
        let known = self.known.entry(type_index).or_default();
        if !known.contains_key(key) {
            known.insert(key.to_vec(), {
                let steps = tree::steps(types, type_index, key);
                let name = column_name(&steps, naming);
                let bits = match steps.last() {
                    Some(Step::Member { owner, member }) => flags::flag_bits(types, owner, member),
                    _ => None,
                };
                FieldColumn {
                    bits: bits.map(|b| {
                        let names = Column {
                            name: format!("{}names", name.trim_end_matches("bits")),
                            unit: "",
                        };
                        (b, names)
                    }),
                    column: Column {
                        name,
                        unit: unit(&steps),
                    },
                }
            });
        }
        &known[key]
    }

    /// Calls `each` with every cell of a decoded message (its source, text and column);
    /// `false` for a placeholder (no cells).
    fn cells(&mut self, d: &Decoded, mut each: impl FnMut(Source<'_>, String, &Column)) -> bool {
        let types = self.types;
        let s = &types.schema().structs()[d.type_index];
        let fingerprint = types.schema().fingerprint(d.type_index);
        let seq_type = lcmtypes::header::SEQ_TYPES.contains(&fingerprint);
        let seq = d
            .fields
            .iter()
            .find(|f| f.key.len() == 1 && f.name == "seq")
            .map(|f| &f.value);
        if seq_type && seq == Some(&Scalar::Int(-1)) {
            return false;
        }
        let counters = counter_members(s);
        let mut names: Vec<&str> = Vec::new();
        for f in &d.fields {
            if let (Some((name_at, value_at)), Some(&first)) = (counters, f.key.first()) {
                if first == name_at {
                    if let Scalar::Str(n) = &f.value {
                        names.push(n);
                    }
                    continue;
                }
                if first == value_at {
                    let k = f.key.get(1).copied().unwrap_or(0) as usize;
                    let name = names.get(k).copied().unwrap_or("?");
                    let column = Column {
                        name: format!("counter_{name}"),
                        unit: "",
                    };
                    each(Source::Counter(name), f.value.to_string(), &column);
                    continue;
                }
            }
            let field = self.field(d.type_index, &f.key);
            each(Source::Field(&f.key), f.value.to_string(), &field.column);
            if let (Some((bits, names_column)), Scalar::Int(v)) = (&field.bits, &f.value) {
                each(
                    Source::FlagNames(&f.key),
                    flags::flag_names(*v, bits),
                    names_column,
                );
            }
        }
        true
    }
}

/// The column order: fields by key, a flags field's names right after it, counters where
/// the counter arrays are (in the order first seen).
fn order_key(source: Source<'_>, counter_at: Option<u32>, counter_order: usize) -> Vec<u32> {
    match source {
        Source::Field(k) => k.to_vec(),
        Source::FlagNames(k) => {
            let mut k = k.to_vec();
            k.push(u32::MAX);
            k
        }
        Source::Counter(_) => vec![counter_at.unwrap_or(u32::MAX), counter_order as u32],
    }
}

/// Pass 1's view of a channel: its type and the union of its columns.
#[derive(Default)]
struct Layout {
    type_index: Option<usize>,
    /// Column names by order key.
    columns: BTreeMap<Vec<u32>, Column>,
    /// The order keys of the columns seen so far.
    seen: BySource<Vec<u32>>,
    skipped: usize,
    undecodable: usize,
    older_format: usize,
    placeholders: usize,
}

/// A channel name as a file name.
pub fn file_name(channel: &str) -> String {
    let mut name: String = channel
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() || name.starts_with('.') {
        name.insert(0, '_');
    }
    name + ".csv"
}

/// RFC 4180 quoting where needed.
pub fn csv_cell(text: &str) -> String {
    let needs = text.contains([',', '"', '\n', '\r'])
        || text.starts_with(char::is_whitespace)
        || text.ends_with(char::is_whitespace);
    if needs {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// Writes the CSV files and their units; returns them by channel. `naming` names the
/// planner's components and edges (see [`Naming::from_log`]).
pub fn export(
    log: &Path,
    dir: &Path,
    selection: &Selection,
    naming: &Naming,
) -> anyhow::Result<BTreeMap<String, ChannelExport>> {
    let types = Types::stack().map_err(|e| anyhow!(e))?;
    // A channel matches whole, as liblcm's subscriptions do.
    let channels = match &selection.channels {
        Some(re) => Some(
            Regex::new(&format!("^(?:{})$", re.as_str()))
                .map_err(|e| anyhow!("--channels: {e}"))?,
        ),
        None => None,
    };
    let wanted = |channel: &str| channels.as_ref().is_none_or(|re| re.is_match(channel));
    let column_wanted = |name: &str| selection.fields.as_ref().is_none_or(|re| re.is_match(name));
    let mut namer = Namer::new(types, naming);
    // Pass 1: each channel's type and columns.
    let mut layouts: BTreeMap<String, Layout> = BTreeMap::new();
    let mut events = recorded::events(log)?;
    for ev in &mut events {
        if !wanted(&ev.channel) {
            continue;
        }
        let layout = layouts.entry(ev.channel).or_default();
        match types.decode(&ev.data) {
            Ok(d) if layout.type_index.is_none_or(|t| t == d.type_index) => {
                layout.type_index = Some(d.type_index);
                let counter_at =
                    counter_members(&types.schema().structs()[d.type_index]).map(|(n, _)| n);
                let whole = namer.cells(&d, |source, _, column| {
                    if layout.seen.get(source).is_some() || !column_wanted(&column.name) {
                        return;
                    }
                    let key = order_key(source, counter_at, layout.seen.counters.len());
                    layout.seen.insert(source, key.clone());
                    layout.columns.insert(key, column.clone());
                });
                if !whole {
                    layout.placeholders += 1;
                }
            }
            Ok(_) | Err(dynamic::DecodeError::UnknownType(_)) => layout.skipped += 1,
            Err(dynamic::DecodeError::OlderFormat(_)) => layout.older_format += 1,
            Err(_) => layout.undecodable += 1,
        }
    }
    // Once: pass 2 reads the same bytes.
    recorded::warn_damage("export", &events);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;

    // Pass 2: the rows.
    struct Writer {
        out: BufWriter<File>,
        /// The cell of each source in the row (from 1; 0 is log_utime).
        places: BySource<usize>,
        type_index: usize,
        rows: usize,
        row: Vec<String>,
    }
    let mut writers: HashMap<String, Writer> = HashMap::new();
    let mut result = BTreeMap::new();
    let mut used_names: Vec<String> = Vec::new();
    for (channel, layout) in &layouts {
        let mut name = file_name(channel);
        while used_names.contains(&name) {
            name = format!("_{name}");
        }
        used_names.push(name.clone());
        let path = dir.join(&name);
        let entry = ChannelExport {
            file: path.clone(),
            type_name: layout
                .type_index
                .map_or_else(|| "(none)".to_string(), |t| types.type_name(t)),
            columns: layout.columns.len() + 1,
            skipped: layout.skipped,
            undecodable: layout.undecodable,
            older_format: layout.older_format,
            placeholders: layout.placeholders,
            rows: 0,
        };
        if let Some(type_index) = layout.type_index {
            let header: Vec<String> = std::iter::once("log_utime".to_string())
                .chain(layout.columns.values().map(|c| csv_cell(&c.name)))
                .collect();
            let units_path = path.with_extension("units.csv");
            let mut units = String::from("column,unit\nlog_utime,us\n");
            for c in layout.columns.values() {
                units.push_str(&format!("{},{}\n", csv_cell(&c.name), c.unit));
            }
            std::fs::write(&units_path, units)
                .with_context(|| format!("writing {}", units_path.display()))?;
            let file =
                File::create(&path).with_context(|| format!("creating {}", path.display()))?;
            let mut out = BufWriter::new(file);
            writeln!(out, "{}", header.join(","))
                .with_context(|| format!("writing {}", path.display()))?;
            writers.insert(
                channel.clone(),
                Writer {
                    out,
                    places: {
                        let rank: HashMap<&Vec<u32>, usize> = layout
                            .columns
                            .keys()
                            .enumerate()
                            .map(|(i, k)| (k, i + 1))
                            .collect();
                        layout.seen.map(|k| rank.get(k).copied().unwrap_or(0))
                    },
                    type_index,
                    rows: 0,
                    row: vec![String::new(); layout.columns.len() + 1],
                },
            );
        }
        result.insert(channel.clone(), entry);
    }
    for ev in recorded::events(log)? {
        let Some(w) = writers.get_mut(&ev.channel) else {
            continue;
        };
        let Ok(d) = types.decode(&ev.data) else {
            continue;
        };
        if d.type_index != w.type_index {
            continue;
        }
        w.row.iter_mut().for_each(String::clear);
        let (row, places) = (&mut w.row, &w.places);
        let whole = namer.cells(&d, |source, text, _| {
            if let Some(&i) = places.get(source) {
                row[i] = csv_cell(&text);
            }
        });
        if !whole {
            continue;
        }
        w.row[0] = ev.timestamp.to_string();
        writeln!(w.out, "{}", w.row.join(","))
            .with_context(|| format!("writing the CSV of {}", ev.channel))?;
        w.rows += 1;
    }
    for (channel, mut w) in writers {
        w.out
            .flush()
            .with_context(|| format!("writing the CSV of {channel}"))?;
        if let Some(e) = result.get_mut(&channel) {
            e.rows = w.rows;
        }
    }
    Ok(result)
}

/// `dualarm export`: writes the files and prints one line per channel. Skipped messages are
/// reported, not fatal: the rest of the log is still worth having.
pub fn run(log: &Path, dir: &Path, selection: &Selection) -> anyhow::Result<i32> {
    let naming = match Naming::from_log(log) {
        Ok(n) => n,
        Err(e) => {
            eprintln!(
                "export: note: formation components and edges numbered (e1, clearance1): {e:#}"
            );
            Naming::default()
        }
    };
    let exports = export(log, dir, selection, &naming)?;
    let width = exports.keys().map(String::len).max().unwrap_or(7).max(7);
    println!(
        "  {:<width$}  {:<32}  {:>8}  {:>7}  file",
        "channel", "type", "rows", "columns"
    );
    for (channel, e) in &exports {
        let mut notes = String::new();
        if e.placeholders > 0 {
            notes.push_str(&format!(
                "  ({} placeholders (seq -1) left out)",
                e.placeholders
            ));
        }
        if e.skipped > 0 {
            notes.push_str(&format!("  ({} of another type skipped)", e.skipped));
        }
        if e.undecodable > 0 {
            notes.push_str(&format!("  ({} undecodable skipped)", e.undecodable));
        }
        if e.older_format > 0 {
            notes.push_str(&format!(
                "  ({} {}: not exported)",
                e.older_format,
                lcmtypes::legacy::NOTE
            ));
        }
        let file = if e.rows > 0 || e.type_name != "(none)" {
            e.file.display().to_string()
        } else {
            "-".to_string()
        };
        println!(
            "  {channel:<width$}  {:<32}  {:>8}  {:>7}  {file}{notes}",
            e.type_name, e.rows, e.columns
        );
    }
    let rows: usize = exports.values().map(|e| e.rows).sum();
    let older: usize = exports.values().map(|e| e.older_format).sum();
    if older > 0 {
        eprintln!(
            "export: warning: {}: {older} messages {}: not exported (read them with the \
             dualarm version that recorded them)",
            log.display(),
            lcmtypes::legacy::NOTE
        );
    }
    println!(
        "exported {rows} messages of {} channels to {}",
        exports.len(),
        dir.display()
    );
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_are_quoted_only_when_needed() {
        assert_eq!(csv_cell("left_arm"), "left_arm");
        assert_eq!(csv_cell("-1.5e-7"), "-1.5e-7");
        assert_eq!(csv_cell("a,b"), "\"a,b\"");
        assert_eq!(csv_cell("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_cell("two\nlines"), "\"two\nlines\"");
        assert_eq!(csv_cell(" padded"), "\" padded\"");
        assert_eq!(csv_cell(""), "");
    }

    #[test]
    fn channel_names_become_safe_file_names() {
        assert_eq!(file_name("LEFT_ARM_STATUS"), "LEFT_ARM_STATUS.csv");
        assert_eq!(file_name("a/b c"), "a_b_c.csv");
        assert_eq!(file_name("../x"), "_.._x.csv");
        assert_eq!(file_name(""), "_.csv");
    }
}
