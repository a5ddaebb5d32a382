//! A simulated chain of PowerCube modules that answers on a [`CanBus`] like the real ones.
//!
//! Each [`SimModule`] has a serial number, firmware version, settable limits and config word, a state word
//! (homed, halted, error, moving, brake, step in progress, step buffered, ...) and a position that follows
//! FSTEP_ACK (reach the target in the given time, on a straight line), FVEL_ACK (until told otherwise, or
//! until the module watchdog, started by the first `100#07` when the config word enables it, expires) and
//! FRAMP_ACK (trapezoidal ramp), always limited by the module's max velocity and position limits. A step
//! that arrives while another is in progress replaces it ([`StepSemantics::Replace`]) or waits behind it
//! ([`StepSemantics::Buffer`], one deep: a step arriving with the buffer full is dropped), the two
//! readings of the protocol (docs/arm-io-can.md#stop-bound). A halted or errored module (or one not homed)
//! accepts no motion until reset; a module with a brake engages it when halted and releases it on the
//! first motion command it accepts. With the config word's sync-motion bit a motion command is
//! acknowledged but waits for a start broadcast nobody sends; with its disable-ack bit only GET replies
//! go out. Reset, home and halt are acknowledged in the chain's [`AckForm`].
//!
//! Time is explicit: [`SimChain::step`] advances the physics to `now` and then answers every frame that
//! arrived, so a test drives driver and chain alternately in simulated time, deterministically
//! ([`SimRig`] does exactly that). [`SimChain::run_realtime`] serves the same chain in real time on a
//! thread. Faults are injectable ([`SimFault`], [`SimChain::inject`]): a module error, a mute module (acts
//! but never replies), garbled replies (the last byte lost), a slow module, and bus-off on the in-memory
//! bus. A slow chain is a property of the chain: every reply goes out [`SimChain::set_reply_delay`] after
//! its request (in the chain's time; [`SimChain::next_reply_due`] says when the next one is due; a module
//! may have its own delay), and a module may start in a reference run ([`ModuleSpec::reference_run`]:
//! not homed, moving, homed when it ends) that lasts as long as asked.
//!
//! Where docs/arm-io-can.md is silent the sim follows the Amtec protocol: short-state bit 0x01 is
//! "not OK" (error, halted or not homed); reset clears errors except power faults and the hard
//! limit; a SET of a read-only parameter and a GET of an unknown one get no reply (so does a GET of 0x62
//! from a module whose firmware is too old for it, [`firmware_has_position_state_dio`], and of the ramp
//! targets 0x4F/0x50 from one built without [`ModuleSpec::ramp_targets_readable`]).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::bus::BusError;
use crate::bus::memory::{MemoryBus, MemoryHub};
use crate::bus::{Backoff, CanBus, send_with_backoff};
use crate::driver::DriverError;
use crate::driver::{ArmConfig, ArmDriver, CycleReport, DriverState};
use crate::frame::CanFrame;
use crate::frame::FrameError;
use crate::protocol::CodecError;
use crate::protocol::{
    AckForm, AckedCommand, ConfigWord, ModuleId, Motion, ParamId, ParamValue, Reply, Request,
    ShortState, StateWord, firmware_has_position_state_dio,
};

/// Why the simulated chain (or a [`SimRig`]) could not go on (the simulation's errors).
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("simulated chain has duplicate module ids: {0:?}")]
    DuplicateModules(Vec<u8>),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Frame(#[from] FrameError),
    #[error(transparent)]
    Codec(#[from] CodecError),
    #[error(transparent)]
    Driver(#[from] DriverError),
}

/// Physics sub-step: ramps and limits are integrated at least this finely.
const SUBSTEP: Duration = Duration::from_millis(1);

/// State bits that only a power cycle clears (reset leaves them, and the error with them).
const PERSISTENT: StateWord = StateWord::POWER_FAULT
    .union(StateWord::VOLTAGE_ERROR)
    .union(StateWord::FET_TEMPERATURE)
    .union(StateWord::MOTOR_TEMPERATURE)
    .union(StateWord::SHORT_CIRCUIT)
    .union(StateWord::I2T)
    .union(StateWord::BEYOND_HARD_LIMIT);

/// How one simulated module is built.
#[derive(Clone, Debug, PartialEq)]
pub struct ModuleSpec {
    pub id: ModuleId,
    pub serial: u32,
    pub firmware: u16,
    pub has_brake: bool,
    /// The module's own (hardware) limits; SET values are clamped into them. rad, rad/s, rad/s².
    pub hard_min_position: f64,
    pub hard_max_position: f64,
    pub hard_max_velocity: f64,
    pub hard_max_acceleration: f64,
    pub homed: bool,
    pub position: f64,
    pub homing_velocity: f64,
    /// Module watchdog period once started.
    pub watchdog_timeout: Duration,
    /// At power-up the module is in a reference (homing) run for this long: not homed, moving,
    /// accepting no motion; then homed where it stands (the run's travel is not modelled). A
    /// reset does not end it; a halt does (unhomed). Zero: none.
    pub reference_run: Duration,
    /// The config word at power-up (0x39, and 0x1B as the module's default).
    pub config: ConfigWord,
    /// Whether a GET of the ramp targets 0x4F/0x50 is answered (libm5api calls them
    /// write-only; the thesis robot's old driver read them back): `false` leaves it unanswered.
    pub ramp_targets_readable: bool,
}

impl ModuleSpec {
    /// A PowerCube rotary module as in the LWA3: homed, braked, at 0 rad.
    pub fn new(id: ModuleId, serial: u32) -> Self {
        Self {
            id,
            serial,
            firmware: 0x3518,
            has_brake: true,
            hard_min_position: -std::f64::consts::PI,
            hard_max_position: std::f64::consts::PI,
            hard_max_velocity: 1.0,
            hard_max_acceleration: 2.0,
            homed: true,
            position: 0.0,
            homing_velocity: 0.2,
            watchdog_timeout: Duration::from_millis(50),
            reference_run: Duration::ZERO,
            config: ConfigWord::empty(),
            ramp_targets_readable: true,
        }
    }

    /// Modules 1..=n of one arm; module 1 carries `serial` (what identifies the arm), the others follow it.
    pub fn chain(n: u8, serial: u32) -> Result<Vec<Self>, CodecError> {
        (1..=n)
            .map(|i| Ok(Self::new(ModuleId::new(i)?, serial + u32::from(i) - 1)))
            .collect()
    }
}

/// What a step command does to a step in progress (docs/arm-io-can.md#stop-bound).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StepSemantics {
    /// The new step starts at once, from where the module is.
    #[default]
    Replace,
    /// The new step waits behind the one in progress and starts where it ends (one deep: a third
    /// step arriving while one waits is dropped).
    Buffer,
}

/// A fault of the simulated chain, injected at a time of the caller's choosing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SimFault {
    /// The module errors (a following error) and stops, and errors again at every reset until
    /// [`SimChain::clear_injected`] (the cause is still there: a start-up's reset does not
    /// clear it, the operator's fix does).
    Error,
    /// The module acts on what it receives but sends nothing.
    NoReply,
    /// The module's replies lose their last byte.
    Garbled,
    /// The bus goes off (every endpoint sees the error frame), and the interface restarts it.
    BusOff,
    /// The module answers this long after each request.
    SlowReply(Duration),
}

