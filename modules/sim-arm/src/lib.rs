//! The dualarm sim-arm module: every arm of the scenario's robot simulated as an ideal
//! velocity-controlled arm, the swap-in for the arm-io hardware driver (same channels, same
//! types: `<ARM>_STATUS` out, `<ARM>_COMMAND` in).
//!
//! Layout: [`config`] is the module's config file and the validated [`Setup`] (scenario,
//! limits, channels, timeouts); [`arm`] is one arm as pure logic ([`arm::ArmModel`]: limits,
//! integration, command checks); this file is the [`Module`] implementation, [`SimArm`], with
//! the two ways time runs:
//!
//! - **Lockstep** (default): status k of every arm (one seq; `utime = n · period_us`, n the
//!   steps since the run began, so `utime = k · period_us` in the first run), then
//!   wait for one valid command per arm with `arm_seq == k`, then one step of exactly the
//!   scenario's period and status k + 1. Commands for another seq are stale (counted, ignored).
//!   Missing commands: status k again after `retry_timeout` (FLAG_RETRY, `retries` + 1); after
//!   `max_retries` a latched fault (FLAG_FAULT) until STACK_CONTROL reset. Before the first step
//!   of a run the re-publication goes on without a fault (the pipeline may still be starting).
//!   Hold stops stepping; held or faulted, status k is re-published at 10 Hz, standing.
//! - **Real time** (`--mode realtime`): a ticker at the scenario's rate; each tick integrates the
//!   elapsed monotonic time (at most two periods) with each arm's latest valid command; `utime`
//!   is CLOCK_MONOTONIC in µs. An arm whose last valid command is older than
//!   `command_timeout` stands (FLAG_WATCHDOG, one watchdog trip per expiry).
//!
//! In both modes sim-arm measures, on its monotonic clock, the time from publishing status k to
//! receiving each arm's first command answering k (module_kit::latency): MODULE_STATUS
//! counters `rt_p50_us`, `rt_p99_us`, `rt_p999_us`, `rt_max_us`, `rt_samples`, `rt_lost`
//! (statuses an arm's command did not answer within 1 s), refreshed every 100 seqs and at the
//! stop, and `seq` (the latest status seq); `dualarm bench` reads them.
//!
//! In both modes an arm stands until its first valid command of the run
//! (FLAG_WAITING_FIRST_COMMAND). Reset (STACK_CONTROL): fault cleared, initial joints, a new
//! run. The seq goes on counting (a status after a reset always has a new seq, so no seq is
//! ever published with two different positions). Lockstep utime starts again at 0, so the
//! planner sees a new run from the message time alone (its "utime went back" rule), even if
//! the reset reached only sim-arm or reached the planner after an old state; in real time
//! utime stays the monotonic clock and the planner's own reset starts its run.

pub mod arm;
pub mod config;

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use anyhow::bail;
use dualarm_config::{ConfigError, FileSet, LoadedFile};
use lcmtypes::dualarm::{ArmCommand, ArmStatus};
use module_kit::latency::RoundTrips;
use module_kit::{
    Context, Meta, Module, MonotonicMicros, NoArgs, RunMode, Tick, TickerId, Watchdog,
    WatchdogState,
};

use arm::{ArmModel, CommandError};
pub use config::{ArmSetup, Setup, SimArmConfig};
use module_kit::arm_command;

/// While held or faulted (lockstep), the current status is re-published this often.
pub const STANDING_STATUS_PERIOD: Duration = Duration::from_millis(100);

/// Names of the module-specific counters in MODULE_STATUS.
pub mod counters {
    pub use module_kit::arm_command::counters::{RETRIES, SAFE_ZEROS, STALE_COMMANDS};
    /// Commands dropped by `inject.ignore_first_command_for_seqs`.
    pub const INJECTED_DROPS: &str = "injected_drops";
    /// STACK_CONTROL resets (new runs).
    pub const RESETS: &str = "resets";
    /// Seq of the latest status (one per step: the benchmark's tick count).
    pub const SEQ: &str = "seq";
    // Round trips (status published → first command answering it received, per arm, on
    // the monotonic clock): `rt_samples`, `rt_p50_us`, `rt_p99_us`, `rt_p999_us`,
    // `rt_max_us`, `rt_lost`; see module_kit::latency.
}

/// The round-trip counters are refreshed every this many seqs (and at the stop).
const ROUND_TRIP_REPORT_EVERY: i64 = 100;

