//! The planner module on memq:// (module_kit::Harness, manual clock): EE_STATE in, command and
//! status out, compared with a direct `nfppc::Planner::evaluate` of the same scenario at the same
//! (t, p); time from utime, retries, new runs, hold, bad input and the latched guards.

use std::path::PathBuf;
use std::time::Duration;

use dualarm_config::{FileSet, Scenario};
use dualarm_math::nfppc::{self, Evaluation, flags};
use dualarm_planner::{Planner, counters};
use lcmtypes::dualarm::{
    EeArmState, EeState, EeVelocityCommand, ModuleStatus, PlannerStatus, StackControl,
};
use module_kit::{Collected, Harness, NoArgs, RunMode, State};

/// Lockstep period of thesis-sim: 5 kHz.
const PERIOD_US: i64 = 200;
/// Runs do not start at utime 0: t is relative to the run's first state.
const T0_US: i64 = 3_000_000;

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

fn scenario(name: &str) -> Scenario {
    Scenario::load(
        &mut FileSet::new(),
        repo(&format!("config/scenarios/{name}.ron")),
    )
    .expect("scenario loads")
}

/// The module under test, the scenario, and collectors on its outputs.
struct Rig {
    h: Harness<Planner>,
    scenario: Scenario,
    commands: Collected<EeVelocityCommand>,
    statuses: Collected<PlannerStatus>,
}

impl Rig {
    fn new(name: &str) -> Rig {
        Rig::with_mode(name, RunMode::Lockstep)
    }

    fn with_mode(name: &str, mode: RunMode) -> Rig {
        let path = repo(&format!("config/planner/{name}.ron"));
        let (setup, _) = module_kit::load_setup::<Planner>(&path, &NoArgs {}).unwrap();
        let h = Harness::with_mode(setup, "planner", mode).unwrap();
        let commands = h.collect::<EeVelocityCommand>("EE_VELOCITY_COMMAND");
        let statuses = h.collect::<PlannerStatus>("PLANNER_STATUS");
        Rig {
            h,
            scenario: scenario(name),
            commands,
            statuses,
        }
    }

    /// World positions of the scenario's start.
    fn start(&self) -> Vec<[f64; 3]> {
        self.scenario
            .initial_positions
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect()
    }

    fn state(&self, seq: i64, utime: i64, world: &[[f64; 3]]) -> EeState {
        let arms = self
            .scenario
            .robot
            .arms()
            .iter()
            .zip(world)
            .map(|(arm, p)| EeArmState {
                arm_name: arm.name().to_string(),
                arm_seq: seq,
                arm_utime: utime,
                position: *p,
                orientation: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            })
            .collect::<Vec<_>>();
        // The harness writes the module's stack id into it.
        EeState {
            utime,
            seq,
            num_arms: arms.len() as i32,
            arms,
            ..Default::default()
        }
    }

    /// Publishes a state and dispatches; returns what the module answered.
    fn send(&mut self, state: &EeState) -> Option<(EeVelocityCommand, PlannerStatus)> {
        self.h.publish("EE_STATE", state);
        assert!(self.h.step().is_none(), "the module keeps running");
        let c = self.commands.take();
        let s = self.statuses.take();
        assert_eq!(c.len(), s.len(), "one status per command");
        assert!(c.len() <= 1);
        c.into_iter().zip(s).next()
    }

    fn send_at(
        &mut self,
        seq: i64,
        utime: i64,
        world: &[[f64; 3]],
    ) -> (EeVelocityCommand, PlannerStatus) {
        let st = self.state(seq, utime, world);
        self.send(&st).expect("the state is answered")
    }

    /// Sends STACK_CONTROL; returns the statuses it caused (a reset announces the next run).
    fn control(&mut self, command: i8) -> Vec<PlannerStatus> {
        self.h.control(command, "", "test");
        assert!(self.h.step().is_none());
        assert!(self.commands.is_empty(), "control alone commands nothing");
        self.statuses.take()
    }

    /// The latest MODULE_STATUS after letting the 1 Hz status go out.
    fn module_status(&mut self) -> ModuleStatus {
        self.h.advance(Duration::from_millis(1001));
        self.h.statuses().last().cloned().unwrap()
    }

    /// A planner of the same scenario with its run anchored at `world`.
    fn direct(&self, world: &[[f64; 3]]) -> nfppc::Planner {
        let mut p = self.scenario.planner().unwrap();
        p.start_run(&task(&self.scenario, world)).unwrap();
        p
    }
}

/// Task coordinates of world positions, agent-major.
fn task(s: &Scenario, world: &[[f64; 3]]) -> Vec<f64> {
    world.iter().flat_map(|p| p[..s.dim()].to_vec()).collect()
}

/// t of a state as docs/architecture.md#clocks defines it: utime since the run's first
/// state, µs → s.
fn t_of(utime: i64, run_start: i64) -> f64 {
    (utime - run_start) as f64 * 1e-6
}

