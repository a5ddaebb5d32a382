//! The CAN side of the process: each arm's [`ArmDriver`] on its bus (SocketCAN, or an in-memory
//! bus ending at a simulated chain), the bus clock, the candump log, and [`CanArms`] as the arm
//! endpoint's device: a lockstep step advances the simulated bus time by one period and runs a
//! CAN cycle, a real-time tick runs one, a fault halts every arm.

use std::cell::{Cell, RefCell};
use std::fs::File;
use std::io::BufWriter;
use std::os::fd::RawFd;
use std::rc::Rc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use module_kit::arm_endpoint::{ArmDevice, ArmReport, Joints};
use module_kit::{Context, RunMode};

use super::counters;
use crate::bus::logging::{FrameLog, LogClock, LoggingBus};
use crate::bus::memory::{MemoryBus, MemoryHub};
use crate::config::{ArmSetup, BusKind, SimAck, SimArgs, SimFaultArg, SimStart, SimSteps};
use crate::driver::{ArmConfig, ArmDriver, CycleReport, DriverState, Fault};
use crate::protocol::{AckForm, ConfigWord};
use crate::sim::{ModuleSpec, SimChain, SimFault, StepSemantics};
use crate::{CanBus, ModuleId};

/// The candump log reaches the disk at least this often (and at stop).
const LOG_FLUSH_PERIOD: Duration = Duration::from_secs(1);
/// A simulated bus-off recovers after this long, as the arms' interfaces are set up
/// (`restart-ms 100`, docs/arm-io-can.md#bus): then the halts it held back go out.
const SIM_BUS_RESTART: Duration = Duration::from_millis(100);

/// Per arm: limits hit by the command of the last cycle.
#[derive(Debug, Clone, Copy, Default)]
struct Limited {
    velocity: bool,
    position: bool,
    joints: u32,
}

/// One arm: its driver and its simulated chain (`--bus sim`).
pub(crate) struct ArmUnit {
    pub(crate) setup: ArmSetup,
    pub(crate) driver: ArmDriver<Box<dyn CanBus>>,
    pub(crate) chain: Option<SimChain<MemoryBus>>,
    /// `--sim-fault`s still to come, by time since arm-io's clock origin (the first settle).
    faults: Vec<(Duration, SimFault, Option<ModuleId>)>,
    /// A `--sim-fault` was injected and not yet cleared by a reset.
    injected: bool,
    /// When an injected bus-off recovers (bus time).
    bus_restart_at: Option<Duration>,
    clock_origin: Option<Duration>,
    pub(crate) fd: Option<RawFd>,
    /// Joint indices of the actuated joints.
    actuated: Vec<usize>,
    /// rad/s per actuated joint: the command the driver holds.
    wanted: Vec<f64>,
    limited: Limited,
}

impl ArmUnit {
    fn new(
        setup: ArmSetup,
        bus: Box<dyn CanBus>,
        chain: Option<SimChain<MemoryBus>>,
    ) -> anyhow::Result<Self> {
        let actuated: Vec<usize> = (0..setup.joint_count())
            .filter(|&j| setup.driver.joints[j].actuated)
            .collect();
        let fd = bus.raw_fd();
        let driver = ArmDriver::new(bus, setup.driver.clone())?;
        Ok(ArmUnit {
            wanted: vec![0.0; actuated.len()],
            actuated,
            setup,
            driver,
            chain,
            faults: Vec::new(),
            injected: false,
            bus_restart_at: None,
            clock_origin: None,
            fd,
            limited: Limited::default(),
        })
    }

    pub(crate) fn name(&self) -> &str {
        &self.setup.name
    }

    /// Joint positions, rad.
    pub(crate) fn positions(&self) -> Vec<f64> {
        self.driver.joints().iter().map(|j| j.position).collect()
    }

    /// The actuated joints' part of a checked command.
    fn actuated_part(&self, velocity: &[f64]) -> Vec<f64> {
        self.actuated.iter().map(|&j| velocity[j]).collect()
    }

