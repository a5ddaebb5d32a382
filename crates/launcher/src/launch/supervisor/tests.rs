//! The supervisor on a manual clock: no process is spawned, the "shell" is [`Rig`], which
//! answers every spawn at once with a made-up pid and feeds MODULE_STATUS and PLANNER_STATUS
//! through [`BusStats::observe`] as encoded messages.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;

use lcm::Message;
use lcmtypes::dualarm::{ModuleStatus, PlannerStatus};

use super::*;
use crate::launch::file::{Process, StopSignal, topological_order};

const MS: Duration = Duration::from_millis(1);
const RUNNING: i8 = ModuleStatus::STATE_RUNNING;
const FAULTED: i8 = ModuleStatus::STATE_FAULTED;

/// A module with 1 s to get Running, SIGTERM and 0.5 s to stop, no restart, required.
fn module(name: &str) -> Process {
    Process {
        name: name.into(),
        binary_name: name.into(),
        binary: PathBuf::from(format!("/opt/{name}")),
        config: None,
        args: Vec::new(),
        env: BTreeMap::new(),
        after: Vec::new(),
        hardware: false,
        module: true,
        ready_timeout: Duration::from_secs(1),
        stop_signal: StopSignal::Term,
        stop_timeout: Duration::from_millis(500),
        restart: Restart::Never,
        required: true,
        rt_priority: None,
        host: None,
    }
}

fn plain(name: &str) -> Process {
    Process {
        module: false,
        ..module(name)
    }
}

fn after(p: Process, deps: &[usize]) -> Process {
    Process {
        after: deps.to_vec(),
        ..p
    }
}

/// Module `a`, then `b` (process 1).
fn a_and(b: Process) -> Rig {
    Rig::new(vec![module("a"), b], vec![])
}

/// The shell, reduced to bookkeeping.
struct Rig {
    sup: Supervisor<'static>,
    bus: BusStats,
    t0: Instant,
    now: Instant,
    next_pid: i32,
    /// Spawns that fail (answered with this error).
    refuse: BTreeMap<usize, String>,
}

impl Rig {
    fn new(processes: Vec<Process>, exit_when: Vec<ExitCondition>) -> Rig {
        let start_order = topological_order(&processes).expect("no cycle");
        let launch: &'static Launch = Box::leak(Box::new(Launch {
            path: "t.ron".into(),
            dir: "/".into(),
            text: String::new(),
            name: "t".into(),
            lcm_url: None,
            lcm_routes: None,
            mode: None,
            processes,
            start_order,
            exit_when,
            hosts: Vec::new(),
            remote_timeout: crate::launch::file::DEFAULT_REMOTE_TIMEOUT,
            remote_start_timeout: crate::launch::file::DEFAULT_REMOTE_START_TIMEOUT,
            here: None,
        }));
        let t0 = Instant::now();
        Rig {
            sup: Supervisor::new(launch, t0),
            bus: BusStats::default(),
            t0,
            now: t0,
            next_pid: 1000,
            refuse: BTreeMap::new(),
        }
    }

    /// Milliseconds since the rig's start.
    fn at(&mut self, ms: u64) -> &mut Rig {
        self.now = self.t0 + Duration::from_millis(ms);
        self
    }

    fn later(&mut self, d: Duration) -> &mut Rig {
        self.now += d;
        self
    }

    /// One event and the spawn answers it leads to; every action, in order.
    fn step(&mut self, event: Event) -> Vec<Action> {
        let mut out = Vec::new();
        let mut queue = VecDeque::from([event]);
        while let Some(e) = queue.pop_front() {
            for a in self.sup.step(self.now, e, &self.bus) {
                if let Action::Spawn(process) = a {
                    queue.push_back(match self.refuse.get(&process) {
                        Some(error) => Event::SpawnFailed {
                            process,
                            error: error.clone(),
                        },
                        None => {
                            self.next_pid += 1;
                            Event::Spawned {
                                process,
                                pid: self.next_pid,
                            }
                        }
                    });
                }
                out.push(a);
            }
        }
        out
    }

    fn tick(&mut self) -> Vec<Action> {
        self.step(Event::Tick)
    }

    fn exit(&mut self, i: usize, code: i32) -> Vec<Action> {
        self.step(Event::Exited { process: i, code })
    }

    fn signal(&mut self, sig: i32) -> Vec<Action> {
        self.step(Event::Signal(sig))
    }

    fn stop_control(&mut self, target: &str) -> Vec<Action> {
        self.step(Event::Control(StackControl {
            command: StackControl::COMMAND_STOP,
            target: target.into(),
            reason: "test".into(),
            sender: "rig".into(),
            ..Default::default()
        }))
    }

    fn view(&self, i: usize) -> ProcessView {
        self.sup.processes()[i].clone()
    }

    fn state(&self, i: usize) -> i8 {
        self.view(i).state
    }

    fn pid(&self, i: usize) -> i32 {
        self.view(i).pid
    }

    fn name(&self, i: usize) -> String {
        self.sup.launch.processes[i].name.clone()
    }

    /// A MODULE_STATUS received now.
    fn module_status(&mut self, name: &str, pid: i32, state: i8, error: &str) {
        let s = ModuleStatus {
            name: name.into(),
            pid,
            state,
            last_error: error.into(),
            ..Default::default()
        };
        self.bus
            .observe("MODULE_STATUS", &s.encode().unwrap(), self.now);
    }

    /// Process `i` says Running (from its own pid), then a tick.
    fn ready(&mut self, i: usize) -> Vec<Action> {
        let (name, pid) = (self.name(i), self.pid(i));
        self.module_status(&name, pid, RUNNING, "");
        self.tick()
    }

    fn planner(&mut self, t: f64, goal_reached: bool, fault: Option<&str>) {
        let s = PlannerStatus {
            t,
            goal_reached,
            state: if fault.is_some() {
                PlannerStatus::STATE_FAULTED
            } else {
                PlannerStatus::default().state
            },
            fault: fault.unwrap_or_default().into(),
            ..Default::default()
        };
        self.bus
            .observe("PLANNER_STATUS", &s.encode().unwrap(), self.now);
    }

    /// Ticks and readies modules until every process is Running.
    fn start_all(&mut self) {
        self.tick();
        for _ in 0..self.sup.procs.len() {
            for i in 0..self.sup.procs.len() {
                if self.state(i) == ProcessStatus::STATE_STARTING {
                    self.ready(i);
                }
            }
        }
        assert!(
            (0..self.sup.procs.len()).all(|i| self.state(i) == ProcessStatus::STATE_RUNNING),
            "{:?}",
            self.sup.processes()
        );
        assert_eq!(self.sup.status_state(), LaunchStatus::STATE_RUNNING);
    }

    fn reason(&self) -> Option<StopReason> {
        self.sup.stop_reason().cloned()
    }

    fn outcome(&self, i: usize) -> ProcessOutcome {
        self.sup.outcomes()[i].clone()
    }
}