/// The command and status carry exactly the direct evaluation's values.
fn assert_answer(
    (c, s): &(EeVelocityCommand, PlannerStatus),
    ev: &Evaluation,
    state: &EeState,
    dim: usize,
) {
    assert_eq!((c.seq, c.utime), (state.seq, state.utime));
    assert_eq!((s.seq, s.utime), (state.seq, state.utime));
    assert_eq!(c.flags, 0);
    assert_eq!(c.num_arms as usize, c.velocity.len());
    for (i, v) in c.velocity.iter().enumerate() {
        assert_eq!(&v[..dim], &ev.u[i * dim..(i + 1) * dim], "agent {i}");
        assert!(v[dim..].iter().all(|&z| z == 0.0), "planar: z = 0");
    }
    assert_eq!(s.state, PlannerStatus::STATE_RUNNING);
    assert_eq!(s.t, ev.t);
    assert_eq!(s.phi, ev.phi);
    assert_eq!(s.num_agents as usize, ev.goal_distance.len());
    assert_eq!(s.dim as usize, dim);
    assert_eq!(s.goal_distance, ev.goal_distance);
    assert_eq!(s.goal_reached, ev.flags & flags::GOAL_REACHED != 0);
    assert_eq!(s.num_components as usize, ev.e.len());
    assert_eq!(s.e, ev.e);
    assert_eq!(s.rho, ev.rho);
    assert_eq!(s.eps, ev.eps);
    assert_eq!(s.margin, ev.margin);
    assert_eq!(s.margin_m, ev.margin_m);
    assert_eq!(
        (s.min_margin, s.min_margin_m),
        (ev.min_margin, ev.min_margin_m)
    );
    assert_eq!(s.num_edges as usize, ev.clearance.len());
    assert_eq!(s.clearance, ev.clearance);
    assert_eq!(s.max_speed, ev.max_speed);
    assert_eq!(
        s.flags as u32 & !(PlannerStatus::FLAG_BAD_INPUT as u32),
        ev.flags
    );
    assert_eq!(s.fault, "");
}

#[test]
fn each_state_is_answered_with_the_planners_values_at_t_from_utime() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    let mut direct = r.direct(&p0);
    let tol = r.scenario.spec.planner.options.goal_tolerance;
    let mut p = p0.clone();
    for k in 0..5 {
        let (seq, utime) = (40 + k, T0_US + k * PERIOD_US);
        let state = r.state(seq, utime, &p);
        let answer = r.send(&state).expect("answered");
        let t = t_of(utime, T0_US);
        assert!((t - k as f64 * 2e-4).abs() < 1e-15);
        let ev = direct.evaluate(t, &task(&r.scenario, &p)).unwrap();
        assert_answer(&answer, ev, &state, 2);
        let (c, s) = answer;
        assert_eq!((s.run, s.bad_inputs, s.goal_tolerance), (0, 0, tol));
        assert!(s.max_speed > 1.0, "the thesis start asks for ~2 m/s");
        // Close the loop like a perfect arm would, so the next state is a new position.
        for (pi, v) in p.iter_mut().zip(&c.velocity) {
            for a in 0..3 {
                pi[a] += v[a] * PERIOD_US as f64 * 1e-6;
            }
        }
    }
    assert_eq!(r.h.context().counter(counters::RUNS), 1);
    assert_eq!(r.h.state(), State::Running);
}

#[test]
fn a_retry_is_answered_again_identically() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    r.send_at(1, T0_US, &p0);
    let mut p1 = p0.clone();
    p1[0][0] += 1e-4;
    let first = r.send_at(2, T0_US + PERIOD_US, &p1);
    let again = r.send_at(2, T0_US + PERIOD_US, &p1);
    let strip = |(mut c, mut s): (EeVelocityCommand, PlannerStatus)| {
        c.host_utime = 0;
        s.host_utime = 0;
        (c, s)
    };
    assert_eq!(strip(first.clone()), strip(again));
    assert_eq!(r.h.context().counter(counters::RETRIES), 1);
    // And the run goes on from there.
    let (_, s) = r.send_at(3, T0_US + 2 * PERIOD_US, &p1);
    assert_eq!(s.t, t_of(T0_US + 2 * PERIOD_US, T0_US));
    assert_eq!(s.run, first.1.run);
}

#[test]
fn reset_starts_a_new_run_at_the_next_state() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    r.send_at(1, T0_US, &p0);
    r.send_at(2, T0_US + PERIOD_US, &p0);
    let waiting = r.control(StackControl::COMMAND_RESET);
    assert_eq!(waiting.len(), 1, "the reset is announced");
    assert_eq!(waiting[0].state, PlannerStatus::STATE_WAITING);
    assert_eq!((waiting[0].run, waiting[0].num_agents), (1, 0));

    // The new run starts where the arms are now, at a later utime, with a new e0.
    let mut p = p0.clone();
    p[1][1] += 0.05;
    let later = T0_US + 50 * PERIOD_US;
    let state = r.state(3, later, &p);
    let answer = r.send(&state).unwrap();
    let mut direct = r.direct(&p);
    let ev = direct.evaluate(0.0, &task(&r.scenario, &p)).unwrap();
    assert_answer(&answer, ev, &state, 2);
    assert_eq!((answer.1.run, answer.1.t), (1, 0.0));
    assert_ne!(direct.e0(), r.direct(&p0).e0(), "e0 is the new start's");
    let next = r.state(4, later + PERIOD_US, &p);
    let answer = r.send(&next).unwrap();
    let ev = direct
        .evaluate(t_of(later + PERIOD_US, later), &task(&r.scenario, &p))
        .unwrap();
    assert_answer(&answer, ev, &next, 2);
    assert_eq!(r.h.context().counter(counters::RUNS), 2);
}

