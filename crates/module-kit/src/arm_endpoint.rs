//! The arm driver's side of the `<ARM>_STATUS`/`<ARM>_COMMAND` contract, written once for
//! every driver (sim-arm, arm-io): what differs between them is an [`ArmDevice`].
//!
//! [`ArmEndpoint`] owns the contract's state: the seq, the run's first seq and utime, each
//! arm's last accepted command, the lockstep retries and the real-time watchdogs, hold and
//! reset, the flag table, and every publication of a status (with its finite check). The
//! device moves the arms and reads their joints: an ideal simulated arm integrates its model;
//! the CAN driver advances bus time, runs a CAN cycle, halts its drivers and reports its
//! faults, and says when every reply of a cycle is in. The fault lives in one place: the
//! runtime's latched fault ([`Context::latch_fault`]), which the status's FAULT flag and
//! `fault` text show.
//!
//! - **Lockstep**: status k of every arm (one seq; utime = n · period_us, n the steps since
//!   the run began), then one valid command per arm with `arm_seq == k`, then one step of the
//!   device ([`ArmDevice::step`]) and status k + 1. Commands for another seq are stale
//!   (counted, ignored). Missing commands: status k again after the retry timeout
//!   (FLAG_RETRY, `retries` + 1); after `max_retries` a latched fault (FLAG_FAULT) until
//!   STACK_CONTROL reset, never while an arm still waits for its first command of the run.
//!   Held or faulted: nothing steps, status k is re-published at 10 Hz, standing.
//! - **Real time**: a ticker at the period; each tick one device tick with the latest
//!   accepted command of each arm ([`ArmDevice::tick`]), its status published when the
//!   device has every reading ([`ArmDevice::cycle_complete`]); utime is CLOCK_MONOTONIC in
//!   µs. A command older than the arm's command timeout stops it (FLAG_WATCHDOG, one watchdog
//!   trip per expiry); a safety zero stops it at once whatever seq it answers; a command
//!   answering a status not yet published is bad input, one older than the latest accepted
//!   or of an earlier run is stale; commands in the run's first `start_guard` are ignored
//!   (counted) when the driver has a guard.
//! - Both: each arm's commands pass their producer's accepted window
//!   ([`crate::seq_window`], by `arm_seq`): from joint-resolution's instance (another only
//!   when live), utime consistent with the seq; outside it, bad input, never applied (a
//!   real-time safety zero has already stopped the arm, nothing more is said). The driver's
//!   own seq rules above come first, so another seq stays stale as before.
//! - Both: an arm stands until its first valid command of the run
//!   (FLAG_WAITING_FIRST_COMMAND). A reset starts a new run: the seq goes on (a status after
//!   a reset always has a new seq), lockstep utime starts again at 0. The stop publishes a
//!   last standing status (lockstep: the same seq; real time: one more).
//!
//! MODULE_STATUS counters: [`counters`]; with round trips on (sim-arm), also the
//! status → command round trips of [`crate::latency`] and `seq`.

use std::time::{Duration, Instant};

use lcmtypes::dualarm::{ArmCommand, ArmStatus};

use crate::arm_command::{self, CommandError};
use crate::latency::RoundTrips;
use crate::seq_window::{Limits, SeqWindow, Stamp};
use crate::{Context, Meta, MonotonicMicros, RunMode, Tick, TickerId, Watchdog, WatchdogState};

/// While held or faulted (lockstep), the current status is re-published this often.
pub const STANDING_STATUS_PERIOD: Duration = Duration::from_millis(100);
/// With round trips on, their counters are refreshed every this many seqs (and at the stop).
const ROUND_TRIP_REPORT_EVERY: i64 = 100;

/// MODULE_STATUS counters of every arm driver.
pub mod counters {
    pub use crate::arm_command::counters::{RETRIES, SAFE_ZEROS, STALE_COMMANDS};
    /// STACK_CONTROL resets (new runs).
    pub const RESETS: &str = "resets";
    /// Real time, drivers with a start guard: commands ignored in the run's first moments.
    pub const GUARD_IGNORED: &str = "guard_ignored";
    /// With round trips on: the seq of the latest status (the benchmark's tick count).
    pub const SEQ: &str = "seq";
}

