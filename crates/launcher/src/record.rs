//! `--record FILE.lcmlog`: every channel into an LCM event log, from a dedicated thread with
//! its own `Lcm` instance (its own socket and kernel receive buffer), started before the
//! modules. Each message is written as it arrives (liblcm's buffered eventlog writer), and
//! checked on the way: messages of a stack type that fail to decode are counted, and
//! seq-carrying channels go through [`GapTracker`]. `--channels REGEX` ([`ChannelFilter`])
//! records only the channels whose whole name matches, plus [`ALWAYS_RECORDED`] (what makes a
//! log describe its own stack: replay, summary, export and config-diff read them).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use crossbeam_channel::{Receiver, Sender, TryRecvError};
use lcm::{EventLog, Lcm, Message};
use lcmtypes::dualarm::*;
use module_kit::bus::Routes;
use module_kit::{channels, signals};

use crate::gaps::{GapTracker, peek_seq};

/// The receive buffer the recorder asks for (bytes; `scripts/setup.sh` raises
/// `net.core.rmem_max` to it).
pub const RECEIVE_BUFFER: u64 = 8 * 1024 * 1024;

/// The channels every recording keeps, whatever `--channels` says: the launch's configuration
/// and processes, the modules' states, and the operator's commands (a replay feeds holds and
/// resets at their place; a reset starts new gap baselines). All of them are low-rate.
pub const ALWAYS_RECORDED: [&str; 4] = [
    channels::LAUNCH_CONFIG,
    channels::LAUNCH_STATUS,
    channels::MODULE_STATUS,
    channels::STACK_CONTROL,
];

/// `--channels REGEX`: the channels recorded besides [`ALWAYS_RECORDED`], matched against
/// the whole channel name (as liblcm's subscriptions and `dualarm export --channels` match).
#[derive(Debug, Clone)]
pub struct ChannelFilter {
    /// As given on the command line.
    pub text: String,
    whole: regex::Regex,
}

impl ChannelFilter {
    /// Parses `--channels`' value (clap's value parser: an invalid one is a usage error
    /// naming the flag, exit 2).
    pub fn parse(text: &str) -> Result<ChannelFilter, String> {
        regex::Regex::new(text).map_err(|e| e.to_string())?;
        let whole = regex::Regex::new(&format!("^(?:{text})$")).map_err(|e| e.to_string())?;
        Ok(ChannelFilter {
            text: text.to_string(),
            whole,
        })
    }

    /// Whether `channel` is recorded.
    pub fn keeps(&self, channel: &str) -> bool {
        ALWAYS_RECORDED.contains(&channel) || self.whole.is_match(channel)
    }
}

/// Whether `filter` (none: every channel) records `channel`.
pub fn recorded(filter: Option<&ChannelFilter>, channel: &str) -> bool {
    filter.is_none_or(|f| f.keeps(channel))
}

/// Per-channel counts of a recording.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ChannelCount {
    pub messages: u64,
    pub bytes: u64,
    pub decode_errors: u64,
    pub last_decode_error: Option<String>,
}

/// What the recorder saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordReport {
    pub path: PathBuf,
    /// The URL the recorder listened on (with its receive buffer option).
    pub url: String,
    pub events: u64,
    pub bytes: u64,
    pub channels: BTreeMap<String, ChannelCount>,
    pub gaps: GapTracker,
    /// Messages of a stack type (by fingerprint or by channel) that failed to decode.
    pub decode_errors: u64,
    /// Messages of no stack type on no stack channel (other tools' traffic): kept, not checked.
    /// A stack channel is a fixed one or one that has carried a stack type in this recording
    /// (the arms' `<ARM>_STATUS` and `<ARM>_COMMAND`): garbage there is a decode error.
    pub foreign: u64,
    /// Channels that carried a stack type.
    pub stack_channels: std::collections::BTreeSet<String>,
    /// The command ids of the operator resets seen (each starts one new gap baseline,
    /// however many copies arrive).
    pub resets: std::collections::BTreeSet<i64>,
    pub write_errors: u64,
    pub first_write_error: Option<String>,
    /// Set when the kernel caps the receive buffer below [`RECEIVE_BUFFER`].
    pub receive_buffer_note: Option<String>,
    pub duration: Duration,
}

