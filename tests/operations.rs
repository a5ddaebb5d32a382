//! Operating the real stack: a planner that stops answering and then dies in real time, an
//! operator stop during a run, hold/resume and a reset during a lockstep run (each operator
//! command, sent in several copies, acted on once by every module). Every property is
//! checked from the recorded messages (sim-arm's statuses carry their own tick time, command
//! age and flags); the test only waits on events it hears on the bus, never on sleeps.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dualarm_stack::checks;
use dualarm_stack::log::RunLog;
use dualarm_stack::run::{
    Finished, Running, dualarm, launch_recorded, recorded_log, repo_root, unique_lcm_url,
};
use lcm::{Lcm, Subscription};
use lcmtypes::Message;
use lcmtypes::dualarm::{
    ArmStatus, LaunchStatus, ModuleStatus, PlannerStatus, ProcessStatus, StackControl,
};

/// MODULE_STATUS counters of the operator commands each process acted on.
const OPERATOR_HOLDS: &str = "operator_holds";
const OPERATOR_RESUMES: &str = "operator_resumes";
const OPERATOR_RESETS: &str = "operator_resets";

/// sim-arm's `command_timeout` in config/sim-arm/dumbo-exp1.ron (checked against the
/// recorded config text).
const COMMAND_TIMEOUT_US: i64 = 100_000;
/// The period of dumbo-exp1 (100 Hz).
const PERIOD_US: i64 = 10_000;

/// What the test has heard on the bus so far.
#[derive(Default)]
struct Heard {
    launch: Option<LaunchStatus>,
    planner_t: f64,
    /// Per arm channel: the latest status, and how many carried FLAG_HELD.
    arms: BTreeMap<String, ArmStatus>,
    held: BTreeMap<String, usize>,
}

/// The test's own listener on the run's URL.
struct Bus {
    lcm: Lcm,
    heard: Rc<RefCell<Heard>>,
    _subs: Vec<Subscription>,
}

impl Bus {
    /// Listens to LAUNCH_STATUS, and to PLANNER_STATUS and the arm statuses when asked.
    fn new(url: &str, planner: bool, arms: bool) -> Bus {
        let lcm = Lcm::new(Some(url)).expect("test LCM instance");
        let heard = Rc::new(RefCell::new(Heard::default()));
        let mut subs = Vec::new();
        let h = heard.clone();
        subs.push(
            lcm.subscribe("LAUNCH_STATUS", move |_: &str, s: LaunchStatus| {
                h.borrow_mut().launch = Some(s)
            })
            .unwrap(),
        );
        if planner {
            let h = heard.clone();
            subs.push(
                lcm.subscribe("PLANNER_STATUS", move |_: &str, s: PlannerStatus| {
                    let mut h = h.borrow_mut();
                    h.planner_t = h.planner_t.max(s.t)
                })
                .unwrap(),
            );
        }
        if arms {
            let h = heard.clone();
            let sub = lcm
                .subscribe("(LEFT|RIGHT)_ARM_STATUS", move |ch: &str, s: ArmStatus| {
                    let mut h = h.borrow_mut();
                    if s.flags & ArmStatus::FLAG_HELD != 0 {
                        *h.held.entry(ch.to_string()).or_default() += 1;
                    }
                    h.arms.insert(ch.to_string(), s);
                })
                .unwrap();
            sub.set_queue_capacity(0).unwrap();
            subs.push(sub);
        }
        Bus {
            lcm,
            heard,
            _subs: subs,
        }
    }

    /// Dispatches until `done` holds; panics with `what` after `timeout`.
    fn wait_for(
        &self,
        launch: &mut Running,
        what: &str,
        timeout: Duration,
        done: impl Fn(&Heard) -> bool,
    ) {
        let end = Instant::now() + timeout;
        while !done(&self.heard.borrow()) {
            assert!(Instant::now() < end, "timed out waiting for {what}");
            assert!(
                launch.running(),
                "the launcher exited while waiting for {what}"
            );
            self.lcm.handle_timeout(Duration::from_millis(50)).unwrap();
        }
    }

    fn pid_of(&self, name: &str) -> i32 {
        let h = self.heard.borrow();
        let l = h.launch.as_ref().expect("a LAUNCH_STATUS");
        l.processes
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.pid)
            .expect("process in LAUNCH_STATUS")
    }
}