/// A step on its straight line from `from` (at `start`) to `target` (at `end`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct StepMove {
    from: f64,
    target: f64,
    start: Duration,
    end: Duration,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Activity {
    Idle,
    Step(StepMove),
    Velocity(f64),
    Ramp {
        target: f64,
    },
    Homing,
    /// The power-up reference run, until this time.
    Reference {
        until: Duration,
    },
}

/// One simulated module.
#[derive(Clone, Debug)]
pub struct SimModule {
    spec: ModuleSpec,
    state: StateWord,
    position: f64,
    velocity: f64,
    activity: Activity,
    ramp_ended: bool,
    min_position: f64,
    max_position: f64,
    max_velocity: f64,
    max_acceleration: f64,
    config: ConfigWord,
    ramp_velocity: f64,
    ramp_acceleration: f64,
    /// Expiry of the module watchdog, once the first `100#07` started it.
    watchdog_deadline: Option<Duration>,
    /// A step waiting behind the one in progress ([`StepSemantics::Buffer`]): target, time.
    buffered: Option<(f64, Duration)>,
    /// A motion accepted under sync motion, waiting for a start broadcast.
    waiting_for_start: Option<Motion>,
    /// An injected error that every reset brings back ([`SimFault::Error`]).
    stuck_error: Option<StateWord>,
    mute: bool,
    garbled: bool,
    /// Answers this long after a request instead of the chain's delay.
    reply_delay: Option<Duration>,
    motions_accepted: u64,
    steps_buffered: u64,
    steps_dropped: u64,
    last_motion: Option<Motion>,
}

impl SimModule {
    pub fn new(spec: ModuleSpec) -> Self {
        let mut state = StateWord::empty();
        let referencing = !spec.reference_run.is_zero();
        state.set(StateWord::HOMED, spec.homed && !referencing);
        state.set(StateWord::BRAKE_ACTIVE, spec.has_brake && !referencing);
        let activity = if referencing {
            Activity::Reference {
                until: spec.reference_run,
            }
        } else {
            Activity::Idle
        };
        Self {
            state,
            position: spec.position,
            velocity: 0.0,
            activity,
            ramp_ended: false,
            min_position: spec.hard_min_position,
            max_position: spec.hard_max_position,
            max_velocity: spec.hard_max_velocity,
            max_acceleration: spec.hard_max_acceleration,
            config: spec.config,
            ramp_velocity: spec.hard_max_velocity,
            ramp_acceleration: spec.hard_max_acceleration,
            watchdog_deadline: None,
            buffered: None,
            waiting_for_start: None,
            stuck_error: None,
            mute: false,
            garbled: false,
            reply_delay: None,
            motions_accepted: 0,
            steps_buffered: 0,
            steps_dropped: 0,
            last_motion: None,
            spec,
        }
    }

    pub fn id(&self) -> ModuleId {
        self.spec.id
    }

    pub fn spec(&self) -> &ModuleSpec {
        &self.spec
    }

    /// rad
    pub fn position(&self) -> f64 {
        self.position
    }

    /// rad/s
    pub fn velocity(&self) -> f64 {
        self.velocity
    }

    /// The state word as the module reports it.
    pub fn state(&self) -> StateWord {
        let mut s = self.state;
        s.set(StateWord::MOVING, self.moving());
        s.set(StateWord::STEP_IN_PROGRESS, self.step_in_progress());
        s.set(StateWord::STEP_BUFFER_FULL, self.buffered.is_some());
        s
    }

    /// A step motion is being executed.
    pub fn step_in_progress(&self) -> bool {
        matches!(self.activity, Activity::Step(_))
    }

    /// Steps that waited behind another ([`StepSemantics::Buffer`]), and those dropped because one
    /// was already waiting.
    pub fn steps_buffered(&self) -> (u64, u64) {
        (self.steps_buffered, self.steps_dropped)
    }

    /// In its power-up reference run.
    pub fn referencing(&self) -> bool {
        matches!(self.activity, Activity::Reference { .. })
    }

    fn moving(&self) -> bool {
        self.velocity != 0.0 || self.referencing()
    }

    pub fn short_state(&self) -> ShortState {
        let mut s = ShortState::empty();
        s.set(ShortState::ERROR, !self.accepts_motion());
        s.set(ShortState::MOVING, self.moving());
        s.set(ShortState::RAMP_END, self.ramp_ended);
        s.set(ShortState::STEP_IN_PROGRESS, self.step_in_progress());
        s.set(ShortState::BUFFER_FULL, self.buffered.is_some());
        s
    }

    pub fn config(&self) -> ConfigWord {
        self.config
    }

    /// (min position, max position, max velocity, max acceleration) as currently set.
    pub fn limits(&self) -> (f64, f64, f64, f64) {
        (
            self.min_position,
            self.max_position,
            self.max_velocity,
            self.max_acceleration,
        )
    }

    pub fn watchdog_running(&self) -> bool {
        self.watchdog_deadline.is_some()
    }

    /// Motion commands this module has executed.
    pub fn motions_accepted(&self) -> u64 {
        self.motions_accepted
    }

    pub fn last_motion(&self) -> Option<Motion> {
        self.last_motion
    }

    pub fn accepts_motion(&self) -> bool {
        self.state.contains(StateWord::HOMED)
            && !self.state.intersects(StateWord::ERROR | StateWord::HALTED)
    }

