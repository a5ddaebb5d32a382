//! arm-io: the Schunk PowerCube protocol of the LWA3 arms, a small [`CanBus`] trait with a SocketCAN
//! and an in-memory implementation, a simulated module chain, candump logs, the driver core, and the
//! `dualarm-arm-io` module that runs it once per control period (the hardware swap-in for sim-arm).
//!
//! # Layout
//!
//! - [`frame`]: [`CanFrame`] (classic CAN 2.0: data, remote, SocketCAN error reports) and the decoded
//!   controller events ([`BusErrorEvent`], [`BusState`]). Everything else speaks this type; only
//!   [`bus::socketcan`] converts to the `socketcan` crate's.
//! - [`protocol`]: the codec, pure functions from typed [`Request`]s/[`Reply`]s to frames and back, with
//!   typed parameters, short-state and state-word flags, and typed errors for malformed frames.
//! - [`candump`]: `candump -l` log lines, read and written (fixtures, recorded traffic, traces).
//! - [`bus`]: the [`CanBus`] trait (send once, receive with a timeout, raw fd, bus state), transmit
//!   back-off ([`bus::send_with_backoff`]); [`bus::memory`] is the deterministic in-memory bus with
//!   injectable transmit-full and bus-off; [`bus::socketcan`] (cargo feature `socketcan`, on by default)
//!   the Linux one; [`bus::logging`] writes any bus's traffic to a candump log (`--candump`).
//! - [`sim`]: simulated PowerCube modules answering on any [`CanBus`], stepped in simulated time or served
//!   in real time, with injectable faults; [`sim::SimRig`] steps a driver and a chain together.
//! - [`driver`]: [`ArmDriver`], the start-up sequence, the per-cycle step, fault handling and reset, as
//!   pure logic over a [`CanBus`] with the time passed in, so the module runs it from a `poll()` loop on
//!   [`CanBus::raw_fd`] and tests run it in simulated time.
//! - [`config`]: the module's config file (CAN wiring of the arms, approach, lockstep retries) and
//!   the validated [`config::Setup`] built from it, the scenario and the command line.
//! - [`approach`]: the approach move to the scenario's initial joints (pure planning) and its
//!   confirmation on the terminal.
//! - [`module`]: [`ArmIo`], the `dualarm-arm-io` process on module-kit: lockstep on the simulated
//!   chain or real time on SocketCAN or the simulated chain, faults, reset, `--candump`.
//!
//! Units are SI throughout (rad, rad/s, rad/s², s); times are [`std::time::Duration`]s on a monotonic clock
//! whose origin the caller picks.

pub mod approach;
pub mod bus;
pub mod candump;
pub mod config;
pub mod driver;
mod error;
pub mod frame;
pub mod module;
pub mod protocol;
pub mod sim;

pub use bus::{Backoff, BusState, CanBus};
pub use driver::{
    ArmConfig, ArmDriver, CommandScheme, CycleReport, DriverState, Fault, FaultKind, JointConfig,
};
pub use error::{Error, Result};
pub use frame::{BusErrorEvent, CanFrame, CanId};
pub use module::ArmIo;
pub use protocol::{ModuleId, Reply, Request};
