//! Bad input on the command channels: counted, not applied, never published back, and the
//! module keeps running.

mod common;

use std::time::Duration;

use common::*;
use lcmtypes::Message;
use lcmtypes::dualarm::{ArmCommand, ArmStatus, StackControl};
use module_kit::State;

const V: [f64; 7] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
const RETRY: Duration = Duration::from_millis(500);

fn thesis() -> Rig {
    Rig::lockstep(load(&config_file("thesis-sim")))
}

fn all_finite(s: &ArmStatus) -> bool {
    s.position
        .iter()
        .chain(&s.velocity)
        .chain(&s.commanded_velocity)
        .all(|x| x.is_finite())
        && s.command_age.is_finite()
}

#[test]
fn non_finite_commands_are_refused_and_flagged() {
    let mut r = thesis();
    for (i, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
        .into_iter()
        .enumerate()
    {
        let mut v = V;
        v[i + 2] = bad;
        r.answer(0, &v, &V);
        assert_eq!(r.bad_inputs(), i as i64 + 1);
    }
    assert_eq!(r.h.module().seq(), 0, "not applied: no step");
    r.advance(RETRY);
    let (l, rt) = (r.last(0), r.last(1));
    assert!(has(&l, ArmStatus::FLAG_NON_FINITE_COMMAND), "{:b}", l.flags);
    assert!(
        !has(&rt, ArmStatus::FLAG_NON_FINITE_COMMAND),
        "only the arm that got it"
    );
    assert!(all_finite(&l) && all_finite(&rt));
    let ms_error = r.h.context().counters().bad_inputs;
    assert_eq!(ms_error, 3);
    // A valid command clears the flag and steps.
    r.send(0, 0, &V);
    r.h.step();
    let l = r.last(0);
    assert_eq!(l.seq, 1);
    assert!(!has(&l, ArmStatus::FLAG_NON_FINITE_COMMAND));
    assert_eq!(l.velocity, V.to_vec());
}

#[test]
fn wrong_joint_counts_and_arm_names_are_refused() {
    let mut r = thesis();
    let left = "LEFT_ARM_COMMAND";
    r.h.publish(left, &command("left_arm", 0, &V[..6]));
    r.h.publish(left, &command("left_arm", 0, &[0.0; 8]));
    r.h.publish(left, &command("left_arm", 0, &[]));
    r.h.publish(left, &command("right_arm", 0, &V));
    r.h.publish(left, &command("middle_arm", 0, &V));
    r.h.publish(left, &command("LEFT_ARM", 0, &V));
    r.h.publish(left, &command("left_arm", -1, &V));
    r.send(1, 0, &V);
    assert!(r.h.step().is_none());
    assert_eq!(r.bad_inputs(), 7);
    assert_eq!(r.h.module().seq(), 0, "no valid left command: no step");
    assert!(
        r.take(0).is_empty() && r.take(1).is_empty(),
        "nothing published for them"
    );
    r.send(0, 0, &V);
    r.h.step();
    assert_eq!(r.last(0).seq, 1, "still running");
    r.advance(Duration::from_millis(1001));
    let ms = r.module_status.last().expect("MODULE_STATUS");
    assert_eq!(ms.bad_inputs, 7);
    assert!(
        ms.last_error.contains("LEFT_ARM_COMMAND"),
        "{}",
        ms.last_error
    );
}

#[test]
fn garbage_and_wrong_types_are_decode_errors() {
    let mut r = thesis();
    let left = "LEFT_ARM_COMMAND";
    r.h.publish_raw(left, b"garbage");
    r.h.publish_raw(left, &[]);
    // A valid message of another type (wrong fingerprint).
    let status = ArmStatus::default().encode().expect("encode");
    r.h.publish_raw(left, &status);
    // A truncated command of the driver's stack.
    let good = ArmCommand {
        stack_id: r.h.stack_id(),
        ..command("left_arm", 0, &V)
    }
    .encode()
    .expect("encode");
    r.h.publish_raw(left, &good[..good.len() - 3]);
    assert!(r.h.step().is_none());
    assert_eq!(r.h.module().seq(), 0);
    r.answer(0, &V, &V);
    assert_eq!(r.last(0).seq, 1, "still running");
    r.advance(Duration::from_millis(1001));
    let ms = r.module_status.last().expect("MODULE_STATUS");
    assert_eq!(ms.decode_errors, 4);
    assert_eq!(
        ms.messages_in, 2,
        "only the decoded commands reach the module"
    );
    assert_eq!(r.h.state(), State::Running);
}

#[test]
fn a_command_on_another_arms_channel_never_moves_either_arm() {
    let mut r = thesis();
    // Both commands on the right arm's channel: the one naming left_arm is refused.
    r.h.publish("RIGHT_ARM_COMMAND", &command("left_arm", 0, &V));
    r.send(1, 0, &V);
    r.h.step();
    assert_eq!((r.bad_inputs(), r.h.module().seq()), (1, 0));
}

#[test]
fn stack_control_for_another_module_is_ignored() {
    let mut r = thesis();
    r.answer(0, &V, &V);
    r.h.control(StackControl::COMMAND_HOLD, "planner", "");
    r.h.step();
    r.answer(1, &V, &V);
    assert_eq!(r.last(0).seq, 2, "not held");
    r.h.control(StackControl::COMMAND_HOLD, "sim-arm", "");
    r.h.step();
    assert!(has(&r.last(0), ArmStatus::FLAG_HELD));
}
