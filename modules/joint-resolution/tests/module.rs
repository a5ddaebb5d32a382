//! The module on memq with a manual clock: EE_STATE and EE_VELOCITY_COMMAND in, every arm's
//! command and RESOLUTION_STATUS out, compared with `resolve_group` called directly; lineage,
//! the common scale, braked joints, position limits, retries, every kind of bad input, hold.

mod common;

use std::time::Duration;

use common::*;
use dualarm_config::Scenario;
use dualarm_joint_resolution::counters;
use lcmtypes::dualarm::{
    ArmCommand, EeState, EeVelocityCommand, ModuleStatus, PlannerStatus, ResolutionStatus,
    StackControl,
};
use module_kit::{Harness, RunMode};
use nalgebra::{Matrix2, Vector2};

/// The instance of kinematics where a test needs it live.
const KINEMATICS: i64 = 901;

type Module = dualarm_joint_resolution::JointResolution;

fn initial_state(s: &Scenario, seq: i64) -> EeState {
    ee_state(s, seq, &s.initial_q)
}

fn send(h: &mut Harness<Module>, state: &EeState, velocity: &[[f64; 3]]) {
    h.publish("EE_STATE", state);
    h.publish("EE_VELOCITY_COMMAND", &command(state, velocity));
    assert!(h.step().is_none(), "the module keeps running");
}

/// The module's answer equals the reference, bit for bit, and carries the state's lineage.
fn assert_matches_reference(
    s: &Scenario,
    state: &EeState,
    velocity: &[[f64; 3]],
    commands: &[ArmCommand],
    status: &ResolutionStatus,
) {
    let (expected, report) = reference(s, state, velocity);
    assert_eq!(status.seq, state.seq);
    assert_eq!(status.utime, state.utime);
    assert_eq!(status.scale, report.scale);
    assert_eq!(status.flags, report.flags as i32);
    assert_eq!(status.num_arms as usize, s.robot.arms().len());
    for (i, ((c, a), e)) in commands.iter().zip(&status.arms).zip(&expected).enumerate() {
        let name = s.robot.arms()[i].name();
        assert_eq!(c.arm_name, name);
        assert_eq!(a.arm_name, name);
        assert_eq!(c.velocity, e.qdot.as_slice(), "arm {i}");
        assert_eq!(c.num_joints as usize, c.velocity.len());
        assert_eq!(
            (c.seq, c.arm_seq, c.utime),
            (state.seq, arm_seq(state.seq, i), arm_utime(state.seq, i)),
            "lineage of arm {i}"
        );
        assert_eq!(a.min_singular_value, e.sigma_min);
        assert_eq!(a.damping, e.damping);
        assert_eq!(a.task_error, e.task_error);
        assert_eq!(a.saturated_joints, e.saturated_joints as i32);
        assert_eq!(a.position_limited_joints, e.position_limited_joints as i32);
        assert_eq!(a.flags, e.flags as i32);
        let mut flags = 0;
        if report.scale < 1.0 {
            flags |= ArmCommand::FLAG_SCALED;
        }
        if e.position_limited_joints != 0 {
            flags |= ArmCommand::FLAG_POSITION_LIMITED;
        }
        assert_eq!(c.flags, flags, "arm {i}");
    }
}

/// A zero answer: every joint exactly 0, the flags given.
fn assert_zero(
    commands: &[ArmCommand],
    status: &ResolutionStatus,
    status_flags: i32,
    command_flags: i32,
) {
    assert_all_finite(commands, status);
    assert_eq!(status.flags, status_flags, "{status:?}");
    assert_eq!(status.scale, 1.0);
    for c in commands {
        assert!(c.velocity.iter().all(|v| *v == 0.0), "{c:?}");
        assert_eq!(c.flags, command_flags, "{c:?}");
    }
}

#[test]
fn dumbo_commands_are_resolve_group_on_the_same_inputs_with_the_lineage() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    for seq in [0, 1, 2] {
        let mut q = s.initial_q.clone();
        q[0][1] += 0.01 * seq as f64;
        q[1][3] -= 0.02 * seq as f64;
        let state = ee_state(&s, seq, &q);
        let velocity = [[0.002, 0.004, 0.0], [-0.003, 0.001, 0.0]];
        send(&mut h, &state, &velocity);
        let (commands, status) = out.one();
        assert_matches_reference(&s, &state, &velocity, &commands, &status);
        assert_eq!(status.scale, 1.0, "a slow request is not scaled");
        for (i, c) in commands.iter().enumerate() {
            assert!(
                c.velocity[1] != 0.0 && c.velocity[3] != 0.0,
                "arm {i} moves"
            );
            let got = achieved(&state.arms[i], &c.velocity, 2);
            for r in 0..2 {
                assert!((got[r] - velocity[i][r]).abs() < 1e-12, "arm {i}: {got:?}");
            }
        }
    }
    assert_eq!(h.context().counter(counters::RESOLVED), 3);
    assert_eq!(h.context().counters().bad_inputs, 0);
}

