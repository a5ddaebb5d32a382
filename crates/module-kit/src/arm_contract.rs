//! The `<ARM>_STATUS`/`<ARM>_COMMAND` contract as a test suite every arm driver runs: what
//! [`crate::arm_endpoint`] promises, checked through a driver's messages on the harness.
//!
//! A driver's tests implement [`ContractDriver`] (how to start it, its period and timeouts,
//! its initial joints, a valid command) and invoke [`arm_contract_tests!`](crate::arm_contract_tests)
//! once, which makes one `#[test]` per property. What only one driver does (an ideal arm's
//! exact integration, a CAN driver's frames) stays in that driver's own tests.

use std::ops::DerefMut;
use std::time::Duration;

use lcmtypes::dualarm::{ArmCommand, ArmStatus, ModuleStatus, StackControl};

use crate::arm_endpoint::counters;
use crate::arm_rig::{ArmRig, assert_close, command, deterministic, has};
use crate::{Module, RunMode, State, channels};

/// A driver under the contract suite.
pub trait ContractDriver {
    type Module: Module;
    /// The driver on the harness, with the rig's collectors (it may own more, a temporary
    /// folder say).
    type Rig: DerefMut<Target = ArmRig<Self::Module>>;

    /// The driver started in `mode` (past its start-up, Running, before its first
    /// real-time tick), faulting after `max_retries` lockstep re-publications. Its arms are
    /// the rig's, in order.
    fn start(mode: RunMode, max_retries: u32) -> Self::Rig;
    /// Seq of its latest status.
    fn seq(module: &Self::Module) -> i64;
    /// The control period.
    fn period() -> Duration;
    /// Lockstep: how long a status waits for its commands before it is published again.
    fn retry_timeout() -> Duration;
    /// Real time: an arm whose latest accepted command is older than this stops.
    fn command_timeout() -> Duration;
    /// Real time: commands this soon after a run begins are ignored (zero: no guard).
    fn start_guard() -> Duration;
    /// Each arm's joints when the driver starts (rad).
    fn initial_joints() -> Vec<Vec<f64>>;
    /// How closely a status reports `initial_joints` (rad).
    const POSITION_TOLERANCE: f64;
    /// A reset puts the arms back at their initial joints (a simulation), or leaves them
    /// where they are (hardware).
    const RESET_TO_INITIAL: bool;
    /// A standing arm reports velocity 0 at once (an ideal arm); a real one reports what its
    /// readings say.
    const STANDS_AT_ONCE: bool;
    /// A valid command for arm `arm`: each actuated joint at `fraction` of its speed limit,
    /// signs alternating, braked joints 0.
    fn velocity(arm: usize, fraction: f64) -> Vec<f64>;
}

/// One `#[test]` per property of the contract, for the [`ContractDriver`] `$driver`.
#[macro_export]
macro_rules! arm_contract_tests {
    ($driver:ty) => {
        $crate::arm_contract_tests!(@each $driver;
            lockstep_starts_at_the_initial_joints_and_holds_until_a_command,
            lockstep_commands_for_seq_k_give_one_step_to_k_plus_1,
            lockstep_each_step_is_one_status_one_period_later,
            lockstep_a_command_for_another_seq_is_stale_not_an_error,
            lockstep_a_command_that_answers_no_status_is_never_stepped_with,
            lockstep_bad_commands_are_counted_and_never_applied,
            lockstep_a_missing_command_re_publishes_the_identical_status_after_the_retry_timeout,
            lockstep_max_retries_is_a_fault_until_reset,
            lockstep_no_fault_while_waiting_for_the_first_command,
            lockstep_two_identical_runs_give_identical_statuses,
            lockstep_hold_stops_stepping_and_resume_continues_the_run,
            lockstep_reset_mid_run_starts_a_new_run_with_a_new_seq,
            lockstep_stop_publishes_a_last_standing_status,
            realtime_ticks_at_the_rate_and_stands_until_the_first_command,
            realtime_each_tick_takes_the_latest_command,
            realtime_a_late_tick_is_one_status_and_counts_the_overrun,
            realtime_the_watchdog_stops_an_arm_at_its_first_tick_after_the_timeout,
            realtime_non_finite_commands_are_refused_and_the_last_valid_one_ages,
            realtime_hold_stands_while_commands_flow_and_resume_moves_again,
            realtime_reset_starts_a_new_run_at_the_next_tick,
            realtime_stop_publishes_a_last_standing_status,
            realtime_a_safety_zero_stops_the_arm_at_once_whatever_seq_it_carries,
            lockstep_forged_commands_are_refused_and_genuine_ones_go_on,
            realtime_forged_commands_are_refused_and_genuine_ones_go_on,
        );
    };
    (@each $driver:ty; $($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                $crate::arm_contract::$name::<$driver>();
            }
        )*
    };
}

// --- helpers ---

fn period_us<D: ContractDriver>() -> i64 {
    D::period().as_micros() as i64
}

fn velocities<D: ContractDriver>(arms: usize, fraction: f64) -> Vec<Vec<f64>> {
    (0..arms).map(|a| D::velocity(a, fraction)).collect()
}

/// Every arm's command for `arm_seq`, `fraction` of the speed limits.
fn answer<D: ContractDriver>(r: &mut ArmRig<D::Module>, arm_seq: i64, fraction: f64) {
    let v = velocities::<D>(r.arms.len(), fraction);
    let refs: Vec<&[f64]> = v.iter().map(Vec::as_slice).collect();
    r.answer_all(arm_seq, &refs);
}

/// Exactly one status per arm since the last take.
fn one_each<D: ContractDriver>(r: &ArmRig<D::Module>, what: &str) -> Vec<ArmStatus> {
    (0..r.arms.len())
        .map(|arm| {
            let mut s = r.take(arm);
            assert_eq!(s.len(), 1, "{what}: one status of arm {arm}");
            s.remove(0)
        })
        .collect()
}