    /// Reads what has arrived; with a simulated chain, lets it answer first (until quiet).
    fn settle(&mut self, now: Duration) -> anyhow::Result<()> {
        let Some(chain) = self.chain.as_mut() else {
            self.driver.poll(now);
            return Ok(());
        };
        chain.advance_to(now);
        if self.bus_restart_at.is_some_and(|at| at <= now) {
            chain.restart_bus();
            self.bus_restart_at = None;
        }
        let since = now.saturating_sub(*self.clock_origin.get_or_insert(now));
        while let Some(&(at, fault, module)) = self.faults.first()
            && at <= since
        {
            tracing::warn!(arm = %self.setup.name, ?fault, ?module, "injecting a simulated fault");
            chain.inject(fault, module);
            if fault == SimFault::BusOff {
                self.bus_restart_at = Some(now + SIM_BUS_RESTART);
            }
            self.injected = true;
            self.faults.remove(0);
        }
        for _ in 0..256 {
            let served = chain.serve().context("simulated chain")?;
            self.driver.poll(now);
            if served == 0 {
                break;
            }
        }
        Ok(())
    }

    /// Lockstep (simulated time): replies still outstanding after the chain answered come at
    /// their delay, or not at all: run to the reply deadline so the driver has them, or faults
    /// there, as it would on the robot.
    fn settle_deadline(&mut self) -> anyhow::Result<()> {
        if self.chain.is_some()
            && self.driver.state() == DriverState::Running
            && let Some(deadline) = self.driver.next_deadline()
        {
            self.settle(deadline)?;
        }
        Ok(())
    }

    /// Every reply of the last cycle is in (or none is expected).
    fn cycle_complete(&self) -> bool {
        self.driver.state() != DriverState::Running || self.driver.next_deadline().is_none()
    }

    /// Zero velocity for the actuated joints (a running driver only: otherwise nothing moves).
    fn zero(&mut self, t: Duration) -> anyhow::Result<()> {
        if self.driver.state() == DriverState::Running {
            let zeros = vec![0.0; self.actuated.len()];
            self.driver.set_command(t, &zeros)?;
            self.wanted = zeros;
        }
        Ok(())
    }

    /// One CAN cycle at `t`: the driver's tick, the replies (lockstep: up to the reply
    /// deadline), the limits its command hit.
    fn cycle(&mut self, t: Duration, lockstep: bool) -> anyhow::Result<()> {
        let report = self.driver.tick(t);
        self.settle(t)?;
        if lockstep {
            self.settle_deadline()?;
        }
        self.note_cycle(&report);
        Ok(())
    }

    /// Records which limits the command of the cycle just run hit.
    fn note_cycle(&mut self, report: &CycleReport) {
        let mut limited = Limited::default();
        let joints = self.driver.joints();
        for (k, &j) in self.actuated.iter().enumerate() {
            let wanted = if report.stale_command {
                0.0
            } else {
                self.wanted[k]
            };
            let cfg = &self.setup.driver.joints[j];
            let q = joints[j].position;
            let over_speed = wanted.abs() > cfg.max_velocity;
            let at_limit =
                (wanted > 0.0 && q >= cfg.max_position) || (wanted < 0.0 && q <= cfg.min_position);
            limited.velocity |= over_speed;
            limited.position |= at_limit;
            if over_speed || at_limit {
                limited.joints |= 1 << j;
            }
        }
        self.limited = limited;
    }

    /// When the driver or the chain next needs a look (bus time).
    fn next_event(&self) -> Option<Duration> {
        let chain = self.chain.as_ref().and_then(SimChain::next_reply_due);
        [self.driver.next_deadline(), chain, self.bus_restart_at]
            .into_iter()
            .flatten()
            .min()
    }
}