#[test]
fn thesis_sim_resolves_seven_joints_and_holds_z() {
    let s = scenario("thesis-sim");
    let mut h = harness("thesis-sim", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let state = initial_state(&s, 4);
    // A z request is ignored: the planar task holds vz = 0 with its third row.
    let velocity = [[0.3, -0.2, 0.5], [0.1, 0.4, -0.5]];
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
    for (i, c) in commands.iter().enumerate() {
        assert_eq!(c.velocity.len(), 7);
        let got = achieved(&state.arms[i], &c.velocity, 3);
        assert!((got[0] - velocity[i][0]).abs() < 1e-9, "{got:?}");
        assert!((got[1] - velocity[i][1]).abs() < 1e-9, "{got:?}");
        assert!(got[2].abs() < 1e-9, "z held: {got:?}");
    }
}

/// The joint velocities of the planar two-joint solve q̇_S = J_S⁻¹ u (dumbo: joints 2, 4).
fn dumbo_inverse(state: &EeState, i: usize, u: [f64; 3]) -> Vector2<f64> {
    let j = &state.arms[i].jacobian;
    let js = Matrix2::new(j[0][1], j[0][3], j[1][1], j[1][3]);
    js.try_inverse().expect("regular at the start") * Vector2::new(u[0], u[1])
}

#[test]
fn a_fast_request_is_scaled_by_one_common_factor_for_both_arms() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let state = initial_state(&s, 0);
    // 3 m/s each, in different directions: the arms alone would need different scales.
    let velocity = [[3.0, 0.0, 0.0], [0.0, -3.0, 0.0]];
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);

    // Independently: each arm's own scale from the exact inverse and the 20°/s limit.
    let limit = 20.0 * DEG;
    let own: Vec<f64> = (0..2)
        .map(|i| {
            let qd = dumbo_inverse(&state, i, velocity[i]);
            (limit / qd[0].abs()).min(limit / qd[1].abs())
        })
        .collect();
    let common = own[0].min(own[1]);
    assert!(common < 0.1, "3 m/s is far beyond 20°/s: scale {common}");
    assert!(
        own[0].max(own[1]) > 1.2 * common,
        "the arms' own scales differ: {own:?}"
    );
    assert!(
        (status.scale - common).abs() < 1e-12 * common,
        "{} vs {common}",
        status.scale
    );
    assert_ne!(status.flags & ResolutionStatus::FLAG_SCALED, 0);
    assert_eq!(status.flags & ResolutionStatus::FLAG_DAMPED, 0);
    for (i, c) in commands.iter().enumerate() {
        assert_ne!(c.flags & ArmCommand::FLAG_SCALED, 0, "arm {i}");
        assert!(c.velocity.iter().all(|v| v.abs() <= limit), "{c:?}");
        // Achieved = request × the one common scale, through the Jacobian.
        let got = achieved(&state.arms[i], &c.velocity, 2);
        for r in 0..2 {
            assert!(
                (got[r] - status.scale * velocity[i][r]).abs() < 1e-12,
                "arm {i}: {got:?} vs {} × {:?}",
                status.scale,
                velocity[i]
            );
        }
        // Direction kept: the same joint velocities as the unscaled inverse, scaled.
        let qd = dumbo_inverse(&state, i, velocity[i]) * status.scale;
        assert!((c.velocity[1] - qd[0]).abs() < 1e-12 && (c.velocity[3] - qd[1]).abs() < 1e-12);
    }
    // The limiting arm has a joint exactly at 20°/s, reported as saturated.
    let limiting = if own[0] < own[1] { 0 } else { 1 };
    let c = &commands[limiting];
    let at_limit: Vec<usize> = (0..7)
        .filter(|&j| (c.velocity[j].abs() - limit).abs() < 1e-12)
        .collect();
    assert!(!at_limit.is_empty(), "{c:?}");
    for j in at_limit {
        assert_ne!(status.arms[limiting].saturated_joints & (1 << j), 0);
    }
    assert_eq!(h.context().counter(counters::SCALED), 1);
}

#[test]
fn braked_joints_are_exactly_zero() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    for (seq, velocity) in [
        (0, [[0.01, -0.02, 0.0], [0.03, 0.01, 0.0]]),
        (1, [[3.0, 1.0, 0.7], [-2.0, 3.0, -0.4]]),
    ] {
        let state = initial_state(&s, seq);
        send(&mut h, &state, &velocity);
        let (commands, _) = out.one();
        for c in &commands {
            for j in [0, 2, 4, 5, 6] {
                assert_eq!(
                    c.velocity[j].to_bits(),
                    0.0f64.to_bits(),
                    "joint {}: {c:?}",
                    j + 1
                );
            }
            assert!(c.velocity[1] != 0.0 && c.velocity[3] != 0.0);
        }
    }
}

#[test]
fn a_joint_at_its_limit_driven_outward_stays_put() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let lower = s.robot.arms()[0].limits().position_min()[3];
    let mut q = s.initial_q.clone();
    q[0][3] = lower; // left elbow at its −120° limit
    let state = ee_state(&s, 0, &q);
    // The request the elbow alone would give moving further down (outward), plus a little of
    // joint 2, for the left arm; an ordinary request for the right one.
    let j = &state.arms[0].jacobian;
    let outward = [
        -0.1 * j[0][3] + 0.05 * j[0][1],
        -0.1 * j[1][3] + 0.05 * j[1][1],
        0.0,
    ];
    let velocity = [outward, [0.001, 0.002, 0.0]];
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
    assert_eq!(
        commands[0].velocity[3], 0.0,
        "the elbow stays put: {:?}",
        commands[0]
    );
    assert_ne!(commands[0].flags & ArmCommand::FLAG_POSITION_LIMITED, 0);
    assert_eq!(status.arms[0].position_limited_joints, 1 << 3);
    assert_ne!(status.flags & ResolutionStatus::FLAG_POSITION_LIMITED, 0);
    assert_eq!(commands[1].flags & ArmCommand::FLAG_POSITION_LIMITED, 0);
    assert_eq!(status.arms[1].position_limited_joints, 0);
    assert!(
        status.arms[0].task_error > 0.0,
        "not all of the request is achieved"
    );

    // Driven inward from the same limit, the elbow moves.
    let state = ee_state(&s, 1, &q);
    let inward = [0.1 * j[0][3], 0.1 * j[1][3], 0.0];
    let velocity = [inward, [0.001, 0.002, 0.0]];
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
    assert!(commands[0].velocity[3] > 0.09, "{:?}", commands[0]);
    assert_eq!(status.arms[0].position_limited_joints, 0);
}

#[test]
fn a_retry_is_answered_again_with_the_same_commands() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let state = initial_state(&s, 7);
    let velocity = [[2.0, 0.5, 0.0], [0.01, -0.02, 0.0]];
    send(&mut h, &state, &velocity);
    let first = out.one();
    // sim-arm re-published status 7: kinematics sends EE_STATE 7 again, the planner answers it.
    send(&mut h, &state, &velocity);
    let second = out.one();
    assert_eq!(
        without_host_time(first.0, first.1),
        without_host_time(second.0, second.1)
    );
    assert_eq!(h.context().counter(counters::REPEATS), 1);
    assert_eq!(h.context().counter(counters::STATE_REPEATS), 1);
    assert_eq!(h.context().counters().bad_inputs, 0);
}

