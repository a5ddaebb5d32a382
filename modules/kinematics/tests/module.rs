//! The kinematics module on the memq harness: statuses in, EE_STATE out, in lockstep and in
//! real time, and every kind of bad input.

use std::path::PathBuf;
use std::time::Duration;

use dualarm_config::Arm;
use dualarm_kinematics::{COUNTER_RETRIES, COUNTER_STALE, COUNTER_SUPERSEDED, Kinematics, Setup};
use lcmtypes::Message;
use lcmtypes::dualarm::{ArmCommand, ArmStatus, EeState, ModuleStatus, StackControl};
use module_kit::{Collected, Harness, NoArgs, RunMode, State};
use nalgebra::{Matrix3, Matrix4, UnitQuaternion, Vector3};

fn config_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../config/kinematics/{name}.ron"))
}

/// The module's setup from a shipped config, loaded as the process loads it.
fn setup(name: &str) -> Setup {
    module_kit::load_setup::<Kinematics>(&config_path(name), &NoArgs {})
        .expect("the shipped config loads")
        .0
}

/// A module under test and what it publishes.
struct Rig {
    h: Harness<Kinematics>,
    ee: Collected<EeState>,
    setup: Setup,
}

impl Rig {
    fn new(scenario: &str, mode: RunMode) -> Rig {
        let setup = setup(scenario);
        let h = Harness::with_mode(setup.clone(), "kinematics", mode).expect("module starts");
        let ee = h.collect::<EeState>("EE_STATE");
        Rig { h, ee, setup }
    }

    fn arm(&self, i: usize) -> &Arm {
        &self.setup.scenario.robot.arms()[i]
    }

    fn channel(&self, i: usize) -> String {
        self.arm(i).status_channel()
    }

    fn status(&self, i: usize, seq: i64, utime: i64, q: &[f64]) -> ArmStatus {
        status(self.arm(i).name(), seq, utime, q)
    }

    /// Publishes arm `i`'s status on its channel and lets the module handle it.
    fn send(&mut self, i: usize, status: &ArmStatus) {
        let channel = self.channel(i);
        self.h.publish(&channel, status);
        assert!(self.h.step().is_none(), "the module keeps running");
    }

    /// Arm `i` at the scenario's initial joints with the given seq.
    fn send_initial(&mut self, i: usize, seq: i64, utime: i64) {
        let q = self.setup.scenario.initial_q[i].clone();
        let s = self.status(i, seq, utime, &q);
        self.send(i, &s);
    }

    fn bad_inputs(&self) -> i64 {
        self.h.context().counters().bad_inputs
    }

    fn counter(&self, name: &str) -> i64 {
        self.h.context().counter(name)
    }

    /// The MODULE_STATUS published after the next 1 Hz period.
    fn module_status(&mut self) -> ModuleStatus {
        self.h.advance(Duration::from_millis(1001));
        self.h.statuses().last().cloned().expect("a status")
    }
}

fn status(arm: &str, seq: i64, utime: i64, q: &[f64]) -> ArmStatus {
    let n = q.len();
    ArmStatus {
        utime,
        seq,
        host_utime: 0,
        arm_name: arm.to_string(),
        mode: ArmStatus::MODE_LOCKSTEP,
        num_joints: n as i32,
        position: q.to_vec(),
        velocity: vec![0.0; n],
        commanded_velocity: vec![0.0; n],
        command_seq: -1,
        command_age: -1.0,
        ..Default::default()
    }
}

/// Craig's modified-DH link transform (Craig 3.6), written out: the test's own FK.
fn craig(alpha: f64, a: f64, theta: f64, d: f64) -> Matrix4<f64> {
    let (sa, ca) = alpha.sin_cos();
    let (st, ct) = theta.sin_cos();
    #[rustfmt::skip]
    let t = Matrix4::new(
        ct,      -st,      0.0,  a,
        st * ca, ct * ca, -sa,  -sa * d,
        st * sa, ct * sa,  ca,   ca * d,
        0.0,     0.0,      0.0,  1.0,
    );
    t
}

