//! The supervisor's decisions as a pure state machine: [`Supervisor::step`] takes the time,
//! one [`Event`] (a signal, a STACK_CONTROL, a spawn's outcome, an exit, a tick) and what the
//! launcher heard on the bus ([`BusStats`]), and returns the [`Action`]s to carry out (spawn,
//! signal, kill, abandon, log, finish). It reads no clock, touches no process and no socket:
//! [`super::runner`] does, and its unit tests drive it on a manual clock.
//!
//! The rules (docs/architecture.md#launcher; crates/launcher/README.md, "A run"):
//! - Start: in the launch's start order, a process once everything in its `after` is Running;
//!   one spawn at a time (the shell answers each [`Action::Spawn`] with [`Event::Spawned`] or
//!   [`Event::SpawnFailed`] before anything else happens). A process whose `after` ended
//!   without it is not started.
//! - Ready: a module when a MODULE_STATUS with its name and its pid says Running, received
//!   after its spawn, within `ready_timeout`; a plain program once spawned.
//! - Restart (`OnFailure(max)`): a non-zero exit while the run goes on restarts it after
//!   [`RESTART_DELAY`], at most `max` times; never a `hardware` process.
//! - A required process dying (no restart left) ends the run; an exit 0 is judged
//!   [`CLEAN_EXIT_GRACE`] later, as it may answer a STACK_CONTROL stop not read yet.
//! - `exit_when`: Fault, GoalReached, Duration (wall, from every process Running), SimTime.
//! - Stop, one process at a time in reverse start order: its stop signal, `stop_timeout`,
//!   SIGKILL, [`KILL_WAIT`], then it is abandoned. After STACK_CONTROL stop the modules stop
//!   themselves: each gets `stop_timeout` before its signal. A second SIGINT or SIGTERM
//!   kills every process at once. A targeted STACK_CONTROL stop expects that process's exit
//!   and the run goes on.
//!
//! Each process is one [`Life`]: what it is doing, with the data that state needs (its pid,
//! the deadline it is waiting for, why its exit is expected, how it ended).

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use lcmtypes::dualarm::{LaunchStatus, ProcessStatus, StackControl};

use crate::launch::file::{ExitCondition, Launch, Restart};
use crate::launch::remote::{Finding, RemoteWatch};
use crate::monitor::BusStats;
use crate::summary::{Clock, ProcessOutcome, StopReason, describe_exit, signal_name};

/// Pause before a restart (a crash loop must not spin).
pub const RESTART_DELAY: Duration = Duration::from_millis(200);
/// After SIGKILL, how long to wait for the exit before giving up on a process.
pub const KILL_WAIT: Duration = Duration::from_secs(2);
/// A required process that exited 0 is judged this long later: its exit may answer an
/// operator's STACK_CONTROL stop that the launcher has not read yet (a module at a real-time
/// priority can receive the stop, stop and exit before the launcher's receive thread runs).
pub const CLEAN_EXIT_GRACE: Duration = Duration::from_millis(100);
/// When another host's launcher stops its part of the run, this launcher waits this long for
/// the same reason of its own (the goal, an operator's stop: both hear them) before it stops
/// for that launcher's.
pub const REMOTE_GRACE: Duration = Duration::from_millis(500);

/// What happened, as the shell saw it.
#[derive(Debug, Clone)]
pub enum Event {
    /// Time passed: deadlines and the bus are looked at (every event does that too).
    Tick,
    /// SIGINT, SIGTERM or SIGHUP to the launcher.
    Signal(i32),
    /// A STACK_CONTROL message (only `stop` acts; every command is logged).
    Control(StackControl),
    /// The spawn asked for by [`Action::Spawn`] succeeded.
    Spawned { process: usize, pid: i32 },
    /// The spawn asked for by [`Action::Spawn`] failed (the OS's error).
    SpawnFailed { process: usize, error: String },
    /// The process's instance was reaped: its exit code (128 + n after signal n).
    Exited { process: usize, code: i32 },
    /// The shell's own loop failed (ppoll, reading the bus): stop every process; the shell
    /// goes on reaping without the bus.
    Abort { error: String },
}

/// What the shell must do, in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    /// Start the process (answer with [`Event::Spawned`] or [`Event::SpawnFailed`]).
    Spawn(usize),
    /// Send this signal to the process's group.
    Signal(usize, i32),
    /// SIGKILL to the process's group.
    Kill(usize),
    /// It did not exit after SIGKILL: stop waiting for it.
    Abandon(usize),
    Log(Level, String),
    /// Every process ended: the run is over ([`Supervisor::outcomes`], [`Supervisor::reason`]).
    Finish,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// Why a live process's exit is expected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    /// STACK_CONTROL stop reached it (for it, or for the whole stack): it stops itself.
    Asked,
    /// The launcher sent it this stop signal.
    Signalled(i32),
    /// SIGKILL, after this stop signal (SIGKILL itself when none came first).
    Killed { after: i32 },
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    /// Exit 0, or by the stop signal the launcher sent it.
    Exited,
    /// Failed while the run went on (died, could not start, its `after` ended first): the
    /// run judged it then, its stop was not at fault.
    Failed,
    /// Asked to stop, it exited with an error.
    StopFailed,
    /// SIGKILL ended it.
    Killed,
    /// Still there after SIGKILL and [`KILL_WAIT`]: left behind.
    Abandoned,
}