    /// The module faults: `cause` (e.g. [`StateWord::FOLLOWING_ERROR`]) plus error, and an emergency stop.
    pub fn inject_error(&mut self, cause: StateWord) {
        self.state |= cause | StateWord::ERROR;
        self.emergency_stop();
    }

    /// A mute module still acts on what it receives but sends nothing.
    pub fn set_mute(&mut self, mute: bool) {
        self.mute = mute;
    }

    /// Replies lose their last byte (a corrupted DLC).
    pub fn set_garbled(&mut self, garbled: bool) {
        self.garbled = garbled;
    }

    /// Answers this long after each request (`None`: the chain's delay).
    pub fn set_reply_delay(&mut self, delay: Option<Duration>) {
        self.reply_delay = delay;
    }

    /// Sets the firmware version the module reports (0x1D).
    pub fn set_firmware(&mut self, version: u16) {
        self.spec.firmware = version;
    }

    /// Sets the config word (as if written), e.g. to give a test module sync motion.
    pub fn set_config(&mut self, config: ConfigWord) {
        self.config = config;
    }

    /// Places the module (e.g. a test's start position); stops any motion.
    pub fn set_position(&mut self, position: f64) {
        self.position = position;
        self.stop_motion();
    }

    pub fn set_homed(&mut self, homed: bool) {
        self.state.set(StateWord::HOMED, homed);
    }

    fn stop_motion(&mut self) {
        self.activity = Activity::Idle;
        self.velocity = 0.0;
        self.buffered = None;
        self.waiting_for_start = None;
    }

    fn emergency_stop(&mut self) {
        self.stop_motion();
        self.state |= StateWord::HALTED;
        if self.spec.has_brake {
            self.state |= StateWord::BRAKE_ACTIVE;
        }
    }

    fn clamp_position(&self, p: f64) -> f64 {
        p.clamp(self.min_position, self.max_position)
    }

    /// Acts on a request at time `now`; the reply to send, if the protocol has one.
    fn handle(&mut self, request: &Request, now: Duration, steps: StepSemantics) -> Option<Reply> {
        let module = self.spec.id;
        match *request {
            Request::Reset(_) => {
                if !self.referencing() {
                    self.stop_motion();
                }
                let keep = self.state & (PERSISTENT | StateWord::HOMED | StateWord::BRAKE_ACTIVE);
                self.state = keep;
                self.state
                    .set(StateWord::ERROR, keep.intersects(PERSISTENT));
                self.watchdog_deadline = None;
                self.ramp_ended = false;
                if let Some(cause) = self.stuck_error {
                    self.state |= cause | StateWord::ERROR;
                }
                Some(Reply::Ack {
                    module,
                    command: AckedCommand::Reset,
                })
            }
            Request::Home(_) => {
                if !self.state.intersects(StateWord::ERROR | StateWord::HALTED) {
                    self.state.remove(StateWord::HOMED);
                    self.state.remove(StateWord::BRAKE_ACTIVE);
                    self.activity = Activity::Homing;
                }
                Some(Reply::Ack {
                    module,
                    command: AckedCommand::Home,
                })
            }
            Request::Halt(_) => {
                self.emergency_stop();
                Some(Reply::Ack {
                    module,
                    command: AckedCommand::Halt,
                })
            }
            Request::HaltAll => {
                self.emergency_stop();
                None
            }
            Request::WatchdogRefresh => {
                if self.config.contains(ConfigWord::WATCHDOG_ENABLE) {
                    self.watchdog_deadline = Some(now + self.spec.watchdog_timeout);
                }
                None
            }
            Request::SetParam(_, value) => self.set(value).then_some(Reply::SetAck {
                module,
                param: value.id(),
            }),
            // Firmware without 0x62 does not know the parameter: no reply, as for any unknown one.
            Request::GetParam(_, ParamId::PositionStateDio)
                if !firmware_has_position_state_dio(self.spec.firmware) =>
            {
                None
            }
            Request::GetParam(_, ParamId::RampVelocity | ParamId::RampAcceleration)
                if !self.spec.ramp_targets_readable =>
            {
                None
            }
            Request::GetParam(_, param) => Some(Reply::Param {
                module,
                value: self.get(param),
            }),
            Request::Motion(_, motion) => {
                if self.accepts_motion() {
                    if self.config.contains(ConfigWord::SYNC_MOTION) {
                        self.waiting_for_start = Some(motion);
                    } else {
                        self.start_motion(motion, now, steps);
                    }
                }
                Some(Reply::Motion {
                    module,
                    mode: motion.mode(),
                    position: self.position as f32,
                    state: self.short_state(),
                    dio: 0,
                })
            }
        }
    }

    fn set(&mut self, value: ParamValue) -> bool {
        let (lo, hi) = (self.spec.hard_min_position, self.spec.hard_max_position);
        match value {
            ParamValue::MinPosition(v) => self.min_position = f64::from(v).clamp(lo, hi),
            ParamValue::MaxPosition(v) => self.max_position = f64::from(v).clamp(lo, hi),
            ParamValue::MaxVelocity(v) => {
                self.max_velocity = f64::from(v).clamp(0.0, self.spec.hard_max_velocity)
            }
            ParamValue::MaxAcceleration(v) => {
                self.max_acceleration = f64::from(v).clamp(0.0, self.spec.hard_max_acceleration)
            }
            ParamValue::Config(c) => {
                self.config = c;
                if !c.contains(ConfigWord::WATCHDOG_ENABLE) {
                    self.watchdog_deadline = None;
                }
            }
            ParamValue::RampVelocity(v) => {
                self.ramp_velocity = f64::from(v).clamp(0.0, self.spec.hard_max_velocity)
            }
            ParamValue::RampAcceleration(v) => {
                self.ramp_acceleration = f64::from(v).clamp(0.0, self.spec.hard_max_acceleration)
            }
            _ => return false,
        }
        true
    }

