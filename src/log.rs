//! A recorded run, decoded by channel.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dualarm_config::{FileSet, Scenario, ScenarioFile};
use lcm::{LogReader, LogWarning};
use lcmtypes::Message;
use lcmtypes::dualarm::*;

/// Every message of a run log that the stack publishes, decoded.
#[derive(Debug, Default)]
pub struct RunLog {
    pub arm_status: BTreeMap<String, Vec<ArmStatus>>,
    pub arm_command: BTreeMap<String, Vec<ArmCommand>>,
    pub ee_state: Vec<EeState>,
    pub ee_command: Vec<EeVelocityCommand>,
    pub planner: Vec<PlannerStatus>,
    pub resolution: Vec<ResolutionStatus>,
    pub module_status: Vec<ModuleStatus>,
    pub launch_status: Vec<LaunchStatus>,
    pub launch_config: Option<LaunchConfig>,
    /// Messages on known channels that did not decode.
    pub decode_errors: usize,
    pub events: usize,
    /// What the log reader skipped (bad lengths, garbage, a cut-off end): the first ones.
    pub damage: Vec<LogWarning>,
}

fn push<T: Message>(list: &mut Vec<T>, data: &[u8], errors: &mut usize) {
    match T::decode(data) {
        Ok(m) => list.push(m),
        Err(_) => *errors += 1,
    }
}

impl RunLog {
    pub fn read(path: impl AsRef<Path>) -> Result<RunLog, String> {
        let mut log = LogReader::open(path.as_ref()).map_err(|e| e.to_string())?;
        let mut run = RunLog::default();
        for ev in &mut log {
            run.events += 1;
            let errors = &mut run.decode_errors;
            let data = &ev.data[..];
            match ev.channel.as_str() {
                "EE_STATE" => push(&mut run.ee_state, data, errors),
                "EE_VELOCITY_COMMAND" => push(&mut run.ee_command, data, errors),
                "PLANNER_STATUS" => push(&mut run.planner, data, errors),
                "RESOLUTION_STATUS" => push(&mut run.resolution, data, errors),
                "MODULE_STATUS" => push(&mut run.module_status, data, errors),
                "LAUNCH_STATUS" => push(&mut run.launch_status, data, errors),
                "STACK_CONTROL" => {}
                "LAUNCH_CONFIG" => match LaunchConfig::decode(data) {
                    Ok(c) => run.launch_config = Some(c),
                    Err(_) => *errors += 1,
                },
                ch if ch.ends_with("_STATUS") => {
                    let arm = ch.trim_end_matches("_STATUS").to_lowercase();
                    push(run.arm_status.entry(arm).or_default(), data, errors)
                }
                ch if ch.ends_with("_COMMAND") => {
                    let arm = ch.trim_end_matches("_COMMAND").to_lowercase();
                    push(run.arm_command.entry(arm).or_default(), data, errors)
                }
                _ => {}
            }
        }
        run.damage = log.warnings().to_vec();
        Ok(run)
    }

    /// The run's scenario, loaded from the texts recorded in LAUNCH_CONFIG (not from disk).
    pub fn scenario(&self) -> Result<Scenario, String> {
        let config = self
            .launch_config
            .as_ref()
            .ok_or("no LAUNCH_CONFIG in the log")?;
        let texts: Vec<(PathBuf, String)> = config
            .files
            .iter()
            .map(|f| (PathBuf::from(&f.path), f.text.clone()))
            .collect();
        let path = texts
            .iter()
            .find(|(p, text)| dualarm_config::load_str::<ScenarioFile>(p, text).is_ok())
            .map(|(p, _)| p.clone())
            .ok_or("no scenario among the recorded config files")?;
        let mut files = FileSet::from_texts(texts);
        Scenario::load(&mut files, &path).map_err(|e| e.to_string())
    }

    /// EE_STATEs in seq order, each seq once (a lockstep retry repeats a seq identically).
    pub fn unique_states(&self) -> Vec<&EeState> {
        let mut by_seq: BTreeMap<i64, &EeState> = BTreeMap::new();
        for s in &self.ee_state {
            by_seq.entry(s.seq).or_insert(s);
        }
        by_seq.into_values().collect()
    }

    /// PLANNER_STATUS by seq (the first of each seq).
    pub fn planner_by_seq(&self) -> BTreeMap<i64, &PlannerStatus> {
        let mut by_seq = BTreeMap::new();
        for s in &self.planner {
            by_seq.entry(s.seq).or_insert(s);
        }
        by_seq
    }
}

/// One line of a candump log, `(seconds.microseconds) iface ID#HEX`
/// (docs/arm-io-can.md#candump-log-format), read here without the arm-io crate so that the tests
/// check the log against the protocol's description, not against the code that wrote it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CanLine {
    /// µs since the log's epoch.
    pub time_us: u64,
    pub iface: String,
    /// The 11-bit identifier, or the 29-bit one of an extended frame (where SocketCAN's error
    /// frames carry their flag, 0x20000000).
    pub id: u32,
    /// Written with 8 digits: an extended or error frame.
    pub extended: bool,
    pub data: Vec<u8>,
}