/// A process's lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Life {
    /// Not started yet (waits for its `after`, or the run ended first).
    Pending,
    /// [`Action::Spawn`] is out; its outcome comes next.
    Spawning,
    /// A module spawned, not yet Running.
    Starting {
        pid: i32,
        spawned: Instant,
        ready_by: Instant,
    },
    Running {
        pid: i32,
    },
    /// Alive, its exit expected; `deadline`: when the stop sequence takes its next step (set
    /// once the sequence reaches it).
    Stopping {
        pid: i32,
        stop: Stop,
        deadline: Option<Instant>,
    },
    /// Died; started again at `at`.
    Restarting {
        at: Instant,
    },
    Ended(End),
    /// Another host's (a launch across hosts): never spawned here, watched on the bus
    /// ([`RemoteWatch`]).
    Remote,
}

impl Life {
    /// The live instance's pid.
    fn pid(self) -> Option<i32> {
        match self {
            Life::Starting { pid, .. } | Life::Running { pid } | Life::Stopping { pid, .. } => {
                Some(pid)
            }
            _ => None,
        }
    }

    fn ended(self) -> bool {
        matches!(self, Life::Ended(_))
    }

    /// The LAUNCH_STATUS state.
    fn status_code(self) -> i8 {
        match self {
            Life::Pending | Life::Remote => ProcessStatus::STATE_PENDING,
            Life::Spawning | Life::Starting { .. } => ProcessStatus::STATE_STARTING,
            Life::Running { .. } => ProcessStatus::STATE_RUNNING,
            Life::Stopping { .. } => ProcessStatus::STATE_STOPPING,
            Life::Restarting { .. } => ProcessStatus::STATE_RESTARTING,
            Life::Ended(End::Exited) => ProcessStatus::STATE_EXITED,
            Life::Ended(_) => ProcessStatus::STATE_FAILED,
        }
    }

    /// The summary's state column.
    fn label(self) -> &'static str {
        match self {
            Life::Pending => "Not started",
            Life::Spawning | Life::Starting { .. } => "Starting",
            Life::Running { .. } => "Running",
            Life::Stopping { .. } => "Stopping",
            Life::Restarting { .. } => "Restarting",
            Life::Ended(End::Exited) => "Exited",
            Life::Ended(End::Failed | End::StopFailed) => "Failed",
            Life::Ended(End::Killed | End::Abandoned) => "Killed",
            Life::Remote => "remote",
        }
    }
}

/// One process over the run (its instances one after the other).
#[derive(Debug, Clone)]
struct Proc {
    life: Life,
    restarts: u32,
    /// The last instance's exit code.
    exit_code: Option<i32>,
    last_error: String,
    /// Every instance's pid: a Faulted MODULE_STATUS of an earlier one still counts.
    pids: Vec<i32>,
}

/// The run as a whole.
#[derive(Debug, Clone)]
enum Phase {
    /// Starting processes, then running.
    Run,
    /// A required process exited 0: its death at `until`, unless a stop comes first.
    Grace {
        until: Instant,
        reason: StopReason,
    },
    Stopping {
        reason: StopReason,
    },
    Finished {
        reason: StopReason,
    },
}

/// A process as LAUNCH_STATUS shows it (a change publishes at once).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessView {
    /// `ProcessStatus::STATE_*`.
    pub state: i8,
    /// 0 when no instance is alive.
    pub pid: i32,
    pub exit_code: Option<i32>,
    pub restarts: u32,
    pub last_error: String,
}

pub struct Supervisor<'a> {
    launch: &'a Launch,
    /// The run's start (the startup log's reference).
    t0: Instant,
    procs: Vec<Proc>,
    /// Processes in the order of their first spawn; the stop sequence goes backwards.
    spawn_order: Vec<usize>,
    /// When every process was Running (or done) for the first time: `Duration` counts from it.
    all_running_at: Option<Instant>,
    phase: Phase,
    /// (name, pid) of MODULE_STATUS publishers this launcher did not start, warned once.
    foreign: BTreeSet<(String, i32)>,
    /// The other hosts' processes (a launch across hosts; empty otherwise).
    remote: RemoteWatch,
    /// Another host's launcher stopped: this run stops too at this time, unless it has a
    /// reason of its own by then.
    remote_stop: Option<(Instant, StopReason)>,
    /// The time of the last step (for the summary's view of the remote processes).
    last_now: Instant,
    /// The current step's output.
    actions: Vec<Action>,
}

