//! The dualarm joint-resolution module: the planner's end-effector velocities
//! (`EE_VELOCITY_COMMAND`) and the kinematics' Jacobians (`EE_STATE`) in, every arm's joint
//! velocities (`<ARM>_COMMAND`) and what was done (`RESOLUTION_STATUS`) out.
//!
//! Layout: [`JointResolution`] is the [`Module`]: it subscribes the two inputs, hands them to
//! the [`engine::Engine`] (the logic without the runtime: EE_STATEs kept by seq, each command
//! answered into reused message buffers, safe zeros and their reasons), then publishes and
//! counts. [`group`] turns the robot's run-time joint count into the const-generic resolver
//! of `dualarm_math::resolution` (all arms in one group, one common scale); [`config`] is the
//! typed config file and its validation against the scenario and the robot description. The
//! binary (`src/main.rs`) only hands the command line to module-kit.
//!
//! Publishing happens only when a command arrives, with the EE_STATE of the command's seq, so
//! a dead planner means no commands and the arm's own watchdog acts. A command newer than
//! every kept state (it overtook its state: they come from two processes) waits for that
//! state, until the next command at most, which then first answers it as below. Lockstep and real time
//! differ in one check only: in real time a state received longer ago than `max_state_age`
//! (monotonic clock) is answered with zero; lockstep never reads a clock, so a run is
//! deterministic, and a repeated seq (a sim-arm retry) is answered again with the same result.
//!
//! Both inputs pass their producer's accepted window (`module_kit::seq_window`): a retry
//! (lockstep) or a newer seq within the real-time jump bound (in lockstep too: the two come
//! from different processes and a lost one is answered with a safety zero), utime consistent
//! with the seq, another instance only when live. An EE_STATE's utime may go back only with an
//! arm driver's restart (a live new instance in its lineage); after kinematics restarts (or
//! such a driver restart) the kept states are forgotten and the first command answering a
//! kept state of the new baseline starts the commands' new baseline too. Outside: bad input,
//! nothing published, nothing moved.
//!
//! Outputs of one command: each `<ARM>_COMMAND` has `seq` = the EE seq and `arm_seq`/`utime` =
//! that arm's status lineage from the EE_STATE (sim-arm matches `arm_seq` in lockstep);
//! FLAG_SCALED (common scale < 1), FLAG_POSITION_LIMITED (this arm), FLAG_HOLD, FLAG_SAFE_ZERO.
//! RESOLUTION_STATUS has the common scale, the OR of the flags and per arm σ_min, damping,
//! ‖J q̇ − u‖ and the saturated / position-limited joint bits. Zero for every arm instead:
//! - FLAG_NO_STATE: no kept EE_STATE of the seq, one with another utime, or a command with
//!   another arm count (`arm_seq` −1: the arm seq is unknown);
//! - FLAG_STALE_STATE (real time only), FLAG_NON_FINITE (per-arm flag on the offending arm);
//! - FLAG_HOLD: STACK_CONTROL hold (not bad input; the others are counted as bad input).
//!
//! A command carrying the planner's FLAG_HOLD / FLAG_FAULT_ZERO is resolved as given (its
//! request is zero) and shown as FLAG_HOLD / FLAG_SAFE_ZERO on the arm commands.
//!
//! Link clearance (a `clearance` section): every resolve also measures the robot description's
//! link pairs from the state's joint positions (RESOLUTION_STATUS `min_distance`,
//! `closest_pair`, per arm too) and, when enabled, keeps them d_s apart
//! (`dualarm_math::clearance`, FLAG_CLEARANCE_*). The module then also reads PLANNER_STATUS for
//! its margin: a command slowed by the clearance (σ < 1) while the margin of the planner's
//! previous step is below `stop_margin` is answered with zero and FLAG_CLEARANCE_STOP, as is
//! every later one, and the module latches a fault until a reset (docs/nfppc.md#link-clearance).

