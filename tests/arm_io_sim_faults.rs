//! `--sim-fault` from a launch file (issue 16): `launch/robot-sim-bus.ron` in lockstep with each
//! kind of simulated fault (error, no-reply, garbled, bus-off, slow-reply beyond the reply
//! timeout) injected during the run, in one module of one arm or in every module:
//!
//! - with `Fault` in `exit_when` (as the launch file has it), one run per kind: every module of
//!   both arms halted in the candump log after the fault time and nothing moved after the halts,
//!   arm-io Faulted with the kind's cause (MODULE_STATUS, the arms' statuses, LAUNCH_STATUS, the
//!   summary), the launcher exits 1 naming arm-io;
//! - without `Fault` in `exit_when`, one run with the five kinds one after the other (a fault,
//!   `dualarm reset`, the next fault later in the run, ...): after each fault nothing moves (no
//!   motion frame after the halts, the statuses' positions constant) until the reset, whose
//!   start-up finds the joints where they stopped, and after the last reset the run reaches its
//!   goals;
//! - at 0 s, one run per kind: the start-up faults, every module of both arms halted, no status
//!   ever published, the launcher exits 1 naming arm-io.

use std::path::Path;
use std::time::Duration;

use dualarm_stack::checks;
use dualarm_stack::listen::Listener;
use dualarm_stack::log::{CanLine, RunLog, read_candump};
use dualarm_stack::run::{
    DerivedLaunch, Finished, candump_in, launch_recorded, operator, summary_in, unique_lcm_url,
};
use lcmtypes::dualarm::{ArmStatus, LaunchStatus, ModuleStatus, ProcessStatus};

const BUSES: [&str; 2] = ["can0", "can1"];
/// The longest FSTEP (1.5 periods at 100 Hz, docs/arm-io-can.md#stop-bound), s.
const D_MAX: f64 = 0.015;

/// One injected fault: the `--sim-fault` value, its time (s of arm-io's clock: simulated time in
/// lockstep) and what arm-io must give as its cause.
#[derive(Debug, Clone, Copy)]
struct Injected {
    flag: &'static str,
    at: f64,
    cause: &'static str,
}

/// The slow reply is 50 ms late: beyond the run's reply timeout (8 ms in
/// config/arm-io/dumbo-exp1.ron). During start-up (20 ms, 3 attempts) a reply 50 ms late still
/// answers the third attempt, so the start-up case is 100 ms late.
const DURING_RUN: [Injected; 5] = [
    Injected {
        flag: "error@5:right_arm:4",
        at: 5.0,
        cause: "arm `right_arm`: module 4 reports ShortState(ERROR)",
    },
    Injected {
        flag: "no-reply@5:left_arm:2",
        at: 5.0,
        cause: "arm `left_arm`: no reply from module 2",
    },
    Injected {
        flag: "garbled@5:right_arm:6",
        at: 5.0,
        cause: "arm `right_arm`: bad reply from module 6",
    },
    Injected {
        flag: "bus-off@5",
        at: 5.0,
        // Every bus goes off; the first arm's driver names it.
        cause: "arm `left_arm`: CAN bus off",
    },
    Injected {
        flag: "slow-reply=0.05@5:left_arm:7",
        at: 5.0,
        cause: "arm `left_arm`: no reply from module 7",
    },
];

const AT_START: [Injected; 5] = [
    Injected {
        flag: "error@0:left_arm:3",
        at: 0.0,
        cause: "arm `left_arm`: start-up failed: module 3 state word",
    },
    Injected {
        flag: "no-reply@0:right_arm:1",
        at: 0.0,
        cause: "arm `right_arm`: start-up failed: no reply from module 1",
    },
    Injected {
        flag: "garbled@0",
        at: 0.0,
        cause: "start-up failed: bad reply from module 1",
    },
    Injected {
        flag: "bus-off@0",
        at: 0.0,
        cause: "start-up failed: CAN bus off",
    },
    Injected {
        flag: "slow-reply=0.1@0:left_arm:5",
        at: 0.0,
        cause: "arm `left_arm`: start-up failed: no reply from module 5",
    },
];

/// The five kinds in one run without `Fault` in `exit_when`, each after the previous one's reset.
const ONE_AFTER_ANOTHER: [Injected; 5] = [
    Injected {
        flag: "error@10:left_arm:2",
        at: 10.0,
        cause: "arm `left_arm`: module 2 reports ShortState(ERROR)",
    },
    Injected {
        flag: "no-reply@25:right_arm:5",
        at: 25.0,
        cause: "arm `right_arm`: no reply from module 5",
    },
    Injected {
        flag: "garbled@40:left_arm:4",
        at: 40.0,
        cause: "arm `left_arm`: bad reply from module 4",
    },
    Injected {
        flag: "slow-reply=0.05@55:right_arm:2",
        at: 55.0,
        cause: "arm `right_arm`: no reply from module 2",
    },
    Injected {
        flag: "bus-off@70",
        at: 70.0,
        cause: "arm `left_arm`: CAN bus off",
    },
];