/// Tool pose of `arm` at `q` as a 4 × 4 matrix, by plain matrix products of the rows.
fn reference_fk(arm: &Arm, q: &[f64]) -> Matrix4<f64> {
    let chain = arm.chain();
    let mut t = chain.base().to_homogeneous();
    for (j, &qi) in chain.joints().iter().zip(q) {
        t *= craig(j.alpha, j.a, qi + j.offset, j.d);
    }
    t * chain.tool().to_homogeneous()
}

fn position_of(t: &Matrix4<f64>) -> Vector3<f64> {
    Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])
}

fn rotation_of(t: &Matrix4<f64>) -> Matrix3<f64> {
    t.fixed_view::<3, 3>(0, 0).into_owned()
}

/// Central finite differences of [`reference_fk`]: column j is [dp/dq_j; ω_j] with ω_j the
/// rotation vector of R(q + h e_j) R(q − h e_j)ᵀ over 2h.
fn reference_jacobian(arm: &Arm, q: &[f64]) -> Vec<[f64; 6]> {
    let h = 1e-5;
    (0..q.len())
        .map(|j| {
            let mut plus = q.to_vec();
            let mut minus = q.to_vec();
            plus[j] += h;
            minus[j] -= h;
            let (tp, tm) = (reference_fk(arm, &plus), reference_fk(arm, &minus));
            let v = (position_of(&tp) - position_of(&tm)) / (2.0 * h);
            // For the small rotation dR, (dR − dRᵀ)/2 is [sin θ · axis]ₓ: its vee is the
            // rotation vector to O(θ³), without acos's loss of precision near 1.
            let dr = rotation_of(&tp) * rotation_of(&tm).transpose();
            let skew = (dr - dr.transpose()) * 0.5;
            let w = Vector3::new(skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]) / (2.0 * h);
            [v.x, v.y, v.z, w.x, w.y, w.z]
        })
        .collect()
}

/// Every field of an EE_STATE entry against the test's own kinematics of `arm` at `q`.
fn check_entry(state: &EeState, i: usize, arm: &Arm, q: &[f64]) {
    let e = &state.arms[i];
    assert_eq!(e.arm_name, arm.name());
    assert_eq!(e.num_joints as usize, q.len());
    assert_eq!(e.joint_position, q);
    let t = reference_fk(arm, q);
    let p = position_of(&t);
    for k in 0..3 {
        assert!(
            (e.position[k] - p[k]).abs() < 1e-12,
            "{:?} vs {p}",
            e.position
        );
    }
    let [w, x, y, z] = e.orientation;
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    assert!((norm - 1.0).abs() < 1e-12, "quaternion norm {norm}");
    let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let diff = (r.to_rotation_matrix().into_inner() - rotation_of(&t)).norm();
    assert!(diff < 1e-12, "orientation differs by {diff}");
    let fd = reference_jacobian(arm, q);
    for (col, expected) in fd.iter().enumerate() {
        for (row, value) in expected.iter().enumerate() {
            let got = e.jacobian[row][col];
            assert!(
                (got - value).abs() < 1e-8,
                "{} J[{row}][{col}] = {got}, finite differences {value}",
                arm.name()
            );
        }
    }
}

fn assert_close(got: [f64; 3], expected: [f64; 3], tol: f64) {
    for k in 0..3 {
        assert!(
            (got[k] - expected[k]).abs() <= tol,
            "{got:?} vs {expected:?}"
        );
    }
}

/// The same message apart from host_utime (the publish time, diagnostics only).
fn same_content(a: &EeState, b: &EeState) -> bool {
    let mut b = b.clone();
    b.host_utime = a.host_utime;
    *a == b
}

