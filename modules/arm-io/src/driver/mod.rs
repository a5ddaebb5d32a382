//! The arm driver core: pure logic over a [`CanBus`], no LCM, no clock of its own.
//!
//! Every entry point takes `now` (monotonic time since any origin), so the same code runs in a `poll()` loop
//! on the bus fd with the monotonic clock, or step by step in simulated time ([`crate::sim::SimRig`]):
//!
//! - [`ArmDriver::start`] begins the start-up sequence; [`ArmDriver::poll`] (call it when the bus fd is
//!   readable, and at [`ArmDriver::next_deadline`]) reads replies and advances it. Start-up: identify the
//!   arm by module 1's serial number, read each module's firmware, read each config word and write it
//!   back without sync motion and disable-ack (with the watchdog for the FVEL scheme) where that
//!   changes it, reset every module, check each is homed and error-free, write min/max position and
//!   max velocity (and acceleration when configured), read the positions, halt the braked joints and command the
//!   actuated ones to hold.
//! - [`ArmDriver::set_command`] stores the latest joint velocities; [`ArmDriver::tick`], once per period,
//!   sends one motion command per actuated module (see [`CommandScheme`]) and one position poll per braked
//!   module, whose replies the following polls collect. A command older than the command timeout is
//!   stale: joints hold.
//! - Any module error, missing or garbled reply, bus-off or transmit failure is a fault: the whole chain is
//!   halted (`100#02`, then every module's own halt), queued frames are dropped, and nothing moves until
//!   [`ArmDriver::reset`] re-runs start-up and a new command arrives. Halt frames are never dropped: those
//!   the bus does not take stay queued and are retried on every poll.
//!
//! The driver keeps no transmit queue besides those halts: a frame the bus does not take within its
//! back-off budget is a fault, never sent later, so nothing stale is replayed after a fault.
//!
//! # Use
//!
//! A process's loop, with [`crate::bus::socketcan::SocketCanBus`] on the robot (the in-memory bus here):
//!
//! ```no_run
//! # use std::time::{Duration, Instant};
//! # use dualarm_arm_io::{ArmConfig, ArmDriver, CanBus, bus::memory::MemoryHub};
//! # fn run(config: ArmConfig, velocities: &[f64]) -> Result<(), dualarm_arm_io::DriverError> {
//! let t0 = Instant::now();
//! let clock = || t0.elapsed();
//! let mut driver = ArmDriver::new(MemoryHub::new("can0").endpoint("arm-io"), config)?;
//! driver.start(clock())?;
//! driver.wait_until_running(&clock, Duration::from_secs(2))?;
//! let _fd = driver.bus().raw_fd(); // poll() it together with the LCM fd and the timer fd
//! // on <ARM>_COMMAND:
//! driver.set_command(clock(), velocities)?;
//! // on the control timer; then publish driver.joints(), report.stale_command, driver.stats():
//! let report = driver.tick(clock());
//! // when the bus fd is readable, and at driver.next_deadline():
//! driver.poll(clock());
//! // STACK_CONTROL stop / reset:
//! driver.halt(clock());
//! driver.reset(clock())?;
//! # let _ = report; Ok(()) }
//! ```
//!
//! The same driver in simulated time, against the simulated chain:
//!
//! ```
//! use dualarm_arm_io::driver::{ArmConfig, JointConfig};
//! use dualarm_arm_io::sim::{ModuleSpec, SimRig};
//!
//! let joints = (1..=2)
//!     .map(|module| JointConfig {
//!         module,
//!         sign: 1.0,
//!         offset: 0.0,
//!         actuated: true,
//!         min_position: -2.0,
//!         max_position: 2.0,
//!         max_velocity: 0.3,
//!         max_acceleration: None,
//!     })
//!     .collect();
//! let mut rig = SimRig::new(ArmConfig::new("left_arm", joints), ModuleSpec::chain(2, 41261)?)?;
//! rig.start()?;
//! for _ in 0..100 {
//!     rig.cycle(Some(&[0.1, -0.1]))?;
//! }
//! let q = rig.driver.joints()[0].position;
//! assert!(q > 0.08 && q < 0.1, "{q}");
//! # Ok::<(), dualarm_arm_io::SimError>(())
//! ```

mod config;
mod startup;

use std::collections::{BTreeSet, VecDeque};
use std::fmt;
use std::time::Duration;

pub use config::{ArmConfig, ArmConfigError, CommandScheme, ConfigProblem, JointConfig};
use startup::Startup;

use crate::bus::BusError;
use crate::bus::{BusState, CanBus, SendOutcome, send_with_backoff};
use crate::frame::{BusErrorEvent, CanFrame, ErrorClass};
use crate::protocol::{
    IdRole, ModuleId, Motion, ParamValue, Reply, ReplyForm, Request, ShortState, StateWord,
};

