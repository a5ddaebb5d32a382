//! The end-of-run summary: a pure function ([`summarize`]) from what was collected (process
//! outcomes, [`BusStats`], the recorder's report, the stop reason, joint speed limits) to a
//! [`Summary`] with the exit code, and [`render`] to text.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use crate::exit_codes;
use crate::monitor::BusStats;
use crate::record::RecordReport;

/// Joint speed limits by arm name (rad/s, joint order), from the robot description.
pub type SpeedLimits = BTreeMap<String, Vec<f64>>;

/// Which clock a time limit counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// Wall seconds since every process was Running (`Duration`).
    Wall,
    /// Planner time `t` (`SimTime`).
    Sim,
}

/// Why a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    GoalReached {
        t: f64,
    },
    /// A time limit; with `GoalReached` listed the goal was not reached by then.
    TimeLimit {
        clock: Clock,
        seconds: f64,
        goal_listed: bool,
    },
    Fault {
        module: String,
        error: String,
    },
    /// A required process exited while the run went on (no restart left).
    ProcessDied {
        name: String,
        exit_code: i32,
        error: String,
    },
    NotReady {
        name: String,
        timeout: f64,
    },
    /// A required process could not be started.
    NotStarted {
        name: String,
        why: String,
    },
    /// STACK_CONTROL stop on the bus (`dualarm stop`).
    Operator {
        reason: String,
        sender: String,
    },
    /// The launcher got SIGINT (Ctrl-C) or SIGTERM.
    Signal {
        signal: i32,
    },
    /// No process left running.
    AllExited,
    /// The launcher's own loop failed (it stopped every process without the bus).
    LauncherFailed {
        error: String,
    },
    /// A required process of another host ended (its launcher's LAUNCH_STATUS says how).
    RemoteDied {
        name: String,
        host: String,
        exit_code: i32,
        error: String,
    },
    /// Required processes of another host not heard for longer than `remote_timeout`.
    RemoteLost {
        host: String,
        names: Vec<String>,
        seconds: f64,
    },
    /// Processes of another host never heard Running within `remote_start_timeout`.
    RemoteNotHeard {
        host: String,
        names: Vec<String>,
        timeout: f64,
    },
    /// Another host's launcher stopped its part of the run, for a reason this one did not
    /// see itself.
    RemoteStopped {
        host: String,
        reason: String,
    },
}

/// "exit code 3" or "killed by SIGKILL" for a LAUNCH_STATUS-style code (128 + n after signal n).
pub fn describe_exit(code: i32) -> String {
    if code > 128 && code < 128 + 65 {
        format!("killed by {}", signal_name(code - 128))
    } else {
        format!("exit code {code}")
    }
}

pub use module_kit::signals::signal_name;

impl StopReason {
    /// The launcher's exit code for this reason (before the clean-stop check).
    pub fn exit_code(&self) -> i32 {
        match self {
            StopReason::GoalReached { .. } | StopReason::AllExited => exit_codes::SUCCESS,
            StopReason::TimeLimit { goal_listed, .. } => {
                if *goal_listed {
                    exit_codes::TIME_LIMIT
                } else {
                    exit_codes::SUCCESS
                }
            }
            StopReason::Fault { .. }
            | StopReason::ProcessDied { .. }
            | StopReason::NotReady { .. }
            | StopReason::NotStarted { .. }
            | StopReason::LauncherFailed { .. }
            | StopReason::RemoteDied { .. }
            | StopReason::RemoteLost { .. }
            | StopReason::RemoteNotHeard { .. }
            | StopReason::RemoteStopped { .. } => exit_codes::FAILURE,
            StopReason::Operator { .. } => exit_codes::OPERATOR_STOP,
            StopReason::Signal { signal } => 128 + signal,
        }
    }