/// A reset overtaking the last state of the old run (in lockstep under load: kinematics
/// answered the arms' seq k before the reset, the planner reads the reset first): that state
/// anchors the new run provisionally, and the arms' new run starting again at utime 0 in the
/// next state anchors it again, with the same run number, instead of being refused for
/// "utime going back" for ever (the stack would wait on retries until an operator reset).
#[test]
fn a_state_of_the_old_run_after_a_reset_does_not_lock_out_the_new_run() {
    const KINEMATICS: i64 = 301;
    let mut r = Rig::new("thesis-sim");
    r.h.hear_instance(KINEMATICS, ModuleStatus::STATE_RUNNING);
    r.h.step();
    let p0 = r.start();
    let from = |r: &Rig, seq, utime, p: &[[f64; 3]]| {
        let mut st = r.state(seq, utime, p);
        st.instance = KINEMATICS;
        st
    };
    for k in 0..3 {
        r.send(&from(&r, k, T0_US + k * PERIOD_US, &p0)).unwrap();
    }
    r.control(StackControl::COMMAND_RESET);
    // The old run's next state, in flight when the reset went out.
    let mut moved = p0.clone();
    moved[0][0] += 0.01;
    let (_, late) = r.send(&from(&r, 3, T0_US + 3 * PERIOD_US, &moved)).unwrap();
    assert_eq!((late.run, late.t), (1, 0.0));
    // The arms' new run: utime from 0, kinematics' seq goes on.
    let first = from(&r, 4, 0, &p0);
    let answer = r
        .send(&first)
        .expect("the new run's first state is answered");
    let ev = r
        .direct(&p0)
        .evaluate(0.0, &task(&r.scenario, &p0))
        .unwrap()
        .clone();
    assert_answer(&answer, &ev, &first, 2);
    assert_eq!(answer.1.run, 1, "the same run, anchored again");
    let (_, s) = r.send(&from(&r, 5, PERIOD_US, &p0)).unwrap();
    assert_eq!((s.run, s.t), (1, t_of(PERIOD_US, 0)));
    assert_eq!(r.h.context().counters().bad_inputs, 0);
    assert_eq!(
        r.h.context().counter(counters::RUNS),
        2,
        "one new run for one reset"
    );
}

/// A new run without an operator reset: an arm's driver restarted (EE_STATE `arm_instance`
/// changed to a live instance; its utime starts again at 0). utime going back alone is bad
/// input (never a new run), and so is a lineage from an instance that is not live.
#[test]
fn a_restarted_driver_starts_a_new_run_utime_going_back_does_not() {
    const DRIVER: i64 = 501;
    const RESTARTED: i64 = 502;
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    let from = |r: &Rig, seq, utime, p: &[[f64; 3]], driver| {
        let mut st = r.state(seq, utime, p);
        st.arms.iter_mut().for_each(|a| a.arm_instance = driver);
        st
    };
    let st = from(&r, 1, T0_US, &p0, DRIVER);
    r.send(&st).unwrap();
    let st = from(&r, 2, T0_US + PERIOD_US, &p0, DRIVER);
    let (_, s) = r.send(&st).unwrap();
    assert_eq!(s.run, 0);
    // The simulation's utime from 0 while kinematics kept counting, same driver: bad input.
    let mut p = p0.clone();
    p[0][0] -= 0.01;
    let back = from(&r, 3, 0, &p, DRIVER);
    assert!(r.send(&back).is_none(), "utime going back is not answered");
    assert_eq!(r.h.context().counters().bad_inputs, 1);
    // A driver instance nobody heard: bad input too.
    let unknown = from(&r, 3, 0, &p, RESTARTED);
    assert!(r.send(&unknown).is_none());
    assert_eq!(r.h.context().counters().bad_inputs, 2);
    // The driver restarted: its new instance is live, and its first state starts run 1.
    r.h.hear_instance(RESTARTED, ModuleStatus::STATE_RUNNING);
    r.h.step();
    let restarted = from(&r, 3, 0, &p, RESTARTED);
    let answer = r.send(&restarted).unwrap();
    let ev = r
        .direct(&p)
        .evaluate(0.0, &task(&r.scenario, &p))
        .unwrap()
        .clone();
    assert_answer(&answer, &ev, &restarted, 2);
    assert_eq!(answer.1.run, 1);
    let st = from(&r, 4, PERIOD_US, &p, RESTARTED);
    let (_, s) = r.send(&st).unwrap();
    assert_eq!((s.run, s.t), (1, t_of(PERIOD_US, 0)));
    assert_eq!(r.h.context().counter(counters::RUNS), 2);
}

