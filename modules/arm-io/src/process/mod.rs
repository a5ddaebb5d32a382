//! The `dualarm-arm-io` process: the [`ArmDriver`]s of its arms on module-kit, the
//! hardware swap-in for sim-arm (same channels, same types, same flags, same lockstep
//! semantics: `<ARM>_STATUS` out, `<ARM>_COMMAND` in).
//!
//! Layout: the contract's side is module-kit's arm endpoint ([`module_kit::arm_endpoint`],
//! shared with sim-arm: seq, lockstep retries and faults, real-time watchdog, start guard,
//! hold, reset, flags, statuses); `arms` is the CAN side as its device (drivers, buses, the
//! simulated chains, bus time, the candump log); this file is [`ArmIo`], whose start-up, approach
//! move and run are phases of module-kit's one poll loop.
//!
//! - **Buses** (`--bus`): `socketcan` opens each arm's interface (real time only); `sim` builds
//!   a simulated PowerCube chain per arm on an in-memory bus inside the process, and the driver
//!   talks frames to it exactly as to the robot (so `--candump` shows the real protocol). The
//!   simulated modules start at the scenario's initial joints (`--sim-start home`: at 0), answer
//!   `--sim-reply-delay` after each request, and may start in a reference run of
//!   `--sim-homing-time`.
//! - **Lockstep** (`--bus sim`, the default mode): status k, then the commands answering seq k
//!   from every arm, then the simulated time moves on by one period and a cycle runs: each
//!   actuated module one motion command, each braked one a position poll, every reply read;
//!   status k + 1 carries the positions of those replies. As with the real modules, a
//!   position comes back in the reply to the command that moves the joint on, so command k
//!   moves the arm during the period after status k + 1 (one period of transport delay).
//!   Missing commands: status k again after `retry_timeout` (FLAG_RETRY), a fault after
//!   `max_retries`; held or faulted, status k again at 10 Hz, nothing moves.
//! - **Real time** (`--mode realtime`): a ticker at the scenario's rate; each tick one cycle
//!   with the latest command; the status of a cycle goes out when every reply is in (or, at the
//!   next tick, with the fault that their absence is). A command older than the driver's
//!   command timeout stops the joints (FLAG_WATCHDOG); commands in the first `start_guard`
//!   after start-up or a reset are ignored; a FLAG_SAFE_ZERO command stops the arm at once,
//!   whatever seq it carries; hold commands zero.
//! - **Start**: each driver's start-up (identify by serial, reset, homed, limits, hold), driven
//!   by the bus replies and the loop's ticks (simulated time in lockstep, one event per loop
//!   iteration); MODULE_STATUS says Starting until the run begins, Running from then on. Then,
//!   if the arms are not at the scenario's initial joints, arm-io refuses to run unless
//!   asked for the approach move (`--approach` confirmed on the terminal, read without blocking
//!   the loop, or `--approach-confirmed`), see [`crate::approach`]. No status is published
//!   during the approach, so the planner's first state is the one at the initial joints. A
//!   stop, a signal or STACK_CONTROL is honoured within one loop iteration in every phase.
//! - **Faults**: any driver fault halts every arm of the process, latches Faulted (MODULE_STATUS
//!   and FLAG_FAULT with the cause), and nothing moves until STACK_CONTROL reset, which re-runs
//!   start-up (Faulted meanwhile) and starts a new run that holds until a new command. A fault
//!   during start-up or the approach ends the process (exit 1) with the arms halted.
//! - **Stop** (STACK_CONTROL stop, SIGTERM, in any phase): every module halted (brakes on); in a
//!   run, a last standing status.

mod arms;

pub(crate) use arms::{create_log, faults_of, open_arm_bus, unix_time};

use std::os::fd::RawFd;
use std::time::Duration;