    fn get(&self, param: ParamId) -> ParamValue {
        let pos = self.position as f32;
        match param {
            ParamId::Serial => ParamValue::Serial(self.spec.serial),
            ParamId::DefaultConfig => ParamValue::DefaultConfig(self.spec.config),
            ParamId::Firmware => ParamValue::Firmware(self.spec.firmware),
            ParamId::State => ParamValue::State(self.state()),
            ParamId::Config => ParamValue::Config(self.config),
            ParamId::ActualPosition => ParamValue::ActualPosition(pos),
            ParamId::ActualVelocity => ParamValue::ActualVelocity(self.velocity as f32),
            ParamId::MinPosition => ParamValue::MinPosition(self.min_position as f32),
            ParamId::MaxPosition => ParamValue::MaxPosition(self.max_position as f32),
            ParamId::MaxVelocity => ParamValue::MaxVelocity(self.max_velocity as f32),
            ParamId::MaxAcceleration => ParamValue::MaxAcceleration(self.max_acceleration as f32),
            ParamId::RampVelocity => ParamValue::RampVelocity(self.ramp_velocity as f32),
            ParamId::RampAcceleration => {
                ParamValue::RampAcceleration(self.ramp_acceleration as f32)
            }
            ParamId::PositionStateDio => ParamValue::PositionStateDio {
                position: pos,
                state: self.short_state(),
                dio: 0,
            },
        }
    }

    fn start_motion(&mut self, motion: Motion, now: Duration, steps: StepSemantics) {
        self.motions_accepted += 1;
        self.last_motion = Some(motion);
        self.state.remove(StateWord::BRAKE_ACTIVE);
        self.ramp_ended = false;
        match motion {
            Motion::Step { position, time_ms } => {
                let target = self.clamp_position(f64::from(position));
                let time = Duration::from_millis(u64::from(time_ms));
                if steps == StepSemantics::Buffer && self.step_in_progress() {
                    if self.buffered.is_none() {
                        self.buffered = Some((target, time));
                        self.steps_buffered += 1;
                    } else {
                        self.steps_dropped += 1;
                    }
                    return;
                }
                self.buffered = None;
                self.begin_step(self.position, target, time, now);
            }
            Motion::Velocity { velocity } => {
                self.buffered = None;
                let vmax = self.max_velocity;
                self.velocity = f64::from(velocity).clamp(-vmax, vmax);
                self.activity = Activity::Velocity(self.velocity);
            }
            Motion::Ramp { position } => {
                self.buffered = None;
                self.activity = Activity::Ramp {
                    target: self.clamp_position(f64::from(position)),
                };
            }
        }
    }

    /// A straight line from `from` to `target` starting at `start`, taking `time` or longer if
    /// the module's max velocity needs it; nothing to do if it is already there.
    fn begin_step(&mut self, from: f64, target: f64, time: Duration, start: Duration) {
        let distance = target - from;
        if distance == 0.0 {
            self.position = target;
            self.activity = Activity::Idle;
            self.velocity = 0.0;
            return;
        }
        let slowest = distance.abs() / self.max_velocity.max(1e-9);
        let seconds = time.as_secs_f64().max(slowest);
        self.velocity = distance / seconds;
        self.activity = Activity::Step(StepMove {
            from,
            target,
            start,
            end: start + Duration::from_secs_f64(seconds),
        });
    }

    /// Where a step (and what waits behind it) has the module at `now`.
    fn advance_step(&mut self, mut step: StepMove, now: Duration) {
        loop {
            if now < step.end {
                let f = (now - step.start).as_secs_f64() / (step.end - step.start).as_secs_f64();
                self.position = step.from + (step.target - step.from) * f;
                return;
            }
            self.position = step.target;
            match self.buffered.take() {
                Some((target, time)) => {
                    self.begin_step(step.target, target, time, step.end);
                    match self.activity {
                        Activity::Step(next) => step = next,
                        _ => return,
                    }
                }
                None => {
                    self.stop_motion();
                    return;
                }
            }
        }
    }

    /// Integrates `dt` ending at `now`.
    fn advance(&mut self, dt: f64, now: Duration) {
        if let Some(deadline) = self.watchdog_deadline
            && now > deadline
            && self.config.contains(ConfigWord::WATCHDOG_ENABLE)
        {
            self.watchdog_deadline = None;
            self.inject_error(StateWord::COMMUNICATION_ERROR);
        }
        match self.activity {
            Activity::Idle => self.velocity = 0.0,
            Activity::Step(step) => self.advance_step(step, now),
            Activity::Velocity(v) => {
                let next = self.position + v * dt;
                let clamped = self.clamp_position(next);
                self.position = clamped;
                if clamped != next {
                    // Ran into a position limit: stop there.
                    self.stop_motion();
                }
            }
            Activity::Ramp { target } => self.advance_ramp(target, dt),
            Activity::Reference { until } => {
                if now >= until {
                    self.activity = Activity::Idle;
                    self.state |= StateWord::HOMED;
                    if self.spec.has_brake {
                        self.state |= StateWord::BRAKE_ACTIVE;
                    }
                }
            }
            Activity::Homing => {
                let v = self
                    .spec
                    .homing_velocity
                    .abs()
                    .min(self.spec.hard_max_velocity);
                let step = v * dt;
                if self.position.abs() <= step {
                    self.position = 0.0;
                    self.stop_motion();
                    self.state |= StateWord::HOMED;
                } else {
                    self.velocity = -self.position.signum() * v;
                    self.position += self.velocity * dt;
                }
            }
        }
    }

    fn advance_ramp(&mut self, target: f64, dt: f64) {
        let (vmax, amax) = (self.max_velocity, self.max_acceleration.max(1e-9));
        let error = target - self.position;
        // Fastest speed from which the remaining distance still suffices to brake.
        let v_brake = (2.0 * amax * error.abs()).sqrt();
        let v_wanted = error.signum() * vmax.min(v_brake);
        let dv = (v_wanted - self.velocity).clamp(-amax * dt, amax * dt);
        self.velocity += dv;
        let next = self.position + self.velocity * dt;
        let overshoot = (target - next).signum() != error.signum();
        if error.abs() < 1e-9
            || overshoot
            || (error.abs() < 1e-6 && self.velocity.abs() < amax * dt)
        {
            self.position = target;
            self.stop_motion();
            self.ramp_ended = true;
        } else {
            self.position = next;
        }
    }
}

/// Counters of what the chain saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimStats {
    pub frames: u64,
    pub replies: u64,
    /// Frames for no module of this chain (replies, other ids, error frames).
    pub ignored: u64,
    /// Frames on a PowerCube id that did not decode.
    pub undecodable: u64,
    /// Replies that could not be sent (bus-off, transmit queue full).
    pub replies_lost: u64,
    /// Acknowledges a module's disable-ack config bit kept back.
    pub acks_disabled: u64,
}