#[test]
fn hold_answers_zero_and_freezes_t_resume_continues_the_run() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    let mut direct = r.direct(&p0);
    let q = task(&r.scenario, &p0);
    let at = |k: i64| T0_US + k * PERIOD_US;
    r.send_at(0, at(0), &p0);
    r.send_at(1, at(1), &p0);

    r.control(StackControl::COMMAND_HOLD);
    // The first held state is 2 periods into the run; t stays there while held.
    let t_hold = t_of(at(2), at(0));
    for k in 2..6 {
        let (c, s) = r.send_at(k, at(k), &p0);
        assert_eq!(c.flags, EeVelocityCommand::FLAG_HOLD);
        assert!(c.velocity.iter().flatten().all(|&v| v == 0.0));
        assert_eq!(s.state, PlannerStatus::STATE_HELD);
        assert_ne!(s.flags & PlannerStatus::FLAG_HELD, 0);
        assert_eq!((s.t, s.max_speed), (t_hold, 0.0));
        // The status still reports the state (e, rho at the frozen t).
        let ev = direct.evaluate(t_hold, &q).unwrap();
        assert_eq!((s.e.clone(), s.rho.clone()), (ev.e.clone(), ev.rho.clone()));
    }
    assert!(r.module_status().held);

    r.control(StackControl::COMMAND_RESUME);
    // Held from the first held state (k = 2) to the first state after resume (k = 6): that
    // utime span is not planner time.
    let held_span = at(6) - at(2);
    for k in 6..9 {
        let state = r.state(k, at(k), &p0);
        let answer = r.send(&state).unwrap();
        let t = (at(k) - at(0) - held_span) as f64 * 1e-6;
        let ev = direct.evaluate(t, &q).unwrap();
        assert_answer(&answer, ev, &state, 2);
        assert_eq!(answer.1.run, 0, "the same run");
    }
    assert_eq!(r.h.context().counter(counters::RUNS), 1);
}

#[test]
fn bad_input_is_skipped_counted_and_the_next_state_served() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    let direct = r.direct(&p0);
    r.send_at(5, T0_US, &p0);

    let mut bad: Vec<(&str, EeState)> = Vec::new();
    let mut nan = r.state(6, T0_US + PERIOD_US, &p0);
    nan.arms[1].position[1] = f64::NAN;
    bad.push(("NaN", nan));
    let mut inf = r.state(6, T0_US + PERIOD_US, &p0);
    inf.arms[0].position[2] = f64::INFINITY;
    bad.push(("infinite z", inf));
    let mut one = r.state(6, T0_US + PERIOD_US, &p0);
    one.arms.pop();
    one.num_arms = 1;
    bad.push(("one arm", one));
    let mut three = r.state(6, T0_US + PERIOD_US, &p0);
    three.arms.push(three.arms[0].clone());
    three.num_arms = 3;
    bad.push(("three arms", three));
    let mut unknown = r.state(6, T0_US + PERIOD_US, &p0);
    unknown.arms[1].arm_name = "third_arm".into();
    bad.push(("unknown arm", unknown));
    let mut swapped = r.state(6, T0_US + PERIOD_US, &p0);
    swapped.arms.swap(0, 1);
    bad.push(("arms swapped", swapped));
    bad.push(("older seq", r.state(4, T0_US + PERIOD_US, &p0)));
    bad.push((
        "seq repeated with another utime",
        r.state(5, T0_US + 7, &p0),
    ));

    for (what, state) in &bad {
        assert!(r.send(state).is_none(), "{what}: nothing published");
    }
    r.h.publish_raw("EE_STATE", b"\x00garbage that is no EE_STATE");
    r.h.publish_raw("EE_STATE", &[]);
    assert!(r.h.step().is_none());
    assert!(
        r.commands.is_empty() && r.statuses.is_empty(),
        "garbage: nothing published"
    );

    let ms = r.module_status();
    assert_eq!(ms.bad_inputs, bad.len() as i64);
    assert_eq!(ms.decode_errors, 2);
    assert_eq!(
        ms.state,
        ModuleStatus::STATE_RUNNING,
        "bad input is no fault"
    );
    assert!(
        ms.last_error.contains("seq 5 repeated"),
        "{}",
        ms.last_error
    );

    // The next valid state is served normally; its status says states were skipped.
    let mut direct = direct;
    let state = r.state(6, T0_US + PERIOD_US, &p0);
    let answer = r.send(&state).unwrap();
    let ev = direct
        .evaluate(t_of(T0_US + PERIOD_US, T0_US), &task(&r.scenario, &p0))
        .unwrap();
    assert_answer(&answer, ev, &state, 2);
    assert_ne!(answer.1.flags & PlannerStatus::FLAG_BAD_INPUT, 0);
    assert_eq!(answer.1.bad_inputs, bad.len() as i64);
    let (_, s) = r.send_at(7, T0_US + 2 * PERIOD_US, &p0);
    assert_eq!(
        s.flags & PlannerStatus::FLAG_BAD_INPUT,
        0,
        "only right after a skip"
    );
    // A reset starts the count of the new run at zero.
    r.control(StackControl::COMMAND_RESET);
    let (_, s) = r.send_at(8, T0_US + 3 * PERIOD_US, &p0);
    assert_eq!((s.run, s.bad_inputs), (1, 0));
}

