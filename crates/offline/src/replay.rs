//! `dualarm replay FILE.lcmlog`: the recorded EE_STATEs through the real planner and
//! joint-resolution code, with the configuration the run recorded, compared with the
//! recorded answers.
//!
//! The planner's and joint-resolution's [`Module`] implementations run in
//! [`module_kit::Harness`]es (`memq://`, manual clock) set up from the LAUNCH_CONFIG texts
//! ([`module_kit::load_setup_from`] over [`RunConfig::files`]), with the launch names and the
//! run mode of the recording. The log is read in order: each EE_STATE goes to both modules
//! (the planner first; its EE_VELOCITY_COMMAND then goes to joint-resolution, as on the bus),
//! each STACK_CONTROL to both at its place, so holds, resumes and resets replay too. At the
//! end both modules are stopped as the launcher stops them (joint-resolution's safe zero).
//!
//! The first answer of every seq is compared with the recorded first answer of that seq on
//! every output channel: EE_VELOCITY_COMMAND, PLANNER_STATUS, every `<ARM>_COMMAND`,
//! RESOLUTION_STATUS. Later answers to a seq (lockstep retries, which answer identically; the
//! safe zero of a module's stop) are counted, not compared, and a seq first seen after the
//! launcher began stopping the run is not held against either side: which of those a module
//! still handled before its SIGTERM is the bus's race, not the controller's computation.
//! The replay's modules run in the recorded stack (its stack id from LAUNCH_CONFIG), so they
//! take the recorded messages as a live stack would, and drop those of any other stack.
//! `host_utime` (a wall clock, diagnostics only) is not compared, nor the publisher's
//! identity (`stack_id`, `instance`: another process in another run), nor are messages of no state
//! (seq < 0: the planner's Waiting status). A pair that differs is compared field by field
//! ([`dualarm_bus_tools::dynamic`]): the largest |difference| of a floating-point field per channel is
//! printed with its seq and field, and the first integer, flag or text field that differs. A
//! first answer missing on either side, an integer or text field that differs, or a float
//! beyond the tolerance is a mismatch (exit 1). In lockstep the tolerance is 0: the replay
//! must be bit-identical.
//!
//! `--against OTHER.lcmlog` compares the answers recorded in another log (the stack of
//! `launch/replay.ron` fed by `lcm-logplayer`) instead of running the modules here.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, anyhow, bail};
use dualarm_bus_tools::dynamic::{Scalar, Types};
use dualarm_joint_resolution::JointResolution;
use dualarm_launcher::gaps::peek_seq;
use dualarm_planner::Planner;
use lcmtypes::Message;
use lcmtypes::dualarm::{
    ArmCommand, EeVelocityCommand, LaunchStatus, PlannerStatus, ResolutionStatus,
};
use module_kit::{Collected, Harness, Module, NoArgs, RunMode, channels, load_setup_from};

use crate::recorded::{self, RecordedProcess, RunConfig};

/// `dualarm replay` as parsed from the command line.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub log: PathBuf,
    /// Largest |difference| of a number that still matches.
    pub tolerance: f64,
    /// Compare with the answers recorded in this log instead of running the modules.
    pub against: Option<PathBuf>,
}

/// An answer message: its seq, and the fields that differ between runs of one computation.
trait Answer: Message + Clone + 'static {
    fn seq(&self) -> i64;
    /// Clears the wall-clock field and the publisher's identity.
    fn clear_run_fields(&mut self);
}

macro_rules! answer {
    ($($t:ty),*) => {$(
        impl Answer for $t {
            fn seq(&self) -> i64 {
                self.seq
            }
            fn clear_run_fields(&mut self) {
                self.host_utime = 0;
                self.stack_id = 0;
                self.instance = 0;
            }
        }
    )*};
}

/// Fields of an answer that are not its computation's: never compared.
const NOT_COMPARED: [&str; 3] = ["host_utime", "stack_id", "instance"];
answer!(
    EeVelocityCommand,
    PlannerStatus,
    ResolutionStatus,
    ArmCommand
);

