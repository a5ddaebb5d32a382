//! The arm-io module in real time (manual clock) on the simulated bus, what only the CAN driver
//! does: the start guard, the FSTEP dead-man and zeros on the bus, module faults and their reset,
//! the approach move, and the refusals of the SocketCAN bus where it cannot work (the contract's
//! properties are in tests/contract.rs, module_kit::arm_contract). Memq harness.

mod common;

use std::time::Duration;

use common::*;
use dualarm_arm_io::config::{BusKind, SimStart};
use dualarm_arm_io::process::counters;
use dualarm_arm_io::protocol::{IdRole, Motion, ParamValue, Reply, Request, StateWord};
use lcmtypes::dualarm::{ArmCommand, ArmStatus, StackControl};
use module_kit::{Harness, RunMode, State};

const GUARD: Duration = Duration::from_millis(500);

/// A real-time rig past its start guard, with the statuses so far dropped.
fn running() -> Rig {
    let mut r = Rig::realtime();
    r.advance(GUARD + PERIOD);
    r.take(0);
    r.take(1);
    r
}

/// Both arms' commands answering the latest status.
fn command_both(r: &mut Rig, left: &[f64], right: &[f64]) {
    let seq = r.h.module().seq();
    r.send(0, seq, left);
    r.send(1, seq, right);
    assert!(r.h.step().is_none());
}

#[test]
fn commands_during_the_start_guard_are_ignored_and_then_move_the_arm() {
    let mut r = Rig::realtime();
    r.advance(PERIOD);
    command_both(&mut r, &v24(0.2, 0.2), &v24(0.2, 0.2));
    assert_eq!(r.counter(counters::GUARD_IGNORED), 2);
    r.advance(PERIOD * 20);
    let s = r.take(0);
    assert!(
        s.iter()
            .all(|s| has(s, ArmStatus::FLAG_WAITING_FIRST_COMMAND))
    );
    assert_close(&s[19].position, &q0()[0], 1e-6, "held during the guard");

    r.advance(GUARD);
    command_both(&mut r, &v24(0.2, -0.2), &v24(0.2, -0.2));
    r.advance(PERIOD * 50);
    let s = r.last(0);
    assert!(!has(&s, ArmStatus::FLAG_WAITING_FIRST_COMMAND));
    assert!(
        has(&s, ArmStatus::FLAG_WATCHDOG),
        "one command, 0.5 s ago: stale"
    );
    let moved = s.position[1] - q0()[0][1];
    // At most 0.1 s of commanded motion (the command timeout) plus one FSTEP horizon.
    assert!(moved > 0.2 * 0.08 && moved < 0.2 * 0.22, "{moved}");
    assert_eq!(r.bad_inputs(), 0);
}

#[test]
fn a_stale_command_stops_the_arm() {
    let mut r = running();
    for _ in 0..30 {
        command_both(&mut r, &v24(0.3, 0.0), &v24(0.3, 0.0));
        r.advance(PERIOD);
    }
    let moving = r.last(0);
    r.take(0);
    assert!(!has(&moving, ArmStatus::FLAG_WATCHDOG));
    assert!(moving.velocity[1] > 0.2, "{}", moving.velocity[1]);
    // The commands stop.
    r.advance(Duration::from_millis(300));
    let stopped = r.take(0);
    let tripped = stopped
        .iter()
        .position(|s| has(s, ArmStatus::FLAG_WATCHDOG))
        .expect("the watchdog trips");
    assert!(
        (9..=11).contains(&tripped),
        "after the 100 ms command timeout: {tripped}"
    );
    assert_eq!(r.h.context().counters().watchdog_trips, 2, "once per arm");
    let p = r.module_position(0, 2);
    r.advance(Duration::from_millis(200));
    assert!((r.module_position(0, 2) - p).abs() < 1e-9, "stands");
    assert_eq!(r.last(0).commanded_velocity, vec![0.0; 7]);
}