fn spawns(actions: &[Action]) -> Vec<usize> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Spawn(i) => Some(*i),
            _ => None,
        })
        .collect()
}

/// Stop signals and kills, in order: `(process, signal)`.
fn signals(actions: &[Action]) -> Vec<(usize, i32)> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Signal(i, s) => Some((*i, *s)),
            Action::Kill(i) => Some((*i, libc::SIGKILL)),
            _ => None,
        })
        .collect()
}

fn finished(actions: &[Action]) -> bool {
    actions.contains(&Action::Finish)
}

fn logged(actions: &[Action], level: Level, text: &str) -> bool {
    actions
        .iter()
        .any(|a| matches!(a, Action::Log(l, t) if *l == level && t.contains(text)))
}

// --- start order and readiness ---

#[test]
fn processes_start_in_order_once_everything_in_their_after_is_running() {
    // b after a, c after b; d waits for nothing.
    let mut r = Rig::new(
        vec![
            module("a"),
            after(module("b"), &[0]),
            after(module("c"), &[1]),
            module("d"),
        ],
        vec![],
    );
    assert_eq!(
        spawns(&r.tick()),
        [0, 3],
        "a and d, not b before a is Running"
    );
    assert_eq!(r.state(1), ProcessStatus::STATE_PENDING);
    assert!(spawns(&r.ready(3)).is_empty(), "d Running does not start b");
    assert_eq!(spawns(&r.ready(0)), [1]);
    assert_eq!(spawns(&r.ready(1)), [2]);
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_STARTING);
    let last = r.ready(2);
    assert!(logged(&last, Level::Info, "4 of 4 processes Running"));
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_RUNNING);
}

#[test]
fn a_plain_program_is_running_once_spawned() {
    let mut r = Rig::new(vec![plain("logger"), after(module("m"), &[0])], vec![]);
    let first = r.tick();
    assert_eq!(
        spawns(&first),
        [0, 1],
        "m follows its plain dependency at once"
    );
    assert_eq!(r.state(0), ProcessStatus::STATE_RUNNING);
    assert_eq!(r.state(1), ProcessStatus::STATE_STARTING);
}