impl CanLine {
    fn parse(line: &str) -> Result<CanLine, String> {
        let mut fields = line.split_ascii_whitespace();
        let (Some(ts), Some(iface), Some(frame), None) =
            (fields.next(), fields.next(), fields.next(), fields.next())
        else {
            return Err("expected `(seconds.micros) iface ID#HEX`".into());
        };
        let ts = ts
            .strip_prefix('(')
            .and_then(|t| t.strip_suffix(')'))
            .ok_or("timestamp not in parentheses")?;
        let (secs, micros) = ts.split_once('.').ok_or("timestamp without '.'")?;
        if micros.len() != 6 {
            return Err("timestamp needs 6 digits of microseconds".into());
        }
        let secs: u64 = secs.parse().map_err(|_| "bad seconds")?;
        let micros: u64 = micros.parse().map_err(|_| "bad microseconds")?;
        let (id, hex) = frame.split_once('#').ok_or("no '#'")?;
        if id.len() != 3 && id.len() != 8 {
            return Err(format!(
                "id {id:?}: neither a standard (3-digit) nor an extended (8-digit) id"
            ));
        }
        let upper = |s: &str| {
            s.bytes()
                .all(|b| b.is_ascii_digit() || (b'A'..=b'F').contains(&b))
        };
        if !upper(id) || !upper(hex) || hex.len() % 2 != 0 || hex.len() > 16 {
            return Err(format!(
                "frame {frame:?}: not upper-case hex of at most 8 bytes"
            ));
        }
        let data = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16))
            .collect::<Result<Vec<u8>, _>>()
            .map_err(|e| e.to_string())?;
        Ok(CanLine {
            time_us: secs * 1_000_000 + micros,
            iface: iface.to_string(),
            id: u32::from_str_radix(id, 16).map_err(|e| e.to_string())?,
            extended: id.len() == 8,
            data,
        })
    }
}

/// What a candump line is, by the identifiers and payload of docs/arm-io-can.md, for the checks
/// of motion and halts (the full classification is the robot-sim-bus test's).
impl CanLine {
    /// `ID#HEX`, as candump writes it.
    pub fn text(&self) -> String {
        let data: String = self.data.iter().map(|b| format!("{b:02X}")).collect();
        let width = if self.extended { 8 } else { 3 };
        format!("{:0width$X}#{data}", self.id)
    }

    /// A SocketCAN error report (bus-off, restarted, ...).
    pub fn is_error_frame(&self) -> bool {
        self.extended && self.id & 0x2000_0000 != 0
    }

    /// The module a command or SET (`0x0E0 + id`) goes to.
    pub fn command_module(&self) -> Option<u8> {
        (!self.extended && (0x0E1..=0x0FF).contains(&self.id)).then(|| (self.id - 0x0E0) as u8)
    }

    /// The module a reply (`0x0A0 + id`) comes from.
    pub fn reply_module(&self) -> Option<u8> {
        (!self.extended && (0x0A1..=0x0BF).contains(&self.id)).then(|| (self.id - 0x0A0) as u8)
    }

    /// A halt: `100#02` (every module, `Some(0)`) or `0E<m>#02` (module m).
    pub fn halt(&self) -> Option<u8> {
        if self.data[..] != [0x02] {
            return None;
        }
        if self.id == 0x100 && !self.extended {
            return Some(0);
        }
        self.command_module()
    }

    /// Any motion command (`0x0E0 + id`, `0B <mode> ...`): a frame that moves a module.
    pub fn is_motion(&self) -> bool {
        self.command_module().is_some() && self.data.first() == Some(&0x0B)
    }

    /// An FSTEP_ACK command: (module, target position in module coordinates, time in s).
    pub fn step(&self) -> Option<(u8, f64, f64)> {
        let m = self.command_module()?;
        match self.data[..] {
            [0x0B, 0x10, a, b, c, d, lo, hi] => Some((
                m,
                f64::from(f32::from_le_bytes([a, b, c, d])),
                f64::from(u16::from_le_bytes([lo, hi])) * 1e-3,
            )),
            _ => None,
        }
    }

    /// A motion reply: (module, its position when the command arrived, short state).
    pub fn motion_reply(&self) -> Option<(u8, f64, u8)> {
        let m = self.reply_module()?;
        match self.data[..] {
            [0x0B, _, a, b, c, d, state, ..] => {
                Some((m, f64::from(f32::from_le_bytes([a, b, c, d])), state))
            }
            _ => None,
        }
    }

    /// A position, from a motion reply or a GET 0x3C reply: (module, position).
    pub fn position_reply(&self) -> Option<(u8, f64)> {
        if let Some((m, p, _)) = self.motion_reply() {
            return Some((m, p));
        }
        let m = self.reply_module()?;
        match self.data[..] {
            [0x0A, 0x3C, a, b, c, d] => Some((m, f64::from(f32::from_le_bytes([a, b, c, d])))),
            _ => None,
        }
    }

    /// The first request of a start-up: GET 0x1A (serial) of module 1.
    pub fn is_identification(&self) -> bool {
        !self.extended && self.id == 0x0C1 && self.data[..] == [0x0A, 0x1A]
    }
}

/// Every line of a candump log; the first malformed line is an error naming it.
pub fn read_candump(path: impl AsRef<Path>) -> Result<Vec<CanLine>, String> {
    let text = std::fs::read_to_string(path.as_ref())
        .map_err(|e| format!("{}: {e}", path.as_ref().display()))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| CanLine::parse(l).map_err(|e| format!("line {}: {e}: {l:?}", i + 1)))
        .collect()
}