/// `launch/robot-sim-bus.ron` with the faults given to arm-io, `Fault` kept in `exit_when` or not.
fn fault_launch(dir: &Path, faults: &[Injected], exit_on_fault: bool) -> std::path::PathBuf {
    let mut args = Vec::new();
    for f in faults {
        args.extend(["--sim-fault", f.flag]);
    }
    let mut launch = DerivedLaunch::from_repo("launch/robot-sim-bus.ron").args("arm-io", &args);
    if !exit_on_fault {
        launch = launch.exit_when("GoalReached, SimTime(300.0), Duration(900.0)");
    }
    launch.write(dir, "faults")
}

fn run_to_end(dir: &Path, launch: &Path, deadline: Duration) -> Finished {
    launch_recorded(dir, launch, &unique_lcm_url(), &[]).wait(deadline)
}

fn bus<'a>(log: &'a [CanLine], iface: &str) -> Vec<&'a CanLine> {
    log.iter().filter(|l| l.iface == iface).collect()
}

/// From `lines[from..]`: the first halt-all at or after `at_us`, followed by every module's own
/// halt (1..=7); returns the index of the halt-all.
fn halted_after(lines: &[&CanLine], from: usize, at_us: u64, what: &str) -> usize {
    let start = (from..lines.len())
        .find(|&i| lines[i].time_us >= at_us && lines[i].halt() == Some(0))
        .unwrap_or_else(|| panic!("{what}: no halt-all at or after {at_us} µs"));
    let halted: Vec<u8> = lines[start..]
        .iter()
        .filter_map(|l| l.halt())
        .filter(|m| *m > 0)
        .take(7)
        .collect();
    let mut sorted = halted.clone();
    sorted.sort_unstable();
    assert_eq!(
        sorted,
        (1..=7).collect::<Vec<u8>>(),
        "{what}: every module halted after the halt-all, got {halted:?}"
    );
    // Halted at once: within the reply timeout, or the simulated bus-off's 100 ms restart.
    let t = lines[start].time_us;
    assert!(
        t <= at_us + 150_000,
        "{what}: halted at {t} µs, fault at {at_us} µs"
    );
    start
}

/// No motion frame in `lines[from..to]`.
fn nothing_moves(lines: &[&CanLine], from: usize, to: usize, what: &str) {
    if let Some(l) = lines[from..to].iter().find(|l| l.is_motion()) {
        panic!("{what}: a motion frame after the halts: {l:?}");
    }
}

fn arm_io_process(launch: &LaunchStatus) -> &ProcessStatus {
    launch
        .processes
        .iter()
        .find(|p| p.name == "arm-io")
        .expect("arm-io in LAUNCH_STATUS")
}

#[test]
fn each_simulated_fault_during_a_run_halts_the_chain_and_ends_the_launch_naming_arm_io() {
    let mut walls = Vec::new();
    for fault in DURING_RUN {
        let what = fault.flag;
        let dir = tempfile::tempdir().unwrap();
        let launch = fault_launch(dir.path(), &[fault], true);
        let finished = run_to_end(dir.path(), &launch, Duration::from_secs(120));
        walls.push(finished.elapsed.as_secs_f64());
        assert_eq!(finished.code, Some(1), "{what}\n{}", finished.output());
        let output = finished.output();
        let expected = format!("FAILED (exit 1): arm-io faulted: {}", fault.cause);
        assert!(output.contains(&expected), "{what}: `{expected}`\n{output}");
        let summary = summary_in(dir.path());
        assert!(
            summary
                .lines()
                .any(|l| l.trim_start().starts_with("stop reason")
                    && l.contains("arm-io faulted")
                    && l.contains(fault.cause)),
            "{what}: the summary's stop reason\n{summary}"
        );

        let run = RunLog::read(dir.path().join("run.lcmlog")).unwrap();
        assert_eq!(run.decode_errors, 0, "{what}");
        let faulted = run
            .module_status
            .iter()
            .find(|m| m.name == "arm-io" && m.state == ModuleStatus::STATE_FAULTED)
            .unwrap_or_else(|| panic!("{what}: no Faulted MODULE_STATUS of arm-io"));
        assert!(
            faulted.last_error.contains(fault.cause),
            "{what}: {}",
            faulted.last_error
        );
        let last = run.launch_status.last().expect("LAUNCH_STATUS");
        assert_eq!(last.state, LaunchStatus::STATE_FINISHED, "{what}");
        assert!(
            last.stop_reason.starts_with("arm-io faulted")
                && last.stop_reason.contains(fault.cause),
            "{what}: {}",
            last.stop_reason
        );
        // It stayed up, faulted, until the launcher stopped it.
        assert_eq!(arm_io_process(last).exit_code, 0, "{what}");
        for (arm, statuses) in &run.arm_status {
            let s = statuses.last().unwrap();
            assert!(
                s.flags & ArmStatus::FLAG_FAULT != 0 && s.fault.contains(fault.cause),
                "{what}: {arm}'s last status: flags {:#x}, fault {:?}",
                s.flags,
                s.fault
            );
            assert!(
                statuses.iter().any(|s| s.flags & ArmStatus::FLAG_FAULT == 0
                    && s.velocity.iter().any(|v| *v != 0.0)),
                "{what}: {arm} moved before the fault"
            );
        }

        let log = read_candump(candump_in(dir.path())).unwrap();
        let at_us = (fault.at * 1e6) as u64;
        for iface in BUSES {
            let lines = bus(&log, iface);
            let what = format!("{what}: {iface}");
            assert!(
                lines[..]
                    .iter()
                    .any(|l| l.is_motion() && l.time_us + 10_000 >= at_us),
                "{what}: moving until the fault"
            );
            let halt = halted_after(&lines, 0, at_us, &what);
            nothing_moves(&lines, halt, lines.len(), &what);
        }
    }
    eprintln!("one run per kind, wall {walls:.1?} s");
}