/// One arm of the endpoint.
#[derive(Debug, Clone)]
pub struct EndpointArm {
    /// The arm's name in the robot description (commands must carry it).
    pub name: String,
    pub status_channel: String,
    pub command_channel: String,
    /// Per joint: commanded (true) or braked (its velocity must be exactly 0).
    pub actuated: Vec<bool>,
    /// Real time: a command older than this stops the arm (FLAG_WATCHDOG).
    pub command_timeout: Duration,
}

/// How the endpoint runs.
#[derive(Debug, Clone)]
pub struct EndpointConfig {
    pub arms: Vec<EndpointArm>,
    /// The control period: the lockstep step's simulated time, the real-time ticker.
    pub period: Duration,
    /// µs, the period as an exact integer (lockstep utime = steps · period_us).
    pub period_us: i64,
    /// Lockstep: wait before a status is published again.
    pub retry_timeout: Duration,
    /// Lockstep: re-publications of one status before the fault.
    pub max_retries: u32,
    /// `ArmStatus.mode`.
    pub status_mode: i8,
    /// Real time: commands this soon after a run begins are ignored (`None`: no guard).
    pub start_guard: Option<Duration>,
    /// Measure status → command round trips (MODULE_STATUS `rt_*` and `seq`).
    pub round_trips: bool,
}

/// The joint fields of one arm's status, for the device to fill (all of length `num_joints`).
pub struct Joints<'a> {
    /// rad
    pub position: &'a mut [f64],
    /// rad/s
    pub velocity: &'a mut [f64],
    /// rad/s
    pub commanded_velocity: &'a mut [f64],
}

/// What the device says of one arm besides its joints.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ArmReport {
    /// The last step or cycle stopped a joint at a position limit.
    pub position_limited: bool,
    /// The last step or cycle clamped a commanded speed to its limit.
    pub velocity_limited: bool,
    /// Bit j: joint j was limited (either way).
    pub limited_joints: u32,
    /// Real time: the device's own count of late cycles; `None`: the loop's overruns.
    pub overruns: Option<u64>,
    /// Fraction of the bus's bitrate in use (0 without a bus).
    pub bus_load: f64,
}

/// What differs between arm drivers: how the arms move and how they are read. The endpoint
/// calls it; the device never publishes a status itself.
pub trait ArmDevice {
    /// Fills arm `arm`'s joints for its status. `commanded` is the endpoint's view of the
    /// arm's command (lockstep: the one applied in the step that produced the current status;
    /// real time: the latest accepted one; zeros before the first).
    fn report(&self, arm: usize, commanded: &[f64], joints: Joints<'_>) -> ArmReport;

    /// A run begins (the first one, or after a reset), before its first status.
    fn begin_run<M: 'static>(&mut self, ctx: &mut Context<M>) -> anyhow::Result<()>;

    /// Lockstep: one step of exactly one period, arm i with `commands[i]` (checked, full
    /// joint vectors: the commands answering the current status).
    fn step<M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        commands: &[Vec<f64>],
    ) -> anyhow::Result<()>;

    /// Real time: arm `arm`'s command (checked, full joint vector), received at `at`, is the
    /// latest.
    fn command(&mut self, _arm: usize, _velocity: &[f64], _at: Instant) -> anyhow::Result<()> {
        Ok(())
    }

    /// Real time: a safety zero for arm `arm` arrived at `at`: stop it now.
    fn zero(&mut self, _arm: usize, _at: Instant) -> anyhow::Result<()> {
        Ok(())
    }