use anyhow::bail;
use dualarm_config::{ConfigError, FileSet, LoadedFile};
use lcmtypes::dualarm::{ArmCommand, ArmStatus};
use module_kit::arm_endpoint::{ArmEndpoint, EndpointArm, EndpointConfig};
use module_kit::{Context, Meta, Module, RunMode, Tick, TickerId};

use crate::CanBus;
use crate::approach::{Approach, ArmMove, Confirmation, TerminalPrompt};
use crate::bus::memory::MemoryBus;
use crate::config::{ApproachSettings, Args, ArmIoConfig, ArmSetup, BusKind, Setup};
use crate::driver::{ArmConfig, ArmDriver};
use crate::sim::SimChain;
use arms::CanArms;

/// While held or faulted (lockstep), the current status is re-published this often.
pub use module_kit::arm_endpoint::STANDING_STATUS_PERIOD;

/// Why a command was refused (counted as bad input, never applied).
pub use module_kit::arm_command::CommandError;

/// A start-up's bound beyond the driver's homing timeout (a healthy one takes tens of
/// milliseconds; every request has its own reply timeout and attempts).
const STARTUP_MARGIN: Duration = Duration::from_secs(10);
/// Real time: the start-up looks at the buses at least this often.
const STARTUP_POLL: Duration = Duration::from_millis(100);

/// Names of arm-io's own counters in MODULE_STATUS (sums over this process's arms).
pub mod counters {
    /// Driver cycles (ticks).
    pub const CYCLES: &str = "cycles";
    /// Cycles with no fresh command: joints held.
    pub const STALE_CYCLES: &str = "stale_cycles";
    /// Cycles in which a command exceeded a joint's speed limit (clamped).
    pub const CLAMPED_CYCLES: &str = "clamped_cycles";
    /// Driver ticks more than 1.5 periods after the previous one.
    pub const DRIVER_OVERRUNS: &str = "driver_overruns";
    /// Transmit attempts that found the queue full (ENOBUFS), backed off.
    pub const TX_RETRIES: &str = "tx_retries";
    pub const TX_FRAMES: &str = "tx_frames";
    pub const RX_FRAMES: &str = "rx_frames";
    /// Replies answering nothing outstanding (late, duplicate).
    pub const UNEXPECTED_REPLIES: &str = "unexpected_replies";
    /// Motion replies saying a step was in progress when the command came (short state 0x40),
    /// and saying one was already waiting behind it (0x80): how the modules treat steps.
    pub const STEPS_IN_PROGRESS: &str = "steps_in_progress";
    pub const STEPS_BUFFER_FULL: &str = "steps_buffer_full";
    /// Frames of other devices (the gripper, other masters).
    pub const FOREIGN_FRAMES: &str = "foreign_frames";
    pub const FAULTS: &str = "faults";
    /// STACK_CONTROL resets (new runs); commands ignored during the start guard (real time).
    pub use module_kit::arm_endpoint::counters::{
        GUARD_IGNORED, RESETS, RETRIES, SAFE_ZEROS, STALE_COMMANDS,
    };
    /// Lines written to the `--candump` log, and failed writes.
    pub const CANDUMP_FRAMES: &str = "candump_frames";
    pub const CANDUMP_ERRORS: &str = "candump_errors";
}

/// arm-io's input.
#[derive(Debug)]
pub enum Msg {
    /// A command on the command channel of arm `arm` (this process's order).
    Command { arm: usize, command: ArmCommand },
}

/// What a start-up leads to.
enum Purpose {
    /// The process's first: then the approach decision.
    First,
    /// With the approach configuration: then the move.
    BeforeApproach(Approach),
    /// Back to the run configuration after the move.
    AfterApproach,
    /// STACK_CONTROL reset of faulted drivers: then a new run (a failure stays faulted).
    Reset(String),
}

/// A start-up in progress: the drivers' sequences, advanced on replies and ticks.
struct StartUp {
    purpose: Purpose,
    /// Bus time it began.
    began: Duration,
}

