//! The trait every dualarm process implements.

use std::os::fd::RawFd;
use std::time::Instant;

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use serde::de::DeserializeOwned;

use crate::{Context, Tick};

/// Where and when a message arrived.
#[derive(Debug, Clone)]
pub struct Meta {
    pub channel: String,
    /// Monotonic time of dispatch (for staleness checks; control uses message time).
    pub received: Instant,
}

/// A dualarm process: `configure` → `new` → `start` → (`on_message` | `on_tick` | `on_fd` |
/// hooks)* → `stop`.
///
/// Errors returned from any hook are fatal: the runtime publishes Faulted, calls `stop`,
/// and exits 1. A module that must stay alive in a fault (a hardware driver waiting for an
/// explicit reset) uses [`Context::latch_fault`] instead.
pub trait Module: Sized + 'static {
    /// The module's own RON config file.
    type Config: DeserializeOwned;
    /// Module-specific command-line flags (use [`crate::NoArgs`] for none).
    type Args: clap::Args;
    /// Everything resolved from the config and the files it names; what `new` gets.
    type Setup;
    /// The module's inputs, built by the subscriptions it registers.
    type Msg: 'static;

    /// Default instance name (`--name` overrides), e.g. "kinematics".
    const KIND: &'static str;
    /// One line for `--help`.
    const ABOUT: &'static str;

    /// Loads the files the config names (through `files`, so each is read once) and
    /// validates everything. Used by `--check-config` and before `new`.
    fn configure(
        config: Self::Config,
        args: &Self::Args,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Self::Setup, ConfigError>;

    /// Parses and subscribes; no device I/O.
    fn new(setup: Self::Setup, ctx: &mut Context<Self::Msg>) -> anyhow::Result<Self>;

    /// Opens devices and reaches the state in which the module can run.
    fn start(&mut self, _ctx: &mut Context<Self::Msg>) -> anyhow::Result<()> {
        Ok(())
    }

    fn on_message(
        &mut self,
        ctx: &mut Context<Self::Msg>,
        msg: Self::Msg,
        meta: &Meta,
    ) -> anyhow::Result<()>;

    fn on_tick(&mut self, _ctx: &mut Context<Self::Msg>, _tick: &Tick) -> anyhow::Result<()> {
        Ok(())
    }

    /// A registered extra fd (e.g. a CAN socket) is readable.
    fn on_fd(&mut self, _ctx: &mut Context<Self::Msg>, _fd: RawFd) -> anyhow::Result<()> {
        Ok(())
    }

    /// STACK_CONTROL hold (the context's `is_held()` is already true).
    fn on_hold(&mut self, _ctx: &mut Context<Self::Msg>) -> anyhow::Result<()> {
        Ok(())
    }

    /// STACK_CONTROL resume (the context's `is_held()` is already false).
    fn on_resume(&mut self, _ctx: &mut Context<Self::Msg>) -> anyhow::Result<()> {
        Ok(())
    }

    /// STACK_CONTROL reset: start over (new run, cleared latched fault if the module agrees).
    fn on_reset(&mut self, ctx: &mut Context<Self::Msg>, _reason: &str) -> anyhow::Result<()> {
        ctx.clear_fault();
        Ok(())
    }

    /// Leaves a safe state (zero velocity, hold). Must be idempotent.
    fn stop(&mut self, ctx: &mut Context<Self::Msg>) -> anyhow::Result<()>;
}
