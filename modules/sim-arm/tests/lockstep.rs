//! Lockstep: status k, the commands answering k, one step of exactly one period, status k + 1;
//! retries, faults, hold, reset, stop, determinism. Memq harness, manual clock.

mod common;

use std::time::Duration;

use common::*;
use dualarm_sim_arm::counters;
use lcmtypes::dualarm::{ArmCommand, ArmStatus, ModuleStatus, StackControl};
use module_kit::State;

/// thesis-sim: 5 kHz.
const T: f64 = 1.0 / 5000.0;
const T_US: i64 = 200;
/// The real configs' retry timeout.
const RETRY: Duration = Duration::from_millis(500);

fn thesis_q0() -> [Vec<f64>; 2] {
    [
        deg(&[90.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0]),
        deg(&[-90.0, 90.0, -90.0, -20.0, 0.0, 0.0, 0.0]),
    ]
}

fn dumbo_q0() -> [Vec<f64>; 2] {
    [
        deg(&[90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0]),
        deg(&[-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0]),
    ]
}

const VL: [f64; 7] = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6, -0.7];
const VR: [f64; 7] = [-1.5, 1.25, 0.0, 2.0, -3.0, 0.5, 0.05];

fn thesis() -> Rig {
    Rig::lockstep(load(&config_file("thesis-sim")))
}

#[test]
fn starts_at_the_scenarios_initial_joints_and_holds_until_a_command() {
    for (scenario, q0) in [
        ("thesis-sim", thesis_q0()),
        ("dumbo-exp1", dumbo_q0()),
        ("dumbo-exp2", dumbo_q0()),
    ] {
        let mut r = Rig::lockstep(load(&config_file(scenario)));
        for (arm, q0) in q0.iter().enumerate() {
            assert_close(r.h.module().position(arm), q0, 1e-15, scenario);
        }
        // Nothing is stepped or re-published before the retry timeout.
        r.advance(RETRY - Duration::from_millis(1));
        assert!(r.take(0).is_empty() && r.take(1).is_empty(), "{scenario}");
        r.advance(Duration::from_millis(1));
        for arm in 0..2 {
            let s = r.take(arm);
            assert_eq!(s.len(), 1, "{scenario}: one re-publication of status 0");
            let s = &s[0];
            assert_eq!(s.arm_name, ARMS[arm]);
            assert_eq!((s.seq, s.utime, s.retries), (0, 0, 1));
            assert_eq!(s.mode, ArmStatus::MODE_LOCKSTEP);
            assert_eq!(
                s.flags,
                ArmStatus::FLAG_WAITING_FIRST_COMMAND | ArmStatus::FLAG_RETRY,
                "{scenario}"
            );
            assert_eq!(s.num_joints, 7);
            assert_close(&s.position, &q0[arm], 1e-15, scenario);
            assert_eq!(s.velocity, vec![0.0; 7]);
            assert_eq!(s.commanded_velocity, vec![0.0; 7]);
            assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
            assert_eq!((s.limited_joints, s.overruns, s.bus_load), (0, 0, 0.0));
            assert_eq!(s.fault, "");
        }
        // Still waiting: positions never moved.
        r.advance(RETRY * 3);
        assert_eq!(r.h.module().seq(), 0);
        assert_close(r.h.module().position(0), &q0[0], 1e-15, scenario);
    }
}

#[test]
fn commands_for_seq_k_give_one_step_to_k_plus_1() {
    let mut r = thesis();
    let q0 = thesis_q0();
    r.answer(0, &VL, &VR);
    for (arm, v) in [(0, VL), (1, VR)] {
        let s = r.take(arm);
        assert_eq!(s.len(), 1, "exactly one status per step");
        let s = &s[0];
        assert_eq!((s.seq, s.utime, s.retries, s.flags), (1, T_US, 0, 0));
        let expected: Vec<f64> = q0[arm].iter().zip(v).map(|(q, v)| q + v * T).collect();
        assert_close(&s.position, &expected, 1e-15, "q1 = q0 + v T");
        assert_eq!(
            s.velocity,
            v.to_vec(),
            "applied as commanded (within limits)"
        );
        assert_eq!(s.commanded_velocity, v.to_vec());
        assert_eq!(s.command_seq, 0);
        assert_eq!(s.command_age, 0.0, "the manual clock has not moved");
    }
    // One arm's command is not enough.
    r.send(0, 1, &VL);
    r.h.step();
    assert!(r.take(0).is_empty() && r.take(1).is_empty());
    r.send(1, 1, &VR);
    r.h.step();
    let s = r.take(0);
    assert_eq!(s.len(), 1);
    assert_eq!((s[0].seq, s[0].utime, s[0].command_seq), (2, 2 * T_US, 1));
    assert_eq!(r.take(1).len(), 1);
}

