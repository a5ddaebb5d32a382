//! The PowerCube ("M5") CAN protocol of the arm modules, byte by byte (`docs/arm-io-can.md`).
//!
//! Pure functions: [`Request`] (master → modules) and [`Reply`] (module → master) convert to and from
//! [`CanFrame`]s. Identifiers: `0x0E0 + id` commands and SET, `0x0C0 + id` GET, `0x0A0 + id` every reply,
//! `0x100` broadcast (no reply). Payload: `[command][parameter or mode][value…]`, little-endian.
//!
//! Requests are encoded and decoded strictly (the simulated chain refuses anything else). Replies
//! are decoded as tolerantly as the public drivers read them (docs/arm-io-can.md#replies): an
//! acknowledge of reset/home/halt is `[cmd]` or `[cmd][0x64]` (any byte after the echoed command
//! is kept, not judged), a SET acknowledge `[08][par]` with or without a status byte, a GET reply
//! `[0A][par]` and at least the value's bytes, a motion reply all 8 bytes (position, short state,
//! dio). [`Reply::decode`] also returns the [`ReplyForm`] it saw, so a driver can log each form once
//! and a capture of the real modules settles which ones they send.

use std::fmt;

use bitflags::bitflags;

use crate::frame::{CanFrame, FrameKind};

/// Why a frame is not a valid PowerCube frame, or a value does not fit one (the codec's
/// errors).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("module id {0} out of range 1..=31")]
    ModuleIdOutOfRange(u8),
    #[error("frame {id:08X}: extended id, the PowerCube protocol uses 11-bit ids")]
    ExtendedId { id: u32 },
    #[error("frame {id:X}: a {kind:?} frame, expected a data frame")]
    NotDataFrame { id: u32, kind: FrameKind },
    #[error("frame {id:03X}: empty payload")]
    EmptyFrame { id: u16 },
    #[error("frame {id:03X}: id is not a PowerCube id for this direction")]
    UnexpectedId { id: u32 },
    #[error("frame {id:03X}: command {command:#04X} has DLC {dlc}, expected {expected}")]
    WrongDlc {
        id: u16,
        command: u8,
        dlc: u8,
        expected: u8,
    },
    #[error("frame {id:03X}: unknown command {command:#04X} for this id")]
    UnknownCommand { id: u16, command: u8 },
    #[error("frame {id:03X}: unknown parameter {param:#04X}")]
    UnknownParameter { id: u16, param: u8 },
    #[error("frame {id:03X}: unknown motion mode {mode:#04X}")]
    UnknownMotionMode { id: u16, mode: u8 },
    #[error("frame {id:03X}: command {command:#04X} has DLC {dlc}, needs at least {min}")]
    TooShort {
        id: u16,
        command: u8,
        dlc: u8,
        min: u8,
    },
    #[error("reply from module {got}, expected module {expected}")]
    UnexpectedModule { expected: u8, got: u8 },
    #[error("FSTEP_ACK to {position} rad in {duration} s: out of range (finite, 0 to 65.535 s)")]
    StepOutOfRange { position: f64, duration: f64 },
}

/// Base of the command/SET identifiers (`0x0E0 + module`).
pub const ID_COMMAND: u16 = 0x0E0;
/// Base of the GET identifiers (`0x0C0 + module`).
pub const ID_GET: u16 = 0x0C0;
/// Base of the reply identifiers (`0x0A0 + module`).
pub const ID_REPLY: u16 = 0x0A0;
/// Broadcast to every module on the bus; modules do not reply.
pub const ID_BROADCAST: u16 = 0x100;
/// The module's "done" byte in acknowledges (when they carry one).
pub const ACK_OK: u8 = 0x64;

/// Command bytes (byte 0 of every payload).
pub mod cmd {
    pub const RESET: u8 = 0x00;
    pub const HOME: u8 = 0x01;
    pub const HALT: u8 = 0x02;
    pub const WATCHDOG_REFRESH: u8 = 0x07;
    pub const SET_PARAM: u8 = 0x08;
    pub const GET_PARAM: u8 = 0x0A;
    pub const MOTION: u8 = 0x0B;
}

/// A module's bus address. 1..=31 keeps every derived identifier inside its own range
/// (`0x0A0 + 31 < 0x0C0`, `0x0E0 + 31 < 0x100`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ModuleId(u8);

impl ModuleId {
    pub const MAX: u8 = 31;

    pub fn new(id: u8) -> Result<Self, CodecError> {
        if id == 0 || id > Self::MAX {
            return Err(CodecError::ModuleIdOutOfRange(id));
        }
        Ok(Self(id))
    }

    pub fn get(self) -> u8 {
        self.0
    }

    pub fn command_id(self) -> u16 {
        ID_COMMAND + u16::from(self.0)
    }

    pub fn get_id(self) -> u16 {
        ID_GET + u16::from(self.0)
    }

    pub fn reply_id(self) -> u16 {
        ID_REPLY + u16::from(self.0)
    }
}

impl fmt::Display for ModuleId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// What an 11-bit identifier means in this protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdRole {
    Command(ModuleId),
    Get(ModuleId),
    Reply(ModuleId),
    Broadcast,
}

impl IdRole {
    pub fn of(id: u16) -> Option<Self> {
        let module = |base: u16| {
            u8::try_from(id - base)
                .ok()
                .and_then(|m| ModuleId::new(m).ok())
        };
        match id {
            ID_BROADCAST => Some(Self::Broadcast),
            0x0A1..=0x0BF => module(ID_REPLY).map(Self::Reply),
            0x0C1..=0x0DF => module(ID_GET).map(Self::Get),
            0x0E1..=0x0FF => module(ID_COMMAND).map(Self::Command),
            _ => None,
        }
    }
}

/// The parameters the driver uses (byte 1 of SET/GET).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum ParamId {
    Serial = 0x1A,
    /// The config word the module powers up with (read only; its linear bit is the module type).
    DefaultConfig = 0x1B,
    Firmware = 0x1D,
    State = 0x27,
    Config = 0x39,
    ActualPosition = 0x3C,
    ActualVelocity = 0x41,
    MinPosition = 0x45,
    MaxPosition = 0x46,
    MaxVelocity = 0x48,
    MaxAcceleration = 0x4A,
    /// Target velocity of a ramp (FRAMP) motion; write-only in libm5api, read back when it answers.
    RampVelocity = 0x4F,
    /// Target acceleration of a ramp (FRAMP) motion; as [`ParamId::RampVelocity`].
    RampAcceleration = 0x50,
    /// Position + short state + dio in one reply (newer firmware; the cheapest poll).
    PositionStateDio = 0x62,
}

impl ParamId {
    pub const ALL: [ParamId; 14] = [
        Self::Serial,
        Self::DefaultConfig,
        Self::Firmware,
        Self::State,
        Self::Config,
        Self::ActualPosition,
        Self::ActualVelocity,
        Self::MinPosition,
        Self::MaxPosition,
        Self::MaxVelocity,
        Self::MaxAcceleration,
        Self::RampVelocity,
        Self::RampAcceleration,
        Self::PositionStateDio,
    ];