#[test]
fn a_command_without_its_state_gets_zero_with_arm_seq_minus_one() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let state = initial_state(&s, 5);
    // The command arrives before its state: it waits for it.
    h.publish(
        "EE_VELOCITY_COMMAND",
        &command(&state, &[[0.01, 0.0, 0.0]; 2]),
    );
    h.step();
    assert!(
        out.is_empty(),
        "nothing published while the state may be on its way"
    );
    assert_eq!(h.context().counter(counters::AWAITED_STATE), 1);
    // Its state never comes; the next command does: the first is answered with zero.
    h.publish(
        "EE_VELOCITY_COMMAND",
        &command(&initial_state(&s, 6), &[[0.01, 0.0, 0.0]; 2]),
    );
    h.step();
    let (commands, status) = out.one();
    assert_zero(
        &commands,
        &status,
        ResolutionStatus::FLAG_NO_STATE,
        ArmCommand::FLAG_SAFE_ZERO,
    );
    for c in &commands {
        assert_eq!((c.seq, c.arm_seq, c.utime), (5, -1, state.utime));
    }
    for a in &status.arms {
        assert_eq!(a.flags, ResolutionStatus::FLAG_NO_STATE);
        assert!(
            (a.task_error - 0.01).abs() < 1e-15,
            "nothing of the request achieved"
        );
    }
    assert_eq!(h.context().counters().bad_inputs, 1);
    assert_eq!(h.context().counter(counters::NO_STATE), 1);

    // The state the waiting command 6 finds has another utime (another run): no match.
    let mut other = initial_state(&s, 6);
    other.utime += 1;
    h.publish("EE_STATE", &other);
    h.step();
    let (commands, status) = out.one();
    assert_zero(
        &commands,
        &status,
        ResolutionStatus::FLAG_NO_STATE,
        ArmCommand::FLAG_SAFE_ZERO,
    );
    assert!(commands.iter().all(|c| c.arm_seq == -1));

    // Once the state is there (the retry, from kinematics, live: the first state was a
    // provisional baseline of an instance nobody heard), the same seq is resolved.
    h.hear_instance(KINEMATICS, ModuleStatus::STATE_RUNNING);
    h.step();
    let mut state = initial_state(&s, 6);
    state.instance = KINEMATICS;
    send(&mut h, &state, &[[0.01, 0.0, 0.0]; 2]);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &[[0.01, 0.0, 0.0]; 2], &commands, &status);
    h.advance(Duration::from_millis(1001));
    let m = last_module_status(&h);
    assert_eq!(m.bad_inputs, 2);
    assert!(
        m.last_error.contains("seq 6") && m.last_error.contains("utime"),
        "{}",
        m.last_error
    );
}

#[test]
fn a_waiting_command_whose_state_was_overtaken_is_answered_at_the_newer_state() {
    let s = scenario("dumbo-exp1");
    for mode in [RunMode::Lockstep, RunMode::Realtime] {
        let mut h = harness("dumbo-exp1", mode);
        let out = Outputs::new(&h, &s);
        send(&mut h, &initial_state(&s, 1), &[[0.01, 0.0, 0.0]; 2]);
        out.one();
        // Command 2 waits for state 2; state 3 comes instead (state 2 was lost): kinematics
        // is one sender, so state 2 will not come. The answer goes out then, not a period
        // later with the next command.
        let v = [[0.0, 0.01, 0.0]; 2];
        h.publish("EE_VELOCITY_COMMAND", &command(&initial_state(&s, 2), &v));
        h.step();
        assert!(out.is_empty(), "{mode:?}: waits for its state");
        h.publish("EE_STATE", &initial_state(&s, 3));
        h.step();
        let (commands, status) = out.one();
        assert_zero(
            &commands,
            &status,
            ResolutionStatus::FLAG_NO_STATE,
            ArmCommand::FLAG_SAFE_ZERO,
        );
        assert!(commands.iter().all(|c| c.seq == 2), "{mode:?}");
    }
}

#[test]
fn a_command_that_overtook_its_state_is_resolved_when_the_state_arrives() {
    let s = scenario("dumbo-exp1");
    for mode in [RunMode::Lockstep, RunMode::Realtime] {
        let mut h = harness("dumbo-exp1", mode);
        let out = Outputs::new(&h, &s);
        let first = initial_state(&s, 1);
        send(&mut h, &first, &[[0.01, 0.0, 0.0]; 2]);
        out.one();
        // Command 2 before state 2 (they come from two processes).
        let state = initial_state(&s, 2);
        let v = [[0.0, 0.01, 0.0]; 2];
        h.publish("EE_VELOCITY_COMMAND", &command(&state, &v));
        h.step();
        assert!(out.is_empty(), "{mode:?}: waits for its state");
        h.publish("EE_STATE", &state);
        h.step();
        let (commands, status) = out.one();
        assert_matches_reference(&s, &state, &v, &commands, &status);
        assert_eq!(h.context().counters().bad_inputs, 0, "{mode:?}");
        assert_eq!(h.context().counter(counters::AWAITED_STATE), 1);
    }
}

#[test]
fn a_stale_state_is_zeroed_in_real_time() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Realtime);
    let out = Outputs::new(&h, &s);
    let velocity = [[0.01, 0.0, 0.0]; 2];
    // max_state_age is 50 ms in the shipped config.
    let state = initial_state(&s, 1);
    h.publish("EE_STATE", &state);
    h.step();
    h.advance(Duration::from_millis(40));
    h.publish("EE_VELOCITY_COMMAND", &command(&state, &velocity));
    h.step();
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);

    let state = initial_state(&s, 2);
    h.publish("EE_STATE", &state);
    h.step();
    h.advance(Duration::from_millis(51));
    h.publish("EE_VELOCITY_COMMAND", &command(&state, &velocity));
    h.step();
    let (commands, status) = out.one();
    assert_zero(
        &commands,
        &status,
        ResolutionStatus::FLAG_STALE_STATE,
        ArmCommand::FLAG_SAFE_ZERO,
    );
    for (i, c) in commands.iter().enumerate() {
        // The state is known, so is the lineage: a real-time driver applies this zero.
        assert_eq!((c.arm_seq, c.utime), (arm_seq(2, i), arm_utime(2, i)));
    }
    assert_eq!(h.context().counter(counters::STALE_STATE), 1);
    assert_eq!(h.context().counters().bad_inputs, 1);
}