/// The simulated chain of one arm: its modules at the start positions, module 1 with the
/// configured serial, answering as slowly as asked, with the firmware and config words given.
fn sim_specs(setup: &ArmSetup, sim: &SimArgs) -> anyhow::Result<Vec<ModuleSpec>> {
    setup
        .driver
        .joints
        .iter()
        .zip(&setup.initial_q)
        .map(|(j, q0)| {
            let id = ModuleId::new(j.module)?;
            let serial = setup.serial + u32::from(j.module) - 1;
            let mut spec = ModuleSpec::new(id, serial);
            let (lo, hi) = j.module_limits();
            spec.hard_min_position = spec.hard_min_position.min(lo);
            spec.hard_max_position = spec.hard_max_position.max(hi);
            spec.hard_max_velocity = spec.hard_max_velocity.max(j.max_velocity);
            spec.position = match sim.start {
                SimStart::Initial => j.to_module(*q0),
                SimStart::Home => 0.0,
            };
            spec.reference_run = sim.homing_time;
            if let Some(version) = sim.firmware_of(&setup.name, j.module) {
                spec.firmware = version;
            }
            if let Some(word) = sim.config_word_of(&setup.name, j.module) {
                spec.config = ConfigWord::from_bits_retain(word);
            }
            Ok(spec)
        })
        .collect()
}

/// An arm's bus, and the simulated chain at its other end (`--bus sim`).
pub(crate) type ArmBus = (Box<dyn CanBus>, Option<SimChain<MemoryBus>>);

/// One arm's bus as `--bus` asks: its SocketCAN interface, or an in-memory bus whose other end
/// is the arm's simulated chain (returned with it); logged to `log` when there is one. The
/// process and `probe` open their buses with it.
pub(crate) fn open_arm_bus(
    setup: &ArmSetup,
    bus: BusKind,
    sim: &SimArgs,
    log: Option<&Rc<RefCell<FrameLog>>>,
) -> anyhow::Result<ArmBus> {
    let (bus, chain): (Box<dyn CanBus>, _) = match bus {
        BusKind::Sim => {
            let hub = MemoryHub::new(&setup.interface);
            let mut chain = SimChain::new(hub.endpoint("modules"), sim_specs(setup, sim)?)?;
            chain.set_reply_delay(sim.reply_delay);
            chain.set_step_semantics(match sim.steps {
                SimSteps::Replace => StepSemantics::Replace,
                SimSteps::Buffer => StepSemantics::Buffer,
            });
            chain.set_ack_form(match sim.ack {
                SimAck::Short => AckForm::Short,
                SimAck::Long => AckForm::Long,
            });
            (Box::new(hub.endpoint("arm-io")), Some(chain))
        }
        BusKind::Socketcan => (
            open_socketcan(&setup.interface).with_context(|| format!("arm `{}`", setup.name))?,
            None,
        ),
    };
    let bus: Box<dyn CanBus> = match log {
        Some(log) => Box::new(LoggingBus::new(bus, log.clone())),
        None => bus,
    };
    Ok((bus, chain))
}

/// The `--sim-fault`s that act on arm `setup`, in the order of their time.
pub(crate) fn faults_of(
    setup: &ArmSetup,
    faults: &[SimFaultArg],
) -> Vec<(Duration, SimFault, Option<ModuleId>)> {
    let mut of: Vec<_> = faults
        .iter()
        .filter_map(|f| match &f.target {
            None => Some((f.at, f.fault, None)),
            Some((arm, module)) if *arm == setup.name => {
                Some((f.at, f.fault, ModuleId::new(*module).ok()))
            }
            Some(_) => None,
        })
        .collect();
    of.sort_by_key(|f| f.0);
    of
}

/// Creates the candump log at `path` (and its folder), stamped by `clock`.
pub(crate) fn create_log(
    path: &std::path::Path,
    clock: LogClock,
) -> anyhow::Result<Rc<RefCell<FrameLog>>> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the folder of {}", path.display()))?;
    }
    let file = File::create(path)
        .with_context(|| format!("creating the candump log {}", path.display()))?;
    Ok(FrameLog::shared(
        Box::new(BufWriter::with_capacity(1 << 16, file)),
        clock,
    ))
}

/// Now as Unix time (the candump clock on a real bus).
pub(crate) fn unix_time() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

#[cfg(feature = "socketcan")]
fn open_socketcan(iface: &str) -> anyhow::Result<Box<dyn CanBus>> {
    Ok(Box::new(crate::bus::socketcan::SocketCanBus::open(iface)?))
}