pub mod config;
pub mod engine;
pub mod group;

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use lcmtypes::dualarm::{EeState, EeVelocityCommand, PlannerStatus, ResolutionStatus};
use module_kit::seq_window::{self, Admit, Limits, Rebase, SeqWindow, Stamp};
use module_kit::{Context, Meta, Module, NoArgs, RunMode};

pub use config::{Channels, JointResolutionConfig, Setup};
pub use engine::{Answer, Engine, ZeroCause};

/// Names of the module-specific counters in MODULE_STATUS.
pub mod counters {
    /// Commands resolved (not zeroed).
    pub const RESOLVED: &str = "resolved";
    /// Resolved with a common scale below 1.
    pub const SCALED: &str = "scaled";
    /// Resolved with a joint slowed or stopped by its position margin.
    pub const POSITION_LIMITED: &str = "position_limited";
    /// Resolved with damping active (near a singularity).
    pub const DAMPED: &str = "damped";
    /// Commands whose seq was answered before (lockstep retries), answered again.
    pub const REPEATS: &str = "repeats_answered";
    /// EE_STATEs whose seq was kept already (retries), replaced.
    pub const STATE_REPEATS: &str = "state_repeats";
    /// Zeros because the stack was held.
    pub const HELD: &str = "zero_held";
    /// Safety zeros: no matching EE_STATE (also counted as bad input).
    pub const NO_STATE: &str = "zero_no_state";
    /// Safety zeros: the EE_STATE was too old, real time only (also bad input).
    pub const STALE_STATE: &str = "zero_stale_state";
    /// Safety zeros: a non-finite input or result (also bad input).
    pub const NON_FINITE: &str = "zero_non_finite";
    /// Commands carrying the planner's FLAG_FAULT_ZERO (resolved as given, FLAG_SAFE_ZERO).
    pub const PLANNER_FAULT_ZERO: &str = "planner_fault_zero";
    /// Commands that arrived before their EE_STATE and waited for it.
    pub const AWAITED_STATE: &str = "awaited_state";

    /// Resolved with a clearance constraint changing the joint velocities.
    pub const CLEARANCE_ACTIVE: &str = "clearance_active";
    /// Resolved with the clearance slowing the whole formation (σ < 1).
    pub const CLEARANCE_SCALED: &str = "clearance_scaled";
    /// Zeros of the clearance stop (the formation guarantee).
    pub const CLEARANCE_STOP: &str = "zero_clearance_stop";
    /// PLANNER_STATUS messages whose margin was not taken (non-finite, or not newer).
    pub const PLANNER_STATUS_IGNORED: &str = "planner_status_ignored";

    /// Set only with a `clearance` section.
    pub const CLEARANCE: [&str; 4] = [
        CLEARANCE_ACTIVE,
        CLEARANCE_SCALED,
        CLEARANCE_STOP,
        PLANNER_STATUS_IGNORED,
    ];

    pub const ALL: [&str; 12] = [
        AWAITED_STATE,
        RESOLVED,
        SCALED,
        POSITION_LIMITED,
        DAMPED,
        REPEATS,
        STATE_REPEATS,
        HELD,
        NO_STATE,
        STALE_STATE,
        NON_FINITE,
        PLANNER_FAULT_ZERO,
    ];
}

/// The module's inputs.
#[derive(Debug, Clone)]
pub enum Msg {
    State(EeState),
    Command(EeVelocityCommand),
    /// Only with clearance: its min_margin for the clearance stop (boxed: much larger than
    /// the others).
    PlannerStatus(Box<PlannerStatus>),
}

/// The joint-resolution module.
pub struct JointResolution {
    engine: Engine,
    channels: Channels,
    command_channels: Vec<String>,
    /// A command that overtook its EE_STATE (they come from different processes, and
    /// udpm keeps order per sender only): answered when that state or a newer one arrives,
    /// or when the next command comes first (a safety zero if its state is still missing).
    pending: Option<EeVelocityCommand>,
    /// The newest EE_STATE seq received in the window (kept, or refused for its content;
    /// not forgotten by a reset): a command up to it will find its state or never will.
    newest_state_seen: Option<i64>,
    /// kinematics' instance and the newest accepted EE_STATE's seq and utime: a command up to
    /// it will find its state or never will.
    state_window: SeqWindow,
    /// The driver instance of each arm in the newest accepted EE_STATE.
    lineage: Option<Vec<i64>>,
    /// The planner's instance and the last accepted command's seq and utime.
    command_window: SeqWindow,
    /// The states started a new baseline (kinematics or a driver restarted) since the last
    /// accepted command: a command answering a kept state of it may start one too.
    states_rebased: bool,
    stopped: bool,
}