fn nothing<D: ContractDriver>(r: &ArmRig<D::Module>, what: &str) {
    for arm in 0..r.arms.len() {
        assert!(r.take(arm).is_empty(), "{what}: arm {arm} published");
    }
}

fn seq<D: ContractDriver>(r: &ArmRig<D::Module>) -> i64 {
    D::seq(r.h.module())
}

fn zeros(n: usize) -> Vec<f64> {
    vec![0.0; n]
}

fn standing<D: ContractDriver>(s: &ArmStatus, what: &str) {
    if D::STANDS_AT_ONCE {
        assert_eq!(s.velocity, zeros(s.velocity.len()), "{what}: standing");
    }
}

/// A real-time driver past its start guard, every status so far dropped.
fn running<D: ContractDriver>() -> D::Rig {
    let mut r = D::start(RunMode::Realtime, 10);
    if !D::start_guard().is_zero() {
        r.advance(D::start_guard());
    }
    for arm in 0..r.arms.len() {
        r.take(arm);
    }
    r
}

/// One period: each arm's one status of that tick.
fn tick<D: ContractDriver>(r: &mut ArmRig<D::Module>) -> Vec<ArmStatus> {
    r.advance(D::period());
    one_each::<D>(r, "one status per arm per tick")
}

/// Every arm's command answering the latest status, `fraction` of the limits.
fn command_all<D: ContractDriver>(r: &mut ArmRig<D::Module>, fraction: f64) {
    let k = seq::<D>(r);
    answer::<D>(r, k, fraction);
}

fn stop_by_control<M: Module>(r: &mut ArmRig<M>) -> crate::Exit {
    r.h.control(StackControl::COMMAND_STOP, "", "done");
    r.h.step().expect("stopped")
}

/// Arm 0's first status of a run after a reset: at the initial joints (a simulation), or where
/// `stood` (its last status before, when known) says (hardware).
fn new_run_position<D: ContractDriver>(s: &ArmStatus, stood: Option<&ArmStatus>) {
    if D::RESET_TO_INITIAL {
        assert_close(
            &s.position,
            &D::initial_joints()[0],
            D::POSITION_TOLERANCE,
            "initial joints",
        );
    } else if let Some(stood) = stood {
        assert_eq!(s.position, stood.position, "where the arm stood");
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

// --- lockstep ---

/// Status 0 at the initial joints, waiting for the first command; re-published unchanged at
/// the retry timeout (and not before); nothing moves while no command comes.
pub fn lockstep_starts_at_the_initial_joints_and_holds_until_a_command<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let q0 = D::initial_joints();
    let tol = D::POSITION_TOLERANCE;
    assert_eq!(seq::<D>(&r), 0);
    assert_eq!(r.h.state(), State::Running);
    r.advance(D::retry_timeout() - Duration::from_millis(1));
    nothing::<D>(&r, "before the retry timeout");
    r.advance(Duration::from_millis(1));
    let first = one_each::<D>(&r, "one re-publication of status 0");
    for (arm, s) in first.iter().enumerate() {
        let n = q0[arm].len();
        assert_eq!(s.arm_name, r.arms[arm]);
        assert_eq!((s.seq, s.utime, s.retries), (0, 0, 1));
        assert_eq!(s.mode, ArmStatus::MODE_LOCKSTEP);
        assert_eq!(
            s.flags,
            ArmStatus::FLAG_WAITING_FIRST_COMMAND | ArmStatus::FLAG_RETRY
        );
        assert_eq!(s.num_joints as usize, n);
        assert_close(&s.position, &q0[arm], tol, "initial joints");
        assert_eq!(s.velocity, zeros(n));
        assert_eq!(s.commanded_velocity, zeros(n));
        assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
        assert_eq!((s.limited_joints, s.overruns, s.bus_load), (0, 0, 0.0));
        assert_eq!(s.fault, "");
    }
    r.advance(D::retry_timeout() * 3);
    assert_eq!(seq::<D>(&r), 0, "still waiting");
    for (arm, s) in first.iter().enumerate() {
        assert_eq!(r.last(arm).position, s.position, "nothing moved");
    }
}

/// The commands answering seq k, from every arm, give exactly one status k + 1, one period
/// later in utime; one arm's command alone is not enough.
pub fn lockstep_commands_for_seq_k_give_one_step_to_k_plus_1<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let t = period_us::<D>();
    let v = velocities::<D>(r.arms.len(), 0.5);
    answer::<D>(&mut r, 0, 0.5);
    for (arm, s) in one_each::<D>(&r, "one status per step").iter().enumerate() {
        assert_eq!((s.seq, s.utime, s.retries, s.flags), (1, t, 0, 0));
        assert_eq!(s.commanded_velocity, v[arm], "applied as commanded");
        assert_eq!(s.command_seq, 0);
        assert_eq!(s.command_age, 0.0, "the manual clock has not moved");
    }
    r.send(0, 1, &v[0]);
    r.h.step();
    nothing::<D>(&r, "one arm's command is not enough");
    assert_eq!(seq::<D>(&r), 1);
    r.send(1, 1, &v[1]);
    r.h.step();
    for s in one_each::<D>(&r, "the second arm's command steps") {
        assert_eq!((s.seq, s.utime, s.command_seq), (2, 2 * t, 1));
    }
}

/// Over many steps: status k + 1 for the commands of k, utime = (k + 1) · period, one seq
/// for every arm, each arm's command reported.
pub fn lockstep_each_step_is_one_status_one_period_later<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let t = period_us::<D>();
    for k in 0..200 {
        let fraction = 0.8 * (k as f64 * 0.05).sin();
        answer::<D>(&mut r, k, fraction);
        let v = velocities::<D>(r.arms.len(), fraction);
        let s = one_each::<D>(&r, "one status per step");
        for (arm, s) in s.iter().enumerate() {
            assert_eq!(
                (s.seq, s.utime, s.command_seq),
                (k + 1, (k + 1) * t, k),
                "utime = seq · period, exactly"
            );
            assert_eq!(s.flags & ArmStatus::FLAG_WAITING_FIRST_COMMAND, 0);
            assert_eq!(s.commanded_velocity, v[arm]);
        }
    }
}