/// sim-arm's input.
#[derive(Debug)]
pub enum Msg {
    /// A command on the command channel of arm `arm` (robot order).
    Command { arm: usize, command: ArmCommand },
}

/// One arm's module-side state around its [`ArmModel`].
struct SimulatedArm {
    model: ArmModel,
    /// Reused for every publication (no allocation per tick).
    status: ArmStatus,
    /// Lockstep: the command applied in the step that produced the current status. Real
    /// time: the latest accepted command.
    commanded: Vec<f64>,
    command_seq: i64,
    last_command_at: Option<Instant>,
    /// The latest command on this arm's channel was refused for a non-finite value.
    non_finite: bool,
    /// Lockstep: the command answering the current seq, once it arrived.
    pending: Option<Vec<f64>>,
    /// Real time: expires `command_timeout` after the last valid command.
    watchdog: Watchdog,
    watchdog_expired: bool,
    /// No command applied yet in this run.
    waiting: bool,
}

impl SimulatedArm {
    fn new(setup: ArmSetup, command_timeout: Duration, mode: RunMode) -> Self {
        let n = setup.initial_q.len();
        let status = ArmStatus {
            arm_name: setup.name.clone(),
            mode: match mode {
                RunMode::Lockstep => ArmStatus::MODE_LOCKSTEP,
                RunMode::Realtime => ArmStatus::MODE_REALTIME,
            },
            num_joints: n as i32,
            position: vec![0.0; n],
            velocity: vec![0.0; n],
            commanded_velocity: vec![0.0; n],
            command_seq: -1,
            command_age: -1.0,
            ..Default::default()
        };
        SimulatedArm {
            model: ArmModel::new(setup),
            status,
            commanded: vec![0.0; n],
            command_seq: -1,
            last_command_at: None,
            non_finite: false,
            pending: None,
            watchdog: Watchdog::new(command_timeout),
            watchdog_expired: false,
            waiting: true,
        }
    }

    /// A new run: initial joints, no command.
    fn reset(&mut self) {
        self.model.reset();
        self.commanded.fill(0.0);
        self.command_seq = -1;
        self.last_command_at = None;
        self.non_finite = false;
        self.pending = None;
        self.watchdog.reset();
        self.watchdog_expired = false;
        self.waiting = true;
    }
}

/// The sim-arm module (see the crate documentation).
pub struct SimArm {
    arms: Vec<SimulatedArm>,
    mode: RunMode,
    /// s, the scenario's period: the lockstep step, and the real-time ticker.
    period: f64,
    period_us: i64,
    max_retries: u32,
    /// Seq of the latest status (one counter for every arm).
    seq: i64,
    /// µs, utime of the latest status.
    utime: i64,
    /// Re-publications of the current seq (lockstep).
    retries: i32,
    /// First seq of the current run: commands answering earlier statuses are stale.
    run_first_seq: i64,
    fault: Option<String>,
    drop_first_command_for_seqs: BTreeSet<i64>,
    clock: MonotonicMicros,
    retry_ticker: Option<TickerId>,
    standing_ticker: Option<TickerId>,
    control_ticker: Option<TickerId>,
    /// Real time: when the previous step ended.
    last_step_at: Instant,
    /// Status → command latency (diagnostics, monotonic clock).
    round_trips: RoundTrips,
    stopped: bool,
}

impl SimArm {
    /// Seq of the latest status.
    pub fn seq(&self) -> i64 {
        self.seq
    }

    /// Joint positions (rad) of arm `i` (robot order).
    pub fn position(&self, i: usize) -> &[f64] {
        self.arms[i].model.position()
    }

