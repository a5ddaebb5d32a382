//! Every generated Rust type (lcmtypes and the fixtures), behind type-erased functions.

use std::fmt::Debug;

// The runtime through lcmtypes' re-export, as users reach it.
use lcmtypes::{DecodeError, Message};

/// A decoded message's re-encoding and `Debug` text.
pub type Decoded = (Vec<u8>, String);

pub struct Entry {
    pub type_name: &'static str,
    pub fingerprint: u64,
    pub min_body_size: usize,
    /// Decode a whole message; on success, its re-encoding and its `Debug` text.
    pub roundtrip: fn(&[u8]) -> Result<Decoded, DecodeError>,
    /// Decode only: whether it succeeded.
    pub decode: fn(&[u8]) -> bool,
    /// Decode only: the error, if any.
    pub decode_error: fn(&[u8]) -> Option<DecodeError>,
    /// `Default::default()` encoded.
    pub default_encoded: fn() -> Vec<u8>,
    /// `Default::default()`'s `encoded_body_size()`.
    pub default_body_size: fn() -> usize,
}

fn roundtrip<T: Message + Debug>(bytes: &[u8]) -> Result<Decoded, DecodeError> {
    let msg = T::decode(bytes)?;
    let again = match msg.encode() {
        Ok(b) => b,
        // A decoded string may hold a NUL (the runtime checks only the terminator); such a
        // message cannot be encoded again. Reported as an empty re-encoding.
        Err(lcmtypes::EncodeError::NulInString { .. }) => Vec::new(),
        Err(e) => panic!("{}: a decoded message failed to encode: {e}", T::TYPE_NAME),
    };
    Ok((again, format!("{msg:?}")))
}

fn entry<T: Message + Debug + Default>() -> Entry {
    Entry {
        type_name: T::TYPE_NAME,
        fingerprint: T::FINGERPRINT,
        min_body_size: T::MIN_BODY_SIZE,
        roundtrip: roundtrip::<T>,
        decode: |b| T::decode(b).is_ok(),
        decode_error: |b| T::decode(b).err(),
        default_encoded: || T::default().encode().expect("defaults are consistent"),
        default_body_size: || T::default().encoded_body_size(),
    }
}

macro_rules! entries {
    ($($t:ty),* $(,)?) => { vec![$(entry::<$t>()),*] };
}

pub fn all() -> Vec<Entry> {
    use lcmgen_fixtures as fx_crate;
    use lcmtypes::dualarm as d;
    entries![
        d::ArmCommand,
        d::ArmStatus,
        d::ConfigFile,
        d::EeArmState,
        d::EeState,
        d::EeVelocityCommand,
        d::LaunchConfig,
        d::LaunchStatus,
        d::ModuleStatus,
        d::PlannerStatus,
        d::ProcessStatus,
        d::ResolutionArm,
        d::ResolutionStatus,
        d::StackControl,
        fx_crate::fx::Arrays,
        fx_crate::fx::Commented,
        fx_crate::fx::Constants,
        fx_crate::fx::Empty,
        fx_crate::fx::HoldsEmpty,
        fx_crate::fx::ChainA,
        fx_crate::fx::ChainB,
        fx_crate::fx::ChainC,
        fx_crate::fx::TwinA,
        fx_crate::fx::TwinB,
        fx_crate::fx::LeafA,
        fx_crate::fx::LeafB,
        fx_crate::fx::Keywords,
        fx_crate::fx::Lengths,
        fx_crate::fx::Point,
        fx_crate::fx::Inner,
        fx_crate::fx::Outer,
        fx_crate::Loose,
        fx_crate::fx::Primitives,
        fx_crate::fx::sub::Vec3,
        fx_crate::fx::sub::Frame,
    ]
}