/// Late answers and answers to a seq never published are stale: counted, no step, no bad
/// input; the answer to the current seq still steps.
pub fn lockstep_a_command_for_another_seq_is_stale_not_an_error<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    answer::<D>(&mut r, 0, 0.5);
    one_each::<D>(&r, "step");
    answer::<D>(&mut r, 0, 0.5);
    answer::<D>(&mut r, 5, 0.5);
    nothing::<D>(&r, "no step");
    assert_eq!(seq::<D>(&r), 1);
    let n = r.arms.len() as i64;
    assert_eq!(r.counter(counters::STALE_COMMANDS), 2 * n);
    assert_eq!(r.bad_inputs(), 0);
    answer::<D>(&mut r, 1, 0.5);
    assert_eq!(r.last(0).seq, 2);
}

/// arm_seq −1 without the safety-zero flag is bad input; a safety zero that answers no
/// status is stale in lockstep (it cannot be stepped with); neither steps; MODULE_STATUS
/// names the last refused command.
pub fn lockstep_a_command_that_answers_no_status_is_never_stepped_with<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    answer::<D>(&mut r, 0, 0.5);
    one_each::<D>(&r, "step");
    let v = velocities::<D>(r.arms.len(), 0.5);
    for (arm, v) in v.iter().enumerate() {
        r.send(arm, -1, v);
    }
    r.h.step();
    assert_eq!(r.bad_inputs(), r.arms.len() as i64);
    let n = v[0].len();
    let mut zero = command(&r.arms[0], -1, &zeros(n));
    zero.flags = ArmCommand::FLAG_SAFE_ZERO;
    r.send_command(0, &zero);
    r.h.step();
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    assert_eq!(
        r.counter(counters::SAFE_ZEROS),
        0,
        "applied at once only in real time"
    );
    nothing::<D>(&r, "no step");
    assert_eq!(seq::<D>(&r), 1);
    answer::<D>(&mut r, 1, 0.5);
    assert_eq!(r.last(0).seq, 2, "the real answer still steps");
    r.advance(Duration::from_secs(1));
    let last_arm = &r.arms[r.arms.len() - 1];
    let said = r.h.statuses().last().map(|m| m.last_error.clone());
    assert_eq!(
        said,
        Some(format!(
            "bad input: {}: arm_seq -1 answers no status",
            channels::arm_command(last_arm)
        ))
    );
}

/// Every kind of bad command is counted and never applied: a non-finite value, a braked
/// joint moved, a wrong length, another arm's name, a command that answers no status.
pub fn lockstep_bad_commands_are_counted_and_never_applied<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let v = velocities::<D>(r.arms.len(), 0.5);
    let actuated = v[0]
        .iter()
        .position(|x| *x != 0.0)
        .expect("an actuated joint");
    let mut bad = 0;
    let mut nan = v[0].clone();
    nan[actuated] = f64::NAN;
    r.send(0, 0, &nan);
    bad += 1;
    if let Some(braked) = D::velocity(0, 1.0).iter().position(|x| *x == 0.0) {
        let mut moved = v[0].clone();
        moved[braked] = 0.1;
        r.send(0, 0, &moved);
        bad += 1;
    }
    r.send(0, 0, &v[0][..v[0].len() - 1]);
    r.send_command(0, &command(&r.arms[1], 0, &v[1]));
    r.send(0, -1, &v[0]);
    bad += 3;
    for (arm, v) in v.iter().enumerate().skip(1) {
        r.send(arm, 0, v);
    }
    r.h.step();
    assert_eq!(r.bad_inputs(), bad);
    assert_eq!(seq::<D>(&r), 0, "no valid command of arm 0 yet");
    r.send(0, 0, &v[0]);
    r.h.step();
    assert_eq!(seq::<D>(&r), 1);
    assert!(!has(&r.last(0), ArmStatus::FLAG_NON_FINITE_COMMAND));
}

/// A missing command: status k again after the retry timeout, identical but for FLAG_RETRY
/// and `retries`, as often as the timeout expires; the missing command then steps.
pub fn lockstep_a_missing_command_re_publishes_the_identical_status_after_the_retry_timeout<
    D: ContractDriver,
>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let t = period_us::<D>();
    let retry = D::retry_timeout();
    answer::<D>(&mut r, 0, 0.5);
    let original = one_each::<D>(&r, "step");
    let v = velocities::<D>(r.arms.len(), 0.5);
    r.send(0, 1, &v[0]);
    r.advance(retry - Duration::from_micros(1));
    nothing::<D>(&r, "not before the timeout");
    for n in 1..=3 {
        r.advance(if n == 1 {
            Duration::from_micros(1)
        } else {
            retry
        });
        let got = one_each::<D>(&r, "one re-publication per arm");
        for (got, original) in got.iter().zip(&original) {
            let mut expected = original.clone();
            expected.flags |= ArmStatus::FLAG_RETRY;
            expected.retries = n;
            assert_eq!(deterministic(got.clone()), deterministic(expected));
            assert_eq!(
                got.command_age,
                n as f64 * secs(retry),
                "age on the manual clock"
            );
        }
    }
    assert_eq!(r.counter(counters::RETRIES), 3);
    for (arm, v) in v.iter().enumerate().skip(1) {
        r.send(arm, 1, v);
    }
    r.h.step();
    let s = r.last(0);
    assert_eq!((s.seq, s.utime, s.retries, s.flags), (2, 2 * t, 0, 0));
    assert_eq!(
        (s.commanded_velocity.clone(), s.command_seq),
        (v[0].clone(), 1),
        "the step used arm 0's command kept from before the retries"
    );
}