impl RecordReport {
    /// Observes one message (what the recorder does besides writing it).
    pub fn observe(&mut self, channel: &str, data: &[u8]) {
        self.events += 1;
        self.bytes += data.len() as u64;
        let entry = match self.channels.get_mut(channel) {
            Some(e) => e,
            None => self.channels.entry(channel.to_string()).or_default(),
        };
        entry.messages += 1;
        entry.bytes += data.len() as u64;
        let learned = self.stack_channels.contains(channel);
        match check_message(channel, data, learned) {
            Check::Ok => {
                if !learned {
                    self.stack_channels.insert(channel.to_string());
                }
                if let Some(seq) = peek_seq(data) {
                    self.gaps.observe(channel, seq);
                }
                if channel == channels::STACK_CONTROL
                    && let Ok(c) = StackControl::decode(data)
                    && c.command == StackControl::COMMAND_RESET
                    && (c.command_id == 0 || self.resets.insert(c.command_id))
                {
                    self.gaps.new_baseline();
                }
            }
            Check::Foreign => self.foreign += 1,
            Check::Failed(why) => {
                entry.decode_errors += 1;
                entry.last_decode_error = Some(why);
                self.decode_errors += 1;
            }
        }
    }
}

enum Check {
    Ok,
    Foreign,
    Failed(String),
}

fn decodes<T: Message>(data: &[u8]) -> Result<(), String> {
    T::decode(data)
        .map(|_| ())
        .map_err(|e| format!("{}: {e}", T::TYPE_NAME))
}

/// The stack type a fixed channel carries.
fn expected_type(channel: &str) -> Option<u64> {
    Some(match channel {
        channels::MODULE_STATUS => ModuleStatus::FINGERPRINT,
        channels::STACK_CONTROL => StackControl::FINGERPRINT,
        channels::LAUNCH_STATUS => LaunchStatus::FINGERPRINT,
        channels::LAUNCH_CONFIG => LaunchConfig::FINGERPRINT,
        channels::EE_STATE => EeState::FINGERPRINT,
        channels::EE_VELOCITY_COMMAND => EeVelocityCommand::FINGERPRINT,
        channels::PLANNER_STATUS => PlannerStatus::FINGERPRINT,
        channels::RESOLUTION_STATUS => ResolutionStatus::FINGERPRINT,
        _ => return None,
    })
}

/// `stack_channel`: the channel carried a stack type before (it is a stack channel even if
/// [`expected_type`] does not name it).
fn check_message(channel: &str, data: &[u8], stack_channel: bool) -> Check {
    let fingerprint = data
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map(u64::from_be_bytes);
    let result = match fingerprint {
        Some(ArmStatus::FINGERPRINT) => decodes::<ArmStatus>(data),
        Some(ArmCommand::FINGERPRINT) => decodes::<ArmCommand>(data),
        Some(EeState::FINGERPRINT) => decodes::<EeState>(data),
        Some(EeVelocityCommand::FINGERPRINT) => decodes::<EeVelocityCommand>(data),
        Some(PlannerStatus::FINGERPRINT) => decodes::<PlannerStatus>(data),
        Some(ResolutionStatus::FINGERPRINT) => decodes::<ResolutionStatus>(data),
        Some(ModuleStatus::FINGERPRINT) => decodes::<ModuleStatus>(data),
        Some(LaunchStatus::FINGERPRINT) => decodes::<LaunchStatus>(data),
        Some(LaunchConfig::FINGERPRINT) => decodes::<LaunchConfig>(data),
        Some(StackControl::FINGERPRINT) => decodes::<StackControl>(data),
        // An older dualarm on the bus: named, not decoded (never as today's types).
        _ if let Some(old) = lcmtypes::legacy::older_format(data) => {
            Err(format!("{old}: {}", lcmtypes::legacy::LIVE_NOTE))
        }
        _ if expected_type(channel).is_some() || stack_channel => Err(format!(
            "not the channel's type (fingerprint {})",
            fingerprint.map_or_else(|| "missing".into(), |f| format!("{f:#018x}"))
        )),
        _ => return Check::Foreign,
    };
    match result {
        Ok(()) => match (expected_type(channel), fingerprint) {
            (Some(want), Some(got)) if want != got => {
                Check::Failed(format!("not the channel's type (fingerprint {got:#018x})"))
            }
            _ => Check::Ok,
        },
        Err(e) => Check::Failed(e),
    }
}

/// `url` with `recv_buf_size=` added for udpm (other providers have no such option).
pub fn with_receive_buffer(url: &str) -> String {
    if !url.starts_with("udpm://") || url.contains("recv_buf_size=") {
        return url.to_string();
    }
    let sep = if url.contains('?') { '&' } else { '?' };
    format!("{url}{sep}recv_buf_size={RECEIVE_BUFFER}")
}