/// The encoding without the wall-clock field and the identity: equal bytes, equal answers.
fn normalized<T: Answer>(msg: &T) -> anyhow::Result<(i64, Vec<u8>)> {
    let mut m = msg.clone();
    m.clear_run_fields();
    Ok((m.seq(), m.encode().context("re-encoding an answer")?))
}

/// What one output channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    EeCommand,
    PlannerStatus,
    ArmCommand,
    ResolutionStatus,
}

fn normalize_bytes(kind: Kind, data: &[u8]) -> anyhow::Result<(i64, Vec<u8>)> {
    match kind {
        Kind::EeCommand => normalized(&EeVelocityCommand::decode(data)?),
        Kind::PlannerStatus => normalized(&PlannerStatus::decode(data)?),
        Kind::ArmCommand => normalized(&ArmCommand::decode(data)?),
        Kind::ResolutionStatus => normalized(&ResolutionStatus::decode(data)?),
    }
}

/// Answers by seq, in arrival order within a seq.
type BySeq = BTreeMap<i64, Vec<Vec<u8>>>;

/// One compared channel.
struct Channel {
    name: String,
    kind: Kind,
    recorded: BySeq,
    replayed: BySeq,
    /// Recorded messages that did not decode (a damaged log: a mismatch).
    undecodable: usize,
}

impl Channel {
    fn new(name: &str, kind: Kind) -> Channel {
        Channel {
            name: name.to_string(),
            kind,
            recorded: BySeq::new(),
            replayed: BySeq::new(),
            undecodable: 0,
        }
    }
}

fn push(map: &mut BySeq, (seq, bytes): (i64, Vec<u8>)) {
    if seq >= 0 {
        map.entry(seq).or_default().push(bytes);
    }
}

/// The comparison of one channel.
#[derive(Debug, Clone, Default)]
pub struct ChannelReport {
    pub channel: String,
    pub compared: usize,
    /// Recorded answers the replay did not give.
    pub missing: usize,
    /// Replayed answers the log does not have.
    pub extra: usize,
    /// Recorded answers to a state that is not in the log (the recorder lost it): not replayable.
    pub unreplayable: usize,
    /// Answers after the first of their seq, on either side (retries, stop zeros): not compared.
    pub repeats: usize,
    /// Seqs first seen while the launcher stopped the run, answered on one side only.
    pub shutdown: usize,
    /// Pairs that differ beyond the tolerance.
    pub differing: usize,
    pub undecodable: usize,
    /// Largest |a − b| of a floating-point field: value, seq, field.
    pub largest: Option<(f64, i64, String)>,
    /// The first integer, boolean or text field that differs: seq, field.
    pub first_discrete: Option<(i64, String)>,
}

impl ChannelReport {
    pub fn matches(&self) -> bool {
        self.missing == 0 && self.extra == 0 && self.differing == 0 && self.undecodable == 0
    }
}

/// How two encodings of the same type differ.
#[derive(Debug, Clone, Default, PartialEq)]
struct Difference {
    /// Largest |a − b| over the floating-point fields, and the field.
    float: Option<(f64, String)>,
    /// The first integer, boolean or text field that differs (or a field only one side has).
    discrete: Option<String>,
}

fn differences(types: &Types, a: &[u8], b: &[u8]) -> anyhow::Result<Difference> {
    let da = types.decode(a).map_err(|e| anyhow!("{e}"))?;
    let db = types.decode(b).map_err(|e| anyhow!("{e}"))?;
    let fields_b: BTreeMap<&str, &Scalar> = db
        .fields
        .iter()
        .map(|f| (f.name.as_str(), &f.value))
        .collect();
    let mut d = Difference::default();
    let mut seen = BTreeSet::new();
    for f in &da.fields {
        seen.insert(f.name.as_str());
        if NOT_COMPARED.contains(&f.name.as_str()) {
            continue;
        }
        let Some(other) = fields_b.get(f.name.as_str()) else {
            d.discrete.get_or_insert_with(|| f.name.clone());
            continue;
        };
        match (&f.value, *other) {
            (Scalar::F64(_) | Scalar::F32(_), Scalar::F64(_) | Scalar::F32(_)) => {
                let (x, y) = (f.value.as_f64(), other.as_f64());
                // NaN never reaches the wire; count one as an infinite difference anyway.
                let diff = match (x, y) {
                    (Some(x), Some(y)) if (x - y).abs().is_nan() => f64::INFINITY,
                    (Some(x), Some(y)) => (x - y).abs(),
                    _ => f64::INFINITY,
                };
                if d.float.as_ref().is_none_or(|(w, _)| diff > *w) && diff > 0.0 {
                    d.float = Some((diff, f.name.clone()));
                }
            }
            (x, y) if x == y => {}
            _ => {
                d.discrete.get_or_insert_with(|| f.name.clone());
            }
        }
    }
    if let Some(extra) = db.fields.iter().find(|f| !seen.contains(f.name.as_str())) {
        d.discrete.get_or_insert_with(|| extra.name.clone());
    }
    Ok(d)
}