/// The approach move in progress: `started` in bus time, `paused` the time spent held.
struct ApproachRun {
    plan: Approach,
    started: Duration,
    paused: Duration,
    held_since: Option<Duration>,
}

/// What the process is doing.
enum Phase {
    StartUp(StartUp),
    /// Waiting for the operator's answer on the terminal.
    Confirm(TerminalPrompt, Approach),
    Approach(ApproachRun),
    /// Serving the contract (the endpoint's run).
    Run,
    /// `--approach-only` finished: waiting to be stopped.
    Done,
}

/// The arm-io process on module-kit (see the module documentation).
pub struct ArmIo {
    setups: Vec<ArmSetup>,
    args: Args,
    approach: ApproachSettings,
    /// The contract: lockstep and real time.
    endpoint: ArmEndpoint,
    /// The CAN side.
    arms: CanArms,
    phase: Phase,
    /// Drives start-ups (at their next event) and the approach move (every period).
    progress: TickerId,
}

impl ArmIo {
    /// Seq of the latest status.
    pub fn seq(&self) -> i64 {
        self.endpoint.seq()
    }

    /// The driver of arm `i` (this process's order).
    pub fn driver(&self, i: usize) -> &ArmDriver<Box<dyn CanBus>> {
        &self.arms.units[i].driver
    }

    /// The simulated chain of arm `i` (`--bus sim`), e.g. to inject faults in tests.
    pub fn sim_chain(&self, i: usize) -> Option<&SimChain<MemoryBus>> {
        self.arms.units[i].chain.as_ref()
    }

    pub fn sim_chain_mut(&mut self, i: usize) -> Option<&mut SimChain<MemoryBus>> {
        self.arms.units[i].chain.as_mut()
    }

    /// The approach move is in progress.
    pub fn approaching(&self) -> bool {
        matches!(self.phase, Phase::Approach { .. })
    }

    /// A start-up (first, around the approach, or a reset's) is in progress.
    pub fn starting_up(&self) -> bool {
        matches!(self.phase, Phase::StartUp(_))
    }

    fn bus_now(&self, ctx: &Context<Msg>) -> Duration {
        self.arms.bus_now(ctx.now())
    }

    /// Begins a start-up of every driver (already started or reset) and looks at it at once.
    fn begin_startup(&mut self, ctx: &mut Context<Msg>, purpose: Purpose) -> anyhow::Result<()> {
        let began = self.bus_now(ctx);
        self.phase = Phase::StartUp(StartUp { purpose, began });
        self.advance_startup(ctx)
    }

    /// Reads the buses and moves the start-up on: done, failed, or when to look again.
    fn advance_startup(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        let Phase::StartUp(s) = &self.phase else {
            return Ok(());
        };
        let began = s.began;
        let t = self.bus_now(ctx);
        self.arms.settle_all(t)?;
        match self.arms.startup_state() {
            Err((arm, fault)) => {
                let fault = fault.map_or_else(|| "faulted".to_string(), |f| f.to_string());
                return self.startup_failed(ctx, format!("arm `{arm}`: start-up failed: {fault}"));
            }
            Ok(true) => return self.startup_done(ctx),
            Ok(false) => {}
        }
        let bound = STARTUP_MARGIN
            + self
                .setups
                .iter()
                .map(|s| s.driver.homing_timeout)
                .max()
                .unwrap_or_default();
        if t.saturating_sub(began) > bound {
            return self.startup_failed(ctx, format!("start-up did not finish within {bound:?}"));
        }
        let next = self.arms.next_event();
        match ctx.mode() {
            // Simulated time: on to the next event, handled in the next loop iteration.
            RunMode::Lockstep => {
                self.arms
                    .advance_sim_time_to(next.unwrap_or(t + Duration::from_millis(1)));
                ctx.schedule_ticker(self.progress, ctx.now());
            }
            // Real time: at the next event (replies on a socket wake the loop by themselves).
            RunMode::Realtime => {
                let latest = ctx.now() + STARTUP_POLL;
                let at = next
                    .and_then(|t| self.arms.instant_of(t))
                    .map_or(latest, |at| at.min(latest));
                ctx.schedule_ticker(self.progress, at);
            }
        }
        Ok(())
    }