#[cfg(not(feature = "socketcan"))]
fn open_socketcan(iface: &str) -> anyhow::Result<Box<dyn CanBus>> {
    anyhow::bail!("{iface}: this build has no SocketCAN support (cargo feature `socketcan`)")
}

/// Bus time: simulated in lockstep (also the candump clock), monotonic since the process began
/// in real time.
#[derive(Clone)]
enum BusClock {
    Simulated(Rc<Cell<Duration>>),
    Monotonic { origin: Instant },
}

/// Every arm of the process: the arm endpoint's device.
pub(crate) struct CanArms {
    pub(crate) units: Vec<ArmUnit>,
    period: Duration,
    clock: BusClock,
    log: Option<Rc<RefCell<FrameLog>>>,
    /// When the candump log was last flushed (monotonic).
    last_flush: Instant,
}

impl CanArms {
    /// No bus opened yet ([`CanArms::open`]).
    pub(crate) fn new(mode: RunMode, period: Duration, now: Instant) -> Self {
        CanArms {
            units: Vec::new(),
            period,
            clock: match mode {
                RunMode::Lockstep => BusClock::Simulated(Rc::new(Cell::new(Duration::ZERO))),
                RunMode::Realtime => BusClock::Monotonic { origin: now },
            },
            log: None,
            last_flush: now,
        }
    }

    /// Opens the candump log (if asked) and every arm's bus, and builds its driver.
    pub(crate) fn open(
        &mut self,
        setups: &[ArmSetup],
        bus: BusKind,
        candump: Option<&std::path::Path>,
        sim: &SimArgs,
    ) -> anyhow::Result<()> {
        if let Some(path) = candump {
            self.open_log(path)?;
        }
        sim.check_targets(setups).map_err(anyhow::Error::msg)?;
        for setup in setups {
            let (bus, chain) = open_arm_bus(setup, bus, sim, self.log.as_ref())?;
            let mut unit = ArmUnit::new(setup.clone(), bus, chain)?;
            unit.faults = faults_of(setup, &sim.fault);
            self.units.push(unit);
        }
        Ok(())
    }

    fn open_log(&mut self, path: &std::path::Path) -> anyhow::Result<()> {
        let clock: LogClock = match &self.clock {
            BusClock::Simulated(t) => {
                let t = t.clone();
                Box::new(move || t.get())
            }
            BusClock::Monotonic { .. } => Box::new(unix_time),
        };
        self.log = Some(create_log(path, clock)?);
        Ok(())
    }