#[test]
fn position_after_k_steps_is_the_analytic_one() {
    // Constant velocity on thesis-sim: q_k = q0 + k v T.
    let mut r = thesis();
    let q0 = thesis_q0();
    let steps = 2000;
    for k in 0..steps {
        r.answer(k, &VL, &VR);
        let (l, rt) = (r.take(0), r.take(1));
        assert_eq!((l.len(), rt.len()), (1, 1));
        assert_eq!(l[0].seq, k + 1);
        assert_eq!(l[0].utime, (k + 1) * T_US, "utime = seq · period, exactly");
        assert_eq!(
            (rt[0].seq, rt[0].utime),
            (l[0].seq, l[0].utime),
            "one seq for both arms"
        );
        if k + 1 == steps {
            for (arm, s, v) in [(0, &l[0], VL), (1, &rt[0], VR)] {
                let n = steps as f64;
                let expected: Vec<f64> =
                    q0[arm].iter().zip(v).map(|(q, v)| q + n * v * T).collect();
                assert_close(&s.position, &expected, 1e-12, "constant velocity");
            }
        }
    }

    // A ramp on dumbo's actuated joints: v_i = c·i, so q_k = q0 + c T k (k − 1) / 2.
    let mut r = Rig::lockstep(load(&config_file("dumbo-exp1")));
    let q0 = dumbo_q0();
    let (c, steps) = (0.001, 300i64);
    for i in 0..steps {
        let v = c * i as f64;
        let left = [0.0, v, 0.0, -v, 0.0, 0.0, 0.0];
        let right = [0.0, -v, 0.0, v, 0.0, 0.0, 0.0];
        r.answer(i, &left, &right);
    }
    let k = steps as f64;
    let dq = c * 0.01 * k * (k - 1.0) / 2.0;
    let l = r.last(0);
    let rt = r.last(1);
    assert_eq!(l.seq, steps);
    assert_eq!(l.utime, steps * 10_000);
    let mut el = q0[0].clone();
    el[1] += dq;
    el[3] -= dq;
    let mut er = q0[1].clone();
    er[1] -= dq;
    er[3] += dq;
    assert_close(&l.position, &el, 1e-12, "ramp, left");
    assert_close(&rt.position, &er, 1e-12, "ramp, right");
    assert_eq!(l.flags, 0, "20°/s never exceeded: c (k − 1) = 0.299 rad/s");
}

#[test]
fn a_command_for_another_seq_is_stale_not_an_error() {
    let mut r = thesis();
    r.answer(0, &VL, &VR);
    r.take(0);
    r.take(1);
    // Late answers to 0 and answers to a seq never published.
    r.answer(0, &VL, &VR);
    r.answer(5, &VL, &VR);
    assert!(r.take(0).is_empty() && r.take(1).is_empty(), "no step");
    assert_eq!(r.h.module().seq(), 1);
    assert_eq!(r.counter(counters::STALE_COMMANDS), 4);
    assert_eq!(r.bad_inputs(), 0);
    r.answer(1, &VL, &VR);
    assert_eq!(r.last(0).seq, 2);
}

#[test]
fn a_command_that_answers_no_status_is_never_stepped_with() {
    let mut r = thesis();
    r.answer(0, &VL, &VR);
    r.take(0);
    r.take(1);
    // arm_seq -1 without the safety-zero flag: bad input, on each arm's channel.
    r.send(0, -1, &VL);
    r.send(1, -1, &VR);
    r.h.step();
    assert_eq!(r.bad_inputs(), 2);
    // A safety zero that answers no status: a lockstep arm cannot step with it (stale).
    let mut zero = command(ARMS[0], -1, &[0.0; 7]);
    zero.flags = ArmCommand::FLAG_SAFE_ZERO;
    r.send_command(0, &zero);
    r.h.step();
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    assert_eq!(
        r.counter(counters::SAFE_ZEROS),
        0,
        "applied at once only in real time"
    );
    assert!(r.take(0).is_empty() && r.take(1).is_empty(), "no step");
    assert_eq!(r.h.module().seq(), 1);
    // The pipeline's real answer to seq 1 still steps.
    r.answer(1, &VL, &VR);
    assert_eq!(r.last(0).seq, 2);
    // MODULE_STATUS (1 Hz) names the last refused command.
    r.advance(Duration::from_secs(1));
    let said = r.h.statuses().last().map(|m| m.last_error.clone());
    assert_eq!(
        said.as_deref(),
        Some("bad input: RIGHT_ARM_COMMAND: arm_seq -1 answers no status")
    );
}