    fn startup_failed(&mut self, ctx: &mut Context<Msg>, reason: String) -> anyhow::Result<()> {
        let Phase::StartUp(s) = &self.phase else {
            return Ok(());
        };
        if let Purpose::Reset(_) = s.purpose {
            // Still faulted (a PowerCube module that stays in error, say): stay halted, say why.
            let t = self.bus_now(ctx);
            self.arms.halt_all(t)?;
            // The operator's reset was the episode's start: its failure is the cause now.
            ctx.fault_again(format!("reset failed: {reason}"));
            self.phase = Phase::Run;
            ctx.pause_ticker(self.progress);
            return Ok(());
        }
        bail!(reason)
    }

    fn startup_done(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        ctx.pause_ticker(self.progress);
        let Phase::StartUp(s) = std::mem::replace(&mut self.phase, Phase::Done) else {
            return Ok(());
        };
        match s.purpose {
            Purpose::First => {
                for unit in &self.arms.units {
                    let info = unit.driver.info();
                    tracing::info!(
                        arm = unit.name(),
                        interface = unit.setup.interface,
                        serial = info.serial,
                        bus = ?self.args.bus,
                        mode = ctx.mode().as_str(),
                        "arm identified, modules reset and homed, limits written, holding"
                    );
                }
                self.decide_approach(ctx)
            }
            Purpose::BeforeApproach(plan) => {
                let started = self.bus_now(ctx);
                tracing::info!(
                    duration_s = plan.duration(),
                    "approach: moving to the scenario's initial joints"
                );
                self.phase = Phase::Approach(ApproachRun {
                    plan,
                    started,
                    paused: Duration::ZERO,
                    held_since: None,
                });
                match ctx.mode() {
                    // Simulated time: one period per loop iteration, from now.
                    RunMode::Lockstep => ctx.schedule_ticker(self.progress, ctx.now()),
                    // The ticks of the move count from now, one per period.
                    RunMode::Realtime => ctx.restart_ticker(self.progress),
                }
                Ok(())
            }
            Purpose::AfterApproach => {
                if let Some(plan) = self.plan_approach() {
                    let positions = self.arms.positions();
                    let refs: Vec<&[f64]> = positions.iter().map(Vec::as_slice).collect();
                    bail!(
                        "after the approach move the arms are still {:.2} deg from the initial \
                         joints",
                        plan.largest_error(&refs).to_degrees()
                    );
                }
                if self.args.approach_only {
                    let t = self.bus_now(ctx);
                    self.arms.halt_all(t)?;
                    ctx.request_stop(
                        "approach done (--approach-only): arms halted at the initial joints",
                    );
                    return Ok(());
                }
                self.begin_run(ctx)
            }
            Purpose::Reset(reason) => {
                self.phase = Phase::Run;
                self.endpoint.reset(ctx, &mut self.arms, &reason)
            }
        }
    }