    pub fn from_u8(b: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|p| *p as u8 == b)
    }

    /// Size of the value on the wire.
    pub fn value_len(self) -> usize {
        match self {
            Self::Firmware => 2,
            Self::PositionStateDio => 6,
            _ => 4,
        }
    }
}

bitflags! {
    /// The short state byte of motion replies (and of parameter 0x62).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub struct ShortState: u8 {
        /// "Not OK": the Amtec protocol sets it for an error, a halted or a not-homed module.
        const ERROR = 0x01;
        const REFERENCE_SWITCH = 0x02;
        const LIMIT_SWITCH_1 = 0x04;
        const LIMIT_SWITCH_2 = 0x08;
        const MOVING = 0x10;
        const RAMP_END = 0x20;
        const STEP_IN_PROGRESS = 0x40;
        const BUFFER_FULL = 0x80;
    }
}

bitflags! {
    /// The module state word (parameter 0x27); bits without a name here are kept as they are.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub struct StateWord: u32 {
        const ERROR = 0x1;
        const HOMED = 0x2;
        const HALTED = 0x4;
        const POWER_FAULT = 0x8;
        const FOLLOWING_ERROR = 0x10;
        const COMMUNICATION_ERROR = 0x20;
        const REFERENCE_SWITCH = 0x40;
        const LIMIT_SWITCH_1 = 0x80;
        const LIMIT_SWITCH_2 = 0x100;
        const BRAKE_ACTIVE = 0x200;
        const CURRENT_LIMIT = 0x400;
        const MOVING = 0x800;
        const RAMP_ACCELERATING = 0x1000;
        const RAMP_STEADY = 0x2000;
        const RAMP_DECELERATING = 0x4000;
        const RAMP_END = 0x8000;
        /// A step (FSTEP) motion is being executed.
        const STEP_IN_PROGRESS = 0x10000;
        /// A step arrived while another was in progress and waits behind it.
        const STEP_BUFFER_FULL = 0x20000;
        const VOLTAGE_ERROR = 0x40000;
        const FET_TEMPERATURE = 0x80000;
        const MOTOR_TEMPERATURE = 0x100000;
        const SHORT_CIRCUIT = 0x200000;
        const HALL_SENSOR_ERROR = 0x400000;
        const I2T = 0x800000;
        const CPU_OVERLOAD = 0x1000000;
        const BEYOND_HARD_LIMIT = 0x2000000;
        const BEYOND_SOFT_LIMIT = 0x4000000;
        /// libm5api's LOGIC_VOLT (the thesis driver's header calls it a current set-up error).
        const LOGIC_VOLTAGE = 0x8000000;
        const _ = !0;
    }
}

bitflags! {
    /// The module config word (parameters 0x39 and, as powered up, 0x1B); bits without a name here
    /// are kept as they are.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub struct ConfigWord: u32 {
        const ENCODER_FEEDBACK = 0x1;
        const RESOLVER_FEEDBACK = 0x2;
        const ABSOLUTE_FEEDBACK = 0x4;
        const BRAKE_PRESENT = 0x8;
        const BRAKE_AT_POWER_ON = 0x10;
        const SWR_WITH_ENCODER_ZERO = 0x20;
        const SWR_AT_FALLING_EDGE = 0x40;
        const CHANGE_SWR_TO_LIMIT = 0x80;
        const SWR_ENABLED = 0x100;
        const SWR_LOW_ACTIVE = 0x200;
        const SWR_USE_EXTERNAL = 0x400;
        const SW1_ENABLED = 0x800;
        const SW1_LOW_ACTIVE = 0x1000;
        const SW1_USE_EXTERNAL = 0x2000;
        const SW2_ENABLED = 0x4000;
        const SW2_LOW_ACTIVE = 0x8000;
        const SW2_USE_EXTERNAL = 0x10000;
        /// A linear module (the module type; unset: rotary).
        const LINEAR = 0x20000;
        const OPEN_BRAKE_ON_SW2 = 0x40000;
        const ALLOW_FULL_CURRENT = 0x80000;
        const M3_COMPATIBLE = 0x100000;
        const LINEAR_SCREW = 0x200000;
        const DISABLE_ON_HALT = 0x800000;
        /// Enables the module watchdog, which starts at the first `100#07`.
        const WATCHDOG_ENABLE = 0x0100_0000;
        const ZERO_MOVE_AFTER_HOMING = 0x0200_0000;
        /// Every acknowledge off except GET replies: arm-io's SETs would go unanswered.
        const DISABLE_ACK = 0x0400_0000;
        /// Motion commands wait for a start broadcast (`100#0F`) arm-io never sends.
        const SYNC_MOTION = 0x0800_0000;
        const SYNC_TRANSMIT = 0x1000_0000;
        const CAN_RS232_COMM = 0x4000_0000;
        const PROFI_RS485_COMM = 0x8000_0000;
        const _ = !0;
    }
}

impl ConfigWord {
    /// The bits arm-io clears before it writes a config word back: with either set the arm would
    /// not move (sync motion) or its acknowledges would not come (disable ack).
    pub const CLEARED_BY_ARM_IO: ConfigWord =
        ConfigWord::SYNC_MOTION.union(ConfigWord::DISABLE_ACK);

    /// The word as arm-io writes it back: [`ConfigWord::CLEARED_BY_ARM_IO`] cleared, the rest kept.
    pub fn masked(self) -> ConfigWord {
        self.difference(Self::CLEARED_BY_ARM_IO)
    }

    /// Named bits joined by `|`, unnamed ones in hex (`BRAKE_PRESENT|0x40000000`), `-` for none.
    pub fn describe(self) -> String {
        describe_bits(self.iter_names().map(|(n, f)| (n, f.bits())), self.bits())
    }
}

impl StateWord {
    /// Named bits joined by `|`, unnamed ones in hex, `-` for none.
    pub fn describe(self) -> String {
        describe_bits(self.iter_names().map(|(n, f)| (n, f.bits())), self.bits())
    }
}

impl ShortState {
    /// Named bits joined by `|`, `-` for none.
    pub fn describe(self) -> String {
        describe_bits(
            self.iter_names().map(|(n, f)| (n, u32::from(f.bits()))),
            u32::from(self.bits()),
        )
    }
}

fn describe_bits<'a>(named: impl Iterator<Item = (&'a str, u32)>, bits: u32) -> String {
    let mut rest = bits;
    let mut parts: Vec<String> = Vec::new();
    for (name, flag) in named {
        rest &= !flag;
        parts.push(name.to_string());
    }
    if rest != 0 {
        parts.push(format!("{rest:#x}"));
    }
    if parts.is_empty() {
        "-".to_string()
    } else {
        parts.join("|")
    }
}

/// Whether a module's firmware answers parameter 0x62 (position + state + dio): libm5api refuses
/// it below 0x2518 and from 0x3500 to 0x3517 (`CDevice::getStateDioPos`).
pub fn firmware_has_position_state_dio(version: u16) -> bool {
    !(version < 0x2518 || (0x3500..0x3518).contains(&version))
}