/// Why the driver refused a call (the driver area's errors; bus trouble is a [`Fault`], not an
/// error).
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error(transparent)]
    Config(#[from] ArmConfigError),
    #[error("{operation} is not allowed while the driver is {state}")]
    InvalidState {
        operation: &'static str,
        state: &'static str,
    },
    #[error("command has {got} velocities, the arm has {expected} actuated joints")]
    CommandLength { expected: usize, got: usize },
    #[error("command velocity {0} is not finite")]
    CommandNotFinite(f64),
    #[error("halt frames are still waiting for the bus; reset only after they went out")]
    HaltPending,
    #[error("driver faulted: {0}")]
    Faulted(Fault),
    #[error("timed out after {0:?}")]
    Timeout(Duration),
}

/// Where the driver is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DriverState {
    /// Constructed, no bus traffic yet.
    Idle,
    Starting,
    Running,
    /// Halted after a fault; only [`ArmDriver::reset`] leaves it.
    Faulted,
}

impl DriverState {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Starting => "starting",
            Self::Running => "running",
            Self::Faulted => "faulted",
        }
    }
}

impl fmt::Display for DriverState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why the driver halted the chain.
#[derive(Clone, Debug, PartialEq)]
pub enum FaultKind {
    /// Module 1's serial number is not the configured arm's.
    WrongArm {
        expected: u32,
        found: u32,
    },
    NotHomed {
        module: ModuleId,
    },
    /// The module's firmware does not answer parameter 0x62, which the configuration polls it
    /// with (`braked_poll`).
    FirmwareWithoutPositionStateDio {
        module: ModuleId,
        version: u16,
    },
    /// The short state of a reply says "not OK".
    ModuleError {
        module: ModuleId,
        state: ShortState,
    },
    /// The state word read at start-up has the error bit.
    ModuleStateError {
        module: ModuleId,
        state: StateWord,
    },
    NoReply {
        module: ModuleId,
        request: Request,
    },
    /// A reply from one of the arm's modules that does not decode, or holds no usable value.
    BadReply {
        module: ModuleId,
        detail: String,
    },
    BusOff,
    Transmit {
        detail: String,
    },
    Receive {
        detail: String,
    },
    /// [`ArmDriver::halt`].
    Requested,
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::WrongArm { expected, found } => {
                write!(
                    f,
                    "wrong arm: module 1 has serial {found}, expected {expected}"
                )
            }
            Self::NotHomed { module } => write!(f, "module {module} is not homed"),
            Self::FirmwareWithoutPositionStateDio { module, version } => write!(
                f,
                "module {module} has firmware {version:#06x}, too old for parameter 0x62 \
                 (position, state and dio: libm5api needs 0x2518 or later, and not \
                 0x3500..=0x3517), which braked_poll: PositionStateDio polls it with; poll \
                 with braked_poll: ActualPosition (0x3C) instead"
            ),
            Self::ModuleError { module, state } => write!(f, "module {module} reports {state:?}"),
            Self::ModuleStateError { module, state } => {
                write!(f, "module {module} state word {state:?}")
            }
            Self::NoReply { module, request } => {
                write!(f, "no reply from module {module} to {request:?}")
            }
            Self::BadReply { module, detail } => {
                write!(f, "bad reply from module {module}: {detail}")
            }
            Self::BusOff => f.write_str("CAN bus off"),
            Self::Transmit { detail } => write!(f, "transmit failed: {detail}"),
            Self::Receive { detail } => write!(f, "receive failed: {detail}"),
            Self::Requested => f.write_str("halt requested"),
        }
    }
}

/// A fault and when it happened.
#[derive(Clone, Debug, PartialEq)]
pub struct Fault {
    pub time: Duration,
    pub kind: FaultKind,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (at {:.6} s)", self.kind, self.time.as_secs_f64())
    }
}

/// The latest knowledge of one joint, in joint space unless named otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState {
    pub module: ModuleId,
    pub actuated: bool,
    /// rad
    pub position: f64,
    /// rad/s, from the last two positions.
    pub velocity: f64,
    /// rad/s, what the last cycle commanded (after clamping; 0 when stale or braked).
    pub commanded_velocity: f64,
    /// The module's own position, rad.
    pub module_position: f64,
    /// Short state of the last reply that carried one.
    pub short_state: Option<ShortState>,
    /// When the position was last updated; `None` before the first reading.
    pub updated: Option<Duration>,
}