impl<'a> Supervisor<'a> {
    pub fn new(launch: &'a Launch, t0: Instant) -> Self {
        let procs = launch
            .processes
            .iter()
            .enumerate()
            .map(|(i, _)| Proc {
                life: if launch.is_local(i) {
                    Life::Pending
                } else {
                    Life::Remote
                },
                restarts: 0,
                exit_code: None,
                last_error: String::new(),
                pids: Vec::new(),
            })
            .collect();
        Supervisor {
            launch,
            t0,
            procs,
            spawn_order: Vec::new(),
            all_running_at: None,
            phase: Phase::Run,
            foreign: BTreeSet::new(),
            remote: RemoteWatch::new(launch),
            remote_stop: None,
            last_now: t0,
            actions: Vec::new(),
        }
    }

    /// Applies `event` at `now`, then every decision that is due: readiness, the clean-exit
    /// grace, ready timeouts, starts and restarts, `exit_when`, the stop sequence.
    pub fn step(&mut self, now: Instant, event: Event, bus: &BusStats) -> Vec<Action> {
        self.last_now = now;
        match event {
            Event::Tick => {}
            Event::Signal(sig) => self.on_signal(sig),
            Event::Control(c) => self.on_control(&c),
            Event::Spawned { process, pid } => self.on_spawned(process, pid, now),
            Event::SpawnFailed { process, error } => self.on_spawn_failed(process, &error),
            Event::Exited { process, code } => self.on_exit(process, code, now, bus),
            Event::Abort { error } => self.begin_stop(StopReason::LauncherFailed { error }),
        }
        self.decide(now, bus);
        std::mem::take(&mut self.actions)
    }

    /// The earliest time a decision falls due without any event (ready timeouts, restarts,
    /// the grace, a `Duration`, the stop sequence's next step).
    pub fn next_deadline(&self) -> Option<Instant> {
        let mut due: Option<Instant> = None;
        let mut at = |t: Instant| due = Some(due.map_or(t, |d| d.min(t)));
        for p in &self.procs {
            match p.life {
                Life::Starting { ready_by, .. } => at(ready_by),
                Life::Restarting { at: t } => at(t),
                Life::Stopping {
                    deadline: Some(d), ..
                } => at(d),
                _ => {}
            }
        }
        if let Some((t, _)) = &self.remote_stop {
            at(*t);
        }
        match &self.phase {
            Phase::Grace { until, .. } => at(*until),
            Phase::Run => {
                if let Some(since) = self.all_running_at {
                    for c in &self.launch.exit_when {
                        if let ExitCondition::Duration(s) = c {
                            at(since + Duration::from_secs_f64(*s));
                        }
                    }
                }
            }
            Phase::Stopping { .. } | Phase::Finished { .. } => {}
        }
        due
    }

    /// Every process as LAUNCH_STATUS shows it, in launch order.
    pub fn processes(&self) -> Vec<ProcessView> {
        self.procs
            .iter()
            .map(|p| ProcessView {
                state: p.life.status_code(),
                pid: p.life.pid().unwrap_or(0),
                exit_code: p.exit_code,
                restarts: p.restarts,
                last_error: p.last_error.clone(),
            })
            .collect()
    }

    /// The launcher's LAUNCH_STATUS state.
    pub fn status_state(&self) -> i8 {
        match self.phase {
            Phase::Stopping { .. } => LaunchStatus::STATE_STOPPING,
            Phase::Finished { .. } => LaunchStatus::STATE_FINISHED,
            Phase::Run | Phase::Grace { .. } if self.all_running_at.is_some() => {
                LaunchStatus::STATE_RUNNING
            }
            Phase::Run | Phase::Grace { .. } => LaunchStatus::STATE_STARTING,
        }
    }

    /// Why the run is stopping or stopped; `None` while it goes on.
    pub fn stop_reason(&self) -> Option<&StopReason> {
        match &self.phase {
            Phase::Stopping { reason } | Phase::Finished { reason } => Some(reason),
            Phase::Run | Phase::Grace { .. } => None,
        }
    }

    /// The stop sequence began (or ended).
    pub fn is_stopping(&self) -> bool {
        matches!(self.phase, Phase::Stopping { .. } | Phase::Finished { .. })
    }

    /// Restarts of process `i` so far (its next spawn is attempt `restarts + 1`).
    pub fn restarts(&self, i: usize) -> u32 {
        self.procs[i].restarts
    }

    /// Processes Running now (the progress line): this host's, and the other hosts' heard
    /// Running and not silent.
    pub fn running(&self) -> usize {
        let remote = self
            .launch
            .remote_processes()
            .filter(|&i| {
                self.remote.running(i)
                    && !self.remote.ended(i)
                    && self
                        .remote
                        .silent(i, self.last_now)
                        .is_some_and(|s| s <= crate::launch::file::MISSING_AFTER)
            })
            .count();
        self.procs
            .iter()
            .filter(|p| matches!(p.life, Life::Running { .. }))
            .count()
            + remote
    }