fn all_running(h: &Heard) -> bool {
    h.launch.as_ref().is_some_and(|l| {
        l.state == LaunchStatus::STATE_RUNNING
            && l.processes
                .iter()
                .all(|p| p.state == ProcessStatus::STATE_RUNNING)
    })
}

/// Both arms have applied commands for half a second (the pipeline is closed) and at least
/// one moves.
fn commands_flowing(h: &Heard) -> bool {
    h.arms.len() == 2
        && h.arms
            .values()
            .all(|s| s.flags & ArmStatus::FLAG_WAITING_FIRST_COMMAND == 0 && s.command_seq >= 50)
        && h.arms
            .values()
            .any(|s| s.velocity.iter().any(|v| *v != 0.0))
}

/// launch/exp1.ron recorded in `dir` ([`launch_recorded`]).
fn launch_exp1(url: &str, dir: &Path, extra: &[&str]) -> Running {
    launch_recorded(dir, &repo_root().join("launch/exp1.ron"), url, extra)
}

fn operator(command: &str, url: &str, reason: &str) -> Finished {
    let f = dualarm(
        &[command, "--lcm-url", url, "--reason", reason],
        Duration::from_secs(60),
    );
    assert_eq!(f.code, Some(0), "dualarm {command}\n{}", f.output());
    f
}

/// The last LAUNCH_STATUS of the log (the launcher's Finished one).
fn final_launch(run: &RunLog) -> &LaunchStatus {
    let last = run.launch_status.last().expect("LAUNCH_STATUS recorded");
    assert_eq!(
        last.state,
        LaunchStatus::STATE_FINISHED,
        "the last LAUNCH_STATUS is Finished: {last:?}"
    );
    last
}

/// µs from the last valid command (as sim-arm received it) to the tick of `s`: the tick time
/// is `utime` (real time: monotonic µs of the tick), the command time is `host_utime` (the
/// same clock at publish) less `command_age`. `None` before the first command.
fn tick_age_us(s: &ArmStatus) -> Option<i64> {
    (s.command_age >= 0.0).then(|| s.utime - (s.host_utime - (s.command_age * 1e6).round() as i64))
}