/// After `max_retries` a latched fault: FLAG_FAULT with the cause, standing at 10 Hz,
/// commands move nothing; a reset starts a new run under a new seq, utime from 0.
pub fn lockstep_max_retries_is_a_fault_until_reset<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 3);
    let retry = D::retry_timeout();
    let t = period_us::<D>();
    answer::<D>(&mut r, 0, 0.5);
    let before = one_each::<D>(&r, "step").remove(0);
    r.advance(retry * 3);
    let retries: Vec<i32> = r.take(0).iter().map(|s| s.retries).collect();
    assert_eq!(retries, vec![1, 2, 3]);
    r.take(1);
    assert_eq!(r.h.state(), State::Running);
    r.advance(retry);
    let s = one_each::<D>(&r, "the fault").remove(0);
    assert_eq!((s.seq, s.retries), (1, 3));
    assert_eq!(s.flags, ArmStatus::FLAG_FAULT);
    assert!(s.fault.contains("seq 1"), "{}", s.fault);
    assert_eq!(s.position, before.position);
    standing::<D>(&s, "faulted");
    assert_eq!(r.h.state(), State::Faulted);
    assert_eq!(
        r.h.statuses().last().map(|m| m.state),
        Some(ModuleStatus::STATE_FAULTED)
    );
    answer::<D>(&mut r, 1, 0.5);
    assert_eq!(seq::<D>(&r), 1, "a faulted arm does not step");
    r.advance(Duration::from_secs(1));
    let standing_statuses = r.take(0);
    r.take(1);
    assert_eq!(standing_statuses.len(), 10, "10 Hz while faulted");
    assert!(standing_statuses.iter().all(|x| x.seq == 1
        && x.flags == ArmStatus::FLAG_FAULT
        && x.retries == 3
        && x.position == before.position));
    assert_eq!(r.counter(counters::RETRIES), 3);

    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    let s = one_each::<D>(&r, "the new run's first status").remove(0);
    assert_eq!(
        (s.seq, s.utime, s.retries),
        (2, 0, 0),
        "new seq, utime from 0"
    );
    assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_eq!(s.fault, "");
    new_run_position::<D>(&s, Some(&before));
    assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
    assert_eq!(r.h.state(), State::Running);
    assert_eq!(r.counter(counters::RESETS), 1);
    answer::<D>(&mut r, 1, 0.5);
    assert_eq!(seq::<D>(&r), 2, "a command of the old run is stale");
    answer::<D>(&mut r, 2, 0.5);
    let s = r.last(0);
    assert_eq!((s.seq, s.utime, s.flags), (3, t, 0));
}

/// While an arm waits for its first command the pipeline may still be starting: status 0 is
/// re-published without a limit; after the first step the limit applies.
pub fn lockstep_no_fault_while_waiting_for_the_first_command<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 1);
    let retry = D::retry_timeout();
    r.advance(retry * 6);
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
    answer::<D>(&mut r, 0, 0.0);
    assert_eq!(r.last(0).seq, 1);
    r.advance(retry * 2);
    assert_eq!(r.h.state(), State::Faulted);
}

/// A scripted run: varying commands (beyond the speed limits at times), a missing command
/// and its retry, a hold, a reset.
fn scripted_run<D: ContractDriver>() -> Vec<ArmStatus> {
    let mut r = D::start(RunMode::Lockstep, 10);
    let mut k = 0;
    let mut skipped = false;
    while k < 40 {
        if [7, 20].contains(&k) && !skipped {
            // Unanswered: wait for the retry, answer it then.
            skipped = true;
            r.advance(D::retry_timeout());
            continue;
        }
        skipped = false;
        answer::<D>(&mut r, k, 1.2 * (k as f64 * 0.37).sin());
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
    (0..r.arms.len())
        .flat_map(|arm| r.take(arm))
        .map(deterministic)
        .collect()
}

pub fn lockstep_two_identical_runs_give_identical_statuses<D: ContractDriver>() {
    let a = scripted_run::<D>();
    let b = scripted_run::<D>();
    assert_eq!(a, b);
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

/// Hold: status k at once and at 10 Hz, nothing steps, no retry counted; resume: status k
/// again, and the same run goes on; the retry timer runs again.
pub fn lockstep_hold_stops_stepping_and_resume_continues_the_run<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let t = period_us::<D>();
    answer::<D>(&mut r, 0, 0.5);
    let before = one_each::<D>(&r, "step").remove(0);
    r.h.control(StackControl::COMMAND_HOLD, "", "operator");
    r.h.step();
    let held = one_each::<D>(&r, "held status at once").remove(0);
    assert_eq!((held.seq, held.utime), (1, t));
    assert_eq!(held.flags, ArmStatus::FLAG_HELD);
    assert_eq!(held.position, before.position);
    standing::<D>(&held, "held");
    answer::<D>(&mut r, 1, 0.5);
    r.advance(Duration::from_secs(2));
    let standing_statuses = r.take(0);
    r.take(1);
    assert_eq!(standing_statuses.len(), 20, "10 Hz while held");
    for s in &standing_statuses {
        assert_eq!((s.seq, s.flags, s.retries), (1, ArmStatus::FLAG_HELD, 0));
        assert_eq!(s.position, before.position);
        standing::<D>(s, "held");
    }
    assert_eq!(r.counter(counters::RETRIES), 0);
    assert_eq!(seq::<D>(&r), 1);

    r.h.control(StackControl::COMMAND_RESUME, "", "");
    r.h.step();
    let resumed = one_each::<D>(&r, "status k again at resume").remove(0);
    assert_eq!((resumed.seq, resumed.flags), (1, 0));
    assert_eq!(resumed.position, before.position);
    answer::<D>(&mut r, 1, 0.5);
    let s = r.last(0);
    assert_eq!((s.seq, s.utime), (2, 2 * t), "the same run goes on");
    r.take(0);
    r.advance(D::retry_timeout());
    assert_eq!(r.take(0).len(), 1, "the retry timer runs again");
}

/// A reset mid-run: a new seq, utime from 0, waiting for the first command; answers to the
/// old seq are stale, the new one steps.
pub fn lockstep_reset_mid_run_starts_a_new_run_with_a_new_seq<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 10);
    let t = period_us::<D>();
    for k in 0..3 {
        answer::<D>(&mut r, k, 0.5);
    }
    let last = r.last(0);
    r.take(0);
    r.take(1);
    r.h.control(StackControl::COMMAND_RESET, "", "again");
    r.h.step();
    let s = one_each::<D>(&r, "the new run's first status").remove(0);
    assert_eq!(
        (s.seq, s.utime),
        (4, 0),
        "seq goes on, the run's time starts at 0"
    );
    assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
    new_run_position::<D>(&s, Some(&last));
    standing::<D>(&s, "new run");
    answer::<D>(&mut r, 3, 0.5);
    assert_eq!(seq::<D>(&r), 4, "an answer to the old seq is stale");
    answer::<D>(&mut r, 4, 0.5);
    assert_eq!((r.last(0).seq, r.last(0).utime), (5, t));
}

