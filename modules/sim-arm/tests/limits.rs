//! The robot description's limits as a real arm applies them: speeds clamped, positions
//! stopped, braked joints held; what was applied is what is reported.

mod common;

use common::*;
use lcmtypes::dualarm::ArmStatus;

/// dumbo: 100 Hz, every joint ≤ 20°/s, joints 2 and 4 within ±120°, only 2 and 4 actuated.
const T: f64 = 0.01;

fn dumbo() -> Rig {
    Rig::lockstep(load(&config_file("dumbo-exp1")))
}

fn vmax() -> f64 {
    20f64.to_radians()
}

fn braked(q: &[f64]) -> [f64; 5] {
    [q[0], q[2], q[4], q[5], q[6]]
}

#[test]
fn speeds_beyond_the_limit_are_clamped_and_reported() {
    let mut r = dumbo();
    let q0 = r.h.module().position(0).to_vec();
    // Joint 2 asks for 1 rad/s (limit 0.349), joint 4 for 0.1 rad/s (fine).
    r.answer(
        0,
        &[0.0, 1.0, 0.0, 0.1, 0.0, 0.0, 0.0],
        &[0.0, -1.0, 0.0, -0.1, 0.0, 0.0, 0.0],
    );
    let l = r.last(0);
    assert_eq!(l.flags, ArmStatus::FLAG_VELOCITY_LIMITED);
    assert_eq!(l.limited_joints, 1 << 1, "joint 2 only");
    assert_eq!(
        l.velocity,
        vec![0.0, vmax(), 0.0, 0.1, 0.0, 0.0, 0.0],
        "what was applied"
    );
    assert_eq!(
        l.commanded_velocity,
        vec![0.0, 1.0, 0.0, 0.1, 0.0, 0.0, 0.0],
        "what was asked"
    );
    assert_close(
        &[l.position[1], l.position[3]],
        &[q0[1] + vmax() * T, q0[3] + 0.1 * T],
        1e-15,
        "q",
    );
    let rt = r.last(1);
    assert_eq!(
        (rt.flags, rt.limited_joints),
        (ArmStatus::FLAG_VELOCITY_LIMITED, 1 << 1)
    );
    assert_eq!(rt.velocity[1], -vmax(), "the sign is kept");
    // Within the limits again: flags clear.
    r.answer(1, &[0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 7]);
    assert_eq!((r.last(0).flags, r.last(0).limited_joints), (0, 0));

    // thesis-sim: 100 rad/s.
    let mut r = Rig::lockstep(load(&config_file("thesis-sim")));
    r.answer(0, &[150.0, 0.0, 0.0, -99.0, 0.0, 0.0, -101.0], &[0.0; 7]);
    let l = r.last(0);
    assert_eq!(l.velocity, vec![100.0, 0.0, 0.0, -99.0, 0.0, 0.0, -100.0]);
    assert_eq!(l.limited_joints, (1 << 0) | (1 << 6));
    assert_eq!(l.flags, ArmStatus::FLAG_VELOCITY_LIMITED);
}

#[test]
fn a_joint_stops_at_its_position_limit_and_can_leave_it() {
    let mut r = dumbo();
    let q0 = r.h.module().position(0).to_vec();
    let limit = 120f64.to_radians();
    // Joint 2 at exactly its speed limit from 10° towards +120°: 110° at 0.2° per step,
    // about 550 steps.
    let left = [0.0, vmax(), 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut k = 0;
    let mut previous = q0[1];
    let hit = loop {
        r.answer(k, &left, &[0.0; 7]);
        k += 1;
        let s = r.last(0);
        assert_eq!(braked(&s.position), braked(&q0), "braked joints stay put");
        if has(&s, ArmStatus::FLAG_POSITION_LIMITED) {
            break (k, s, previous);
        }
        assert_eq!(s.flags, 0, "at the speed limit is not beyond it");
        assert_eq!(s.velocity[1], vmax());
        previous = s.position[1];
        assert!(k < 600, "never reached the limit");
    };
    let (steps, s, before) = hit;
    let analytic = (limit - q0[1]) / (vmax() * T);
    // The step that would pass the limit; rounding of the sum may leave the one at the
    // analytic count just short of it.
    let n = steps as f64;
    assert!(
        (analytic - 1e-6..=analytic + 1.0 + 1e-6).contains(&n),
        "{steps} steps, analytic {analytic}"
    );
    assert_eq!(s.position[1], limit, "stopped exactly at the limit");
    assert_eq!(s.limited_joints, 1 << 1);
    assert_eq!(s.flags, ArmStatus::FLAG_POSITION_LIMITED);
    assert!(
        (s.velocity[1] - (limit - before) / T).abs() < 1e-9,
        "applied: up to the limit"
    );
    assert!(s.velocity[1] >= 0.0 && s.velocity[1] <= vmax());
    // Further out: stays, reports zero applied velocity.
    r.answer(k, &left, &[0.0; 7]);
    k += 1;
    let s = r.last(0);
    assert_eq!((s.position[1], s.velocity[1]), (limit, 0.0));
    assert_eq!(
        (s.flags, s.limited_joints),
        (ArmStatus::FLAG_POSITION_LIMITED, 1 << 1)
    );
    // Back in: moves, nothing limited.
    r.answer(k, &[0.0, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 7]);
    let s = r.last(0);
    assert_close(
        &[s.position[1]],
        &[limit - 0.1 * T],
        1e-15,
        "left the limit",
    );
    assert_eq!((s.flags, s.limited_joints), (0, 0));
}

#[test]
fn speed_and_position_limits_on_one_joint_set_both_flags() {
    let mut r = dumbo();
    let limit = -120f64.to_radians();
    let mut k = 0;
    // Joint 4 (left, from −10°) at −5 rad/s: clamped to 20°/s every step, then stopped.
    loop {
        r.answer(k, &[0.0, 0.0, 0.0, -5.0, 0.0, 0.0, 0.0], &[0.0; 7]);
        k += 1;
        let s = r.last(0);
        assert!(has(&s, ArmStatus::FLAG_VELOCITY_LIMITED));
        assert_eq!(s.limited_joints, 1 << 3);
        if has(&s, ArmStatus::FLAG_POSITION_LIMITED) {
            assert_eq!(s.position[3], limit);
            break;
        }
        assert!(k < 600);
    }
    let n = k as f64;
    assert!(
        (550.0 - 1e-6..=551.0 + 1e-6).contains(&n),
        "{k} steps for 110° at 0.2° per step"
    );
}

#[test]
fn a_braked_joint_commanded_to_move_is_refused() {
    let mut r = dumbo();
    let q0 = r.h.module().position(0).to_vec();
    // Joint 1 is braked in dumbo-exp1.
    r.answer(0, &[0.1, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 7]);
    assert_eq!(r.bad_inputs(), 1);
    assert_eq!(
        r.h.module().seq(),
        0,
        "no step without a valid left command"
    );
    let e = &r.h.context().counters();
    assert_eq!(e.bad_inputs, 1);
    r.send(0, 0, &[0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]);
    r.h.step();
    let s = r.last(0);
    assert_eq!(s.seq, 1);
    assert_eq!(braked(&s.position), braked(&q0));
    assert_close(&[s.position[1]], &[q0[1] + 0.2 * T], 1e-15, "joint 2 moved");
}