#[test]
fn a_frozen_then_killed_planner_is_stopped_by_the_watchdog_then_by_the_launcher() {
    let dir = tempfile::tempdir().unwrap();
    let log = recorded_log(dir.path());
    let url = unique_lcm_url();
    let bus = Bus::new(&url, false, true);
    let mut launch = launch_exp1(&url, dir.path(), &["--mode", "realtime"]);
    bus.wait_for(
        &mut launch,
        "every process Running",
        Duration::from_secs(60),
        all_running,
    );
    bus.wait_for(
        &mut launch,
        "commands moving the arms",
        Duration::from_secs(30),
        commands_flowing,
    );

    // Frozen first: commands stop while nothing has died, so only the arms' watchdog can act
    // (a plain SIGKILL makes the launcher stop sim-arm within milliseconds, before any tick
    // could be past the timeout).
    let planner = bus.pid_of("planner");
    assert!(planner > 0);
    // SAFETY: signalling the planner's pid, read from this run's LAUNCH_STATUS.
    assert_eq!(unsafe { libc::kill(planner, libc::SIGSTOP) }, 0);
    // Five ticks of the watchdog on both arms, then the kill.
    bus.wait_for(
        &mut launch,
        "FLAG_WATCHDOG on both arms",
        Duration::from_secs(20),
        |h| {
            h.arms.len() == 2
                && h.arms.values().all(|s| {
                    s.flags & ArmStatus::FLAG_WATCHDOG != 0
                        && tick_age_us(s)
                            .is_some_and(|age| age >= COMMAND_TIMEOUT_US + 5 * PERIOD_US)
                })
        },
    );
    // SAFETY: kill(2) on a pid this test started; no memory is shared.
    assert_eq!(unsafe { libc::kill(planner, libc::SIGKILL) }, 0);
    let finished = launch.wait(Duration::from_secs(60));

    assert_eq!(
        finished.code,
        Some(1),
        "a dead required process fails the run\n{}",
        finished.output()
    );
    assert!(
        finished
            .output()
            .contains("required process planner died (killed by SIGKILL)"),
        "the launcher names the dead process\n{}",
        finished.output()
    );

    let run = RunLog::read(&log).unwrap();
    let config = run.launch_config.as_ref().expect("LAUNCH_CONFIG");
    let sim_config = config
        .files
        .iter()
        .find(|f| f.path.contains("sim-arm"))
        .expect("sim-arm config recorded");
    assert!(
        sim_config.text.contains("command_timeout: 0.1,"),
        "the test's timeout is the config's"
    );
    let last = final_launch(&run);
    let p = last.processes.iter().find(|p| p.name == "planner").unwrap();
    assert_eq!(
        (p.state, p.exit_code),
        (ProcessStatus::STATE_FAILED, 128 + libc::SIGKILL)
    );

    for (arm, statuses) in &run.arm_status {
        assert!(statuses.len() > 50, "{arm}: {} statuses", statuses.len());
        let mut watchdog_ticks = 0;
        let mut moved_before = false;
        let mut first_past: Option<(i64, i64)> = None;
        for s in statuses {
            assert_eq!(s.mode, ArmStatus::MODE_REALTIME);
            let Some(age) = tick_age_us(s) else { continue };
            let zero = s.velocity.iter().all(|v| *v == 0.0);
            // Rounding of the µs fields: statuses within 5 µs of the timeout are not judged.
            if age > COMMAND_TIMEOUT_US + 5 {
                watchdog_ticks += 1;
                first_past.get_or_insert((s.seq, age));
                assert!(
                    s.flags & ArmStatus::FLAG_WATCHDOG != 0,
                    "{arm} seq {}: {age} µs after the last command, no FLAG_WATCHDOG",
                    s.seq
                );
                assert!(
                    zero,
                    "{arm} seq {}: {age} µs after the last command, velocity {:?}",
                    s.seq, s.velocity
                );
            } else if age < COMMAND_TIMEOUT_US - 5 {
                assert!(
                    s.flags & ArmStatus::FLAG_WATCHDOG == 0,
                    "{arm} seq {}: FLAG_WATCHDOG {age} µs after a command",
                    s.seq
                );
                if first_past.is_none() && !zero {
                    moved_before = true;
                }
            }
        }
        assert!(
            moved_before,
            "{arm}: the arm moved before the planner froze"
        );
        // The watchdog window lasted until the kill: five ticks of it at least.
        assert!(
            watchdog_ticks >= 5,
            "{arm}: {watchdog_ticks} ticks past the timeout"
        );
        let (seq, age) = first_past.unwrap();
        // The first tick past the timeout is one tick at most after it (stalls aside, which
        // only make the first zero tick later, never a moving one).
        eprintln!(
            "{arm}: velocity zero from seq {seq}, {age} µs after the last command (timeout {COMMAND_TIMEOUT_US} µs, period {PERIOD_US} µs); {watchdog_ticks} watchdog ticks"
        );
        let final_status = statuses.last().unwrap();
        assert!(
            final_status.velocity.iter().all(|v| *v == 0.0),
            "{arm}: last status {:?}",
            final_status.velocity
        );
    }
    eprintln!("wall {:.1} s", finished.elapsed.as_secs_f64());
}