    /// The other hosts as the progress line shows them ("" for a launch on one host).
    pub fn remote_progress(&self) -> String {
        self.remote.progress(self.launch, self.last_now)
    }

    /// The stop reason for the summary (every process exited on its own when none was given).
    pub fn reason(&self) -> StopReason {
        self.stop_reason().cloned().unwrap_or(StopReason::AllExited)
    }

    /// How each process ended, for [`crate::summary::summarize`].
    pub fn outcomes(&self) -> Vec<ProcessOutcome> {
        self.launch
            .processes
            .iter()
            .zip(&self.procs)
            .enumerate()
            .map(|(i, (spec, p))| ProcessOutcome {
                name: spec.name.clone(),
                state: if p.life == Life::Remote {
                    self.remote.label(self.launch, i, self.last_now)
                } else {
                    p.life.label().to_string()
                },
                exit_code: p.exit_code,
                restarts: p.restarts,
                required: spec.required,
                last_error: p.last_error.clone(),
                clean: !matches!(
                    p.life,
                    Life::Ended(End::StopFailed | End::Killed | End::Abandoned)
                ),
            })
            .collect()
    }

    // --- events ---

    fn log(&mut self, level: Level, text: String) {
        self.actions.push(Action::Log(level, text));
    }

    fn name(&self, i: usize) -> &'a str {
        &self.launch.processes[i].name
    }

    fn on_signal(&mut self, sig: i32) {
        if !self.is_stopping() {
            self.begin_stop(StopReason::Signal { signal: sig });
            return;
        }
        if sig != libc::SIGINT && sig != libc::SIGTERM {
            return;
        }
        self.log(
            Level::Warn,
            format!(
                "{} while stopping: killing every process now",
                signal_name(sig)
            ),
        );
        for i in 0..self.procs.len() {
            let Some(pid) = self.procs[i].life.pid() else {
                continue;
            };
            let (after, deadline) = match self.procs[i].life {
                Life::Stopping {
                    stop: Stop::Killed { after },
                    deadline,
                    ..
                } => (after, deadline),
                Life::Stopping {
                    stop: Stop::Signalled(s),
                    ..
                } => (s, None),
                _ => (libc::SIGKILL, None),
            };
            self.actions.push(Action::Kill(i));
            self.procs[i].life = Life::Stopping {
                pid,
                stop: Stop::Killed { after },
                deadline,
            };
        }
    }

    fn on_control(&mut self, c: &StackControl) {
        let what = match c.command {
            StackControl::COMMAND_STOP => "stop",
            StackControl::COMMAND_HOLD => "hold",
            StackControl::COMMAND_RESUME => "resume",
            StackControl::COMMAND_RESET => "reset",
            _ => "unknown command",
        };
        let target = if c.target.is_empty() {
            "every module"
        } else {
            &c.target
        };
        let sender = if c.sender.is_empty() { "?" } else { &c.sender };
        self.log(
            Level::Info,
            format!(
                "STACK_CONTROL {what} for {target} from {sender}: {}",
                c.reason
            ),
        );
        if c.command != StackControl::COMMAND_STOP {
            return;
        }
        if c.target.is_empty() {
            self.begin_stop(StopReason::Operator {
                reason: c.reason.clone(),
                sender: c.sender.clone(),
            });
            return;
        }
        // Only that module: it stops itself, its exit is expected, the run goes on.
        let Some(i) = self.launch.index_of(&c.target) else {
            return;
        };
        let p = &mut self.procs[i];
        match p.life {
            Life::Starting { pid, .. } | Life::Running { pid } => {
                p.life = Life::Stopping {
                    pid,
                    stop: Stop::Asked,
                    deadline: None,
                };
            }
            // Dead already: it stays so.
            Life::Restarting { .. } => p.life = Life::Ended(End::Failed),
            _ => {}
        }
    }

    fn on_spawned(&mut self, i: usize, pid: i32, now: Instant) {
        if self.procs[i].life != Life::Spawning {
            return;
        }
        let spec = &self.launch.processes[i];
        let p = &mut self.procs[i];
        p.pids.push(pid);
        p.life = if spec.module {
            Life::Starting {
                pid,
                spawned: now,
                ready_by: now + spec.ready_timeout,
            }
        } else {
            Life::Running { pid }
        };
        if !self.spawn_order.contains(&i) {
            self.spawn_order.push(i);
        }
        self.log(
            Level::Info,
            format!(
                "started {} (pid {pid}): {}",
                spec.name,
                spec.binary.display()
            ),
        );
    }

    fn on_spawn_failed(&mut self, i: usize, error: &str) {
        if self.procs[i].life != Life::Spawning {
            return;
        }
        let spec = &self.launch.processes[i];
        let why = format!("cannot start {}: {error}", spec.binary.display());
        let p = &mut self.procs[i];
        p.life = Life::Ended(End::Failed);
        p.last_error = why.clone();
        if spec.required {
            self.log(Level::Error, format!("{}: {why}", spec.name));
            self.begin_stop(StopReason::NotStarted {
                name: spec.name.clone(),
                why,
            });
        } else {
            self.log(Level::Warn, format!("{}: {why}", spec.name));
        }
    }

    fn on_exit(&mut self, i: usize, code: i32, now: Instant, bus: &BusStats) {
        let life = self.procs[i].life;
        if life.pid().is_none() {
            return;
        }
        let spec = &self.launch.processes[i];
        let module_error = bus
            .modules
            .get(&spec.name)
            .map(|m| m.status.last_error.clone())
            .unwrap_or_default();
        let how = describe_exit(code);
        let with_error = if module_error.is_empty() {
            how.clone()
        } else {
            format!("{how}: {module_error}")
        };
        self.procs[i].exit_code = Some(code);
        let expected = match life {
            Life::Stopping { stop, .. } => Some(stop),
            _ => None,
        };
        if expected.is_some() || self.is_stopping() {
            let p = &mut self.procs[i];
            let end = match expected {
                _ if code == 0 => End::Exited,
                Some(Stop::Signalled(sig)) if code == 128 + sig => End::Exited,
                Some(Stop::Killed { after }) => {
                    p.last_error = format!(
                        "killed by SIGKILL: still running {} s after {}",
                        spec.stop_timeout.as_secs_f64(),
                        signal_name(after)
                    );
                    End::Killed
                }
                _ => {
                    p.last_error = with_error;
                    End::StopFailed
                }
            };
            p.life = Life::Ended(end);
            self.log(Level::Info, format!("{} exited ({how})", spec.name));
            return;
        }
        let p = &mut self.procs[i];
        p.last_error = if code == 0 {
            String::new()
        } else {
            with_error.clone()
        };
        // Never a hardware driver: it must not be restarted into motion without an operator
        // (the launch file's validation refuses the combination too).
        if code != 0
            && !spec.hardware
            && let Restart::OnFailure { max } = spec.restart
            && p.restarts < max
        {
            p.life = Life::Restarting {
                at: now + RESTART_DELAY,
            };
            let attempt = p.restarts + 1;
            self.log(
                Level::Warn,
                format!(
                    "{} died ({with_error}); restart {attempt} of {max}",
                    spec.name
                ),
            );
            return;
        }
        p.life = Life::Ended(if code == 0 { End::Exited } else { End::Failed });
        if !spec.required {
            self.log(
                Level::Warn,
                format!("{} (not required) exited ({with_error})", spec.name),
            );
            return;
        }
        let reason = StopReason::ProcessDied {
            name: spec.name.clone(),
            exit_code: code,
            error: module_error,
        };
        if code != 0 {
            self.log(
                Level::Error,
                format!("required process {} died ({with_error})", spec.name),
            );
            self.begin_stop(reason);
        } else if matches!(self.phase, Phase::Run) {
            self.phase = Phase::Grace {
                until: now + CLEAN_EXIT_GRACE,
                reason,
            };
        }
    }

    // --- decisions ---

    fn decide(&mut self, now: Instant, bus: &BusStats) {
        if matches!(self.phase, Phase::Finished { .. }) {
            return;
        }
        self.warn_foreign(bus);
        self.watch_remote(now, bus);
        self.update_readiness(now, bus);
        self.judge_grace(now);
        self.check_ready_timeouts(now);
        self.start_due(now);
        // A spawn's outcome first: until then the run's state is not known.
        if !self.spawning() {
            self.check_startup_done(now);
            self.check_exit_conditions(now, bus);
            self.check_nothing_left();
        }
        self.advance_stop(now);
    }

    fn running_phase(&self) -> bool {
        matches!(self.phase, Phase::Run)
    }

    fn spawning(&self) -> bool {
        self.procs.iter().any(|p| p.life == Life::Spawning)
    }

    /// Another process of a launched name on the bus (a second stack on this URL?).
    fn warn_foreign(&mut self, bus: &BusStats) {
        for i in 0..self.procs.len() {
            let name = self.name(i);
            let host = self.launch.processes[i].host.as_deref();
            if let Some(seen) = bus.modules.get(name)
                && self.launch.is_local(i)
                && host.is_none_or(|h| h == seen.status.host)
                && seen.status.pid != 0
                && !self.procs[i].pids.contains(&seen.status.pid)
                && self.foreign.insert((name.to_string(), seen.status.pid))
            {
                self.log(
                    Level::Warn,
                    format!(
                        "MODULE_STATUS for {name} from pid {}, which this launcher did not start",
                        seen.status.pid
                    ),
                );
            }
        }
    }

    /// By pid: a module must be the spawned process itself (wrappers `exec` it), and the
    /// Running status must be newer than the spawn.
    fn update_readiness(&mut self, now: Instant, bus: &BusStats) {
        for i in 0..self.procs.len() {
            let Life::Starting { pid, spawned, .. } = self.procs[i].life else {
                continue;
            };
            let name = self.name(i);
            if bus
                .running_since
                .get(&(name.to_string(), pid))
                .is_some_and(|t| *t >= spawned)
            {
                self.procs[i].life = Life::Running { pid };
                self.log(
                    Level::Info,
                    format!(
                        "{name} Running after {:.3} s (pid {pid})",
                        now.duration_since(spawned).as_secs_f64()
                    ),
                );
            }
        }
    }

    /// The other hosts' processes: heard Running, silent (a partition, a host down), back,
    /// ended; their launchers stopping. A required one that failed ends the run at once, one
    /// silent for longer than `remote_timeout` ends it, and so does another launcher's stop
    /// ([`REMOTE_GRACE`] later, unless this launcher has its own reason by then).
    fn watch_remote(&mut self, now: Instant, bus: &BusStats) {
        let launch = self.launch;
        if launch.here.is_none() {
            return;
        }
        let host = |i: usize| launch.processes[i].host.clone().unwrap_or_default();
        for finding in self.remote.observe(launch, now, bus) {
            match finding {
                Finding::Running(i) => self.log(
                    Level::Info,
                    format!("{} on host {} Running", self.name(i), host(i)),
                ),
                Finding::Missing {
                    host,
                    names,
                    launcher,
                    silent,
                } => {
                    let mut what = names.join(", ");
                    if launcher {
                        if !what.is_empty() {
                            what.push_str(" and ");
                        }
                        what.push_str("its launcher");
                    }
                    self.log(
                        Level::Warn,
                        format!(
                            "host {host}: {what} not heard for {silent:.1} s (network partition \
                             or host down?); lost after remote_timeout {} s",
                            launch.remote_timeout.as_secs_f64()
                        ),
                    );
                }
                Finding::Back {
                    host,
                    names,
                    silent,
                } => self.log(
                    Level::Info,
                    format!(
                        "host {host}: {} heard again after {silent:.1} s",
                        names.join(", ")
                    ),
                ),
                Finding::Ended(i, end) => {
                    let spec = &launch.processes[i];
                    let how = describe_exit(end.exit_code);
                    if end.failed && spec.required {
                        self.log(
                            Level::Error,
                            format!(
                                "required process {} on host {} died ({how})",
                                spec.name,
                                host(i)
                            ),
                        );
                        self.begin_stop(StopReason::RemoteDied {
                            name: spec.name.clone(),
                            host: host(i),
                            exit_code: end.exit_code,
                            error: end.error,
                        });
                    } else {
                        self.log(
                            Level::Info,
                            format!("{} on host {} exited ({how})", spec.name, host(i)),
                        );
                    }
                }
                Finding::Stopping { host, reason } => {
                    self.log(
                        Level::Info,
                        format!("the launcher of host {host} is stopping: {reason}"),
                    );
                    if self.remote_stop.is_none() {
                        self.remote_stop = Some((
                            now + REMOTE_GRACE,
                            StopReason::RemoteStopped { host, reason },
                        ));
                    }
                }
            }
        }
        if !self.running_phase() {
            return;
        }
        if let Some((at, reason)) = &self.remote_stop
            && now >= *at
        {
            let reason = reason.clone();
            self.log(Level::Error, reason.describe());
            self.begin_stop(reason);
            return;
        }
        if let Some((host, names, seconds)) = self.remote.lost(launch, now) {
            let reason = StopReason::RemoteLost {
                host,
                names,
                seconds,
            };
            self.log(Level::Error, reason.describe());
            self.begin_stop(reason);
            return;
        }
        if now.saturating_duration_since(self.t0) > launch.remote_start_timeout
            && let Some((host, names)) = self.remote.not_heard(launch).into_iter().next()
        {
            let reason = StopReason::RemoteNotHeard {
                host,
                names,
                timeout: launch.remote_start_timeout.as_secs_f64(),
            };
            self.log(Level::Error, reason.describe());
            self.begin_stop(reason);
        }
    }

    fn judge_grace(&mut self, now: Instant) {
        if let Phase::Grace { until, reason } = &self.phase
            && now >= *until
        {
            let reason = reason.clone();
            self.log(Level::Error, reason.describe());
            self.begin_stop(reason);
        }
    }

    fn check_ready_timeouts(&mut self, now: Instant) {
        if !self.running_phase() {
            return;
        }
        let late = self
            .procs
            .iter()
            .position(|p| matches!(p.life, Life::Starting { ready_by, .. } if now >= ready_by));
        if let Some(i) = late {
            let name = self.name(i).to_string();
            let timeout = self.launch.processes[i].ready_timeout.as_secs_f64();
            self.procs[i].last_error = format!("not Running within {timeout} s");
            self.log(
                Level::Error,
                format!("{name} was not Running within {timeout} s"),
            );
            self.begin_stop(StopReason::NotReady { name, timeout });
        }
    }

    /// The first process of the start order that is due, one at a time.
    fn start_due(&mut self, now: Instant) {
        if self.spawning() {
            return;
        }
        let launch = self.launch;
        for &i in &launch.start_order {
            if !self.running_phase() {
                return;
            }
            let spec = &launch.processes[i];
            match self.procs[i].life {
                Life::Pending => {
                    if let Some(&d) = spec.after.iter().find(|&&d| self.dep_ended(d)) {
                        let why = format!("{} it waits for exited", launch.processes[d].name);
                        let p = &mut self.procs[i];
                        p.life = Life::Ended(End::Failed);
                        p.last_error = format!("not started: {why}");
                        if spec.required {
                            self.begin_stop(StopReason::NotStarted {
                                name: spec.name.clone(),
                                why,
                            });
                        } else {
                            self.log(Level::Warn, format!("{} not started: {why}", spec.name));
                        }
                        continue;
                    }
                    if spec.after.iter().all(|&d| self.dep_running(d)) {
                        self.spawn(i);
                        return;
                    }
                }
                Life::Restarting { at } if now >= at => {
                    self.procs[i].restarts += 1;
                    self.spawn(i);
                    return;
                }
                _ => {}
            }
        }
    }

    /// Process `d` (of this host or another) is Running, for those that start after it.
    fn dep_running(&self, d: usize) -> bool {
        match self.procs[d].life {
            Life::Running { .. } => true,
            Life::Remote => self.remote.running(d) && !self.remote.ended(d),
            _ => false,
        }
    }

    fn dep_ended(&self, d: usize) -> bool {
        match self.procs[d].life {
            Life::Remote => self.remote.ended(d),
            life => life.ended(),
        }
    }

    fn spawn(&mut self, i: usize) {
        self.procs[i].life = Life::Spawning;
        self.actions.push(Action::Spawn(i));
    }

    fn check_startup_done(&mut self, now: Instant) {
        if !self.running_phase() || self.all_running_at.is_some() {
            return;
        }
        let busy = !self.remote.all_heard()
            || self.procs.iter().any(|p| {
                matches!(
                    p.life,
                    Life::Pending
                        | Life::Spawning
                        | Life::Starting { .. }
                        | Life::Restarting { .. }
                )
            });
        if !busy {
            self.all_running_at = Some(now);
            let running = self.running();
            self.log(
                Level::Info,
                format!(
                    "{running} of {} processes Running, {:.3} s after launch",
                    self.procs.len(),
                    now.duration_since(self.t0).as_secs_f64()
                ),
            );
        }
    }

    /// Fault first (the earliest Faulted status of any instance of a launched module: the
    /// first cause, not a later consequence; then the planner's own state), then the goal,
    /// then the time limits in their listed order.
    fn check_exit_conditions(&mut self, now: Instant, bus: &BusStats) {
        if !self.running_phase() {
            return;
        }
        let launch = self.launch;
        let goal_listed = launch.has_condition(|c| *c == ExitCondition::GoalReached);
        let mut reason = None;
        if launch.has_condition(|c| *c == ExitCondition::Fault) {
            reason = launch
                .processes
                .iter()
                .zip(&self.procs)
                .enumerate()
                .flat_map(|(i, (spec, p))| {
                    let (pids, who) = if p.life == Life::Remote {
                        (
                            self.remote.pids(i),
                            format!(
                                "{} on host {}",
                                spec.name,
                                spec.host.as_deref().unwrap_or("")
                            ),
                        )
                    } else {
                        (p.pids.as_slice(), spec.name.clone())
                    };
                    pids.iter().filter_map(move |&pid| {
                        bus.faulted
                            .get(&(spec.name.clone(), pid))
                            .map(|(at, error)| (*at, who.clone(), error.clone()))
                    })
                })
                .min_by_key(|(at, _, _)| *at)
                .map(|(_, module, error)| StopReason::Fault { module, error })
                .or_else(|| {
                    bus.planner.fault.as_ref().map(|error| StopReason::Fault {
                        module: "planner (PLANNER_STATUS)".into(),
                        error: error.clone(),
                    })
                });
        }
        if reason.is_none()
            && goal_listed
            && let Some(t) = bus.planner.goal_reached_t
        {
            reason = Some(StopReason::GoalReached { t });
        }
        if reason.is_none() {
            reason = launch.exit_when.iter().find_map(|c| {
                let (clock, seconds) = match *c {
                    ExitCondition::Duration(s) => self
                        .all_running_at
                        .is_some_and(|at| now >= at + Duration::from_secs_f64(s))
                        .then_some((Clock::Wall, s))?,
                    ExitCondition::SimTime(s) => bus
                        .planner
                        .latest
                        .as_ref()
                        .is_some_and(|p| p.t >= s)
                        .then_some((Clock::Sim, s))?,
                    ExitCondition::GoalReached | ExitCondition::Fault => return None,
                };
                Some(StopReason::TimeLimit {
                    clock,
                    seconds,
                    goal_listed,
                })
            });
        }
        if let Some(r) = reason {
            self.begin_stop(r);
        }
    }

    fn check_nothing_left(&mut self) {
        if self.running_phase()
            && self
                .procs
                .iter()
                .all(|p| p.life.ended() || p.life == Life::Remote)
        {
            self.begin_stop(StopReason::AllExited);
        }
    }

    /// The one way a run ends: the first reason wins.
    fn begin_stop(&mut self, reason: StopReason) {
        if self.is_stopping() {
            return;
        }
        self.log(Level::Info, format!("stopping: {}", reason.describe()));
        let asked = matches!(reason, StopReason::Operator { .. });
        for (spec, p) in self.launch.processes.iter().zip(&mut self.procs) {
            match p.life {
                Life::Restarting { .. } => p.life = Life::Ended(End::Failed),
                // Every module got the STACK_CONTROL stop too.
                Life::Starting { pid, .. } | Life::Running { pid } if asked && spec.module => {
                    p.life = Life::Stopping {
                        pid,
                        stop: Stop::Asked,
                        deadline: None,
                    };
                }
                _ => {}
            }
        }
        self.phase = Phase::Stopping { reason };
    }

    /// The stop sequence: the live process started last, one step at a time.
    fn advance_stop(&mut self, now: Instant) {
        let Phase::Stopping { reason } = &self.phase else {
            return;
        };
        // After STACK_CONTROL stop the modules stop themselves: wait before signalling.
        let themselves = matches!(reason, StopReason::Operator { .. });
        loop {
            let current = self
                .spawn_order
                .iter()
                .rev()
                .copied()
                .find(|&i| self.procs[i].life.pid().is_some());
            let Some(i) = current else {
                if !self.spawning() {
                    self.phase = Phase::Finished {
                        reason: self.reason(),
                    };
                    self.actions.push(Action::Finish);
                }
                return;
            };
            let spec = &self.launch.processes[i];
            let stop_timeout = spec.stop_timeout;
            match self.procs[i].life {
                Life::Starting { pid, .. } | Life::Running { pid } => {
                    if themselves && spec.module {
                        self.procs[i].life = Life::Stopping {
                            pid,
                            stop: Stop::Asked,
                            deadline: Some(now + stop_timeout),
                        };
                    } else {
                        self.send_stop_signal(i, pid, now);
                    }
                    return;
                }
                Life::Stopping {
                    pid,
                    stop,
                    deadline: None,
                } => {
                    let deadline = match stop {
                        Stop::Asked if !themselves => {
                            self.send_stop_signal(i, pid, now);
                            return;
                        }
                        Stop::Asked | Stop::Signalled(_) => now + stop_timeout,
                        Stop::Killed { .. } => now + KILL_WAIT,
                    };
                    self.procs[i].life = Life::Stopping {
                        pid,
                        stop,
                        deadline: Some(deadline),
                    };
                    return;
                }
                Life::Stopping {
                    pid,
                    stop,
                    deadline: Some(d),
                } if now >= d => match stop {
                    Stop::Asked => {
                        self.log(
                            Level::Warn,
                            format!(
                                "{} still running {} s after STACK_CONTROL stop",
                                spec.name,
                                stop_timeout.as_secs_f64()
                            ),
                        );
                        self.send_stop_signal(i, pid, now);
                        return;
                    }
                    Stop::Signalled(sig) => {
                        self.log(
                            Level::Warn,
                            format!(
                                "{} still running {} s after the stop signal: SIGKILL",
                                spec.name,
                                stop_timeout.as_secs_f64()
                            ),
                        );
                        self.actions.push(Action::Kill(i));
                        self.procs[i].life = Life::Stopping {
                            pid,
                            stop: Stop::Killed { after: sig },
                            deadline: Some(now + KILL_WAIT),
                        };
                        return;
                    }
                    Stop::Killed { .. } => {
                        self.log(
                            Level::Error,
                            format!("{} did not exit after SIGKILL; leaving it", spec.name),
                        );
                        let p = &mut self.procs[i];
                        p.last_error = "did not exit after SIGKILL".into();
                        p.life = Life::Ended(End::Abandoned);
                        self.actions.push(Action::Abandon(i));
                    }
                },
                _ => return,
            }
        }
    }

    fn send_stop_signal(&mut self, i: usize, pid: i32, now: Instant) {
        let spec = &self.launch.processes[i];
        let sig = spec.stop_signal.number();
        self.log(
            Level::Info,
            format!(
                "stopping {} (pid {pid}) with {}",
                spec.name,
                signal_name(sig)
            ),
        );
        self.actions.push(Action::Signal(i, sig));
        self.procs[i].life = Life::Stopping {
            pid,
            stop: Stop::Signalled(sig),
            deadline: Some(now + spec.stop_timeout),
        };
    }
}

#[cfg(test)]
mod tests;