    pub fn describe(&self) -> String {
        match self {
            StopReason::GoalReached { t } => format!("goal reached at t = {t:.3} s"),
            StopReason::TimeLimit {
                clock,
                seconds,
                goal_listed,
            } => {
                let what = match clock {
                    Clock::Wall => format!("{seconds} s"),
                    Clock::Sim => format!("{seconds} s of planner time"),
                };
                if *goal_listed {
                    format!("goal not reached within {what}")
                } else {
                    format!("time limit of {what} reached")
                }
            }
            StopReason::Fault { module, error } => {
                if error.is_empty() {
                    format!("{module} faulted")
                } else {
                    format!("{module} faulted: {error}")
                }
            }
            StopReason::ProcessDied {
                name,
                exit_code,
                error,
            } => {
                let mut s = format!(
                    "required process {name} died ({})",
                    describe_exit(*exit_code)
                );
                if !error.is_empty() {
                    let _ = write!(s, ": {error}");
                }
                s
            }
            StopReason::NotReady { name, timeout } => {
                format!("{name} was not Running within its ready_timeout of {timeout} s")
            }
            StopReason::NotStarted { name, why } => format!("{name} could not start: {why}"),
            StopReason::Operator { reason, sender } => {
                let mut s = "stopped by operator".to_string();
                if !reason.is_empty() {
                    let _ = write!(s, ": {reason}");
                }
                if !sender.is_empty() {
                    let _ = write!(s, " ({sender})");
                }
                s
            }
            StopReason::Signal { signal } => {
                format!("the launcher got {}", signal_name(*signal))
            }
            StopReason::AllExited => "every process exited".to_string(),
            StopReason::LauncherFailed { error } => format!("the launcher failed: {error}"),
            StopReason::RemoteDied {
                name,
                host,
                exit_code,
                error,
            } => {
                let mut s = format!(
                    "required process {name} on host {host} died ({})",
                    describe_exit(*exit_code)
                );
                if !error.is_empty() {
                    let _ = write!(s, ": {error}");
                }
                s
            }
            StopReason::RemoteLost {
                host,
                names,
                seconds,
            } => format!(
                "lost {} on host {host}: not heard for {seconds:.1} s (remote_timeout)",
                names.join(", ")
            ),
            StopReason::RemoteNotHeard {
                host,
                names,
                timeout,
            } => format!(
                "{} on host {host} not heard Running within remote_start_timeout of {timeout} s",
                names.join(", ")
            ),
            StopReason::RemoteStopped { host, reason } => {
                format!("the launcher of host {host} stopped: {reason}")
            }
        }
    }
}

/// How one process ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessOutcome {
    pub name: String,
    /// "Exited", "Failed", "Killed", "Not started", ...
    pub state: String,
    /// Last exit code, 128 + n after signal n; `None` if it never ran.
    pub exit_code: Option<i32>,
    pub restarts: u32,
    pub required: bool,
    pub last_error: String,
    /// Exited 0, or by the stop signal the launcher sent, or never started because the
    /// run ended first.
    pub clean: bool,
}

/// Everything [`summarize`] needs.
#[derive(Debug)]
pub struct RunRecord<'a> {
    pub launch_name: String,
    pub run_dir: PathBuf,
    pub wall: Duration,
    pub processes: Vec<ProcessOutcome>,
    pub bus: &'a BusStats,
    pub speed_limits: Option<&'a SpeedLimits>,
    pub recorder: Option<&'a RecordReport>,
    pub reason: StopReason,
}

/// The largest joint speed of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSpeed {
    pub arm: String,
    /// 1-based.
    pub joint: usize,
    pub speed: f64,
    pub limit: Option<f64>,
}