#[test]
fn an_operator_stop_leaves_every_arm_standing_and_every_module_exited_0() {
    let dir = tempfile::tempdir().unwrap();
    let log = recorded_log(dir.path());
    let url = unique_lcm_url();
    let bus = Bus::new(&url, false, true);
    let mut launch = launch_exp1(&url, dir.path(), &["--mode", "realtime"]);
    bus.wait_for(
        &mut launch,
        "every process Running",
        Duration::from_secs(60),
        all_running,
    );
    bus.wait_for(
        &mut launch,
        "commands moving the arms",
        Duration::from_secs(30),
        commands_flowing,
    );

    let stop = operator("stop", &url, "operations test stop");
    assert!(
        stop.stdout
            .contains("finished: stopped by operator: operations test stop"),
        "{}",
        stop.output()
    );
    let finished = launch.wait(Duration::from_secs(60));
    assert_eq!(
        finished.code,
        Some(4),
        "an operator stop exits 4\n{}",
        finished.output()
    );
    assert!(
        finished.output().contains("operations test stop"),
        "the summary gives the reason\n{}",
        finished.output()
    );

    let run = RunLog::read(&log).unwrap();
    let last = final_launch(&run);
    assert!(
        last.stop_reason.contains("operations test stop"),
        "{}",
        last.stop_reason
    );
    for p in &last.processes {
        assert_eq!(
            (p.state, p.exit_code),
            (ProcessStatus::STATE_EXITED, 0),
            "{}: {p:?}",
            p.name
        );
    }
    let mut stopped: Vec<&str> = run
        .module_status
        .iter()
        .filter(|m| m.state == lcmtypes::dualarm::ModuleStatus::STATE_STOPPED)
        .map(|m| m.name.as_str())
        .collect();
    stopped.sort();
    stopped.dedup();
    assert_eq!(
        stopped,
        ["joint-resolution", "kinematics", "planner", "sim-arm"],
        "every module reported Stopped"
    );
    assert_eq!(run.arm_status.len(), 2);
    for (arm, statuses) in &run.arm_status {
        assert!(
            statuses
                .iter()
                .any(|s| s.velocity.iter().any(|v| *v != 0.0)),
            "{arm} moved before the stop"
        );
        let s = statuses.last().unwrap();
        assert!(
            s.velocity.iter().all(|v| *v == 0.0),
            "{arm}: last status seq {} velocity {:?}",
            s.seq,
            s.velocity
        );
    }
    eprintln!("wall {:.1} s", finished.elapsed.as_secs_f64());
}

#[test]
fn hold_and_resume_keep_the_run_and_its_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let log = recorded_log(dir.path());
    let url = unique_lcm_url();
    let bus = Bus::new(&url, true, true);
    let mut launch = launch_exp1(&url, dir.path(), &[]);
    bus.wait_for(
        &mut launch,
        "planner time 20 s",
        Duration::from_secs(60),
        |h| h.planner_t >= 20.0,
    );
    operator("hold", &url, "operations test hold");
    // Held statuses come at 10 Hz: half a second of hold, heard on the bus.
    let held_before: usize = bus.heard.borrow().held.values().sum();
    bus.wait_for(
        &mut launch,
        "5 held statuses per arm",
        Duration::from_secs(20),
        |h| h.held.len() == 2 && h.held.values().all(|n| *n >= 5 + held_before),
    );
    operator("resume", &url, "operations test resume");
    let finished = launch.wait(Duration::from_secs(120));
    assert_eq!(
        finished.code,
        Some(0),
        "the resumed run reaches its goal\n{}",
        finished.output()
    );

    let run = RunLog::read(&log).unwrap();
    let scenario = run.scenario().unwrap();
    for (arm, statuses) in &run.arm_status {
        let held: Vec<&ArmStatus> = statuses
            .iter()
            .filter(|s| s.flags & ArmStatus::FLAG_HELD != 0)
            .collect();
        assert!(held.len() >= 5, "{arm}: {} held statuses", held.len());
        for s in &held {
            assert!(
                s.velocity.iter().all(|v| *v == 0.0),
                "{arm} held seq {}: velocity {:?}",
                s.seq,
                s.velocity
            );
            assert_eq!(
                (s.seq, &s.position),
                (held[0].seq, &held[0].position),
                "{arm}: the arm stands while held"
            );
        }
        let span = held.last().unwrap().host_utime - held[0].host_utime;
        assert!(span >= 400_000, "{arm}: held for {span} µs");
        // The run goes on from the held seq: the next status is one step further.
        let after = statuses
            .iter()
            .find(|s| s.seq > held[0].seq)
            .expect("statuses after the resume");
        assert_eq!(after.seq, held[0].seq + 1, "{arm}: resumed at the next seq");
    }
    // The planner's time stood still across the hold: the last t before it and the first
    // after it are one period apart although the hold lasted at least 0.4 s of wall time.
    let first_held = run
        .planner
        .iter()
        .position(|p| p.state == PlannerStatus::STATE_HELD)
        .expect("held planner statuses");
    let t_before = run.planner[..first_held]
        .iter()
        .map(|p| p.t)
        .fold(f64::MIN, f64::max);
    let after = run.planner[first_held..]
        .iter()
        .find(|p| p.state == PlannerStatus::STATE_RUNNING)
        .expect("running after resume");
    let period = PERIOD_US as f64 * 1e-6;
    for p in &run.planner[first_held..] {
        if p.state == PlannerStatus::STATE_HELD {
            assert!(
                p.t <= t_before + period + 1e-9,
                "held planner status at t = {} after {t_before}",
                p.t
            );
        }
    }
    assert!(
        after.t <= t_before + 2.0 * period + 1e-9,
        "t {t_before} before the hold, {} after",
        after.t
    );

    // One hold and one resume, sent in copies, acted on once by every module.
    let copies = operator_copies(&log);
    assert!(
        copies.len() == 2 && copies.values().all(|n| *n >= 2),
        "the operator's hold and resume went out in copies: {copies:?}"
    );
    for name in MODULES {
        assert_eq!(
            held_changes(&run, name),
            vec![true, false],
            "{name}: held once, resumed once"
        );
        let last = last_module_status(&run, name);
        assert_eq!(
            (
                counter(last, OPERATOR_HOLDS),
                counter(last, OPERATOR_RESUMES),
                counter(last, OPERATOR_RESETS)
            ),
            (1, 1, 0),
            "{name}: operator commands acted on"
        );
    }

    let formation = checks::formation(&run, &scenario);
    assert!(
        formation.violation.is_none(),
        "formation error left its bound: {}",
        formation.violation.unwrap()
    );
    let goal = checks::goal_time(
        &run,
        &scenario,
        scenario.spec.planner.options.goal_tolerance,
    )
    .expect("goal reached");
    assert!((90.0..130.0).contains(&goal), "exp1 goal at t = {goal} s");
    eprintln!(
        "hold at t = {t_before:.2} s; goal at t = {goal:.3} s; formation min margin {:.4}; wall {:.1} s",
        formation.min_margin,
        finished.elapsed.as_secs_f64()
    );
}