/// The recorded states a comparison needs to know about.
#[derive(Debug, Clone, Default)]
struct States {
    /// Seqs of every recorded EE_STATE.
    all: BTreeSet<i64>,
    /// Seqs whose first EE_STATE was recorded after the launcher began stopping the run.
    shutdown: BTreeSet<i64>,
}

/// Compares the first answer of every seq on both sides.
///
/// Later answers to a seq (a lockstep retry answers it again, identically; a module's stop
/// publishes a safe zero with the last answer's lineage) are counted, not compared: which of
/// them a module still handled while the launcher stopped the run is a race of the bus, not
/// the controller's doing (the determinism tests compare first answers too). For the same
/// reason a seq first seen after the launcher began stopping is not held against either side.
fn compare(types: &Types, ch: &Channel, states: &States, tolerance: f64) -> ChannelReport {
    let mut r = ChannelReport {
        channel: ch.name.clone(),
        undecodable: ch.undecodable,
        ..Default::default()
    };
    let seqs: BTreeSet<i64> = ch
        .recorded
        .keys()
        .chain(ch.replayed.keys())
        .copied()
        .collect();
    for seq in seqs {
        let rec = ch.recorded.get(&seq).map_or(&[][..], Vec::as_slice);
        let rep = ch.replayed.get(&seq).map_or(&[][..], Vec::as_slice);
        r.repeats += rec.len().saturating_sub(1) + rep.len().saturating_sub(1);
        let (a, b) = match (rec.first(), rep.first()) {
            (Some(a), Some(b)) => (a, b),
            _ if states.shutdown.contains(&seq) => {
                r.shutdown += 1;
                continue;
            }
            (Some(_), None) if !states.all.contains(&seq) => {
                r.unreplayable += 1;
                continue;
            }
            (Some(_), None) => {
                r.missing += 1;
                continue;
            }
            (None, _) => {
                r.extra += 1;
                continue;
            }
        };
        r.compared += 1;
        if a == b {
            continue;
        }
        let d = differences(types, a, b).unwrap_or_else(|e| Difference {
            float: None,
            discrete: Some(format!("(undecodable: {e})")),
        });
        let beyond = d.float.as_ref().is_some_and(|(x, _)| *x > tolerance);
        if beyond || d.discrete.is_some() {
            r.differing += 1;
        }
        if let Some((x, field)) = d.float
            && r.largest.as_ref().is_none_or(|(w, _, _)| x > *w)
        {
            r.largest = Some((x, seq, field));
        }
        if let Some(field) = d.discrete
            && r.first_discrete.is_none()
        {
            r.first_discrete = Some((seq, field));
        }
    }
    r
}

/// A module of the recorded run, set up from the recorded texts.
pub(crate) fn setup<M: Module<Args = NoArgs>>(
    config: &RunConfig,
    process: &RecordedProcess,
) -> anyhow::Result<M::Setup> {
    let path = process.config.as_ref().ok_or_else(|| {
        anyhow!(
            "process `{}` has no config in the launch file",
            process.name
        )
    })?;
    let mut files = config.files();
    load_setup_from::<M>(&mut files, path, &NoArgs {}).map_err(|e| {
        anyhow!(
            "process `{}`: the recorded config does not load: {e}",
            process.name
        )
    })
}

fn drain<T: Answer>(collected: &Collected<T>, map: &mut BySeq) -> anyhow::Result<Vec<T>> {
    let msgs = collected.take();
    for m in &msgs {
        push(map, normalized(m)?);
    }
    Ok(msgs)
}

