//! The crate's one error type.

use std::io;
use std::time::Duration;

use crate::driver::Fault;
use crate::frame::FrameKind;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    // --- frames ---
    #[error("CAN id {0:#X} out of range")]
    IdOutOfRange(u32),
    #[error("CAN payload of {0} bytes exceeds 8")]
    PayloadTooLong(usize),

    // --- protocol codec ---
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
    #[error("frame {id:03X}: acknowledge byte {byte:#04X}, expected 0x64")]
    BadAck { id: u16, byte: u8 },
    #[error("reply from module {got}, expected module {expected}")]
    UnexpectedModule { expected: u8, got: u8 },
    #[error("value out of range: {0}")]
    ValueOutOfRange(String),

    // --- candump ---
    #[error("bad frame text {text:?}: {reason}")]
    FrameText { text: String, reason: String },
    #[error("candump line {line}: {reason}")]
    Candump { line: usize, reason: String },

    // --- buses ---
    #[error("transmit queue full")]
    TxQueueFull,
    #[error("transmit queue still full after {attempts} attempts over {waited:?}")]
    TxBudgetExhausted { attempts: u32, waited: Duration },
    #[error("CAN bus is off")]
    BusOff,
    #[error("cannot transmit this frame: {0}")]
    Untransmittable(String),
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: io::Error,
    },

    // --- driver ---
    #[error("invalid arm-io configuration: {0}")]
    Config(String),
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

impl Error {
    pub(crate) fn io(context: impl Into<String>, source: io::Error) -> Self {
        Self::Io {
            context: context.into(),
            source,
        }
    }
}
