//! The tools that only decode the stack's messages, live or logged: no module code, nothing
//! under `modules/` in the dependency tree (the rule that keeps the launcher free of arm
//! control code puts them beside it, not with the offline tools that run the modules).
//!
//! Layout: [`dynamic`] decodes any stack message by fingerprint into named fields (the schema
//! built from the `.lcm` sources that `build.rs` embeds); [`spy`] is `dualarm spy` (lcm-spy
//! with the stack's types, or `--check`, a headless decode report); [`demo`] is `dualarm demo`
//! (every message type over LCM and back, an installation check); [`topic`] is `dualarm
//! list`, `echo` and `hz` (the live bus in the habits of `ros2 topic`), over [`tree`] (a
//! decoded message as a tree: text, JSON, `--field` selection, the field paths export names
//! its columns from), [`flags`] (the names of flag bits, from the `.lcm` constants) and [`rate`] (hz's statistics, time passed in).

pub mod demo;
pub mod dynamic;
pub mod flags;
pub mod rate;
pub mod spy;
pub mod topic;
pub mod tree;