/// What start-up learned about the arm.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArmInfo {
    pub serial: Option<u32>,
    /// Per joint.
    pub firmware: Vec<Option<u16>>,
    /// Per joint, after reset.
    pub state: Vec<Option<StateWord>>,
}

impl ArmInfo {
    fn new(joints: usize) -> Self {
        ArmInfo {
            serial: None,
            firmware: vec![None; joints],
            state: vec![None; joints],
        }
    }
}

/// What a configuration makes of the driver's tables.
struct Layout {
    modules: Vec<ModuleId>,
    limits: Vec<(f64, f64)>,
    joints: Vec<JointState>,
    actuated: usize,
}

impl Layout {
    fn of(config: &ArmConfig) -> Result<Self, ArmConfigError> {
        config.validate()?;
        // Validated: every id is a module id.
        let modules = config
            .joints
            .iter()
            .filter_map(|j| ModuleId::new(j.module).ok())
            .collect();
        let limits = config
            .joints
            .iter()
            .map(JointConfig::module_limits)
            .collect();
        let joints = config
            .joints
            .iter()
            .zip(&modules)
            .map(|(j, &module)| JointState {
                module,
                actuated: j.actuated,
                position: j.to_joint(0.0),
                velocity: 0.0,
                commanded_velocity: 0.0,
                module_position: 0.0,
                short_state: None,
                updated: None,
            })
            .collect();
        Ok(Layout {
            modules,
            limits,
            joints,
            actuated: config.joints.iter().filter(|j| j.actuated).count(),
        })
    }
}

/// Counters and figures for status reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriverStats {
    pub cycles: u64,
    /// Ticks that came more than 1.5 periods after the previous one.
    pub overruns: u64,
    pub stale_cycles: u64,
    /// Cycles in which a command exceeded a joint's max velocity.
    pub clamped_cycles: u64,
    pub faults: u64,
    pub tx_frames: u64,
    pub rx_frames: u64,
    /// Attempts that found the transmit queue full.
    pub tx_retries: u64,
    pub tx_backoff: Duration,
    /// Best-effort position polls (while faulted) the bus did not take.
    pub dropped_polls: u64,
    /// Frames for somebody else: other ids, other modules, other masters.
    pub foreign_frames: u64,
    /// Replies from the arm's modules that answered nothing outstanding (late, duplicate, wrong kind).
    pub unexpected_replies: u64,
    pub startup_retries: u64,
    pub bus_events: u64,
    pub bus_state: BusState,
    /// From a cycle's first command to its last reply.
    pub last_cycle_latency: Duration,
    pub max_cycle_latency: Duration,
    /// Motion replies whose short state says a step was in progress when the command arrived
    /// (0x40), and those saying a step was waiting behind it (0x80, buffer full).
    pub replies_step_in_progress: u64,
    pub replies_buffer_full: u64,
    /// Bits on the wire per second (worst-case stuffing) over the last full second of ticks.
    pub bus_bits_per_second: f64,
    /// `bus_bits_per_second` as a fraction of the configured bitrate.
    pub bus_load: f64,
}

/// What one [`ArmDriver::tick`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CycleReport {
    pub seq: u64,
    /// The driver's state after the tick.
    pub state: DriverState,
    /// No command, or the latest is older than the command timeout: joints were told to hold.
    pub stale_command: bool,
    pub clamped: bool,
    /// This tick came more than 1.5 periods after the previous one.
    pub overrun: bool,
    pub frames_sent: u32,
    pub tx_retries: u32,
}

enum Phase {
    Idle,
    Starting(Startup),
    Running,
    Faulted(Fault),
}

/// The driver of one arm (one bus).
pub struct ArmDriver<B: CanBus> {
    bus: B,
    config: ArmConfig,
    /// Per joint: module id, module-space limits, and the request whose reply is outstanding.
    modules: Vec<ModuleId>,
    limits: Vec<(f64, f64)>,
    pending: Vec<Option<Request>>,
    joints: Vec<JointState>,
    /// Per joint (module space): the target of the last step sent, where the next step starts.
    step_targets: Vec<Option<f64>>,
    phase: Phase,
    /// Velocities of the actuated joints, in joint order, and when they arrived.
    command: Vec<f64>,
    command_time: Option<Duration>,
    cycle_sent: Option<Duration>,
    halts: VecDeque<CanFrame>,
    /// Every reply form seen, each logged the first time (a capture of the real modules
    /// settles which acknowledge forms they send).
    reply_forms: BTreeSet<ReplyForm>,
    info: ArmInfo,
    stats: DriverStats,
    last_tick: Option<Duration>,
    load_window_start: Option<Duration>,
    load_bits: u64,
}