/// The stop (STACK_CONTROL or SIGTERM): one last status per arm, the same seq, standing where
/// the last step left it; the module ends Stopped.
pub fn lockstep_stop_publishes_a_last_standing_status<D: ContractDriver>() {
    for by_control in [false, true] {
        let mut r = D::start(RunMode::Lockstep, 10);
        for k in 0..5 {
            answer::<D>(&mut r, k, 0.5);
        }
        let before: Vec<ArmStatus> = (0..r.arms.len()).map(|arm| r.last(arm)).collect();
        for arm in 0..r.arms.len() {
            r.take(arm);
        }
        let exit = if by_control {
            stop_by_control(&mut r)
        } else {
            r.h.terminate()
        };
        assert_eq!(exit.code, 0);
        for (s, before) in one_each::<D>(&r, "one last status").iter().zip(&before) {
            assert_eq!(s.seq, 5, "no step");
            assert_eq!(s.position, before.position);
            standing::<D>(s, "stopped");
        }
        assert_eq!(r.h.state_history().last(), Some(&State::Stopped));
    }
}

// --- real time ---

/// A status per arm per period from the first tick (seq 0, one seq for every arm, utime the
/// monotonic clock in µs), standing at the initial joints until the first command; a watchdog
/// never fed does not trip.
pub fn realtime_ticks_at_the_rate_and_stands_until_the_first_command<D: ContractDriver>() {
    let mut r = D::start(RunMode::Realtime, 10);
    let q0 = D::initial_joints();
    r.advance(D::period() - Duration::from_micros(1));
    nothing::<D>(&r, "no tick before one period");
    r.advance(Duration::from_micros(1));
    let first = one_each::<D>(&r, "the first tick");
    for (arm, s) in first.iter().enumerate() {
        assert_eq!(s.seq, 0);
        assert_eq!(s.mode, ArmStatus::MODE_REALTIME);
        assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
        assert_close(&s.position, &q0[arm], D::POSITION_TOLERANCE, "initial");
    }
    let mut last = first.clone();
    for k in 1..20 {
        let now = tick::<D>(&mut r);
        for (arm, s) in now.iter().enumerate() {
            assert_eq!(s.seq, k, "one seq for every arm");
            assert_eq!(s.utime, now[0].utime);
            assert_eq!(s.utime - last[arm].utime, period_us::<D>(), "monotonic µs");
            assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
            assert_eq!(s.position, first[arm].position, "standing");
            assert_eq!(s.velocity, zeros(s.velocity.len()));
            assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
        }
        last = now;
    }
    assert_eq!(last[0].utime - first[0].utime, 19 * period_us::<D>());
    assert_eq!(r.h.context().counters().watchdog_trips, 0, "never fed");
}

/// Each tick applies each arm's latest accepted command; a newer one replaces it at the next
/// tick, an older one is stale, one answering a status not yet published is bad input.
pub fn realtime_each_tick_takes_the_latest_command<D: ContractDriver>() {
    let mut r = running::<D>();
    let t = secs(D::period());
    let first = tick::<D>(&mut r);
    let k0 = first[0].seq;
    let v = velocities::<D>(r.arms.len(), 0.5);
    command_all::<D>(&mut r, 0.5);
    for n in 1..=5 {
        for (arm, s) in tick::<D>(&mut r).iter().enumerate() {
            assert_eq!(s.flags, 0);
            assert_eq!(s.commanded_velocity, v[arm]);
            assert_eq!(s.command_seq, k0);
            assert!(
                (s.command_age - n as f64 * t).abs() < 1e-9,
                "{}",
                s.command_age
            );
        }
    }
    let newer = D::velocity(0, -0.3);
    r.send(0, k0 + 3, &newer);
    let s = tick::<D>(&mut r);
    assert_eq!(
        (s[0].commanded_velocity.clone(), s[0].command_seq),
        (newer.clone(), k0 + 3)
    );
    assert_eq!(
        s[1].commanded_velocity, v[1],
        "the other arm keeps its command"
    );
    r.send(0, k0 + 1, &v[0]);
    let s = tick::<D>(&mut r);
    assert_eq!(s[0].commanded_velocity, newer, "an older command is stale");
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    r.send(0, s[0].seq + 5, &v[0]);
    let s = tick::<D>(&mut r);
    assert_eq!(s[0].commanded_velocity, newer);
    assert_eq!(
        r.bad_inputs(),
        1,
        "a command for a status not yet published"
    );
}

/// A loop stalled for several periods: one status (no burst of catch-up ticks), utime the
/// clock, the late cycle counted as an overrun.
pub fn realtime_a_late_tick_is_one_status_and_counts_the_overrun<D: ContractDriver>() {
    let mut r = running::<D>();
    let s0 = tick::<D>(&mut r);
    command_all::<D>(&mut r, 0.5);
    r.h.clock().advance(D::period() * 5);
    assert!(r.h.step().is_none());
    let s = one_each::<D>(&r, "no burst of catch-up ticks");
    assert_eq!(s[0].seq, s0[0].seq + 1);
    assert_eq!(s[0].utime - s0[0].utime, 5 * period_us::<D>());
    assert!(s.iter().all(|s| s.overruns > 0), "{:?}", s[0].overruns);
}

