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

#![forbid(unsafe_code)]

pub use lcm_codec::{DecodeError, EncodeError, Message};

include!(concat!(env!("OUT_DIR"), "/lcmtypes.rs"));