#[test]
fn a_missing_command_re_publishes_the_identical_status_after_the_retry_timeout() {
    let mut r = thesis();
    r.answer(0, &VL, &VR);
    let original = [r.take(0).remove(0), r.take(1).remove(0)];
    // Only the left arm answers seq 1.
    r.send(0, 1, &VL);
    r.advance(RETRY - Duration::from_micros(1));
    assert!(
        r.take(0).is_empty() && r.take(1).is_empty(),
        "not before the timeout"
    );
    for retry in 1..=3 {
        r.advance(if retry == 1 {
            Duration::from_micros(1)
        } else {
            RETRY
        });
        for (arm, original) in original.iter().enumerate() {
            let got = r.take(arm);
            assert_eq!(got.len(), 1, "retry {retry}: one re-publication per arm");
            let mut expected = original.clone();
            expected.flags |= ArmStatus::FLAG_RETRY;
            expected.retries = retry;
            assert_eq!(deterministic(got[0].clone()), deterministic(expected));
            assert_eq!(
                got[0].command_age,
                retry as f64 * 0.5,
                "age on the manual clock"
            );
        }
    }
    assert_eq!(r.counter(counters::RETRIES), 3);
    // The missing command arrives: one step, with the left command kept from before.
    r.send(1, 1, &VR);
    r.h.step();
    let s = r.last(0);
    assert_eq!((s.seq, s.utime, s.retries, s.flags), (2, 2 * T_US, 0, 0));
    let expected: Vec<f64> = original[0]
        .position
        .iter()
        .zip(VL)
        .map(|(q, v)| q + v * T)
        .collect();
    assert_close(&s.position, &expected, 1e-15, "step after the retries");
}

#[test]
fn max_retries_is_a_fault_until_reset() {
    let mut c = Custom::new("thesis-sim");
    c.max_retries = 3;
    let mut r = Rig::lockstep(c.setup());
    r.answer(0, &VL, &VR);
    let before = r.take(0).remove(0);
    r.take(1);
    r.advance(RETRY * 3);
    let retries: Vec<i32> = r.take(0).iter().map(|s| s.retries).collect();
    assert_eq!(retries, vec![1, 2, 3]);
    assert_eq!(r.h.state(), State::Running);
    // One more timeout: a latched fault, standing, no further retry.
    r.advance(RETRY);
    let s = r.take(0);
    assert_eq!(s.len(), 1);
    let s = &s[0];
    assert_eq!((s.seq, s.retries), (1, 3));
    assert_eq!(s.flags, ArmStatus::FLAG_FAULT);
    assert!(s.fault.contains("seq 1"), "{}", s.fault);
    assert_eq!(s.velocity, vec![0.0; 7]);
    assert_eq!(s.position, before.position);
    assert_eq!(r.h.state(), State::Faulted);
    assert_eq!(
        r.h.statuses().last().map(|m| m.state),
        Some(ModuleStatus::STATE_FAULTED)
    );
    // Commands do not move a faulted arm; it reports at 10 Hz.
    r.answer(1, &VL, &VR);
    assert_eq!(r.h.module().seq(), 1);
    r.advance(Duration::from_secs(1));
    let standing = r.take(0);
    assert_eq!(standing.len(), 10, "10 Hz while faulted");
    assert!(standing.iter().all(|s| s.seq == 1
        && s.flags == ArmStatus::FLAG_FAULT
        && s.retries == 3
        && s.position == before.position));
    assert_eq!(r.counter(counters::RETRIES), 3);

    // Reset: a new run from the initial joints under a new seq.
    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    let s = r.take(0);
    assert_eq!(s.len(), 1);
    let s = &s[0];
    assert_eq!(
        (s.seq, s.utime, s.retries),
        (2, 0, 0),
        "new seq, utime from 0"
    );
    assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_eq!(s.fault, "");
    assert_close(&s.position, &thesis_q0()[0], 1e-15, "initial joints");
    assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
    assert_eq!(r.h.state(), State::Running);
    assert_eq!(r.counter(counters::RESETS), 1);
    r.answer(2, &VL, &VR);
    let s = r.last(0);
    assert_eq!((s.seq, s.utime, s.flags), (3, T_US, 0));
    let expected: Vec<f64> = thesis_q0()[0]
        .iter()
        .zip(VL)
        .map(|(q, v)| q + v * T)
        .collect();
    assert_close(&s.position, &expected, 1e-15, "first step of the new run");
}