/// A state that breaks a guarantee, what the fault must name, and the flag.
fn guard_case(r: &Rig, guard: u32) -> (EeState, &'static str) {
    let mut p = r.start();
    match guard {
        // At t = 5 s (25,000 real-time ticks later: within the accepted window), ρ is ~1 cm;
        // the start's formation error (0.93 m) is far outside.
        flags::BOUND_LEFT => (
            r.state(1 + 25_000, T0_US + 5_000_000, &p),
            "bound left: e12_y",
        ),
        // Agent 2 inside the obstacle at (0.2, -0.15).
        flags::COLLISION => {
            p[1][0] = 0.2;
            p[1][1] = -0.15;
            (
                r.state(2, T0_US + PERIOD_US, &p),
                "collision: agent2 (right_arm) - obstacle1",
            )
        }
        // Agent 1 at 0.96 m from the centre: beyond r_w − r = 0.95 m.
        flags::OUTSIDE_WORKSPACE => {
            p[0][1] = (0.96f64.powi(2) - p[0][0].powi(2)).sqrt();
            (
                r.state(2, T0_US + PERIOD_US, &p),
                "outside the workspace: agent1 (left_arm)",
            )
        }
        _ => unreachable!(),
    }
}

#[test]
fn each_broken_guarantee_latches_zero_and_faulted_until_reset() {
    for guard in [
        flags::BOUND_LEFT,
        flags::COLLISION,
        flags::OUTSIDE_WORKSPACE,
    ] {
        // Real time: the bound-left state is seconds of ticks after the first.
        let mut r = Rig::with_mode("thesis-sim", RunMode::Realtime);
        let p0 = r.start();
        r.send_at(1, T0_US, &p0);
        let (bad, cause) = guard_case(&r, guard);
        // The direct planner agrees that this state trips exactly this guard.
        let ev = r
            .direct(&p0)
            .evaluate(
                t_of(bad.utime, T0_US),
                &task(&r.scenario, &[bad.arms[0].position, bad.arms[1].position]),
            )
            .unwrap()
            .clone();
        assert_eq!(ev.flags & flags::GUARDS, guard, "case {guard}");

        let (c, s) = r.send(&bad).unwrap();
        assert_eq!(c.flags, EeVelocityCommand::FLAG_FAULT_ZERO);
        assert!(c.velocity.iter().flatten().all(|&v| v == 0.0));
        assert_eq!(s.state, PlannerStatus::STATE_FAULTED);
        assert_eq!(s.flags as u32 & guard, guard);
        assert!(s.fault.contains(cause), "{guard}: {}", s.fault);
        assert_eq!(s.max_speed, 0.0);
        assert_eq!(
            (s.e.clone(), s.clearance.clone()),
            (ev.e.clone(), ev.clearance.clone())
        );
        assert_eq!(r.h.state(), State::Faulted);
        let ms = r.module_status();
        assert_eq!(ms.state, ModuleStatus::STATE_FAULTED);
        assert!(ms.last_error.contains(cause), "{}", ms.last_error);

        // A perfectly good state afterwards: still zero, still faulted, same cause.
        let (c, s) = r.send_at(bad.seq + 1, bad.utime + PERIOD_US, &p0);
        assert_eq!(c.flags, EeVelocityCommand::FLAG_FAULT_ZERO);
        assert!(c.velocity.iter().flatten().all(|&v| v == 0.0));
        assert_eq!(s.state, PlannerStatus::STATE_FAULTED);
        assert!(s.fault.contains(cause));
        assert_eq!(
            s.flags as u32 & guard,
            guard,
            "the latched cause stays in the flags"
        );
        assert_eq!(r.h.context().counter(counters::FAULTS), 1);

        // Reset: Running again, and a normal new run from the next state.
        r.control(StackControl::COMMAND_RESET);
        assert_eq!(r.h.state(), State::Running);
        let utime = bad.utime + 2 * PERIOD_US;
        let state = r.state(bad.seq + 2, utime, &p0);
        let answer = r.send(&state).unwrap();
        let ev = r
            .direct(&p0)
            .evaluate(0.0, &task(&r.scenario, &p0))
            .unwrap()
            .clone();
        assert_answer(&answer, &ev, &state, 2);
        assert_eq!(answer.1.run, 1);
        assert_eq!(r.module_status().state, ModuleStatus::STATE_RUNNING);
    }
}

#[test]
fn a_fault_while_held_is_latched_and_shows_both() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    r.send_at(1, T0_US, &p0);
    r.control(StackControl::COMMAND_HOLD);
    let (bad, cause) = guard_case(&r, flags::COLLISION);
    let (c, s) = r.send(&bad).unwrap();
    assert_eq!(
        c.flags,
        EeVelocityCommand::FLAG_FAULT_ZERO | EeVelocityCommand::FLAG_HOLD
    );
    assert_eq!(s.state, PlannerStatus::STATE_FAULTED);
    assert!(s.fault.contains(cause));
    r.control(StackControl::COMMAND_RESUME);
    let (c, _) = r.send_at(3, bad.utime + PERIOD_US, &p0);
    assert_eq!(
        c.flags,
        EeVelocityCommand::FLAG_FAULT_ZERO,
        "resume does not clear a fault"
    );
}

