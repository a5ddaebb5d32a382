//! `dualarm list`, `echo CHANNEL` and `hz CHANNEL`: the live bus in the habits of
//! `ros2 topic`. Every message is decoded by fingerprint ([`dynamic`]); one of the older
//! message set is named as such ([`lcmtypes::legacy`]) and bytes of no stack type are counted
//! as undecodable, never a crash. `--stack-id` keeps one stack; by default every stack heard
//! is shown apart (its id in `list` and `hz`, in the message itself in `echo`).
//!
//! The pure parts are [`Tally`] (what `list` shows: per channel and stack the type, count,
//! rate, publishers, undecodable count), [`echo_text`] (one message as text or JSON),
//! [`hz_lines`] and [`crate::rate`] (hz's statistics, time passed in); the `run_*` functions
//! only listen and print.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write as _;
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::anyhow;

use crate::dynamic::{DecodeError, Decoded, Scalar, Types};
use crate::rate::{self, RateWindow};
use crate::tree::{self, Selector};

/// liblcm's own channel (every C client publishes on it when it starts): not the stack's.
const SELF_TEST: &str = "LCM_SELF_TEST";

/// Exit code of a usage error (a `--field` that names nothing).
pub const USAGE: i32 = 2;

/// What one datagram is.
#[derive(Debug, Clone)]
pub enum Heard {
    /// A stack message; its stack id when its type carries one (every top-level type does).
    Message {
        decoded: Decoded,
        stack_id: Option<i64>,
    },
    /// A type of the previous message set: named, not decoded.
    OlderFormat(&'static str),
    Undecodable(DecodeError),
}

/// Decodes a datagram by fingerprint.
pub fn classify(types: &Types, data: &[u8]) -> Heard {
    match types.decode(data) {
        Ok(decoded) => {
            let stack_id = lcmtypes::header::fingerprint(data)
                .filter(|f| lcmtypes::header::STACK_TYPES.contains(f))
                .and_then(|_| lcmtypes::header::stack_id(data));
            Heard::Message { decoded, stack_id }
        }
        Err(DecodeError::OlderFormat(name)) => Heard::OlderFormat(name),
        Err(e) => Heard::Undecodable(e),
    }
}

/// A top-level integer field of a decoded message.
fn top_level_int(d: &Decoded, name: &str) -> Option<i64> {
    d.fields
        .iter()
        .find(|f| f.key.len() == 1 && f.name == name)
        .and_then(|f| match f.value {
            Scalar::Int(v) => Some(v),
            _ => None,
        })
}

/// One row of `list`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelTally {
    /// The stack type's name; `None` for bytes that did not decode.
    pub type_name: Option<String>,
    /// Messages of this row's type and stack.
    pub messages: u64,
    /// Distinct publishers (the messages' `instance`), for types that carry one.
    pub publishers: BTreeSet<i64>,
    /// Bytes that did not decode, and the first reason.
    pub undecodable: u64,
    pub first_error: Option<String>,
    /// Messages of the previous message set and that type's name.
    pub older_format: u64,
    pub older_type: Option<&'static str>,
}

/// Rows of `list` by (channel, stack id, type); undecodable bytes on a channel in a row of
/// their own (no stack, no type).
#[derive(Debug, Clone, Default)]
pub struct Tally {
    pub rows: BTreeMap<(String, Option<i64>, Option<String>), ChannelTally>,
}

impl Tally {
    /// Counts one datagram; messages of stacks other than `only_stack` are left out (bytes
    /// that carry no stack id are counted whatever it is).
    pub fn record(&mut self, types: &Types, channel: &str, data: &[u8], only_stack: Option<i64>) {
        if channel == SELF_TEST {
            return;
        }
        match classify(types, data) {
            Heard::Message { decoded, stack_id } => {
                if only_stack.is_some() && stack_id.is_some() && stack_id != only_stack {
                    return;
                }
                let type_name = types.type_name(decoded.type_index);
                let row = self
                    .rows
                    .entry((channel.to_string(), stack_id, Some(type_name.clone())))
                    .or_default();
                row.type_name = Some(type_name);
                row.messages += 1;
                if let Some(instance) = top_level_int(&decoded, "instance") {
                    row.publishers.insert(instance);
                }
            }
            Heard::OlderFormat(name) => {
                let row = self
                    .rows
                    .entry((channel.to_string(), None, None))
                    .or_default();
                row.older_format += 1;
                row.older_type = Some(name);
            }
            Heard::Undecodable(e) => {
                let row = self
                    .rows
                    .entry((channel.to_string(), None, None))
                    .or_default();
                row.undecodable += 1;
                row.first_error.get_or_insert_with(|| e.to_string());
            }
        }
    }