/// The modules of a replay and what they publish.
struct Modules {
    planner: Harness<Planner>,
    planner_state_channel: String,
    ee_command: Collected<EeVelocityCommand>,
    planner_status: Collected<PlannerStatus>,
    resolution: Option<Resolution>,
}

struct Resolution {
    harness: Harness<JointResolution>,
    state_channel: String,
    command_channel: String,
    arm_commands: Vec<Collected<ArmCommand>>,
    status: Collected<ResolutionStatus>,
}

/// Output channel indices in [`Replay::channels`].
const EE_COMMAND: usize = 0;
const PLANNER_STATUS: usize = 1;
const RESOLUTION_STATUS: usize = 2;
const FIRST_ARM: usize = 3;

struct Replay {
    channels: Vec<Channel>,
    states: States,
    /// The launcher's LAUNCH_STATUS said Stopping: the run's shutdown has begun.
    stopping: bool,
    fed_states: usize,
    fed_controls: usize,
    description: String,
}

impl Replay {
    fn new(channels: Vec<Channel>, description: String) -> Replay {
        Replay {
            channels,
            states: States::default(),
            stopping: false,
            fed_states: 0,
            fed_controls: 0,
            description,
        }
    }

    fn channel_index(&self, name: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.name == name)
    }

    /// Notes a recorded EE_STATE.
    fn saw_state(&mut self, data: &[u8]) {
        if let Some(seq) = peek_seq(data)
            && self.states.all.insert(seq)
            && self.stopping
        {
            self.states.shutdown.insert(seq);
        }
    }

    /// Notes the launcher's status (the start of the shutdown).
    fn saw_launch_status(&mut self, data: &[u8]) {
        if let Ok(s) = LaunchStatus::decode(data)
            && s.state >= LaunchStatus::STATE_STOPPING
        {
            self.stopping = true;
        }
    }

    /// Files a recorded message of an output channel.
    fn record(&mut self, channel: &str, data: &[u8]) {
        if let Some(i) = self.channel_index(channel) {
            let ch = &mut self.channels[i];
            match normalize_bytes(ch.kind, data) {
                Ok(answer) => push(&mut ch.recorded, answer),
                Err(_) => ch.undecodable += 1,
            }
        }
    }
}

fn build_modules(config: &RunConfig) -> anyhow::Result<(Modules, Vec<Channel>, String)> {
    let planner_process = config.process("dualarm-planner").ok_or_else(|| {
        anyhow!(
            "the recorded launch file `{}` runs no dualarm-planner: nothing to replay",
            config.launch_path
        )
    })?;
    let planner_setup = setup::<Planner>(config, planner_process)?;
    let pc = planner_setup.channels.clone();
    let stack = config.stack_id;
    let planner =
        Harness::<Planner>::in_stack(planner_setup, &planner_process.name, config.mode, stack)
            .with_context(|| format!("starting the planner `{}`", planner_process.name))?;
    let ee_command = planner.collect::<EeVelocityCommand>(&pc.command);
    let planner_status = planner.collect::<PlannerStatus>(&pc.status);
    let mut outputs = vec![
        Channel::new(&pc.command, Kind::EeCommand),
        Channel::new(&pc.status, Kind::PlannerStatus),
    ];
    let mut description = format!("planner `{}`", planner_process.name);

    let resolution = match config.process("dualarm-joint-resolution") {
        None => None,
        Some(process) => {
            let s = setup::<JointResolution>(config, process)?;
            let arm_channels: Vec<String> =
                s.arms.iter().map(|a| a.command_channel.clone()).collect();
            let rc = s.channels.clone();
            let harness =
                Harness::<JointResolution>::in_stack(s, &process.name, config.mode, stack)
                    .with_context(|| format!("starting joint-resolution `{}`", process.name))?;
            outputs.push(Channel::new(&rc.resolution_status, Kind::ResolutionStatus));
            for c in &arm_channels {
                outputs.push(Channel::new(c, Kind::ArmCommand));
            }
            description.push_str(&format!(" and joint-resolution `{}`", process.name));
            Some(Resolution {
                arm_commands: arm_channels
                    .iter()
                    .map(|c| harness.collect::<ArmCommand>(c))
                    .collect(),
                status: harness.collect::<ResolutionStatus>(&rc.resolution_status),
                harness,
                state_channel: rc.ee_state,
                command_channel: rc.ee_velocity_command,
            })
        }
    };
    Ok((
        Modules {
            planner,
            planner_state_channel: pc.ee_state,
            ee_command,
            planner_status,
            resolution,
        },
        outputs,
        description,
    ))
}