#[test]
fn realtime_mode_answers_the_same_as_lockstep() {
    let mut lock = Rig::new("thesis-sim");
    let mut real = Rig::with_mode("thesis-sim", RunMode::Realtime);
    let p0 = lock.start();
    for k in 0..3 {
        // The monotonic clock is not used for control: let it run differently.
        real.h.advance(Duration::from_millis(37));
        let (mut a, mut sa) = lock.send_at(k, T0_US + k * PERIOD_US, &p0);
        let (mut b, mut sb) = real.send_at(k, T0_US + k * PERIOD_US, &p0);
        // Not the computation's: the wall clock, and each harness's stack and instance.
        for (c, s) in [(&mut a, &mut sa), (&mut b, &mut sb)] {
            (c.host_utime, c.stack_id, c.instance) = (0, 0, 0);
            (s.host_utime, s.stack_id, s.instance) = (0, 0, 0);
        }
        assert_eq!((a, sa), (b, sb));
    }
}

#[test]
fn dumbo_experiment_configs_answer_with_their_arms() {
    for name in ["dumbo-exp1", "dumbo-exp2"] {
        let mut r = Rig::new(name);
        let p0 = r.start();
        let state = r.state(1, 0, &p0);
        let answer = r.send(&state).unwrap();
        let ev = r
            .direct(&p0)
            .evaluate(0.0, &task(&r.scenario, &p0))
            .unwrap()
            .clone();
        assert_answer(&answer, &ev, &state, 2);
        // docs/scenarios.md#dumbo-exp1: the experiment starts nearly flat (phi ≈ 1 - 7e-7).
        assert!(answer.1.phi > 0.999, "{name}: phi = {}", answer.1.phi);
    }
}

#[test]
fn channel_names_come_from_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("planner.ron");
    let scenario = repo("config/scenarios/thesis-sim.ron");
    std::fs::write(
        &cfg,
        format!(
            "(scenario: {:?}, channels: (ee_state: \"EE_B\", command: \"CMD_B\", status: \"ST_B\"))",
            scenario.display().to_string()
        ),
    )
    .unwrap();
    let (setup, _) = module_kit::load_setup::<Planner>(&cfg, &NoArgs {}).unwrap();
    let mut h = Harness::<Planner>::new(setup).unwrap();
    let cmds = h.collect::<EeVelocityCommand>("CMD_B");
    let sts = h.collect::<PlannerStatus>("ST_B");
    let defaults = h.collect::<EeVelocityCommand>("EE_VELOCITY_COMMAND");
    let r = Rig::new("thesis-sim");
    let state = r.state(1, 0, &r.start());
    h.publish("EE_STATE", &state);
    h.step();
    assert!(cmds.is_empty(), "the default input is not read");
    h.publish("EE_B", &state);
    h.step();
    assert_eq!((cmds.len(), sts.len(), defaults.len()), (1, 1, 0));
}

#[test]
fn config_errors_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = repo("config/scenarios/thesis-sim.ron")
        .display()
        .to_string();
    for (text, key) in [
        (format!("(scenario: {scenario:?}, chanels: ())"), "chanels"),
        (
            format!("(scenario: {scenario:?}, channels: (command: \"EE_STATE\"))"),
            "channels.command",
        ),
        (
            format!("(scenario: {scenario:?}, channels: (status: \" \"))"),
            "channels.status",
        ),
        ("(scenario: \"missing.ron\")".to_string(), "missing.ron"),
    ] {
        let cfg = dir.path().join("bad.ron");
        std::fs::write(&cfg, &text).unwrap();
        let err = module_kit::load_setup::<Planner>(&cfg, &NoArgs {})
            .err()
            .unwrap_or_else(|| panic!("{text} must fail"));
        assert!(err.to_string().contains(key), "{text}: {err}");
    }
}

#[test]
fn a_run_that_starts_held_begins_its_time_at_resume() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    let mut direct = r.direct(&p0);
    let q = task(&r.scenario, &p0);
    r.control(StackControl::COMMAND_HOLD);
    for k in 0..3 {
        let (c, s) = r.send_at(k, T0_US + k * PERIOD_US, &p0);
        assert_eq!(c.flags, EeVelocityCommand::FLAG_HOLD);
        assert_eq!((s.state, s.t, s.run), (PlannerStatus::STATE_HELD, 0.0, 0));
    }
    r.control(StackControl::COMMAND_RESUME);
    // The first state after resume is still t = 0; time runs from there.
    for k in 3..5 {
        let state = r.state(k, T0_US + k * PERIOD_US, &p0);
        let answer = r.send(&state).unwrap();
        let ev = direct
            .evaluate(t_of(state.utime, T0_US + 3 * PERIOD_US), &q)
            .unwrap();
        assert_answer(&answer, ev, &state, 2);
    }
}

