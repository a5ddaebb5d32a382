//! The dualarm planner module: NF-PPC end-effector velocities from EE_STATE.
//!
//! Layout: [`Planner`] (this file) is the [`module_kit::Module`]: it subscribes EE_STATE,
//! keeps the run (t from the state's utime, hold and reset, seq checks, the latched fault) and
//! publishes EE_VELOCITY_COMMAND and PLANNER_STATUS for every state it answers. The mathematics
//! is `dualarm_math::nfppc::Planner`, built from the scenario (`dualarm_config::Scenario`,
//! named by [`config`]). [`names`] gives the components, edges and flags their names for fault
//! causes and the tools. The tools of the same binary are [`eval`] (one evaluation as JSON) and
//! [`simulate`] (the task-space RK4 run, CSV and a summary), dispatched by [`tools`]; both
//! report through [`tool_error`].
//!
//! # Behaviour
//! - Agent i is EE_STATE `arms[i]`; names and count must match the scenario's robot.
//! - t = (utime − utime of the run's first state − time spent held) / 1e6 s. The first state of
//!   a run anchors it (`start_run(p)`: e0, ρ0, branches). STACK_CONTROL reset, or an arm's
//!   driver restarting (EE_STATE `arm_instance` changed to a live instance; its utime may start
//!   again), starts a new run (`run` + 1), and so does the first state after a gap longer than
//!   the window's (no state accepted for `seq_window::MAX_GAP`, from a live kinematics); utime
//!   going back alone never does. A run's anchor that the next state does not confirm (a state
//!   of the old run still in flight when the reset arrived, then the arms' new run at utime 0)
//!   is replaced by that state: the same run, anchored again. The monotonic
//!   clock is never used for control, in either mode.
//! - Every state passes the accepted window of kinematics' EE_STATEs
//!   (`module_kit::seq_window`): lockstep the seq last answered again with the same utime (a
//!   retry, answered again from the same (t, p), so with the same content) or the next; real
//!   time a newer seq within a bounded jump; utime consistent with the seq; another kinematics
//!   instance only when live. Outside it, or a lineage from a driver instance that is not
//!   live: bad input.
//! - Bad input (wrong arm count or names, a non-finite position, a state outside the window) is
//!   counted (`ctx.bad_input`, PLANNER_STATUS `bad_inputs`, FLAG_BAD_INPUT on the next status)
//!   and skipped: nothing is published for it. Undecodable bytes are counted by the runtime
//!   (MODULE_STATUS `decode_errors`).
//! - Hold: zero velocity with FLAG_HOLD, STATE_HELD; a span answered held does not count in
//!   t, so resume continues the same run with the bounds where they were.
//! - A broken guarantee (BOUND_LEFT, COLLISION, OUTSIDE_WORKSPACE) latches a fault: zero with
//!   FLAG_FAULT_ZERO for every following state, STATE_FAULTED with the cause, MODULE_STATUS
//!   Faulted, until STACK_CONTROL reset. A non-finite law (NON_FINITE) zeroes that one
//!   command. Nothing non-finite is ever published.

pub mod config;
pub mod eval;
pub mod names;
pub mod simulate;
pub mod tool_error;
pub mod tools;

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use dualarm_math::nfppc::{self, flags};
use lcmtypes::dualarm::{EeState, EeVelocityCommand, PlannerStatus};
use module_kit::monotonic_utime;
use module_kit::seq_window::{self, Limits, SeqWindow, Stamp};
use module_kit::{Context, Meta, Module, NoArgs};

use crate::config::{Channels, PlannerConfig, Setup};
use crate::names::BROKEN_GUARANTEE;

/// Custom MODULE_STATUS counters.
pub mod counters {
    /// Runs started (the first state, and every reset or driver restart after it).
    pub const RUNS: &str = "runs";
    /// States answered again (same seq and utime: a lockstep retry).
    pub const RETRIES: &str = "retries";
    /// Faults latched (broken guarantees).
    pub const FAULTS: &str = "faults";
    /// Commands zeroed because the law or a published value was not finite.
    pub const NON_FINITE: &str = "non_finite";
}

/// The module's inputs.
#[derive(Debug)]
pub enum Msg {
    State(EeState),
}

/// The anchor and clock of one run.
#[derive(Debug, Clone)]
struct Run {
    number: i32,
    start_utime: i64,
    /// Per arm: the driver instance whose statuses the run began with (EE_STATE
    /// `arm_instance`); another live one is a driver's restart, a new run.
    arm_instances: Vec<i64>,
    last_utime: i64,
    /// µs of utime answered held: not planner time.
    held_us: i64,
    /// The last state was answered held, so the span up to the next one is held too.
    last_held: bool,
}

