//! The dualarm module runtime: the one way a dualarm process runs.
//!
//! Layout: a process implements [`Module`] (`configure` → `new` → `start` → callbacks →
//! `stop`) and its `main` is `module_kit::run::<MyModule>()` (or [`run_with_tools`] when the
//! binary also has tool subcommands such as `fk`). The runtime ([`runtime`]) owns the
//! lifecycle: MODULE_STATUS Starting → Running → Stopping → Stopped, Faulted on an error;
//! STACK_CONTROL stop/hold/resume/reset; 1 Hz status plus on every change. The process
//! side ([`process`]) parses the contract's flags (`--config`, `--lcm-url`,
//! `--check-config`, `--name`), loads the config once ([`load_setup`]), blocks SIGINT and
//! SIGTERM into a signalfd before liblcm starts its thread, and runs one single-threaded
//! `ppoll()` loop over the LCM fd, the signal fd and any fd the module registers. The
//! [`Harness`] drives the same runtime on `memq://` with a [`ManualClock`] and an injected
//! shutdown, so module tests need no processes and no sleeps. [`timing`] has the
//! fixed-rate [`Ticker`] (overrun counting) and the [`Watchdog`] (monotonic, safety only);
//! [`bus`] routes chosen channels to LCM URLs of their own (`DUALARM_LCM_ROUTES`) so a
//! message wakes only the processes that listen to it; [`latency`] measures status → command round trips (sim-arm, the benchmark relay);
//! [`arm_endpoint`] is the arm drivers' side of the `<ARM>_STATUS`/`<ARM>_COMMAND` contract,
//! written once (sim-arm and arm-io are [`arm_endpoint::ArmDevice`]s behind it), with the
//! command checks of [`arm_command`]; [`arm_rig`] drives either driver on the harness, and
//! [`arm_contract`] is the contract's test suite that both drivers' tests run. [`identity`]
//! is who a process is on the bus (stack id, instance, host) and the rules that follow: every
//! subscription drops another stack's messages before decoding them (MODULE_STATUS counter
//! `foreign_stack`), STACK_CONTROL acts once per command id, and the context knows the live
//! instances of its stack. [`seq_window`] is the one rule for which seq and utime a consumer
//! accepts from each producer (the window, a producer's restart by its instance, the long gap).

pub mod arm_command;
pub mod arm_contract;
pub mod arm_endpoint;
pub mod arm_rig;
pub mod bus;
pub mod clock;
mod context;
mod harness;
pub mod identity;
pub mod latency;
mod module;
pub mod process;
mod runtime;
pub mod seq_window;
pub mod signals;
pub mod timing;

pub use clock::{Clock, ManualClock, MonotonicClock, MonotonicMicros, monotonic_utime, wall_utime};
pub use context::{Context, Counters, DEFAULT_QUEUE_CAPACITY};
pub use harness::{Collected, Harness};
pub use module::{Meta, Module};
pub use process::{
    CommonArgs, RunMode, init_tracing, load_setup, load_setup_from, run, run_with_tools,
};
pub use runtime::{Exit, Outcome, State};
pub use timing::{Tick, Ticker, TickerId, Watchdog, WatchdogState};

/// Default channel names of the stack (docs/architecture.md#processes-and-channels).
pub mod channels {
    pub const MODULE_STATUS: &str = "MODULE_STATUS";
    pub const STACK_CONTROL: &str = "STACK_CONTROL";
    pub const LAUNCH_STATUS: &str = "LAUNCH_STATUS";
    pub const LAUNCH_CONFIG: &str = "LAUNCH_CONFIG";
    pub const EE_STATE: &str = "EE_STATE";
    pub const EE_VELOCITY_COMMAND: &str = "EE_VELOCITY_COMMAND";
    pub const PLANNER_STATUS: &str = "PLANNER_STATUS";
    pub const RESOLUTION_STATUS: &str = "RESOLUTION_STATUS";

    /// The control plane: never routed away from the launch URL (bus::Routes refuses it),
    /// so operator commands and `dualarm status` reach every process there.
    pub const CONTROL: [&str; 4] = [MODULE_STATUS, STACK_CONTROL, LAUNCH_STATUS, LAUNCH_CONFIG];

    /// `<ARM>_STATUS` for an arm name from the robot description.
    pub fn arm_status(arm: &str) -> String {
        format!("{}_STATUS", arm.to_uppercase())
    }

    /// `<ARM>_COMMAND` for an arm name from the robot description.
    pub fn arm_command(arm: &str) -> String {
        format!("{}_COMMAND", arm.to_uppercase())
    }
}

/// No module-specific flags.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct NoArgs {}

/// No tool subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum NoTools {}

/// Errors of the runtime.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Lcm(#[from] lcm::Error),
    #[error(transparent)]
    Config(#[from] dualarm_config::ConfigError),
    #[error("{what}: {source}")]
    Io {
        what: &'static str,
        source: std::io::Error,
    },
}