impl<B: CanBus> ArmDriver<B> {
    /// Validates the configuration; no bus traffic until [`start`](Self::start).
    pub fn new(bus: B, config: ArmConfig) -> Result<Self, DriverError> {
        let layout = Layout::of(&config)?;
        let n = config.joints.len();
        Ok(Self {
            bus,
            modules: layout.modules,
            limits: layout.limits,
            pending: vec![None; n],
            joints: layout.joints,
            step_targets: vec![None; n],
            phase: Phase::Idle,
            command: vec![0.0; layout.actuated],
            command_time: None,
            cycle_sent: None,
            halts: VecDeque::new(),
            reply_forms: BTreeSet::new(),
            info: ArmInfo::new(n),
            stats: DriverStats::default(),
            last_tick: None,
            load_window_start: None,
            load_bits: 0,
            config,
        })
    }

    /// Takes a new configuration on the same bus (the approach move's, say): only while idle or
    /// faulted (halted) with every halt sent; the driver is idle afterwards, its joints unread
    /// until the next [`start`](Self::start). The counters go on.
    pub fn reconfigure(&mut self, config: ArmConfig) -> Result<(), DriverError> {
        if !matches!(self.phase, Phase::Idle | Phase::Faulted(_)) {
            return Err(DriverError::InvalidState {
                operation: "reconfigure",
                state: self.state().as_str(),
            });
        }
        self.flush_halts();
        if !self.halts.is_empty() {
            return Err(DriverError::HaltPending);
        }
        let layout = Layout::of(&config)?;
        let n = config.joints.len();
        self.modules = layout.modules;
        self.limits = layout.limits;
        self.pending = vec![None; n];
        self.joints = layout.joints;
        self.step_targets = vec![None; n];
        self.phase = Phase::Idle;
        self.command = vec![0.0; layout.actuated];
        self.command_time = None;
        self.cycle_sent = None;
        self.info = ArmInfo::new(n);
        self.last_tick = None;
        self.load_window_start = None;
        self.load_bits = 0;
        self.config = config;
        Ok(())
    }

    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    pub fn bus(&self) -> &B {
        &self.bus
    }

    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    pub fn state(&self) -> DriverState {
        match self.phase {
            Phase::Idle => DriverState::Idle,
            Phase::Starting(_) => DriverState::Starting,
            Phase::Running => DriverState::Running,
            Phase::Faulted(_) => DriverState::Faulted,
        }
    }

    pub fn fault(&self) -> Option<&Fault> {
        match &self.phase {
            Phase::Faulted(f) => Some(f),
            _ => None,
        }
    }

    /// Every reply form seen since the driver was made.
    pub fn reply_forms(&self) -> &BTreeSet<ReplyForm> {
        &self.reply_forms
    }

    /// Per joint, in the configuration's order.
    pub fn joints(&self) -> &[JointState] {
        &self.joints
    }

    pub fn info(&self) -> &ArmInfo {
        &self.info
    }

    pub fn stats(&self) -> &DriverStats {
        &self.stats
    }

    /// Halt frames the bus has not taken yet.
    pub fn pending_halts(&self) -> usize {
        self.halts.len()
    }

    /// When [`poll`](Self::poll) must run next to detect a missing reply, if anything is outstanding.
    pub fn next_deadline(&self) -> Option<Duration> {
        match &self.phase {
            Phase::Starting(s) => s.deadline(self.config.startup_reply_timeout),
            Phase::Running => self.cycle_sent.map(|t| t + self.config.reply_timeout),
            _ => None,
        }
    }

    /// Begins start-up.
    pub fn start(&mut self, now: Duration) -> Result<(), DriverError> {
        if !matches!(self.phase, Phase::Idle) {
            return Err(DriverError::InvalidState {
                operation: "start",
                state: self.state().as_str(),
            });
        }
        self.begin_startup(now);
        Ok(())
    }

    /// Leaves a fault: drops whatever arrived meanwhile and re-runs start-up (which resets every module).
    /// Motion resumes only with a command given after this call.
    pub fn reset(&mut self, now: Duration) -> Result<(), DriverError> {
        if !matches!(self.phase, Phase::Faulted(_)) {
            return Err(DriverError::InvalidState {
                operation: "reset",
                state: self.state().as_str(),
            });
        }
        self.flush_halts();
        if !self.halts.is_empty() {
            return Err(DriverError::HaltPending);
        }
        // Replies and anything else queued during the fault are discarded, never acted on.
        while let Ok(Some(frame)) = self.bus.recv(Duration::ZERO) {
            self.count_rx(&frame);
            if let Some(event) = BusErrorEvent::from_frame(&frame) {
                self.on_bus_event(now, event);
            }
        }
        self.begin_startup(now);
        Ok(())
    }