/// What was lost on the way.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Losses {
    /// Missing seqs per channel as the recorder saw them (`None` without `--record`).
    pub recorder_missing: Option<BTreeMap<String, u64>>,
    /// Missing seqs on the channels the launcher itself listens to.
    pub launcher_missing: u64,
    pub recorder_decode_errors: Option<u64>,
    pub launcher_decode_errors: u64,
    /// MODULE_STATUS decode_errors summed over modules.
    pub module_decode_errors: i64,
    /// Lockstep retries: arm statuses flagged FLAG_RETRY.
    pub retries: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub launch_name: String,
    pub exit_code: i32,
    pub reason: String,
    /// Processes that did not stop cleanly (they turn a success into exit 1).
    pub unclean: Vec<String>,
    pub processes: Vec<ProcessOutcome>,
    pub goal_reached_t: Option<f64>,
    /// Largest distance to goal in the last PLANNER_STATUS.
    pub final_goal_distance: Option<f64>,
    pub planner_messages: u64,
    pub min_margin: Option<f64>,
    pub min_margin_m: Option<f64>,
    pub min_agent_clearance: Option<f64>,
    pub min_obstacle_clearance: Option<f64>,
    /// m: the smallest link distance of the run (RESOLUTION_STATUS) and its pair.
    pub min_link_distance: Option<(f64, String)>,
    /// RESOLUTION_STATUS messages with a clearance constraint active.
    pub link_constrained: u64,
    /// joint-resolution's clearance stop happened (FLAG_CLEARANCE_STOP).
    pub link_stop: bool,
    pub joint_speed: Option<JointSpeed>,
    /// A joint over its limit (speed > limit).
    pub speed_over_limit: bool,
    pub losses: Losses,
    pub record: Option<RecordLine>,
    pub run_dir: PathBuf,
    pub wall: Duration,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RecordLine {
    pub path: PathBuf,
    pub events: u64,
    pub bytes: u64,
    pub note: Option<String>,
}

fn largest_joint_speed(bus: &BusStats, limits: Option<&SpeedLimits>) -> Option<JointSpeed> {
    let mut best: Option<(f64, JointSpeed)> = None;
    for (channel, arm) in &bus.arms {
        let name = if arm.arm_name.is_empty() {
            channel.clone()
        } else {
            arm.arm_name.clone()
        };
        let arm_limits = limits.and_then(|l| l.get(&arm.arm_name));
        for (j, &speed) in arm.max_speed.iter().enumerate() {
            let limit = arm_limits.and_then(|l| l.get(j).copied());
            // With limits, the worst is the closest to its limit; without, the fastest.
            let key = match limit {
                Some(l) if l > 0.0 => speed / l,
                _ if limits.is_some() => 0.0,
                _ => speed,
            };
            if best.as_ref().is_none_or(|(k, _)| key > *k) {
                best = Some((
                    key,
                    JointSpeed {
                        arm: name.clone(),
                        joint: j + 1,
                        speed,
                        limit,
                    },
                ));
            }
        }
    }
    best.map(|(_, s)| s)
}