    /// The bus fds (SocketCAN; a simulated chain answers inside the calls).
    pub(crate) fn fds(&self) -> impl Iterator<Item = RawFd> + '_ {
        self.units.iter().filter_map(|u| u.fd)
    }

    /// Bus time at the runtime's `now`.
    pub(crate) fn bus_now(&self, now: Instant) -> Duration {
        match &self.clock {
            BusClock::Simulated(t) => t.get(),
            BusClock::Monotonic { origin } => now.saturating_duration_since(*origin),
        }
    }

    /// Real time: the runtime instant of bus time `t`; lockstep: `None` (no wall time).
    pub(crate) fn instant_of(&self, t: Duration) -> Option<Instant> {
        match &self.clock {
            BusClock::Simulated(_) => None,
            BusClock::Monotonic { origin } => Some(*origin + t),
        }
    }

    /// Lockstep: simulated time moves on to `t` (never back).
    pub(crate) fn advance_sim_time_to(&self, t: Duration) {
        if let BusClock::Simulated(time) = &self.clock
            && t > time.get()
        {
            time.set(t);
        }
    }

    fn advance_sim_time(&self, by: Duration) {
        if let BusClock::Simulated(time) = &self.clock {
            time.set(time.get() + by);
        }
    }

    /// Lockstep: the next period of the approach move.
    pub(crate) fn next_period(&self) {
        self.advance_sim_time(self.period);
    }

    /// Reads what every bus has at `t`.
    pub(crate) fn settle_all(&mut self, t: Duration) -> anyhow::Result<()> {
        for unit in &mut self.units {
            unit.settle(t)?;
        }
        Ok(())
    }

    /// Reads what the bus of `fd` has at `t`.
    pub(crate) fn settle_fd(&mut self, fd: RawFd, t: Duration) -> anyhow::Result<()> {
        for unit in self.units.iter_mut().filter(|u| u.fd == Some(fd)) {
            unit.settle(t)?;
        }
        Ok(())
    }

    /// The earliest time a driver or a chain needs a look (bus time).
    pub(crate) fn next_event(&self) -> Option<Duration> {
        self.units.iter().filter_map(ArmUnit::next_event).min()
    }

    /// Starts every driver's start-up at `t` (drivers idle).
    pub(crate) fn start_drivers(&mut self, t: Duration) -> anyhow::Result<()> {
        for unit in &mut self.units {
            unit.driver.start(t)?;
        }
        Ok(())
    }

    /// Halts every arm (brakes on) and reads the replies.
    pub(crate) fn halt_all(&mut self, t: Duration) -> anyhow::Result<()> {
        let mut result = Ok(());
        for unit in &mut self.units {
            unit.driver.halt(t);
            if let Err(e) = unit.settle(t) {
                result = Err(e);
            }
        }
        result.and_then(|()| self.settle_held_halts())
    }

    /// Lockstep: halts a simulated bus-off holds back go out when that bus restarts, so
    /// simulated time moves on to the restart (nothing else runs while the arms halt).
    fn settle_held_halts(&mut self) -> anyhow::Result<()> {
        if !matches!(self.clock, BusClock::Simulated(_)) {
            return Ok(());
        }
        let restarts = self
            .units
            .iter()
            .filter(|u| u.driver.pending_halts() > 0)
            .filter_map(|u| u.bus_restart_at)
            .max();
        if let Some(at) = restarts {
            self.advance_sim_time_to(at);
            self.settle_all(at)?;
        }
        Ok(())
    }

    /// Halts every arm and gives each driver a new configuration, idle (`configs[i]` for arm i).
    pub(crate) fn reconfigure(
        &mut self,
        t: Duration,
        configs: Vec<ArmConfig>,
    ) -> anyhow::Result<()> {
        self.halt_all(t)?;
        for (unit, config) in self.units.iter_mut().zip(configs) {
            unit.driver
                .reconfigure(config)
                .with_context(|| format!("arm `{}`", unit.setup.name))?;
        }
        Ok(())
    }

    /// Where every driver's start-up is: the first fault (arm and fault), or whether all run.
    pub(crate) fn startup_state(&self) -> Result<bool, (String, Option<Fault>)> {
        if let Some(unit) = self
            .units
            .iter()
            .find(|u| u.driver.state() == DriverState::Faulted)
        {
            return Err((unit.name().to_string(), unit.driver.fault().cloned()));
        }
        Ok(self
            .units
            .iter()
            .all(|u| u.driver.state() == DriverState::Running))
    }

    /// Joint positions of every arm.
    pub(crate) fn positions(&self) -> Vec<Vec<f64>> {
        self.units.iter().map(ArmUnit::positions).collect()
    }

    /// The approach: one cycle of every arm with `commands[i]` (every joint) at `t`; the fault
    /// of an arm that faulted.
    pub(crate) fn approach_cycle(
        &mut self,
        t: Duration,
        commands: &[Vec<f64>],
    ) -> anyhow::Result<Option<(String, Fault)>> {
        for (unit, v) in self.units.iter_mut().zip(commands) {
            unit.driver.set_command(t, v)?;
            unit.driver.tick(t);
            unit.settle(t)?;
            unit.settle_deadline()?;
            if let Some(fault) = unit.driver.fault() {
                return Ok(Some((unit.name().to_string(), fault.clone())));
            }
        }
        Ok(None)
    }

    /// Faulted drivers are reset (their start-up begins again); true if any was. The error of
    /// the first driver that refused (its halts not yet out, say).
    pub(crate) fn reset_faulted(&mut self, t: Duration) -> Result<bool, String> {
        let mut restarted = false;
        for unit in &mut self.units {
            if unit.driver.state() == DriverState::Faulted {
                // The operator fixed what was injected (a module's error is the reset's).
                if let Some(chain) = unit.chain.as_mut().filter(|_| unit.injected) {
                    chain.clear_injected();
                    unit.injected = false;
                    unit.bus_restart_at = None;
                }
                unit.driver
                    .reset(t)
                    .map_err(|e| format!("arm `{}`: {e}", unit.name()))?;
                restarted = true;
            }
        }
        Ok(restarted)
    }

    /// Lockstep: one cycle of every arm at simulated time `t`.
    fn lockstep_cycle(&mut self, t: Duration) -> anyhow::Result<()> {
        for unit in &mut self.units {
            unit.cycle(t, true)?;
        }
        Ok(())
    }

    fn update_counters<M: 'static>(&self, ctx: &mut Context<M>) {
        let sum = |f: &dyn Fn(&crate::driver::DriverStats) -> u64| -> i64 {
            self.units
                .iter()
                .map(|a| f(a.driver.stats()))
                .sum::<u64>()
                .min(i64::MAX as u64) as i64
        };
        ctx.set_counter(counters::CYCLES, sum(&|s| s.cycles));
        ctx.set_counter(counters::STALE_CYCLES, sum(&|s| s.stale_cycles));
        ctx.set_counter(counters::CLAMPED_CYCLES, sum(&|s| s.clamped_cycles));
        ctx.set_counter(counters::DRIVER_OVERRUNS, sum(&|s| s.overruns));
        ctx.set_counter(counters::TX_RETRIES, sum(&|s| s.tx_retries));
        ctx.set_counter(counters::TX_FRAMES, sum(&|s| s.tx_frames));
        ctx.set_counter(counters::RX_FRAMES, sum(&|s| s.rx_frames));
        ctx.set_counter(counters::UNEXPECTED_REPLIES, sum(&|s| s.unexpected_replies));
        ctx.set_counter(counters::FOREIGN_FRAMES, sum(&|s| s.foreign_frames));
        ctx.set_counter(
            counters::STEPS_IN_PROGRESS,
            sum(&|s| s.replies_step_in_progress),
        );
        ctx.set_counter(counters::STEPS_BUFFER_FULL, sum(&|s| s.replies_buffer_full));
        if let Some(log) = &self.log {
            let log = log.borrow();
            ctx.set_counter(counters::CANDUMP_FRAMES, log.frames() as i64);
            ctx.set_counter(counters::CANDUMP_ERRORS, log.errors().0 as i64);
        }
    }

    pub(crate) fn flush_log(&self) {
        if let Some(log) = &self.log {
            let mut log = log.borrow_mut();
            log.flush();
            if let (n, Some(first)) = log.errors()
                && n > 0
            {
                tracing::warn!(errors = n, "candump log: {first}");
            }
        }
    }
}