/// An arm whose latest command is older than the command timeout stops at its first tick
/// after it (FLAG_WATCHDOG, one trip per arm and expiry) and stands; a new command moves it
/// again (the other arm stays stopped), and the next expiry counts again.
pub fn realtime_the_watchdog_stops_an_arm_at_its_first_tick_after_the_timeout<D: ContractDriver>() {
    let mut r = running::<D>();
    let t = secs(D::period());
    tick::<D>(&mut r);
    // Slow: the command timeout's worth of motion stays far from every position limit.
    command_all::<D>(&mut r, 0.05);
    let first_stopped = (secs(D::command_timeout()) / t + 1e-9).floor() as usize + 1;
    for n in 1..first_stopped {
        for s in tick::<D>(&mut r) {
            assert_eq!(s.flags, 0, "tick {n}: fresh");
        }
    }
    assert_eq!(r.h.context().counters().watchdog_trips, 0);
    for s in tick::<D>(&mut r) {
        assert_eq!(s.flags, ArmStatus::FLAG_WATCHDOG, "tick {first_stopped}");
        assert!((s.command_age - first_stopped as f64 * t).abs() < 1e-9);
    }
    let arms = r.arms.len() as i64;
    assert_eq!(
        r.h.context().counters().watchdog_trips,
        arms,
        "once per arm"
    );
    let mut positions = Vec::new();
    for _ in 0..20 {
        let s = tick::<D>(&mut r);
        assert!(s.iter().all(|s| s.flags == ArmStatus::FLAG_WATCHDOG));
        positions.push(s[0].position.clone());
    }
    assert_close(&positions[19], &positions[9], 1e-9, "stands");
    assert_eq!(
        r.h.context().counters().watchdog_trips,
        arms,
        "once per expiry"
    );
    r.advance(Duration::from_secs(1));
    let ms = r.module_status.last().expect("MODULE_STATUS");
    assert_eq!(ms.watchdog_trips, arms);

    for arm in 0..r.arms.len() {
        r.take(arm);
    }
    let k = seq::<D>(&r);
    r.send(1, k, &D::velocity(1, 0.05));
    let s = tick::<D>(&mut r);
    assert_eq!(s[1].flags, 0, "commanded again");
    assert_eq!(s[0].flags, ArmStatus::FLAG_WATCHDOG, "not commanded");
    for _ in 0..first_stopped {
        tick::<D>(&mut r);
    }
    assert_eq!(r.h.context().counters().watchdog_trips, arms + 1);
}

/// A non-finite command is refused (bad input, FLAG_NON_FINITE_COMMAND); the last valid one
/// goes on and ages from its own arrival.
pub fn realtime_non_finite_commands_are_refused_and_the_last_valid_one_ages<D: ContractDriver>() {
    let mut r = running::<D>();
    let t = secs(D::period());
    let s0 = tick::<D>(&mut r);
    let v = D::velocity(0, 0.5);
    r.send(0, s0[0].seq, &v);
    tick::<D>(&mut r);
    let mut nan = v.clone();
    let actuated = v.iter().position(|x| *x != 0.0).expect("an actuated joint");
    nan[actuated] = f64::NAN;
    r.send(0, s0[0].seq + 1, &nan);
    let s = tick::<D>(&mut r).remove(0);
    assert_eq!(s.flags, ArmStatus::FLAG_NON_FINITE_COMMAND);
    assert_eq!(s.commanded_velocity, v, "the previous command goes on");
    assert_eq!(s.command_seq, s0[0].seq);
    assert!(
        (s.command_age - 2.0 * t).abs() < 1e-9,
        "aged from the last valid command"
    );
    assert!(s.position.iter().all(|x| x.is_finite()));
    assert_eq!(r.bad_inputs(), 1);
}

/// Hold: the ticks go on, every arm stands (FLAG_HELD), commands that keep coming are no
/// stale commands; after resume a command moves the arm again.
pub fn realtime_hold_stands_while_commands_flow_and_resume_moves_again<D: ContractDriver>() {
    let mut r = running::<D>();
    let s0 = tick::<D>(&mut r);
    r.h.control(StackControl::COMMAND_HOLD, "", "");
    command_all::<D>(&mut r, 0.5);
    let mut k = s0[0].seq;
    for _ in 0..15 {
        let s = tick::<D>(&mut r);
        k += 1;
        for (arm, s) in s.iter().enumerate() {
            assert_eq!(s.seq, k, "ticks go on");
            assert_eq!(s.flags, ArmStatus::FLAG_HELD, "not a stale command");
            assert_eq!(s.position, s0[arm].position, "standing");
            standing::<D>(s, "held");
        }
        command_all::<D>(&mut r, 0.5);
    }
    r.h.control(StackControl::COMMAND_RESUME, "", "");
    command_all::<D>(&mut r, 0.5);
    let s = tick::<D>(&mut r);
    assert!(s.iter().all(|s| s.flags == 0), "resumed");
    command_all::<D>(&mut r, 0.5);
    let s = tick::<D>(&mut r);
    assert_eq!(s[0].commanded_velocity, D::velocity(0, 0.5));
    assert_ne!(s[0].position, s0[0].position, "moving again");
}

