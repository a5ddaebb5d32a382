//! The `dualarm` command.
//!
//! Layout: one module per subcommand; `main.rs` only parses the command line.
//! [`demo`] checks an installation: every message type over LCM and back.

pub mod demo;