#[test]
fn lockstep_never_looks_at_the_clock() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let velocity = [[0.01, 0.0, 0.0]; 2];
    let state = initial_state(&s, 1);
    h.publish("EE_STATE", &state);
    h.step();
    h.advance(Duration::from_secs(10));
    h.publish("EE_VELOCITY_COMMAND", &command(&state, &velocity));
    h.step();
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
    assert_eq!(h.context().counter(counters::STALE_STATE), 0);
}

#[test]
fn nan_in_the_command_zeroes_every_arm() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    // Also in z, which the planar task does not use.
    for (seq, bad) in [(0, [0.01, f64::NAN, 0.0]), (1, [0.0, 0.0, f64::INFINITY])] {
        let state = initial_state(&s, seq);
        send(&mut h, &state, &[[0.01, 0.0, 0.0], bad]);
        let (commands, status) = out.one();
        assert_zero(
            &commands,
            &status,
            ResolutionStatus::FLAG_NON_FINITE,
            ArmCommand::FLAG_SAFE_ZERO,
        );
        assert_eq!(status.arms[0].flags, 0);
        assert_eq!(status.arms[1].flags, ResolutionStatus::FLAG_NON_FINITE);
        for (i, c) in commands.iter().enumerate() {
            assert_eq!(c.arm_seq, arm_seq(seq, i));
        }
    }
    assert_eq!(h.context().counter(counters::NON_FINITE), 2);
    assert_eq!(h.context().counters().bad_inputs, 2);
}

#[test]
fn nan_in_the_jacobian_or_the_joints_zeroes_every_arm() {
    let s = scenario("thesis-sim");
    let mut h = harness("thesis-sim", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let mut jacobian = initial_state(&s, 0);
    jacobian.arms[0].jacobian[1][3] = f64::NAN;
    let mut joints = initial_state(&s, 1);
    joints.arms[1].joint_position[6] = f64::NEG_INFINITY;
    for (state, bad_arm) in [(jacobian, 0), (joints, 1)] {
        send(&mut h, &state, &[[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]);
        let (commands, status) = out.one();
        assert_zero(
            &commands,
            &status,
            ResolutionStatus::FLAG_NON_FINITE,
            ArmCommand::FLAG_SAFE_ZERO,
        );
        for (i, a) in status.arms.iter().enumerate() {
            let expected = if i == bad_arm {
                ResolutionStatus::FLAG_NON_FINITE
            } else {
                0
            };
            assert_eq!(a.flags, expected, "arm {i}");
        }
    }
    assert_eq!(h.context().counters().bad_inputs, 2);
}

#[test]
fn a_command_for_another_arm_count_gets_zero() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    for (seq, velocity) in [(0, vec![[0.01, 0.0, 0.0]]), (1, vec![[0.01, 0.0, 0.0]; 3])] {
        let state = initial_state(&s, seq);
        h.publish("EE_STATE", &state);
        h.publish("EE_VELOCITY_COMMAND", &command(&state, &velocity));
        h.step();
        let (commands, status) = out.one();
        assert_zero(
            &commands,
            &status,
            ResolutionStatus::FLAG_NO_STATE,
            ArmCommand::FLAG_SAFE_ZERO,
        );
        assert!(commands.iter().all(|c| c.arm_seq == -1));
    }
    assert_eq!(h.context().counters().bad_inputs, 2);
}

#[test]
fn a_state_for_another_robot_is_refused() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let mut one_arm = initial_state(&s, 0);
    one_arm.arms.pop();
    one_arm.num_arms = 1;
    let mut swapped = initial_state(&s, 1);
    swapped.arms.swap(0, 1);
    let mut short = initial_state(&s, 2);
    for row in &mut short.arms[1].jacobian {
        row.pop();
    }
    short.arms[1].joint_position.pop();
    short.arms[1].num_joints = 6;
    let mut negative = initial_state(&s, 3);
    negative.seq = -3;
    for state in [&one_arm, &swapped, &short, &negative] {
        h.publish("EE_STATE", state);
    }
    h.step();
    assert_eq!(h.context().counters().bad_inputs, 4);
    assert!(out.is_empty(), "a state alone publishes nothing");
    // Their commands find no state.
    for seq in 0..3 {
        let state = initial_state(&s, seq);
        h.publish(
            "EE_VELOCITY_COMMAND",
            &command(&state, &[[0.01, 0.0, 0.0]; 2]),
        );
        h.step();
        let (commands, status) = out.one();
        assert_eq!(status.flags, ResolutionStatus::FLAG_NO_STATE);
        assert!(commands.iter().all(|c| c.arm_seq == -1));
    }
}

#[test]
fn garbage_bytes_are_counted_as_decode_errors() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    h.publish_raw("EE_STATE", b"not an lcm message");
    h.publish_raw("EE_VELOCITY_COMMAND", &[0xff; 40]);
    h.step();
    assert!(out.is_empty());
    h.advance(Duration::from_millis(1001));
    let m = last_module_status(&h);
    assert_eq!(
        (m.decode_errors, m.bad_inputs, m.messages_in),
        (2, 0, 0),
        "{m:?}"
    );
}

#[test]
fn hold_gives_zero_with_flag_hold_and_resume_continues() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let velocity = [[0.01, 0.02, 0.0], [-0.01, 0.02, 0.0]];
    h.control(StackControl::COMMAND_HOLD, "", "operator");
    let state = initial_state(&s, 0);
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_zero(
        &commands,
        &status,
        ResolutionStatus::FLAG_HOLD,
        ArmCommand::FLAG_HOLD,
    );
    for (i, c) in commands.iter().enumerate() {
        assert_eq!(c.arm_seq, arm_seq(0, i));
    }
    // Held and no state: both said.
    h.publish(
        "EE_VELOCITY_COMMAND",
        &command(&initial_state(&s, 1), &velocity),
    );
    h.step();
    let (commands, status) = out.one();
    assert_zero(
        &commands,
        &status,
        ResolutionStatus::FLAG_HOLD | ResolutionStatus::FLAG_NO_STATE,
        ArmCommand::FLAG_HOLD | ArmCommand::FLAG_SAFE_ZERO,
    );
    assert_eq!(
        h.context().counters().bad_inputs,
        0,
        "a hold is not bad input"
    );
    assert_eq!(h.context().counter(counters::HELD), 2);

    h.control(StackControl::COMMAND_RESUME, "", "");
    let state = initial_state(&s, 2);
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
}