    /// Real time: one control tick at `now`. `apply[i]` is what arm i moves with (`None`: it
    /// stands: held, no command yet, or its command is older than the timeout); `held` says
    /// whether STACK_CONTROL hold is in effect.
    fn tick<M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        now: Instant,
        held: bool,
        apply: &[Option<&[f64]>],
    ) -> anyhow::Result<()>;

    /// Real time: every reading of the last tick is in (or will not come): its status can go.
    fn cycle_complete(&self) -> bool {
        true
    }

    /// Real time: the last tick's readings were not all in by the next tick: read what there
    /// is (a device faults on the rest) before that status goes out.
    fn finish_cycle(&mut self, _now: Instant) -> anyhow::Result<()> {
        Ok(())
    }

    /// A fault the device found (a driver's): halt every arm and return why. Asked after
    /// every step, tick and reading while the endpoint is not faulted.
    fn take_fault<M: 'static>(&mut self, _ctx: &mut Context<M>) -> anyhow::Result<Option<String>> {
        Ok(None)
    }

    /// The endpoint faulted (lockstep: the commands did not come after `max_retries`): halt
    /// every arm (an ideal arm stands).
    fn halt<M: 'static>(&mut self, ctx: &mut Context<M>, reason: &str) -> anyhow::Result<()>;

    /// Lockstep: the arms stand (hold, fault, stop): their next status shows them standing.
    fn stand(&mut self) {}

    /// After every publication of the statuses (device counters, logs).
    fn published<M: 'static>(&mut self, _ctx: &mut Context<M>) {}

    /// The process stops: leave the arms safe (before the last status goes out).
    fn stop<M: 'static>(&mut self, ctx: &mut Context<M>) -> anyhow::Result<()>;
}

/// One arm's contract state.
struct ArmState {
    config: EndpointArm,
    /// Reused for every publication (no allocation per status).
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
    /// Real time: expires `command_timeout` after the last accepted command.
    watchdog: Watchdog,
    watchdog_expired: bool,
    /// No command applied yet in this run.
    waiting: bool,
    /// The command producer's instance (joint-resolution's) and the last taken command's
    /// `arm_seq` and utime: the accepted window (docs/architecture.md#accepted-windows).
    window: SeqWindow,
}

impl ArmState {
    /// `stack_id` and `instance`: the driver's, carried by every status it publishes.
    fn new(config: EndpointArm, mode: i8, stack_id: i64, instance: i64, limits: Limits) -> Self {
        let n = config.actuated.len();
        let status = ArmStatus {
            stack_id,
            instance,
            arm_name: config.name.clone(),
            mode,
            num_joints: n as i32,
            position: vec![0.0; n],
            velocity: vec![0.0; n],
            commanded_velocity: vec![0.0; n],
            command_seq: -1,
            command_age: -1.0,
            ..Default::default()
        };
        ArmState {
            watchdog: Watchdog::new(config.command_timeout),
            config,
            status,
            commanded: vec![0.0; n],
            command_seq: -1,
            last_command_at: None,
            non_finite: false,
            pending: None,
            watchdog_expired: false,
            waiting: true,
            window: SeqWindow::new(limits),
        }
    }

    /// A new run: no command, nothing pending.
    fn new_run(&mut self) {
        self.commanded.fill(0.0);
        self.command_seq = -1;
        self.last_command_at = None;
        self.non_finite = false;
        self.pending = None;
        self.watchdog.reset();
        self.watchdog_expired = false;
        self.waiting = true;
        self.window.reset();
    }

    /// Joints in errors count from 1.
    fn check(&self, command: &ArmCommand) -> Result<(), CommandError> {
        let actuated = &self.config.actuated;
        arm_command::check(
            &self.config.name,
            actuated.len(),
            |j| actuated[j],
            &command.arm_name,
            &command.velocity,
        )
    }
}