    /// Halts the chain on request (operator stop, shutdown); like a fault, only a reset leaves it.
    pub fn halt(&mut self, now: Duration) {
        if matches!(self.phase, Phase::Faulted(_)) {
            if self.halts.is_empty() {
                self.queue_halts();
            }
            self.flush_halts();
        } else {
            self.enter_fault(now, FaultKind::Requested);
        }
    }

    /// The latest joint velocities (rad/s) of the actuated joints, in joint order. Refused (the previous
    /// command stays, and ages) if the length is wrong or a value is not finite.
    pub fn set_command(&mut self, now: Duration, velocities: &[f64]) -> Result<(), DriverError> {
        if velocities.len() != self.command.len() {
            return Err(DriverError::CommandLength {
                expected: self.command.len(),
                got: velocities.len(),
            });
        }
        if let Some(v) = velocities.iter().find(|v| !v.is_finite()) {
            return Err(DriverError::CommandNotFinite(*v));
        }
        self.command.copy_from_slice(velocities);
        self.command_time = Some(now);
        Ok(())
    }

    /// Forgets the command (a new run): joints hold until the next [`set_command`](Self::set_command).
    pub fn clear_command(&mut self) {
        self.command.fill(0.0);
        self.command_time = None;
    }

    /// Reads everything the bus has, advances start-up, checks reply deadlines and retries queued halts.
    pub fn poll(&mut self, now: Duration) {
        loop {
            match self.bus.recv(Duration::ZERO) {
                Ok(Some(frame)) => self.process_frame(now, &frame),
                Ok(None) => break,
                Err(e) => {
                    self.enter_fault(
                        now,
                        FaultKind::Receive {
                            detail: e.to_string(),
                        },
                    );
                    break;
                }
            }
        }
        self.after_rx(now);
    }

    /// One control cycle: in `Running`, one motion command per actuated module and one poll per braked
    /// one; while faulted, best-effort position polls (after the halts went out).
    pub fn tick(&mut self, now: Duration) -> CycleReport {
        self.poll(now);
        self.stats.cycles += 1;
        let mut report = CycleReport {
            seq: self.stats.cycles,
            state: self.state(),
            stale_command: false,
            clamped: false,
            overrun: false,
            frames_sent: 0,
            tx_retries: 0,
        };
        let interval = self.last_tick.map(|last| now.saturating_sub(last));
        if interval.is_some_and(|i| i > self.config.period * 3 / 2) {
            report.overrun = true;
            self.stats.overruns += 1;
        }
        self.last_tick = Some(now);
        self.update_load(now);
        let (tx0, retries0) = (self.stats.tx_frames, self.stats.tx_retries);
        match self.phase {
            Phase::Running => {
                if let Some(j) = self.pending.iter().position(Option::is_some) {
                    self.fault_no_reply(now, j);
                } else {
                    self.send_cycle(now, interval, &mut report);
                }
            }
            Phase::Faulted(_) => self.poll_positions(),
            Phase::Idle | Phase::Starting(_) => {}
        }
        report.frames_sent = (self.stats.tx_frames - tx0) as u32;
        report.tx_retries = (self.stats.tx_retries - retries0) as u32;
        report.state = self.state();
        report
    }

    /// Start-up (after [`start`](Self::start) or [`reset`](Self::reset)) driven to its end with blocking
    /// receives, for real-time buses: `clock` is the monotonic time the driver runs on.
    pub fn wait_until_running(
        &mut self,
        clock: &dyn Fn() -> Duration,
        timeout: Duration,
    ) -> Result<(), DriverError> {
        let deadline = clock() + timeout;
        loop {
            match &self.phase {
                Phase::Running => return Ok(()),
                Phase::Faulted(f) => return Err(DriverError::Faulted(f.clone())),
                Phase::Idle => {
                    return Err(DriverError::InvalidState {
                        operation: "wait",
                        state: "idle",
                    });
                }
                Phase::Starting(_) => {}
            }
            let now = clock();
            if now >= deadline {
                return Err(DriverError::Timeout(timeout));
            }
            let wait = self
                .next_deadline()
                .map_or(Duration::from_millis(1), |d| d.saturating_sub(now))
                .clamp(Duration::from_micros(100), Duration::from_millis(5));
            match self.bus.recv(wait) {
                Ok(Some(frame)) => self.process_frame(clock(), &frame),
                Ok(None) => {}
                Err(e) => self.enter_fault(
                    clock(),
                    FaultKind::Receive {
                        detail: e.to_string(),
                    },
                ),
            }
            self.poll(clock());
        }
    }

    // --- internals ---