impl JointResolution {
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// Publishes every arm command, then the status when `with_status`.
    fn publish(&mut self, ctx: &mut Context<Msg>, with_status: bool) -> anyhow::Result<()> {
        let host_utime = module_kit::monotonic_utime();
        for c in self.engine.commands_mut() {
            c.host_utime = host_utime;
        }
        for (channel, command) in self.command_channels.iter().zip(self.engine.commands()) {
            ctx.publish(channel, command)?;
        }
        if with_status {
            self.engine.status_mut().host_utime = host_utime;
            ctx.publish(&self.channels.resolution_status, self.engine.status())?;
        }
        Ok(())
    }

    /// The state's place in kinematics' stream, or `None` (counted) outside it. Its utime may
    /// go back only with an arm's driver restart (a live new instance in its lineage).
    fn admit_state(&self, ctx: &mut Context<Msg>, state: &EeState, meta: &Meta) -> Option<Admit> {
        let stamp = Stamp {
            instance: state.instance,
            seq: state.seq,
            utime: state.utime,
        };
        let live = |i| ctx.is_live_instance(i);
        match self.state_window.check(stamp, meta.received, live) {
            Ok(admit) => Some(admit),
            Err(e)
                if e.is_utime_only()
                    && self
                        .lineage
                        .as_ref()
                        .and_then(|l| seq_window::lineage_change(l, state))
                        .is_some_and(|(_, instance)| live(instance)) =>
            {
                Some(Admit::Rebase(Rebase::Restart))
            }
            Err(e) => {
                ctx.bad_input(format_args!("EE_STATE: {e}"));
                None
            }
        }
    }

    fn on_state(
        &mut self,
        ctx: &mut Context<Msg>,
        state: EeState,
        meta: &Meta,
    ) -> anyhow::Result<()> {
        let seq = state.seq;
        let Some(admit) = self.admit_state(ctx, &state, meta) else {
            return Ok(());
        };
        self.newest_state_seen = Some(match self.newest_state_seen {
            Some(n) if !admit.is_new_baseline() => n.max(seq),
            _ => seq,
        });
        if let Err(e) = self.engine.check_state(&state) {
            ctx.bad_input(format_args!("EE_STATE seq {seq}: {e}"));
            return Ok(());
        }
        if let Admit::Rebase(why) = admit {
            // A new lineage: the kept states and the answered seq belong to the old one.
            tracing::info!(
                ?why,
                instance = state.instance,
                seq,
                "a new baseline of EE_STATEs"
            );
            self.engine.reset();
            self.states_rebased = true;
        }
        let stamp = Stamp {
            instance: state.instance,
            seq,
            utime: state.utime,
        };
        let lineage = seq_window::lineage(&state);
        match self.engine.store_state(state, meta.received) {
            Ok(stored) => {
                self.state_window.commit(stamp, admit, meta.received);
                self.lineage = Some(lineage);
                if stored == engine::Stored::Repeat {
                    ctx.add_counter(counters::STATE_REPEATS, 1);
                }
            }
            Err(e) => {
                ctx.bad_input(format_args!("EE_STATE seq {seq}: {e}"));
                return Ok(());
            }
        }
        match self.pending.take() {
            // A newer state means the waited-for one is lost (one sender, in order):
            // answer now (with its state if kept, else the no-state zero).
            Some(command) if command.seq <= seq => self.on_command(ctx, &command),
            other => {
                self.pending = other;
                Ok(())
            }
        }
    }