impl Modules {
    /// Lets both modules handle what was published to them, passing the planner's commands on.
    fn step(&mut self, channels: &mut [Channel]) -> anyhow::Result<()> {
        self.planner.step();
        let commands = drain(&self.ee_command, &mut channels[EE_COMMAND].replayed)?;
        drain(&self.planner_status, &mut channels[PLANNER_STATUS].replayed)?;
        if let Some(r) = self.resolution.as_mut() {
            for c in &commands {
                r.harness.publish(&r.command_channel, c);
            }
            r.harness.step();
            self.collect_resolution(channels)?;
        }
        Ok(())
    }

    fn collect_resolution(&self, channels: &mut [Channel]) -> anyhow::Result<()> {
        if let Some(r) = &self.resolution {
            drain(&r.status, &mut channels[RESOLUTION_STATUS].replayed)?;
            for (i, c) in r.arm_commands.iter().enumerate() {
                drain(c, &mut channels[FIRST_ARM + i].replayed)?;
            }
        }
        Ok(())
    }

    /// Stops both as the launcher does at the end of a run (reverse start order).
    fn finish(&mut self, channels: &mut [Channel]) -> anyhow::Result<()> {
        if let Some(r) = self.resolution.as_mut() {
            r.harness.terminate();
        }
        self.collect_resolution(channels)?;
        self.planner.terminate();
        drain(&self.ee_command, &mut channels[EE_COMMAND].replayed)?;
        drain(&self.planner_status, &mut channels[PLANNER_STATUS].replayed)?;
        Ok(())
    }
}

/// Runs the recorded inputs through the modules.
fn replay_modules(log: &Path, config: &RunConfig) -> anyhow::Result<Replay> {
    let (mut modules, outputs, description) = build_modules(config)?;
    let mut replay = Replay::new(outputs, description);
    let mut events = recorded::events(log)?;
    for ev in &mut events {
        let channel = ev.channel.as_str();
        if channel == modules.planner_state_channel {
            replay.saw_state(&ev.data);
            modules.planner.publish_raw(channel, &ev.data);
            if let Some(r) = &modules.resolution {
                r.harness.publish_raw(&r.state_channel, &ev.data);
            }
            replay.fed_states += 1;
            modules.step(&mut replay.channels)?;
        } else if channel == channels::STACK_CONTROL {
            modules.planner.publish_raw(channel, &ev.data);
            if let Some(r) = &modules.resolution {
                r.harness.publish_raw(channel, &ev.data);
            }
            replay.fed_controls += 1;
            modules.step(&mut replay.channels)?;
        } else {
            if channel == channels::LAUNCH_STATUS {
                replay.saw_launch_status(&ev.data);
            }
            if let Some(r) = &modules.resolution
                && channel == r.state_channel
            {
                // joint-resolution reads its states from another channel than the planner.
                r.harness.publish_raw(channel, &ev.data);
            }
            replay.record(channel, &ev.data);
        }
    }
    recorded::warn_damage("replay", &events);
    modules.finish(&mut replay.channels)?;
    Ok(replay)
}