    fn joint_of(&self, module: ModuleId) -> Option<usize> {
        self.modules.iter().position(|m| *m == module)
    }

    fn begin_startup(&mut self, now: Duration) {
        self.command_time = None;
        self.cycle_sent = None;
        self.load_window_start = None;
        self.pending.fill(None);
        self.step_targets.fill(None);
        self.last_tick = None;
        self.phase = Phase::Starting(Startup::new(&self.config, &self.modules));
        self.advance_startup(now);
    }

    fn after_rx(&mut self, now: Duration) {
        self.flush_halts();
        match self.phase {
            Phase::Starting(_) => self.advance_startup(now),
            Phase::Running => {
                if let Some(sent) = self.cycle_sent
                    && now >= sent + self.config.reply_timeout
                    && let Some(j) = self.pending.iter().position(Option::is_some)
                {
                    self.fault_no_reply(now, j);
                }
            }
            Phase::Idle | Phase::Faulted(_) => {}
        }
    }

    fn fault_no_reply(&mut self, now: Duration, j: usize) {
        if let Some(request) = self.pending[j] {
            self.enter_fault(
                now,
                FaultKind::NoReply {
                    module: self.modules[j],
                    request,
                },
            );
        }
    }

    fn count_tx(&mut self, frame: &CanFrame, outcome: SendOutcome) {
        self.stats.tx_frames += 1;
        self.stats.tx_retries += u64::from(outcome.retries);
        self.stats.tx_backoff += outcome.waited;
        self.load_bits += u64::from(frame.wire_bits());
    }

    fn count_rx(&mut self, frame: &CanFrame) {
        self.stats.rx_frames += 1;
        self.load_bits += u64::from(frame.wire_bits());
    }

    /// Sends with the cycle back-off; a frame the bus will not take is a fault (returns false).
    fn send(&mut self, now: Duration, request: &Request) -> bool {
        let frame = request.to_frame();
        match send_with_backoff(&mut self.bus, &frame, self.config.cycle_backoff) {
            Ok(outcome) => {
                self.count_tx(&frame, outcome);
                true
            }
            Err(e) => {
                if let BusError::TxBudgetExhausted { attempts, waited } = e {
                    self.stats.tx_retries += u64::from(attempts);
                    self.stats.tx_backoff += waited;
                }
                let kind = match e {
                    BusError::BusOff => FaultKind::BusOff,
                    e => FaultKind::Transmit {
                        detail: format!("{frame}: {e}"),
                    },
                };
                self.enter_fault(now, kind);
                false
            }
        }
    }

    /// `interval`: since the previous tick (`None`: the first of a run), the measured cycle time
    /// a step lasts (bounded, [`ArmConfig::step_time`]).
    fn send_cycle(&mut self, now: Duration, interval: Option<Duration>, report: &mut CycleReport) {
        let fresh = self
            .command_time
            .is_some_and(|t| now.saturating_sub(t) <= self.config.command_timeout);
        report.stale_command = !fresh;
        if !fresh {
            self.stats.stale_cycles += 1;
        }
        if self.config.scheme == CommandScheme::Velocity
            && !self.send(now, &Request::WatchdogRefresh)
        {
            return;
        }
        let step_time = self.config.step_time(interval);
        let (_, longest_step) = self.config.step_time_range();
        let mut k = 0;
        for j in 0..self.joints.len() {
            let cfg = &self.config.joints[j];
            let module = self.modules[j];
            let request = if cfg.actuated {
                let wanted = if fresh { self.command[k] } else { 0.0 };
                k += 1;
                let v = wanted.clamp(-cfg.max_velocity, cfg.max_velocity);
                report.clamped |= v != wanted;
                let p = self.joints[j].module_position;
                let (lo, hi) = self.limits[j];
                // Never command further beyond a limit than the joint already is (a joint outside its
                // limits may move back in, and holds otherwise).
                let pv = cfg.sign * v;
                let motion = match self.config.scheme {
                    CommandScheme::Step => {
                        let anchor =
                            step_anchor(self.step_targets[j], p, cfg.max_velocity, longest_step);
                        let mut target = anchor + pv * step_time.as_secs_f64();
                        if pv > 0.0 {
                            target = target.min(hi.max(anchor));
                        } else if pv < 0.0 {
                            target = target.max(lo.min(anchor));
                        }
                        // As the module will see it (f32 on the wire).
                        let target = target as f32;
                        self.step_targets[j] = Some(f64::from(target));
                        Motion::Step {
                            position: target,
                            time_ms: whole_ms(step_time),
                        }
                    }
                    CommandScheme::Velocity => {
                        let pv = if (pv > 0.0 && p >= hi) || (pv < 0.0 && p <= lo) {
                            0.0
                        } else {
                            pv
                        };
                        Motion::Velocity {
                            velocity: pv as f32,
                        }
                    }
                };
                self.joints[j].commanded_velocity = v;
                Request::Motion(module, motion)
            } else {
                Request::GetParam(module, self.config.braked_poll)
            };
            if !self.send(now, &request) {
                return;
            }
            self.pending[j] = Some(request);
        }
        if report.clamped {
            self.stats.clamped_cycles += 1;
        }
        self.cycle_sent = Some(now);
    }