    /// The table `list` prints after listening `seconds`.
    pub fn table(&self, seconds: f64) -> String {
        let width = self
            .rows
            .keys()
            .map(|(c, _, _)| c.len())
            .max()
            .unwrap_or(7)
            .max(7);
        let mut out = format!(
            "  {:<width$}  {:>20}  {:<32}  {:>8}  {:>9}  {:>10}  {:>11}\n",
            "channel", "stack", "type", "messages", "rate Hz", "publishers", "undecodable"
        );
        let mut notes = Vec::new();
        for ((channel, stack, _), row) in &self.rows {
            let stack = stack.map_or_else(|| "-".to_string(), |s| s.to_string());
            let type_name = match (&row.type_name, row.older_type) {
                (Some(t), _) => t.clone(),
                (None, Some(old)) => format!("{old} (older format)"),
                (None, None) => "?".to_string(),
            };
            let publishers = if row.publishers.is_empty() {
                "-".to_string()
            } else {
                row.publishers.len().to_string()
            };
            let count = row.messages + row.older_format + row.undecodable;
            out.push_str(&format!(
                "  {channel:<width$}  {stack:>20}  {type_name:<32}  {count:>8}  {:>9.1}  {publishers:>10}  {:>11}\n",
                count as f64 / seconds,
                row.undecodable,
            ));
            if let Some(e) = &row.first_error {
                notes.push(format!(
                    "{channel}: {} undecodable (first: {e})",
                    row.undecodable
                ));
            }
            if row.older_format > 0 {
                notes.push(format!(
                    "{channel}: {} messages {}",
                    row.older_format,
                    lcmtypes::legacy::LIVE_NOTE
                ));
            }
        }
        for n in notes {
            out.push_str(&format!("note: {n}\n"));
        }
        out
    }
}

/// Why a message is not printed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EchoError {
    #[error("{0}")]
    Undecodable(String),
    /// Another stack's message (filtered by `--stack-id`).
    #[error("stack {0}")]
    OtherStack(i64),
    #[error("{0}")]
    Select(#[from] tree::SelectError),
}

/// One message as `echo` prints it: the text (YAML-like) or one line of JSON, of the whole
/// message or of the `--field` selected by `selectors` (`path` as given, for errors).
pub fn echo_text(
    types: &Types,
    data: &[u8],
    field: Option<(&[Selector], &str)>,
    json: bool,
    only_stack: Option<i64>,
) -> Result<String, EchoError> {
    let decoded = match classify(types, data) {
        Heard::Message { decoded, stack_id } => {
            if let (Some(want), Some(got)) = (only_stack, stack_id)
                && want != got
            {
                return Err(EchoError::OtherStack(got));
            }
            decoded
        }
        Heard::OlderFormat(name) => {
            return Err(EchoError::Undecodable(format!(
                "{name}: {}",
                lcmtypes::legacy::LIVE_NOTE
            )));
        }
        Heard::Undecodable(e) => return Err(EchoError::Undecodable(e.to_string())),
    };
    let whole = tree::tree(types, &decoded);
    let value = match field {
        Some((selectors, path)) => tree::select(&whole, selectors, path)?,
        None => &whole,
    };
    Ok(if json {
        format!("{}\n", tree::to_json(value))
    } else {
        format!("{}---\n", tree::to_text(value))
    })
}

/// Datagrams queued by the subscription's handler.
type Queue = Rc<RefCell<Vec<(String, Vec<u8>, i64)>>>;

/// A subscription to every channel (or one) and the datagrams it received.
struct Listener {
    lcm: lcm::Lcm,
    queue: Queue,
    _subscription: lcm::Subscription,
}

/// A channel name as a liblcm regex that matches it alone.
fn exact(channel: &str) -> String {
    let mut out = String::with_capacity(channel.len());
    for c in channel.chars() {
        if "\\.^$|?*+()[]{}".contains(c) {
            out.push('\\');
        }
        out.push(c);
    }
    out
}