/// A chain of simulated modules on one bus.
pub struct SimChain<B: CanBus> {
    bus: B,
    modules: Vec<SimModule>,
    time: Duration,
    stats: SimStats,
    reply_delay: Duration,
    /// Replies waiting for their time (with a reply delay), in the order they are due.
    delayed: VecDeque<(Duration, CanFrame)>,
    steps: StepSemantics,
    ack_form: AckForm,
}

impl<B: CanBus> SimChain<B> {
    pub fn new(bus: B, specs: Vec<ModuleSpec>) -> Result<Self, SimError> {
        let mut ids: Vec<u8> = specs.iter().map(|s| s.id.get()).collect();
        ids.sort_unstable();
        if ids.windows(2).any(|w| w[0] == w[1]) {
            return Err(SimError::DuplicateModules(ids));
        }
        Ok(Self {
            bus,
            modules: specs.into_iter().map(SimModule::new).collect(),
            time: Duration::ZERO,
            stats: SimStats::default(),
            reply_delay: Duration::ZERO,
            delayed: VecDeque::new(),
            steps: StepSemantics::default(),
            ack_form: AckForm::default(),
        })
    }

    /// What a step arriving during another does (replace it, or wait behind it).
    pub fn set_step_semantics(&mut self, steps: StepSemantics) {
        self.steps = steps;
    }

    pub fn step_semantics(&self) -> StepSemantics {
        self.steps
    }

    /// The form of the reset, home and halt acknowledges.
    pub fn set_ack_form(&mut self, form: AckForm) {
        self.ack_form = form;
    }

    /// Every reply goes out this long after its request arrived (a slow chain); zero: at once.
    /// The reply says what the module knew when the request arrived.
    pub fn set_reply_delay(&mut self, delay: Duration) {
        self.reply_delay = delay;
    }

    pub fn reply_delay(&self) -> Duration {
        self.reply_delay
    }

    /// When the next delayed reply is due (chain time), if one is waiting.
    pub fn next_reply_due(&self) -> Option<Duration> {
        self.delayed.front().map(|(due, _)| *due)
    }

    pub fn time(&self) -> Duration {
        self.time
    }

    pub fn stats(&self) -> SimStats {
        self.stats
    }

    pub fn bus(&self) -> &B {
        &self.bus
    }

    pub fn modules(&self) -> &[SimModule] {
        &self.modules
    }

    pub fn module(&self, id: u8) -> Option<&SimModule> {
        self.modules.iter().find(|m| m.id().get() == id)
    }

    pub fn module_mut(&mut self, id: u8) -> Option<&mut SimModule> {
        self.modules.iter_mut().find(|m| m.id().get() == id)
    }

    /// Advances the physics to `now`, then answers every frame that has arrived.
    pub fn step(&mut self, now: Duration) -> Result<usize, SimError> {
        self.advance_to(now);
        self.serve()
    }

    /// Advances the physics (and module watchdogs) to `now`; earlier times are ignored.
    pub fn advance_to(&mut self, now: Duration) {
        while self.time < now {
            let dt = SUBSTEP.min(now - self.time);
            self.time += dt;
            for m in &mut self.modules {
                m.advance(dt.as_secs_f64(), self.time);
            }
        }
    }

    /// Sends the delayed replies that are due, then answers every frame waiting on the bus, at
    /// the chain's current time. Returns the frames handled and replies released.
    pub fn serve(&mut self) -> Result<usize, SimError> {
        let mut n = self.release_due()?;
        while let Some(frame) = self.bus.recv(Duration::ZERO)? {
            self.handle_frame(&frame)?;
            n += 1;
        }
        Ok(n)
    }

    /// Acts on one frame as every module on the bus would.
    pub fn handle_frame(&mut self, frame: &CanFrame) -> Result<(), SimError> {
        self.stats.frames += 1;
        let request = match Request::from_frame(frame) {
            Ok(r) => r,
            Err(
                CodecError::UnexpectedId { .. }
                | CodecError::NotDataFrame { .. }
                | CodecError::ExtendedId { .. },
            ) => {
                self.stats.ignored += 1;
                return Ok(());
            }
            Err(_) => {
                self.stats.undecodable += 1;
                return Ok(());
            }
        };
        let now = self.time;
        let mut replies: Vec<(CanFrame, bool, Duration)> = Vec::new();
        let mut addressed = false;
        for m in &mut self.modules {
            if request.module().is_some_and(|id| id != m.id()) {
                continue;
            }
            addressed = true;
            // Judged by the config word in effect when the request arrived.
            let acks_disabled = m.config.contains(ConfigWord::DISABLE_ACK);
            let Some(reply) = m.handle(&request, now, self.steps) else {
                continue;
            };
            if acks_disabled && !matches!(reply, Reply::Param { .. }) {
                self.stats.acks_disabled += 1;
                continue;
            }
            if !m.mute {
                let delay = m.reply_delay.unwrap_or(self.reply_delay);
                replies.push((reply.to_frame_in(self.ack_form), m.garbled, delay));
            }
        }
        if !addressed {
            self.stats.ignored += 1;
        }
        for (frame, garbled, delay) in replies {
            let frame = if garbled {
                let d = frame.data();
                CanFrame::new(frame.id(), &d[..d.len() - 1])?
            } else {
                frame
            };
            if delay.is_zero() {
                self.send_reply(&frame)?;
            } else {
                // Modules with their own delay: keep the queue in the order replies are due.
                let due = now + delay;
                let at = self.delayed.partition_point(|(d, _)| *d <= due);
                self.delayed.insert(at, (due, frame));
            }
        }
        Ok(())
    }

    fn send_reply(&mut self, frame: &CanFrame) -> Result<(), SimError> {
        match send_with_backoff(&mut self.bus, frame, Backoff::CYCLE) {
            Ok(_) => self.stats.replies += 1,
            Err(BusError::BusOff | BusError::TxBudgetExhausted { .. }) => {
                self.stats.replies_lost += 1
            }
            Err(e) => return Err(e.into()),
        }
        Ok(())
    }

    /// Sends the delayed replies due at the chain's time.
    fn release_due(&mut self) -> Result<usize, SimError> {
        let mut n = 0;
        while let Some(&(due, frame)) = self.delayed.front()
            && due <= self.time
        {
            self.delayed.pop_front();
            self.send_reply(&frame)?;
            n += 1;
        }
        Ok(n)
    }