#[test]
fn readiness_needs_a_running_status_from_the_spawned_pid() {
    let mut r = Rig::new(vec![module("a")], vec![]);
    r.tick();
    let pid = r.pid(0);
    // Another process of that name on the bus (a second stack on this URL).
    r.module_status("a", pid + 100, RUNNING, "");
    let warned = r.tick();
    assert!(logged(
        &warned,
        Level::Warn,
        &format!("from pid {}, which this launcher did not start", pid + 100)
    ));
    assert_eq!(r.state(0), ProcessStatus::STATE_STARTING);
    assert!(
        !logged(&r.tick(), Level::Warn, "did not start"),
        "warned once"
    );
    r.module_status("a", pid, ModuleStatus::STATE_STARTING, "");
    r.tick();
    assert_eq!(r.state(0), ProcessStatus::STATE_STARTING);
    let ready = r.ready(0);
    assert_eq!(r.state(0), ProcessStatus::STATE_RUNNING);
    assert!(logged(
        &ready,
        Level::Info,
        &format!("a Running after 0.000 s (pid {pid})")
    ));
}

#[test]
fn a_module_not_running_within_its_ready_timeout_stops_the_run() {
    let mut r = Rig::new(vec![module("a"), after(module("b"), &[0])], vec![]);
    r.at(0).tick();
    assert_eq!(r.sup.next_deadline(), Some(r.t0 + 1000 * MS));
    assert!(signals(&r.at(999).tick()).is_empty());
    assert!(r.reason().is_none());
    let late = r.at(1000).tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::NotReady {
            name: "a".into(),
            timeout: 1.0
        })
    );
    assert_eq!(r.view(0).last_error, "not Running within 1 s");
    assert_eq!(signals(&late), [(0, libc::SIGTERM)]);
    r.exit(0, 128 + libc::SIGTERM);
    assert_eq!(r.outcome(1).state, "Not started");
    assert!(r.outcome(1).clean);
}

// --- restart policy and deaths ---

#[test]
fn with_restart_never_a_required_death_ends_the_run_naming_it() {
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    let pid = r.pid(1);
    r.module_status("b", pid, RUNNING, "boom");
    let died = r.exit(1, 3);
    assert!(spawns(&died).is_empty(), "no restart");
    assert!(logged(
        &died,
        Level::Error,
        "required process b died (exit code 3: boom)"
    ));
    assert_eq!(
        r.reason(),
        Some(StopReason::ProcessDied {
            name: "b".into(),
            exit_code: 3,
            error: "boom".into()
        })
    );
    assert_eq!(signals(&died), [(0, libc::SIGTERM)], "b is gone: a is next");
    assert_eq!(r.view(1).state, ProcessStatus::STATE_FAILED);
    assert_eq!(r.view(1).last_error, "exit code 3: boom");
    assert!(
        r.outcome(1).clean,
        "its death is the reason, not a failed stop"
    );
}

#[test]
fn a_process_that_is_not_required_is_reported_and_left() {
    let mut r = a_and(Process {
        required: false,
        ..module("b")
    });
    r.start_all();
    let died = r.exit(1, 3);
    assert!(logged(
        &died,
        Level::Warn,
        "b (not required) exited (exit code 3)"
    ));
    assert!(r.reason().is_none(), "the run goes on");
    assert!(signals(&died).is_empty());
    assert_eq!(
        (r.view(1).state, r.view(1).exit_code),
        (ProcessStatus::STATE_FAILED, Some(3))
    );
    assert_eq!(r.state(0), ProcessStatus::STATE_RUNNING);
}

#[test]
fn on_failure_restarts_after_the_delay_at_most_max_times() {
    let mut r = a_and(Process {
        restart: Restart::OnFailure { max: 2 },
        ..module("b")
    });
    r.start_all();
    let mut pids = vec![r.pid(1)];
    for attempt in 1..=2 {
        let died = r.exit(1, 3);
        assert!(logged(
            &died,
            Level::Warn,
            &format!("b died (exit code 3); restart {attempt} of 2")
        ));
        assert_eq!(r.state(1), ProcessStatus::STATE_RESTARTING);
        assert!(r.reason().is_none());
        assert!(spawns(&r.later(RESTART_DELAY - MS).tick()).is_empty());
        assert_eq!(spawns(&r.later(MS).tick()), [1], "restarted after 0.2 s");
        assert_eq!(r.view(1).restarts, attempt);
        pids.push(r.pid(1));
        r.ready(1);
    }
    assert!(pids[1] != pids[0] && pids[2] != pids[1]);
    let died = r.exit(1, 3);
    assert!(spawns(&r.later(RESTART_DELAY).tick()).is_empty());
    assert!(matches!(
        r.reason(),
        Some(StopReason::ProcessDied { exit_code: 3, .. })
    ));
    assert_eq!(signals(&died), [(0, libc::SIGTERM)]);
    assert_eq!(r.view(1).restarts, 2);
}