    /// The command's place in the planner's stream, or `None` (counted) outside it. After
    /// the states started a new baseline, a command answering one of its kept states starts
    /// one too (the planner's seqs follow kinematics').
    fn admit_command(
        &mut self,
        ctx: &mut Context<Msg>,
        command: &EeVelocityCommand,
        meta: &Meta,
    ) -> bool {
        let stamp = Stamp {
            instance: command.instance,
            seq: command.seq,
            utime: command.utime,
        };
        let admit = match self
            .command_window
            .check(stamp, meta.received, |i| ctx.is_live_instance(i))
        {
            Ok(admit) => admit,
            Err(_) if self.states_rebased && self.engine.has_state(command.seq, command.utime) => {
                Admit::Rebase(Rebase::Restart)
            }
            Err(e) => {
                ctx.bad_input(format_args!("EE_VELOCITY_COMMAND: {e}"));
                return false;
            }
        };
        self.command_window.commit(stamp, admit, meta.received);
        self.states_rebased = false;
        true
    }

    fn on_command(
        &mut self,
        ctx: &mut Context<Msg>,
        command: &EeVelocityCommand,
    ) -> anyhow::Result<()> {
        let answer = match self.engine.answer(command, ctx.now(), ctx.is_held()) {
            Ok(a) => a,
            Err(e) => {
                ctx.bad_input(format_args!("EE_VELOCITY_COMMAND: {e}"));
                return Ok(());
            }
        };
        if answer.repeat {
            ctx.add_counter(counters::REPEATS, 1);
        }
        if command.flags & EeVelocityCommand::FLAG_FAULT_ZERO != 0 {
            ctx.add_counter(counters::PLANNER_FAULT_ZERO, 1);
        }
        match answer.zero {
            None => {
                ctx.add_counter(counters::RESOLVED, 1);
                let flags = self.engine.status().flags;
                for (flag, counter) in [
                    (ResolutionStatus::FLAG_SCALED, counters::SCALED),
                    (
                        ResolutionStatus::FLAG_POSITION_LIMITED,
                        counters::POSITION_LIMITED,
                    ),
                    (ResolutionStatus::FLAG_DAMPED, counters::DAMPED),
                    (
                        ResolutionStatus::FLAG_CLEARANCE_ACTIVE,
                        counters::CLEARANCE_ACTIVE,
                    ),
                    (
                        ResolutionStatus::FLAG_CLEARANCE_SCALED,
                        counters::CLEARANCE_SCALED,
                    ),
                ] {
                    if flags & flag != 0 {
                        ctx.add_counter(counter, 1);
                    }
                }
            }
            Some(cause @ ZeroCause::ClearanceStop { .. }) => {
                // Not bad input: the run stops here, with its reason (the first fault wins).
                ctx.add_counter(counters::CLEARANCE_STOP, 1);
                ctx.latch_fault(cause);
            }
            Some(cause) => {
                let counter = match cause {
                    ZeroCause::Held => counters::HELD,
                    ZeroCause::NoState(_) => counters::NO_STATE,
                    ZeroCause::Stale { .. } => counters::STALE_STATE,
                    ZeroCause::NonFinite(_) => counters::NON_FINITE,
                    ZeroCause::ClearanceStop { .. } => counters::CLEARANCE_STOP,
                };
                ctx.add_counter(counter, 1);
                if cause.is_fault() {
                    ctx.bad_input(format_args!(
                        "EE_VELOCITY_COMMAND seq {}: zero published: {cause}",
                        command.seq
                    ));
                }
            }
        }
        self.publish(ctx, true)
    }
}

impl Module for JointResolution {
    type Config = JointResolutionConfig;
    type Args = NoArgs;
    type Setup = Setup;
    type Msg = Msg;
    const KIND: &'static str = "joint-resolution";
    const ABOUT: &'static str = "dualarm joint-resolution module: EE_VELOCITY_COMMAND and \
                                 EE_STATE in, every <ARM>_COMMAND (joint velocities, one common \
                                 scale for all arms, limits respected) and RESOLUTION_STATUS out";

    fn configure(
        config: JointResolutionConfig,
        _: &NoArgs,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        config.resolve(file, files)
    }