#[test]
fn a_simulated_fault_at_0_s_fails_the_start_up_with_every_module_halted() {
    let mut walls = Vec::new();
    for fault in AT_START {
        let what = fault.flag;
        let dir = tempfile::tempdir().unwrap();
        // Without `Fault` in exit_when: the start-up's failure ends arm-io either way.
        let launch = fault_launch(dir.path(), &[fault], false);
        let finished = run_to_end(dir.path(), &launch, Duration::from_secs(120));
        walls.push(finished.elapsed.as_secs_f64());
        assert_eq!(finished.code, Some(1), "{what}\n{}", finished.output());
        let output = finished.output();
        assert!(
            output.contains("FAILED (exit 1): required process arm-io died (exit code 1)")
                && output.contains(fault.cause),
            "{what}\n{output}"
        );
        let summary = summary_in(dir.path());
        let line = summary
            .lines()
            .find(|l| l.trim_start().starts_with("arm-io"))
            .unwrap_or_else(|| panic!("{what}: no arm-io line\n{summary}"));
        let fields: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(&fields[1..3], ["Failed", "1"], "{what}: {line}");
        assert!(line.contains(fault.cause), "{what}: {line}");

        let run = RunLog::read(dir.path().join("run.lcmlog")).unwrap();
        let last = run.launch_status.last().expect("LAUNCH_STATUS");
        let p = arm_io_process(last);
        assert_eq!(
            (p.state, p.exit_code),
            (ProcessStatus::STATE_FAILED, 1),
            "{what}: {p:?}"
        );
        let states: Vec<i8> = run
            .module_status
            .iter()
            .filter(|m| m.name == "arm-io")
            .map(|m| m.state)
            .collect();
        assert!(
            !states.contains(&ModuleStatus::STATE_RUNNING),
            "{what}: arm-io never ran: {states:?}"
        );
        assert!(
            run.arm_status.values().all(Vec::is_empty),
            "{what}: no arm status before a start-up succeeded"
        );

        let log = read_candump(candump_in(dir.path())).unwrap();
        for iface in BUSES {
            let lines = bus(&log, iface);
            let what = format!("{what}: {iface}");
            assert!(lines[0].is_identification(), "{what}: {:?}", lines[0]);
            let halt = halted_after(&lines, 0, 0, &what);
            nothing_moves(&lines, halt, lines.len(), &what);
        }
    }
    eprintln!("one run per kind, wall {walls:.1?} s");
}