/// A reset: the next tick starts a new run (the seq goes on, waiting for its first command);
/// an answer to a status of the old run is stale, one to the new run is taken.
pub fn realtime_reset_starts_a_new_run_at_the_next_tick<D: ContractDriver>() {
    let mut r = running::<D>();
    let s0 = tick::<D>(&mut r);
    command_all::<D>(&mut r, 0.5);
    for _ in 0..5 {
        tick::<D>(&mut r);
    }
    r.h.control(StackControl::COMMAND_RESET, "", "");
    let s = tick::<D>(&mut r).remove(0);
    assert_eq!(s.seq, s0[0].seq + 6, "seq goes on");
    assert_eq!(s.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND);
    assert_eq!((s.command_seq, s.command_age), (-1, -1.0));
    new_run_position::<D>(&s, None);
    assert_eq!(r.counter(counters::RESETS), 1);
    assert_eq!(r.h.state(), State::Running);
    if !D::start_guard().is_zero() {
        r.advance(D::start_guard());
        for arm in 0..r.arms.len() {
            r.take(arm);
        }
    }
    r.send(0, s.seq - 1, &D::velocity(0, 0.5));
    let now = tick::<D>(&mut r).remove(0);
    assert_eq!(now.flags, ArmStatus::FLAG_WAITING_FIRST_COMMAND, "old run");
    assert_eq!(r.counter(counters::STALE_COMMANDS), 1);
    r.send(0, s.seq, &D::velocity(0, 0.5));
    let now = tick::<D>(&mut r).remove(0);
    assert_eq!(now.flags, 0, "the new run's command is taken");
    assert_eq!(now.command_seq, s.seq);
}

/// The stop: one more status per arm, standing where the last tick left it, utime the clock.
pub fn realtime_stop_publishes_a_last_standing_status<D: ContractDriver>() {
    let mut r = running::<D>();
    tick::<D>(&mut r);
    command_all::<D>(&mut r, 0.5);
    let s1 = tick::<D>(&mut r);
    r.h.clock().advance(D::period() / 2);
    let exit = r.h.terminate();
    assert_eq!(exit.code, 0);
    for (s, before) in one_each::<D>(&r, "one last status").iter().zip(&s1) {
        assert_eq!(s.seq, before.seq + 1);
        assert_eq!(s.position, before.position, "no motion after the last tick");
        assert_eq!(s.utime - before.utime, period_us::<D>() / 2);
        standing::<D>(s, "stopped");
    }
    assert_eq!(r.h.state_history().last(), Some(&State::Stopped));
}

/// A safety zero (joint-resolution without a usable state: zeros, FLAG_SAFE_ZERO, arm_seq
/// −1) stops its arm at the next tick, long before the watchdog; other arms keep their
/// command; it is counted, not bad input.
pub fn realtime_a_safety_zero_stops_the_arm_at_once_whatever_seq_it_carries<D: ContractDriver>() {
    let mut r = running::<D>();
    tick::<D>(&mut r);
    command_all::<D>(&mut r, 0.5);
    let moving = tick::<D>(&mut r);
    assert!(moving[0].commanded_velocity.iter().any(|v| *v != 0.0));
    let n = moving[0].commanded_velocity.len();
    let mut zero = command(&r.arms[0], -1, &zeros(n));
    zero.flags = ArmCommand::FLAG_SAFE_ZERO;
    r.send_command(0, &zero);
    let s = tick::<D>(&mut r);
    assert_eq!(
        s[0].commanded_velocity,
        zeros(n),
        "stopped at the next tick"
    );
    standing::<D>(&s[0], "safety zero");
    assert!(!has(&s[0], ArmStatus::FLAG_WATCHDOG));
    assert!(
        s[1].commanded_velocity.iter().any(|v| *v != 0.0),
        "the other arm keeps its command"
    );
    assert_eq!(r.counter(counters::SAFE_ZEROS), 1);
    assert_eq!(r.bad_inputs(), 0, "a safety zero is not bad input");
}

// --- the accepted window (docs/architecture.md#accepted-windows) ---

/// joint-resolution's instance in the window tests, and its restart.
const RESOLUTION: i64 = 3001;
const RESOLUTION_RESTARTED: i64 = 3002;

/// Arm `arm`'s command from `instance` answering the status `arm_seq` of `utime`.
fn command_from(
    r: &ArmRig<impl Module>,
    arm: usize,
    instance: i64,
    arm_seq: i64,
    utime: i64,
    velocity: &[f64],
) -> ArmCommand {
    let mut c = command(&r.arms[arm], arm_seq, velocity);
    c.instance = instance;
    c.utime = utime;
    c
}

fn hear<M: Module>(r: &mut ArmRig<M>, instance: i64, state: i8) {
    r.h.hear_instance(instance, state);
    assert!(r.h.step().is_none());
}