/// A typed parameter value (SET payload, GET reply). Positions in rad, velocities rad/s, acceleration
/// rad/s², as f32 like on the wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ParamValue {
    Serial(u32),
    DefaultConfig(ConfigWord),
    Firmware(u16),
    State(StateWord),
    Config(ConfigWord),
    ActualPosition(f32),
    ActualVelocity(f32),
    MinPosition(f32),
    MaxPosition(f32),
    MaxVelocity(f32),
    MaxAcceleration(f32),
    RampVelocity(f32),
    RampAcceleration(f32),
    PositionStateDio {
        position: f32,
        state: ShortState,
        dio: u8,
    },
}

impl ParamValue {
    pub fn id(&self) -> ParamId {
        match self {
            Self::Serial(_) => ParamId::Serial,
            Self::DefaultConfig(_) => ParamId::DefaultConfig,
            Self::Firmware(_) => ParamId::Firmware,
            Self::State(_) => ParamId::State,
            Self::Config(_) => ParamId::Config,
            Self::ActualPosition(_) => ParamId::ActualPosition,
            Self::ActualVelocity(_) => ParamId::ActualVelocity,
            Self::MinPosition(_) => ParamId::MinPosition,
            Self::MaxPosition(_) => ParamId::MaxPosition,
            Self::MaxVelocity(_) => ParamId::MaxVelocity,
            Self::MaxAcceleration(_) => ParamId::MaxAcceleration,
            Self::RampVelocity(_) => ParamId::RampVelocity,
            Self::RampAcceleration(_) => ParamId::RampAcceleration,
            Self::PositionStateDio { .. } => ParamId::PositionStateDio,
        }
    }

    /// Appends the little-endian value.
    fn put(&self, out: &mut Vec<u8>) {
        match *self {
            Self::Serial(v) => out.extend(v.to_le_bytes()),
            Self::Firmware(v) => out.extend(v.to_le_bytes()),
            Self::State(v) => out.extend(v.bits().to_le_bytes()),
            Self::Config(v) | Self::DefaultConfig(v) => out.extend(v.bits().to_le_bytes()),
            Self::ActualPosition(v)
            | Self::ActualVelocity(v)
            | Self::MinPosition(v)
            | Self::MaxPosition(v)
            | Self::MaxVelocity(v)
            | Self::MaxAcceleration(v)
            | Self::RampVelocity(v)
            | Self::RampAcceleration(v) => out.extend(v.to_le_bytes()),
            Self::PositionStateDio {
                position,
                state,
                dio,
            } => {
                out.extend(position.to_le_bytes());
                out.push(state.bits());
                out.push(dio);
            }
        }
    }

    /// Reads a value of `id` from the first `id.value_len()` bytes of `b` (callers check there
    /// are that many).
    fn take(id: ParamId, b: &[u8]) -> Self {
        debug_assert!(b.len() >= id.value_len());
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let f32_at = |i: usize| f32::from_bits(u32_at(i));
        match id {
            ParamId::Serial => Self::Serial(u32_at(0)),
            ParamId::DefaultConfig => Self::DefaultConfig(ConfigWord::from_bits_retain(u32_at(0))),
            ParamId::Firmware => Self::Firmware(u16::from_le_bytes([b[0], b[1]])),
            ParamId::State => Self::State(StateWord::from_bits_retain(u32_at(0))),
            ParamId::Config => Self::Config(ConfigWord::from_bits_retain(u32_at(0))),
            ParamId::ActualPosition => Self::ActualPosition(f32_at(0)),
            ParamId::ActualVelocity => Self::ActualVelocity(f32_at(0)),
            ParamId::MinPosition => Self::MinPosition(f32_at(0)),
            ParamId::MaxPosition => Self::MaxPosition(f32_at(0)),
            ParamId::MaxVelocity => Self::MaxVelocity(f32_at(0)),
            ParamId::MaxAcceleration => Self::MaxAcceleration(f32_at(0)),
            ParamId::RampVelocity => Self::RampVelocity(f32_at(0)),
            ParamId::RampAcceleration => Self::RampAcceleration(f32_at(0)),
            ParamId::PositionStateDio => Self::PositionStateDio {
                position: f32_at(0),
                state: ShortState::from_bits_retain(b[4]),
                dio: b[5],
            },
        }
    }
}

/// Motion modes with the extended acknowledge (byte 1 of a motion command and of its reply).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum MotionMode {
    /// FRAMP_ACK: ramp to a position with the module's max velocity and acceleration.
    Ramp = 0x0E,
    /// FSTEP_ACK: reach a position in a given time.
    Step = 0x10,
    /// FVEL_ACK: run at a velocity until told otherwise (or the module watchdog expires).
    Velocity = 0x11,
}

impl MotionMode {
    pub fn from_u8(b: u8) -> Option<Self> {
        match b {
            0x0E => Some(Self::Ramp),
            0x10 => Some(Self::Step),
            0x11 => Some(Self::Velocity),
            _ => None,
        }
    }

    fn command_len(self) -> usize {
        match self {
            Self::Step => 8,
            Self::Ramp | Self::Velocity => 6,
        }
    }
}

/// A motion command (byte 0 = 0x0B).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// Ramp to `position` (rad).
    Ramp { position: f32 },
    /// Reach `position` (rad) in `time_ms` milliseconds (the wire's unit; see [`Motion::step`]).
    Step { position: f32, time_ms: u16 },
    /// Run at `velocity` (rad/s).
    Velocity { velocity: f32 },
}

impl Motion {
    /// FSTEP_ACK to `position` (rad) in `duration` seconds, rounded to the wire's milliseconds.
    pub fn step(position: f64, duration: f64) -> Result<Self, CodecError> {
        let ms = (duration * 1000.0).round();
        if !position.is_finite() || !(0.0..=f64::from(u16::MAX)).contains(&ms) {
            return Err(CodecError::StepOutOfRange { position, duration });
        }
        Ok(Self::Step {
            position: position as f32,
            time_ms: ms as u16,
        })
    }

    pub fn mode(&self) -> MotionMode {
        match self {
            Self::Ramp { .. } => MotionMode::Ramp,
            Self::Step { .. } => MotionMode::Step,
            Self::Velocity { .. } => MotionMode::Velocity,
        }
    }
}

/// Which simple command an acknowledge answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AckedCommand {
    Reset,
    Home,
    Halt,
}

impl AckedCommand {
    fn code(self) -> u8 {
        match self {
            Self::Reset => cmd::RESET,
            Self::Home => cmd::HOME,
            Self::Halt => cmd::HALT,
        }
    }
}

/// A frame from the master to the modules.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Request {
    /// Reset / clear error; a halted module accepts no motion until reset.
    Reset(ModuleId),
    Home(ModuleId),
    Halt(ModuleId),
    /// `100#02`: stop every module on the bus.
    HaltAll,
    /// `100#07`: refresh the module watchdogs (and start them, the first time).
    WatchdogRefresh,
    SetParam(ModuleId, ParamValue),
    GetParam(ModuleId, ParamId),
    Motion(ModuleId, Motion),
}

