//! What the figures need from a recorded run, read once from the log: the scenario (from
//! LAUNCH_CONFIG), the end-effector states, the planner's statuses, the arms' statuses and
//! commands, and the diagnostics-only `host_utime` stamps for the latency histograms.
//!
//! A lockstep retry repeats a seq: states, statuses and commands are kept once per seq (the
//! first), receive times of every EE_STATE are kept for the period histogram, and every
//! arm status's receive time and run-clock utime (re-publications too) for placing holds.
//!
//! Runs: a reset starts a new planner run (PLANNER_STATUS `run`, 0 for the first); the seqs go
//! on across it (kinematics' EE_STATE seq, the driver's arm seq), so [`RunData::keep_run`]
//! cuts every series at the first seq of each run. Holds: the `held` flag of every module's
//! MODULE_STATUS of the run's stack, on the recorder's clock ([`held_spans`]), placed on the
//! run's clock through the arm statuses received around them ([`RunData::holds`]).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, anyhow};
use dualarm_config::Scenario;
use lcmtypes::Message;
use lcmtypes::dualarm::{
    ArmCommand, ArmStatus, EeState, EeVelocityCommand, ModuleStatus, PlannerStatus,
    ResolutionStatus,
};
use module_kit::{RunMode, channels};

use crate::recorded::{self, RunConfig};

/// One EE_STATE.
#[derive(Debug, Clone)]
pub struct StateSample {
    pub seq: i64,
    pub utime: i64,
    pub host_utime: i64,
    /// Receive time (µs, the recorder's clock) of its first copy.
    pub receipt: i64,
    /// World positions per agent (robot arm order).
    pub positions: Vec<[f64; 3]>,
    /// Per agent: the arm status seq it was computed from.
    pub arm_seqs: Vec<i64>,
}

/// One `<ARM>_STATUS` (the first of its seq).
#[derive(Debug, Clone)]
pub struct StatusSample {
    pub utime: i64,
    pub seq: i64,
    pub host_utime: i64,
    /// rad
    pub position: Vec<f64>,
    /// rad/s, the joint velocities applied during the last step (measured).
    pub velocity: Vec<f64>,
}

/// One `<ARM>_COMMAND` (the first of its seq).
#[derive(Debug, Clone)]
pub struct CommandSample {
    pub utime: i64,
    /// The EE_STATE seq it answers.
    pub seq: i64,
    pub arm_seq: i64,
    pub host_utime: i64,
    /// rad/s, commanded.
    pub velocity: Vec<f64>,
}

/// One arm's statuses and commands.
#[derive(Debug, Clone, Default)]
pub struct ArmData {
    pub name: String,
    pub statuses: Vec<StatusSample>,
    pub commands: Vec<CommandSample>,
    /// (receive time on the recorder's clock, seq, utime) of every status, repeats included.
    pub receipts: Vec<(i64, i64, i64)>,
}

/// A span in which at least one module of the stack said it was held (MODULE_STATUS
/// `held`), on the recorder's clock (µs); `to` is `None` when the log ends held.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldSpan {
    pub from: i64,
    pub to: Option<i64>,
    /// The modules held in it, in the order they were first held.
    pub modules: Vec<String>,
}

/// A hold placed on the run's clock (s since the run's first state).
#[derive(Debug, Clone, PartialEq)]
pub struct Hold {
    pub from: f64,
    pub to: f64,
    /// s of the recorder's (wall) clock it lasted.
    pub wall: f64,
    /// The log ended while held.
    pub open: bool,
    pub modules: Vec<String>,
}

/// The run a figure set shows, when the log has planner runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RunChoice {
    /// PLANNER_STATUS `run` of the run shown.
    pub number: i32,
    /// Every run number of the log, in order.
    pub all: Vec<i32>,
}