impl Listener {
    fn new(url: Option<&str>, channel: Option<&str>) -> anyhow::Result<Listener> {
        let lcm = lcm::Lcm::new(url).map_err(|e| anyhow!("LCM on {url:?}: {e}"))?;
        let queue: Queue = Rc::default();
        let q = queue.clone();
        let regex = channel.map_or_else(|| ".*".to_string(), exact);
        let subscription = lcm
            .subscribe_raw(&regex, move |m| {
                q.borrow_mut()
                    .push((m.channel.to_string(), m.data.to_vec(), m.recv_utime));
            })
            .map_err(|e| anyhow!("subscribing: {e}"))?;
        Ok(Listener {
            lcm,
            queue,
            _subscription: subscription,
        })
    }

    /// What arrived within `timeout`.
    fn next(&self, timeout: Duration) -> anyhow::Result<Vec<(String, Vec<u8>, i64)>> {
        self.lcm
            .handle_timeout(timeout)
            .map_err(|e| anyhow!("receiving: {e}"))?;
        Ok(std::mem::take(&mut *self.queue.borrow_mut()))
    }
}

/// Writes to stdout; `false` once the reader went away (`dualarm echo X | head`).
fn emit(text: &str) -> anyhow::Result<bool> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(false),
        Err(e) => Err(anyhow!("writing: {e}")),
    }
}

fn stack_types() -> anyhow::Result<&'static Types> {
    Types::stack().map_err(|e| anyhow!(e))
}

/// `dualarm list`: listens `seconds`, then prints the table. Exit 0, or 1 when nothing was
/// heard.
pub fn run_list(url: Option<&str>, seconds: f64, only_stack: Option<i64>) -> anyhow::Result<i32> {
    let types = stack_types()?;
    let listener = Listener::new(url, None)?;
    let mut tally = Tally::default();
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        for (channel, data, _) in listener.next(left.min(Duration::from_millis(100)))? {
            tally.record(types, &channel, &data, only_stack);
        }
    }
    if tally.rows.is_empty() {
        eprintln!(
            "list: nothing heard on {} in {seconds} s",
            listener.lcm.url()
        );
        return Ok(1);
    }
    emit(&tally.table(seconds))?;
    Ok(0)
}

/// `dualarm echo` as parsed.
#[derive(Debug, Clone)]
pub struct EchoOptions {
    pub lcm_url: Option<String>,
    pub channel: String,
    pub field: Option<String>,
    pub count: Option<u64>,
    pub json: bool,
    pub stack_id: Option<i64>,
}

/// `dualarm echo`: prints every message of the channel until `count` were printed (or
/// forever); undecodable ones are counted on stderr. Exit 0, or 2 for a `--field` that
/// selects nothing.
pub fn run_echo(opts: &EchoOptions) -> anyhow::Result<i32> {
    let types = stack_types()?;
    let selectors = match opts.field.as_deref().map(tree::parse_field_path) {
        Some(Err(e)) => {
            eprintln!("error: {e}");
            return Ok(USAGE);
        }
        Some(Ok(s)) => Some(s),
        None => None,
    };
    let field = selectors.as_deref().zip(opts.field.as_deref());
    let listener = Listener::new(opts.lcm_url.as_deref(), Some(&opts.channel))?;
    let mut printed = 0u64;
    let mut undecodable = 0u64;
    while opts.count.is_none_or(|n| printed < n) {
        for (_, data, _) in listener.next(Duration::from_millis(200))? {
            if opts.count.is_some_and(|n| printed >= n) {
                break;
            }
            match echo_text(types, &data, field, opts.json, opts.stack_id) {
                Ok(text) => {
                    if !emit(&text)? {
                        return Ok(0);
                    }
                    printed += 1;
                }
                Err(EchoError::OtherStack(_)) => {}
                Err(EchoError::Undecodable(why)) => {
                    undecodable += 1;
                    eprintln!(
                        "echo: {}: a message of {} bytes did not decode ({why}; {undecodable} so far)",
                        opts.channel,
                        data.len()
                    );
                }
                Err(EchoError::Select(e)) => {
                    eprintln!("error: {e}");
                    return Ok(USAGE);
                }
            }
        }
    }
    if undecodable > 0 {
        eprintln!(
            "echo: {}: {printed} messages printed, {undecodable} undecodable skipped",
            opts.channel
        );
    }
    Ok(0)
}