#[test]
fn on_failure_does_not_restart_an_exit_0() {
    let mut r = a_and(Process {
        restart: Restart::OnFailure { max: 3 },
        required: false,
        ..module("b")
    });
    r.start_all();
    r.exit(1, 0);
    assert!(spawns(&r.later(RESTART_DELAY).tick()).is_empty());
    assert_eq!(r.state(1), ProcessStatus::STATE_EXITED);
}

#[test]
fn a_hardware_process_is_never_restarted() {
    // The launch file's validation refuses this combination; the supervisor refuses it too.
    let mut r = a_and(Process {
        hardware: true,
        restart: Restart::OnFailure { max: 3 },
        ..module("driver")
    });
    r.start_all();
    let died = r.exit(1, 3);
    assert!(spawns(&r.later(RESTART_DELAY).tick()).is_empty());
    assert_eq!(r.state(1), ProcessStatus::STATE_FAILED);
    assert!(matches!(r.reason(), Some(StopReason::ProcessDied { .. })));
    assert_eq!(signals(&died), [(0, libc::SIGTERM)]);
}

#[test]
fn a_required_exit_0_is_a_death_after_the_grace_unless_a_stop_comes_first() {
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    r.exit(1, 0);
    assert_eq!(r.state(1), ProcessStatus::STATE_EXITED);
    assert_eq!(r.sup.next_deadline(), Some(r.now + CLEAN_EXIT_GRACE));
    assert!(signals(&r.later(CLEAN_EXIT_GRACE - MS).tick()).is_empty());
    assert!(r.reason().is_none());
    let judged = r.later(MS).tick();
    assert!(logged(
        &judged,
        Level::Error,
        "required process b died (exit code 0)"
    ));
    assert!(matches!(
        r.reason(),
        Some(StopReason::ProcessDied { exit_code: 0, .. })
    ));
    assert_eq!(signals(&judged), [(0, libc::SIGTERM)]);

    // The exit answered an operator's stop read a moment later: the operator's reason.
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    r.exit(1, 0);
    r.later(CLEAN_EXIT_GRACE / 2).stop_control("");
    assert!(matches!(r.reason(), Some(StopReason::Operator { .. })));
    assert_eq!(
        r.reason().unwrap().exit_code(),
        crate::exit_codes::OPERATOR_STOP
    );
}

#[test]
fn a_spawn_that_fails_ends_the_run_if_required_and_its_dependents_are_not_started() {
    let mut r = Rig::new(vec![module("a")], vec![]);
    r.refuse.insert(0, "Permission denied".into());
    r.tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::NotStarted {
            name: "a".into(),
            why: "cannot start /opt/a: Permission denied".into()
        })
    );

    let optional = |p: Process| Process {
        required: false,
        ..p
    };
    let mut r = Rig::new(
        vec![
            module("a"),
            optional(module("b")),
            optional(after(module("c"), &[1])),
        ],
        vec![],
    );
    r.refuse.insert(1, "No such file or directory".into());
    let first = r.tick();
    assert_eq!(spawns(&first), [0, 1]);
    assert!(logged(
        &first,
        Level::Warn,
        "c not started: b it waits for exited"
    ));
    assert_eq!(r.view(2).last_error, "not started: b it waits for exited");
    assert_eq!(r.view(2).state, ProcessStatus::STATE_FAILED);
    assert!(r.reason().is_none(), "neither is required");
    r.ready(0);
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_RUNNING);
}

#[test]
fn when_every_process_exited_the_run_is_over() {
    let optional = |n| Process {
        required: false,
        ..module(n)
    };
    let mut r = Rig::new(vec![optional("a"), optional("b")], vec![]);
    r.start_all();
    r.exit(0, 0);
    assert!(r.reason().is_none());
    let last = r.exit(1, 0);
    assert_eq!(r.reason(), Some(StopReason::AllExited));
    assert!(finished(&last));
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_FINISHED);
}

// --- exit_when ---

#[test]
fn goal_reached_ends_the_run_when_listed() {
    let mut r = Rig::new(vec![module("planner")], vec![]);
    r.start_all();
    r.planner(1.5, true, None);
    r.tick();
    assert!(r.reason().is_none(), "not listed");

    let mut r = Rig::new(vec![module("planner")], vec![ExitCondition::GoalReached]);
    r.start_all();
    r.planner(1.0, false, None);
    r.tick();
    assert!(r.reason().is_none());
    r.planner(1.5, true, None);
    let stop = r.tick();
    assert_eq!(r.reason(), Some(StopReason::GoalReached { t: 1.5 }));
    assert_eq!(signals(&stop), [(0, libc::SIGTERM)]);
}