/// A recorded run, decoded for plotting.
pub struct RunData {
    pub config: RunConfig,
    pub scenario: Scenario,
    pub states: Vec<StateSample>,
    /// (seq, receive timestamp (µs, the recorder's clock)) of every EE_STATE, retries included.
    pub state_receipts: Vec<(i64, i64)>,
    /// PLANNER_STATUS of a state (seq ≥ 0), once per (run, seq).
    pub planner: Vec<PlannerStatus>,
    /// EE_VELOCITY_COMMAND host_utime by seq.
    pub ee_command_host: BTreeMap<i64, i64>,
    /// In robot arm order.
    pub arms: Vec<ArmData>,
    /// Messages on the stack's channels that did not decode.
    pub decode_errors: usize,
    /// RESOLUTION_STATUS link distances, one per seq with a pair (`min_distance` <
    /// NO_DISTANCE): (utime, m, flags, seq).
    pub links: Vec<(i64, f64, i32, i64)>,
    /// The recorded joint-resolution config's d_s and d_i (m), if it has link clearance.
    pub clearance: Option<(f64, f64)>,
    /// Messages of the previous message set (before stack ids), skipped.
    pub older_format: usize,
    /// MODULE_STATUS of the run's stack: (receive time, module name, held), in log order.
    pub module_held: Vec<(i64, String, bool)>,
    /// Receive time of the log's last event.
    pub last_receipt: i64,
    /// The log's file name, for the titles.
    pub log_name: String,
    /// Set by [`RunData::keep_run`].
    pub run: Option<RunChoice>,
}

/// Why `--run N` cannot be shown.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunChoiceError {
    /// The log has no PLANNER_STATUS of a state, so no runs to choose from.
    NoRuns,
    /// N is not among the log's runs.
    OutOfRange { asked: i32, all: Vec<i32> },
}

impl std::fmt::Display for RunChoiceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunChoiceError::NoRuns => write!(
                f,
                "--run: the log has no PLANNER_STATUS of a state, so there are no runs to choose from"
            ),
            RunChoiceError::OutOfRange { asked, all } => write!(
                f,
                "--run {asked}: the log has {} (the first is 0; each reset starts the next)",
                runs_text(all)
            ),
        }
    }
}

impl std::error::Error for RunChoiceError {}

