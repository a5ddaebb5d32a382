//! `dualarm export FILE.lcmlog --csv DIR`: one CSV file per channel, for analysis in other
//! tools.
//!
//! Format: `DIR/<CHANNEL>.csv` (characters other than `A-Z a-z 0-9 _ - .` in a channel name
//! become `_`). The first column is `log_utime`, the log's receive timestamp (µs since the
//! epoch); then one column per leaf field of the message type in declaration order, named as
//! [`dualarm_bus_tools::dynamic`] flattens them: arrays as `name_0, name_1, …` (`velocity_1_2` for
//! `velocity[1][2]`), nested structs as `arms_0_position_1`. Variable-length arrays get the
//! columns of their longest occurrence; shorter messages leave the extra cells empty. Numbers
//! are written at full precision (they parse back to the same bits), booleans as 0/1, text
//! quoted when it holds a comma, a quote, a line break or edge spaces (RFC 4180).
//!
//! Messages are decoded by fingerprint with the schema embedded from `lcmtypes/*.lcm`; a
//! message of no stack type, or one that does not decode, is counted and skipped, and one of
//! the previous message set (before stack ids) is named as such, counted and skipped.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, anyhow};
use dualarm_bus_tools::dynamic::{self, Types};

use crate::recorded;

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
}

/// Pass 1's view of a channel: its type and the union of its columns.
struct Layout {
    type_index: Option<usize>,
    columns: BTreeMap<Vec<u32>, String>,
    skipped: usize,
    undecodable: usize,
    older_format: usize,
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

/// Writes the CSV files; returns them by channel.
pub fn export(log: &Path, dir: &Path) -> anyhow::Result<BTreeMap<String, ChannelExport>> {
    let types = Types::stack().map_err(|e| anyhow!(e))?;
    // Pass 1: each channel's type and columns.
    let mut layouts: BTreeMap<String, Layout> = BTreeMap::new();
    let mut events = recorded::events(log)?;
    for ev in &mut events {
        let layout = layouts.entry(ev.channel).or_insert_with(|| Layout {
            type_index: None,
            columns: BTreeMap::new(),
            skipped: 0,
            undecodable: 0,
            older_format: 0,
        });
        match types.decode(&ev.data) {
            Ok(d) if layout.type_index.is_none_or(|t| t == d.type_index) => {
                layout.type_index = Some(d.type_index);
                for f in d.fields {
                    layout.columns.entry(f.key).or_insert(f.name);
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
        index: HashMap<Vec<u32>, usize>,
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
            rows: 0,
        };
        if let Some(type_index) = layout.type_index {
            let file =
                File::create(&path).with_context(|| format!("creating {}", path.display()))?;
            let mut out = BufWriter::new(file);
            let header: Vec<String> = std::iter::once("log_utime".to_string())
                .chain(layout.columns.values().map(|n| csv_cell(n)))
                .collect();
            writeln!(out, "{}", header.join(","))
                .with_context(|| format!("writing {}", path.display()))?;
            writers.insert(
                channel.clone(),
                Writer {
                    out,
                    index: layout
                        .columns
                        .keys()
                        .enumerate()
                        .map(|(i, k)| (k.clone(), i + 1))
                        .collect(),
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
        w.row[0] = ev.timestamp.to_string();
        for f in &d.fields {
            if let Some(&i) = w.index.get(&f.key) {
                w.row[i] = csv_cell(&f.value.to_string());
            }
        }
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
pub fn run(log: &Path, dir: &Path) -> anyhow::Result<i32> {
    let exports = export(log, dir)?;
    let width = exports.keys().map(String::len).max().unwrap_or(7).max(7);
    println!(
        "  {:<width$}  {:<32}  {:>8}  {:>7}  file",
        "channel", "type", "rows", "columns"
    );
    for (channel, e) in &exports {
        let mut notes = String::new();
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
