//! Real time: a fixed-rate ticker, the elapsed monotonic time integrated with the latest
//! command, the command watchdog. Memq harness, manual clock: the "real" time is the test's.

mod common;

use std::time::Duration;

use common::*;
use dualarm_sim_arm::counters;
use lcmtypes::dualarm::{ArmStatus, StackControl};
use module_kit::State;

/// dumbo-exp1: 100 Hz; its config's command timeout is 0.1 s.
const PERIOD: Duration = Duration::from_millis(10);
const T: f64 = 0.01;
const TIMEOUT: f64 = 0.1;

const VL: [f64; 7] = [0.0, 0.2, 0.0, -0.1, 0.0, 0.0, 0.0];
const VR: [f64; 7] = [0.0, -0.2, 0.0, 0.1, 0.0, 0.0, 0.0];

fn dumbo() -> Rig {
    Rig::realtime(load(&config_file("dumbo-exp1")))
}

/// One period; returns each arm's one status of that tick.
fn tick(r: &mut Rig) -> [ArmStatus; 2] {
    r.advance(PERIOD);
    let (mut l, mut rt) = (r.take(0), r.take(1));
    assert_eq!((l.len(), rt.len()), (1, 1), "one status per arm per tick");
    [l.remove(0), rt.remove(0)]
}

fn moved(q: &[f64], v: &[f64], dt: f64) -> Vec<f64> {
    q.iter().zip(v).map(|(q, v)| q + v * dt).collect()
}