/// Forged commands on arm 0 of the run's own stack while genuine ones (a live
/// joint-resolution) answer every status: another seq (+1e9, −5) is stale as ever; utime
/// +1e12, the status in progress answered again with another utime, and a plausible answer
/// from an instance nobody heard are bad input; none is stepped with, and every genuine
/// answer steps with its own velocities. A live new instance (joint-resolution restarted) is
/// taken, the old one is out; after a reset any first answer is taken.
pub fn lockstep_forged_commands_are_refused_and_genuine_ones_go_on<D: ContractDriver>() {
    let mut r = D::start(RunMode::Lockstep, 1000);
    hear(&mut r, RESOLUTION, ModuleStatus::STATE_RUNNING);
    let t = period_us::<D>();
    let v = velocities::<D>(r.arms.len(), 0.5);
    let forged_v = D::velocity(0, -0.7);
    let genuine = |r: &mut ArmRig<D::Module>, instance: i64, k: i64, utime: i64| {
        for (arm, v) in v.iter().enumerate() {
            let c = command_from(r, arm, instance, k, utime, v);
            r.send_command(arm, &c);
        }
        assert!(r.h.step().is_none());
        for (arm, s) in one_each::<D>(r, "a genuine step").iter().enumerate() {
            assert_eq!((s.seq, s.command_seq), (k + 1, k));
            assert_eq!(s.commanded_velocity, v[arm], "the genuine velocities");
        }
    };
    for k in 0..8 {
        genuine(&mut r, RESOLUTION, k, k * t);
    }
    let mut k = 8;
    let mut stale = r.counter(counters::STALE_COMMANDS);
    let mut bad = r.bad_inputs();
    for what in ["+1e9", "utime", "-5", "repeat", "unknown"] {
        let c = match what {
            "+1e9" => command_from(&r, 0, RESOLUTION, k + 1_000_000_000, k * t, &forged_v),
            "utime" => command_from(&r, 0, RESOLUTION, k, k * t + 1_000_000_000_000, &forged_v),
            "-5" => command_from(&r, 0, RESOLUTION, k - 5, (k - 5) * t, &forged_v),
            "repeat" => {
                // The genuine answer of arm 0 first, then the same seq again, another utime.
                let c = command_from(&r, 0, RESOLUTION, k, k * t, &v[0]);
                r.send_command(0, &c);
                command_from(&r, 0, RESOLUTION, k, k * t + 7, &forged_v)
            }
            _ => command_from(&r, 0, 666, k, k * t, &forged_v),
        };
        r.send_command(0, &c);
        assert!(r.h.step().is_none());
        nothing::<D>(&r, what);
        if matches!(what, "+1e9" | "-5") {
            stale += 1;
        } else {
            bad += 1;
        }
        assert_eq!(r.counter(counters::STALE_COMMANDS), stale, "{what}");
        assert_eq!(r.bad_inputs(), bad, "{what}");
        genuine(&mut r, RESOLUTION, k, k * t);
        k += 1;
    }
    // joint-resolution restarts: its new instance is live, the old one stopped.
    hear(&mut r, RESOLUTION, ModuleStatus::STATE_STOPPED);
    hear(&mut r, RESOLUTION_RESTARTED, ModuleStatus::STATE_RUNNING);
    genuine(&mut r, RESOLUTION_RESTARTED, k, k * t);
    k += 1;
    let old = command_from(&r, 0, RESOLUTION, k, k * t, &forged_v);
    r.send_command(0, &old);
    assert!(r.h.step().is_none());
    assert_eq!(r.bad_inputs(), bad + 1, "the old instance is out");
    genuine(&mut r, RESOLUTION_RESTARTED, k, k * t);
    // A reset: a new run (a new seq, utime from 0); any first answer is taken.
    r.h.control(StackControl::COMMAND_RESET, "", "new run");
    assert!(r.h.step().is_none());
    let first = one_each::<D>(&r, "the new run's first status");
    let k = first[0].seq;
    genuine(&mut r, 4242, k, 0);
    genuine(&mut r, 4242, k + 1, t);
    assert_eq!(r.bad_inputs(), bad + 1);
}

/// The same in real time: forged answers of arm 0 (a seq not yet published, utime +1e12, the
/// latest accepted seq again, an older one, an instance nobody heard) are never applied and
/// each is counted (stale for the older seq, bad input for the rest); the genuine answers
/// go on being applied at every tick.
pub fn realtime_forged_commands_are_refused_and_genuine_ones_go_on<D: ContractDriver>() {
    let mut r = running::<D>();
    hear(&mut r, RESOLUTION, ModuleStatus::STATE_RUNNING);
    for arm in 0..r.arms.len() {
        r.take(arm);
    }
    let v = velocities::<D>(r.arms.len(), 0.5);
    let forged_v = D::velocity(0, -0.7);
    let mut latest = tick::<D>(&mut r);
    let genuine = |r: &mut ArmRig<D::Module>, latest: &[ArmStatus], instance: i64| {
        for (arm, v) in v.iter().enumerate() {
            let c = command_from(r, arm, instance, latest[arm].seq, latest[arm].utime, v);
            r.send_command(arm, &c);
        }
        assert!(r.h.step().is_none());
    };
    for _ in 0..3 {
        genuine(&mut r, &latest, RESOLUTION);
        latest = tick::<D>(&mut r);
        assert_eq!(latest[0].commanded_velocity, v[0]);
    }
    let mut stale = r.counter(counters::STALE_COMMANDS);
    let mut bad = r.bad_inputs();
    for what in ["+1e9", "utime", "repeat", "-5", "unknown"] {
        // The repeat follows the genuine answer; the others come first.
        if what == "repeat" {
            genuine(&mut r, &latest, RESOLUTION);
        }
        let (k, utime) = (latest[0].seq, latest[0].utime);
        let c = match what {
            "+1e9" => command_from(&r, 0, RESOLUTION, k + 1_000_000_000, utime, &forged_v),
            "utime" => command_from(&r, 0, RESOLUTION, k, utime + 1_000_000_000_000, &forged_v),
            "repeat" => command_from(&r, 0, RESOLUTION, k, utime, &forged_v),
            "-5" => command_from(&r, 0, RESOLUTION, k - 5, utime, &forged_v),
            _ => command_from(&r, 0, 666, k, utime, &forged_v),
        };
        r.send_command(0, &c);
        assert!(r.h.step().is_none());
        if what != "repeat" {
            genuine(&mut r, &latest, RESOLUTION);
        }
        if what == "-5" {
            stale += 1;
        } else {
            bad += 1;
        }
        assert_eq!(r.counter(counters::STALE_COMMANDS), stale, "{what}");
        assert_eq!(r.bad_inputs(), bad, "{what}");
        latest = tick::<D>(&mut r);
        assert_eq!(latest[0].commanded_velocity, v[0], "{what} is not applied");
        assert_eq!(latest[0].flags & ArmStatus::FLAG_WATCHDOG, 0);
    }
    hear(&mut r, RESOLUTION, ModuleStatus::STATE_STOPPED);
    hear(&mut r, RESOLUTION_RESTARTED, ModuleStatus::STATE_RUNNING);
    genuine(&mut r, &latest, RESOLUTION_RESTARTED);
    latest = tick::<D>(&mut r);
    assert_eq!(
        latest[0].command_seq,
        latest[0].seq - 1,
        "the restarted instance's"
    );
    assert_eq!(r.bad_inputs(), bad);
}