#[test]
fn duration_counts_wall_time_from_every_process_running() {
    let mut r = Rig::new(
        vec![module("a")],
        vec![ExitCondition::GoalReached, ExitCondition::Duration(1.0)],
    );
    r.at(0).tick();
    r.at(300).ready(0);
    assert_eq!(r.sup.next_deadline(), Some(r.t0 + 1300 * MS));
    r.at(1299).tick();
    assert!(r.reason().is_none());
    r.at(1300).tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::TimeLimit {
            clock: Clock::Wall,
            seconds: 1.0,
            goal_listed: true
        })
    );
    assert_eq!(
        r.reason().unwrap().exit_code(),
        crate::exit_codes::TIME_LIMIT
    );
}

#[test]
fn sim_time_counts_the_planners_time() {
    let mut r = Rig::new(vec![module("planner")], vec![ExitCondition::SimTime(2.0)]);
    r.start_all();
    r.later(Duration::from_secs(60)).planner(1.999, false, None);
    r.tick();
    assert!(r.reason().is_none(), "wall time does not count");
    r.planner(2.0, false, None);
    r.tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::TimeLimit {
            clock: Clock::Sim,
            seconds: 2.0,
            goal_listed: false
        })
    );
    assert_eq!(r.reason().unwrap().exit_code(), crate::exit_codes::SUCCESS);
}

#[test]
fn fault_is_a_launched_modules_faulted_status_or_the_planners() {
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    let pid = r.pid(1);
    r.module_status("b", pid, FAULTED, "scripted");
    r.tick();
    assert!(r.reason().is_none(), "Fault not listed");

    let mut r = Rig::new(vec![module("a"), module("b")], vec![ExitCondition::Fault]);
    r.start_all();
    let pid = r.pid(1);
    r.module_status("b", pid + 100, FAULTED, "not ours");
    r.tick();
    assert!(r.reason().is_none(), "another process of that name");
    r.module_status("b", pid, FAULTED, "scripted");
    let stop = r.tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::Fault {
            module: "b".into(),
            error: "scripted".into()
        })
    );
    assert_eq!(signals(&stop), [(1, libc::SIGTERM)]);

    let mut r = Rig::new(vec![module("planner")], vec![ExitCondition::Fault]);
    r.start_all();
    r.planner(0.5, false, Some("bound left"));
    r.tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::Fault {
            module: "planner (PLANNER_STATUS)".into(),
            error: "bound left".into()
        })
    );
}

#[test]
fn the_first_fault_is_the_stop_reason_not_a_later_one() {
    // b faults first; a (earlier in the file) faults 10 ms later, before the next tick,
    // because of b (its inputs stopped): the run stopped because of b.
    let mut r = Rig::new(vec![module("a"), module("b")], vec![ExitCondition::Fault]);
    r.start_all();
    let (pid_a, pid_b) = (r.pid(0), r.pid(1));
    r.module_status("b", pid_b, FAULTED, "first cause");
    r.later(Duration::from_millis(10));
    r.module_status("a", pid_a, FAULTED, "a consequence");
    // And b's later statuses carry another error: the first one counts.
    r.module_status("b", pid_b, FAULTED, "a later bad input");
    r.tick();
    assert_eq!(
        r.reason(),
        Some(StopReason::Fault {
            module: "b".into(),
            error: "first cause".into()
        })
    );
}

// --- operator stops ---

#[test]
fn a_targeted_stop_expects_that_exit_and_the_run_goes_on() {
    let mut r = Rig::new(vec![module("a"), module("b"), module("c")], vec![]);
    r.start_all();
    let asked = r.stop_control("c");
    assert!(logged(
        &asked,
        Level::Info,
        "STACK_CONTROL stop for c from rig: test"
    ));
    assert!(signals(&asked).is_empty(), "it stops itself");
    assert_eq!(r.state(2), ProcessStatus::STATE_STOPPING);
    assert!(signals(&r.later(Duration::from_secs(10)).tick()).is_empty());
    let gone = r.exit(2, 0);
    assert!(signals(&gone).is_empty());
    assert_eq!(r.state(2), ProcessStatus::STATE_EXITED);
    assert!(
        r.reason().is_none(),
        "a required process, stopped on purpose"
    );
    assert!(signals(&r.later(CLEAN_EXIT_GRACE).tick()).is_empty());
    assert_eq!(r.state(0), ProcessStatus::STATE_RUNNING);
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_RUNNING);
}