/// Computes the summary and the launcher's exit code.
pub fn summarize(run: &RunRecord<'_>) -> Summary {
    let unclean: Vec<String> = run
        .processes
        .iter()
        .filter(|p| !p.clean)
        .map(|p| p.name.clone())
        .collect();
    let mut exit_code = run.reason.exit_code();
    let mut reason = run.reason.describe();
    // A run that met its goal but left a process that would not stop (or stopped with an
    // error) is not a clean success: scripts must see it.
    if exit_code == exit_codes::SUCCESS && !unclean.is_empty() {
        exit_code = exit_codes::FAILURE;
        let _ = write!(reason, "; did not stop cleanly: {}", unclean.join(", "));
    }
    let planner = &run.bus.planner;
    let joint_speed = largest_joint_speed(run.bus, run.speed_limits);
    let speed_over_limit = joint_speed
        .as_ref()
        .is_some_and(|s| s.limit.is_some_and(|l| s.speed > l));
    Summary {
        launch_name: run.launch_name.clone(),
        exit_code,
        reason,
        unclean,
        processes: run.processes.clone(),
        goal_reached_t: planner.goal_reached_t,
        final_goal_distance: planner.goal_distance(),
        planner_messages: planner.messages,
        min_margin: planner.min_margin,
        min_margin_m: planner.min_margin_m,
        min_agent_clearance: planner.min_agent_clearance,
        min_obstacle_clearance: planner.min_obstacle_clearance,
        min_link_distance: run.bus.links.closest.clone(),
        link_constrained: run.bus.links.constrained,
        link_stop: run.bus.links.stopped,
        joint_speed,
        speed_over_limit,
        losses: Losses {
            recorder_missing: run.recorder.map(|r| {
                r.gaps
                    .channels
                    .iter()
                    .map(|(c, s)| (c.clone(), s.missing))
                    .collect()
            }),
            launcher_missing: run.bus.gaps.missing(),
            recorder_decode_errors: run.recorder.map(|r| r.decode_errors),
            launcher_decode_errors: run.bus.decode_errors,
            module_decode_errors: run.bus.module_decode_errors(),
            retries: run.bus.arm_retries(),
        },
        record: run.recorder.map(|r| RecordLine {
            path: r.path.clone(),
            events: r.events,
            bytes: r.bytes,
            note: r.receive_buffer_note.clone(),
        }),
        run_dir: run.run_dir.clone(),
        wall: run.wall,
    }
}

/// `v`, or why there is nothing to show.
fn or_none(v: Option<String>, planner_messages: u64) -> String {
    v.unwrap_or_else(|| {
        if planner_messages == 0 {
            "no PLANNER_STATUS seen".to_string()
        } else {
            "-".to_string()
        }
    })
}