    /// After the first start-up: run, or the approach, or refuse.
    fn decide_approach(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        match self.plan_approach() {
            None if self.args.approach_only => {
                tracing::info!("already at the scenario's initial joints: no approach needed");
                ctx.request_stop("--approach-only: already at the initial joints");
                Ok(())
            }
            None => self.begin_run(ctx),
            Some(plan) if !self.args.approach_requested() => {
                let positions = self.arms.positions();
                let refs: Vec<&[f64]> = positions.iter().map(Vec::as_slice).collect();
                bail!(
                    "the arms are not at the scenario's initial joints (largest difference \
                     {:.2} deg), and the planner's bounds are anchored at the first state. Move \
                     them there first: --approach (asks on the terminal) or \
                     --approach-confirmed.\n{}",
                    plan.largest_error(&refs).to_degrees(),
                    plan.describe()
                )
            }
            Some(plan) if self.args.approach => {
                let prompt = TerminalPrompt::ask(&plan.describe())?;
                ctx.register_fd(prompt.fd());
                self.phase = Phase::Confirm(prompt, plan);
                Ok(())
            }
            Some(plan) => {
                tracing::info!("--approach-confirmed:\n{}", plan.describe());
                self.begin_approach(ctx, plan)
            }
        }
    }

    /// The approach needed to reach the scenario's initial joints, if any.
    fn plan_approach(&self) -> Option<Approach> {
        let moves = self
            .arms
            .units
            .iter()
            .map(|a| ArmMove {
                arm: a.setup.name.clone(),
                from: a.positions(),
                to: a.setup.initial_q.clone(),
                max_velocity: a
                    .setup
                    .driver
                    .joints
                    .iter()
                    .map(|j| j.max_velocity.min(self.approach.max_velocity))
                    .collect(),
            })
            .collect();
        Approach::plan(moves, self.approach.tolerance)
    }

    /// The driver configuration of the approach: every joint moves, at most at the approach
    /// speed (also written to the modules as their max velocity).
    fn approach_config(&self, setup: &ArmSetup) -> ArmConfig {
        let mut config = setup.driver.clone();
        for j in &mut config.joints {
            j.actuated = true;
            j.max_velocity = j.max_velocity.min(self.approach.max_velocity);
        }
        config
    }

    /// Halts every arm, restarts its driver with `configs`, and begins that start-up.
    fn switch_drivers(
        &mut self,
        ctx: &mut Context<Msg>,
        configs: Vec<ArmConfig>,
        purpose: Purpose,
    ) -> anyhow::Result<()> {
        let t = self.bus_now(ctx);
        self.arms.reconfigure(t, configs)?;
        self.arms.start_drivers(t)?;
        self.begin_startup(ctx, purpose)
    }

    fn begin_approach(&mut self, ctx: &mut Context<Msg>, plan: Approach) -> anyhow::Result<()> {
        let configs = self
            .setups
            .iter()
            .map(|s| self.approach_config(s))
            .collect();
        self.switch_drivers(ctx, configs, Purpose::BeforeApproach(plan))
    }

    /// One cycle of the approach move; finishes it when it arrived.
    fn approach_cycle(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        let t = self.bus_now(ctx);
        let held = ctx.is_held();
        let Phase::Approach(run) = &mut self.phase else {
            return Ok(());
        };
        // Held: the profile's clock stops and the arms stand.
        match (held, run.held_since) {
            (true, None) => run.held_since = Some(t),
            (false, Some(since)) => {
                run.paused += t.saturating_sub(since);
                run.held_since = None;
            }
            _ => {}
        }
        let elapsed = t
            .saturating_sub(run.started)
            .saturating_sub(run.paused)
            .saturating_sub(
                run.held_since
                    .map_or(Duration::ZERO, |s| t.saturating_sub(s)),
            );
        let elapsed_s = elapsed.as_secs_f64();
        let commands: Vec<Vec<f64>> = self
            .arms
            .units
            .iter()
            .enumerate()
            .map(|(i, unit)| {
                if held {
                    vec![0.0; unit.setup.joint_count()]
                } else {
                    run.plan.command(i, elapsed_s, &unit.positions())
                }
            })
            .collect();
        if let Some((arm, fault)) = self.arms.approach_cycle(t, &commands)? {
            bail!("arm `{arm}`: fault during the approach move: {fault}");
        }
        let positions = self.arms.positions();
        let refs: Vec<&[f64]> = positions.iter().map(Vec::as_slice).collect();
        let Phase::Approach(run) = &self.phase else {
            return Ok(());
        };
        if !held && run.plan.arrived(elapsed_s, &refs) {
            tracing::info!(
                largest_error_deg = run.plan.largest_error(&refs).to_degrees(),
                "approach: arrived"
            );
            ctx.pause_ticker(self.progress);
            let configs = self.setups.iter().map(|s| s.driver.clone()).collect();
            return self.switch_drivers(ctx, configs, Purpose::AfterApproach);
        }
        if elapsed > run.plan.deadline() {
            bail!(
                "the approach move did not arrive within {:.1} s (largest joint error {:.2} deg)",
                run.plan.deadline().as_secs_f64(),
                run.plan.largest_error(&refs).to_degrees()
            );
        }
        if ctx.mode() == RunMode::Lockstep {
            self.arms.next_period();
            ctx.schedule_ticker(self.progress, ctx.now());
        }
        Ok(())
    }