#[test]
fn after_an_operator_stop_modules_stop_themselves_before_any_signal() {
    // Spawn order a, b, logger: the stop goes logger, b, a.
    let mut r = Rig::new(vec![module("a"), module("b"), plain("logger")], vec![]);
    r.start_all();
    let stop = r.stop_control("");
    assert_eq!(
        r.reason(),
        Some(StopReason::Operator {
            reason: "test".into(),
            sender: "rig".into()
        })
    );
    assert_eq!(
        signals(&stop),
        [(2, libc::SIGTERM)],
        "a plain program gets no STACK_CONTROL: its signal at once"
    );
    assert_eq!(r.state(0), ProcessStatus::STATE_STOPPING);
    // a stops on its own, out of order; the logger goes with its signal.
    assert!(signals(&r.exit(0, 0)).is_empty());
    assert!(signals(&r.exit(2, 128 + libc::SIGTERM)).is_empty());
    let t = r.now;
    assert_eq!(r.sup.next_deadline(), Some(t + Duration::from_millis(500)));
    assert!(signals(&r.later(Duration::from_millis(499)).tick()).is_empty());
    let late = r.later(MS).tick();
    assert!(logged(
        &late,
        Level::Warn,
        "b still running 0.5 s after STACK_CONTROL stop"
    ));
    assert_eq!(signals(&late), [(1, libc::SIGTERM)]);
    let end = r.exit(1, 128 + libc::SIGTERM);
    assert!(finished(&end));
    let outcomes = r.sup.outcomes();
    assert!(
        outcomes.iter().all(|o| o.clean && o.state == "Exited"),
        "{outcomes:?}"
    );
    assert_eq!(r.sup.reason().exit_code(), crate::exit_codes::OPERATOR_STOP);
}

// --- the stop sequence ---

#[test]
fn ctrl_c_stops_in_reverse_start_order_one_process_at_a_time() {
    let mut r = Rig::new(
        vec![
            module("a"),
            Process {
                stop_signal: StopSignal::Int,
                ..module("b")
            },
            module("c"),
        ],
        vec![],
    );
    r.start_all();
    let first = r.signal(libc::SIGINT);
    assert_eq!(
        r.reason(),
        Some(StopReason::Signal {
            signal: libc::SIGINT
        })
    );
    assert!(logged(
        &first,
        Level::Info,
        "stopping: the launcher got SIGINT"
    ));
    assert_eq!(signals(&first), [(2, libc::SIGTERM)]);
    assert_eq!(
        signals(&r.exit(2, 128 + libc::SIGTERM)),
        [(1, libc::SIGINT)],
        "b's own stop signal"
    );
    assert_eq!(
        signals(&r.exit(1, 128 + libc::SIGINT)),
        [(0, libc::SIGTERM)]
    );
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_STOPPING);
    assert!(finished(&r.exit(0, 0)));
    assert!(
        r.sup
            .outcomes()
            .iter()
            .all(|o| o.clean && o.state == "Exited"),
        "the stop signal the launcher sent, or exit 0: clean"
    );
    assert_eq!(r.sup.reason().exit_code(), 130);
}

#[test]
fn a_process_that_ignores_its_stop_signal_is_killed_after_stop_timeout() {
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    assert_eq!(signals(&r.signal(libc::SIGTERM)), [(1, libc::SIGTERM)]);
    assert!(signals(&r.later(Duration::from_millis(499)).tick()).is_empty());
    let kill = r.later(MS).tick();
    assert!(logged(
        &kill,
        Level::Warn,
        "b still running 0.5 s after the stop signal: SIGKILL"
    ));
    assert_eq!(signals(&kill), [(1, libc::SIGKILL)]);
    assert_eq!(
        signals(&r.exit(1, 128 + libc::SIGKILL)),
        [(0, libc::SIGTERM)]
    );
    let b = r.outcome(1);
    assert_eq!(
        (b.state.as_str(), b.clean, b.exit_code),
        ("Killed", false, Some(137))
    );
    assert_eq!(
        b.last_error,
        "killed by SIGKILL: still running 0.5 s after SIGTERM"
    );
    assert!(finished(&r.exit(0, 128 + libc::SIGTERM)));
    assert!(r.outcome(0).clean);
}

#[test]
fn a_stop_that_ends_in_an_error_is_not_clean() {
    let mut r = Rig::new(vec![module("a")], vec![]);
    r.start_all();
    r.signal(libc::SIGTERM);
    assert!(finished(&r.exit(0, 2)));
    let a = r.outcome(0);
    assert_eq!((a.state.as_str(), a.clean), ("Failed", false));
    assert_eq!(a.last_error, "exit code 2");
}