/// The answers recorded in `log` and in `other`, on the output channels of the recorded run.
fn replay_against(log: &Path, other: &Path, config: &RunConfig) -> anyhow::Result<Replay> {
    // Set up as for a replay: the recorded configs must load, and they name the channels.
    let (modules, outputs, description) = build_modules(config)?;
    let state_channel = modules.planner_state_channel.clone();
    drop(modules);
    let mut replay = Replay::new(outputs, description);
    let mut events = recorded::events(log)?;
    for ev in &mut events {
        if ev.channel == state_channel {
            replay.saw_state(&ev.data);
        } else if ev.channel == channels::LAUNCH_STATUS {
            replay.saw_launch_status(&ev.data);
        }
        replay.record(&ev.channel, &ev.data);
    }
    recorded::warn_damage("replay", &events);
    let mut seen = vec![false; replay.channels.len()];
    // The other run's launcher stops it too (at its GoalReached): states it had not seen by
    // then are its shutdown.
    let mut other_stopping = false;
    let mut other_last_state = i64::MIN;
    let mut other_events = recorded::events(other)?;
    for ev in &mut other_events {
        if let Some(i) = replay.channel_index(&ev.channel) {
            seen[i] = true;
            let ch = &mut replay.channels[i];
            if let Ok(answer) = normalize_bytes(ch.kind, &ev.data) {
                push(&mut ch.replayed, answer);
            }
        } else if ev.channel == state_channel {
            replay.fed_states += 1;
            if !other_stopping && let Some(seq) = peek_seq(&ev.data) {
                other_last_state = other_last_state.max(seq);
            }
        } else if ev.channel == channels::LAUNCH_STATUS
            && let Ok(s) = LaunchStatus::decode(&ev.data)
            && s.state >= LaunchStatus::STATE_STOPPING
        {
            other_stopping = true;
        }
    }
    recorded::warn_damage("replay", &other_events);
    if other_stopping {
        let later: Vec<i64> = replay
            .states
            .all
            .range(other_last_state.saturating_add(1)..)
            .copied()
            .collect();
        replay.states.shutdown.extend(later);
    }
    // A module the other run did not have: not compared.
    let mut i = 0;
    replay.channels.retain(|_| {
        i += 1;
        seen[i - 1]
    });
    if replay.channels.is_empty() {
        bail!(
            "{} has none of the recorded output channels",
            other.display()
        );
    }
    Ok(replay)
}

fn format_difference(d: f64) -> String {
    if d == 0.0 {
        "0".into()
    } else if d.is_infinite() {
        "differs".into()
    } else if d.fract() == 0.0 && d < 1e15 {
        // Integer fields (seq, flags): as they are.
        format!("{d:.0}")
    } else {
        format!("{d:.3e}")
    }
}

/// Runs the replay and prints the comparison; the exit code (0 match, 1 mismatch).
pub fn run(opts: &ReplayOptions) -> anyhow::Result<i32> {
    // The modules log their lifecycle at info ("run started", "stopping: SIGTERM"), which
    // reads like a live stack: only their warnings, unless RUST_LOG asks for more.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let quiet = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .finish();
    tracing::subscriber::with_default(quiet, || compare_run(opts))
}