    /// Serves the chain in real time until `stop` is set: simulated time is wall time since the call
    /// (continuing from [`time`](Self::time)). Run it on its own thread.
    pub fn run_realtime(&mut self, stop: &AtomicBool) -> Result<(), SimError> {
        let start = Instant::now();
        let t0 = self.time;
        while !stop.load(Ordering::Relaxed) {
            let frame = self.bus.recv(SUBSTEP)?;
            self.advance_to(t0 + start.elapsed());
            self.release_due()?;
            if let Some(frame) = frame {
                self.handle_frame(&frame)?;
            }
        }
        Ok(())
    }
}

impl SimChain<MemoryBus> {
    /// Bus-off for everyone on the chain's in-memory bus, until [`restart_bus`](Self::restart_bus).
    pub fn inject_bus_off(&self) {
        self.bus.hub().inject_bus_off();
    }

    pub fn restart_bus(&self) {
        self.bus.hub().restart();
    }

    /// Injects `fault` into module `module` (every module when `None`; bus-off is the bus's).
    /// Unknown modules are ignored (the caller validated them).
    pub fn inject(&mut self, fault: SimFault, module: Option<ModuleId>) {
        if fault == SimFault::BusOff {
            self.inject_bus_off();
            return;
        }
        for m in self
            .modules
            .iter_mut()
            .filter(|m| module.is_none_or(|id| m.id() == id))
        {
            match fault {
                SimFault::Error => {
                    m.inject_error(StateWord::FOLLOWING_ERROR);
                    m.stuck_error = Some(StateWord::FOLLOWING_ERROR);
                }
                SimFault::NoReply => m.set_mute(true),
                SimFault::Garbled => m.set_garbled(true),
                SimFault::SlowReply(delay) => m.set_reply_delay(Some(delay)),
                SimFault::BusOff => {}
            }
        }
    }

    /// Ends what [`inject`](Self::inject) made of the modules and the bus (the operator fixed the
    /// cause); a module's error state stays until the next reset clears it.
    pub fn clear_injected(&mut self) {
        for m in &mut self.modules {
            m.stuck_error = None;
            m.set_mute(false);
            m.set_garbled(false);
            m.set_reply_delay(None);
        }
        if self.bus.hub().state() == crate::bus::BusState::BusOff {
            self.restart_bus();
        }
    }
}

/// A driver and a simulated chain on one in-memory bus, stepped together in simulated time.
///
/// Each [`cycle`](Self::cycle) is what the process's 100 Hz loop does: take the latest command, tick the
/// driver, let the modules answer, read the replies, and move the clock on by one period.
pub struct SimRig {
    pub hub: MemoryHub,
    pub driver: ArmDriver<MemoryBus>,
    pub chain: SimChain<MemoryBus>,
    pub now: Duration,
}

impl SimRig {
    /// The hub traces every frame from the start.
    pub fn new(config: ArmConfig, specs: Vec<ModuleSpec>) -> Result<Self, SimError> {
        let hub = MemoryHub::new("can0");
        hub.set_tracing(true);
        let driver = ArmDriver::new(hub.endpoint("arm-io"), config)?;
        let chain = SimChain::new(hub.endpoint("modules"), specs)?;
        Ok(Self {
            hub,
            driver,
            chain,
            now: Duration::ZERO,
        })
    }

    /// One millisecond of driver polling and module answers.
    pub fn settle_ms(&mut self, ms: u32) -> Result<(), SimError> {
        for _ in 0..ms {
            self.now += SUBSTEP;
            self.hub.set_time(self.now);
            self.chain.step(self.now)?;
            self.driver.poll(self.now);
        }
        Ok(())
    }

    /// Runs start-up (or the re-initialisation after a reset) until the driver is running; the fault if
    /// it faulted, [`DriverError::Timeout`] if it did neither within `timeout` of simulated time.
    pub fn run_startup(&mut self, timeout: Duration) -> Result<(), SimError> {
        let deadline = self.now + timeout;
        while self.now < deadline {
            match self.driver.state() {
                DriverState::Running => return Ok(()),
                DriverState::Faulted => {
                    return Err(self
                        .driver
                        .fault()
                        .cloned()
                        .map_or(DriverError::Timeout(timeout), DriverError::Faulted)
                        .into());
                }
                _ => self.settle_ms(1)?,
            }
        }
        Err(DriverError::Timeout(timeout).into())
    }

    /// Starts the driver and runs start-up.
    pub fn start(&mut self) -> Result<(), SimError> {
        self.hub.set_time(self.now);
        self.driver.start(self.now)?;
        self.run_startup(Duration::from_secs(1))
    }