    /// While faulted: position polls for status, dropped (and counted) if the bus is busy; never before
    /// the halts went out.
    fn poll_positions(&mut self) {
        if !self.halts.is_empty() || self.bus.state() == BusState::BusOff {
            return;
        }
        for j in 0..self.modules.len() {
            let frame =
                Request::GetParam(self.modules[j], crate::protocol::ParamId::ActualPosition)
                    .to_frame();
            match self.bus.try_send(&frame) {
                Ok(()) => self.count_tx(&frame, SendOutcome::default()),
                Err(_) => {
                    self.stats.dropped_polls += (self.modules.len() - j) as u64;
                    return;
                }
            }
        }
    }

    fn update_load(&mut self, now: Duration) {
        let Some(start) = self.load_window_start else {
            self.load_window_start = Some(now);
            self.load_bits = 0;
            return;
        };
        let elapsed = now.saturating_sub(start);
        if elapsed >= Duration::from_secs(1) {
            self.stats.bus_bits_per_second = self.load_bits as f64 / elapsed.as_secs_f64();
            self.stats.bus_load = self.stats.bus_bits_per_second / f64::from(self.config.bitrate);
            self.load_window_start = Some(now);
            self.load_bits = 0;
        }
    }

    fn process_frame(&mut self, now: Duration, frame: &CanFrame) {
        self.count_rx(frame);
        if let Some(event) = BusErrorEvent::from_frame(frame) {
            self.on_bus_event(now, event);
            return;
        }
        let module = match frame.standard_data_id().and_then(IdRole::of) {
            Some(IdRole::Reply(m)) => m,
            _ => {
                self.stats.foreign_frames += 1;
                return;
            }
        };
        let Some(j) = self.joint_of(module) else {
            self.stats.foreign_frames += 1;
            return;
        };
        let reply = match Reply::decode(frame) {
            Ok((reply, form)) => {
                if self.reply_forms.insert(form) {
                    tracing::info!(
                        arm = %self.config.name,
                        module = module.get(),
                        frame = %frame,
                        "first {form}"
                    );
                }
                reply
            }
            Err(e) => {
                if matches!(self.phase, Phase::Starting(_) | Phase::Running) {
                    self.enter_fault(
                        now,
                        FaultKind::BadReply {
                            module,
                            detail: format!("{frame}: {e}"),
                        },
                    );
                } else {
                    self.stats.unexpected_replies += 1;
                }
                return;
            }
        };
        match self.phase {
            Phase::Starting(_) => self.startup_reply(now, j, &reply),
            Phase::Running => self.cycle_reply(now, j, &reply),
            Phase::Idle | Phase::Faulted(_) => self.passive_reply(now, j, &reply),
        }
    }

    fn on_bus_event(&mut self, now: Duration, event: BusErrorEvent) {
        self.stats.bus_events += 1;
        if let Some(state) = event.new_state() {
            self.stats.bus_state = state;
        }
        if event.class.contains(ErrorClass::BUS_OFF)
            && matches!(self.phase, Phase::Starting(_) | Phase::Running)
        {
            self.enter_fault(now, FaultKind::BusOff);
        }
    }

    /// A position from a reply, as f32 on the wire; `false` (and a fault) if it is not a number.
    fn take_position(
        &mut self,
        now: Duration,
        j: usize,
        position: f32,
        state: Option<ShortState>,
    ) -> bool {
        if !position.is_finite() {
            self.enter_fault(
                now,
                FaultKind::BadReply {
                    module: self.modules[j],
                    detail: format!("position {position}"),
                },
            );
            return false;
        }
        let cfg = &self.config.joints[j];
        let js = &mut self.joints[j];
        let p = f64::from(position);
        let q = cfg.to_joint(p);
        if let Some(t) = js.updated
            && now > t
        {
            js.velocity = (q - js.position) / (now - t).as_secs_f64();
        }
        js.position = q;
        js.module_position = p;
        js.updated = Some(now);
        if state.is_some() {
            js.short_state = state;
        }
        true
    }