    /// Publishes the current status of every arm, robot order.
    fn publish_all(&mut self, ctx: &mut Context<Msg>, extra_flags: i32) -> anyhow::Result<()> {
        let now = ctx.now();
        let host_utime = self.clock.us(now);
        let overruns = match self.mode {
            // Lockstep has no cycle to overrun; the runtime's count would only be noise.
            RunMode::Lockstep => 0,
            RunMode::Realtime => ctx.counters().overruns.min(i32::MAX as i64) as i32,
        };
        let held = ctx.is_held();
        for arm in &mut self.arms {
            let limits = arm.model.limits();
            let mut flags = extra_flags;
            for (on, flag) in [
                (arm.waiting, ArmStatus::FLAG_WAITING_FIRST_COMMAND),
                (arm.watchdog_expired, ArmStatus::FLAG_WATCHDOG),
                (limits.position_limited, ArmStatus::FLAG_POSITION_LIMITED),
                (limits.velocity_limited, ArmStatus::FLAG_VELOCITY_LIMITED),
                (self.fault.is_some(), ArmStatus::FLAG_FAULT),
                (held, ArmStatus::FLAG_HELD),
                (arm.non_finite, ArmStatus::FLAG_NON_FINITE_COMMAND),
            ] {
                if on {
                    flags |= flag;
                }
            }
            let s = &mut arm.status;
            s.utime = self.utime;
            s.seq = self.seq;
            s.host_utime = host_utime;
            s.position.copy_from_slice(arm.model.position());
            s.velocity.copy_from_slice(arm.model.velocity());
            s.commanded_velocity.copy_from_slice(&arm.commanded);
            s.command_seq = arm.command_seq;
            s.command_age = arm
                .last_command_at
                .map_or(-1.0, |t| now.saturating_duration_since(t).as_secs_f64());
            s.flags = flags;
            s.limited_joints = limits.limited_joints as i32;
            s.retries = self.retries;
            s.overruns = overruns;
            s.bus_load = 0.0;
            s.fault.clear();
            if let Some(f) = &self.fault {
                s.fault.push_str(f);
            }
            let finite = s
                .position
                .iter()
                .chain(&s.velocity)
                .chain(&s.commanded_velocity)
                .all(|x| x.is_finite());
            if !finite {
                // Cannot happen with checked commands and finite limits; never publish it.
                bail!(
                    "arm `{}`: non-finite joint state at seq {}",
                    s.arm_name,
                    s.seq
                );
            }
            ctx.publish(&arm.model.setup().status_channel, &arm.status)?;
        }
        // `now` was taken before the first status went out: the round trip includes sending
        // every arm's status (module_kit::latency; the bench relay stamps at the same point).
        self.round_trips.published(self.seq, now);
        ctx.set_counter(counters::SEQ, self.seq);
        if self.seq % ROUND_TRIP_REPORT_EVERY == 0 {
            self.round_trips.report(ctx);
        }
        Ok(())
    }

    /// Lockstep utime of the current seq: simulated time since the run began.
    fn lockstep_utime(&self) -> i64 {
        (self.seq - self.run_first_seq) * self.period_us
    }

    fn restart_retry_timer(&self, ctx: &mut Context<Msg>) {
        if let Some(id) = self.retry_ticker {
            ctx.restart_ticker(id);
        }
    }

    /// Standing re-publications follow the hold or fault at their own period.
    fn restart_standing_timer(&self, ctx: &mut Context<Msg>) {
        if let Some(id) = self.standing_ticker {
            ctx.restart_ticker(id);
        }
    }

    fn lockstep_command(
        &mut self,
        ctx: &mut Context<Msg>,
        i: usize,
        command: ArmCommand,
        received: Instant,
    ) -> anyhow::Result<()> {
        if command.arm_seq != self.seq {
            ctx.add_counter(counters::STALE_COMMANDS, 1);
            return Ok(());
        }
        let arm = &mut self.arms[i];
        arm.last_command_at = Some(received);
        if self.fault.is_some() || ctx.is_held() || self.stopped {
            // Held or faulted arms do not step; after resume status k is published again and
            // answered afresh.
            return Ok(());
        }
        arm.pending = Some(command.velocity);
        if self.arms.iter().all(|a| a.pending.is_some()) {
            self.lockstep_step(ctx)?;
        }
        Ok(())
    }

    /// One step of exactly one period with the commands answering the current seq.
    fn lockstep_step(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        let answered = self.seq;
        if self.arms.iter().any(|a| a.waiting) {
            tracing::info!(seq = answered, "first commands of the run");
        }
        for arm in &mut self.arms {
            if let Some(command) = arm.pending.take() {
                arm.model.step(&command, self.period);
                arm.commanded = command;
                arm.command_seq = answered;
                arm.waiting = false;
            }
        }
        self.seq += 1;
        self.utime = self.lockstep_utime();
        self.retries = 0;
        self.publish_all(ctx, 0)?;
        self.restart_retry_timer(ctx);
        Ok(())
    }

    /// The retry timer expired with commands missing for the current seq.
    fn lockstep_retry(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if ctx.is_held() || self.fault.is_some() {
            return Ok(());
        }
        let starting = self.arms.iter().any(|a| a.waiting);
        let missing = self
            .arms
            .iter()
            .filter(|a| a.pending.is_none())
            .map(|a| a.model.name());
        let exhausted = arm_command::retries_exhausted(
            self.seq,
            self.retries,
            self.max_retries,
            starting,
            missing,
        );
        if let Some(reason) = exhausted {
            ctx.latch_fault(&reason);
            self.fault = Some(reason);
            for arm in &mut self.arms {
                arm.pending = None;
                arm.model.stand();
            }
            self.restart_standing_timer(ctx);
            return self.publish_all(ctx, 0);
        }
        self.retries = arm_command::count_retry(ctx, self.seq, self.retries);
        self.publish_all(ctx, ArmStatus::FLAG_RETRY)
    }