#[test]
fn a_safety_zero_stops_at_once_whatever_seq_it_carries() {
    let mut r = running();
    for _ in 0..20 {
        command_both(&mut r, &v24(0.3, 0.0), &v24(0.3, 0.0));
        r.advance(PERIOD);
    }
    let mut zero = command("left_arm", -1, &[0.0; 7]);
    zero.flags = ArmCommand::FLAG_SAFE_ZERO;
    r.send_command(0, &zero);
    r.h.step();
    assert_eq!(r.counter(counters::SAFE_ZEROS), 1);
    r.advance(PERIOD);
    assert_eq!(r.last(0).commanded_velocity, vec![0.0; 7]);
    assert!(
        r.last(1).commanded_velocity[1] > 0.0,
        "the other arm is not affected"
    );
    // The FSTEP to where the module is stops it within the reply's staleness (one period).
    r.advance(PERIOD);
    let p = r.module_position(0, 2);
    r.advance(PERIOD * 5);
    assert!((r.module_position(0, 2) - p).abs() < 0.3 * 0.011, "stopped");
}

#[test]
fn hold_sends_zeros_whatever_the_commands_until_resume() {
    let mut r = running();
    command_both(&mut r, &v24(0.3, 0.0), &v24(0.3, 0.0));
    r.h.control(StackControl::COMMAND_HOLD, "", "test");
    r.h.step();
    for _ in 0..10 {
        command_both(&mut r, &v24(0.3, 0.0), &v24(0.3, 0.0));
        r.advance(PERIOD);
    }
    let s = r.last(0);
    assert!(has(&s, ArmStatus::FLAG_HELD));
    assert_eq!(s.commanded_velocity, vec![0.0; 7]);
    assert!(
        !has(&s, ArmStatus::FLAG_WATCHDOG),
        "a hold is not a stale command"
    );
    r.h.control(StackControl::COMMAND_RESUME, "", "test");
    r.h.step();
    command_both(&mut r, &v24(0.3, 0.0), &v24(0.3, 0.0));
    r.advance(PERIOD);
    assert_eq!(r.last(0).commanded_velocity[1], 0.3);
}

#[test]
fn a_module_fault_halts_both_arms_and_statuses_go_on_until_reset() {
    let mut r = running();
    for _ in 0..5 {
        command_both(&mut r, &v24(0.2, 0.2), &v24(0.2, 0.2));
        r.advance(PERIOD);
    }
    r.h.module_mut()
        .sim_chain_mut(1)
        .unwrap()
        .module_mut(2)
        .unwrap()
        .inject_error(StateWord::MOTOR_TEMPERATURE);
    command_both(&mut r, &v24(0.2, 0.2), &v24(0.2, 0.2));
    r.advance(PERIOD);
    assert_eq!(r.h.state(), State::Faulted);
    r.take(0);
    r.advance(PERIOD * 10);
    let s = r.take(0);
    assert_eq!(s.len(), 10, "statuses every tick while faulted");
    assert!(s.iter().all(|s| has(s, ArmStatus::FLAG_FAULT)));
    assert!(
        s[0].fault.contains("right_arm") && s[0].fault.contains("module 2"),
        "{}",
        s[0].fault
    );
    let left = r.h.module().sim_chain(0).unwrap();
    assert!(
        left.modules()
            .iter()
            .all(|m| m.state().contains(StateWord::HALTED))
    );
    // A motor-temperature error survives a module reset: the reset fails and says so.
    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    assert_eq!(r.h.state(), State::Faulted);
    assert!(
        r.h.context().fault().unwrap().contains("reset failed"),
        "{:?}",
        r.h.context().fault()
    );
    let chain = r.h.module().sim_chain(1).unwrap();
    assert!(
        chain
            .modules()
            .iter()
            .all(|m| m.state().contains(StateWord::HALTED))
    );
}

#[test]
fn reset_after_a_fault_waits_for_new_commands_after_the_guard() {
    let mut r = running();
    command_both(&mut r, &v24(0.2, 0.2), &v24(0.2, 0.2));
    r.advance(PERIOD);
    r.h.module_mut()
        .sim_chain_mut(0)
        .unwrap()
        .module_mut(4)
        .unwrap()
        .set_garbled(true);
    r.advance(PERIOD);
    assert_eq!(r.h.state(), State::Faulted);
    r.h.module_mut()
        .sim_chain_mut(0)
        .unwrap()
        .module_mut(4)
        .unwrap()
        .set_garbled(false);
    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    assert_eq!(r.h.state(), State::Running);
    r.advance(PERIOD);
    let s = r.last(0);
    assert!(!has(&s, ArmStatus::FLAG_FAULT));
    assert!(has(&s, ArmStatus::FLAG_WAITING_FIRST_COMMAND));
    command_both(&mut r, &v24(0.2, 0.2), &v24(0.2, 0.2));
    assert_eq!(
        r.counter(counters::GUARD_IGNORED),
        2,
        "the guard applies after a reset"
    );
    r.advance(GUARD);
    let p = r.module_position(0, 2);
    for _ in 0..10 {
        command_both(&mut r, &v24(0.2, 0.2), &v24(0.2, 0.2));
        r.advance(PERIOD);
    }
    assert!(r.module_position(0, 2) > p + 0.01);
}