impl Request {
    /// The module addressed, `None` for a broadcast.
    pub fn module(&self) -> Option<ModuleId> {
        match *self {
            Self::Reset(m) | Self::Home(m) | Self::Halt(m) => Some(m),
            Self::SetParam(m, _) | Self::GetParam(m, _) | Self::Motion(m, _) => Some(m),
            Self::HaltAll | Self::WatchdogRefresh => None,
        }
    }

    pub fn to_frame(&self) -> CanFrame {
        let mut d = Vec::with_capacity(8);
        let id = match *self {
            Self::Reset(m) => {
                d.push(cmd::RESET);
                m.command_id()
            }
            Self::Home(m) => {
                d.push(cmd::HOME);
                m.command_id()
            }
            Self::Halt(m) => {
                d.push(cmd::HALT);
                m.command_id()
            }
            Self::HaltAll => {
                d.push(cmd::HALT);
                ID_BROADCAST
            }
            Self::WatchdogRefresh => {
                d.push(cmd::WATCHDOG_REFRESH);
                ID_BROADCAST
            }
            Self::SetParam(m, v) => {
                d.extend([cmd::SET_PARAM, v.id() as u8]);
                v.put(&mut d);
                m.command_id()
            }
            Self::GetParam(m, p) => {
                d.extend([cmd::GET_PARAM, p as u8]);
                m.get_id()
            }
            Self::Motion(m, motion) => {
                d.extend([cmd::MOTION, motion.mode() as u8]);
                match motion {
                    Motion::Ramp { position } => d.extend(position.to_le_bytes()),
                    Motion::Step { position, time_ms } => {
                        d.extend(position.to_le_bytes());
                        d.extend(time_ms.to_le_bytes());
                    }
                    Motion::Velocity { velocity } => d.extend(velocity.to_le_bytes()),
                }
                m.command_id()
            }
        };
        standard_frame(id, &d)
    }

    pub fn from_frame(frame: &CanFrame) -> Result<Self, CodecError> {
        let (id, d) = standard_data(frame)?;
        let role = IdRole::of(id).ok_or(CodecError::UnexpectedId { id: u32::from(id) })?;
        let command = d[0];
        match role {
            IdRole::Broadcast => {
                check_dlc(id, command, d, 1)?;
                match command {
                    cmd::HALT => Ok(Self::HaltAll),
                    cmd::WATCHDOG_REFRESH => Ok(Self::WatchdogRefresh),
                    _ => Err(CodecError::UnknownCommand { id, command }),
                }
            }
            IdRole::Get(m) => {
                if command != cmd::GET_PARAM {
                    return Err(CodecError::UnknownCommand { id, command });
                }
                check_dlc(id, command, d, 2)?;
                Ok(Self::GetParam(m, param_id(id, d[1])?))
            }
            IdRole::Command(m) => match command {
                cmd::RESET | cmd::HOME | cmd::HALT => {
                    check_dlc(id, command, d, 1)?;
                    Ok(match command {
                        cmd::RESET => Self::Reset(m),
                        cmd::HOME => Self::Home(m),
                        _ => Self::Halt(m),
                    })
                }
                cmd::SET_PARAM => {
                    let p = param_id(id, *d.get(1).ok_or_else(|| dlc_error(id, command, d, 2))?)?;
                    check_dlc(id, command, d, 2 + p.value_len())?;
                    Ok(Self::SetParam(m, ParamValue::take(p, &d[2..])))
                }
                cmd::MOTION => {
                    let mode =
                        motion_mode(id, *d.get(1).ok_or_else(|| dlc_error(id, command, d, 6))?)?;
                    check_dlc(id, command, d, mode.command_len())?;
                    let value = f32::from_le_bytes([d[2], d[3], d[4], d[5]]);
                    Ok(Self::Motion(
                        m,
                        match mode {
                            MotionMode::Ramp => Motion::Ramp { position: value },
                            MotionMode::Velocity => Motion::Velocity { velocity: value },
                            MotionMode::Step => Motion::Step {
                                position: value,
                                time_ms: u16::from_le_bytes([d[6], d[7]]),
                            },
                        },
                    ))
                }
                _ => Err(CodecError::UnknownCommand { id, command }),
            },
            IdRole::Reply(_) => Err(CodecError::UnexpectedId { id: u32::from(id) }),
        }
    }
}

/// A frame from a module to the master (id `0x0A0 + module`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reply {
    /// `[cmd]` or `[cmd][0x64]` after reset, home or halt.
    Ack {
        module: ModuleId,
        command: AckedCommand,
    },
    /// `[08][par]`, usually with the status byte 0x64, after a SET.
    SetAck { module: ModuleId, param: ParamId },
    /// `[0A][par][value]` answering a GET.
    Param { module: ModuleId, value: ParamValue },
    /// `[0B][mode][f32 position][short state][dio]` answering a motion command.
    Motion {
        module: ModuleId,
        mode: MotionMode,
        position: f32,
        state: ShortState,
        dio: u8,
    },
}

/// Which acknowledge a (simulated) module sends after reset, home and halt: `[cmd]` (`Short`, the
/// only form Georgia Tech's pcio accepts) or `[cmd][0x64]` (`Long`). SET acknowledges are
/// `[08][par][0x64]` in both (the thesis driver checks that byte).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum AckForm {
    Short,
    #[default]
    Long,
}

/// What a reply answers, as far as its form is concerned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ReplyKind {
    Ack(AckedCommand),
    SetAck(ParamId),
    Param(ParamId),
    Motion(MotionMode),
}

/// How a reply looked on the wire: what it answers, its DLC and, for acknowledges, the byte after
/// the echo (`[cmd][status]`, `[08][par][status]`) when there is one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ReplyForm {
    pub kind: ReplyKind,
    pub dlc: u8,
    pub status: Option<u8>,
}

impl fmt::Display for ReplyForm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            ReplyKind::Ack(c) => write!(f, "{} acknowledge", c.name())?,
            ReplyKind::SetAck(p) => write!(f, "SET {:#04X} acknowledge", p as u8)?,
            ReplyKind::Param(p) => write!(f, "GET {:#04X} reply", p as u8)?,
            ReplyKind::Motion(m) => write!(f, "{} reply", m.name())?,
        }
        let s = if self.dlc == 1 { "" } else { "s" };
        write!(f, " of {} byte{s}", self.dlc)?;
        if let Some(b) = self.status {
            write!(f, ", status byte {b:#04X}")?;
        }
        Ok(())
    }
}

impl AckedCommand {
    pub fn name(self) -> &'static str {
        match self {
            Self::Reset => "reset",
            Self::Home => "home",
            Self::Halt => "halt",
        }
    }
}

impl MotionMode {
    pub fn name(self) -> &'static str {
        match self {
            Self::Ramp => "FRAMP_ACK",
            Self::Step => "FSTEP_ACK",
            Self::Velocity => "FVEL_ACK",
        }
    }
}

impl Reply {
    pub fn module(&self) -> ModuleId {
        match *self {
            Self::Ack { module, .. }
            | Self::SetAck { module, .. }
            | Self::Param { module, .. }
            | Self::Motion { module, .. } => module,
        }
    }