    /// The run begins: the endpoint serves the contract, arm-io is ready.
    fn begin_run(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        self.phase = Phase::Run;
        ctx.pause_ticker(self.progress);
        self.endpoint.begin_run(ctx, &mut self.arms)?;
        ctx.ready();
        Ok(())
    }

    /// The operator's answer on the terminal.
    fn on_answer(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        let Phase::Confirm(prompt, _) = &mut self.phase else {
            return Ok(());
        };
        let Some(answer) = prompt.read() else {
            return Ok(());
        };
        ctx.unregister_fd(prompt.fd());
        let Phase::Confirm(_, plan) = std::mem::replace(&mut self.phase, Phase::Done) else {
            return Ok(());
        };
        match answer {
            Confirmation::Confirmed => self.begin_approach(ctx, plan),
            Confirmation::Declined(why) => bail!("approach move declined ({why}): nothing moved"),
        }
    }
}

impl Module for ArmIo {
    type Config = ArmIoConfig;
    type Args = Args;
    type Setup = Setup;
    type Msg = Msg;
    const KIND: &'static str = "arm-io";
    const ABOUT: &'static str = "The arms over CAN (Schunk PowerCube protocol; SocketCAN or a \
                                 simulated module chain): <ARM>_STATUS out, <ARM>_COMMAND in";

    fn configure(
        config: ArmIoConfig,
        args: &Args,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        config.into_setup(args, file, files)
    }

    fn new(setup: Setup, ctx: &mut Context<Msg>) -> anyhow::Result<Self> {
        let mode = ctx.mode();
        if setup.args.bus == BusKind::Socketcan && mode == RunMode::Lockstep {
            bail!(
                "--bus socketcan drives the real arms, which do not wait for anyone: run with \
                 --mode realtime (lockstep needs --bus sim)"
            );
        }
        if setup.args.approach_only && !setup.args.approach_requested() {
            bail!("--approach-only needs --approach or --approach-confirmed");
        }
        if let Some(flag) = setup.args.sim.given_without_sim(setup.args.bus) {
            bail!("{flag} is a setting of the simulated chain: it needs --bus sim");
        }
        let status_mode = match (setup.args.bus, mode) {
            (BusKind::Socketcan, _) => ArmStatus::MODE_HARDWARE,
            (BusKind::Sim, RunMode::Lockstep) => ArmStatus::MODE_LOCKSTEP,
            (BusKind::Sim, RunMode::Realtime) => ArmStatus::MODE_REALTIME,
        };
        let config = EndpointConfig {
            arms: setup
                .arms
                .iter()
                .map(|a| EndpointArm {
                    name: a.name.clone(),
                    status_channel: a.status_channel.clone(),
                    command_channel: a.command_channel.clone(),
                    actuated: a.actuated().collect(),
                    command_timeout: a.driver.command_timeout,
                })
                .collect(),
            period: setup.period,
            period_us: setup.period_us,
            retry_timeout: setup.retry_timeout,
            max_retries: setup.max_retries,
            status_mode,
            start_guard: Some(setup.start_guard),
            round_trips: false,
        };
        let endpoint = ArmEndpoint::new(config, ctx, |arm, command| Msg::Command { arm, command })?;
        let progress = ctx.add_ticker(setup.period);
        ctx.pause_ticker(progress);
        ctx.set_counter(counters::FAULTS, 0);
        Ok(ArmIo {
            arms: CanArms::new(mode, setup.period, ctx.now()),
            setups: setup.arms,
            args: setup.args,
            approach: setup.approach,
            endpoint,
            phase: Phase::Done,
            progress,
        })
    }