#[test]
fn ticks_at_the_scenario_rate_and_stands_until_the_first_command() {
    let mut r = dumbo();
    let q0 = r.h.module().position(0).to_vec();
    r.advance(PERIOD - Duration::from_micros(1));
    assert!(r.take(0).is_empty(), "no tick before one period");
    let first = {
        r.advance(Duration::from_micros(1));
        assert_eq!(r.take(1).len(), 1);
        r.take(0).remove(0)
    };
    assert_eq!(first.seq, 1);
    assert_eq!(first.mode, ArmStatus::MODE_REALTIME);
    let mut last = first.clone();
    for k in 2..=20 {
        let [l, rt] = tick(&mut r);
        assert_eq!((l.seq, rt.seq), (k, k), "one seq for both arms");
        assert_eq!(l.utime, rt.utime);
        assert_eq!(
            l.utime - last.utime,
            10_000,
            "utime: the monotonic clock in µs"
        );
        assert_eq!(l.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
        assert_eq!(l.position, q0, "standing");
        assert_eq!(l.velocity, vec![0.0; 7]);
        assert_eq!((l.command_seq, l.command_age), (-1, -1.0));
        last = l;
    }
    assert_eq!(last.utime - first.utime, 19 * 10_000);
    assert_eq!(
        r.h.context().counters().watchdog_trips,
        0,
        "never fed: no trip"
    );
}

#[test]
fn each_tick_integrates_the_latest_command_over_the_elapsed_time() {
    let mut r = dumbo();
    let [l0, r0] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    r.send(1, r0.seq, &VR);
    let mut q = [l0.position.clone(), r0.position.clone()];
    for n in 1..=5 {
        let [l, rt] = tick(&mut r);
        assert_eq!(l.flags, 0);
        assert_eq!(l.velocity, VL.to_vec());
        assert_eq!(l.commanded_velocity, VL.to_vec());
        assert_eq!(l.command_seq, l0.seq);
        assert!(
            (l.command_age - n as f64 * T).abs() < 1e-12,
            "{}",
            l.command_age
        );
        assert_close(
            &l.position,
            &moved(&l0.position, &VL, n as f64 * T),
            1e-15,
            "left",
        );
        assert_close(
            &rt.position,
            &moved(&r0.position, &VR, n as f64 * T),
            1e-15,
            "right",
        );
        q = [l.position, rt.position];
    }
    // A newer command replaces the old one at the next tick.
    let newer = [0.0, -0.3, 0.0, 0.3, 0.0, 0.0, 0.0];
    r.send(0, l0.seq + 3, &newer);
    let [l, rt] = tick(&mut r);
    assert_eq!(
        (l.velocity.clone(), l.command_seq),
        (newer.to_vec(), l0.seq + 3)
    );
    assert_close(
        &l.position,
        &moved(&q[0], &newer, T),
        1e-15,
        "newer command",
    );
    assert_close(
        &rt.position,
        &moved(&q[1], &VR, T),
        1e-15,
        "right keeps its command",
    );
    // An older one is stale.
    r.send(0, l0.seq + 1, &VL);
    let [l, _] = tick(&mut r);
    assert_eq!(l.velocity, newer.to_vec());
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    // One answering a status not yet published is bad input.
    r.send(0, l.seq + 5, &VL);
    let [l2, _] = tick(&mut r);
    assert_eq!(l2.velocity, newer.to_vec());
    assert_eq!(r.bad_inputs(), 1);
}

#[test]
fn a_late_tick_integrates_at_most_two_periods_and_counts_the_overrun() {
    let mut r = dumbo();
    let [l0, _] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    r.send(1, l0.seq, &VR);
    // The loop stalls for 5 periods.
    r.h.clock().advance(PERIOD * 5);
    assert!(r.h.step().is_none());
    let l = r.take(0);
    assert_eq!(l.len(), 1, "no burst of catch-up ticks");
    assert_eq!(l[0].seq, l0.seq + 1);
    assert_close(
        &l[0].position,
        &moved(&l0.position, &VL, 2.0 * T),
        1e-15,
        "bounded step",
    );
    assert_eq!(l[0].overruns, 4, "the skipped periods");
    assert_eq!(
        l[0].utime - l0.utime,
        50_000,
        "utime is the clock, not the step"
    );
}

#[test]
fn the_watchdog_stops_the_arm_at_its_first_tick_after_the_timeout() {
    let mut r = dumbo();
    let [l0, r0] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    r.send(1, r0.seq, &VR);
    // Ticks n = 1, 2, ... after the command; the first with n·T > timeout stops.
    let first_stopped = (TIMEOUT / T).floor() as usize + 1;
    let mut position = l0.position.clone();
    for n in 1..first_stopped {
        let [l, _] = tick(&mut r);
        assert_eq!(l.flags, 0, "tick {n}: fresh");
        assert_eq!(l.velocity, VL.to_vec());
        position = l.position;
    }
    assert_close(
        &position,
        &moved(&l0.position, &VL, (first_stopped - 1) as f64 * T),
        1e-14,
        "moved",
    );
    assert_eq!(r.h.context().counters().watchdog_trips, 0);
    let [l, rt] = tick(&mut r);
    for s in [&l, &rt] {
        assert_eq!(s.flags, ArmStatus::FLAG_WATCHDOG, "tick {first_stopped}");
        assert_eq!(s.velocity, vec![0.0; 7], "zeroed");
        assert!((s.command_age - first_stopped as f64 * T).abs() < 1e-12);
    }
    assert_eq!(l.position, position, "stopped where it was");
    assert_eq!(
        l.commanded_velocity,
        VL.to_vec(),
        "the last command is still reported"
    );
    assert_eq!(
        r.h.context().counters().watchdog_trips,
        2,
        "one trip per arm"
    );
    for _ in 0..20 {
        let [l, _] = tick(&mut r);
        assert_eq!(l.flags, ArmStatus::FLAG_WATCHDOG);
        assert_eq!(l.position, position);
    }
    assert_eq!(
        r.h.context().counters().watchdog_trips,
        2,
        "once per expiry"
    );
    r.advance(Duration::from_secs(1));
    let ms = r.module_status.last().expect("MODULE_STATUS");
    assert_eq!(ms.watchdog_trips, 2);

    // A new command: motion resumes at the next tick, the flag clears; only the right arm
    // is commanded, so the left stays stopped.
    r.take(0);
    r.take(1);
    let seq = r.h.module().seq();
    r.send(1, seq, &VR);
    let [l, rt] = tick(&mut r);
    assert_eq!((rt.flags, rt.velocity.clone()), (0, VR.to_vec()));
    assert_eq!(l.flags, ArmStatus::FLAG_WATCHDOG);
    // And it expires again, counted again.
    for _ in 0..first_stopped {
        tick(&mut r);
    }
    assert_eq!(r.h.context().counters().watchdog_trips, 3);
}

#[test]
fn non_finite_commands_are_refused_and_the_last_valid_one_ages() {
    let mut r = dumbo();
    let [l0, _] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    tick(&mut r);
    r.send(0, l0.seq + 1, &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let [l, _] = tick(&mut r);
    assert_eq!(l.flags, ArmStatus::FLAG_NON_FINITE_COMMAND);
    assert_eq!(l.velocity, VL.to_vec(), "the previous command goes on");
    assert_eq!(l.command_seq, l0.seq);
    assert!(
        (l.command_age - 2.0 * T).abs() < 1e-12,
        "aged from the last valid command"
    );
    assert!(l.position.iter().all(|x| x.is_finite()));
    assert_eq!(r.bad_inputs(), 1);
}

#[test]
fn hold_zeroes_motion_and_resume_continues() {
    let mut r = dumbo();
    let [l0, r0] = tick(&mut r);
    r.h.control(StackControl::COMMAND_HOLD, "", "");
    r.send(0, l0.seq, &VL);
    r.send(1, r0.seq, &VR);
    let mut seq = l0.seq;
    for _ in 0..3 {
        let [l, _] = tick(&mut r);
        seq += 1;
        assert_eq!(l.seq, seq, "ticks go on");
        assert_eq!(l.flags, ArmStatus::FLAG_HELD);
        assert_eq!(l.velocity, vec![0.0; 7]);
        assert_eq!(l.position, l0.position);
        assert_eq!(l.commanded_velocity, VL.to_vec(), "accepted, not applied");
    }
    r.h.control(StackControl::COMMAND_RESUME, "", "");
    r.send(0, seq, &VL);
    r.send(1, seq, &VR);
    let [l, _] = tick(&mut r);
    assert_eq!(l.flags, 0);
    assert_close(
        &l.position,
        &moved(&l0.position, &VL, T),
        1e-15,
        "one period of motion",
    );
}

#[test]
fn reset_goes_back_to_the_initial_joints_at_the_next_tick() {
    let mut r = dumbo();
    let [l0, r0] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    r.send(1, r0.seq, &VR);
    for _ in 0..5 {
        tick(&mut r);
    }
    r.h.control(StackControl::COMMAND_RESET, "", "");
    let [l, _] = tick(&mut r);
    assert_eq!(l.seq, l0.seq + 6, "seq goes on");
    assert_eq!(l.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_eq!(l.position, l0.position);
    assert_eq!((l.command_seq, l.command_age), (-1, -1.0));
    assert_eq!(r.counter(counters::RESETS), 1);
    assert_eq!(r.h.state(), State::Running);
    // A late answer to a status of the old run is stale; one to the new run is taken.
    r.send(0, l.seq - 1, &VL);
    let [s, _] = tick(&mut r);
    assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_eq!(s.position, l0.position);
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    r.send(0, l.seq, &VL);
    let [s, _] = tick(&mut r);
    assert_eq!(s.flags, 0);
    assert_close(
        &s.position,
        &moved(&l0.position, &VL, T),
        1e-15,
        "the new run moves",
    );
}

#[test]
fn stop_publishes_a_last_standing_status() {
    let mut r = dumbo();
    let [l0, r0] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    r.send(1, r0.seq, &VR);
    let [l1, _] = tick(&mut r);
    assert_eq!(l1.velocity, VL.to_vec());
    r.h.clock().advance(PERIOD / 2);
    let exit = r.h.terminate();
    assert_eq!(exit.code, 0);
    let last = r.take(0);
    assert_eq!(last.len(), 1);
    assert_eq!(last[0].seq, l1.seq + 1);
    assert_eq!(last[0].velocity, vec![0.0; 7]);
    assert_eq!(
        last[0].position, l1.position,
        "no motion after the last tick"
    );
    assert_eq!(last[0].utime - l1.utime, 5_000);
}

#[test]
fn a_safety_zero_stops_the_arm_at_once_whatever_seq_it_carries() {
    let mut r = dumbo();
    let [l0, r0] = tick(&mut r);
    r.send(0, l0.seq, &VL);
    r.send(1, r0.seq, &VR);
    let [moving, _] = tick(&mut r);
    assert!(moving.velocity.iter().any(|v| *v != 0.0), "moving");
    // joint-resolution without a usable state: zero, FLAG_SAFE_ZERO, arm_seq -1.
    let mut zero = common::command(ARMS[0], -1, &[0.0; 7]);
    zero.flags = lcmtypes::dualarm::ArmCommand::FLAG_SAFE_ZERO;
    r.h.publish("LEFT_ARM_COMMAND", &zero);
    let [l, rt] = tick(&mut r);
    assert_eq!(
        l.velocity,
        vec![0.0; 7],
        "left stopped on the next tick, long before the watchdog"
    );
    assert!(!has(&l, ArmStatus::FLAG_WATCHDOG));
    assert!(
        rt.velocity.iter().any(|v| *v != 0.0),
        "the other arm keeps its command"
    );
    assert_eq!(r.counter(counters::SAFE_ZEROS), 1);
    assert_eq!(r.bad_inputs(), 0, "a safety zero is not bad input");
}