    fn new(setup: Setup, ctx: &mut Context<Msg>) -> anyhow::Result<Self> {
        let channels = setup.channels.clone();
        let command_channels = setup
            .arms
            .iter()
            .map(|a| a.command_channel.clone())
            .collect();
        ctx.subscribe(&channels.ee_state, Msg::State)?;
        ctx.subscribe(&channels.ee_velocity_command, Msg::Command)?;
        for counter in counters::ALL {
            ctx.set_counter(counter, 0);
        }
        if let Some(c) = &setup.clearance {
            ctx.subscribe(&c.planner_status, |s| Msg::PlannerStatus(Box::new(s)))?;
            for counter in counters::CLEARANCE {
                ctx.set_counter(counter, 0);
            }
        }
        let setup_period = setup.scenario.period;
        let mut engine = Engine::new(setup, ctx.mode() == RunMode::Realtime);
        // The identity of every publication, set once in the reused messages.
        for c in engine.commands_mut() {
            c.stack_id = ctx.stack_id();
            c.instance = ctx.instance();
        }
        let status = engine.status_mut();
        status.stack_id = ctx.stack_id();
        status.instance = ctx.instance();
        // Both inputs come from other processes and may cross or be lost (answered with a
        // safety zero, then retried): in lockstep too, a retry or a newer seq within the
        // real-time jump bound.
        let period = std::time::Duration::from_secs_f64(setup_period);
        let limits = Limits {
            max_jump: Limits::new(RunMode::Realtime, period).max_jump,
            ..Limits::new(ctx.mode(), period)
        };
        Ok(JointResolution {
            engine,
            channels,
            command_channels,
            pending: None,
            newest_state_seen: None,
            state_window: SeqWindow::new(limits),
            lineage: None,
            command_window: SeqWindow::new(limits),
            states_rebased: false,
            stopped: false,
        })
    }

    fn start(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        tracing::info!(
            mode = ctx.mode().as_str(),
            inputs = ?[&self.channels.ee_state, &self.channels.ee_velocity_command],
            outputs = ?self.command_channels,
            status = %self.channels.resolution_status,
            "ready"
        );
        Ok(())
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        match msg {
            Msg::State(state) => self.on_state(ctx, state, meta),
            Msg::PlannerStatus(status) => {
                let margin = if status.num_components > 0 {
                    status.min_margin
                } else {
                    f64::NAN
                };
                if !self.engine.note_planner_margin(status.seq, margin) {
                    ctx.add_counter(counters::PLANNER_STATUS_IGNORED, 1);
                }
                Ok(())
            }
            Msg::Command(command) => {
                if !self.admit_command(ctx, &command, meta) {
                    return Ok(());
                }
                if let Some(earlier) = self.pending.take() {
                    self.on_command(ctx, &earlier)?;
                }
                // Held, the answer is zero anyway: no waiting.
                let ahead = self.newest_state_seen.is_none_or(|n| command.seq > n);
                if command.seq >= 0 && ahead && !ctx.is_held() {
                    ctx.add_counter(counters::AWAITED_STATE, 1);
                    self.pending = Some(command);
                    return Ok(());
                }
                self.on_command(ctx, &command)
            }
        }
    }

    /// A new run: forget every state and answered seq.
    fn on_reset(&mut self, ctx: &mut Context<Msg>, _reason: &str) -> anyhow::Result<()> {
        self.engine.reset();
        self.engine.clear_stop();
        self.pending = None;
        self.state_window.reset();
        self.lineage = None;
        self.command_window.reset();
        self.states_rebased = false;
        ctx.clear_fault();
        Ok(())
    }

    /// Zero velocity for every arm, once, with the last answer's lineage (real time: the arm
    /// stops now instead of at its watchdog; lockstep: sim-arm has moved on and ignores it).
    fn stop(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if std::mem::replace(&mut self.stopped, true) {
            return Ok(());
        }
        self.pending = None;
        if self.engine.safe_stop() {
            self.publish(ctx, false)?;
        }
        Ok(())
    }
}