    /// The frame with the long acknowledge form (`[cmd][0x64]`).
    pub fn to_frame(&self) -> CanFrame {
        self.to_frame_in(AckForm::Long)
    }

    /// The frame, reset/home/halt acknowledges in the given form.
    pub fn to_frame_in(&self, form: AckForm) -> CanFrame {
        let mut d = Vec::with_capacity(8);
        match *self {
            Self::Ack { command, .. } => {
                d.push(command.code());
                if form == AckForm::Long {
                    d.push(ACK_OK);
                }
            }
            Self::SetAck { param, .. } => d.extend([cmd::SET_PARAM, param as u8, ACK_OK]),
            Self::Param { value, .. } => {
                d.extend([cmd::GET_PARAM, value.id() as u8]);
                value.put(&mut d);
            }
            Self::Motion {
                mode,
                position,
                state,
                dio,
                ..
            } => {
                d.extend([cmd::MOTION, mode as u8]);
                d.extend(position.to_le_bytes());
                d.extend([state.bits(), dio]);
            }
        }
        standard_frame(self.module().reply_id(), &d)
    }

    pub fn from_frame(frame: &CanFrame) -> Result<Self, CodecError> {
        Self::decode(frame).map(|(reply, _)| reply)
    }

    /// The reply and the form it came in. At least the bytes that carry meaning must be there
    /// (the echoed command, and parameter or mode; a GET reply's value; a motion reply's position,
    /// short state and dio); more are accepted, and an acknowledge's status byte is reported in
    /// the form, not judged (the start-up reads back what it wrote).
    pub fn decode(frame: &CanFrame) -> Result<(Self, ReplyForm), CodecError> {
        let (id, d) = standard_data(frame)?;
        let module = match IdRole::of(id) {
            Some(IdRole::Reply(m)) => m,
            _ => return Err(CodecError::UnexpectedId { id: u32::from(id) }),
        };
        let command = d[0];
        let form = |kind: ReplyKind, status: Option<u8>| ReplyForm {
            kind,
            dlc: d.len() as u8,
            status,
        };
        match command {
            cmd::RESET | cmd::HOME | cmd::HALT => {
                let command = match command {
                    cmd::RESET => AckedCommand::Reset,
                    cmd::HOME => AckedCommand::Home,
                    _ => AckedCommand::Halt,
                };
                Ok((
                    Self::Ack { module, command },
                    form(ReplyKind::Ack(command), d.get(1).copied()),
                ))
            }
            cmd::SET_PARAM => {
                at_least(id, command, d, 2)?;
                let param = param_id(id, d[1])?;
                Ok((
                    Self::SetAck { module, param },
                    form(ReplyKind::SetAck(param), d.get(2).copied()),
                ))
            }
            cmd::GET_PARAM => {
                at_least(id, command, d, 2)?;
                let p = param_id(id, d[1])?;
                at_least(id, command, d, 2 + p.value_len())?;
                Ok((
                    Self::Param {
                        module,
                        value: ParamValue::take(p, &d[2..]),
                    },
                    form(ReplyKind::Param(p), None),
                ))
            }
            cmd::MOTION => {
                at_least(id, command, d, 8)?;
                let mode = motion_mode(id, d[1])?;
                Ok((
                    Self::Motion {
                        module,
                        mode,
                        position: f32::from_le_bytes([d[2], d[3], d[4], d[5]]),
                        state: ShortState::from_bits_retain(d[6]),
                        dio: d[7],
                    },
                    form(ReplyKind::Motion(mode), None),
                ))
            }
            _ => Err(CodecError::UnknownCommand { id, command }),
        }
    }

    /// Decodes a frame that must come from `expected`.
    pub fn from_frame_of(frame: &CanFrame, expected: ModuleId) -> Result<Self, CodecError> {
        let reply = Self::from_frame(frame)?;
        if reply.module() != expected {
            return Err(CodecError::UnexpectedModule {
                expected: expected.get(),
                got: reply.module().get(),
            });
        }
        Ok(reply)
    }
}

fn standard_frame(id: u16, data: &[u8]) -> CanFrame {
    // Ids come from a validated ModuleId or a constant, payloads are at most 8 bytes: both constructors hold.
    CanFrame::standard(id, data).unwrap_or_else(|e| unreachable!("protocol frame {id:03X}: {e}"))
}

/// The id and (non-empty) payload of a standard data frame.
fn standard_data(frame: &CanFrame) -> Result<(u16, &[u8]), CodecError> {
    use crate::frame::CanId;
    match (frame.kind(), frame.id()) {
        (FrameKind::Data, CanId::Standard(id)) if frame.data().is_empty() => {
            Err(CodecError::EmptyFrame { id })
        }
        (FrameKind::Data, CanId::Standard(id)) => Ok((id, frame.data())),
        (FrameKind::Data, CanId::Extended(id)) => Err(CodecError::ExtendedId { id }),
        (kind, id) => Err(CodecError::NotDataFrame { id: id.raw(), kind }),
    }
}

fn dlc_error(id: u16, command: u8, d: &[u8], expected: usize) -> CodecError {
    CodecError::WrongDlc {
        id,
        command,
        dlc: d.len() as u8,
        expected: expected as u8,
    }
}

fn check_dlc(id: u16, command: u8, d: &[u8], expected: usize) -> Result<(), CodecError> {
    if d.len() == expected {
        Ok(())
    } else {
        Err(dlc_error(id, command, d, expected))
    }
}

fn at_least(id: u16, command: u8, d: &[u8], min: usize) -> Result<(), CodecError> {
    if d.len() >= min {
        Ok(())
    } else {
        Err(CodecError::TooShort {
            id,
            command,
            dlc: d.len() as u8,
            min: min as u8,
        })
    }
}

fn param_id(id: u16, b: u8) -> Result<ParamId, CodecError> {
    ParamId::from_u8(b).ok_or(CodecError::UnknownParameter { id, param: b })
}