#[test]
fn no_fault_while_waiting_for_the_first_command() {
    // The pipeline may still be starting: status 0 is retried without a limit.
    let mut c = Custom::new("dumbo-exp1");
    c.max_retries = 1;
    let mut r = Rig::lockstep(c.setup());
    r.advance(RETRY * 6);
    let s = r.take(0);
    assert_eq!(
        s.iter().map(|s| s.retries).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6]
    );
    assert!(
        s.iter()
            .all(|s| s.seq == 0 && !has(s, ArmStatus::FLAG_FAULT))
    );
    assert_eq!(r.h.state(), State::Running);
    r.answer(0, &[0.0; 7], &[0.0; 7]);
    assert_eq!(r.last(0).seq, 1);
    // After the first step the limit applies: 1 retry, then the fault.
    r.advance(RETRY * 2);
    assert_eq!(r.h.state(), State::Faulted);
}

#[test]
fn a_dropped_command_is_recovered_by_the_retry_and_the_run_goes_on() {
    let mut c = Custom::new("thesis-sim");
    c.drop_seqs = vec![1];
    let mut r = Rig::lockstep(c.setup());
    r.answer(0, &VL, &VR);
    // The left command for seq 1 is the first one: lost on the wire.
    r.answer(1, &VL, &VR);
    assert_eq!(r.counter(counters::INJECTED_DROPS), 1);
    assert_eq!(r.h.module().seq(), 1, "no step without the left command");
    r.take(0);
    r.advance(RETRY);
    let retry = r.take(0);
    assert_eq!(retry.len(), 1);
    assert_eq!((retry[0].seq, retry[0].retries), (1, 1));
    // The pipeline answers the re-published status again, both arms.
    r.answer(1, &VL, &VR);
    let s = r.take(0);
    assert_eq!(s.len(), 1);
    assert_eq!((s[0].seq, s[0].retries, s[0].flags), (2, 0, 0));
    // The right arm's second answer to seq 1 came after the step: stale.
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    let expected: Vec<f64> = thesis_q0()[0]
        .iter()
        .zip(VL)
        .map(|(q, v)| q + 2.0 * v * T)
        .collect();
    assert_close(&s[0].position, &expected, 1e-15, "two steps");
    for k in 2..10 {
        r.answer(k, &VL, &VR);
    }
    assert_eq!(r.last(1).seq, 10);
    assert_eq!(r.counter(counters::INJECTED_DROPS), 1);
}

/// A scripted run: varying commands, a dropped command and its retry, a hold, a reset.
fn scripted_run() -> Vec<ArmStatus> {
    let mut c = Custom::new("thesis-sim");
    c.drop_seqs = vec![7, 20];
    let mut r = Rig::lockstep(c.setup());
    let mut out = Vec::new();
    let mut k = 0;
    while k < 40 {
        let v = (k as f64 * 0.37).sin() * 120.0; // beyond 100 rad/s at times: limited
        let left = [v, -v, 0.5 * v, 0.0, 1.0, -1.0, 0.1];
        let right = [-v, v, 0.0, 0.25 * v, -1.0, 1.0, 0.2];
        r.answer(k, &left, &right);
        if r.h.module().seq() == k {
            r.advance(RETRY); // dropped: wait for the retry, answer again
            continue;
        }
        k += 1;
        if k == 12 {
            r.h.control(StackControl::COMMAND_HOLD, "", "");
            r.advance(Duration::from_millis(350));
            r.h.control(StackControl::COMMAND_RESUME, "", "");
            r.h.step();
        }
        if k == 30 {
            r.h.control(StackControl::COMMAND_RESET, "", "");
            r.h.step();
            k += 1;
        }
        r.advance(Duration::from_micros(150));
    }
    for arm in 0..2 {
        out.extend(r.take(arm).into_iter().map(deterministic));
    }
    out
}