#[test]
fn thesis_sim_start_joints_give_the_spec_positions_and_jacobians() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    // Right first: the output is in robot order whatever the arrival order.
    rig.send_initial(1, 0, 0);
    assert!(rig.ee.is_empty(), "one arm is not a set");
    rig.send_initial(0, 0, 0);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    let s = &got[0];
    assert_eq!((s.seq, s.utime, s.num_arms, s.arms.len()), (0, 0, 2, 2));
    assert!(s.host_utime > 0, "monotonic µs at publish");
    assert_close(s.arms[0].position, [0.094569, 0.572825, 0.0], 1e-4);
    assert_close(s.arms[1].position, [0.094569, -0.572825, 0.0], 1e-4);
    for i in 0..2 {
        let q = rig.setup.scenario.initial_q[i].clone();
        check_entry(s, i, rig.arm(i), &q);
        assert_eq!((s.arms[i].arm_seq, s.arms[i].arm_utime), (0, 0));
    }
}

#[test]
fn dumbo_start_joints_give_the_experiment_start_points() {
    let mut rig = Rig::new("dumbo-exp1", RunMode::Lockstep);
    rig.send_initial(0, 0, 0);
    rig.send_initial(1, 0, 0);
    let s = rig.ee.last().expect("published");
    assert_close(s.arms[0].position, [-1.2133, 0.3230, 0.0], 1e-4);
    assert_close(s.arms[1].position, [1.2133, 0.3230, 0.0], 1e-4);
    for i in 0..2 {
        let q = rig.setup.scenario.initial_q[i].clone();
        check_entry(&s, i, rig.arm(i), &q);
    }
}

#[test]
fn varied_configurations_match_the_reference_kinematics_and_lineage() {
    let mut rig = Rig::new("dumbo-exp2", RunMode::Lockstep);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut random = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * std::f64::consts::PI
    };
    for k in 0..20i64 {
        let qs: Vec<Vec<f64>> = (0..2).map(|_| (0..7).map(|_| random()).collect()).collect();
        let utime = k * 10_000;
        let mut left = rig.status(0, 100 + k, utime, &qs[0]);
        left.flags = ArmStatus::FLAG_VELOCITY_LIMITED;
        // Different utimes within a set: EE_STATE takes the newest.
        let right = rig.status(1, 100 + k, utime + 7, &qs[1]);
        rig.send(0, &left);
        rig.send(1, &right);
        let s = rig.ee.take().pop().expect("one state per set");
        assert_eq!(s.seq, k, "EE seq advances by one per set");
        assert_eq!(s.utime, utime + 7);
        assert_eq!(
            (s.arms[0].arm_seq, s.arms[0].arm_utime, s.arms[0].arm_flags),
            (100 + k, utime, ArmStatus::FLAG_VELOCITY_LIMITED)
        );
        assert_eq!(
            (s.arms[1].arm_seq, s.arms[1].arm_utime, s.arms[1].arm_flags),
            (100 + k, utime + 7, 0)
        );
        for (i, q) in qs.iter().enumerate() {
            check_entry(&s, i, rig.arm(i), q);
        }
    }
}

#[test]
fn lockstep_retry_is_answered_with_the_same_state() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    rig.send_initial(0, 3, 600);
    rig.send_initial(1, 3, 600);
    let first = rig.ee.take();
    assert_eq!(first.len(), 1);
    assert_eq!(first[0].seq, 0);
    // sim-arm got no commands: it re-publishes status 3 for every arm.
    for i in 0..2 {
        let q = rig.setup.scenario.initial_q[i].clone();
        let mut retry = rig.status(i, 3, 600, &q);
        retry.flags = ArmStatus::FLAG_RETRY;
        retry.retries = 1;
        rig.send(i, &retry);
        if i == 0 {
            assert!(rig.ee.is_empty(), "a retry is a whole set too");
        }
    }
    let again = rig.ee.take();
    assert_eq!(again.len(), 1);
    assert_eq!(again[0].seq, 0, "same EE seq");
    assert!(
        same_content(&first[0], &again[0]),
        "{:?}\n{:?}",
        first[0],
        again[0]
    );
    assert_eq!(rig.counter(COUNTER_RETRIES), 1);
    // A second retry is answered as well.
    rig.send_initial(1, 3, 600);
    rig.send_initial(0, 3, 600);
    let third = rig.ee.take();
    assert_eq!(third.len(), 1);
    assert!(same_content(&first[0], &third[0]));
    assert_eq!(rig.counter(COUNTER_RETRIES), 2);
    // The next tick is a new state.
    rig.send_initial(0, 4, 800);
    rig.send_initial(1, 4, 800);
    let next = rig.ee.take();
    assert_eq!(next.len(), 1);
    assert_eq!((next[0].seq, next[0].utime), (1, 800));
    assert_eq!(rig.bad_inputs(), 0);
}