/// What a well-formed state is to the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Admit {
    /// The first state of a run.
    Start,
    /// An arm's driver restarted (its `arm_instance` changed to a live instance): a new run.
    Restart { arm: usize, instance: i64 },
    /// The first state after a gap longer than the window's (`seq_window::MAX_GAP`): a new run.
    AfterGap,
    /// The run's anchor was never confirmed and kinematics' next state does not fit it (a
    /// state of the previous run still in flight when the reset arrived, then the arms' new
    /// run starting again at utime 0): the same run, anchored again on this state.
    Reanchor,
    /// The next state, or the last one again (a lockstep retry).
    Continue { retry: bool },
}

/// A latched fault: why, and which guard bits.
#[derive(Debug, Clone)]
struct Fault {
    cause: String,
    bits: u32,
}

/// The planner process.
pub struct Planner {
    planner: nfppc::Planner,
    arm_names: Vec<String>,
    dim: usize,
    goal_tolerance: f64,
    channels: Channels,
    /// kinematics' instance and the last answered EE_STATE's seq and utime.
    window: SeqWindow,
    /// `None` until the first state of a run.
    run: Option<Run>,
    next_run: i32,
    fault: Option<Fault>,
    bad_inputs: i64,
    /// A state was skipped since the last PLANNER_STATUS.
    skipped_since_status: bool,
    positions: Vec<f64>,
    command: EeVelocityCommand,
    status: PlannerStatus,
}

/// Replaces every non-finite value by 0; true if there was one.
fn sanitize(values: &mut [f64]) -> bool {
    let mut found = false;
    for v in values.iter_mut().filter(|v| !v.is_finite()) {
        *v = 0.0;
        found = true;
    }
    found
}

impl Module for Planner {
    type Config = PlannerConfig;
    type Args = NoArgs;
    type Setup = Setup;
    type Msg = Msg;
    const KIND: &'static str = "planner";
    const ABOUT: &'static str =
        "NF-PPC planner: end-effector velocities (EE_VELOCITY_COMMAND) from EE_STATE";

    fn configure(
        config: PlannerConfig,
        _: &NoArgs,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        Setup::load(config, file, files)
    }

    fn new(setup: Setup, ctx: &mut Context<Msg>) -> anyhow::Result<Self> {
        let scenario = &setup.scenario;
        let planner = scenario.planner()?;
        let arm_names: Vec<String> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| a.name().to_string())
            .collect();
        warn_if_negligible_start(
            &planner,
            &scenario.initial_task_positions(),
            scenario.name(),
        );
        ctx.subscribe::<EeState, _>(&setup.channels.ee_state, Msg::State)?;
        let n = planner.num_agents();
        let dim = planner.dim();
        let module = Planner {
            goal_tolerance: planner.params().options.goal_tolerance,
            positions: vec![0.0; n * dim],
            command: EeVelocityCommand {
                stack_id: ctx.stack_id(),
                instance: ctx.instance(),
                num_arms: n as i32,
                velocity: vec![[0.0; 3]; n],
                ..Default::default()
            },
            status: PlannerStatus {
                stack_id: ctx.stack_id(),
                instance: ctx.instance(),
                ..Default::default()
            },
            planner,
            arm_names,
            dim,
            channels: setup.channels,
            window: SeqWindow::new(Limits::new(
                ctx.mode(),
                std::time::Duration::from_secs_f64(scenario.period),
            )),
            run: None,
            next_run: 0,
            fault: None,
            bad_inputs: 0,
            skipped_since_status: false,
        };
        ctx.set_counter(counters::RUNS, 0);
        ctx.set_counter(counters::RETRIES, 0);
        ctx.set_counter(counters::FAULTS, 0);
        ctx.set_counter(counters::NON_FINITE, 0);
        Ok(module)
    }

    fn start(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        self.publish_waiting(ctx)
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        match msg {
            Msg::State(state) => self.on_state(ctx, &state, meta),
        }
    }

    fn on_reset(&mut self, ctx: &mut Context<Msg>, reason: &str) -> anyhow::Result<()> {
        tracing::info!(reason, "reset: the next state starts a new run");
        self.run = None;
        self.window.reset();
        self.fault = None;
        self.bad_inputs = 0;
        self.skipped_since_status = false;
        ctx.clear_fault();
        self.publish_waiting(ctx)
    }

    fn stop(&mut self, _: &mut Context<Msg>) -> anyhow::Result<()> {
        // Nothing to leave: without commands joint-resolution publishes nothing and the arms'
        // watchdogs stop them. A zero command for an answered seq would contradict its answer.
        Ok(())
    }
}