// --- the approach move ---

#[test]
fn arms_away_from_the_initial_joints_refuse_to_run_without_the_approach() {
    let err = Rig::try_new(RunMode::Lockstep, |a| a.sim.start = SimStart::Home, &[])
        .err()
        .expect("refused");
    let text = format!("{err:#}");
    assert!(
        text.contains("not at the scenario's initial joints"),
        "{text}"
    );
    assert!(
        text.contains("--approach") && text.contains("--approach-confirmed"),
        "{text}"
    );
    assert!(text.contains("NOT COLLISION-CHECKED"), "{text}");
}

/// Module positions over time from the replies in a candump log: (time s, module, rad).
fn reply_positions(log: &[dualarm_arm_io::candump::Record], iface: &str) -> Vec<(f64, u8, f64)> {
    log.iter()
        .filter(|r| r.iface == iface)
        .filter_map(|r| match Reply::from_frame(&r.frame) {
            Ok(Reply::Motion {
                module, position, ..
            }) => Some((r.time.as_secs_f64(), module.get(), f64::from(position))),
            _ => None,
        })
        .collect()
}

#[test]
fn the_approach_moves_every_joint_slowly_to_the_initial_joints_then_runs() {
    let mut r = Rig::try_new(
        RunMode::Lockstep,
        |a| {
            a.sim.start = SimStart::Home;
            a.approach_confirmed = true;
        },
        &[],
    )
    .expect("starts with the approach");
    assert_eq!(
        r.h.module().seq(),
        0,
        "no status during the approach: status 0 is the first"
    );
    assert!(!r.h.module().approaching());
    r.advance(RETRY);
    for arm in 0..2 {
        let s = r.last(arm);
        assert_eq!((s.seq, s.utime), (0, 0));
        assert_close(&s.position, &q0()[arm], 0.25 * DEG, "at the initial joints");
        // Braked joints halted again, brakes on; the actuated ones hold.
        let chain = r.h.module().sim_chain(arm).unwrap();
        for m in chain.modules() {
            let braked = ![2, 4].contains(&m.id().get());
            assert_eq!(
                m.state().contains(StateWord::BRAKE_ACTIVE),
                braked,
                "module {}",
                m.id()
            );
            assert!(!m.state().contains(StateWord::ERROR));
        }
    }
    r.h.terminate();
    let log = r.candump();
    for iface in ["can0", "can1"] {
        // During the approach every module was limited to 5 deg/s, and moved at most that fast.
        let limit = Request::SetParam(
            dualarm_arm_io::ModuleId::new(1).unwrap(),
            ParamValue::MaxVelocity((5.0 * DEG) as f32),
        )
        .to_frame()
        .to_string();
        assert!(
            log.iter()
                .any(|r| r.iface == iface && r.frame.to_string() == limit)
        );
        let positions = reply_positions(&log, iface);
        let module1: Vec<(f64, f64)> = positions
            .iter()
            .filter(|(_, m, _)| *m == 1)
            .map(|(t, _, p)| (*t, *p))
            .collect();
        assert!(
            module1.len() > 1000,
            "{iface}: module 1 (braked in the run) moved: {}",
            module1.len()
        );
        let fastest = module1
            .windows(2)
            .filter(|w| w[1].0 > w[0].0)
            .map(|w| ((w[1].1 - w[0].1) / (w[1].0 - w[0].0)).abs())
            .fold(0.0, f64::max);
        assert!(
            fastest <= 5.0 * DEG * 1.001,
            "{iface}: {} deg/s",
            fastest / DEG
        );
        assert!(
            fastest > 4.0 * DEG,
            "{iface}: peaked at {} deg/s",
            fastest / DEG
        );
        // 90 deg at 5 deg/s peak on a cosine profile: about 28 s.
        let duration = module1.last().unwrap().0 - module1[0].0;
        assert!((28.0..33.0).contains(&duration), "{iface}: {duration} s");
        // In the run, the braked modules get no motion command any more.
        let last_motion_1 = log
            .iter()
            .filter(|r| r.iface == iface)
            .rfind(|r| matches!(Request::from_frame(&r.frame), Ok(Request::Motion(m, Motion::Step { .. })) if m.get() == 1))
            .unwrap()
            .time;
        let run_start = log
            .iter()
            .filter(|r| r.iface == iface)
            .filter(|r| r.frame.standard_data_id().and_then(IdRole::of) == Some(IdRole::Broadcast))
            .map(|r| r.time)
            .nth(1)
            .expect("the halt that ends the approach");
        assert!(last_motion_1 <= run_start, "{iface}");
    }
}