#[test]
fn lockstep_retry_with_moved_joints_is_refused() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    rig.send_initial(0, 0, 0);
    rig.send_initial(1, 0, 0);
    assert_eq!(rig.ee.take().len(), 1);
    let mut q = rig.setup.scenario.initial_q[0].clone();
    q[1] += 1e-3;
    let moved = rig.status(0, 0, 0, &q);
    rig.send(0, &moved);
    rig.send_initial(1, 0, 0);
    assert!(rig.ee.is_empty(), "a retry that moved is not the same set");
    assert_eq!(rig.bad_inputs(), 1);
    // The unchanged retry of the left arm completes the round.
    rig.send_initial(0, 0, 0);
    assert_eq!(rig.ee.take().len(), 1);
}

#[test]
fn a_newer_seq_supersedes_an_incomplete_set_and_older_statuses_are_refused() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    rig.send_initial(0, 5, 1000);
    assert!(rig.ee.is_empty());
    rig.send_initial(0, 6, 1200);
    rig.send_initial(1, 6, 1200);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].seq, 0);
    assert_eq!(got[0].utime, 1200);
    assert_eq!(
        (got[0].arms[0].arm_seq, got[0].arms[1].arm_seq),
        (6, 6),
        "both entries from seq 6"
    );
    assert_eq!(rig.counter(COUNTER_SUPERSEDED), 1);
    // The right arm's status 5 arrives late: older than the newest set.
    rig.send_initial(1, 5, 1000);
    assert!(rig.ee.is_empty());
    assert_eq!(rig.bad_inputs(), 1);
    let st = rig.module_status();
    assert_eq!(st.bad_inputs, 1);
    assert!(
        st.last_error.contains("older than the current set 6"),
        "{}",
        st.last_error
    );
    let counter = |name: &str| {
        st.counter_name
            .iter()
            .position(|n| n == name)
            .map(|i| st.counter_value[i])
    };
    assert_eq!(counter(COUNTER_SUPERSEDED), Some(1));
    assert_eq!(counter(COUNTER_RETRIES), Some(0));
    assert_eq!(counter(COUNTER_STALE), Some(0));
}

#[test]
fn lockstep_reads_no_clock() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    rig.send_initial(0, 0, 0);
    rig.h.advance(Duration::from_secs(10));
    rig.send_initial(1, 0, 0);
    assert_eq!(rig.ee.take().len(), 1, "max_status_age is real time only");
    assert_eq!(rig.bad_inputs(), 0);
}