#[test]
fn the_planners_flags_are_resolved_as_given_and_shown() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    for (seq, flags, status_flag, command_flag) in [
        (
            0,
            EeVelocityCommand::FLAG_HOLD,
            ResolutionStatus::FLAG_HOLD,
            ArmCommand::FLAG_HOLD,
        ),
        (
            1,
            EeVelocityCommand::FLAG_FAULT_ZERO,
            0,
            ArmCommand::FLAG_SAFE_ZERO,
        ),
    ] {
        let state = initial_state(&s, seq);
        let mut c = command(&state, &[[0.0; 3]; 2]);
        c.flags = flags;
        h.publish("EE_STATE", &state);
        h.publish("EE_VELOCITY_COMMAND", &c);
        h.step();
        let (commands, status) = out.one();
        assert_zero(&commands, &status, status_flag, command_flag);
        for (i, c) in commands.iter().enumerate() {
            assert_eq!(c.arm_seq, arm_seq(seq, i));
            assert_eq!(status.arms[i].flags, status_flag);
            // Resolved: the Jacobian's σ_min is reported (a zero answer would say 0).
            assert!(status.arms[i].min_singular_value > 0.03);
        }
    }
    assert_eq!(h.context().counter(counters::RESOLVED), 2);
    assert_eq!(h.context().counter(counters::PLANNER_FAULT_ZERO), 1);
    assert_eq!(h.context().counters().bad_inputs, 0);
}

#[test]
fn an_older_command_is_refused_and_nothing_published() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let old = initial_state(&s, 9);
    let new = initial_state(&s, 10);
    h.publish("EE_STATE", &old);
    send(&mut h, &new, &[[0.01, 0.0, 0.0]; 2]);
    out.one();
    h.publish(
        "EE_VELOCITY_COMMAND",
        &command(&old, &[[0.01, 0.0, 0.0]; 2]),
    );
    let mut negative = command(&new, &[[0.01, 0.0, 0.0]; 2]);
    negative.seq = -1;
    h.publish("EE_VELOCITY_COMMAND", &negative);
    h.step();
    assert!(out.is_empty());
    assert_eq!(h.context().counters().bad_inputs, 2);
}

#[test]
fn an_older_state_is_refused() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    h.publish("EE_STATE", &initial_state(&s, 10));
    h.publish("EE_STATE", &initial_state(&s, 9));
    h.step();
    assert_eq!(h.context().counters().bad_inputs, 1);
    h.publish(
        "EE_VELOCITY_COMMAND",
        &command(&initial_state(&s, 9), &[[0.01, 0.0, 0.0]; 2]),
    );
    h.step();
    assert_eq!(out.one().1.flags, ResolutionStatus::FLAG_NO_STATE);
}

#[test]
fn the_history_keeps_the_last_states_by_seq() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    // history: 64 in the shipped config: seq 0 is overwritten by seq 64.
    for seq in 0..=64 {
        h.publish("EE_STATE", &initial_state(&s, seq));
    }
    h.step();
    let velocity = [[0.01, 0.0, 0.0]; 2];
    for (seq, flags) in [(0, ResolutionStatus::FLAG_NO_STATE), (1, 0), (64, 0)] {
        h.publish(
            "EE_VELOCITY_COMMAND",
            &command(&initial_state(&s, seq), &velocity),
        );
        h.step();
        assert_eq!(out.one().1.flags, flags, "seq {seq}");
    }
}

#[test]
fn reset_forgets_the_states() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let velocity = [[0.01, 0.0, 0.0]; 2];
    send(&mut h, &initial_state(&s, 20), &velocity);
    assert_eq!(out.one().1.flags, 0);
    h.publish("EE_STATE", &initial_state(&s, 21));
    h.step();
    h.control(StackControl::COMMAND_RESET, "", "new run");
    h.step();
    h.publish(
        "EE_VELOCITY_COMMAND",
        &command(&initial_state(&s, 21), &velocity),
    );
    h.step();
    assert_eq!(out.one().1.flags, ResolutionStatus::FLAG_NO_STATE);
    // Without a reset, a lower seq is out of order; after one, a new run may count from 0.
    send(&mut h, &initial_state(&s, 0), &velocity);
    assert!(out.is_empty());
    h.control(StackControl::COMMAND_RESET, "", "new run");
    send(&mut h, &initial_state(&s, 0), &velocity);
    assert_eq!(out.one().1.flags, 0);
}

#[test]
fn stop_publishes_zero_with_the_last_lineage_once() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Realtime);
    let out = Outputs::new(&h, &s);
    send(&mut h, &initial_state(&s, 3), &[[0.01, 0.0, 0.0]; 2]);
    out.one();
    let exit = h.terminate();
    assert_eq!(exit.code, 0);
    for (i, c) in out.arms.iter().enumerate() {
        let all = c.take();
        assert_eq!(all.len(), 1, "{all:?}");
        assert!(all[0].velocity.iter().all(|v| *v == 0.0));
        assert_eq!(all[0].flags, ArmCommand::FLAG_SAFE_ZERO);
        assert_eq!(all[0].arm_seq, arm_seq(3, i));
    }
    assert!(out.status.is_empty());
    h.terminate();
    assert!(out.is_empty(), "stop is idempotent");
}