#[test]
fn approach_only_exits_after_the_move_with_the_arms_halted() {
    let mut r = Rig::try_new(
        RunMode::Lockstep,
        |a| {
            a.sim.start = SimStart::Home;
            a.approach_confirmed = true;
            a.approach_only = true;
        },
        &[],
    )
    .expect("starts");
    let exit = r.h.advance(RETRY).expect("stops by itself");
    assert_eq!(exit.code, 0);
    assert!(exit.reason.contains("approach done"), "{}", exit.reason);
    assert!(r.take(0).is_empty(), "no status: there is no run");
    for arm in 0..2 {
        let chain = r.h.module().sim_chain(arm).unwrap();
        for (m, q) in chain.modules().iter().zip(&q0()[arm]) {
            assert!(
                m.state()
                    .contains(StateWord::HALTED | StateWord::BRAKE_ACTIVE)
            );
            let sign = if m.id().get() == 2 { 1.0 } else { -1.0 };
            assert!(
                (sign * m.position() - q).abs() < 0.25 * DEG,
                "module {}",
                m.id()
            );
        }
    }
}

#[test]
fn the_approach_in_real_time_publishes_nothing_until_it_arrived() {
    let mut r = Rig::try_starting(
        RunMode::Realtime,
        |a| {
            a.sim.start = SimStart::Home;
            a.approach_confirmed = true;
        },
        &[],
    )
    .expect("starts");
    assert!(r.h.module().approaching(), "start-up done, moving");
    let mut ticks = 0;
    while r.h.module().approaching() {
        r.advance(PERIOD);
        ticks += 1;
        assert!(ticks < 5000, "approach never ended");
        if r.h.module().approaching() {
            assert_eq!(r.h.state(), State::Starting, "no run during the approach");
        }
    }
    // About 28 s of ticks, and not one status.
    assert!((2800..3300).contains(&ticks), "{ticks}");
    assert!(r.take(0).is_empty() && r.take(1).is_empty());
    assert_eq!(
        r.h.state(),
        State::Running,
        "the run begins at the initial joints"
    );
    r.advance(PERIOD);
    let s = r.last(0);
    assert_eq!(s.seq, 0);
    assert_close(
        &s.position,
        &q0()[0],
        0.25 * DEG,
        "the run starts at the initial joints",
    );
}

#[test]
fn approach_only_needs_an_approach_flag() {
    let err = Rig::try_new(RunMode::Lockstep, |a| a.approach_only = true, &[])
        .err()
        .unwrap();
    assert!(
        format!("{err:#}").contains("--approach-only needs"),
        "{err:#}"
    );
}

// --- SocketCAN where there is none ---

#[test]
fn socketcan_is_refused_in_lockstep_and_fails_to_open_a_missing_interface() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = sim_args(dir.path());
    args.bus = BusKind::Socketcan;
    let s = setup(dir.path(), &[], &args);
    let err = Harness::<dualarm_arm_io::ArmIo>::with_mode(s, "arm-io", RunMode::Lockstep)
        .err()
        .unwrap();
    assert!(format!("{err:#}").contains("--mode realtime"), "{err:#}");
    // This machine has no SocketCAN (and no such interface anyway).
    let s = setup(
        dir.path(),
        &[("interface: \"can0\"", "interface: \"nosuchcan7\"")],
        &args,
    );
    let err = Harness::<dualarm_arm_io::ArmIo>::with_mode(s, "arm-io", RunMode::Realtime)
        .err()
        .unwrap();
    let text = format!("{err:#}");
    assert!(
        text.contains("left_arm") && text.contains("nosuchcan7"),
        "{text}"
    );
}