#[test]
fn two_identical_runs_give_identical_statuses() {
    let a = scripted_run();
    let b = scripted_run();
    assert_eq!(a, b);
    // The script exercised what it claims.
    for flag in [
        ArmStatus::FLAG_RETRY,
        ArmStatus::FLAG_HELD,
        ArmStatus::FLAG_VELOCITY_LIMITED,
        ArmStatus::FLAG_WAITING_FIRST_COMMAND,
    ] {
        assert!(a.iter().any(|s| has(s, flag)), "flag {flag} seen");
    }
    assert!(a.len() > 80, "{}", a.len());
}

#[test]
fn hold_stops_stepping_and_resume_continues_the_run() {
    let mut r = thesis();
    r.answer(0, &VL, &VR);
    let before = r.take(0).remove(0);
    r.take(1);
    r.h.control(StackControl::COMMAND_HOLD, "", "operator");
    r.h.step();
    let held = r.take(0);
    assert_eq!(held.len(), 1, "held status at once");
    assert_eq!((held[0].seq, held[0].utime), (1, T_US));
    assert_eq!(held[0].flags, ArmStatus::FLAG_HELD);
    assert_eq!(held[0].velocity, vec![0.0; 7], "standing");
    assert_eq!(held[0].position, before.position);
    // Commands while held do not step, and no retry is counted.
    r.answer(1, &VL, &VR);
    r.advance(Duration::from_secs(2));
    let standing = r.take(0);
    assert_eq!(standing.len(), 20, "10 Hz while held");
    assert!(standing.iter().all(|s| s.seq == 1
        && s.flags == ArmStatus::FLAG_HELD
        && s.retries == 0
        && s.velocity == vec![0.0; 7]));
    assert_eq!(r.counter(counters::RETRIES), 0);
    assert_eq!(r.h.module().seq(), 1);

    r.h.control(StackControl::COMMAND_RESUME, "", "");
    r.h.step();
    let resumed = r.take(0);
    assert_eq!(resumed.len(), 1, "status k again at resume");
    assert_eq!((resumed[0].seq, resumed[0].flags), (1, 0));
    assert_eq!(resumed[0].position, before.position);
    r.answer(1, &VL, &VR);
    let s = r.last(0);
    assert_eq!((s.seq, s.utime), (2, 2 * T_US));
    let expected: Vec<f64> = before
        .position
        .iter()
        .zip(VL)
        .map(|(q, v)| q + v * T)
        .collect();
    assert_close(&s.position, &expected, 1e-15, "the same run goes on");
    // After resume the retry timer runs again.
    r.take(0);
    r.advance(RETRY);
    assert_eq!(r.take(0).len(), 1);
}

#[test]
fn reset_mid_run_restarts_from_the_initial_joints_with_a_new_seq() {
    let mut r = thesis();
    for k in 0..3 {
        r.answer(k, &VL, &VR);
    }
    r.take(0);
    r.h.control(StackControl::COMMAND_RESET, "", "again");
    r.h.step();
    let s = r.take(0);
    assert_eq!(s.len(), 1);
    assert_eq!(
        (s[0].seq, s[0].utime),
        (4, 0),
        "seq goes on, the run's time starts at 0"
    );
    assert_eq!(s[0].flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_close(&s[0].position, &thesis_q0()[0], 1e-15, "initial joints");
    assert_eq!(s[0].velocity, vec![0.0; 7]);
    // Answers to the old seq are stale; the new one steps.
    r.answer(3, &VL, &VR);
    assert_eq!(r.h.module().seq(), 4);
    r.answer(4, &VL, &VR);
    assert_eq!((r.last(0).seq, r.last(0).utime), (5, T_US));
}

#[test]
fn stop_publishes_a_last_standing_status() {
    for stop_by_control in [false, true] {
        let mut r = thesis();
        for k in 0..5 {
            r.answer(k, &VL, &VR);
        }
        let before = [r.last(0), r.last(1)];
        assert_eq!(before[0].velocity, VL.to_vec());
        r.take(0);
        r.take(1);
        let exit = if stop_by_control {
            r.h.control(StackControl::COMMAND_STOP, "", "done");
            r.h.step().expect("stopped")
        } else {
            r.h.terminate()
        };
        assert_eq!(exit.code, 0);
        for (arm, before) in before.iter().enumerate() {
            let last = r.take(arm);
            assert_eq!(last.len(), 1, "one last status");
            assert_eq!(last[0].seq, 5, "no step");
            assert_eq!(last[0].velocity, vec![0.0; 7]);
            assert_eq!(last[0].position, before.position);
        }
        assert_eq!(r.h.state_history().last(), Some(&State::Stopped));
    }
}