#[test]
fn stop_before_any_command_publishes_nothing() {
    let s = scenario("dumbo-exp2");
    let mut h = harness("dumbo-exp2", RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    h.control(StackControl::COMMAND_STOP, "", "done");
    assert_eq!(h.step().map(|e| e.code), Some(0));
    assert!(out.is_empty());
}

#[test]
fn module_status_shows_the_counters() {
    let s = scenario("dumbo-exp1");
    let mut h = harness("dumbo-exp1", RunMode::Lockstep);
    let _out = Outputs::new(&h, &s);
    send(&mut h, &initial_state(&s, 0), &[[3.0, 0.0, 0.0]; 2]);
    h.advance(Duration::from_millis(1001));
    let m = last_module_status(&h);
    let value = |name: &str| {
        m.counter_name
            .iter()
            .position(|n| n == name)
            .map(|i| m.counter_value[i])
    };
    // Its own counters (the clearance ones too: the config has a clearance section) and the
    // runtime's foreign_stack.
    assert_eq!(
        m.num_counters as usize,
        counters::ALL.len() + counters::CLEARANCE.len() + 1
    );
    assert_eq!(value(counters::CLEARANCE_ACTIVE), Some(0));
    assert_eq!(value(module_kit::identity::FOREIGN_STACK), Some(0));
    assert_eq!(value(counters::RESOLVED), Some(1));
    assert_eq!(value(counters::SCALED), Some(1));
    assert_eq!(value(counters::NO_STATE), Some(0));
    assert_eq!((m.messages_in, m.messages_out), (2, 3));
}

#[test]
fn the_scenarios_posture_reaches_the_resolver() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scenario_file, config) = write_variant(
        dir.path(),
        "thesis-sim",
        &[(
            "position_margin: Deg(5))",
            "position_margin: Deg(5), posture: (gain: 2, target: [\
             Deg([80, 90, -90, 30, 10, 0, 0]), Deg([-80, 90, -90, -30, -10, 0, 0])]))",
        )],
        "",
    );
    let s = scenario_at(&scenario_file);
    assert!(s.spec.resolution.posture.is_some());
    let mut h = harness_from(&config, RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    // No request: the posture term alone moves the joints, in the task's null space.
    let state = initial_state(&s, 0);
    let velocity = [[0.0; 3]; 2];
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
    for (i, c) in commands.iter().enumerate() {
        assert!(
            c.velocity.iter().any(|v| v.abs() > 0.01),
            "self-motion: {c:?}"
        );
        let got = achieved(&state.arms[i], &c.velocity, 3);
        assert!(
            got.iter().all(|v| v.abs() < 1e-9),
            "the tool stays: {got:?}"
        );
    }
    // A held stack publishes zero without resolving, posture or not.
    h.control(StackControl::COMMAND_HOLD, "", "");
    send(&mut h, &initial_state(&s, 1), &velocity);
    let (commands, status) = out.one();
    assert_zero(
        &commands,
        &status,
        ResolutionStatus::FLAG_HOLD,
        ArmCommand::FLAG_HOLD,
    );
}

#[test]
fn tightened_speed_limits_are_the_ones_used() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Every limit halved to 10°/s, and the left elbow down to 5°/s.
    let (scenario_file, config) = write_variant(
        dir.path(),
        "dumbo-exp1",
        &[],
        "    velocity_limit_factor: 0.5,\n    limits: [(arm: \"left_arm\", \
         velocity_max: Deg([20, 20, 20, 5, 20, 20, 20]))],\n",
    );
    let s = scenario_at(&scenario_file);
    let mut h = harness_from(&config, RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    let state = initial_state(&s, 0);
    let velocity = [[0.3, 0.1, 0.0], [-0.2, 0.3, 0.0]];
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    let limits = [[10.0 * DEG, 5.0 * DEG], [10.0 * DEG, 10.0 * DEG]];
    let own: Vec<f64> = (0..2)
        .map(|i| {
            let qd = dumbo_inverse(&state, i, velocity[i]);
            (limits[i][0] / qd[0].abs()).min(limits[i][1] / qd[1].abs())
        })
        .collect();
    let common = own[0].min(own[1]);
    assert!(common < 1.0);
    assert!(
        (status.scale - common).abs() < 1e-12 * common,
        "{} vs {common}",
        status.scale
    );
    for (i, c) in commands.iter().enumerate() {
        assert!(c.velocity[1].abs() <= limits[i][0] && c.velocity[3].abs() <= limits[i][1]);
    }
}