/// The processes of launch/exp1.ron.
const MODULES: [&str; 4] = ["kinematics", "planner", "joint-resolution", "sim-arm"];

/// The last MODULE_STATUS of process `name` in the log.
fn last_module_status<'a>(run: &'a RunLog, name: &str) -> &'a ModuleStatus {
    run.module_status
        .iter()
        .rfind(|m| m.name == name)
        .unwrap_or_else(|| panic!("a MODULE_STATUS of {name}"))
}

/// A MODULE_STATUS counter, 0 when absent (the runtime adds a counter at its first count).
fn counter(s: &ModuleStatus, name: &str) -> i64 {
    s.counter_name
        .iter()
        .position(|n| n == name)
        .map_or(0, |i| s.counter_value[i])
}

/// Process `name`'s `held` flag each time it changed in its MODULE_STATUS (first status:
/// not held).
fn held_changes(run: &RunLog, name: &str) -> Vec<bool> {
    let mut changes = Vec::new();
    let mut held = false;
    for m in run.module_status.iter().filter(|m| m.name == name) {
        if m.held != held {
            held = m.held;
            changes.push(held);
        }
    }
    changes
}

/// The operator commands recorded (STACK_CONTROL other than the launcher's final stop):
/// copies per command id.
fn operator_copies(log: &Path) -> BTreeMap<i64, usize> {
    let mut copies = BTreeMap::new();
    for ev in lcm::LogReader::open(log).unwrap() {
        if ev.channel == "STACK_CONTROL" {
            let c = StackControl::decode(&ev.data).expect("a STACK_CONTROL");
            if c.command != StackControl::COMMAND_STOP {
                *copies.entry(c.command_id).or_default() += 1;
            }
        }
    }
    copies
}