/// `dualarm hz` as parsed.
#[derive(Debug, Clone)]
pub struct HzOptions {
    pub lcm_url: Option<String>,
    pub channel: String,
    pub window: usize,
    /// Stop after this many messages.
    pub count: Option<u64>,
    /// Stop after this long.
    pub seconds: Option<f64>,
    pub stack_id: Option<i64>,
}

/// The report lines of every stack heard (`stack ID: average rate: ...`), then the
/// undecodable count when there were any.
pub fn hz_lines(windows: &BTreeMap<Option<i64>, RateWindow>, undecodable: u64) -> Vec<String> {
    let mut lines: Vec<String> = windows
        .iter()
        .map(|(stack, w)| {
            let stack = stack.map_or_else(|| "-".to_string(), |s| s.to_string());
            match w.stats() {
                Some(s) => format!("stack {stack}: {}", rate::report(&s)),
                None => format!("stack {stack}: {} messages, no rate yet", w.total()),
            }
        })
        .collect();
    if undecodable > 0 {
        lines.push(format!("undecodable: {undecodable}"));
    }
    lines
}

/// `dualarm hz`: a report line per stack once a second, and at the end. Exit 0, or 1 when
/// no message of the channel decoded.
pub fn run_hz(opts: &HzOptions) -> anyhow::Result<i32> {
    let types = stack_types()?;
    let listener = Listener::new(opts.lcm_url.as_deref(), Some(&opts.channel))?;
    let start = Instant::now();
    let end = opts.seconds.map(|s| start + Duration::from_secs_f64(s));
    let mut windows: BTreeMap<Option<i64>, RateWindow> = BTreeMap::new();
    let mut undecodable = 0u64;
    let mut decoded = 0u64;
    let mut next_report = start + Duration::from_secs(1);
    let mut reported_total = 0u64;
    loop {
        let now = Instant::now();
        if end.is_some_and(|e| now >= e) || opts.count.is_some_and(|n| decoded >= n) {
            break;
        }
        let wait = [Some(next_report), end]
            .into_iter()
            .flatten()
            .min()
            .map_or(Duration::ZERO, |t| t.saturating_duration_since(now))
            .min(Duration::from_millis(100));
        for (_, data, recv_utime) in listener.next(wait)? {
            match classify(types, &data) {
                Heard::Message { stack_id, .. } => {
                    if opts.stack_id.is_some() && stack_id.is_some() && stack_id != opts.stack_id {
                        continue;
                    }
                    windows
                        .entry(stack_id)
                        .or_insert_with(|| RateWindow::new(opts.window))
                        .push(recv_utime as f64 * 1e-6);
                    decoded += 1;
                    if opts.count.is_some_and(|n| decoded >= n) {
                        break;
                    }
                }
                Heard::OlderFormat(_) | Heard::Undecodable(_) => undecodable += 1,
            }
        }
        if Instant::now() >= next_report {
            next_report += Duration::from_secs(1);
            let total: u64 = windows.values().map(RateWindow::total).sum();
            let text = if total == reported_total && total > 0 {
                "no new messages\n".to_string()
            } else {
                hz_lines(&windows, undecodable).join("\n") + "\n"
            };
            reported_total = total;
            if (!windows.is_empty() || undecodable > 0) && !emit(&text)? {
                return Ok(0);
            }
        }
    }
    if windows.is_empty() {
        eprintln!(
            "hz: no message of {} decoded ({undecodable} undecodable)",
            opts.channel
        );
        return Ok(1);
    }
    emit(&(hz_lines(&windows, undecodable).join("\n") + "\n"))?;
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::Message;
    use lcmtypes::dualarm::{EeState, ModuleStatus, StackControl};

    fn legacy_bytes() -> Vec<u8> {
        // A fingerprint of the older message set followed by a body.
        let mut b = lcmtypes::legacy::OLDER_FORMAT[0].0.to_be_bytes().to_vec();
        b.extend_from_slice(&[0; 32]);
        b
    }

    #[test]
    fn the_table_has_each_channel_and_stack_with_type_rate_and_publishers() {
        let types = Types::stack().unwrap();
        let mut tally = Tally::default();
        for (stack, instance) in [(7, 1), (7, 2), (7, 1), (9, 3)] {
            let m = ModuleStatus {
                stack_id: stack,
                instance,
                ..Default::default()
            };
            tally.record(types, "MODULE_STATUS", &m.encode().unwrap(), None);
        }
        tally.record(types, "MODULE_STATUS", b"garbage!garbage", None);
        tally.record(types, "LCM_SELF_TEST", b"self test", None);
        let table = tally.table(2.0);
        let rows: Vec<Vec<&str>> = table
            .lines()
            .skip(1)
            .map(|l| l.split_whitespace().collect())
            .collect();
        assert_eq!(
            rows[0],
            ["MODULE_STATUS", "-", "?", "1", "0.5", "-", "1"],
            "{table}"
        );
        assert_eq!(
            rows[1],
            [
                "MODULE_STATUS",
                "7",
                "dualarm.module_status_t",
                "3",
                "1.5",
                "2",
                "0"
            ],
            "{table}"
        );
        assert_eq!(rows[2][1], "9", "{table}");
        assert!(table.contains("note: MODULE_STATUS: 1 undecodable (first: fingerprint"));
        assert!(!table.contains("LCM_SELF_TEST"), "{table}");

        let mut only = Tally::default();
        for stack in [7, 9] {
            let m = StackControl {
                stack_id: stack,
                ..Default::default()
            };
            only.record(types, "STACK_CONTROL", &m.encode().unwrap(), Some(9));
        }
        assert_eq!(only.rows.len(), 1);
        assert!(only.rows.contains_key(&(
            "STACK_CONTROL".into(),
            Some(9),
            Some("dualarm.stack_control_t".into())
        )));
    }

    #[test]
    fn older_formats_are_named_and_counted() {
        let types = Types::stack().unwrap();
        let mut tally = Tally::default();
        tally.record(types, "EE_STATE", &legacy_bytes(), None);
        let table = tally.table(1.0);
        assert!(table.contains("(older format)"), "{table}");
        assert!(table.contains(lcmtypes::legacy::LIVE_NOTE), "{table}");
        assert!(matches!(
            echo_text(types, &legacy_bytes(), None, false, None),
            Err(EchoError::Undecodable(_))
        ));
    }

    #[test]
    fn echo_prints_a_message_or_a_field_as_text_or_json_and_refuses_garbage() {
        let types = Types::stack().unwrap();
        let msg = EeState {
            seq: 12,
            stack_id: 4,
            ..Default::default()
        }
        .encode()
        .unwrap();
        let text = echo_text(types, &msg, None, false, None).unwrap();
        assert!(text.starts_with("utime: 0\nstack_id: 4\n"), "{text}");
        assert!(text.ends_with("arms: []\n---\n"), "{text}");
        let json = echo_text(types, &msg, None, true, None).unwrap();
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(v["seq"], 12);
        let path = tree::parse_field_path("seq").unwrap();
        assert_eq!(
            echo_text(types, &msg, Some((&path, "seq")), false, None).unwrap(),
            "12\n---\n"
        );
        assert_eq!(
            echo_text(types, &msg, None, false, Some(5)),
            Err(EchoError::OtherStack(4))
        );
        assert!(matches!(
            echo_text(types, b"xyz", None, false, None),
            Err(EchoError::Undecodable(_))
        ));
        let missing = tree::parse_field_path("arms[0]").unwrap();
        assert!(matches!(
            echo_text(types, &msg, Some((&missing, "arms[0]")), false, None),
            Err(EchoError::Select(_))
        ));
    }

    #[test]
    fn hz_lines_name_each_stack() {
        let mut windows = BTreeMap::new();
        let mut w = RateWindow::new(10);
        for k in 0..5 {
            w.push(k as f64 * 0.5);
        }
        windows.insert(Some(3), w);
        windows.insert(Some(4), RateWindow::new(10));
        let lines = hz_lines(&windows, 2);
        assert_eq!(
            lines[0],
            format!(
                "stack 3: {}",
                rate::report(&windows[&Some(3)].stats().unwrap())
            )
        );
        assert!(lines[0].contains("average rate: 2.000 Hz"));
        assert_eq!(lines[1], "stack 4: 0 messages, no rate yet");
        assert_eq!(lines[2], "undecodable: 2");
    }

    #[test]
    fn exact_channel_regexes_escape_metacharacters() {
        assert_eq!(exact("EE_STATE"), "EE_STATE");
        assert_eq!(exact("a.b*"), "a\\.b\\*");
    }
}