#[test]
fn a_process_that_survives_sigkill_is_abandoned_after_kill_wait() {
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    r.signal(libc::SIGTERM);
    r.later(Duration::from_millis(500)).tick();
    assert!(signals(&r.later(KILL_WAIT - MS).tick()).is_empty());
    let left = r.later(MS).tick();
    assert!(left.contains(&Action::Abandon(1)));
    assert!(logged(
        &left,
        Level::Error,
        "b did not exit after SIGKILL; leaving it"
    ));
    assert_eq!(signals(&left), [(0, libc::SIGTERM)], "then the next one");
    let b = r.outcome(1);
    assert_eq!((b.state.as_str(), b.clean), ("Killed", false));
    assert_eq!(b.last_error, "did not exit after SIGKILL");
    assert_eq!(r.view(1).pid, 0);
    assert!(finished(&r.exit(0, 0)));
}

#[test]
fn a_second_ctrl_c_kills_every_process_at_once() {
    let mut r = Rig::new(vec![module("a"), module("b"), module("c")], vec![]);
    r.start_all();
    assert_eq!(signals(&r.signal(libc::SIGINT)), [(2, libc::SIGTERM)]);
    assert!(
        signals(&r.signal(libc::SIGHUP)).is_empty(),
        "SIGHUP does not"
    );
    let kill = r.signal(libc::SIGINT);
    assert!(logged(
        &kill,
        Level::Warn,
        "SIGINT while stopping: killing every process now"
    ));
    let mut killed = signals(&kill);
    killed.sort();
    assert_eq!(
        killed,
        [(0, libc::SIGKILL), (1, libc::SIGKILL), (2, libc::SIGKILL)]
    );
    assert_eq!(
        r.sup.reason(),
        StopReason::Signal {
            signal: libc::SIGINT
        }
    );
    for i in [2, 1, 0] {
        r.exit(i, 128 + libc::SIGKILL);
    }
    assert_eq!(
        r.outcome(2).last_error,
        "killed by SIGKILL: still running 0.5 s after SIGTERM"
    );
    assert_eq!(r.outcome(0).state, "Killed");
    assert_eq!(r.sup.status_state(), LaunchStatus::STATE_FINISHED);
}

#[test]
fn an_abort_stops_every_process_by_signal_without_waiting_for_the_bus() {
    let mut r = Rig::new(vec![module("a"), module("b")], vec![]);
    r.start_all();
    let stop = r.step(Event::Abort {
        error: "ppoll: bad file descriptor".into(),
    });
    assert_eq!(signals(&stop), [(1, libc::SIGTERM)]);
    assert_eq!(
        r.sup.reason().describe(),
        "the launcher failed: ppoll: bad file descriptor"
    );
    r.exit(1, 128 + libc::SIGTERM);
    assert!(finished(&r.exit(0, 128 + libc::SIGTERM)));
}

// --- a launch across hosts: this launcher is `robot`, process 1 runs on `station` ---

/// Module `arm` (robot) after `planner` (station); this launcher is the robot's.
fn across_hosts() -> Rig {
    let on = |p: Process, host: &str| Process {
        host: Some(host.into()),
        ..p
    };
    let mut rig = Rig::new(
        vec![
            on(after(module("arm"), &[1]), "robot"),
            on(module("planner"), "station"),
        ],
        vec![],
    );
    let launch: &'static mut Launch = Box::leak(Box::new(rig.sup.launch.clone()));
    launch.hosts = vec!["robot".into(), "station".into()];
    launch.here = Some("robot".into());
    rig.sup = Supervisor::new(launch, rig.t0);
    rig
}

impl Rig {
    /// A MODULE_STATUS of `name` from `host` received now.
    fn remote_status(&mut self, name: &str, host: &str, pid: i32, state: i8) {
        let s = ModuleStatus {
            name: name.into(),
            host: host.into(),
            pid,
            state,
            ..Default::default()
        };
        self.bus
            .observe("MODULE_STATUS", &s.encode().unwrap(), self.now);
    }

    /// The station launcher's LAUNCH_STATUS with its planner in `state`.
    fn station_launcher(&mut self, state: i8, planner: i8, exit_code: i32) {
        let l = LaunchStatus {
            host: "station".into(),
            instance: 77,
            state,
            num_processes: 1,
            processes: vec![ProcessStatus {
                name: "planner".into(),
                state: planner,
                exit_code,
                ..Default::default()
            }],
            ..Default::default()
        };
        self.bus
            .observe("LAUNCH_STATUS", &l.encode().unwrap(), self.now);
    }
}