/// A note when `net.core.rmem_max` caps the receive buffer below what the recorder asks.
pub fn receive_buffer_note() -> Option<String> {
    let text = std::fs::read_to_string("/proc/sys/net/core/rmem_max").ok()?;
    let max: u64 = text.trim().parse().ok()?;
    (max < RECEIVE_BUFFER).then(|| {
        format!(
            "the kernel caps socket receive buffers at {max} bytes (net.core.rmem_max), below the \
             {RECEIVE_BUFFER} asked for; raise it with `sysctl -w net.core.rmem_max={RECEIVE_BUFFER}`"
        )
    })
}

/// A running recorder thread.
pub struct Recorder {
    stop: Sender<()>,
    join: JoinHandle<anyhow::Result<RecordReport>>,
}

/// Longest the final drain may take when traffic does not pause.
const MAX_DRAIN: Duration = Duration::from_secs(2);
/// The final drain ends after this long without a message.
const QUIET: Duration = Duration::from_millis(30);

impl Recorder {
    /// Opens `path`, subscribes to every channel on `url` and on every URL of `routes`
    /// (each with a large receive buffer) and returns once the subscriptions are in place.
    /// With `filter`, only the channels it keeps are written and checked.
    pub fn start(
        url: &str,
        routes: &Routes,
        path: &Path,
        filter: Option<ChannelFilter>,
    ) -> anyhow::Result<Recorder> {
        let routed: Vec<String> = routes
            .urls()
            .into_iter()
            .filter(|u| *u != url)
            .map(with_receive_buffer)
            .collect();
        let url = with_receive_buffer(url);
        let path = path.to_path_buf();
        let (ready_tx, ready_rx) = crossbeam_channel::bounded::<anyhow::Result<()>>(1);
        let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(1);
        let join = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || record(&url, &routed, &path, filter.as_ref(), &ready_tx, &stop_rx))
            .context("starting the recorder thread")?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(())) => Ok(Recorder {
                stop: stop_tx,
                join,
            }),
            Ok(Err(e)) => {
                let _ = join.join();
                Err(e)
            }
            Err(_) => Err(anyhow!("the recorder did not start within 10 s")),
        }
    }

    /// Drains what is queued, closes the log and returns the report.
    pub fn finish(self) -> anyhow::Result<RecordReport> {
        let _ = self.stop.send(());
        self.join
            .join()
            .map_err(|_| anyhow!("the recorder thread panicked"))?
    }
}

/// Waits until one of `fds` is readable or `timeout` passes (an error is a short wait: the
/// loop reads the fds anyway). `pollfds` is reused: no allocation per wake-up.
fn wait_readable(fds: &[i32], pollfds: &mut Vec<libc::pollfd>, timeout: Duration) {
    signals::readable(fds.iter().copied(), pollfds);
    let _ = signals::ppoll(pollfds, timeout);
}