/// `0`, `0–2`, or `0, 2, 5` when not consecutive.
pub fn runs_text(all: &[i32]) -> String {
    match (all.first(), all.last()) {
        (Some(a), Some(b)) if a == b => format!("run {a}"),
        (Some(a), Some(b)) if all.windows(2).all(|w| w[1] == w[0] + 1) => {
            format!("runs {a}–{b}")
        }
        _ => format!(
            "runs {}",
            all.iter()
                .map(i32::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The first index of `sorted` (ascending by `key`) whose key is at least `at`.
fn lower_bound<T>(sorted: &[T], at: i64, key: impl Fn(&T) -> i64) -> usize {
    sorted.partition_point(|x| key(x) < at)
}

/// Spans in which at least one module was held, from MODULE_STATUS `held` in log order
/// (receive time, module, held). A module's first status counts as a change only when held.
pub fn held_spans(statuses: &[(i64, String, bool)]) -> Vec<HeldSpan> {
    let mut held: BTreeMap<&str, bool> = BTreeMap::new();
    let mut out: Vec<HeldSpan> = Vec::new();
    let mut current: Option<HeldSpan> = None;
    for (at, name, is_held) in statuses {
        let was = held.insert(name.as_str(), *is_held).unwrap_or(false);
        if was == *is_held {
            continue;
        }
        let any = held.values().any(|h| *h);
        match (&mut current, any) {
            (None, true) => {
                current = Some(HeldSpan {
                    from: *at,
                    to: None,
                    modules: vec![name.clone()],
                });
            }
            (Some(span), true) => {
                if *is_held && !span.modules.contains(name) {
                    span.modules.push(name.clone());
                }
            }
            (Some(span), false) => {
                span.to = Some(*at);
                out.extend(current.take());
            }
            (None, false) => {}
        }
    }
    out.extend(current);
    out
}

impl RunData {
    pub fn read(path: &Path) -> anyhow::Result<RunData> {
        let config = RunConfig::from_log(path)?;
        let scenario = config.scenario()?;
        let arm_index: BTreeMap<String, usize> = scenario
            .robot
            .arms()
            .iter()
            .enumerate()
            .map(|(i, a)| (a.name().to_string(), i))
            .collect();
        let mut arms: Vec<ArmData> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| ArmData {
                name: a.name().to_string(),
                ..Default::default()
            })
            .collect();
        let status_channels: Vec<String> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| a.status_channel())
            .collect();
        let command_channels: Vec<String> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| a.command_channel())
            .collect();
        let mut data = RunData {
            config,
            scenario,
            states: Vec::new(),
            state_receipts: Vec::new(),
            planner: Vec::new(),
            ee_command_host: BTreeMap::new(),
            arms: Vec::new(),
            links: Vec::new(),
            clearance: None,
            decode_errors: 0,
            older_format: 0,
            module_held: Vec::new(),
            last_receipt: 0,
            log_name: path.file_name().map_or_else(
                || path.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            ),
            run: None,
        };
        // The distances' reference lines; a config that does not load only loses them.
        data.clearance = data
            .config
            .process("dualarm-joint-resolution")
            .and_then(|p| {
                crate::replay::setup::<dualarm_joint_resolution::JointResolution>(&data.config, p)
                    .ok()
            })
            .and_then(|s| s.clearance)
            .map(|c| (c.params.safety, c.params.influence));
        let mut last_resolution_seq = i64::MIN;
        let mut last_state_seq = i64::MIN;
        let mut seen_planner: BTreeMap<(i32, i64), ()> = BTreeMap::new();
        let mut last_status_seq = vec![i64::MIN; arms.len()];
        let mut last_command_seq = vec![i64::MIN; arms.len()];
        let mut errors = 0usize;
        let mut count = |r: bool| {
            if !r {
                errors += 1;
            }
        };
        let mut events = recorded::events(path)?;
        for ev in &mut events {
            let ch = ev.channel.as_str();
            data.last_receipt = data.last_receipt.max(ev.timestamp);
            if lcmtypes::legacy::older_format(&ev.data).is_some() {
                data.older_format += 1;
                continue;
            }
            match ch {
                channels::EE_STATE => match EeState::decode(&ev.data) {
                    Ok(s) => {
                        data.state_receipts.push((s.seq, ev.timestamp));
                        if s.seq != last_state_seq {
                            last_state_seq = s.seq;
                            data.states.push(StateSample {
                                seq: s.seq,
                                utime: s.utime,
                                host_utime: s.host_utime,
                                receipt: ev.timestamp,
                                positions: s.arms.iter().map(|a| a.position).collect(),
                                arm_seqs: s.arms.iter().map(|a| a.arm_seq).collect(),
                            });
                        }
                    }
                    Err(_) => count(false),
                },
                channels::PLANNER_STATUS => match PlannerStatus::decode(&ev.data) {
                    Ok(p) => {
                        if p.seq >= 0 && seen_planner.insert((p.run, p.seq), ()).is_none() {
                            data.planner.push(p);
                        }
                    }
                    Err(_) => count(false),
                },
                channels::EE_VELOCITY_COMMAND => match EeVelocityCommand::decode(&ev.data) {
                    Ok(c) => {
                        data.ee_command_host.entry(c.seq).or_insert(c.host_utime);
                    }
                    Err(_) => count(false),
                },
                channels::RESOLUTION_STATUS => match ResolutionStatus::decode(&ev.data) {
                    Ok(r) => {
                        if r.seq != last_resolution_seq
                            && r.min_distance < ResolutionStatus::NO_DISTANCE
                        {
                            last_resolution_seq = r.seq;
                            data.links.push((r.utime, r.min_distance, r.flags, r.seq));
                        }
                    }
                    Err(_) => count(false),
                },
                channels::MODULE_STATUS => match ModuleStatus::decode(&ev.data) {
                    Ok(m) => {
                        if data.config.stack_id == 0 || m.stack_id == data.config.stack_id {
                            data.module_held.push((ev.timestamp, m.name, m.held));
                        }
                    }
                    Err(_) => count(false),
                },
                _ => {
                    if let Some(i) = status_channels.iter().position(|c| c == ch) {
                        match ArmStatus::decode(&ev.data) {
                            Ok(s) => {
                                let k = arm_index.get(&s.arm_name).copied().unwrap_or(i);
                                arms[k].receipts.push((ev.timestamp, s.seq, s.utime));
                                if s.seq != last_status_seq[i] {
                                    last_status_seq[i] = s.seq;
                                    arms[k].statuses.push(StatusSample {
                                        utime: s.utime,
                                        seq: s.seq,
                                        host_utime: s.host_utime,
                                        position: s.position,
                                        velocity: s.velocity,
                                    });
                                }
                            }
                            Err(_) => count(false),
                        }
                    } else if let Some(i) = command_channels.iter().position(|c| c == ch) {
                        match ArmCommand::decode(&ev.data) {
                            Ok(c) if c.seq != last_command_seq[i] => {
                                last_command_seq[i] = c.seq;
                                arms[i].commands.push(CommandSample {
                                    utime: c.utime,
                                    seq: c.seq,
                                    arm_seq: c.arm_seq,
                                    host_utime: c.host_utime,
                                    velocity: c.velocity,
                                });
                            }
                            Ok(_) => {}
                            Err(_) => count(false),
                        }
                    }
                }
            }
        }
        recorded::warn_damage("plot", &events);
        data.decode_errors = errors;
        data.arms = arms;
        if data.states.is_empty() {
            return Err(anyhow!("{}: no EE_STATE in the log", path.display()))
                .context("nothing to plot");
        }
        Ok(data)
    }

    pub fn mode(&self) -> RunMode {
        self.config.mode
    }

    /// The state of a seq (states are in seq order within a run).
    pub fn state(&self, seq: i64) -> Option<&StateSample> {
        self.states.iter().find(|s| s.seq == seq)
    }

    /// Every planner run number of the log, in order.
    pub fn runs(&self) -> Vec<i32> {
        let mut runs: Vec<i32> = self.planner.iter().map(|p| p.run).collect();
        runs.sort_unstable();
        runs.dedup();
        runs
    }

    /// Keeps only one planner run (`None`: the last) of every series: PLANNER_STATUS by its
    /// `run`, everything else by seq, from the run's first EE_STATE seq up to the next run's
    /// (arm statuses and commands by the arm seqs of those states). A log without planner
    /// statuses has no runs: `None` keeps everything, a number is an error.
    pub fn keep_run(&mut self, asked: Option<i32>) -> Result<(), RunChoiceError> {
        let all = self.runs();
        let Some(&last) = all.last() else {
            return match asked {
                None => Ok(()),
                Some(_) => Err(RunChoiceError::NoRuns),
            };
        };
        let number = asked.unwrap_or(last);
        if !all.contains(&number) {
            return Err(RunChoiceError::OutOfRange { asked: number, all });
        }
        // The first EE_STATE seq of each run, ascending with the run (seqs go on).
        let first_seq = |run: i32| {
            self.planner
                .iter()
                .filter(|p| p.run == run)
                .map(|p| p.seq)
                .min()
        };
        let from = if Some(&number) == all.first() {
            i64::MIN
        } else {
            first_seq(number).unwrap_or(i64::MIN)
        };
        let to = all
            .iter()
            .find(|&&r| r > number)
            .and_then(|&r| first_seq(r))
            .unwrap_or(i64::MAX);
        let in_run = |seq: i64| (from..to).contains(&seq);
        // The arm seqs the run's states were computed from bound the arm series.
        let arm_from: Vec<i64> = (0..self.arms.len())
            .map(|i| {
                if from == i64::MIN {
                    return i64::MIN;
                }
                self.states
                    .iter()
                    .filter(|s| s.seq >= from)
                    .find_map(|s| s.arm_seqs.get(i).copied())
                    .unwrap_or(i64::MIN)
            })
            .collect();
        let arm_to: Vec<i64> = (0..self.arms.len())
            .map(|i| {
                if to == i64::MAX {
                    return i64::MAX;
                }
                self.states
                    .iter()
                    .filter(|s| s.seq >= to)
                    .find_map(|s| s.arm_seqs.get(i).copied())
                    .unwrap_or(i64::MAX)
            })
            .collect();
        self.planner.retain(|p| p.run == number);
        self.states.retain(|s| in_run(s.seq));
        self.state_receipts.retain(|(seq, _)| in_run(*seq));
        self.ee_command_host.retain(|seq, _| in_run(*seq));
        self.links.retain(|l| in_run(l.3));
        for (i, arm) in self.arms.iter_mut().enumerate() {
            let arm_in_run = |seq: i64| (arm_from[i]..arm_to[i]).contains(&seq);
            arm.statuses.retain(|s| arm_in_run(s.seq));
            arm.receipts.retain(|r| arm_in_run(r.1));
            arm.commands.retain(|c| in_run(c.seq));
        }
        self.run = Some(RunChoice { number, all });
        Ok(())
    }

    /// The utime (µs) the run's clock counts from: its first PLANNER_STATUS's state (the
    /// planner's t = 0), else its first state.
    pub fn origin_utime(&self) -> i64 {
        self.planner
            .first()
            .map(|p| p.utime)
            .or_else(|| self.states.first().map(|s| s.utime))
            .unwrap_or(0)
    }

    /// s on the run's clock (the arms' utime: simulated in lockstep, monotonic in real time;
    /// the planner's t plus the time it was held).
    pub fn run_time(&self, utime: i64) -> f64 {
        crate::recorded::seconds(utime - self.origin_utime())
    }

    /// The holds within the run, on its clock ([`place_holds`]).
    pub fn holds(&self) -> Vec<Hold> {
        let mut receipts: Vec<(i64, i64)> = self
            .arms
            .iter()
            .flat_map(|a| a.receipts.iter().map(|r| (r.0, r.2)))
            .collect();
        receipts.sort_unstable();
        place_holds(
            held_spans(&self.module_held),
            &receipts,
            self.origin_utime(),
            self.last_receipt,
        )
    }
}

/// Held spans (recorder clock) placed on a run's clock: each end at the newest arm status
/// utime received by then (`receipts`: (receive time, utime) of every arm status of the run,
/// by receive time); spans outside the run's receipts are left out, an open one ends at
/// `last_receipt`. A lockstep hold stops the simulated clock, so its span there is (about)
/// zero; `wall` says how long it was.
pub fn place_holds(
    spans: Vec<HeldSpan>,
    receipts: &[(i64, i64)],
    origin_utime: i64,
    last_receipt: i64,
) -> Vec<Hold> {
    let (Some(first), Some(last)) = (receipts.first().copied(), receipts.last().copied()) else {
        return Vec::new();
    };
    let clock_at = |at: i64| -> f64 {
        let k = lower_bound(receipts, at.saturating_add(1), |r| r.0);
        let utime = receipts[..k].iter().map(|r| r.1).max().unwrap_or(first.1);
        crate::recorded::seconds(utime - origin_utime)
    };
    spans
        .into_iter()
        .filter(|h| h.from <= last.0 && h.to.is_none_or(|to| to >= first.0))
        .map(|h| {
            let end = h.to.unwrap_or(last_receipt);
            Hold {
                from: clock_at(h.from.max(first.0)),
                to: clock_at(end.min(last.0).max(h.from)),
                wall: crate::recorded::seconds(end - h.from),
                open: h.to.is_none(),
                modules: h.modules,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(at: i64, name: &str, held: bool) -> (i64, String, bool) {
        (at, name.to_string(), held)
    }

    #[test]
    fn a_held_span_lasts_while_any_module_is_held() {
        let statuses = vec![
            status(0, "planner", false),
            status(0, "sim-arm", false),
            status(100, "planner", true),
            status(120, "sim-arm", true),
            status(150, "planner", true), // a 1 Hz repeat changes nothing
            status(200, "planner", false),
            status(260, "sim-arm", false),
            status(400, "planner", true),
        ];
        assert_eq!(
            held_spans(&statuses),
            vec![
                HeldSpan {
                    from: 100,
                    to: Some(260),
                    modules: vec!["planner".into(), "sim-arm".into()],
                },
                HeldSpan {
                    from: 400,
                    to: None,
                    modules: vec!["planner".into()],
                },
            ]
        );
        assert!(held_spans(&[status(0, "planner", false)]).is_empty());
    }

    #[test]
    fn holds_are_placed_on_the_run_clock_with_their_wall_time() {
        let span = |from, to| HeldSpan {
            from,
            to: Some(to),
            modules: vec!["planner".into()],
        };
        // Real time: the arms' utime runs with the receive time (origin 5 s).
        let realtime: Vec<(i64, i64)> = (0..100)
            .map(|k| (1_000_000 + k * 100_000, 5_000_000 + k * 100_000))
            .collect();
        let holds = place_holds(vec![span(3_000_000, 4_000_000)], &realtime, 5_000_000, 0);
        assert_eq!(holds.len(), 1);
        let h = &holds[0];
        assert!(
            (h.from - 2.0).abs() < 1e-9 && (h.to - 3.0).abs() < 1e-9,
            "{h:?}"
        );
        assert!((h.wall - 1.0).abs() < 1e-9 && !h.open);
        // Lockstep: the arms stand at utime 2 s while held (re-published status), so the
        // hold is an instant of the run's clock that lasted 1 s of wall time.
        let lockstep: Vec<(i64, i64)> = (0..100)
            .map(|k| {
                let at = 1_000_000 + k * 100_000;
                let utime = if at < 3_000_000 {
                    (at - 1_000_000) / 10
                } else if at < 4_000_000 {
                    200_000
                } else {
                    200_000 + (at - 4_000_000) / 10
                };
                (at, utime)
            })
            .collect();
        let holds = place_holds(
            vec![span(3_000_000, 4_000_000), span(50_000_000, 51_000_000)],
            &lockstep,
            0,
            0,
        );
        assert_eq!(
            holds.len(),
            1,
            "a span after the run's receipts is not its: {holds:?}"
        );
        assert!(
            (holds[0].from - 0.2).abs() < 1e-9 && holds[0].to == holds[0].from,
            "{holds:?}"
        );
        assert!((holds[0].wall - 1.0).abs() < 1e-9);
        // Held to the end of the log.
        let open = HeldSpan {
            from: 9_000_000,
            to: None,
            modules: vec!["planner".into()],
        };
        let holds = place_holds(vec![open], &realtime, 5_000_000, 12_000_000);
        assert!(
            holds[0].open && (holds[0].wall - 3.0).abs() < 1e-9,
            "{holds:?}"
        );
        assert!(
            (holds[0].to - 9.9).abs() < 1e-9,
            "ends at the run's last status"
        );
    }

    #[test]
    fn runs_read_as_a_range_or_a_list() {
        assert_eq!(runs_text(&[0]), "run 0");
        assert_eq!(runs_text(&[0, 1, 2]), "runs 0–2");
        assert_eq!(runs_text(&[0, 2]), "runs 0, 2");
        let e = RunChoiceError::OutOfRange {
            asked: 3,
            all: vec![0, 1],
        };
        assert!(
            e.to_string().starts_with("--run 3: the log has runs 0–1"),
            "{e}"
        );
    }
}