/// docs/nfppc.md#numerically-working-is-not-the-same-as-moving: warn at start-up when the
/// configuration's start speed is negligible.
fn warn_if_negligible_start(planner: &nfppc::Planner, p0: &[f64], scenario: &str) {
    let mut probe = planner.clone();
    if probe.start_run(p0).is_err() {
        return;
    }
    if let Ok(ev) = probe.evaluate(0.0, p0)
        && ev.flags & flags::NEGLIGIBLE_SPEED != 0
    {
        tracing::warn!(
            scenario,
            nav_speed = ev.nav_speed,
            "the navigation speed at the start is negligible: the run may barely move at first (K and lambda vs the obstacles, docs/nfppc.md#numerically-working-is-not-the-same-as-moving)"
        );
    }
}

impl Planner {
    /// The planner (its problem, parameters and current run anchor).
    pub fn planner(&self) -> &nfppc::Planner {
        &self.planner
    }

    /// Number of the current run (`None` while waiting for its first state).
    pub fn run_number(&self) -> Option<i32> {
        self.run.as_ref().map(|r| r.number)
    }

    /// The latched fault's cause.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_ref().map(|f| f.cause.as_str())
    }

    fn skip(&mut self, ctx: &mut Context<Msg>, why: String) -> anyhow::Result<()> {
        self.bad_inputs += 1;
        self.skipped_since_status = true;
        ctx.bad_input(why);
        Ok(())
    }

    /// Copies the task coordinates of every agent into `self.positions`, or says why the state
    /// is bad input.
    fn read_positions(&mut self, state: &EeState) -> Result<(), String> {
        let n = self.arm_names.len();
        if state.arms.len() != n || state.num_arms as usize != n {
            return Err(format!(
                "EE_STATE seq {} has {} arms, the scenario has {n}",
                state.seq,
                state.arms.len()
            ));
        }
        for (i, (arm, expected)) in state.arms.iter().zip(&self.arm_names).enumerate() {
            if arm.arm_name != *expected {
                return Err(format!(
                    "EE_STATE seq {} arms[{i}] is `{}`, expected `{expected}` (the robot's order)",
                    state.seq, arm.arm_name
                ));
            }
            if let Some(c) = arm.position.iter().position(|x| !x.is_finite()) {
                return Err(format!(
                    "EE_STATE seq {} arms[{i}] ({expected}) position[{c}] is not finite",
                    state.seq
                ));
            }
            let d = self.dim;
            self.positions[i * d..(i + 1) * d].copy_from_slice(&arm.position[..d]);
        }
        Ok(())
    }

    /// How a well-formed state relates to the run: its first state, a new run (an arm's
    /// driver restarted), the next state or a retry; or why it is bad input (outside the
    /// accepted window of kinematics' EE_STATEs, or an arm's lineage from an instance that
    /// is not live). Changes nothing.
    fn admit(
        &self,
        ctx: &Context<Msg>,
        state: &EeState,
        meta: &Meta,
    ) -> Result<(Admit, seq_window::Admit), String> {
        let window = self
            .window
            .check(stamp(state), meta.received, |i| ctx.is_live_instance(i));
        let Some(run) = &self.run else {
            let window = window.map_err(|e| format!("EE_STATE: {e}"))?;
            return Ok((Admit::Start, window));
        };
        let Some((arm, instance)) = seq_window::lineage_change(&run.arm_instances, state) else {
            let window = window.map_err(|e| format!("EE_STATE: {e}"))?;
            if window == seq_window::Admit::Rebase(seq_window::Rebase::AfterGap) {
                // No state for longer than the gap limit: the run's anchor and bounds are of
                // another time; a new run from where the arms are now.
                return Ok((Admit::AfterGap, window));
            }
            if window == seq_window::Admit::Rebase(seq_window::Rebase::Provisional) {
                return Ok((Admit::Reanchor, window));
            }
            let retry = window == seq_window::Admit::Repeat;
            return Ok((Admit::Continue { retry }, window));
        };
        if !ctx.is_live_instance(instance) {
            return Err(format!(
                "EE_STATE seq {} arms[{arm}] ({}) comes from driver instance {instance}, not \
                 live in the stack (the run's is {})",
                state.seq, state.arms[arm].arm_name, run.arm_instances[arm]
            ));
        }
        // The driver restarted: its utime starts again, kinematics' seq goes on.
        let window = match window {
            Ok(w) => w,
            Err(e) if e.is_utime_only() => seq_window::Admit::Rebase(seq_window::Rebase::Restart),
            Err(e) => return Err(format!("EE_STATE: {e}")),
        };
        Ok((Admit::Restart { arm, instance }, window))
    }

    fn start_run(&mut self, ctx: &mut Context<Msg>, state: &EeState) -> anyhow::Result<()> {
        self.anchor_run(state, self.next_run)?;
        self.next_run += 1;
        ctx.add_counter(counters::RUNS, 1);
        tracing::info!(
            run = self.next_run - 1,
            seq = state.seq,
            utime = state.utime,
            "run started"
        );
        Ok(())
    }

    /// Run `number` from `state` (its positions read): t = 0 there, e0 and ρ0 from it.
    fn anchor_run(&mut self, state: &EeState, number: i32) -> anyhow::Result<()> {
        self.planner.start_run(&self.positions)?;
        self.run = Some(Run {
            number,
            start_utime: state.utime,
            arm_instances: seq_window::lineage(state),
            last_utime: state.utime,
            held_us: 0,
            last_held: false,
        });
        Ok(())
    }

    fn on_state(
        &mut self,
        ctx: &mut Context<Msg>,
        state: &EeState,
        meta: &Meta,
    ) -> anyhow::Result<()> {
        if let Err(why) = self.read_positions(state) {
            return self.skip(ctx, why);
        }
        let held = ctx.is_held();
        let (admit, window) = match self.admit(ctx, state, meta) {
            Err(why) => return self.skip(ctx, why),
            Ok(a) => a,
        };
        self.window.commit(stamp(state), window, meta.received);
        match admit {
            Admit::Start => self.start_run(ctx, state)?,
            Admit::Restart { arm, instance } => {
                tracing::info!(
                    arm = %self.arm_names[arm],
                    instance,
                    "the arm's driver restarted (a new live instance): new run"
                );
                self.bad_inputs = 0;
                self.start_run(ctx, state)?;
            }
            Admit::AfterGap => {
                tracing::info!(seq = state.seq, "the first state after a long gap: new run");
                self.bad_inputs = 0;
                self.start_run(ctx, state)?;
            }
            Admit::Reanchor => {
                let number = self.run.as_ref().map_or(self.next_run, |r| r.number);
                tracing::info!(
                    run = number,
                    seq = state.seq,
                    utime = state.utime,
                    "the run's first state was not confirmed by the next: anchored again here"
                );
                self.anchor_run(state, number)?;
            }
            Admit::Continue { retry } => {
                if retry {
                    ctx.add_counter(counters::RETRIES, 1);
                }
                if let Some(run) = self.run.as_mut() {
                    if run.last_held {
                        run.held_us += state.utime - run.last_utime;
                    }
                    run.last_utime = state.utime;
                }
            }
        }
        let Some(run) = self.run.as_mut() else {
            return Ok(());
        };
        run.last_held = held;
        let run_number = run.number;
        let t = (state.utime - run.start_utime - run.held_us) as f64 * 1e-6;
        if let Err(e) = self.planner.evaluate(t, &self.positions) {
            // Cannot happen after the checks above; still never answer what was not evaluated.
            return self.skip(ctx, format!("EE_STATE seq {}: {e}", state.seq));
        }
        let ev = self.planner.evaluation();

        if self.fault.is_none() && ev.flags & BROKEN_GUARANTEE != 0 {
            let what = names::guard_cause(&self.planner, ev, &self.arm_names)
                .unwrap_or_else(|| "broken guarantee".to_string());
            let cause = format!("at t = {t:.6} s (EE_STATE seq {}): {what}", state.seq);
            ctx.latch_fault(&cause);
            ctx.add_counter(counters::FAULTS, 1);
            self.fault = Some(Fault {
                cause,
                bits: ev.flags & BROKEN_GUARANTEE,
            });
        }

        // The command.
        let d = self.dim;
        let mut command_flags = 0;
        if self.fault.is_some() {
            command_flags |= EeVelocityCommand::FLAG_FAULT_ZERO;
        }
        if held {
            command_flags |= EeVelocityCommand::FLAG_HOLD;
        }
        let moving = command_flags == 0 && ev.flags & flags::NON_FINITE == 0;
        let mut non_finite = ev.flags & flags::NON_FINITE != 0;
        for (i, v) in self.command.velocity.iter_mut().enumerate() {
            *v = [0.0; 3];
            if moving {
                v[..d].copy_from_slice(&ev.u[i * d..(i + 1) * d]);
            }
        }
        if self
            .command
            .velocity
            .iter()
            .flatten()
            .any(|x| !x.is_finite())
        {
            self.command.velocity.iter_mut().for_each(|v| *v = [0.0; 3]);
            non_finite = true;
        }
        let max_speed = self
            .command
            .velocity
            .iter()
            .map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        self.command.utime = state.utime;
        self.command.seq = state.seq;
        self.command.flags = command_flags;

        // The status, every field from this evaluation.
        let s = &mut self.status;
        s.utime = state.utime;
        s.seq = state.seq;
        s.state = if self.fault.is_some() {
            PlannerStatus::STATE_FAULTED
        } else if held {
            PlannerStatus::STATE_HELD
        } else {
            PlannerStatus::STATE_RUNNING
        };
        s.run = run_number;
        s.t = t;
        s.phi = ev.phi;
        s.num_agents = self.arm_names.len() as i32;
        s.dim = d as i32;
        refill(&mut s.goal_distance, &ev.goal_distance);
        s.goal_tolerance = self.goal_tolerance;
        s.goal_reached = ev.flags & flags::GOAL_REACHED != 0;
        s.num_components = ev.e.len() as i32;
        refill(&mut s.e, &ev.e);
        refill(&mut s.rho, &ev.rho);
        refill(&mut s.eps, &ev.eps);
        refill(&mut s.margin, &ev.margin);
        refill(&mut s.margin_m, &ev.margin_m);
        // No components (one agent): no bound to be near; the largest finite number stands
        // for the library's +∞.
        (s.min_margin, s.min_margin_m) = if ev.e.is_empty() {
            (f64::MAX, f64::MAX)
        } else {
            (ev.min_margin, ev.min_margin_m)
        };
        s.num_edges = ev.clearance.len() as i32;
        refill(&mut s.clearance, &ev.clearance);
        s.max_speed = max_speed;
        let mut bits = ev.flags;
        if let Some(f) = &self.fault {
            bits |= f.bits;
        }
        if held {
            bits |= PlannerStatus::FLAG_HELD as u32;
        }
        if std::mem::take(&mut self.skipped_since_status) {
            bits |= PlannerStatus::FLAG_BAD_INPUT as u32;
        }
        s.bad_inputs = self.bad_inputs;
        s.fault = self
            .fault
            .as_ref()
            .map_or_else(String::new, |f| f.cause.clone());
        for values in [
            &mut s.goal_distance,
            &mut s.e,
            &mut s.rho,
            &mut s.eps,
            &mut s.margin,
            &mut s.margin_m,
            &mut s.clearance,
        ] {
            non_finite |= sanitize(values);
        }
        let mut scalars = [s.t, s.phi, s.min_margin, s.min_margin_m];
        non_finite |= sanitize(&mut scalars);
        [s.t, s.phi, s.min_margin, s.min_margin_m] = scalars;
        if non_finite {
            bits |= PlannerStatus::FLAG_NON_FINITE as u32;
            ctx.add_counter(counters::NON_FINITE, 1);
        }
        s.flags = bits as i32;

        let now = monotonic_utime();
        self.command.host_utime = now;
        self.status.host_utime = now;
        ctx.publish(&self.channels.command, &self.command)?;
        ctx.publish(&self.channels.status, &self.status)?;
        Ok(())
    }

    /// PLANNER_STATUS STATE_WAITING: no state of the run yet (after start and every reset).
    /// Carries no per-agent values (every count 0), only the run number to come.
    fn publish_waiting(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        let status = PlannerStatus {
            utime: 0,
            stack_id: ctx.stack_id(),
            instance: ctx.instance(),
            seq: -1,
            host_utime: monotonic_utime(),
            state: PlannerStatus::STATE_WAITING,
            run: self.next_run,
            dim: self.dim as i32,
            goal_tolerance: self.goal_tolerance,
            ..Default::default()
        };
        ctx.publish(&self.channels.status, &status)?;
        Ok(())
    }
}

/// The state's place in kinematics' stream.
fn stamp(state: &EeState) -> Stamp {
    Stamp {
        instance: state.instance,
        seq: state.seq,
        utime: state.utime,
    }
}

/// `dst = src`, reusing `dst`'s allocation.
fn refill(dst: &mut Vec<f64>, src: &[f64]) {
    dst.clear();
    dst.extend_from_slice(src);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_zeroes_only_non_finite_values() {
        let mut v = [1.5, f64::NAN, -2.0, f64::INFINITY, f64::NEG_INFINITY];
        assert!(sanitize(&mut v));
        assert_eq!(v, [1.5, 0.0, -2.0, 0.0, 0.0]);
        assert!(!sanitize(&mut v));
    }
}
