//! Lockstep, what only the ideal arm does: each step integrates exactly one period of the
//! commands (the contract's properties are in tests/contract.rs, module_kit::arm_contract),
//! every scenario's config starts at its initial joints, and the injected loss of a command is
//! recovered by the retry. Memq harness, manual clock.

mod common;

use std::time::Duration;

use common::*;
use dualarm_sim_arm::counters;
use lcmtypes::dualarm::ArmStatus;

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
fn every_scenario_starts_at_its_initial_joints_and_holds_until_a_command() {
    for (scenario, q0) in [
        ("thesis-sim", thesis_q0()),
        ("dumbo-exp1", dumbo_q0()),
        ("dumbo-exp2", dumbo_q0()),
    ] {
        let mut r = Rig::lockstep(load(&config_file(scenario)));
        for (arm, q0) in q0.iter().enumerate() {
            assert_close(r.h.module().position(arm), q0, 1e-15, scenario);
        }
        r.advance(RETRY);
        for (arm, q0) in q0.iter().enumerate() {
            let s = r.take(arm);
            assert_eq!(s.len(), 1, "{scenario}: one re-publication of status 0");
            assert_eq!((s[0].seq, s[0].utime, s[0].retries), (0, 0, 1));
            assert_close(&s[0].position, q0, 1e-15, scenario);
        }
        r.advance(RETRY * 3);
        assert_eq!(r.h.module().seq(), 0);
        assert_close(r.h.module().position(0), &q0[0], 1e-15, scenario);
    }
}

#[test]
fn commands_for_seq_k_integrate_exactly_one_period() {
    let mut r = thesis();
    let q0 = thesis_q0();
    r.answer(0, &VL, &VR);
    for (arm, v) in [(0, VL), (1, VR)] {
        let s = r.take(arm);
        assert_eq!(s.len(), 1);
        let expected: Vec<f64> = q0[arm].iter().zip(v).map(|(q, v)| q + v * T).collect();
        assert_close(&s[0].position, &expected, 1e-15, "q1 = q0 + v T");
        assert_eq!(
            s[0].velocity,
            v.to_vec(),
            "applied as commanded (within limits)"
        );
    }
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
        assert_eq!(l[0].utime, (k + 1) * T_US, "utime = seq · period, exactly");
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
fn a_step_after_retries_hold_or_reset_integrates_from_where_the_arm_stood() {
    let mut r = thesis();
    r.answer(0, &VL, &VR);
    let before = r.take(0).remove(0);
    // Retries, then the missing command.
    r.send(0, 1, &VL);
    r.advance(RETRY * 3);
    r.send(1, 1, &VR);
    r.h.step();
    let moved: Vec<f64> = before
        .position
        .iter()
        .zip(VL)
        .map(|(q, v)| q + v * T)
        .collect();
    assert_close(&r.last(0).position, &moved, 1e-15, "step after the retries");
    // Hold and resume: the same run goes on.
    r.h.control(lcmtypes::dualarm::StackControl::COMMAND_HOLD, "", "");
    r.advance(Duration::from_millis(300));
    r.h.control(lcmtypes::dualarm::StackControl::COMMAND_RESUME, "", "");
    r.h.step();
    r.answer(2, &VL, &VR);
    let twice: Vec<f64> = moved.iter().zip(VL).map(|(q, v)| q + v * T).collect();
    assert_close(&r.last(0).position, &twice, 1e-15, "after the hold");
    // Reset: the first step of the new run from the initial joints.
    r.h.control(lcmtypes::dualarm::StackControl::COMMAND_RESET, "", "");
    r.h.step();
    let k = r.h.module().seq();
    r.answer(k, &VL, &VR);
    let first: Vec<f64> = thesis_q0()[0]
        .iter()
        .zip(VL)
        .map(|(q, v)| q + v * T)
        .collect();
    assert_close(
        &r.last(0).position,
        &first,
        1e-15,
        "first step of the new run",
    );
}

#[test]
fn copies_of_one_reset_start_one_run() {
    let mut r = thesis();
    r.answer(0, &VL, &VR);
    r.answer(1, &VL, &VR);
    r.h.control_copies(lcmtypes::dualarm::StackControl::COMMAND_RESET, "", "", 4);
    r.h.step();
    assert_eq!(r.counter(counters::RESETS), 1, "four copies, one reset");
    // The new run's first step goes from the initial joints, once.
    let k = r.h.module().seq();
    r.answer(k, &VL, &VR);
    let first: Vec<f64> = thesis_q0()[0]
        .iter()
        .zip(VL)
        .map(|(q, v)| q + v * T)
        .collect();
    assert_close(
        &r.last(0).position,
        &first,
        1e-15,
        "first step of the new run",
    );
    r.h.control_copies(lcmtypes::dualarm::StackControl::COMMAND_RESET, "", "", 4);
    r.h.step();
    assert_eq!(r.counter(counters::RESETS), 2);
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
    assert!(
        !has(&r.last(0), ArmStatus::FLAG_RETRY),
        "the run goes on without retries"
    );
}