#[test]
fn after_each_simulated_fault_nothing_moves_until_dualarm_reset_and_the_run_reaches_its_goals() {
    let dir = tempfile::tempdir().unwrap();
    let launch_file = fault_launch(dir.path(), &ONE_AFTER_ANOTHER, false);
    let url = unique_lcm_url();
    let listener = Listener::new(&url);
    let mut launch = launch_recorded(dir.path(), &launch_file, &url, &[]);
    let stack = listener.stack_id(&mut launch);
    for (i, fault) in ONE_AFTER_ANOTHER.iter().enumerate() {
        listener.wait_for(
            &mut launch,
            &format!("arm-io Faulted by {}", fault.flag),
            Duration::from_secs(60),
            |h| {
                h.modules.get("arm-io").is_some_and(|m| {
                    m.state == ModuleStatus::STATE_FAULTED && m.last_error.contains(fault.cause)
                })
            },
        );
        // Faulted, it stands (lockstep: its status again at 10 Hz) however long nobody resets.
        listener.dispatch_for(Duration::from_millis(300));
        assert_eq!(
            listener.heard().state("arm-io"),
            Some(ModuleStatus::STATE_FAULTED),
            "{}: still faulted without a reset",
            fault.flag
        );
        operator("reset", &url, stack, &format!("fault {i} cleared"));
    }
    let finished = launch.wait(Duration::from_secs(240));
    assert_eq!(
        finished.code,
        Some(0),
        "the run reaches its goals after the last reset\n{}",
        finished.output()
    );
    assert!(finished.output().contains("goal reached"));

    let run = RunLog::read(dir.path().join("run.lcmlog")).unwrap();
    assert_eq!(run.decode_errors, 0);
    let scenario = run.scenario().unwrap();
    let goal = checks::goal_time(
        &run,
        &scenario,
        scenario.spec.planner.options.goal_tolerance,
    )
    .expect("goals reached, from the recorded states");
    let last_module = run
        .module_status
        .iter()
        .rfind(|m| m.name == "arm-io")
        .unwrap();
    let resets = last_module
        .counter_name
        .iter()
        .position(|n| n == "resets")
        .map(|i| last_module.counter_value[i]);
    assert_eq!(resets, Some(5), "one reset per fault");
    for fault in ONE_AFTER_ANOTHER {
        assert!(
            run.module_status.iter().any(|m| m.name == "arm-io"
                && m.state == ModuleStatus::STATE_FAULTED
                && m.last_error.contains(fault.cause)),
            "{}: arm-io Faulted with its cause",
            fault.flag
        );
    }

    let v_max: std::collections::BTreeMap<String, Vec<f64>> = scenario
        .robot
        .arms()
        .iter()
        .map(|a| (a.name().to_lowercase(), a.limits().velocity_max().to_vec()))
        .collect();
    // The statuses: each fault a stretch of FLAG_FAULT statuses at one position, and the new
    // run after the reset starts where the joints stood.
    for (arm, statuses) in &run.arm_status {
        let mut episodes: Vec<(Vec<&ArmStatus>, Option<&ArmStatus>)> = Vec::new();
        let mut in_fault = false;
        for s in statuses {
            let faulted = s.flags & ArmStatus::FLAG_FAULT != 0;
            match (faulted, in_fault) {
                (true, false) => episodes.push((vec![s], None)),
                (true, true) => episodes.last_mut().unwrap().0.push(s),
                (false, true) => episodes.last_mut().unwrap().1 = Some(s),
                (false, false) => {}
            }
            in_fault = faulted;
        }
        assert_eq!(episodes.len(), 5, "{arm}: one faulted stretch per fault");
        for ((during, after), fault) in episodes.iter().zip(ONE_AFTER_ANOTHER) {
            let what = format!("{arm}, {}", fault.flag);
            assert!(
                during.len() >= 3,
                "{what}: {} faulted statuses",
                during.len()
            );
            assert!(
                during.iter().all(|s| s.fault.contains(fault.cause)),
                "{what}: {:?}",
                during[0].fault
            );
            let q = &during[0].position;
            for s in during {
                assert_eq!(&s.position, q, "{what}: seq {}: moved while faulted", s.seq);
            }
            // The reset's start-up reads the positions again: where the fault left them, but
            // for the last step of a joint whose reply was lost (at most one step at its limit).
            let after = after.unwrap_or_else(|| panic!("{what}: no status after the reset"));
            for (j, (a, b)) in after.position.iter().zip(q).enumerate() {
                let one_step = v_max[arm][j] * D_MAX;
                assert!(
                    (a - b).abs() <= one_step + 1e-6,
                    "{what}: joint {}: the reset found {a}, the fault left {b}",
                    j + 1
                );
            }
        }
    }

    // The bus: each fault's halts on both buses, no motion frame until the reset's start-up
    // (its first request identifies the arm again), which holds the joints until commanded.
    let log = read_candump(candump_in(dir.path())).unwrap();
    for iface in BUSES {
        let lines = bus(&log, iface);
        let mut from = 0;
        for fault in ONE_AFTER_ANOTHER {
            let what = format!("{iface}, {}", fault.flag);
            let at_us = (fault.at * 1e6) as u64;
            let halt = halted_after(&lines, from, at_us, &what);
            let restart = (halt..lines.len())
                .find(|&i| lines[i].is_identification())
                .unwrap_or_else(|| panic!("{what}: no start-up after the reset"));
            nothing_moves(&lines, halt, restart, &what);
            assert!(
                lines[restart..].iter().any(|l| l.is_motion()),
                "{what}: moving again after the reset"
            );
            from = restart;
        }
    }
    eprintln!(
        "five faults, five resets, goal at t = {goal:.3} s; wall {:.1} s",
        finished.elapsed.as_secs_f64()
    );
}