#[test]
fn realtime_combines_the_latest_status_of_each_arm() {
    let mut rig = Rig::new("dumbo-exp1", RunMode::Realtime);
    let q0 = rig.setup.scenario.initial_q[0].clone();
    let q1 = rig.setup.scenario.initial_q[1].clone();
    // One process per arm: independent seqs and utimes.
    let s = rig.status(0, 10, 100_000, &q0);
    rig.send(0, &s);
    assert!(rig.ee.is_empty());
    let s = rig.status(1, 7, 105_000, &q1);
    rig.send(1, &s);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    assert_eq!((got[0].seq, got[0].utime), (0, 105_000));
    check_entry(&got[0], 0, rig.arm(0), &q0);
    check_entry(&got[0], 1, rig.arm(1), &q1);
    // Two from the left arm, none from the right: nothing; the newer left one is used.
    let mut q0b = q0.clone();
    q0b[3] += 0.01;
    let s = rig.status(0, 11, 110_000, &q0);
    rig.send(0, &s);
    let s = rig.status(0, 12, 120_000, &q0b);
    rig.send(0, &s);
    assert!(rig.ee.is_empty(), "the right arm has nothing new");
    let s = rig.status(1, 8, 115_000, &q1);
    rig.send(1, &s);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    assert_eq!((got[0].seq, got[0].utime), (1, 120_000));
    assert_eq!((got[0].arms[0].arm_seq, got[0].arms[1].arm_seq), (12, 8));
    check_entry(&got[0], 0, rig.arm(0), &q0b);
    // A repeated or older seq is refused in real time.
    let s = rig.status(1, 8, 115_000, &q1);
    rig.send(1, &s);
    let s = rig.status(0, 3, 30_000, &q0);
    rig.send(0, &s);
    assert_eq!(rig.bad_inputs(), 2);
    assert!(rig.ee.is_empty());
}

#[test]
fn realtime_refuses_a_stale_status_and_combines_fresh_ones() {
    let mut rig = Rig::new("dumbo-exp1", RunMode::Realtime);
    assert_eq!(rig.setup.max_status_age, Duration::from_millis(50));
    rig.send_initial(0, 1, 10_000);
    // Exactly max_status_age old is still accepted.
    rig.h.advance(Duration::from_millis(50));
    rig.send_initial(1, 1, 10_000);
    assert_eq!(rig.ee.take().len(), 1);
    rig.send_initial(0, 2, 20_000);
    rig.h.advance(Duration::from_millis(51));
    rig.send_initial(1, 2, 20_000);
    assert!(rig.ee.is_empty(), "the left status is 51 ms old");
    assert_eq!(rig.bad_inputs(), 1);
    assert_eq!(rig.counter(COUNTER_STALE), 1);
    // The right status is fresh and kept; a new left one completes the set.
    rig.send_initial(0, 3, 30_000);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    assert_eq!(
        (got[0].seq, got[0].arms[0].arm_seq, got[0].arms[1].arm_seq),
        (1, 3, 2)
    );
    let st = rig.module_status();
    assert_eq!(st.bad_inputs, 1);
    assert!(
        st.last_error.contains("max_status_age"),
        "{}",
        st.last_error
    );
    assert_eq!(rig.h.state(), State::Running);
}