/// A spatial (XYZ) variant of thesis-sim: the command carries u_z.
#[test]
fn a_spatial_task_commands_all_three_axes() {
    let base = scenario("thesis-sim");
    let z = base.initial_positions[0].z;
    let text = std::fs::read_to_string(repo("config/scenarios/thesis-sim.ron")).unwrap();
    let robot = repo("config/robots/thesis-sim.ron").display().to_string();
    let text = text
        .replace("\"../robots/thesis-sim.ron\"", &format!("{robot:?}"))
        .replace("axes: XY", "axes: XYZ")
        .replace(
            "centre: [0.2, -0.15]",
            &format!("centre: [0.2, -0.15, {z}]"),
        )
        .replace("centre: [0, 0]", &format!("centre: [0, 0, {z}]"));
    let dir = tempfile::tempdir().unwrap();
    let scenario_file = dir.path().join("spatial.ron");
    std::fs::write(&scenario_file, text).unwrap();
    let cfg = dir.path().join("planner.ron");
    std::fs::write(&cfg, format!("(scenario: {:?})", "spatial.ron")).unwrap();
    let (setup, _) = module_kit::load_setup::<Planner>(&cfg, &NoArgs {}).unwrap();
    let spatial = setup.scenario.clone();
    assert_eq!(spatial.dim(), 3);
    let mut h = Harness::<Planner>::new(setup).unwrap();
    let cmds = h.collect::<EeVelocityCommand>("EE_VELOCITY_COMMAND");
    let sts = h.collect::<PlannerStatus>("PLANNER_STATUS");

    // Lift agent 1 a little out of the plane, so u_z is not zero.
    let mut world: Vec<[f64; 3]> = spatial
        .initial_positions
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect();
    let r = Rig::new("thesis-sim");
    h.publish("EE_STATE", &r.state(1, 0, &world));
    h.step();
    world[0][2] += 0.02;
    let state = r.state(2, PERIOD_US, &world);
    h.publish("EE_STATE", &state);
    h.step();
    let answer = (cmds.all()[1].clone(), sts.all()[1].clone());
    let mut direct = spatial.planner().unwrap();
    direct.start_run(&spatial.initial_task_positions()).unwrap();
    let ev = direct
        .evaluate(t_of(PERIOD_US, 0), &task(&spatial, &world))
        .unwrap();
    assert_answer(&answer, ev, &state, 3);
    assert_eq!(answer.1.num_components, 6, "two pairs x three axes");
    assert!(answer.0.velocity[0][2] != 0.0, "u_z of the lifted agent");
}

/// Every number of an answer is finite.
fn assert_all_finite((c, s): &(EeVelocityCommand, PlannerStatus), what: &str) {
    assert!(
        c.velocity.iter().flatten().all(|v| v.is_finite()),
        "{what}: {c:?}"
    );
    let scalars = [
        s.t,
        s.phi,
        s.goal_tolerance,
        s.min_margin,
        s.min_margin_m,
        s.max_speed,
    ];
    let lists = [
        &s.goal_distance,
        &s.e,
        &s.rho,
        &s.eps,
        &s.margin,
        &s.margin_m,
        &s.clearance,
    ];
    assert!(
        scalars
            .iter()
            .chain(lists.into_iter().flatten())
            .all(|v| v.is_finite()),
        "{what}: {s:?}"
    );
}

/// Positions no arm reaches (a forged or broken EE_STATE), from |p| ≈ 1e155 (where |p|²
/// overflows) to f64::MAX, in a running run and as a run's first state: every published
/// number is finite, and the distances are the true ones (saturated at f64::MAX), not a
/// zero that would read as "at the goal" or "touching".
#[test]
fn huge_positions_publish_only_finite_values() {
    for m in [1e155, 1e200, 1e300, f64::MAX] {
        let mut r = Rig::new("thesis-sim");
        let p0 = r.start();
        r.send_at(1, T0_US, &p0);
        let far = [[m, -m, 0.0], p0[1]];
        let answer = r.send_at(2, T0_US + PERIOD_US, &far);
        let what = format!("|p| = {m:e} while running");
        assert_all_finite(&answer, &what);
        let s = &answer.1;
        assert!(s.goal_distance[0] >= 0.99 * m, "{what}: {s:?}");
        assert!(s.clearance.iter().any(|&c| c >= 0.99 * m), "{what}: {s:?}");
        assert_eq!(s.state, PlannerStatus::STATE_FAULTED, "{what}");

        // A new run anchored far away.
        r.control(StackControl::COMMAND_RESET);
        let answer = r.send_at(3, T0_US + 2 * PERIOD_US, &[[m, m, 0.0], [-m, m, 0.0]]);
        let what = format!("|p| = {m:e} as the first state");
        assert_all_finite(&answer, &what);
        assert!(
            answer.1.goal_distance.iter().all(|&g| g >= 0.99 * m),
            "{what}"
        );
    }
}

#[test]
fn copies_of_one_reset_start_one_run() {
    let mut r = Rig::new("thesis-sim");
    let p0 = r.start();
    r.send_at(1, T0_US, &p0);
    // `dualarm reset` sends four copies of one command for delivery.
    r.h.control_copies(StackControl::COMMAND_RESET, "", "operator", 4);
    assert!(r.h.step().is_none());
    let waiting = r.statuses.take();
    assert_eq!(waiting.len(), 1, "one reset announced: {waiting:?}");
    assert_eq!(waiting[0].run, 1);
    let (_, s) = r.send_at(2, T0_US + PERIOD_US, &p0);
    assert_eq!(s.run, 1, "run + 1, once");
    assert_eq!(r.h.context().counter(counters::RUNS), 2);
    // The next reset (its own command id) is the next run.
    r.h.control_copies(StackControl::COMMAND_RESET, "", "operator", 4);
    r.h.step();
    assert_eq!(
        r.statuses.take().len(),
        1,
        "the second reset announced once"
    );
    let (_, s) = r.send_at(3, T0_US + 2 * PERIOD_US, &p0);
    assert_eq!(s.run, 2);
}