    fn realtime_command(
        &mut self,
        ctx: &mut Context<Msg>,
        i: usize,
        command: ArmCommand,
        received: Instant,
    ) -> anyhow::Result<()> {
        let arm = &mut self.arms[i];
        if command.arm_seq > self.seq {
            ctx.bad_input(format_args!(
                "arm `{}`: command answers seq {}, the latest status is {}",
                arm.model.name(),
                command.arm_seq,
                self.seq
            ));
            return Ok(());
        }
        // Older than the latest accepted one, or answering a status of a previous run.
        if command.arm_seq < arm.command_seq.max(self.run_first_seq) {
            ctx.add_counter(counters::STALE_COMMANDS, 1);
            return Ok(());
        }
        arm.commanded = command.velocity;
        arm.command_seq = command.arm_seq;
        arm.last_command_at = Some(received);
        arm.watchdog.feed(received);
        arm.waiting = false;
        Ok(())
    }

    /// One real-time step: the elapsed time (at most two periods) with the latest commands.
    fn realtime_tick(&mut self, ctx: &mut Context<Msg>, now: Instant) -> anyhow::Result<()> {
        let bound = Duration::from_micros(2 * self.period_us as u64);
        let dt = now
            .saturating_duration_since(self.last_step_at)
            .min(bound)
            .as_secs_f64();
        self.last_step_at = now;
        self.seq += 1;
        self.utime = self.clock.us(now);
        let held = ctx.is_held();
        for arm in &mut self.arms {
            let state = arm.watchdog.check(now);
            arm.watchdog_expired = matches!(state, WatchdogState::Expired { .. });
            if let WatchdogState::Expired { newly: true } = state {
                let age = arm.watchdog.age(now).unwrap_or_default();
                ctx.watchdog_trip(format_args!(
                    "arm `{}`: no valid command for {:.3} s",
                    arm.model.name(),
                    age.as_secs_f64()
                ));
            }
            if held || state != WatchdogState::Fresh {
                arm.model.stand();
            } else {
                arm.model.step(&arm.commanded, dt);
            }
        }
        self.publish_all(ctx, 0)
    }
}

impl Module for SimArm {
    type Config = SimArmConfig;
    type Args = NoArgs;
    type Setup = Setup;
    type Msg = Msg;
    const KIND: &'static str = "sim-arm";
    const ABOUT: &'static str =
        "Simulated arms (lockstep or real time): <ARM>_STATUS out, <ARM>_COMMAND in";

    fn configure(
        config: SimArmConfig,
        _: &NoArgs,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        config.into_setup(file, files)
    }

    fn new(setup: Setup, ctx: &mut Context<Msg>) -> anyhow::Result<Self> {
        let mode = ctx.mode();
        for (i, arm) in setup.arms.iter().enumerate() {
            ctx.subscribe(&arm.command_channel, move |command: ArmCommand| {
                Msg::Command { arm: i, command }
            })?;
        }
        let (retry_ticker, standing_ticker, control_ticker) = match mode {
            RunMode::Lockstep => (
                Some(ctx.add_ticker(setup.retry_timeout)),
                Some(ctx.add_ticker(STANDING_STATUS_PERIOD)),
                None,
            ),
            RunMode::Realtime => (
                None,
                None,
                Some(ctx.add_ticker(Duration::from_micros(setup.period_us as u64))),
            ),
        };
        let now = ctx.now();
        let arm_count = setup.arms.len();
        let arms = setup
            .arms
            .into_iter()
            .map(|a| SimulatedArm::new(a, setup.command_timeout, mode))
            .collect();
        Ok(SimArm {
            arms,
            mode,
            period: setup.period,
            period_us: setup.period_us,
            max_retries: setup.max_retries,
            seq: 0,
            utime: 0,
            retries: 0,
            run_first_seq: 0,
            fault: None,
            drop_first_command_for_seqs: setup.drop_first_command_for_seqs,
            clock: MonotonicMicros::new(now),
            retry_ticker,
            standing_ticker,
            control_ticker,
            last_step_at: now,
            round_trips: RoundTrips::new(arm_count),
            stopped: false,
        })
    }