/// The endpoint (see the module documentation).
pub struct ArmEndpoint {
    arms: Vec<ArmState>,
    mode: RunMode,
    period_us: i64,
    max_retries: u32,
    start_guard: Option<Duration>,
    /// Seq of the latest status (one counter for every arm); -1 before the first.
    seq: i64,
    /// µs, utime of the latest status.
    utime: i64,
    /// Re-publications of the current seq (lockstep).
    retries: i32,
    /// First seq of the current run: commands answering earlier statuses are stale.
    run_first_seq: i64,
    clock: MonotonicMicros,
    retry_ticker: Option<TickerId>,
    standing_ticker: Option<TickerId>,
    control_ticker: Option<TickerId>,
    /// Real time: commands before this are ignored.
    guard_until: Option<Instant>,
    /// Real time: the latest tick's status has not gone out yet (readings outstanding).
    cycle_pending: bool,
    round_trips: Option<RoundTrips>,
    /// A run has begun: statuses flow and commands count.
    serving: bool,
    stopped: bool,
}

impl ArmEndpoint {
    /// Subscribes every arm's command channel (`map` turns arm i's command into the module's
    /// input) and adds the mode's tickers (the retry and control tickers paused until the
    /// first run begins). Sets the counters to 0.
    pub fn new<M: 'static>(
        config: EndpointConfig,
        ctx: &mut Context<M>,
        map: impl Fn(usize, ArmCommand) -> M + Clone + 'static,
    ) -> Result<Self, crate::Error> {
        for (i, arm) in config.arms.iter().enumerate() {
            let map = map.clone();
            ctx.subscribe(&arm.command_channel, move |command: ArmCommand| {
                map(i, command)
            })?;
        }
        let mode = ctx.mode();
        let (retry_ticker, standing_ticker, control_ticker) = match mode {
            RunMode::Lockstep => (
                Some(ctx.add_ticker(config.retry_timeout)),
                Some(ctx.add_ticker(STANDING_STATUS_PERIOD)),
                None,
            ),
            RunMode::Realtime => (None, None, Some(ctx.add_ticker(config.period))),
        };
        for id in [retry_ticker, control_ticker].into_iter().flatten() {
            ctx.pause_ticker(id);
        }
        let mut names = vec![
            counters::RETRIES,
            counters::STALE_COMMANDS,
            counters::SAFE_ZEROS,
            counters::RESETS,
        ];
        if config.start_guard.is_some() {
            names.push(counters::GUARD_IGNORED);
        }
        for name in names {
            ctx.set_counter(name, 0);
        }
        let now = ctx.now();
        let arm_count = config.arms.len();
        let limits = Limits::new(mode, config.period);
        Ok(ArmEndpoint {
            arms: config
                .arms
                .into_iter()
                .map(|a| {
                    ArmState::new(
                        a,
                        config.status_mode,
                        ctx.stack_id(),
                        ctx.instance(),
                        limits,
                    )
                })
                .collect(),
            mode,
            period_us: config.period_us,
            max_retries: config.max_retries,
            start_guard: config.start_guard,
            seq: -1,
            utime: 0,
            retries: 0,
            run_first_seq: 0,
            clock: MonotonicMicros::new(now),
            retry_ticker,
            standing_ticker,
            control_ticker,
            guard_until: None,
            cycle_pending: false,
            round_trips: config.round_trips.then(|| RoundTrips::new(arm_count)),
            serving: false,
            stopped: false,
        })
    }

    /// Seq of the latest status (-1 before the first).
    pub fn seq(&self) -> i64 {
        self.seq
    }

    /// A run has begun and the endpoint has not stopped.
    pub fn serving(&self) -> bool {
        self.serving && !self.stopped
    }

    /// The ticker is one of the endpoint's (its tick goes to [`ArmEndpoint::on_tick`]).
    pub fn owns(&self, id: TickerId) -> bool {
        [self.retry_ticker, self.standing_ticker, self.control_ticker].contains(&Some(id))
    }

    /// Begins a run: the first one, or a new one after a reset ([`ArmEndpoint::reset`]).
    /// Lockstep: status k (k the next seq, utime 0) at once; real time: the next tick's.
    pub fn begin_run<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if self.stopped {
            return Ok(());
        }
        self.serving = true;
        self.retries = 0;
        self.cycle_pending = false;
        for arm in &mut self.arms {
            arm.new_run();
        }
        device.begin_run(ctx)?;
        match self.mode {
            RunMode::Lockstep => {
                // A new seq: an old one stays bound to the old positions.
                self.seq += 1;
                self.run_first_seq = self.seq;
                self.utime = 0;
                self.check_device_fault(ctx, device)?;
                self.publish_all(ctx, device, 0)?;
                self.restart(ctx, self.retry_ticker);
            }
            RunMode::Realtime => {
                self.run_first_seq = self.seq + 1;
                self.guard_until = self.start_guard.map(|g| ctx.now() + g);
                self.restart(ctx, self.control_ticker);
            }
        }
        Ok(())
    }

    /// STACK_CONTROL reset: the latched fault cleared, a new run (the device has already done
    /// what its reset needs).
    pub fn reset<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        reason: &str,
    ) -> anyhow::Result<()> {
        ctx.clear_fault();
        ctx.add_counter(counters::RESETS, 1);
        tracing::info!(reason, "reset: a new run");
        self.begin_run(ctx, device)
    }

    /// A command on arm `arm`'s channel.
    pub fn on_command<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        arm: usize,
        command: ArmCommand,
        meta: &Meta,
    ) -> anyhow::Result<()> {
        if !self.serving() {
            return Ok(());
        }
        if let Some(rt) = &mut self.round_trips {
            rt.answered(arm, command.arm_seq, meta.received);
        }
        let state = &mut self.arms[arm];
        if let Err(e) = state.check(&command) {
            state.non_finite = matches!(e, CommandError::NonFinite { .. });
            ctx.bad_input(format_args!("{}: {e}", meta.channel));
            return Ok(());
        }
        state.non_finite = false;
        let triage = arm_command::triage(self.mode, &command);
        if triage.zero_now {
            state.commanded.fill(0.0);
            device.zero(arm, meta.received)?;
        }
        if !triage.account(ctx, &meta.channel, command.arm_seq) {
            return Ok(());
        }
        let zero_now = triage.zero_now;
        match self.mode {
            RunMode::Lockstep => self.lockstep_command(ctx, device, arm, command, meta),
            RunMode::Realtime => self.realtime_command(ctx, device, arm, command, meta, zero_now),
        }
    }

    /// Whether arm `i`'s command (past the seq rules of its mode) is in its producer's
    /// window: from its instance (another only when live), `arm_seq` the status in progress
    /// or the next (lockstep) or newer within the jump bound (real time), utime consistent.
    /// Outside: bad input (`quiet`: a safety zero already applied, nothing to report).
    fn in_window<M: 'static>(
        &self,
        ctx: &mut Context<M>,
        i: usize,
        command: &ArmCommand,
        meta: &Meta,
        quiet: bool,
    ) -> Option<crate::seq_window::Admit> {
        let stamp = command_stamp(command);
        let window = &self.arms[i].window;
        match window.check(stamp, meta.received, |id| ctx.is_live_instance(id)) {
            Ok(admit) => Some(admit),
            Err(e) => {
                if !quiet {
                    ctx.bad_input(format_args!("{}: arm_seq {e}", meta.channel));
                }
                None
            }
        }
    }

    /// A tick: handled (true) if it is one of the endpoint's tickers.
    pub fn on_tick<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        tick: &Tick,
    ) -> anyhow::Result<bool> {
        let id = Some(tick.id);
        if !self.owns(tick.id) {
            return Ok(false);
        }
        if !self.serving() {
            return Ok(true);
        }
        if id == self.control_ticker {
            self.realtime_tick(ctx, device, tick.now)?;
        } else if id == self.retry_ticker {
            self.lockstep_retry(ctx, device)?;
        } else if id == self.standing_ticker && (ctx.is_held() || ctx.fault().is_some()) {
            self.publish_all(ctx, device, 0)?;
        }
        Ok(true)
    }

    /// Real time: the device has read something (a bus fd was readable): a device fault, or
    /// the status of a cycle whose readings are now all in.
    pub fn on_readings<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if !self.serving() {
            return Ok(());
        }
        self.check_device_fault(ctx, device)?;
        self.publish_if_complete(ctx, device)
    }

    /// STACK_CONTROL hold (the context already says held). Lockstep: nothing steps, status k
    /// at once and at 10 Hz. Real time: the next tick stands.
    pub fn on_hold<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if self.mode == RunMode::Lockstep && self.serving() {
            for arm in &mut self.arms {
                arm.pending = None;
            }
            device.stand();
            self.restart(ctx, self.standing_ticker);
            self.publish_all(ctx, device, 0)?;
        }
        Ok(())
    }

    /// STACK_CONTROL resume. Lockstep: status k again, not held: the pipeline answers it and
    /// the run goes on.
    pub fn on_resume<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if self.mode == RunMode::Lockstep && self.serving() && ctx.fault().is_none() {
            self.publish_all(ctx, device, 0)?;
            self.restart(ctx, self.retry_ticker);
        }
        Ok(())
    }

    /// The process stops: the device leaves the arms safe, then (in a run) one last status
    /// shows them standing: lockstep the same seq, real time one more. Idempotent; the
    /// device's stop runs even if publishing fails.
    pub fn stop<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        for arm in &mut self.arms {
            arm.pending = None;
        }
        let halted = device.stop(ctx);
        let published = if self.serving {
            if self.mode == RunMode::Realtime {
                self.seq += 1;
                self.utime = self.clock.us(ctx.now());
            }
            self.publish_all(ctx, device, 0)
        } else {
            Ok(())
        };
        if let Some(rt) = &mut self.round_trips {
            rt.report(ctx);
        }
        halted.and(published)
    }

    fn restart<M: 'static>(&self, ctx: &mut Context<M>, id: Option<TickerId>) {
        if let Some(id) = id {
            ctx.restart_ticker(id);
        }
    }

    /// A fault the device found: latched, nothing pending, standing statuses from now.
    fn check_device_fault<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if ctx.fault().is_some() {
            return Ok(());
        }
        if let Some(reason) = device.take_fault(ctx)? {
            self.enter_fault(ctx, reason);
        }
        Ok(())
    }

    fn enter_fault<M: 'static>(&mut self, ctx: &mut Context<M>, reason: String) {
        ctx.latch_fault(reason);
        for arm in &mut self.arms {
            arm.pending = None;
        }
        self.restart(ctx, self.standing_ticker);
    }

    fn lockstep_command<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        i: usize,
        command: ArmCommand,
        meta: &Meta,
    ) -> anyhow::Result<()> {
        let received = meta.received;
        if command.arm_seq != self.seq {
            ctx.add_counter(counters::STALE_COMMANDS, 1);
            return Ok(());
        }
        let Some(admit) = self.in_window(ctx, i, &command, meta, false) else {
            return Ok(());
        };
        let arm = &mut self.arms[i];
        arm.last_command_at = Some(received);
        if ctx.fault().is_some() || ctx.is_held() {
            // Held or faulted arms do not step; after resume status k is published again and
            // answered afresh.
            return Ok(());
        }
        arm.window.commit(command_stamp(&command), admit, received);
        arm.pending = Some(command.velocity);
        if self.arms.iter().all(|a| a.pending.is_some()) {
            self.lockstep_step(ctx, device)?;
        }
        Ok(())
    }

    /// The commands answering the current seq are in: one step, status k + 1.
    fn lockstep_step<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        let answered = self.seq;
        if self.arms.iter().any(|a| a.waiting) {
            tracing::info!(seq = answered, "first commands of the run");
        }
        let commands: Vec<Vec<f64>> = self
            .arms
            .iter_mut()
            .map(|a| a.pending.take().unwrap_or_default())
            .collect();
        device.step(ctx, &commands)?;
        for (arm, command) in self.arms.iter_mut().zip(commands) {
            arm.commanded = command;
            arm.command_seq = answered;
            arm.waiting = false;
        }
        self.check_device_fault(ctx, device)?;
        self.seq += 1;
        self.utime = (self.seq - self.run_first_seq) * self.period_us;
        self.retries = 0;
        self.publish_all(ctx, device, 0)?;
        self.restart(ctx, self.retry_ticker);
        Ok(())
    }

    /// The retry timer expired with commands missing for the current seq.
    fn lockstep_retry<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if ctx.is_held() || ctx.fault().is_some() {
            return Ok(());
        }
        let starting = self.arms.iter().any(|a| a.waiting);
        let missing = self
            .arms
            .iter()
            .filter(|a| a.pending.is_none())
            .map(|a| a.config.name.as_str());
        let exhausted = arm_command::retries_exhausted(
            self.seq,
            self.retries,
            self.max_retries,
            starting,
            missing,
        );
        if let Some(reason) = exhausted {
            device.halt(ctx, &reason)?;
            self.enter_fault(ctx, reason);
            return self.publish_all(ctx, device, 0);
        }
        self.retries = arm_command::count_retry(ctx, self.seq, self.retries);
        self.publish_all(ctx, device, ArmStatus::FLAG_RETRY)
    }

    fn realtime_command<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        i: usize,
        command: ArmCommand,
        meta: &Meta,
        zero_now: bool,
    ) -> anyhow::Result<()> {
        let received = meta.received;
        if ctx.fault().is_some() {
            return Ok(());
        }
        let arm = &mut self.arms[i];
        if command.arm_seq > self.seq {
            ctx.bad_input(format_args!(
                "arm `{}`: command answers seq {}, the latest status is {}",
                arm.config.name, command.arm_seq, self.seq
            ));
            return Ok(());
        }
        // Older than the latest accepted one, or answering a status of a previous run.
        if command.arm_seq < arm.command_seq.max(self.run_first_seq) {
            ctx.add_counter(counters::STALE_COMMANDS, 1);
            return Ok(());
        }
        if self.guard_until.is_some_and(|g| received < g) {
            ctx.add_counter(counters::GUARD_IGNORED, 1);
            return Ok(());
        }
        let Some(admit) = self.in_window(ctx, i, &command, meta, zero_now) else {
            return Ok(());
        };
        let arm = &mut self.arms[i];
        arm.window.commit(command_stamp(&command), admit, received);
        device.command(i, &command.velocity, received)?;
        arm.commanded = command.velocity;
        arm.command_seq = command.arm_seq;
        arm.last_command_at = Some(received);
        arm.watchdog.feed(received);
        arm.waiting = false;
        Ok(())
    }

    /// One real-time tick: the previous cycle's status if it is still out, then the
    /// watchdogs, the device's tick, and this cycle's status once its readings are in.
    fn realtime_tick<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        now: Instant,
    ) -> anyhow::Result<()> {
        if self.cycle_pending {
            // The previous cycle's readings did not all come: the device faults on it now.
            device.finish_cycle(now)?;
            self.check_device_fault(ctx, device)?;
            self.cycle_pending = false;
            self.publish_all(ctx, device, 0)?;
        }
        self.seq += 1;
        self.utime = self.clock.us(now);
        let held = ctx.is_held();
        let faulted = ctx.fault().is_some();
        for arm in &mut self.arms {
            let state = if faulted {
                // Faulted: nothing moves anyway, and a trip would only be noise.
                WatchdogState::NeverFed
            } else {
                arm.watchdog.check(now)
            };
            arm.watchdog_expired = matches!(state, WatchdogState::Expired { .. });
            if let WatchdogState::Expired { newly: true } = state {
                let age = arm.watchdog.age(now).unwrap_or_default();
                ctx.watchdog_trip(format_args!(
                    "arm `{}`: no valid command for {:.3} s",
                    arm.config.name,
                    age.as_secs_f64()
                ));
            }
        }
        let apply: Vec<Option<&[f64]>> = self
            .arms
            .iter()
            .map(|a| {
                let fresh = !a.waiting && !a.watchdog_expired && !faulted;
                (fresh && !held).then_some(a.commanded.as_slice())
            })
            .collect();
        device.tick(ctx, now, held, &apply)?;
        self.check_device_fault(ctx, device)?;
        self.cycle_pending = true;
        self.publish_if_complete(ctx, device)
    }

    fn publish_if_complete<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
    ) -> anyhow::Result<()> {
        if self.cycle_pending && device.cycle_complete() {
            self.cycle_pending = false;
            self.publish_all(ctx, device, 0)?;
        }
        Ok(())
    }

    /// Publishes the current status of every arm, in order.
    fn publish_all<D: ArmDevice, M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        device: &mut D,
        extra_flags: i32,
    ) -> anyhow::Result<()> {
        let now = ctx.now();
        let host_utime = self.clock.us(now);
        let held = ctx.is_held();
        let loop_overruns = ctx.counters().overruns.max(0) as u64;
        for (i, arm) in self.arms.iter_mut().enumerate() {
            let s = &mut arm.status;
            let report = device.report(
                i,
                &arm.commanded,
                Joints {
                    position: &mut s.position,
                    velocity: &mut s.velocity,
                    commanded_velocity: &mut s.commanded_velocity,
                },
            );
            let mut flags = extra_flags;
            for (on, flag) in [
                (arm.waiting, ArmStatus::FLAG_WAITING_FIRST_COMMAND),
                (arm.watchdog_expired, ArmStatus::FLAG_WATCHDOG),
                (report.position_limited, ArmStatus::FLAG_POSITION_LIMITED),
                (report.velocity_limited, ArmStatus::FLAG_VELOCITY_LIMITED),
                (ctx.fault().is_some(), ArmStatus::FLAG_FAULT),
                (held, ArmStatus::FLAG_HELD),
                (arm.non_finite, ArmStatus::FLAG_NON_FINITE_COMMAND),
            ] {
                if on {
                    flags |= flag;
                }
            }
            s.utime = self.utime;
            s.seq = self.seq;
            s.host_utime = host_utime;
            s.command_seq = arm.command_seq;
            s.command_age = arm
                .last_command_at
                .map_or(-1.0, |t| now.saturating_duration_since(t).as_secs_f64());
            s.flags = flags;
            s.limited_joints = report.limited_joints as i32;
            s.retries = self.retries;
            s.overruns = match self.mode {
                // Lockstep has no cycle to overrun; a count would only be noise.
                RunMode::Lockstep => 0,
                RunMode::Realtime => report
                    .overruns
                    .unwrap_or(loop_overruns)
                    .min(i32::MAX as u64) as i32,
            };
            s.bus_load = report.bus_load;
            s.fault.clear();
            if let Some(f) = ctx.fault() {
                s.fault.push_str(f);
            }
            let finite = s
                .position
                .iter()
                .chain(&s.velocity)
                .chain(&s.commanded_velocity)
                .all(|x| x.is_finite())
                && s.bus_load.is_finite();
            if !finite {
                // Cannot happen with checked commands and finite readings; never publish it.
                anyhow::bail!(
                    "arm `{}`: non-finite joint state at seq {}",
                    s.arm_name,
                    s.seq
                );
            }
            ctx.publish(&arm.config.status_channel, &arm.status)?;
        }
        if let Some(rt) = &mut self.round_trips {
            // `now` was taken before the first status went out: the round trip includes
            // sending every arm's status (the bench relay stamps at the same point).
            rt.published(self.seq, now);
            ctx.set_counter(counters::SEQ, self.seq);
            if self.seq % ROUND_TRIP_REPORT_EVERY == 0 {
                rt.report(ctx);
            }
        }
        device.published(ctx);
        Ok(())
    }
}

/// A command's place in its producer's stream, by the status it answers.
fn command_stamp(command: &ArmCommand) -> Stamp {
    Stamp {
        instance: command.instance,
        seq: command.arm_seq,
        utime: command.utime,
    }
}