#[test]
fn a_process_after_a_remote_one_starts_once_that_one_is_heard_running_on_its_host() {
    let mut rig = across_hosts();
    assert!(spawns(&rig.tick()).is_empty(), "nothing to start yet");
    // The same name from another host, or not Running: not it.
    rig.remote_status("planner", "robot", 500, RUNNING);
    rig.remote_status("planner", "lab", 500, RUNNING);
    assert!(spawns(&rig.tick()).is_empty());
    rig.remote_status("planner", "station", 500, ModuleStatus::STATE_STARTING);
    assert!(spawns(&rig.tick()).is_empty());
    rig.remote_status("planner", "station", 500, RUNNING);
    assert_eq!(spawns(&rig.tick()), vec![0]);
    rig.ready(0);
    assert_eq!(rig.sup.status_state(), LaunchStatus::STATE_RUNNING);
    assert_eq!(rig.outcome(1).state, "Running @station");
    // Never spawned here, never in the stop sequence.
    rig.stop_control("");
    let actions = rig.at(10_000).tick();
    assert!(
        signals(&actions).iter().all(|(i, _)| *i == 0),
        "{actions:?}"
    );
}

#[test]
fn a_silent_remote_process_is_missing_then_lost_after_remote_timeout() {
    let mut rig = across_hosts();
    rig.remote_status("planner", "station", 500, RUNNING);
    rig.tick();
    rig.ready(0);
    // Heard at 1 Hz: fine.
    for s in 1..=3 {
        rig.at(s * 1000)
            .remote_status("planner", "station", 500, RUNNING);
        assert!(
            rig.tick()
                .iter()
                .all(|a| !matches!(a, Action::Log(Level::Warn, _)))
        );
    }
    // Silent from 3 s: missing after 2.5 s, named with its host.
    let warned = rig.at(5_600).tick();
    assert!(
        warned
            .iter()
            .any(|a| matches!(a, Action::Log(Level::Warn, t)
            if t.contains("host station: planner not heard"))),
        "{warned:?}"
    );
    assert!(rig.reason().is_none());
    // Back before remote_timeout: said so, the run goes on.
    rig.at(6_000)
        .remote_status("planner", "station", 500, RUNNING);
    let back = rig.tick();
    assert!(
        back.iter().any(|a| matches!(a, Action::Log(Level::Info, t)
        if t.contains("planner heard again after 3.0 s"))),
        "{back:?}"
    );
    // Silent for longer than remote_timeout (5 s): lost, the run ends (exit 1).
    rig.at(11_001).tick();
    match rig.reason() {
        Some(r @ StopReason::RemoteLost { .. }) => {
            assert_eq!(r.exit_code(), 1);
            assert!(
                r.describe().contains("lost planner on host station"),
                "{}",
                r.describe()
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_remote_process_that_died_ends_the_run_and_another_launchers_stop_follows_after_a_grace() {
    let mut rig = across_hosts();
    rig.remote_status("planner", "station", 500, RUNNING);
    rig.tick();
    rig.ready(0);
    rig.at(500).station_launcher(
        LaunchStatus::STATE_STOPPING,
        ProcessStatus::STATE_FAILED,
        137,
    );
    rig.tick();
    assert_eq!(
        rig.reason().map(|r| r.describe()),
        Some("required process planner on host station died (killed by SIGKILL)".into())
    );

    // The station stops for a reason of its own (exit 0 there): this side follows 0.5 s later.
    let mut rig = across_hosts();
    rig.remote_status("planner", "station", 500, RUNNING);
    rig.tick();
    rig.ready(0);
    rig.at(1_000).station_launcher(
        LaunchStatus::STATE_STOPPING,
        ProcessStatus::STATE_EXITED,
        143,
    );
    rig.tick();
    assert!(
        rig.reason().is_none(),
        "waits for a reason of its own first"
    );
    rig.at(1_400).tick();
    assert!(rig.reason().is_none());
    rig.at(1_501).tick();
    assert!(matches!(
        rig.reason(),
        Some(StopReason::RemoteStopped { ref host, .. }) if host == "station"
    ));

    // Its own reason within the grace wins (the goal, heard by both).
    let mut rig = across_hosts();
    let launch: &'static mut Launch = Box::leak(Box::new(rig.sup.launch.clone()));
    launch.exit_when = vec![ExitCondition::GoalReached];
    rig.sup = Supervisor::new(launch, rig.t0);
    rig.remote_status("planner", "station", 500, RUNNING);
    rig.tick();
    rig.ready(0);
    rig.at(1_000)
        .station_launcher(LaunchStatus::STATE_STOPPING, ProcessStatus::STATE_EXITED, 0);
    rig.tick();
    rig.at(1_100).planner(12.0, true, None);
    rig.tick();
    assert!(matches!(rig.reason(), Some(StopReason::GoalReached { .. })));
}

#[test]
fn a_remote_process_never_heard_ends_the_run_at_remote_start_timeout() {
    let mut rig = across_hosts();
    rig.tick();
    rig.at(119_000).tick();
    assert!(rig.reason().is_none());
    rig.at(120_001).tick();
    assert!(matches!(
        rig.reason(),
        Some(StopReason::RemoteNotHeard { ref names, .. }) if names == &["planner".to_string()]
    ));
}