fn motion_mode(id: u16, b: u8) -> Result<MotionMode, CodecError> {
    MotionMode::from_u8(b).ok_or(CodecError::UnknownMotionMode { id, mode: b })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    fn m(id: u8) -> ModuleId {
        ModuleId::new(id).unwrap()
    }

    /// Parses candump frame text (`0E3#0845920A06C0`).
    fn f(text: &str) -> CanFrame {
        crate::candump::parse_frame(text).unwrap()
    }

    // --- every byte example of docs/arm-io-can.md ---

    #[test]
    fn spec_simple_commands() {
        assert_eq!(Request::Reset(m(3)).to_frame(), f("0E3#00"));
        assert_eq!(Request::Home(m(3)).to_frame(), f("0E3#01"));
        assert_eq!(Request::Halt(m(3)).to_frame(), f("0E3#02"));
        assert_eq!(Request::HaltAll.to_frame(), f("100#02"));
        assert_eq!(Request::WatchdogRefresh.to_frame(), f("100#07"));
        assert_eq!(
            Request::from_frame(&f("0E3#00")).unwrap(),
            Request::Reset(m(3))
        );
        assert_eq!(
            Request::from_frame(&f("0E3#01")).unwrap(),
            Request::Home(m(3))
        );
        assert_eq!(
            Request::from_frame(&f("0E3#02")).unwrap(),
            Request::Halt(m(3))
        );
        assert_eq!(Request::from_frame(&f("100#02")).unwrap(), Request::HaltAll);
        assert_eq!(
            Request::from_frame(&f("100#07")).unwrap(),
            Request::WatchdogRefresh
        );
    }

    #[test]
    fn spec_set_min_position() {
        let frame = f("0E3#0845920A06C0");
        let Request::SetParam(module, ParamValue::MinPosition(v)) =
            Request::from_frame(&frame).unwrap()
        else {
            panic!("not a SET MIN_POS")
        };
        assert_eq!(module, m(3));
        assert!((f64::from(v) - (-2.0944)).abs() < 1e-4, "{v}");
        // −120° is exactly that f32.
        let set = Request::SetParam(m(3), ParamValue::MinPosition((-120f64).to_radians() as f32));
        assert_eq!(set.to_frame(), frame);
    }

    #[test]
    fn spec_get_actual_position() {
        let get = f("0C3#0A3C");
        assert_eq!(
            Request::from_frame(&get).unwrap(),
            Request::GetParam(m(3), ParamId::ActualPosition)
        );
        assert_eq!(
            Request::GetParam(m(3), ParamId::ActualPosition).to_frame(),
            get
        );
        let reply = Reply::from_frame(&f("0A3#0A3C21B0B23E")).unwrap();
        let Reply::Param {
            module,
            value: ParamValue::ActualPosition(p),
        } = reply
        else {
            panic!("{reply:?}")
        };
        assert_eq!(module, m(3));
        assert!((p - 0.349).abs() < 1e-6, "{p}");
        assert_eq!(reply.to_frame(), f("0A3#0A3C21B0B23E"));
    }

    #[test]
    fn spec_step_motion_and_reply() {
        let cmd = f("0E3#0B10CDCCCC3D6600");
        let req = Request::from_frame(&cmd).unwrap();
        assert_eq!(
            req,
            Request::Motion(
                m(3),
                Motion::Step {
                    position: 0.1,
                    time_ms: 102
                }
            )
        );
        assert_eq!(
            Request::Motion(m(3), Motion::step(0.1, 0.102).unwrap()).to_frame(),
            cmd
        );
        let reply = Reply::from_frame(&f("0A3#0B10000000001000")).unwrap();
        assert_eq!(
            reply,
            Reply::Motion {
                module: m(3),
                mode: MotionMode::Step,
                position: 0.0,
                state: ShortState::MOVING,
                dio: 0
            }
        );
        assert_eq!(reply.to_frame(), f("0A3#0B10000000001000"));
    }

    /// The bits as the references define them (docs/arm-io-can.md#reference-table): thesis
    /// driver `powercube_defines.h` lines 116–123 (short state), 227–257 (state word), 323
    /// (watchdog); pcio `pcio.h` lines 175–182 and 93–120; RobWork `PCubeProtocol.hpp` 69–76.
    #[test]
    fn spec_short_state_and_state_word_bits() {
        assert_eq!(ShortState::ERROR.bits(), 0x01);
        assert_eq!(ShortState::REFERENCE_SWITCH.bits(), 0x02);
        assert_eq!(ShortState::LIMIT_SWITCH_1.bits(), 0x04);
        assert_eq!(ShortState::LIMIT_SWITCH_2.bits(), 0x08);
        assert_eq!(ShortState::MOVING.bits(), 0x10);
        assert_eq!(ShortState::RAMP_END.bits(), 0x20);
        assert_eq!(ShortState::STEP_IN_PROGRESS.bits(), 0x40);
        assert_eq!(ShortState::BUFFER_FULL.bits(), 0x80);
        let all = [
            (StateWord::ERROR, 0x1),
            (StateWord::HOMED, 0x2),
            (StateWord::HALTED, 0x4),
            (StateWord::POWER_FAULT, 0x8),
            (StateWord::FOLLOWING_ERROR, 0x10),
            (StateWord::COMMUNICATION_ERROR, 0x20),
            (StateWord::BRAKE_ACTIVE, 0x200),
            (StateWord::MOVING, 0x800),
            (StateWord::VOLTAGE_ERROR, 0x40000),
            (StateWord::FET_TEMPERATURE, 0x80000),
            (StateWord::MOTOR_TEMPERATURE, 0x100000),
            (StateWord::SHORT_CIRCUIT, 0x200000),
            (StateWord::I2T, 0x800000),
            (StateWord::BEYOND_HARD_LIMIT, 0x2000000),
            (StateWord::BEYOND_SOFT_LIMIT, 0x4000000),
        ];
        for (flag, bits) in all {
            assert_eq!(flag.bits(), bits, "{flag:?}");
        }
        assert_eq!(ConfigWord::WATCHDOG_ENABLE.bits(), 0x1000000);
    }

    /// The parameter ids as the references define them (docs/arm-io-can.md#reference-table):
    /// libm5api `ProtocolCommands.h` lines 160–207, thesis driver `powercube_defines.h` lines
    /// 168–212, RobWork `PCubeProtocol.hpp` lines 123–163, pcio `pcio.h` lines 145–161.
    #[test]
    fn spec_parameter_numbers() {
        let numbers = [
            (ParamId::Serial, 0x1A),
            (ParamId::Firmware, 0x1D),
            (ParamId::State, 0x27),
            (ParamId::Config, 0x39),
            (ParamId::ActualPosition, 0x3C),
            (ParamId::ActualVelocity, 0x41),
            (ParamId::MinPosition, 0x45),
            (ParamId::MaxPosition, 0x46),
            (ParamId::MaxVelocity, 0x48),
            (ParamId::MaxAcceleration, 0x4A),
            (ParamId::PositionStateDio, 0x62),
        ];
        for (p, n) in numbers {
            assert_eq!(p as u8, n);
            assert_eq!(ParamId::from_u8(n), Some(p));
        }
    }

    #[test]
    fn serial_numbers_of_the_thesis_arms() {
        let left = Reply::Param {
            module: m(1),
            value: ParamValue::Serial(41261),
        };
        assert_eq!(left.to_frame(), f("0A1#0A1A2DA10000"));
        let right = Reply::Param {
            module: m(1),
            value: ParamValue::Serial(41253),
        };
        assert_eq!(Reply::from_frame(&f("0A1#0A1A25A10000")).unwrap(), right);
    }

    // --- round trips for every frame kind ---

    fn all_values() -> Vec<ParamValue> {
        vec![
            ParamValue::Serial(41261),
            ParamValue::Firmware(0x3518),
            ParamValue::State(
                StateWord::HOMED
                    | StateWord::BRAKE_ACTIVE
                    | StateWord::from_bits_retain(0x8000_0000),
            ),
            ParamValue::Config(ConfigWord::WATCHDOG_ENABLE | ConfigWord::from_bits_retain(0x41)),
            ParamValue::ActualPosition(-0.25),
            ParamValue::ActualVelocity(0.349),
            ParamValue::MinPosition(-2.0944),
            ParamValue::MaxPosition(2.0944),
            ParamValue::MaxVelocity(0.349),
            ParamValue::MaxAcceleration(1.5),
            ParamValue::PositionStateDio {
                position: 1.25,
                state: ShortState::MOVING | ShortState::RAMP_END,
                dio: 0x81,
            },
        ]
    }

    #[test]
    fn requests_round_trip() {
        let mut reqs = vec![
            Request::Reset(m(1)),
            Request::Home(m(31)),
            Request::Halt(m(7)),
            Request::HaltAll,
            Request::WatchdogRefresh,
            Request::Motion(
                m(2),
                Motion::Step {
                    position: -1.5,
                    time_ms: 110,
                },
            ),
            Request::Motion(m(2), Motion::Velocity { velocity: -0.349 }),
            Request::Motion(m(2), Motion::Ramp { position: 0.75 }),
        ];
        reqs.extend(ParamId::ALL.map(|p| Request::GetParam(m(4), p)));
        reqs.extend(all_values().into_iter().map(|v| Request::SetParam(m(5), v)));
        for r in reqs {
            let frame = r.to_frame();
            assert_eq!(Request::from_frame(&frame).unwrap(), r, "{frame}");
            // A request is never mistaken for a reply.
            assert!(Reply::from_frame(&frame).is_err(), "{frame}");
        }
    }

    #[test]
    fn replies_round_trip() {
        let mut replies = vec![
            Reply::Ack {
                module: m(1),
                command: AckedCommand::Reset,
            },
            Reply::Ack {
                module: m(2),
                command: AckedCommand::Home,
            },
            Reply::Ack {
                module: m(3),
                command: AckedCommand::Halt,
            },
        ];
        for mode in [MotionMode::Ramp, MotionMode::Step, MotionMode::Velocity] {
            replies.push(Reply::Motion {
                module: m(6),
                mode,
                position: 0.5,
                state: ShortState::MOVING | ShortState::ERROR,
                dio: 3,
            });
        }
        replies.extend(ParamId::ALL.map(|param| Reply::SetAck {
            module: m(4),
            param,
        }));
        replies.extend(all_values().into_iter().map(|value| Reply::Param {
            module: m(7),
            value,
        }));
        for r in replies {
            let frame = r.to_frame();
            assert_eq!(Reply::from_frame(&frame).unwrap(), r, "{frame}");
            assert!(Request::from_frame(&frame).is_err(), "{frame}");
        }
    }

    #[test]
    fn set_payload_sizes_follow_the_value_type() {
        assert_eq!(
            Request::SetParam(m(1), ParamValue::Firmware(1))
                .to_frame()
                .dlc(),
            4
        );
        assert_eq!(
            Request::SetParam(m(1), ParamValue::Config(ConfigWord::empty()))
                .to_frame()
                .dlc(),
            6
        );
        assert_eq!(
            Request::SetParam(m(1), ParamValue::MaxVelocity(1.0))
                .to_frame()
                .dlc(),
            6
        );
    }

    // --- malformed frames ---

    #[test]
    fn malformed_frames_are_rejected_with_typed_errors() {
        assert!(matches!(
            Request::from_frame(&f("0E3#")),
            Err(CodecError::EmptyFrame { id: 0x0E3 })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#0001")),
            Err(CodecError::WrongDlc {
                id: 0x0E3,
                command: 0,
                dlc: 2,
                expected: 1
            })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#0B10CDCCCC3D66")),
            Err(CodecError::WrongDlc {
                dlc: 7,
                expected: 8,
                ..
            })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#0B")),
            Err(CodecError::WrongDlc { dlc: 1, .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#08")),
            Err(CodecError::WrongDlc { dlc: 1, .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#0845920A06")),
            Err(CodecError::WrongDlc {
                dlc: 5,
                expected: 6,
                ..
            })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#55")),
            Err(CodecError::UnknownCommand { command: 0x55, .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("100#00")),
            Err(CodecError::UnknownCommand { command: 0, .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("0C3#0B3C")),
            Err(CodecError::UnknownCommand { .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("0C3#0A77")),
            Err(CodecError::UnknownParameter { param: 0x77, .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E3#0B12000000000000")),
            Err(CodecError::UnknownMotionMode { mode: 0x12, .. })
        ));
        assert!(matches!(
            Request::from_frame(&f("0E0#00")),
            Err(CodecError::UnexpectedId { id: 0x0E0 })
        ));
        assert!(matches!(
            Request::from_frame(&f("123#00")),
            Err(CodecError::UnexpectedId { id: 0x123 })
        ));
        assert!(matches!(
            Request::from_frame(&f("0A3#0064")),
            Err(CodecError::UnexpectedId { id: 0x0A3 })
        ));
        let ext = CanFrame::new(CanId::Extended(0x0E3), &[0]).unwrap();
        assert!(matches!(
            Request::from_frame(&ext),
            Err(CodecError::ExtendedId { id: 0x0E3 })
        ));
        assert!(matches!(
            Reply::from_frame(&ext),
            Err(CodecError::ExtendedId { .. })
        ));
        let rtr = CanFrame::remote(CanId::Standard(0x0A3), 8).unwrap();
        assert!(matches!(
            Reply::from_frame(&rtr),
            Err(CodecError::NotDataFrame {
                kind: FrameKind::Remote,
                ..
            })
        ));

        // Shorter than the bytes that carry meaning.
        assert!(matches!(
            Reply::from_frame(&f("0A3#0B100000000010")),
            Err(CodecError::TooShort { dlc: 7, min: 8, .. })
        ));
        assert!(matches!(
            Reply::from_frame(&f("0A3#0A3C21B0B2")),
            Err(CodecError::TooShort { dlc: 5, min: 6, .. })
        ));
        assert!(matches!(
            Reply::from_frame(&f("0A3#0A")),
            Err(CodecError::TooShort { dlc: 1, min: 2, .. })
        ));
        assert!(matches!(
            Reply::from_frame(&f("0A3#08")),
            Err(CodecError::TooShort { dlc: 1, min: 2, .. })
        ));
        // An echoed parameter or mode arm-io does not know.
        assert!(matches!(
            Reply::from_frame(&f("0A3#0877")),
            Err(CodecError::UnknownParameter { param: 0x77, .. })
        ));
        assert!(matches!(
            Reply::from_frame(&f("0A3#99")),
            Err(CodecError::UnknownCommand { command: 0x99, .. })
        ));
        assert!(matches!(
            Reply::from_frame(&f("0E3#0064")),
            Err(CodecError::UnexpectedId { id: 0x0E3 })
        ));
        assert!(matches!(
            Reply::from_frame_of(&f("0A4#0064"), m(3)),
            Err(CodecError::UnexpectedModule {
                expected: 3,
                got: 4
            })
        ));
        assert!(Reply::from_frame_of(&f("0A3#0064"), m(3)).is_ok());
    }

    /// The acknowledge and reply forms the four public drivers accept (docs/arm-io-can.md#replies;
    /// lines at the commits of docs/arm-io-can.md#reference-table):
    ///
    /// - golems/pcio-sns `pcio.c` (647a9b4), `pcio_group_msg_recv`: a reply matches when
    ///   `msg.len >= 2` with command and parameter echoed (lines 540–542), or when `1 == msg.len`
    ///   with the command echoed for the "special no param id commands" (lines 543–545: reset and
    ///   halt pass parameter -1, lines 821 and 829); a value needs `msg.len - 2 >= bits/8` (line
    ///   546); the short state is read `if msg.len >= 7` (line 559); a SET's status byte is read
    ///   into `ret` and not checked (`pcio_group_setd`, line 751, whose comment says it should be).
    /// - fevb/dumbo_hardware_interface `powerarm.c` (5127831): a reset acknowledge is taken by
    ///   the replying module alone (`pa_reset_L`, lines 677–678), a halt's by byte 0 (`pa_halt`,
    ///   line 1672), a SET of a limit by `[08][par][0x64]` (lines 716–720); its
    ///   `powercube_commands.c`, `pc_listen_for_response`, takes the next frame and returns the
    ///   module id from the CAN id, with no DLC or content check.
    /// - ipa320/schunk_modular_robotics `schunk_libm5api/src/Device/ProtocolDevice.cpp`,
    ///   `CProtocolDevice::readChar` … `readUnsignedLong`: a GET reply is taken when its id is
    ///   `MSGID_ACK + iModuleId` (`ProtocolCommands.h` line 57), byte 0 the command and byte 1
    ///   the parameter; the value is read from bytes 2.. with no DLC check.
    /// - RobWork `PCubeProtocol.hpp` (skyellen/robwork-mirror af0cbd5): a SET is "3-6 Byte"
    ///   (line 33), a motion reply "[0x0b][motionId][position][state][dio]" (line 53).
    #[test]
    fn replies_are_decoded_as_tolerantly_as_the_references_read_them() {
        let ok = |text: &str| Reply::decode(&f(text)).unwrap_or_else(|e| panic!("{text}: {e}"));
        // pcio: `1 == msg.len`, command echoed.
        for (text, command) in [
            ("0A3#00", AckedCommand::Reset),
            ("0A3#01", AckedCommand::Home),
            ("0A3#02", AckedCommand::Halt),
        ] {
            let (reply, form) = ok(text);
            assert_eq!(
                reply,
                Reply::Ack {
                    module: m(3),
                    command
                }
            );
            assert_eq!((form.dlc, form.status), (1, None), "{text}");
        }
        // libm5api and the thesis driver: byte 0 only; the status byte is reported, not judged.
        for (text, status) in [("0A3#0064", 0x64), ("0A3#0065", 0x65)] {
            let (reply, form) = ok(text);
            assert_eq!(
                reply,
                Reply::Ack {
                    module: m(3),
                    command: AckedCommand::Reset
                }
            );
            assert_eq!((form.dlc, form.status), (2, Some(status)), "{text}");
        }
        // SET: parameter echoed, status byte or not (pcio reads it unchecked).
        for (text, dlc, status) in [
            ("0A3#0845", 2, None),
            ("0A3#084564", 3, Some(0x64)),
            ("0A3#084565", 3, Some(0x65)),
        ] {
            let (reply, form) = ok(text);
            assert_eq!(
                reply,
                Reply::SetAck {
                    module: m(3),
                    param: ParamId::MinPosition
                }
            );
            assert_eq!((form.dlc, form.status), (dlc, status), "{text}");
        }
        // GET: at least the value's bytes (pcio: `msg.len - 2 >= bits/8`); more are ignored.
        let (reply, form) = ok("0A3#0A1D18250000");
        assert_eq!(
            reply,
            Reply::Param {
                module: m(3),
                value: ParamValue::Firmware(0x2518)
            }
        );
        assert_eq!(form.dlc, 6);
        assert_eq!(form.to_string(), "GET 0x1D reply of 6 bytes");
        assert_eq!(ok("0A3#00").1.to_string(), "reset acknowledge of 1 byte");
        assert_eq!(
            ok("0A3#084564").1.to_string(),
            "SET 0x45 acknowledge of 3 bytes, status byte 0x64"
        );
    }

    /// Tolerance stops at who answers and what: a reply is only ever taken for the module and
    /// the command it echoes (pcio `pcio.c` matches `PCIO_CANID_MODID(msg.id)` against the
    /// module, lines 537 and 548–549, and `msg.data[0]`/`msg.data[1]` against the request, lines
    /// 540–545; `pcio.h` line 86 takes the module from the id; libm5api skips a frame with
    /// another id, command or parameter, "wrong command ID", "wrong parameter ID").
    #[test]
    fn replies_of_the_wrong_module_or_command_are_refused() {
        // Another module's reply.
        assert!(matches!(
            Reply::from_frame_of(&f("0A4#00"), m(3)),
            Err(CodecError::UnexpectedModule {
                expected: 3,
                got: 4
            })
        ));
        // A request id is no reply, even with an acknowledge's bytes.
        assert!(matches!(
            Reply::from_frame(&f("0E3#00")),
            Err(CodecError::UnexpectedId { id: 0x0E3 })
        ));
        // The echoed command decides what the reply answers: a halt's acknowledge is no reset's.
        let (halt, _) = Reply::decode(&f("0A3#0264")).unwrap();
        assert_ne!(
            halt,
            Reply::Ack {
                module: m(3),
                command: AckedCommand::Reset
            }
        );
        // A SET acknowledge names its parameter; a GET reply its parameter.
        let (set, _) = Reply::decode(&f("0A3#084664")).unwrap();
        assert_eq!(
            set,
            Reply::SetAck {
                module: m(3),
                param: ParamId::MaxPosition
            }
        );
        assert!(matches!(
            Reply::from_frame(&f("0A3#0B12000000000000")),
            Err(CodecError::UnknownMotionMode { mode: 0x12, .. })
        ));
    }

    #[test]
    fn module_ids_and_id_roles() {
        assert!(ModuleId::new(0).is_err());
        assert!(ModuleId::new(32).is_err());
        assert_eq!(IdRole::of(0x0E3), Some(IdRole::Command(m(3))));
        assert_eq!(IdRole::of(0x0C7), Some(IdRole::Get(m(7))));
        assert_eq!(IdRole::of(0x0BF), Some(IdRole::Reply(m(31))));
        assert_eq!(IdRole::of(0x100), Some(IdRole::Broadcast));
        assert_eq!(IdRole::of(0x0A0), None);
        assert_eq!(IdRole::of(0x7FF), None);
    }

    #[test]
    fn step_time_is_validated_and_rounded() {
        assert_eq!(
            Motion::step(0.0, 0.11).unwrap(),
            Motion::Step {
                position: 0.0,
                time_ms: 110
            }
        );
        assert!(Motion::step(0.0, 70.0).is_err());
        assert!(Motion::step(0.0, -0.01).is_err());
        assert!(Motion::step(f64::NAN, 0.1).is_err());
    }
}