#[test]
fn one_reset_is_one_new_run_of_every_module() {
    let dir = tempfile::tempdir().unwrap();
    let log = recorded_log(dir.path());
    let url = unique_lcm_url();
    let bus = Bus::new(&url, true, false);
    let mut launch = launch_exp1(&url, dir.path(), &[]);
    bus.wait_for(
        &mut launch,
        "planner time 20 s",
        Duration::from_secs(60),
        |h| h.planner_t >= 20.0,
    );
    operator("reset", &url, "operations test reset");
    let finished = launch.wait(Duration::from_secs(120));
    assert_eq!(
        finished.code,
        Some(0),
        "the new run reaches its goal\n{}",
        finished.output()
    );
    let run = RunLog::read(&log).unwrap();
    let copies = operator_copies(&log);
    assert!(
        copies.len() == 1 && copies.values().all(|n| *n >= 2),
        "one reset, sent in copies: {copies:?}"
    );
    for name in MODULES {
        let last = last_module_status(&run, name);
        assert_eq!(counter(last, OPERATOR_RESETS), 1, "{name}: resets acted on");
    }
    // What the runs themselves show: the planner's run number goes 0 → 1 once and its time
    // starts again; sim-arm starts a new run once per arm: its simulated time (utime) starts
    // again from 0 (its seq goes on: an old seq stays bound to the old positions).
    let mut runs: Vec<i32> = run.planner.iter().map(|p| p.run).collect();
    runs.dedup();
    assert_eq!(runs, vec![0, 1], "planner run numbers in order");
    let restarted_at = run.planner.iter().position(|p| p.run == 1).unwrap();
    assert!(
        run.planner[restarted_at].t < 1.0,
        "the new run's time starts again: t = {}",
        run.planner[restarted_at].t
    );
    for (arm, statuses) in &run.arm_status {
        let restarts = statuses
            .windows(2)
            .filter(|w| w[1].utime < w[0].utime)
            .collect::<Vec<_>>();
        assert_eq!(restarts.len(), 1, "{arm}: its time starts again once");
        let (before, new_run) = (&restarts[0][0], &restarts[0][1]);
        assert!(
            new_run.utime == 0 && new_run.seq > before.seq,
            "{arm}: the new run starts at utime 0 with a newer seq ({} after {})",
            new_run.seq,
            before.seq
        );
    }
    assert!(
        !run.planner[..restarted_at].iter().any(|p| p.goal_reached),
        "the first run was reset before its goal"
    );
    let goal = run.planner[restarted_at..]
        .iter()
        .find(|p| p.goal_reached)
        .expect("the new run reaches its goal");
    assert!(
        (90.0..130.0).contains(&goal.t),
        "the new run's goal at t = {} s",
        goal.t
    );
    eprintln!(
        "reset at t = {:.2} s ({} copies); the new run's goal at t = {:.3} s; wall {:.1} s",
        run.planner[restarted_at - 1].t,
        copies.values().sum::<usize>(),
        goal.t,
        finished.elapsed.as_secs_f64(),
    );
}

/// launch/exp1.ron with absolute config paths and, when given, `lcm_routes` putting each
/// link of the pipeline on a URL of its own (EE_STATE and EE_VELOCITY_COMMAND on one: joint-
/// resolution pairs them by seq, and order is kept per URL only).
fn exp1_with_routes(dir: &Path, routes: Option<[&str; 4]>) -> std::path::PathBuf {
    let root = repo_root();
    let mut text = std::fs::read_to_string(root.join("launch/exp1.ron"))
        .unwrap()
        .replace("\"../config/", &format!("\"{}/config/", root.display()));
    if let Some([arms, ee, commands, statuses]) = routes {
        let map = format!(
            "lcm_routes: {{\"LEFT_ARM_STATUS\": \"{arms}\", \"RIGHT_ARM_STATUS\": \"{arms}\", \
             \"EE_STATE\": \"{ee}\", \"EE_VELOCITY_COMMAND\": \"{ee}\", \
             \"LEFT_ARM_COMMAND\": \"{commands}\", \"RIGHT_ARM_COMMAND\": \"{commands}\", \
             \"PLANNER_STATUS\": \"{statuses}\", \"RESOLUTION_STATUS\": \"{statuses}\"}},\n    mode:"
        );
        text = text.replacen("mode:", &map, 1);
    }
    let path = dir.join(if routes.is_some() {
        "routed.ron"
    } else {
        "plain.ron"
    });
    std::fs::write(&path, text).unwrap();
    path
}