#[test]
fn bad_inputs_are_counted_skipped_and_the_next_valid_set_is_served() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    let q0 = rig.setup.scenario.initial_q[0].clone();
    let q1 = rig.setup.scenario.initial_q[1].clone();
    // The left arm's valid status of seq 0 is in; then a bad one of the same seq must not
    // replace it.
    rig.send_initial(0, 0, 0);
    let mut nan = q0.clone();
    nan[2] = f64::NAN;
    let mut inf = q0.clone();
    inf[6] = f64::NEG_INFINITY;
    let left = rig.channel(0);
    let bad: Vec<(&str, ArmStatus, String)> = vec![
        (
            "six joints",
            status("left_arm", 0, 0, &q0[..6]),
            left.clone(),
        ),
        ("NaN", status("left_arm", 0, 0, &nan), left.clone()),
        ("-inf", status("left_arm", 0, 0, &inf), left.clone()),
        (
            "the right arm on the left channel",
            status("right_arm", 0, 0, &q1),
            left.clone(),
        ),
        (
            "an unknown arm",
            status("middle_arm", 0, 0, &q0),
            left.clone(),
        ),
        (
            "a negative seq",
            status("right_arm", -1, 0, &q1),
            rig.channel(1),
        ),
        (
            "eight joints",
            status("right_arm", 0, 0, &[0.0; 8]),
            rig.channel(1),
        ),
    ];
    let expected_errors = [
        "6 joint values",
        "joint 3 position is not finite",
        "joint 7 position is not finite",
        "arm `right_arm` on LEFT_ARM_STATUS",
        "unknown arm `middle_arm`",
        "negative seq -1",
        "8 joint values",
    ];
    for (k, ((what, msg, channel), error)) in bad.iter().zip(expected_errors).enumerate() {
        rig.h.publish(channel, msg);
        assert!(rig.h.step().is_none(), "{what}: still running");
        assert_eq!(rig.bad_inputs(), k as i64 + 1, "{what} counted");
        assert!(
            rig.h.context().counters().messages_in == k as i64 + 2,
            "{what}: delivered as a message"
        );
        assert!(rig.ee.is_empty(), "{what}: nothing published");
        let st = rig.module_status();
        assert!(st.last_error.contains(error), "{what}: {}", st.last_error);
        assert_eq!(st.state, ModuleStatus::STATE_RUNNING);
    }
    // Undecodable bytes: counted as decode errors, never delivered.
    rig.h.publish_raw(&left, b"not an arm status");
    let wrong_type = ArmCommand {
        num_joints: 1,
        velocity: vec![0.0],
        ..Default::default()
    };
    rig.h
        .publish_raw(&left, &wrong_type.encode().expect("encodes"));
    // A status of the module's stack, cut short.
    let status = ArmStatus {
        stack_id: rig.h.stack_id(),
        ..rig.status(0, 0, 0, &q0)
    };
    let mut truncated = status.encode().expect("encodes");
    truncated.truncate(truncated.len() / 2);
    rig.h.publish_raw(&left, &truncated);
    rig.h.step();
    let st = rig.module_status();
    assert_eq!(st.decode_errors, 3, "{st:?}");
    assert_eq!(st.bad_inputs, 7);
    assert_eq!(st.messages_in, 8);
    assert!(rig.ee.is_empty());
    // The valid right status of seq 0 completes the set with the left arm's valid status.
    rig.send_initial(1, 0, 0);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    check_entry(&got[0], 0, rig.arm(0), &q0);
    check_entry(&got[0], 1, rig.arm(1), &q1);
    assert_eq!(rig.h.state(), State::Running);
}

#[test]
fn a_faulted_arm_is_still_forwarded_with_its_flags() {
    let mut rig = Rig::new("dumbo-exp2", RunMode::Lockstep);
    let q = rig.setup.scenario.initial_q[1].clone();
    let mut faulted = rig.status(1, 0, 0, &q);
    faulted.flags = ArmStatus::FLAG_FAULT | ArmStatus::FLAG_HELD;
    faulted.fault = "module 14 lost".into();
    rig.send_initial(0, 0, 0);
    rig.send(1, &faulted);
    let s = rig.ee.last().expect("published");
    assert_eq!(
        s.arms[1].arm_flags,
        ArmStatus::FLAG_FAULT | ArmStatus::FLAG_HELD
    );
    assert_eq!(s.arms[0].arm_flags, 0);
    assert_eq!(rig.bad_inputs(), 0);
}

#[test]
fn hold_keeps_states_flowing_and_reset_accepts_a_restarted_seq() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    rig.h.control(StackControl::COMMAND_HOLD, "", "operator");
    rig.h.step();
    assert!(rig.h.context().is_held());
    // Held: the planner and joint-resolution answer with zero motion; they need the states.
    rig.send_initial(0, 9, 1800);
    rig.send_initial(1, 9, 1800);
    assert_eq!(rig.ee.take().len(), 1);
    rig.h.control(StackControl::COMMAND_RESUME, "", "");
    rig.h.step();
    rig.h.control(StackControl::COMMAND_RESET, "", "new run");
    rig.h.step();
    // The driver starts over at seq 0: accepted after a reset; the EE seq goes on.
    rig.send_initial(0, 0, 0);
    rig.send_initial(1, 0, 0);
    let got = rig.ee.take();
    assert_eq!(got.len(), 1);
    assert_eq!((got[0].seq, got[0].arms[0].arm_seq), (1, 0));
    assert_eq!(rig.bad_inputs(), 0);
    // Stop ends cleanly.
    rig.h.control(StackControl::COMMAND_STOP, "", "done");
    assert_eq!(rig.h.step().map(|e| e.code), Some(0));
}