fn record(
    url: &str,
    routed: &[String],
    path: &Path,
    filter: Option<&ChannelFilter>,
    ready: &Sender<anyhow::Result<()>>,
    stop: &Receiver<()>,
) -> anyhow::Result<RecordReport> {
    let setup = || -> anyhow::Result<_> {
        let log = EventLog::create(path).with_context(|| format!("creating {}", path.display()))?;
        let lcm = Lcm::new(Some(url)).with_context(|| format!("recorder LCM on {url}"))?;
        let report = Rc::new(RefCell::new(RecordReport {
            path: path.to_path_buf(),
            url: url.to_string(),
            receive_buffer_note: url
                .starts_with("udpm://")
                .then(receive_buffer_note)
                .flatten(),
            ..Default::default()
        }));
        let log = Rc::new(RefCell::new(log));
        let mut instances = vec![lcm];
        for u in routed {
            instances.push(Lcm::new(Some(u)).with_context(|| format!("recorder LCM on {u}"))?);
        }
        let mut subs = Vec::new();
        for lcm in &instances {
            let (r, l, filter) = (report.clone(), log.clone(), filter.cloned());
            let sub = lcm.subscribe_raw(".*", move |m| {
                if !recorded(filter.as_ref(), m.channel) {
                    return;
                }
                let mut report = r.borrow_mut();
                if let Err(e) = l.borrow_mut().write(m.recv_utime, m.channel, m.data) {
                    report.write_errors += 1;
                    if report.first_write_error.is_none() {
                        report.first_write_error = Some(e.to_string());
                    }
                }
                report.observe(m.channel, m.data);
            })?;
            // Unlimited: a slow disk must delay the log, not drop messages.
            sub.set_queue_capacity(0)?;
            subs.push(sub);
        }
        Ok((instances, subs, report, log))
    };
    let (instances, subs, report, log) = match setup() {
        Ok(s) => {
            let _ = ready.send(Ok(()));
            s
        }
        Err(e) => {
            let _ = ready.send(Err(anyhow!("{e:#}")));
            return Err(e);
        }
    };
    let started = Instant::now();
    // Until asked to stop, or until the launcher side is gone (the sender dropped).
    let fds: Vec<i32> = instances.iter().map(|l| l.fileno()).collect();
    let mut pollfds = Vec::with_capacity(fds.len());
    let drain_all = || -> anyhow::Result<usize> {
        let mut n = 0;
        for l in &instances {
            n += l.drain()?;
        }
        Ok(n)
    };
    while matches!(stop.try_recv(), Err(TryRecvError::Empty)) {
        wait_readable(&fds, &mut pollfds, Duration::from_millis(50));
        drain_all()?;
    }
    let drain_end = Instant::now() + MAX_DRAIN;
    while Instant::now() < drain_end {
        wait_readable(&fds, &mut pollfds, QUIET);
        if drain_all()? == 0 {
            break;
        }
    }
    drop(subs);
    log.borrow_mut().flush()?;
    let mut out = report.borrow().clone();
    out.duration = started.elapsed();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn receive_buffer_is_added_to_udpm_urls_only() {
        assert_eq!(
            with_receive_buffer("udpm://239.255.76.67:7667?ttl=0"),
            "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608"
        );
        assert_eq!(
            with_receive_buffer("udpm://239.255.76.67:7667"),
            "udpm://239.255.76.67:7667?recv_buf_size=8388608"
        );
        assert_eq!(
            with_receive_buffer("udpm://x:1?recv_buf_size=100"),
            "udpm://x:1?recv_buf_size=100"
        );
        assert_eq!(with_receive_buffer("memq://"), "memq://");
    }

    #[test]
    fn channels_match_whole_names_and_the_stacks_own_are_always_kept() {
        let f = ChannelFilter::parse("PLANNER_STATUS|.*_ARM_STATUS").unwrap();
        for kept in [
            "PLANNER_STATUS",
            "LEFT_ARM_STATUS",
            "LAUNCH_CONFIG",
            "LAUNCH_STATUS",
            "MODULE_STATUS",
            "STACK_CONTROL",
        ] {
            assert!(f.keeps(kept), "{kept}");
        }
        // Whole names: a match inside a name is no match.
        for dropped in [
            "EE_STATE",
            "PLANNER_STATUS_2",
            "X_PLANNER_STATUS",
            "LEFT_ARM_COMMAND",
        ] {
            assert!(!f.keeps(dropped), "{dropped}");
        }
        assert!(recorded(None, "EE_STATE"));
        assert!(!recorded(Some(&f), "EE_STATE"));
        let bad = ChannelFilter::parse("EE_(STATE").unwrap_err();
        assert!(bad.contains("unclosed group"), "{bad}");
        // A regex that only reads as one once wrapped is refused too.
        assert!(ChannelFilter::parse("A)|(B").is_err());
    }

    /// `scripts/rmem-max.sh` (run by setup) on `file`: its stderr.
    fn raise_rmem_max(file: &Path) -> String {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/rmem-max.sh");
        let out = std::process::Command::new("bash")
            .arg(&script)
            .arg(file)
            .output()
            .unwrap();
        assert!(out.status.success(), "{out:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    }

    #[test]
    fn setup_raises_rmem_max_to_the_receive_buffer_once_and_never_lowers_it() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/rmem-max.sh");
        let text = std::fs::read_to_string(&script).unwrap();
        assert!(
            text.lines()
                .any(|l| l == format!("WANTED={RECEIVE_BUFFER}")),
            "the script asks for RECEIVE_BUFFER"
        );
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("rmem_max");
        std::fs::write(&file, "4194304\n").unwrap();
        let said = raise_rmem_max(&file);
        assert!(
            said.contains("raised net.core.rmem_max from 4194304 to 8388608 bytes"),
            "{said}"
        );
        assert_eq!(std::fs::read_to_string(&file).unwrap().trim(), "8388608");
        // Idempotent: the second run finds it high enough and says nothing.
        assert_eq!(raise_rmem_max(&file), "");
        std::fs::write(&file, "16777216\n").unwrap();
        assert_eq!(raise_rmem_max(&file), "");
        assert_eq!(std::fs::read_to_string(&file).unwrap().trim(), "16777216");
        // A value nobody may write (read-only even for root): said, not fatal.
        let fixed = Path::new("/proc/sys/kernel/ngroups_max");
        let said = raise_rmem_max(fixed);
        assert!(said.contains("cannot be raised here"), "{said}");
        assert!(
            said.contains("sysctl -w net.core.rmem_max=8388608"),
            "{said}"
        );
        assert!(raise_rmem_max(&dir.path().join("none")).contains("cannot read"));
    }

    #[test]
    fn report_counts_gaps_retries_and_decode_errors() {
        let mut r = RecordReport::default();
        for seq in [0, 1, 1, 3] {
            let m = ArmStatus {
                seq,
                ..Default::default()
            };
            r.observe("LEFT_ARM_STATUS", &m.encode().unwrap());
        }
        let good = PlannerStatus::default().encode().unwrap();
        r.observe("PLANNER_STATUS", &good);
        // Truncated: the right fingerprint, too few bytes.
        r.observe("PLANNER_STATUS", &good[..20]);
        // The wrong type on a stack channel.
        r.observe("EE_STATE", &ModuleStatus::default().encode().unwrap());
        // Somebody else's traffic.
        r.observe("PING", b"hello");
        // A message of the message set before stack ids: a decode error that says so.
        let (old, name) = lcmtypes::legacy::OLDER_FORMAT[0];
        let mut bytes = ModuleStatus::default().encode().unwrap();
        bytes[..8].copy_from_slice(&old.to_be_bytes());
        r.observe("OLD_CHANNEL", &bytes);
        let why = r.channels["OLD_CHANNEL"].last_decode_error.clone().unwrap();
        assert!(
            why.contains(name) && why.contains("before stack ids"),
            "{why}"
        );
        assert_eq!(r.events, 9);
        let arm = &r.gaps.channels["LEFT_ARM_STATUS"];
        assert_eq!((arm.missing, arm.repeats), (1, 1));
        assert_eq!(r.decode_errors, 3);
        assert_eq!(r.channels["PLANNER_STATUS"].decode_errors, 1);
        assert!(
            r.channels["EE_STATE"]
                .last_decode_error
                .as_deref()
                .unwrap()
                .contains("not the channel's type")
        );
        assert_eq!(r.foreign, 1);
        assert_eq!(r.gaps.channels["PLANNER_STATUS"].messages, 1);
    }

    #[test]
    fn garbage_on_an_arm_channel_is_a_decode_error_not_foreign() {
        let mut r = RecordReport::default();
        let status = |seq| {
            ArmStatus {
                seq,
                ..Default::default()
            }
            .encode()
            .unwrap()
        };
        let command = ArmCommand::default().encode().unwrap();
        r.observe("LEFT_ARM_STATUS", &status(0));
        r.observe("LEFT_ARM_COMMAND", &command);
        r.observe("LEFT_ARM_STATUS", b"garbage, not an arm status");
        r.observe("LEFT_ARM_COMMAND", &[0u8; 3]);
        r.observe("LEFT_ARM_STATUS", &status(1));
        assert_eq!((r.decode_errors, r.foreign), (2, 0));
        assert_eq!(r.channels["LEFT_ARM_STATUS"].decode_errors, 1);
        assert_eq!(r.channels["LEFT_ARM_COMMAND"].decode_errors, 1);
        // A channel that never carried a stack type is somebody else's.
        r.observe("PING", b"garbage");
        assert_eq!((r.decode_errors, r.foreign), (2, 1));
    }

    #[test]
    fn a_waiting_status_and_a_reset_are_no_gaps() {
        let mut r = RecordReport::default();
        let planner = |seq| {
            PlannerStatus {
                seq,
                ..Default::default()
            }
            .encode()
            .unwrap()
        };
        let reset = |command_id| {
            StackControl {
                command: StackControl::COMMAND_RESET,
                command_id,
                ..Default::default()
            }
            .encode()
            .unwrap()
        };
        for seq in [0, 1, 2] {
            r.observe("PLANNER_STATUS", &planner(seq));
        }
        // The reset (four copies of one command), the waiting status, the new run.
        for _ in 0..4 {
            r.observe("STACK_CONTROL", &reset(77));
        }
        r.observe("PLANNER_STATUS", &planner(-1));
        r.observe("PLANNER_STATUS", &planner(4000));
        r.observe("PLANNER_STATUS", &planner(4001));
        let s = &r.gaps.channels["PLANNER_STATUS"];
        assert_eq!((s.missing, s.restarts, s.waiting), (0, 0, 1), "{s:?}");
        // Without a reset the same jump is a gap.
        r.observe("PLANNER_STATUS", &planner(4005));
        assert_eq!(r.gaps.channels["PLANNER_STATUS"].missing, 3);
    }
}
