//! Test only: the Rust that lcmgen generates for `crates/lcmgen/tests/fixtures/*.lcm`, compiled
//! with every warning denied (the generated code must compile warning-free).

#![deny(warnings)]
#![forbid(unsafe_code)]

pub use lcm_codec::{DecodeError, EncodeError, Message};

include!(concat!(env!("OUT_DIR"), "/lcmtypes.rs"));