    /// One control cycle; `command` (joint velocities of the actuated joints) is set first if given.
    pub fn cycle(&mut self, command: Option<&[f64]>) -> Result<CycleReport, SimError> {
        self.hub.set_time(self.now);
        if let Some(v) = command {
            self.driver.set_command(self.now, v)?;
        }
        let report = self.driver.tick(self.now);
        self.chain.step(self.now)?;
        self.driver.poll(self.now);
        self.now += self.driver.config().period;
        self.chain.advance_to(self.now);
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candump::parse_frame;

    fn chain(n: u8) -> (MemoryBus, SimChain<MemoryBus>) {
        let hub = MemoryHub::new("can0");
        let master = hub.endpoint("master");
        let chain = SimChain::new(
            hub.endpoint("modules"),
            ModuleSpec::chain(n, 41261).unwrap(),
        )
        .unwrap();
        (master, chain)
    }

    /// Sends `text`, lets the chain answer at its current time, returns the replies as candump text.
    fn exchange(
        master: &mut MemoryBus,
        chain: &mut SimChain<MemoryBus>,
        text: &str,
    ) -> Vec<String> {
        master.try_send(&parse_frame(text).unwrap()).unwrap();
        chain.serve().unwrap();
        std::iter::from_fn(|| master.recv(Duration::ZERO).unwrap())
            .map(|f| f.to_string())
            .collect()
    }

    #[test]
    fn a_reply_delay_holds_each_reply_until_its_time() {
        let (mut master, mut chain) = chain(3);
        chain.set_reply_delay(Duration::from_millis(5));
        master.try_send(&parse_frame("0C3#0A3C").unwrap()).unwrap();
        chain.step(Duration::from_millis(1)).unwrap();
        assert_eq!(chain.next_reply_due(), Some(Duration::from_millis(6)));
        chain.step(Duration::from_millis(5)).unwrap();
        assert!(master.recv(Duration::ZERO).unwrap().is_none(), "not yet");
        chain.step(Duration::from_millis(6)).unwrap();
        let reply = master.recv(Duration::ZERO).unwrap().expect("due");
        assert_eq!(reply.to_string(), "0A3#0A3C00000000");
        assert_eq!(chain.next_reply_due(), None);
    }

    #[test]
    fn a_reference_run_reports_moving_unhomed_survives_a_reset_and_ends_homed() {
        let hub = MemoryHub::new("can0");
        let mut master = hub.endpoint("master");
        let mut spec = ModuleSpec::new(ModuleId::new(1).unwrap(), 41261);
        spec.reference_run = Duration::from_secs(2);
        spec.position = 0.3;
        let mut chain = SimChain::new(hub.endpoint("modules"), vec![spec]).unwrap();
        let m = chain.module(1).unwrap();
        assert!(!m.state().contains(StateWord::HOMED));
        assert!(m.state().contains(StateWord::MOVING));
        assert!(!m.accepts_motion());
        exchange(&mut master, &mut chain, "0E1#00");
        chain.advance_to(Duration::from_millis(1999));
        assert!(
            chain.module(1).unwrap().referencing(),
            "a reset does not end it"
        );
        chain.advance_to(Duration::from_secs(2));
        let m = chain.module(1).unwrap();
        assert!(m.state().contains(StateWord::HOMED));
        assert!(!m.state().contains(StateWord::MOVING));
        assert_eq!(m.position(), 0.3, "homed where it stands");
    }

    #[test]
    fn answers_the_spec_examples() {
        let (mut master, mut chain) = chain(3);
        chain.module_mut(3).unwrap().set_position(0.349);
        assert_eq!(
            exchange(&mut master, &mut chain, "0C3#0A3C"),
            ["0A3#0A3C21B0B23E"]
        );
        chain.module_mut(3).unwrap().set_position(0.0);
        exchange(&mut master, &mut chain, "0E3#00");
        assert_eq!(
            exchange(&mut master, &mut chain, "0E3#0B10CDCCCC3D6600"),
            ["0A3#0B10000000005000"]
        );
        // Reaches 0.1 rad in 102 ms (the velocity it needs is under the max).
        chain.advance_to(Duration::from_millis(101));
        assert!(chain.module(3).unwrap().position() < 0.1);
        chain.advance_to(Duration::from_millis(103));
        assert!((chain.module(3).unwrap().position() - 0.1).abs() < 1e-6);
        assert_eq!(chain.module(3).unwrap().velocity(), 0.0);
        assert_eq!(
            exchange(&mut master, &mut chain, "0E3#0845920A06C0"),
            ["0A3#084564"]
        );
        let (min, ..) = chain.module(3).unwrap().limits();
        assert!((min + 2.0944).abs() < 1e-4);
    }

    #[test]
    fn identity_parameters_and_acks() {
        let (mut master, mut chain) = chain(2);
        assert_eq!(
            exchange(&mut master, &mut chain, "0C1#0A1A"),
            ["0A1#0A1A2DA10000"]
        );
        assert_eq!(
            exchange(&mut master, &mut chain, "0C2#0A1A"),
            ["0A2#0A1A2EA10000"]
        );
        assert_eq!(
            exchange(&mut master, &mut chain, "0C1#0A1D"),
            ["0A1#0A1D1835"]
        );
        assert_eq!(exchange(&mut master, &mut chain, "0E2#00"), ["0A2#0064"]);
        assert_eq!(exchange(&mut master, &mut chain, "0E2#01"), ["0A2#0164"]);
        assert_eq!(exchange(&mut master, &mut chain, "0E2#02"), ["0A2#0264"]);
        // Broadcasts are not answered; unknown modules and read-only SETs neither.
        assert!(exchange(&mut master, &mut chain, "100#02").is_empty());
        assert!(exchange(&mut master, &mut chain, "100#07").is_empty());
        assert!(exchange(&mut master, &mut chain, "0C5#0A1A").is_empty());
        assert!(exchange(&mut master, &mut chain, "0E1#081A00000000").is_empty());
        assert!(exchange(&mut master, &mut chain, "0E1#55").is_empty());
        assert_eq!(chain.stats().undecodable, 1);
    }

    #[test]
    fn state_word_tracks_halt_reset_brake_and_error() {
        let (mut master, mut chain) = chain(1);
        let state = |chain: &SimChain<MemoryBus>| chain.module(1).unwrap().state();
        assert_eq!(state(&chain), StateWord::HOMED | StateWord::BRAKE_ACTIVE);
        // FVEL releases the brake and moves.
        let r = exchange(&mut master, &mut chain, "0E1#0B11CDCCCC3D");
        assert_eq!(r, ["0A1#0B11000000001000"]);
        assert_eq!(state(&chain), StateWord::HOMED | StateWord::MOVING);
        chain.advance_to(Duration::from_secs(1));
        assert!((chain.module(1).unwrap().position() - 0.1).abs() < 1e-6);
        // Halt: stops, brake on, and no motion until reset (reply says "not OK").
        exchange(&mut master, &mut chain, "0E1#02");
        assert_eq!(
            state(&chain),
            StateWord::HOMED | StateWord::HALTED | StateWord::BRAKE_ACTIVE
        );
        let r = exchange(&mut master, &mut chain, "0E1#0B11CDCCCC3D");
        assert!(r[0].ends_with("0100"), "{r:?}");
        chain.advance_to(Duration::from_secs(2));
        assert!((chain.module(1).unwrap().position() - 0.1).abs() < 1e-6);
        exchange(&mut master, &mut chain, "0E1#00");
        assert_eq!(state(&chain), StateWord::HOMED | StateWord::BRAKE_ACTIVE);
        // An injected error needs a reset too; a power fault survives it.
        chain
            .module_mut(1)
            .unwrap()
            .inject_error(StateWord::FOLLOWING_ERROR);
        assert!(
            state(&chain)
                .contains(StateWord::ERROR | StateWord::FOLLOWING_ERROR | StateWord::HALTED)
        );
        exchange(&mut master, &mut chain, "0E1#00");
        assert!(!state(&chain).contains(StateWord::ERROR));
        chain
            .module_mut(1)
            .unwrap()
            .inject_error(StateWord::POWER_FAULT);
        exchange(&mut master, &mut chain, "0E1#00");
        assert!(state(&chain).contains(StateWord::ERROR | StateWord::POWER_FAULT));
        assert!(!chain.module(1).unwrap().accepts_motion());
    }

    #[test]
    fn step_is_limited_by_max_velocity_and_position_limits() {
        let (mut master, mut chain) = chain(1);
        let set = |v: ParamValue| {
            Request::SetParam(ModuleId::new(1).unwrap(), v)
                .to_frame()
                .to_string()
        };
        exchange(&mut master, &mut chain, &set(ParamValue::MaxVelocity(0.5)));
        exchange(&mut master, &mut chain, &set(ParamValue::MaxPosition(0.3)));
        // 1 rad in 0.1 s would need 10 rad/s; the target is also past max position.
        let step = Request::Motion(
            ModuleId::new(1).unwrap(),
            Motion::Step {
                position: 1.0,
                time_ms: 100,
            },
        );
        exchange(&mut master, &mut chain, &step.to_frame().to_string());
        chain.advance_to(Duration::from_millis(400));
        assert!((chain.module(1).unwrap().position() - 0.2).abs() < 1e-9);
        chain.advance_to(Duration::from_secs(2));
        assert!((chain.module(1).unwrap().position() - 0.3).abs() < 1e-6);
        // FVEL stops at the limit too.
        let vel = Request::Motion(
            ModuleId::new(1).unwrap(),
            Motion::Velocity { velocity: -0.5 },
        );
        exchange(&mut master, &mut chain, &vel.to_frame().to_string());
        chain.advance_to(Duration::from_secs(20));
        assert!((chain.module(1).unwrap().position() + std::f64::consts::PI).abs() < 1e-9);
        assert_eq!(chain.module(1).unwrap().velocity(), 0.0);
    }

    #[test]
    fn ramp_respects_acceleration_and_ends_at_the_target() {
        let (mut master, mut chain) = chain(1);
        let ramp = Request::Motion(ModuleId::new(1).unwrap(), Motion::Ramp { position: 1.0 });
        exchange(&mut master, &mut chain, &ramp.to_frame().to_string());
        // a = 2 rad/s², v = 1 rad/s: accelerate for 0.5 s (0.25 rad), cruise, brake; done after 1.5 s.
        chain.advance_to(Duration::from_millis(250));
        let v = chain.module(1).unwrap().velocity();
        assert!((v - 0.5).abs() < 0.01, "{v}");
        chain.advance_to(Duration::from_millis(1400));
        assert!(chain.module(1).unwrap().position() < 1.0);
        chain.advance_to(Duration::from_millis(1600));
        let m = chain.module(1).unwrap();
        assert!((m.position() - 1.0).abs() < 1e-9, "{}", m.position());
        assert!(m.short_state().contains(ShortState::RAMP_END));
    }

    #[test]
    fn watchdog_starts_at_the_first_refresh_and_stops_velocity_motion() {
        let (mut master, mut chain) = chain(1);
        let cfg = Request::SetParam(
            ModuleId::new(1).unwrap(),
            ParamValue::Config(ConfigWord::WATCHDOG_ENABLE),
        );
        exchange(&mut master, &mut chain, &cfg.to_frame().to_string());
        exchange(&mut master, &mut chain, "0E1#0B11CDCCCC3D");
        // Not started yet: runs on for a second.
        chain.advance_to(Duration::from_secs(1));
        assert!(chain.module(1).unwrap().velocity() > 0.0);
        assert!(!chain.module(1).unwrap().watchdog_running());
        exchange(&mut master, &mut chain, "100#07");
        chain.advance_to(Duration::from_millis(1040));
        exchange(&mut master, &mut chain, "100#07");
        chain.advance_to(Duration::from_millis(1080));
        assert!(
            chain.module(1).unwrap().velocity() > 0.0,
            "refreshed in time"
        );
        chain.advance_to(Duration::from_millis(1100));
        let m = chain.module(1).unwrap();
        assert_eq!(m.velocity(), 0.0);
        assert!(
            m.state()
                .contains(StateWord::ERROR | StateWord::COMMUNICATION_ERROR | StateWord::HALTED)
        );
        let p = m.position();
        assert!((p - 0.109).abs() < 0.002, "{p}");
    }

    #[test]
    fn homing_moves_to_zero_and_sets_homed() {
        let (mut master, mut chain) = chain(1);
        chain.module_mut(1).unwrap().set_position(0.1);
        chain.module_mut(1).unwrap().set_homed(false);
        assert!(exchange(&mut master, &mut chain, "0E1#0B11CDCCCC3D")[0].ends_with("0100"));
        exchange(&mut master, &mut chain, "0E1#01");
        chain.advance_to(Duration::from_millis(400));
        assert!(!chain.module(1).unwrap().state().contains(StateWord::HOMED));
        chain.advance_to(Duration::from_millis(600));
        let m = chain.module(1).unwrap();
        assert!(m.state().contains(StateWord::HOMED));
        assert_eq!(m.position(), 0.0);
    }

    #[test]
    fn mute_and_garbled_modules() {
        let (mut master, mut chain) = chain(2);
        chain.module_mut(2).unwrap().set_mute(true);
        assert!(exchange(&mut master, &mut chain, "0E2#02").is_empty());
        assert!(
            chain.module(2).unwrap().state().contains(StateWord::HALTED),
            "mute, not deaf"
        );
        chain.module_mut(1).unwrap().set_garbled(true);
        assert_eq!(
            exchange(&mut master, &mut chain, "0C1#0A3C"),
            ["0A1#0A3C000000"]
        );
    }

    #[test]
    fn bus_off_loses_replies() {
        let (mut master, mut chain) = chain(1);
        chain.inject_bus_off();
        // The master's own send fails; a frame the chain receives anyway cannot be answered.
        assert!(matches!(
            master.try_send(&parse_frame("0C1#0A3C").unwrap()),
            Err(BusError::BusOff)
        ));
        chain
            .handle_frame(&parse_frame("0C1#0A3C").unwrap())
            .unwrap();
        assert_eq!(chain.stats().replies_lost, 1);
        chain.restart_bus();
        assert_eq!(
            exchange(&mut master, &mut chain, "0E1#00").last().unwrap(),
            "0A1#0064"
        );
    }

    #[test]
    fn duplicate_module_ids_are_refused() {
        let hub = MemoryHub::new("can0");
        let mut specs = ModuleSpec::chain(2, 1).unwrap();
        specs[1].id = specs[0].id;
        assert!(matches!(
            SimChain::new(hub.endpoint("m"), specs),
            Err(SimError::DuplicateModules(_))
        ));
    }
}