#[test]
fn channels_come_from_the_config() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/thesis-sim.ron");
    let path = dir.path().join("kinematics.ron");
    std::fs::write(
        &path,
        format!(
            "(\n    scenario: {:?},\n    max_status_age: 0.02,\n    channels: (ee_state: \
             \"EE_X\", arm_status: {{\"right_arm\": \"R_STATUS\"}}),\n)\n",
            scenario.display().to_string()
        ),
    )
    .expect("write");
    let mut h = Harness::<Kinematics>::from_config(&path, &NoArgs {}).expect("loads");
    assert_eq!(
        h.module().status_channels(),
        ["LEFT_ARM_STATUS", "R_STATUS"]
    );
    let custom = h.collect::<EeState>("EE_X");
    let default = h.collect::<EeState>("EE_STATE");
    let (s, _) = module_kit::load_setup::<Kinematics>(&path, &NoArgs {}).expect("loads");
    assert_eq!(s.max_status_age, Duration::from_millis(20));
    let q = &s.scenario.initial_q;
    h.publish("LEFT_ARM_STATUS", &status("left_arm", 0, 0, &q[0]));
    h.publish("RIGHT_ARM_STATUS", &status("right_arm", 0, 0, &q[1]));
    h.step();
    assert!(
        custom.is_empty(),
        "the right arm's default channel is not read"
    );
    h.publish("R_STATUS", &status("right_arm", 0, 0, &q[1]));
    h.step();
    assert_eq!(custom.len(), 1);
    assert!(default.is_empty());
}

/// Joint positions far beyond any limit (a forged or broken status), up to f64::MAX rad:
/// the kinematics are bounded by the link lengths (the angles only enter sines and cosines),
/// so an EE_STATE with every number finite is published, with the joints as given.
#[test]
fn huge_joint_positions_give_a_finite_ee_state() {
    let mut rig = Rig::new("thesis-sim", RunMode::Lockstep);
    for (seq, m) in [1e155, -1e200, 1e300, f64::MAX, -f64::MAX]
        .into_iter()
        .enumerate()
    {
        let seq = seq as i64;
        let q0: Vec<f64> = (0..7).map(|j| if j % 2 == 0 { m } else { -m }).collect();
        let q1 = vec![m; 7];
        for (i, q) in [&q0, &q1].into_iter().enumerate() {
            let s = rig.status(i, seq, seq * 200, q);
            rig.send(i, &s);
        }
        let got = rig.ee.take();
        assert_eq!(got.len(), 1, "|q| = {m:e}: one EE_STATE");
        for a in &got[0].arms {
            let numbers = a
                .position
                .iter()
                .chain(&a.orientation)
                .chain(&a.joint_position)
                .chain(a.jacobian.iter().flatten());
            assert!(numbers.clone().all(|v| v.is_finite()), "|q| = {m:e}: {a:?}");
        }
        assert_eq!(got[0].arms[0].joint_position, q0);
    }
    assert_eq!(rig.bad_inputs(), 0);
}