/// |u| no arm can follow (a forged or broken planner's): ‖u‖² overflows from |u| ≈ 1.3e154 on.
/// Every published number stays finite: the task error is ‖J q̇ − u‖ computed without the
/// overflow (saturated at f64::MAX beyond it), the commands are the limits-scaled solve or a
/// flagged zero. The same for a Jacobian whose J Jᵀ overflows.
#[test]
fn huge_requests_and_jacobians_publish_only_finite_values() {
    for name in ["dumbo-exp1", "thesis-sim"] {
        let s = scenario(name);
        let mut h = harness(name, RunMode::Lockstep);
        let out = Outputs::new(&h, &s);
        let mut seq = 0;
        for m in [1e155, 1e200, 1e300, f64::MAX] {
            for velocity in [
                [[m, m, 0.0], [0.01, 0.0, 0.0]],
                [[-m, 0.0, m], [0.0, -m, -m]],
            ] {
                let state = initial_state(&s, seq);
                seq += 1;
                send(&mut h, &state, &velocity);
                let (commands, status) = out.one();
                let what = format!("{name}, |u| = {m:e}: {status:?}\n{commands:?}");
                assert_all_finite(&commands, &status);
                let huge = velocity[0][0].abs() == m;
                // Nothing of a request beyond every limit is achieved: the error is about |u|
                // (saturated at f64::MAX), never inf, never 0.
                let error = status.arms[0].task_error;
                if huge {
                    assert!(error >= 0.99 * m.min(f64::MAX), "{what}");
                }
                if status.flags & ResolutionStatus::FLAG_NON_FINITE == 0 {
                    assert_matches_reference(&s, &state, &velocity, &commands, &status);
                    assert_ne!(status.flags & ResolutionStatus::FLAG_SCALED, 0, "{what}");
                    assert!(status.scale > 0.0, "{what}");
                }
            }
        }

        // A Jacobian whose J Jᵀ overflows in its last diagonal entry only (joint 4 moves the
        // last task row by 1e200 m/rad and nothing else): the solve would go through with an
        // infinite pivot and answer garbage. And joint positions far beyond any limit.
        let mut state = initial_state(&s, seq);
        let last = task_rows(&s).count() - 1;
        for r in 0..last {
            state.arms[0].jacobian[r][3] = 0.0;
        }
        state.arms[0].jacobian[last][3] = 1e200;
        state.arms[1]
            .joint_position
            .iter_mut()
            .for_each(|q| *q = 1e300);
        send(&mut h, &state, &[[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]);
        let (commands, status) = out.one();
        // J Jᵀ overflows: no solve to trust, a flagged zero on the arm it came from.
        assert_zero(
            &commands,
            &status,
            ResolutionStatus::FLAG_NON_FINITE,
            ArmCommand::FLAG_SAFE_ZERO,
        );
        assert_eq!(status.arms[0].flags, ResolutionStatus::FLAG_NON_FINITE);
    }
}

/// The accepted windows of EE_STATE (kinematics) and EE_VELOCITY_COMMAND (the planner)
/// (docs/architecture.md#accepted-windows), in both modes: forged states and commands with
/// seq +1e9, utime +1e12, seq −5, a repeated seq with another utime, and a plausible next one
/// from an instance nobody heard are each one bad input with nothing published, and the
/// genuine pairs go on being resolved; kinematics restarting (a live new instance, seqs from 0)
/// is a new baseline of both streams; after a reset any first pair is.
#[test]
fn forged_states_and_commands_are_bad_input_and_genuine_ones_go_on() {
    const PLANNER: i64 = 902;
    const RESTARTED: i64 = 903;
    let s = scenario("dumbo-exp1");
    let v = [[0.01, 0.0, 0.0]; 2];
    for mode in [RunMode::Lockstep, RunMode::Realtime] {
        let mut h = harness("dumbo-exp1", mode);
        let out = Outputs::new(&h, &s);
        h.hear_instance(KINEMATICS, ModuleStatus::STATE_RUNNING);
        h.hear_instance(PLANNER, ModuleStatus::STATE_RUNNING);
        h.step();
        let state = |kinematics, seq| {
            let mut st = initial_state(&s, seq);
            st.instance = kinematics;
            st
        };
        let cmd = |st: &EeState| {
            let mut c = command(st, &v);
            c.instance = PLANNER;
            c
        };
        let genuine = |h: &mut Harness<Module>, kinematics, seq| {
            let st = state(kinematics, seq);
            h.publish("EE_STATE", &st);
            h.publish("EE_VELOCITY_COMMAND", &cmd(&st));
            h.step();
            let (commands, status) = out.one();
            assert_matches_reference(&s, &st, &v, &commands, &status);
        };
        genuine(&mut h, KINEMATICS, 10);
        genuine(&mut h, KINEMATICS, 11);
        let mut seq = 12;
        let bad = |h: &Harness<Module>| h.context().counters().bad_inputs;
        for what in ["seq +1e9", "utime +1e12", "seq -5", "repeat", "unknown"] {
            let mut st = state(KINEMATICS, seq);
            match what {
                "seq +1e9" => st.seq += 1_000_000_000,
                "utime +1e12" => st.utime += 1_000_000_000_000,
                "seq -5" => st.seq -= 6,
                "repeat" => {
                    st.seq -= 1;
                    st.utime += 7;
                }
                _ => st.instance = 666,
            }
            let before = bad(&h);
            h.publish("EE_STATE", &st);
            h.step();
            let mut c = cmd(&st);
            if what == "unknown" {
                c.instance = 667;
            }
            h.publish("EE_VELOCITY_COMMAND", &c);
            h.step();
            assert!(out.is_empty(), "{mode:?}: nothing published for {what}");
            assert_eq!(
                bad(&h),
                before + 2,
                "{mode:?}: the state and command of {what}"
            );
            genuine(&mut h, KINEMATICS, seq);
            seq += 1;
        }

        // kinematics restarts: its seqs from 0, the planner's follow.
        h.hear_instance(KINEMATICS, ModuleStatus::STATE_STOPPED);
        h.hear_instance(RESTARTED, ModuleStatus::STATE_RUNNING);
        h.step();
        let mut st = state(RESTARTED, 0);
        // Its arms' lineage goes on.
        st.utime = initial_state(&s, seq).utime;
        h.publish("EE_STATE", &st);
        h.publish("EE_VELOCITY_COMMAND", &cmd(&st));
        h.step();
        let (commands, _) = out.one();
        assert!(
            commands.iter().all(|c| c.seq == 0 && c.arm_seq >= 0),
            "{mode:?}"
        );
        let old = state(KINEMATICS, seq + 1);
        h.publish("EE_STATE", &old);
        h.step();
        assert_eq!(bad(&h), 11, "{mode:?}: the old kinematics is out");

        // A reset: the next pair is the first, whatever its seq.
        h.control(StackControl::COMMAND_RESET, "", "new run");
        h.step();
        genuine(&mut h, 4242, 3);
        genuine(&mut h, 4242, 4);
        assert_eq!(bad(&h), 11, "{mode:?}");
    }
}

/// The elbows scenario's goal pose: the right hand inside the left forearm (−0.037 m), the
/// right end-effector asked to go on deeper. Distances are reported; the clearance slows the
/// formation to a stop (σ = 0, no redundancy with joints 2 and 4) and, with the planner's
/// margin of an earlier seq below stop_margin, stops: zero, FLAG_CLEARANCE_STOP, a latched
/// fault, and every later command zero too. A margin of the command's own seq is not used (the
/// planner publishes it after the command), and a large margin does not stop.
#[test]
fn the_clearance_stop_needs_a_slowed_formation_and_an_earlier_low_margin() {
    let s = scenario("elbows");
    let q: Vec<Vec<f64>> = s.goal_q.clone();
    let deeper = [[0.0, 0.0, 0.0], [-0.05, -0.044, 0.0]];
    let margin = |seq: i64, m: f64| PlannerStatus {
        seq,
        num_components: 1,
        e: vec![0.0],
        rho: vec![1.0],
        eps: vec![0.0],
        margin: vec![m],
        margin_m: vec![m],
        min_margin: m,
        min_margin_m: m,
        ..Default::default()
    };
    for (status_seq, value, stops) in [(0, 0.05, true), (1, 0.05, false), (0, 0.5, false)] {
        let mut h = harness("elbows", RunMode::Lockstep);
        let out = Outputs::new(&h, &s);
        h.publish("PLANNER_STATUS", &margin(status_seq, value));
        send(&mut h, &ee_state(&s, 1, &q), &deeper);
        let (commands, status) = out.one();
        assert!(status.min_distance < 0.0, "{status:?}");
        assert_eq!(status.closest_pair, "left_arm.forearm–right_arm.hand");
        assert_eq!(status.arms[1].closest_pair, status.closest_pair);
        let stopped = status.flags & ResolutionStatus::FLAG_CLEARANCE_STOP != 0;
        assert_eq!(
            stopped, stops,
            "status {status_seq} margin {value}: {status:?}"
        );
        if stops {
            assert!(
                commands
                    .iter()
                    .all(|c| c.velocity.iter().all(|&v| v == 0.0))
            );
            h.advance(Duration::from_millis(1001));
            let m = last_module_status(&h);
            assert_eq!(m.state, ModuleStatus::STATE_FAULTED);
            assert!(m.last_error.contains("clearance stop"), "{}", m.last_error);
            // Latched: a harmless command later is zero with the flag too.
            send(&mut h, &ee_state(&s, 2, &q), &[[0.0; 3]; 2]);
            let (_, later) = out.one();
            assert!(later.flags & ResolutionStatus::FLAG_CLEARANCE_STOP != 0);
        } else {
            assert!(
                status.flags & ResolutionStatus::FLAG_CLEARANCE_SCALED != 0
                    && status.clearance_scale < 1.0,
                "{status:?}"
            );
        }
    }
}

/// exp1 with the link–obstacle pairs on (`clearance.obstacles`, the shoulders excluded): along
/// the experiment's own joint path the right hand sweeps into the obstacle's vertical capsule
/// while the tool point passes it. At 3 cm from it, asked on along that path, the module names
/// the pair (`right_arm.hand–obstacle[0]`, overall and for the right arm), slows the formation
/// (σ < 1, the damper binds: no redundancy with joints 2 and 4), and the distance after the
/// step, recomputed from the commanded joints, stays above d_s. The shipped exp1 config (no
/// `obstacles` section) leaves the same command alone.
#[test]
fn a_link_nearing_an_obstacle_is_named_and_slowed() {
    use dualarm_math::distance::Distances;
    use nalgebra::SVector;
    let dir = tempfile::tempdir().expect("temp dir");
    let (scenario_file, config) = write_variant(
        dir.path(),
        "dumbo-exp1",
        &[],
        "    clearance: (enabled: true, safety: 0.02, influence: 0.05, gain: 0.1, obstacles: \
         (exclusions: [(link: \"left_arm.shoulder\"), (link: \"right_arm.shoulder\")])),\n",
    );
    let s = scenario_at(&scenario_file);
    let obstacles = s.obstacle_capsules();
    let geometry = s.robot.link_geometry::<7>(&obstacles).expect("7 joints");
    let hand = geometry
        .pairs()
        .iter()
        .position(|p| s.robot.pair_name(p) == "right_arm.hand–obstacle[0]")
        .expect("the pair");
    let mut distances = Distances::new(&geometry);
    let mut distance = |q: &[Vec<f64>]| {
        let q: Vec<SVector<f64, 7>> = q.iter().map(|a| SVector::from_column_slice(a)).collect();
        distances.update(&geometry, &q, 0.0).expect("finite");
        distances.pairs()[hand].distance
    };
    // The path from the start to the goal angles, in steps of 1e-4 of it, to 3 cm.
    let at = |t: f64| -> Vec<Vec<f64>> {
        s.initial_q
            .iter()
            .zip(&s.goal_q)
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x + (y - x) * t).collect())
            .collect()
    };
    let t = (0..10_000)
        .map(|k| k as f64 * 1e-4)
        .find(|&t| distance(&at(t)) < 0.03)
        .expect("the hand reaches the obstacle on the path");
    let q = at(t);
    let d = distance(&q);
    // The right tool point's velocity along the path, 0.1 m/s; the left arm holds.
    let fk = |q: &[f64]| s.robot.arms()[1].chain().fk_jacobian(q).expect("fk").0;
    let ahead = fk(&at(t + 1e-4)[1]).translation.vector - fk(&q[1]).translation.vector;
    let u = ahead.normalize() * 0.1;
    let velocity = [[0.0; 3], [u.x, u.y, 0.0]];
    let state = ee_state(&s, 0, &q);

    let mut plain = harness("dumbo-exp1", RunMode::Lockstep);
    let plain_out = Outputs::new(&plain, &s);
    send(&mut plain, &state, &velocity);
    let (commands, status) = plain_out.one();
    assert_matches_reference(&s, &state, &velocity, &commands, &status);
    assert!(!status.closest_pair.contains("obstacle"), "{status:?}");

    let mut h = harness_from(&config, RunMode::Lockstep);
    let out = Outputs::new(&h, &s);
    send(&mut h, &state, &velocity);
    let (commands, status) = out.one();
    assert_eq!(status.closest_pair, "right_arm.hand–obstacle[0]");
    assert_eq!(status.arms[1].closest_pair, status.closest_pair);
    assert!((status.min_distance - d).abs() < 1e-12, "{status:?} vs {d}");
    assert!(
        status.flags & ResolutionStatus::FLAG_CLEARANCE_SCALED != 0
            && status.clearance_scale < 1.0
            && status.active_constraints == 1,
        "{status:?}"
    );
    let next: Vec<Vec<f64>> = q
        .iter()
        .zip(&commands)
        .map(|(qa, c)| {
            qa.iter()
                .zip(&c.velocity)
                .map(|(x, v)| x + v * 0.01)
                .collect()
        })
        .collect();
    let after = distance(&next);
    assert!(
        after >= 0.02 && after < d,
        "from {d} m to {after} m (d_s = 0.02 m)"
    );
}
