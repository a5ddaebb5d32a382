//! arm-io: the Schunk PowerCube protocol of the LWA3 arms, a small [`CanBus`] trait with a SocketCAN
//! and an in-memory implementation, a simulated module chain, candump logs, the driver core, and the
//! `dualarm-arm-io` process that runs it once per control period (the hardware swap-in for sim-arm).
//!
//! **Words.** In this crate a *module* is always a PowerCube module, the protocol's own term: one
//! joint's drive on the CAN bus, with its module id 1..31 ([`ModuleId`], [`sim::ModuleSpec`], a
//! joint's `module` in the config). The dualarm process is *arm-io* or *the process* (its module-kit
//! side is [`process`]); only module-kit's own names (`Module`, MODULE_STATUS) keep the stack's
//! meaning of the word.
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
//!   pure logic over a [`CanBus`] with the time passed in, so the process runs it from a `poll()` loop on
//!   [`CanBus::raw_fd`] and tests run it in simulated time.
//! - [`config`]: arm-io's config file (CAN wiring of the arms, approach, lockstep retries) and
//!   the validated [`config::Setup`] built from it, the scenario and the command line.
//! - [`approach`]: the approach move to the scenario's initial joints (pure planning) and its
//!   confirmation on the terminal, read without blocking the process's loop.
//! - [`process`]: [`ArmIo`], the `dualarm-arm-io` process on module-kit: the arm endpoint of
//!   module-kit over the CAN side ([`process`]'s `arms`), its start-up, approach and run as phases of
//!   the one poll loop; lockstep on the simulated chain or real time on SocketCAN or the simulated
//!   chain, faults, reset, `--candump`.
//! - [`probe`]: `dualarm-arm-io probe`, the bring-up probe: GETs only (nothing is written,
//!   nothing moves) of every module of every arm, a table and warnings, on the same config
//!   loader, codec, buses and simulated chain as the process.
//!
//! Errors: one type per area, typed variants, converted at the boundaries: [`FrameError`]
//! (building frames), [`CodecError`] (the protocol), [`candump::CandumpError`], [`BusError`],
//! [`DriverError`] with [`ArmConfigError`] (a driver configuration), [`SimError`] (the simulated
//! chain); the process reports them through `anyhow`.
//!
//! Units are SI throughout (rad, rad/s, rad/s², s); times are [`std::time::Duration`]s on a monotonic clock
//! whose origin the caller picks.

pub mod approach;
pub mod bus;
pub mod candump;
pub mod config;
pub mod driver;
pub mod frame;
pub mod probe;
pub mod process;
pub mod protocol;
pub mod sim;

pub use bus::{Backoff, BusError, BusState, CanBus};
pub use candump::CandumpError;
pub use driver::{
    ArmConfig, ArmConfigError, ArmDriver, CommandScheme, CycleReport, DriverError, DriverState,
    Fault, FaultKind, JointConfig,
};
pub use frame::{BusErrorEvent, CanFrame, CanId, FrameError};
pub use process::ArmIo;
pub use protocol::CodecError;
pub use protocol::{ModuleId, Reply, Request};
pub use sim::SimError;
