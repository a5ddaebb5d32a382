//! The dualarm stack's LCM message types, generated from `lcmtypes/*.lcm` at build time by
//! `lcmgen` (`build.rs`).
//!
//! Every type of package `dualarm` is in module [`dualarm`]: `dualarm.ee_state_t` is
//! [`dualarm::EeState`], with the fields of the `.lcm` file and its constants as associated
//! constants (`dualarm::ArmStatus::FLAG_WATCHDOG`). Encoding and decoding come from
//! [`Message`]:
//!
//! ```
//! use lcmtypes::Message;
//! use lcmtypes::dualarm::ArmCommand;
//!
//! let cmd = ArmCommand { num_joints: 2, velocity: vec![0.1, -0.2], ..Default::default() };
//! let bytes = cmd.encode()?;
//! assert_eq!(&bytes[..8], &ArmCommand::FINGERPRINT.to_be_bytes());
//! assert_eq!(ArmCommand::decode(&bytes)?, cmd);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **Length fields are not derived.** `num_joints` above must equal `velocity.len()`: a
//! mismatch (also in the inner `Vec`s of `jacobian[6][num_joints]`) makes `encode` fail with
//! [`EncodeError::LengthMismatch`]. Decoding never panics and checks every count against the
//! remaining input before allocating.
//!
//! The generated types are byte-compatible with lcm-gen 1.3.1's C, Java and Python code
//! (checked by this crate's tests against the real lcm-gen).
//!
//! [`header`] reads the fields every stack message starts with (`utime`, `stack_id`, and in
//! the seq-carrying types `instance` and `seq`) from raw bytes, without decoding the rest;
//! [`legacy`] names the messages of the older message sets (before stack ids, before link
//! clearance), which no current type decodes.

#![forbid(unsafe_code)]

pub use lcm_codec::{DecodeError, EncodeError, Message};

include!(concat!(env!("OUT_DIR"), "/lcmtypes.rs"));

/// The header of the stack's messages, read from raw bytes (docs/lcm.md#message-conventions).
///
/// Every top-level type of package `dualarm` starts with `int64_t utime; int64_t stack_id;`,
/// so after the 8-byte fingerprint the stack id is always at bytes 16..24: a receiver drops
/// another stack's message before decoding it. The seq-carrying types go on with
/// `int64_t instance; int64_t seq;` (bytes 24..32 and 32..40).
pub mod header {
    use std::ops::Range;

    use crate::Message;
    use crate::dualarm::*;

    /// Bytes of the stack id in every stack message.
    pub const STACK_ID: Range<usize> = 16..24;
    /// Bytes of the publisher's instance in a seq-carrying message.
    pub const INSTANCE: Range<usize> = 24..32;
    /// Bytes of the seq in a seq-carrying message.
    pub const SEQ: Range<usize> = 32..40;

    /// The stack id meaning "every stack on this bus": obeyed in a STACK_CONTROL stop only.
    pub const EVERY_STACK: i64 = 0;

    /// Fingerprints of the top-level types: each carries `stack_id` at [`STACK_ID`].
    pub const STACK_TYPES: [u64; 10] = [
        ArmStatus::FINGERPRINT,
        ArmCommand::FINGERPRINT,
        EeState::FINGERPRINT,
        EeVelocityCommand::FINGERPRINT,
        PlannerStatus::FINGERPRINT,
        ResolutionStatus::FINGERPRINT,
        StackControl::FINGERPRINT,
        ModuleStatus::FINGERPRINT,
        LaunchStatus::FINGERPRINT,
        LaunchConfig::FINGERPRINT,
    ];

    /// Fingerprints of the types that carry `instance` and `seq` after the stack id.
    pub const SEQ_TYPES: [u64; 6] = [
        ArmStatus::FINGERPRINT,
        ArmCommand::FINGERPRINT,
        EeState::FINGERPRINT,
        EeVelocityCommand::FINGERPRINT,
        PlannerStatus::FINGERPRINT,
        ResolutionStatus::FINGERPRINT,
    ];

    fn i64_at(data: &[u8], at: Range<usize>) -> Option<i64> {
        Some(i64::from_be_bytes(data.get(at)?.try_into().ok()?))
    }

    /// The fingerprint, if there are 8 bytes.
    pub fn fingerprint(data: &[u8]) -> Option<u64> {
        lcm_codec::peek_fingerprint(data)
    }

    /// The stack id of a message of any stack type; `None` for data too short to hold one.
    /// (The fingerprint is not checked: a raw subscriber may carry its own layout.)
    pub fn stack_id(data: &[u8]) -> Option<i64> {
        i64_at(data, STACK_ID)
    }

    fn seq_type(data: &[u8]) -> bool {
        fingerprint(data).is_some_and(|f| SEQ_TYPES.contains(&f))
    }

    /// The publisher's instance of a seq-carrying message; `None` for other types or short data.
    pub fn instance(data: &[u8]) -> Option<i64> {
        if !seq_type(data) {
            return None;
        }
        i64_at(data, INSTANCE)
    }

    /// The seq of a seq-carrying message; `None` for other types or short data.
    pub fn seq(data: &[u8]) -> Option<i64> {
        if !seq_type(data) {
            return None;
        }
        i64_at(data, SEQ)
    }

    /// Writes `stack_id` into an encoded message of a stack type (false: not one, unchanged).
    pub fn set_stack_id(data: &mut [u8], stack_id: i64) -> bool {
        let stack_type = fingerprint(data).is_some_and(|f| STACK_TYPES.contains(&f));
        match data.get_mut(STACK_ID) {
            Some(b) if stack_type => {
                b.copy_from_slice(&stack_id.to_be_bytes());
                true
            }
            _ => false,
        }
    }
}

/// The older message sets: before stack ids (`lcmtypes/legacy/*.lcm`), RESOLUTION_STATUS
/// before link clearance (`lcmtypes/legacy/before-clearance/*.lcm`) and LAUNCH_CONFIG before
/// its host (`lcmtypes/legacy/before-hosts/*.lcm`): fingerprints only.
pub mod legacy {
    include!(concat!(env!("OUT_DIR"), "/legacy.rs"));

    /// What the tools say of such a message in a log.
    pub const NOTE: &str = "recorded with an older message format (before stack ids, before link clearance, or before hosts)";
    /// What they say of one heard on the bus.
    pub const LIVE_NOTE: &str = "of an older message format (before stack ids, before link clearance, or before hosts): an older \
         dualarm publishes on this bus";

    /// The type name of the previous message set with this fingerprint.
    pub fn older_type(fingerprint: u64) -> Option<&'static str> {
        OLDER_FORMAT
            .iter()
            .find(|(f, _)| *f == fingerprint)
            .map(|(_, name)| *name)
    }

    /// The type name of a message of the previous message set (`dualarm.arm_status_t`), from
    /// its fingerprint; `None` for anything else (current types included).
    pub fn older_format(data: &[u8]) -> Option<&'static str> {
        older_type(lcm_codec::peek_fingerprint(data)?)
    }
}