    /// Opens the buses and begins the start-up; the run (Running) begins when it is done.
    fn start(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        ctx.defer_ready();
        let candump = self
            .args
            .candump_path(module_kit::process::run_dir().as_deref(), ctx.name());
        self.arms.open(
            &self.setups,
            self.args.bus,
            candump.as_deref(),
            &self.args.sim,
        )?;
        let fds: Vec<RawFd> = self.arms.fds().collect();
        for fd in fds {
            ctx.register_fd(fd);
        }
        let t = self.bus_now(ctx);
        self.arms.start_drivers(t)?;
        self.begin_startup(ctx, Purpose::First)
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        let Msg::Command { arm, command } = msg;
        self.endpoint
            .on_command(ctx, &mut self.arms, arm, command, meta)
    }

    fn on_tick(&mut self, ctx: &mut Context<Msg>, tick: &Tick) -> anyhow::Result<()> {
        if self.endpoint.on_tick(ctx, &mut self.arms, tick)? || tick.id != self.progress {
            return Ok(());
        }
        match self.phase {
            Phase::StartUp(_) => self.advance_startup(ctx),
            Phase::Approach(_) => self.approach_cycle(ctx),
            Phase::Confirm(..) | Phase::Run | Phase::Done => {
                ctx.pause_ticker(self.progress);
                Ok(())
            }
        }
    }

    fn on_fd(&mut self, ctx: &mut Context<Msg>, fd: RawFd) -> anyhow::Result<()> {
        if let Phase::Confirm(prompt, _) = &self.phase
            && prompt.fd() == fd
        {
            return self.on_answer(ctx);
        }
        let t = self.bus_now(ctx);
        self.arms.settle_fd(fd, t)?;
        match self.phase {
            Phase::StartUp(_) => self.advance_startup(ctx),
            Phase::Run => self.endpoint.on_readings(ctx, &mut self.arms),
            Phase::Confirm(..) | Phase::Approach(_) | Phase::Done => Ok(()),
        }
    }

    fn on_hold(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        self.endpoint.on_hold(ctx, &mut self.arms)
    }

    fn on_resume(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        self.endpoint.on_resume(ctx, &mut self.arms)
    }

    fn on_reset(&mut self, ctx: &mut Context<Msg>, reason: &str) -> anyhow::Result<()> {
        if !matches!(self.phase, Phase::Run) || !self.endpoint.serving() {
            tracing::info!(reason, "reset ignored outside a run");
            return Ok(());
        }
        let t = self.bus_now(ctx);
        match self.arms.reset_faulted(t) {
            Err(e) => {
                ctx.note_while_faulted(format!("reset refused: {e}"));
                Ok(())
            }
            // The faulted drivers' start-up first; the run (and the fault) until it is done.
            Ok(true) => self.begin_startup(ctx, Purpose::Reset(reason.to_string())),
            Ok(false) => self.endpoint.reset(ctx, &mut self.arms, reason),
        }
    }

    fn stop(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        if let Phase::Confirm(..) = self.phase
            && let Phase::Confirm(prompt, _) = std::mem::replace(&mut self.phase, Phase::Done)
        {
            prompt.abandon();
        }
        self.endpoint.stop(ctx, &mut self.arms)
    }
}