/// The accepted window of kinematics' EE_STATEs (docs/architecture.md#accepted-windows), in
/// both modes: forgeries with seq +1e9, utime +1e12, seq −5, the current seq again with
/// another utime, and a plausible next state from an instance nobody heard are each one bad
/// input, answered with nothing, and the genuine states go on being answered in the same run;
/// kinematics restarting (a live new instance, its seq from 0) continues the run (the arms'
/// drivers did not restart); after a reset any first state starts the next run.
#[test]
fn forged_states_are_bad_input_and_genuine_states_go_on() {
    const KINEMATICS: i64 = 801;
    const RESTARTED: i64 = 802;
    for mode in [RunMode::Lockstep, RunMode::Realtime] {
        let mut r = Rig::with_mode("thesis-sim", mode);
        r.h.hear_instance(KINEMATICS, ModuleStatus::STATE_RUNNING);
        r.h.step();
        let p0 = r.start();
        let from = |r: &Rig, instance, seq, utime| {
            let mut st = r.state(seq, utime, &p0);
            st.instance = instance;
            st
        };
        let genuine = |r: &mut Rig, instance, seq: i64, utime| {
            let st = from(r, instance, seq, utime);
            let (c, s) = r.send(&st).expect("a genuine state is answered");
            assert_eq!((c.seq, s.seq), (seq, seq), "{mode:?}");
            s
        };
        genuine(&mut r, KINEMATICS, 10, T0_US);
        genuine(&mut r, KINEMATICS, 11, T0_US + PERIOD_US);
        let mut seq = 12;
        let current = |seq: i64| T0_US + (seq - 10) * PERIOD_US;
        let forgeries = [
            ("seq +1e9", 1_000_000_011, current(12)),
            ("utime +1e12", 12, current(11) + 1_000_000_000_000),
            ("seq -5", 6, current(6)),
            ("the current seq with another utime", 11, current(11) + 7),
        ];
        for (what, forged_seq, utime) in forgeries {
            let before = r.h.context().counters().bad_inputs;
            let forged = from(
                &r,
                KINEMATICS,
                forged_seq + seq - 12,
                utime + (seq - 12) * PERIOD_US,
            );
            assert!(
                r.send(&forged).is_none(),
                "{mode:?}: {what} is not answered"
            );
            assert_eq!(
                r.h.context().counters().bad_inputs,
                before + 1,
                "{mode:?}: {what}"
            );
            let s = genuine(&mut r, KINEMATICS, seq, current(seq));
            assert_eq!(s.run, 0, "{mode:?}: the same run after {what}");
            assert_eq!(s.t, t_of(current(seq), T0_US), "{mode:?}");
            seq += 1;
        }
        let unknown = from(&r, 666, seq, current(seq));
        assert!(r.send(&unknown).is_none(), "{mode:?}: an unknown instance");
        genuine(&mut r, KINEMATICS, seq, current(seq));
        assert_eq!(r.h.context().counters().bad_inputs, 5, "{mode:?}");

        // kinematics restarts (its seq from 0): the same run goes on.
        r.h.hear_instance(KINEMATICS, ModuleStatus::STATE_STOPPED);
        r.h.hear_instance(RESTARTED, ModuleStatus::STATE_RUNNING);
        r.h.step();
        let s = genuine(&mut r, RESTARTED, 0, current(seq + 1));
        assert_eq!((s.run, s.t), (0, t_of(current(seq + 1), T0_US)), "{mode:?}");
        genuine(&mut r, RESTARTED, 1, current(seq + 2));
        let old = from(&r, KINEMATICS, seq + 1, current(seq + 3));
        assert!(r.send(&old).is_none(), "{mode:?}: the old instance is out");
        assert_eq!(r.h.context().counters().bad_inputs, 6, "{mode:?}");

        // Silence beyond the gap limit: the live kinematics' next state starts run 1, however
        // far its seq and utime moved (a state within the window would just continue).
        r.h.hear_instance(RESTARTED, ModuleStatus::STATE_RUNNING);
        r.h.advance(module_kit::seq_window::MAX_GAP + Duration::from_millis(10));
        r.h.hear_instance(RESTARTED, ModuleStatus::STATE_RUNNING);
        r.statuses.take();
        r.commands.take();
        let s = genuine(&mut r, RESTARTED, 1_000_000, current(seq) + 100_000_000);
        assert_eq!((s.run, s.t), (1, 0.0), "{mode:?}: a new run after the gap");
        genuine(
            &mut r,
            RESTARTED,
            1_000_001,
            current(seq) + 100_000_000 + PERIOD_US,
        );

        // A reset: the next state is the first of run 2, whoever sent it.
        r.control(StackControl::COMMAND_RESET);
        let s = genuine(&mut r, 4242, 500, 0);
        assert_eq!((s.run, s.t, s.bad_inputs), (2, 0.0, 0), "{mode:?}");
        genuine(&mut r, 4242, 501, PERIOD_US);
    }
}
