//! `dualarm launch` and the operator commands of the stack: the part of `dualarm` that runs
//! and operates a stack. It links no code that controls an arm: nothing under `modules/` is in
//! its dependency tree (`tests/no_module_code.rs`); the tools that run module code on a
//! recorded run are in `dualarm-offline`, those that only decode the bus in
//! `dualarm-bus-tools`, and the `dualarm` binary (`crates/cli`) is thin over the three.
//!
//! Layout: [`launch`] is `dualarm launch` (the launch file format and its validation, the
//! module config checks, spawning children, the supervisor loop); [`record`] is the
//! `--record` thread (every channel into an LCM event log, gap and decode checks); [`gaps`] is
//! the seq gap detector both the recorder and the launcher use; [`monitor`] collects what the
//! launcher hears on the bus ([`monitor::BusStats`]); [`summary`] turns that into the
//! end-of-run summary and the exit code (a pure function); [`console`] is the terminal
//! (prefixed child lines, the progress line, tracing); [`control`] is `dualarm
//! stop|hold|resume|reset`; [`status`] is `dualarm status`; [`bench`] is `dualarm bench` (the
//! pipeline benchmarks against bare relay graphs, each run a child `dualarm launch`, and the
//! soak, whose verdict and lines are the pure [`soak`]);
//! [`stack`] is the launch's stack identity (its stack id, the launch file's digest, other
//! stacks heard); [`paths`] has the lexical path helpers.

pub mod bench;
pub mod console;
pub mod control;
pub mod gaps;
pub mod launch;
pub mod monitor;
pub mod paths;
pub mod record;
pub mod soak;
pub mod stack;
pub mod status;
pub mod summary;

/// The exit codes of `dualarm launch` (stable: scripts and CI depend on them).
pub mod exit_codes {
    /// The run ended as asked: goal reached, time limit without a goal condition, every
    /// process exited 0. Also `--check` on a valid file.
    pub const SUCCESS: i32 = 0;
    /// A process failed: died (required, no restart left), not Running within its
    /// ready_timeout, could not start, faulted (`exit_when: Fault`), or did not stop
    /// cleanly at the end of an otherwise successful run.
    pub const FAILURE: i32 = 1;
    /// Invalid launch file or module config: nothing was started.
    pub const INVALID: i32 = 2;
    /// A time limit (`Duration`, `SimTime`) passed with `GoalReached` listed and not reached.
    pub const TIME_LIMIT: i32 = 3;
    /// Stopped by an operator (STACK_CONTROL stop, `dualarm stop`).
    pub const OPERATOR_STOP: i32 = 4;
    /// Another stack is live on the launch's URL or a routed one (its LAUNCH_STATUS or
    /// MODULE_STATUS heard with another stack id): nothing was started.
    pub const ANOTHER_STACK: i32 = 5;
    /// SIGINT (Ctrl-C); SIGTERM gives 143 and SIGHUP 129 (128 + the signal).
    pub const INTERRUPTED: i32 = 130;
}