/// The summary as printed at the end of a run (and saved as `summary.txt`).
pub fn render(s: &Summary) -> String {
    let mut out = String::new();
    let verdict = match s.exit_code {
        exit_codes::SUCCESS => "success",
        exit_codes::OPERATOR_STOP => "stopped",
        c if c > 128 => "interrupted",
        _ => "FAILED",
    };
    let _ = writeln!(
        out,
        "== {}: {verdict} (exit {}): {}",
        s.launch_name, s.exit_code, s.reason
    );
    let width = s
        .processes
        .iter()
        .map(|p| p.name.len())
        .max()
        .unwrap_or(0)
        .max(7);
    let state_width = s
        .processes
        .iter()
        .map(|p| p.state.chars().count())
        .max()
        .unwrap_or(0)
        .max(11);
    let _ = writeln!(
        out,
        "  {:<width$}  {:<state_width$} {:>5} {:>8}  {:<8}  last error",
        "process", "state", "exit", "restarts", "required"
    );
    for p in &s.processes {
        let exit = p
            .exit_code
            .map_or_else(|| "-".to_string(), |c| c.to_string());
        let _ = writeln!(
            out,
            "  {:<width$}  {:<state_width$} {:>5} {:>8}  {:<8}  {}",
            p.name,
            p.state,
            exit,
            p.restarts,
            if p.required { "yes" } else { "no" },
            p.last_error
        );
    }
    let goal = match (s.goal_reached_t, s.final_goal_distance) {
        (Some(t), _) => Some(format!("reached at t = {t:.3} s (planner time)")),
        (None, Some(d)) => Some(format!("not reached (largest distance {d:.4} m)")),
        (None, None) if s.planner_messages > 0 => Some("not reached".to_string()),
        (None, None) => None,
    };
    let n = s.planner_messages;
    let _ = writeln!(out, "  goal             {}", or_none(goal, n));
    let margin = s.min_margin.map(|m| {
        let metres = s
            .min_margin_m
            .map_or_else(String::new, |mm| format!(", {mm:.3e} m"));
        format!("smallest {m:.4} (normalised){metres}")
    });
    let _ = writeln!(out, "  bound margin     {}", or_none(margin, n));
    let clearance = match (s.min_agent_clearance, s.min_obstacle_clearance) {
        (None, None) => None,
        (aa, ao) => {
            let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.4} m"));
            Some(format!(
                "smallest agent–agent {}, agent–obstacle {}",
                f(aa),
                f(ao)
            ))
        }
    };
    let _ = writeln!(out, "  clearance        {}", or_none(clearance, n));
    if let Some((d, pair)) = &s.min_link_distance {
        let mut line = format!("smallest {d:.4} m ({pair})");
        if *d < 0.0 {
            line.push_str(" (CONTACT)");
        }
        if s.link_constrained > 0 {
            let _ = write!(line, ", constrained in {} steps", s.link_constrained);
        }
        if s.link_stop {
            line.push_str(", clearance stop");
        }
        let _ = writeln!(out, "  link distance    {line}");
    }
    let speed = match &s.joint_speed {
        None => "no arm status seen".to_string(),
        Some(j) => {
            let mut t = format!("largest {:.4} rad/s ({} joint {})", j.speed, j.arm, j.joint);
            match j.limit {
                Some(l) => {
                    let _ = write!(
                        t,
                        ", {:.0} % of its limit {l:.4} rad/s{}",
                        100.0 * j.speed / l,
                        if s.speed_over_limit {
                            " (OVER THE LIMIT)"
                        } else {
                            ""
                        }
                    );
                }
                None => t.push_str(", limit unknown (no robot description read)"),
            }
            t
        }
    };
    let _ = writeln!(out, "  joint speed      {speed}");
    let l = &s.losses;
    let mut lost = match &l.recorder_missing {
        Some(per_channel) => {
            let total: u64 = per_channel.values().sum();
            let mut t = format!(
                "{total} missing seqs (recorder; channels with seq: {})",
                per_channel.len()
            );
            let lossy: Vec<String> = per_channel
                .iter()
                .filter(|(_, n)| **n > 0)
                .map(|(c, n)| format!("{c} {n}"))
                .collect();
            if !lossy.is_empty() {
                let _ = write!(t, ": {}", lossy.join(", "));
            }
            t
        }
        None => format!(
            "{} missing seqs (launcher's channels; --record checks every channel)",
            l.launcher_missing
        ),
    };
    let _ = write!(
        lost,
        "; decode errors: {} module, {} launcher",
        l.module_decode_errors, l.launcher_decode_errors
    );
    if let Some(r) = l.recorder_decode_errors {
        let _ = write!(lost, ", {r} recorder");
    }
    let _ = write!(lost, "; lockstep retries {}", l.retries);
    let _ = writeln!(out, "  messages lost    {lost}");
    if let Some(r) = &s.record {
        let _ = writeln!(
            out,
            "  record           {}: {} events, {:.1} kB",
            r.path.display(),
            r.events,
            r.bytes as f64 / 1e3
        );
        if let Some(note) = &r.note {
            let _ = writeln!(out, "                   note: {note}");
        }
    }
    let _ = writeln!(out, "  stop reason      {}", s.reason);
    let _ = writeln!(out, "  wall time        {:.2} s", s.wall.as_secs_f64());
    let _ = writeln!(out, "  run folder       {}", s.run_dir.display());
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaps::GapTracker;
    use crate::monitor::ArmStats;
    use lcm::Message;
    use lcmtypes::dualarm::{PlannerStatus, ResolutionStatus};
    use std::time::Instant;

    fn outcome(name: &str, code: i32, clean: bool) -> ProcessOutcome {
        ProcessOutcome {
            name: name.into(),
            state: if clean { "Exited" } else { "Killed" }.into(),
            exit_code: Some(code),
            restarts: 0,
            required: true,
            last_error: String::new(),
            clean,
        }
    }

    fn record<'a>(bus: &'a BusStats, reason: StopReason) -> RunRecord<'a> {
        RunRecord {
            launch_name: "t".into(),
            run_dir: "runs/x".into(),
            wall: Duration::from_secs(3),
            processes: vec![outcome("a", 0, true), outcome("b", 0, true)],
            bus,
            speed_limits: None,
            recorder: None,
            reason,
        }
    }

    #[test]
    fn exit_codes_follow_the_reason() {
        let bus = BusStats::default();
        let cases = [
            (StopReason::GoalReached { t: 1.0 }, 0),
            (
                StopReason::TimeLimit {
                    clock: Clock::Wall,
                    seconds: 30.0,
                    goal_listed: true,
                },
                3,
            ),
            (
                StopReason::TimeLimit {
                    clock: Clock::Sim,
                    seconds: 30.0,
                    goal_listed: false,
                },
                0,
            ),
            (
                StopReason::Fault {
                    module: "planner".into(),
                    error: "bound left".into(),
                },
                1,
            ),
            (
                StopReason::Operator {
                    reason: "x".into(),
                    sender: String::new(),
                },
                4,
            ),
            (
                StopReason::Signal {
                    signal: libc::SIGINT,
                },
                130,
            ),
            (
                StopReason::Signal {
                    signal: libc::SIGTERM,
                },
                143,
            ),
        ];
        for (reason, code) in cases {
            let s = summarize(&record(&bus, reason.clone()));
            assert_eq!(s.exit_code, code, "{reason:?}");
        }
        let s = summarize(&record(
            &bus,
            StopReason::TimeLimit {
                clock: Clock::Wall,
                seconds: 30.0,
                goal_listed: true,
            },
        ));
        assert_eq!(s.reason, "goal not reached within 30 s");
    }

    #[test]
    fn an_unclean_stop_turns_success_into_failure_but_not_other_codes() {
        let bus = BusStats::default();
        let mut r = record(&bus, StopReason::GoalReached { t: 2.0 });
        r.processes[1] = outcome("b", 137, false);
        let s = summarize(&r);
        assert_eq!(s.exit_code, 1);
        assert_eq!(s.unclean, ["b"]);
        assert!(s.reason.contains("did not stop cleanly: b"), "{}", s.reason);
        r.reason = StopReason::Operator {
            reason: "done".into(),
            sender: String::new(),
        };
        let s = summarize(&r);
        assert_eq!(s.exit_code, 4);
        assert!(render(&s).starts_with("== t: stopped (exit 4): stopped by operator: done"));
        r.reason = StopReason::Signal {
            signal: libc::SIGINT,
        };
        assert!(render(&summarize(&r)).starts_with("== t: interrupted (exit 130)"));
        r.reason = StopReason::NotReady {
            name: "a".into(),
            timeout: 1.0,
        };
        assert!(render(&summarize(&r)).starts_with("== t: FAILED (exit 1)"));
    }

    /// The smallest link distance of the run and its pair, from every RESOLUTION_STATUS (the
    /// no-pair sentinel never wins); contact, constraint and stop are said.
    #[test]
    fn the_smallest_link_distance_and_its_pair_are_reported() {
        let mut bus = BusStats::default();
        let now = Instant::now();
        let r = record(&bus, StopReason::GoalReached { t: 1.0 });
        assert_eq!(summarize(&r).min_link_distance, None);
        assert!(!render(&summarize(&r)).contains("link distance"));
        for (d, pair, flags) in [
            (0.30, "left_arm.hand–right_arm.hand", 0),
            (ResolutionStatus::NO_DISTANCE, "", 0),
            (
                0.02,
                "left_arm.forearm–right_arm.forearm",
                ResolutionStatus::FLAG_CLEARANCE_ACTIVE,
            ),
            (
                0.05,
                "left_arm.hand–right_arm.hand",
                ResolutionStatus::FLAG_CLEARANCE_STOP,
            ),
        ] {
            let s = ResolutionStatus {
                min_distance: d,
                closest_pair: pair.into(),
                flags,
                ..Default::default()
            };
            bus.observe("RESOLUTION_STATUS", &s.encode().unwrap(), now);
        }
        let s = summarize(&record(&bus, StopReason::GoalReached { t: 1.0 }));
        assert_eq!(
            s.min_link_distance,
            Some((0.02, "left_arm.forearm–right_arm.forearm".to_string()))
        );
        let text = render(&s);
        assert!(
            text.contains(
                "  link distance    smallest 0.0200 m (left_arm.forearm–right_arm.forearm), \
                 constrained in 1 steps, clearance stop\n"
            ),
            "{text}"
        );
        let contact = ResolutionStatus {
            min_distance: -0.01,
            closest_pair: "left_arm.forearm–right_arm.upper_arm".into(),
            ..Default::default()
        };
        bus.observe("RESOLUTION_STATUS", &contact.encode().unwrap(), now);
        let text = render(&summarize(&record(
            &bus,
            StopReason::GoalReached { t: 1.0 },
        )));
        assert!(
            text.contains("smallest -0.0100 m (left_arm.forearm–right_arm.upper_arm) (CONTACT)"),
            "{text}"
        );
    }

    #[test]
    fn planner_figures_and_losses_are_reported() {
        let mut bus = BusStats::default();
        let now = Instant::now();
        for (t, goal, margin, clearance) in [
            (0.0, false, 0.5, [0.3, 0.2]),
            (1.0, false, 0.1, [0.05, 0.4]),
            (2.0, true, 0.2, [0.2, 0.01]),
        ] {
            let s = PlannerStatus {
                t,
                num_agents: 2,
                goal_distance: vec![0.0, if goal { 0.005 } else { 0.5 }],
                goal_reached: goal,
                num_components: 1,
                e: vec![0.0],
                rho: vec![1.0],
                eps: vec![0.0],
                margin: vec![margin],
                margin_m: vec![margin / 10.0],
                min_margin: margin,
                min_margin_m: margin / 10.0,
                num_edges: 2,
                clearance: clearance.to_vec(),
                ..Default::default()
            };
            bus.observe("PLANNER_STATUS", &s.encode().unwrap(), now);
        }
        bus.arms.insert(
            "LEFT_ARM_STATUS".into(),
            ArmStats {
                arm_name: "left_arm".into(),
                messages: 10,
                max_speed: vec![0.1, 0.3, 0.2],
                retries: 2,
            },
        );
        bus.arms.insert(
            "RIGHT_ARM_STATUS".into(),
            ArmStats {
                arm_name: "right_arm".into(),
                messages: 10,
                max_speed: vec![0.25, 0.1, 0.1],
                retries: 1,
            },
        );
        let mut report = RecordReport {
            path: "run.lcmlog".into(),
            events: 100,
            bytes: 12_000,
            decode_errors: 1,
            gaps: GapTracker::default(),
            ..Default::default()
        };
        for q in [0, 1, 1, 4] {
            report.gaps.observe("LEFT_ARM_STATUS", q);
        }
        report.gaps.observe("EE_STATE", 0);
        let limits: SpeedLimits = [
            ("left_arm".to_string(), vec![1.0, 1.0, 1.0]),
            ("right_arm".to_string(), vec![0.3, 1.0, 1.0]),
        ]
        .into();
        let mut r = record(&bus, StopReason::GoalReached { t: 2.0 });
        r.recorder = Some(&report);
        r.speed_limits = Some(&limits);
        let s = summarize(&r);
        assert_eq!(s.goal_reached_t, Some(2.0));
        assert_eq!(s.min_margin, Some(0.1));
        assert_eq!(s.min_margin_m, Some(0.01));
        assert_eq!(s.min_agent_clearance, Some(0.05));
        assert_eq!(s.min_obstacle_clearance, Some(0.01));
        // right_arm joint 1 at 0.25 of 0.3 is closer to its limit than left_arm's 0.3 of 1.0.
        let j = s.joint_speed.clone().unwrap();
        assert_eq!(
            (j.arm.as_str(), j.joint, j.limit),
            ("right_arm", 1, Some(0.3))
        );
        assert!(!s.speed_over_limit);
        let missing = s.losses.recorder_missing.clone().unwrap();
        assert_eq!(missing["LEFT_ARM_STATUS"], 2, "the repeat is no gap");
        assert_eq!(missing["EE_STATE"], 0);
        assert_eq!(s.losses.retries, 3);
        assert_eq!(s.losses.recorder_decode_errors, Some(1));
        let text = render(&s);
        for want in [
            "== t: success (exit 0): goal reached at t = 2.000 s",
            "reached at t = 2.000 s",
            "smallest 0.1000 (normalised), 1.000e-2 m",
            "agent–agent 0.0500 m, agent–obstacle 0.0100 m",
            "0.2500 rad/s (right_arm joint 1), 83 % of its limit 0.3000 rad/s",
            "2 missing seqs (recorder; channels with seq: 2): LEFT_ARM_STATUS 2",
            "lockstep retries 3",
            "run.lcmlog: 100 events, 12.0 kB",
        ] {
            assert!(text.contains(want), "missing {want:?} in\n{text}");
        }
    }

    #[test]
    fn without_limits_the_fastest_joint_is_reported() {
        let mut bus = BusStats::default();
        bus.arms.insert(
            "A_STATUS".into(),
            ArmStats {
                arm_name: "a".into(),
                messages: 1,
                max_speed: vec![0.1, 2.5],
                retries: 0,
            },
        );
        let s = summarize(&record(&bus, StopReason::AllExited));
        let j = s.joint_speed.clone().unwrap();
        assert_eq!((j.joint, j.speed, j.limit), (2, 2.5, None));
        let text = render(&s);
        assert!(text.contains("limit unknown"), "{text}");
        assert!(
            text.contains("goal             no PLANNER_STATUS seen"),
            "{text}"
        );
    }

    #[test]
    fn a_waiting_planner_is_seen_but_reports_nothing_yet() {
        let mut bus = BusStats::default();
        // A planner waiting for its first state: no agents, no components, no edges.
        let waiting = PlannerStatus::default().encode().unwrap();
        bus.observe("PLANNER_STATUS", &waiting, Instant::now());
        let text = render(&summarize(&record(&bus, StopReason::AllExited)));
        assert!(text.contains("goal             not reached\n"), "{text}");
        assert!(text.contains("bound margin     -\n"), "{text}");
        assert!(text.contains("clearance        -\n"), "{text}");
    }

    #[test]
    fn a_speed_over_its_limit_is_flagged() {
        let mut bus = BusStats::default();
        bus.arms.insert(
            "A_STATUS".into(),
            ArmStats {
                arm_name: "a".into(),
                messages: 1,
                max_speed: vec![0.5],
                retries: 0,
            },
        );
        let limits: SpeedLimits = [("a".to_string(), vec![0.4])].into();
        let mut r = record(&bus, StopReason::AllExited);
        r.speed_limits = Some(&limits);
        let s = summarize(&r);
        assert!(s.speed_over_limit);
        assert!(render(&s).contains("OVER THE LIMIT"));
    }

    #[test]
    fn reasons_describe_themselves() {
        let died = StopReason::ProcessDied {
            name: "planner".into(),
            exit_code: 137,
            error: "boom".into(),
        };
        assert_eq!(
            died.describe(),
            "required process planner died (killed by SIGKILL): boom"
        );
        assert_eq!(describe_exit(3), "exit code 3");
        let op = StopReason::Operator {
            reason: "X".into(),
            sender: "dualarm stop (pid 7)".into(),
        };
        assert_eq!(
            op.describe(),
            "stopped by operator: X (dualarm stop (pid 7))"
        );
    }
}