fn record_lockstep(launch: &Path, dir: &Path, url: &str) -> (RunLog, Finished) {
    let log = dir.join(format!(
        "{}.lcmlog",
        launch.file_stem().unwrap().to_str().unwrap()
    ));
    let finished = dualarm(
        &[
            "launch",
            launch.to_str().unwrap(),
            "--lcm-url",
            url,
            "--record",
            log.to_str().unwrap(),
            "--quiet",
            "--log-dir",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    assert_eq!(
        finished.code,
        Some(0),
        "{}\n{}",
        launch.display(),
        finished.output()
    );
    (RunLog::read(&log).unwrap(), finished)
}

#[test]
fn per_link_routes_change_the_transport_only() {
    let dir = tempfile::tempdir().unwrap();
    let urls: Vec<String> = (0..5).map(|_| unique_lcm_url()).collect();
    let plain = exp1_with_routes(dir.path(), None);
    let routed = exp1_with_routes(dir.path(), Some([&urls[1], &urls[2], &urls[3], &urls[4]]));
    let (a, _) = record_lockstep(&plain, dir.path(), &urls[0]);
    // What the launch URL carries during the routed run: the control plane only.
    let stop = Arc::new(AtomicBool::new(false));
    let listener = {
        let (url, stop) = (urls[0].clone(), stop.clone());
        std::thread::spawn(move || {
            let lcm = Lcm::new(Some(&url)).unwrap();
            let heard = Rc::new(RefCell::new(BTreeMap::<String, usize>::new()));
            let h = heard.clone();
            let sub = lcm
                .subscribe_raw(".*", move |m| {
                    *h.borrow_mut().entry(m.channel.to_string()).or_default() += 1
                })
                .unwrap();
            sub.set_queue_capacity(0).unwrap();
            while !stop.load(Ordering::Relaxed) {
                lcm.handle_timeout(Duration::from_millis(20)).unwrap();
            }
            drop(sub);
            heard.take()
        })
    };
    let (b, finished) = record_lockstep(&routed, dir.path(), &urls[0]);
    stop.store(true, Ordering::Relaxed);
    let on_launch_url = listener.join().unwrap();
    assert!(
        on_launch_url.get("MODULE_STATUS").is_some_and(|n| *n > 0),
        "the listener hears the launch URL: {on_launch_url:?}"
    );
    let routed_names = [
        "LEFT_ARM_STATUS",
        "RIGHT_ARM_STATUS",
        "EE_STATE",
        "EE_VELOCITY_COMMAND",
        "LEFT_ARM_COMMAND",
        "RIGHT_ARM_COMMAND",
        "PLANNER_STATUS",
        "RESOLUTION_STATUS",
    ];
    let routed_heard: Vec<&String> = on_launch_url
        .keys()
        .filter(|c| routed_names.contains(&c.as_str()))
        .collect();
    assert!(
        routed_heard.is_empty(),
        "routed channels on the launch URL: {routed_heard:?}"
    );
    assert!(
        finished
            .output()
            .contains("lcm_routes: 8 channels on 4 URLs"),
        "{}",
        finished.output()
    );
    // Every command found its state: no lockstep retry (order across URLs is not kept).
    assert!(
        finished.output().contains("lockstep retries 0"),
        "{}",
        finished.output()
    );
    // The launcher heard the goal (PLANNER_STATUS on its own URL) and the recorder every link.
    assert!(
        finished.output().contains("goal reached"),
        "{}",
        finished.output()
    );
    assert!(b.ee_command.len() > 5000 && b.resolution.len() > 5000 && b.planner.len() > 5000);
    assert_eq!(b.decode_errors, 0);
    // The same control: arm positions and commanded velocities seq by seq.
    for arm in ["left_arm", "right_arm"] {
        // The first message of each seq (the stop at the end re-publishes, with zeros).
        let by_seq = |run: &RunLog| -> BTreeMap<i64, Vec<f64>> {
            let mut m = BTreeMap::new();
            for s in &run.arm_status[arm] {
                m.entry(s.seq).or_insert_with(|| s.position.clone());
            }
            m
        };
        let (pa, pb) = (by_seq(&a), by_seq(&b));
        let common: Vec<&i64> = pa.keys().filter(|s| pb.contains_key(s)).collect();
        assert!(common.len() > 5000, "{arm}: {} common seqs", common.len());
        for seq in common {
            assert_eq!(pa[seq], pb[seq], "{arm} position at seq {seq}");
        }
        let commands = |run: &RunLog| -> BTreeMap<i64, Vec<f64>> {
            let mut m = BTreeMap::new();
            for c in &run.arm_command[arm] {
                m.entry(c.arm_seq).or_insert_with(|| c.velocity.clone());
            }
            m
        };
        let (ca, cb) = (commands(&a), commands(&b));
        for (seq, v) in &ca {
            if let Some(w) = cb.get(seq) {
                assert_eq!(v, w, "{arm} command answering seq {seq}");
            }
        }
    }
    let scenario = b.scenario().unwrap();
    assert!(checks::formation(&b, &scenario).violation.is_none());
}