impl ArmDevice for CanArms {
    /// The positions of the replies, the driver's velocity estimate and commanded velocity, the
    /// limits the last cycle's command hit, the driver's overruns and bus load.
    fn report(&self, arm: usize, _commanded: &[f64], joints: Joints<'_>) -> ArmReport {
        let unit = &self.units[arm];
        for (j, js) in unit.driver.joints().iter().enumerate() {
            joints.position[j] = js.position;
            joints.velocity[j] = js.velocity;
            joints.commanded_velocity[j] = js.commanded_velocity;
        }
        let stats = unit.driver.stats();
        ArmReport {
            position_limited: unit.limited.position,
            velocity_limited: unit.limited.velocity,
            limited_joints: unit.limited.joints,
            overruns: Some(stats.overruns),
            bus_load: stats.bus_load,
        }
    }

    /// No command, nothing limited; lockstep: one cycle (every actuated joint holds), whose
    /// replies the first status carries.
    fn begin_run<M: 'static>(&mut self, ctx: &mut Context<M>) -> anyhow::Result<()> {
        for unit in &mut self.units {
            unit.driver.clear_command();
            unit.wanted.fill(0.0);
            unit.limited = Limited::default();
        }
        if ctx.mode() == RunMode::Lockstep {
            self.lockstep_cycle(self.bus_now(ctx.now()))?;
        }
        Ok(())
    }

    /// One period of simulated time, then one cycle with the commands. As with the real
    /// modules, a position comes back in the reply to the command that moves the joint on.
    fn step<M: 'static>(
        &mut self,
        ctx: &mut Context<M>,
        commands: &[Vec<f64>],
    ) -> anyhow::Result<()> {
        self.advance_sim_time(self.period);
        let t = self.bus_now(ctx.now());
        for (unit, command) in self.units.iter_mut().zip(commands) {
            let v = unit.actuated_part(command);
            unit.driver.set_command(t, &v)?;
            unit.wanted = v;
        }
        self.lockstep_cycle(t)
    }

    fn command(&mut self, arm: usize, velocity: &[f64], at: Instant) -> anyhow::Result<()> {
        let t = self.bus_now(at);
        let unit = &mut self.units[arm];
        let v = unit.actuated_part(velocity);
        unit.driver.set_command(t, &v)?;
        unit.wanted = v;
        Ok(())
    }

    fn zero(&mut self, arm: usize, at: Instant) -> anyhow::Result<()> {
        let t = self.bus_now(at);
        self.units[arm].zero(t)
    }

    /// One cycle of every arm (held: zeros first; the driver's own command timeout stops a
    /// stale command). A driver still in a reset's start-up only reads its bus.
    fn tick<M: 'static>(
        &mut self,
        _: &mut Context<M>,
        now: Instant,
        held: bool,
        _apply: &[Option<&[f64]>],
    ) -> anyhow::Result<()> {
        let t = self.bus_now(now);
        for unit in &mut self.units {
            if unit.driver.state() == DriverState::Starting {
                unit.settle(t)?;
                continue;
            }
            if held {
                unit.zero(t)?;
            }
            unit.cycle(t, false)?;
        }
        Ok(())
    }

    fn cycle_complete(&self) -> bool {
        self.units.iter().all(ArmUnit::cycle_complete)
    }

    fn finish_cycle(&mut self, now: Instant) -> anyhow::Result<()> {
        let t = self.bus_now(now);
        self.settle_all(t)
    }

    /// A driver faulted: every arm halted, the fault counted.
    fn take_fault<M: 'static>(&mut self, ctx: &mut Context<M>) -> anyhow::Result<Option<String>> {
        let Some(reason) = self.units.iter().find_map(|a| {
            a.driver
                .fault()
                .map(|f| format!("arm `{}`: {}", a.name(), f.kind))
        }) else {
            return Ok(None);
        };
        let t = self.bus_now(ctx.now());
        for unit in &mut self.units {
            if unit.driver.state() != DriverState::Faulted {
                unit.driver.halt(t);
            }
            unit.settle(t)?;
        }
        self.settle_held_halts()?;
        ctx.add_counter(counters::FAULTS, 1);
        Ok(Some(format!(
            "{reason}; every arm halted, STACK_CONTROL reset to go on"
        )))
    }

    /// The commands did not come: every arm halted, the fault counted.
    fn halt<M: 'static>(&mut self, ctx: &mut Context<M>, _reason: &str) -> anyhow::Result<()> {
        let t = self.bus_now(ctx.now());
        self.halt_all(t)?;
        ctx.add_counter(counters::FAULTS, 1);
        Ok(())
    }

    fn published<M: 'static>(&mut self, ctx: &mut Context<M>) {
        self.update_counters(ctx);
        let now = ctx.now();
        if now.saturating_duration_since(self.last_flush) >= LOG_FLUSH_PERIOD {
            self.last_flush = now;
            self.flush_log();
        }
    }

    /// Every module halted (brakes on), whatever phase the process is in; the log flushed.
    fn stop<M: 'static>(&mut self, ctx: &mut Context<M>) -> anyhow::Result<()> {
        let t = self.bus_now(ctx.now());
        let result = self.halt_all(t);
        for unit in &self.units {
            if unit.driver.pending_halts() > 0 {
                tracing::error!(
                    arm = unit.name(),
                    "halt frames could not be sent; the FSTEP dead-man stops the joints"
                );
            }
        }
        self.update_counters(ctx);
        self.flush_log();
        result
    }
}