    fn start(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        for name in [
            counters::RETRIES,
            counters::STALE_COMMANDS,
            counters::INJECTED_DROPS,
            counters::RESETS,
        ] {
            ctx.set_counter(name, 0);
        }
        let now = ctx.now();
        self.last_step_at = now;
        self.utime = match self.mode {
            RunMode::Lockstep => self.lockstep_utime(),
            RunMode::Realtime => self.clock.us(now),
        };
        let names: Vec<&str> = self.arms.iter().map(|a| a.model.name()).collect();
        tracing::info!(
            mode = self.mode.as_str(),
            arms = %names.join(", "),
            rate_hz = 1.0 / self.period,
            "simulated arms at their initial joints"
        );
        self.publish_all(ctx, 0)?;
        self.restart_retry_timer(ctx);
        Ok(())
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        let Msg::Command { arm: i, command } = msg;
        if self.stopped {
            return Ok(());
        }
        if self.drop_first_command_for_seqs.remove(&command.arm_seq) {
            ctx.add_counter(counters::INJECTED_DROPS, 1);
            tracing::debug!(arm_seq = command.arm_seq, "injected: command dropped");
            return Ok(());
        }
        self.round_trips.answered(i, command.arm_seq, meta.received);
        let arm = &mut self.arms[i];
        if let Err(e) = arm
            .model
            .check_command(&command.arm_name, &command.velocity)
        {
            if matches!(e, CommandError::NonFinite { .. }) {
                arm.non_finite = true;
            }
            ctx.bad_input(format_args!("{}: {e}", meta.channel));
            return Ok(());
        }
        arm.non_finite = false;
        let triage = arm_command::triage(self.mode, &command);
        if triage.zero_now {
            arm.commanded.iter_mut().for_each(|v| *v = 0.0);
        }
        if !triage.account(ctx, &meta.channel, command.arm_seq) {
            return Ok(());
        }
        match self.mode {
            RunMode::Lockstep => self.lockstep_command(ctx, i, command, meta.received),
            RunMode::Realtime => self.realtime_command(ctx, i, command, meta.received),
        }
    }

    fn on_tick(&mut self, ctx: &mut Context<Msg>, tick: &Tick) -> anyhow::Result<()> {
        if self.stopped {
            return Ok(());
        }
        let id = Some(tick.id);
        if id == self.control_ticker {
            self.realtime_tick(ctx, tick.now)
        } else if id == self.retry_ticker {
            self.lockstep_retry(ctx)
        } else if id == self.standing_ticker && (ctx.is_held() || self.fault.is_some()) {
            self.publish_all(ctx, 0)
        } else {
            Ok(())
        }
    }

    fn on_hold(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if self.mode == RunMode::Lockstep && !self.stopped {
            for arm in &mut self.arms {
                arm.pending = None;
                arm.model.stand();
            }
            self.restart_standing_timer(ctx);
            self.publish_all(ctx, 0)?;
        }
        Ok(())
    }

    fn on_resume(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if self.mode == RunMode::Lockstep && !self.stopped && self.fault.is_none() {
            // Status k again, not held: the pipeline answers it and the run goes on.
            self.publish_all(ctx, 0)?;
            self.restart_retry_timer(ctx);
        }
        Ok(())
    }

    fn on_reset(&mut self, ctx: &mut Context<Msg>, reason: &str) -> anyhow::Result<()> {
        ctx.clear_fault();
        self.fault = None;
        self.retries = 0;
        for arm in &mut self.arms {
            arm.reset();
        }
        ctx.add_counter(counters::RESETS, 1);
        tracing::info!(reason, "reset: a new run from the initial joints");
        if self.mode == RunMode::Lockstep && !self.stopped {
            // A new seq: the old one stays bound to the old positions.
            self.seq += 1;
            self.run_first_seq = self.seq;
            self.utime = self.lockstep_utime();
            self.publish_all(ctx, 0)?;
            self.restart_retry_timer(ctx);
        } else {
            // Real time: the next tick publishes the new run.
            self.run_first_seq = self.seq + 1;
        }
        Ok(())
    }

    fn stop(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        for arm in &mut self.arms {
            arm.pending = None;
            arm.model.stand();
        }
        if self.mode == RunMode::Realtime {
            // The arm stops now: one more status, standing where the last tick left it.
            self.seq += 1;
            self.utime = self.clock.us(ctx.now());
        }
        self.publish_all(ctx, 0)?;
        self.round_trips.report(ctx);
        Ok(())
    }
}