    fn cycle_reply(&mut self, now: Duration, j: usize, reply: &Reply) {
        let module = self.modules[j];
        match (self.pending[j], *reply) {
            (
                Some(Request::Motion(_, motion)),
                Reply::Motion {
                    mode,
                    position,
                    state,
                    ..
                },
            ) if mode == motion.mode() => {
                self.pending[j] = None;
                self.stats.replies_step_in_progress +=
                    u64::from(state.contains(ShortState::STEP_IN_PROGRESS));
                self.stats.replies_buffer_full +=
                    u64::from(state.contains(ShortState::BUFFER_FULL));
                if !self.take_position(now, j, position, Some(state)) {
                    return;
                }
                if state.contains(ShortState::ERROR) {
                    self.enter_fault(now, FaultKind::ModuleError { module, state });
                    return;
                }
            }
            (Some(Request::GetParam(_, param)), Reply::Param { value, .. })
                if value.id() == param =>
            {
                self.pending[j] = None;
                // Braked joints are halted, so the "not OK" bit of 0x62 is expected there.
                let ok = match value {
                    ParamValue::ActualPosition(p) => self.take_position(now, j, p, None),
                    ParamValue::PositionStateDio {
                        position, state, ..
                    } => self.take_position(now, j, position, Some(state)),
                    _ => true,
                };
                if !ok {
                    return;
                }
            }
            _ => {
                self.stats.unexpected_replies += 1;
                return;
            }
        }
        if self.pending.iter().all(Option::is_none)
            && let Some(sent) = self.cycle_sent.take()
        {
            let latency = now.saturating_sub(sent);
            self.stats.last_cycle_latency = latency;
            self.stats.max_cycle_latency = self.stats.max_cycle_latency.max(latency);
        }
    }

    /// Outside start-up and running: positions still update the status; nothing else is acted on.
    fn passive_reply(&mut self, now: Duration, j: usize, reply: &Reply) {
        match *reply {
            Reply::Param {
                value: ParamValue::ActualPosition(p),
                ..
            } if p.is_finite() => {
                self.take_position(now, j, p, None);
            }
            Reply::Param {
                value:
                    ParamValue::PositionStateDio {
                        position, state, ..
                    },
                ..
            }
            | Reply::Motion {
                position, state, ..
            } if position.is_finite() => {
                self.take_position(now, j, position, Some(state));
            }
            Reply::Ack { .. } => {}
            _ => self.stats.unexpected_replies += 1,
        }
    }

    fn enter_fault(&mut self, now: Duration, kind: FaultKind) {
        if matches!(self.phase, Phase::Faulted(_)) {
            return;
        }
        self.phase = Phase::Faulted(Fault { time: now, kind });
        self.stats.faults += 1;
        self.command_time = None;
        self.cycle_sent = None;
        self.pending.fill(None);
        self.step_targets.fill(None);
        for js in &mut self.joints {
            js.commanded_velocity = 0.0;
        }
        self.queue_halts();
        self.flush_halts();
    }

    /// Broadcast halt-all first (one frame stops everyone), then each module's own halt in case a module
    /// missed the broadcast.
    fn queue_halts(&mut self) {
        self.halts.clear();
        self.halts.push_back(Request::HaltAll.to_frame());
        self.halts
            .extend(self.modules.iter().map(|m| Request::Halt(*m).to_frame()));
    }

    /// Sends queued halts in order; what the bus does not take stays queued for the next poll.
    fn flush_halts(&mut self) {
        while let Some(frame) = self.halts.front().copied() {
            match send_with_backoff(&mut self.bus, &frame, self.config.halt_backoff) {
                Ok(outcome) => {
                    self.count_tx(&frame, outcome);
                    self.halts.pop_front();
                }
                Err(e) => {
                    if let BusError::TxBudgetExhausted { attempts, waited } = e {
                        self.stats.tx_retries += u64::from(attempts);
                        self.stats.tx_backoff += waited;
                    }
                    return;
                }
            }
        }
    }
}

/// Where a joint's next step starts (module space): the previous step's target while the module
/// follows (its reported position, a cycle old, at most two of the longest steps at max velocity
/// behind it), else the reported position (the first step of a run, or a module that fell
/// behind: steps it dropped or that a limit cut short are not made up).
fn step_anchor(previous: Option<f64>, reported: f64, max_velocity: f64, longest: Duration) -> f64 {
    match previous {
        Some(t) if (t - reported).abs() <= 2.0 * max_velocity * longest.as_secs_f64() => t,
        _ => reported,
    }
}

/// A step time in whole ms as the wire has it (validated configurations keep it far below the
/// wire's 65.535 s).
fn whole_ms(d: Duration) -> u16 {
    u16::try_from(d.as_millis()).unwrap_or(u16::MAX)
}