fn compare_run(opts: &ReplayOptions) -> anyhow::Result<i32> {
    let types = Types::stack().map_err(|e| anyhow!(e))?;
    let config = RunConfig::from_log(&opts.log)?;
    let replay = match &opts.against {
        None => replay_modules(&opts.log, &config)?,
        Some(other) => replay_against(&opts.log, other, &config)?,
    };
    let mode = match config.mode {
        RunMode::Lockstep => "lockstep",
        RunMode::Realtime => "real time",
    };
    match &opts.against {
        None => {
            println!(
                "replay of {}: run `{}` ({mode}) through {}, set up from the recorded configuration",
                opts.log.display(),
                config.launch_name,
                replay.description
            );
            println!(
                "fed {} EE_STATE and {} STACK_CONTROL messages in log order",
                replay.fed_states, replay.fed_controls
            );
        }
        Some(other) => println!(
            "comparison of {}: run `{}` ({mode}): the answers recorded in {} against the log's own",
            opts.log.display(),
            config.launch_name,
            other.display()
        ),
    }
    let reports: Vec<ChannelReport> = replay
        .channels
        .iter()
        .map(|c| compare(types, c, &replay.states, opts.tolerance))
        .collect();
    let width = reports
        .iter()
        .map(|r| r.channel.len())
        .max()
        .unwrap_or(7)
        .max(7);
    println!(
        "  {:<width$}  {:>9}  {:>7}  {:>5}  {:>9}  largest difference",
        "channel", "compared", "missing", "extra", "differing"
    );
    for r in &reports {
        let mut largest = match &r.largest {
            None => "0".to_string(),
            Some((d, seq, field)) => {
                format!("{} (seq {seq}, {field})", format_difference(*d))
            }
        };
        if let Some((seq, field)) = &r.first_discrete {
            largest.push_str(&format!("; {field} first differs at seq {seq}"));
        }
        let mut notes = String::new();
        if r.shutdown > 0 {
            notes.push_str(&format!(
                "; {} answers while the run was being stopped, one side only",
                r.shutdown
            ));
        }
        if r.unreplayable > 0 {
            notes.push_str(&format!(
                "; {} answers to states not in the log",
                r.unreplayable
            ));
        }
        if r.undecodable > 0 {
            notes.push_str(&format!("; {} undecodable", r.undecodable));
        }
        println!(
            "  {:<width$}  {:>9}  {:>7}  {:>5}  {:>9}  {largest}{notes}",
            r.channel, r.compared, r.missing, r.extra, r.differing
        );
    }
    let compared: usize = reports.iter().map(|r| r.compared).sum();
    let tolerance = format_difference(opts.tolerance);
    if compared == 0 {
        println!("result: MISMATCH: no answer to compare");
        return Ok(1);
    }
    if reports.iter().all(ChannelReport::matches) {
        println!("result: match: every answer reproduced (tolerance {tolerance})");
        Ok(0)
    } else {
        let bad: Vec<&str> = reports
            .iter()
            .filter(|r| !r.matches())
            .map(|r| r.channel.as_str())
            .collect();
        println!(
            "result: MISMATCH beyond tolerance {tolerance} on {}",
            bad.join(", ")
        );
        Ok(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(recorded: &[(i64, &[u8])], replayed: &[(i64, &[u8])]) -> Channel {
        let mut ch = Channel::new("X", Kind::EeCommand);
        for (seq, b) in recorded {
            push(&mut ch.recorded, (*seq, b.to_vec()));
        }
        for (seq, b) in replayed {
            push(&mut ch.replayed, (*seq, b.to_vec()));
        }
        ch
    }

    fn report(ch: &Channel) -> ChannelReport {
        let states = States {
            all: [1, 2, 3, 4].into_iter().collect(),
            shutdown: [4].into_iter().collect(),
        };
        compare(Types::stack().unwrap(), ch, &states, 0.0)
    }

    #[test]
    fn later_answers_of_a_seq_are_counted_not_compared() {
        // A retry the real module did not answer before its stop zero, and one it did.
        let r = report(&channel(
            &[(1, b"a"), (2, b"b"), (2, b"0")],
            &[(1, b"a"), (2, b"b"), (2, b"b"), (2, b"0")],
        ));
        assert_eq!((r.compared, r.repeats, r.missing, r.extra), (2, 3, 0, 0));
        assert!(r.matches());
    }

    #[test]
    fn first_answers_that_differ_or_lack_are_mismatches() {
        let r = report(&channel(&[(1, b"a")], &[(1, b"c")]));
        assert_eq!((r.compared, r.differing), (1, 1));
        assert!(!r.matches());
        // An answer to a state the log has, not given by the replay.
        let r = report(&channel(&[(1, b"a"), (2, b"b")], &[(1, b"a")]));
        assert_eq!(r.missing, 1);
        assert!(!r.matches());
        // An answer the run did not give.
        let r = report(&channel(&[(1, b"a")], &[(1, b"a"), (3, b"d")]));
        assert_eq!(r.extra, 1);
        assert!(!r.matches());
    }

    #[test]
    fn what_the_bus_decided_is_not_held_against_the_replay() {
        // An answer to a state the recorder lost is not replayable, not missing.
        let r = report(&channel(&[(1, b"a"), (9, b"z")], &[(1, b"a")]));
        assert_eq!((r.unreplayable, r.missing), (1, 0));
        // A state first seen while the launcher stopped the run, answered on one side.
        let r = report(&channel(&[(1, b"a")], &[(1, b"a"), (4, b"d")]));
        assert_eq!((r.shutdown, r.extra), (1, 0));
        assert!(r.matches());
        // Statuses of no state (seq -1) are not compared.
        let r = report(&channel(&[(-1, b"w"), (1, b"a")], &[(1, b"a")]));
        assert_eq!((r.compared, r.missing), (1, 0));
    }
}