/// The accepted window (docs/architecture.md#accepted-windows), in both modes: a genuine
/// driver (a live instance) at 5 kHz; forgeries of its statuses with seq +1e9, utime +1e12,
/// seq −5, its current seq again with other joints, and a plausible next status from an
/// instance nobody heard are each one bad input with nothing published, and the genuine
/// statuses go on being combined; a live instance's restart at seq 0 is a new baseline (the
/// old instance is out from then on), and after a reset any first status is.
#[test]
fn forged_seqs_and_utimes_are_bad_input_and_genuine_statuses_go_on() {
    const GENUINE: i64 = 7001;
    const RESTARTED: i64 = 7002;
    for mode in [RunMode::Lockstep, RunMode::Realtime] {
        let mut rig = Rig::new("thesis-sim", mode);
        rig.h.hear_instance(GENUINE, ModuleStatus::STATE_RUNNING);
        rig.h.step();
        let period = 200;
        let q = rig.setup.scenario.initial_q.clone();
        let at = |rig: &Rig, i: usize, instance: i64, seq: i64, utime: i64| {
            let mut s = rig.status(i, seq, utime, &q[i]);
            s.instance = instance;
            s
        };
        // Both arms' genuine status `seq`: one new EE_STATE with that arm seq.
        let genuine = |rig: &mut Rig, instance: i64, seq: i64, utime: i64| {
            for i in 0..2 {
                let s = at(rig, i, instance, seq, utime);
                rig.send(i, &s);
            }
            let got = rig.ee.take();
            assert_eq!(got.len(), 1, "{mode:?}: genuine seq {seq} combined");
            assert_eq!(
                (got[0].arms[0].arm_seq, got[0].arms[1].arm_seq),
                (seq, seq),
                "{mode:?}"
            );
            assert_eq!(got[0].arms[0].arm_instance, instance);
        };
        // The first status is a provisional baseline; the second, in its window, confirms it.
        genuine(&mut rig, GENUINE, 99, 99 * period);
        genuine(&mut rig, GENUINE, 100, 100 * period);
        let mut moved = q[0].clone();
        moved[1] += 0.1;
        let forgeries = [
            (
                "seq +1e9",
                at(&rig, 0, GENUINE, 1_000_000_100, 101 * period),
            ),
            (
                "utime +1e12",
                at(&rig, 0, GENUINE, 101, 100 * period + 1_000_000_000_000),
            ),
            ("seq -5", at(&rig, 0, GENUINE, 95, 95 * period)),
            ("an unknown instance", at(&rig, 0, 666, 101, 101 * period)),
            ("seq -1", at(&rig, 0, GENUINE, -1, 0)),
        ];
        let mut seq = 101;
        for (what, forged) in forgeries {
            let before = rig.bad_inputs();
            rig.send(0, &forged);
            assert_eq!(
                rig.bad_inputs(),
                before + 1,
                "{mode:?}: {what} is bad input"
            );
            assert!(rig.ee.is_empty(), "{mode:?}: nothing published for {what}");
            genuine(&mut rig, GENUINE, seq, seq * period);
            seq += 1;
        }
        // The current seq again with other joints (lockstep: a retry that moved; real time:
        // not newer).
        let mut repeated = at(&rig, 0, GENUINE, seq - 1, (seq - 1) * period);
        repeated.position = moved.clone();
        let before = rig.bad_inputs();
        rig.send(0, &repeated);
        rig.send(0, &repeated);
        assert_eq!(rig.bad_inputs(), before + 2, "{mode:?}: repeated seqs");
        assert!(rig.ee.is_empty());
        genuine(&mut rig, GENUINE, seq, seq * period);
        assert_eq!(rig.bad_inputs(), 7, "{mode:?}");

        // The driver restarts: the old instance stopped, a new one is live, from seq 0.
        rig.h.hear_instance(GENUINE, ModuleStatus::STATE_STOPPED);
        rig.h.hear_instance(RESTARTED, ModuleStatus::STATE_RUNNING);
        rig.h.step();
        genuine(&mut rig, RESTARTED, 0, 0);
        genuine(&mut rig, RESTARTED, 1, period);
        let stale = at(&rig, 0, GENUINE, seq + 1, (seq + 1) * period);
        rig.send(0, &stale);
        assert_eq!(rig.bad_inputs(), 8, "{mode:?}: the old instance is out");
        genuine(&mut rig, RESTARTED, 2, 2 * period);

        // After a reset the next status is the first, whoever sent it and whatever its seq.
        rig.h.control(StackControl::COMMAND_RESET, "", "new run");
        rig.h.step();
        genuine(&mut rig, 4242, 50, 0);
        genuine(&mut rig, 4242, 51, period);
        assert_eq!(rig.bad_inputs(), 8, "{mode:?}");
    }
}
