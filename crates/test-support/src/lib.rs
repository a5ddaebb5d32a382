//! Helpers shared by the workspace's test suites; a dev-dependency only, never in a binary.
//!
//! Layout: [`alloc`] is the counting global allocator behind the "allocates nothing per
//! call" tests (math, kinematics, joint resolution) and the decoders' allocation bound
//! (lcmtypes' fuzz test); [`cli`] runs a module binary's `--check-config` and checks a
//! refusal the way the module contract words it (exit 2, nothing on stdout, the parts on
//! stderr).

pub mod alloc;
pub mod cli;
