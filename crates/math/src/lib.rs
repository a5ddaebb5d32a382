//! Pure math of the dualarm stack: DH kinematics, NF-PPC planner, damped least-squares joint resolution
//!
//! # Layout
//! One module per concern, all pure (no I/O, no clocks) and allocation-free in their hot paths:
//! - [`nfppc`]: the navigation-function / prescribed-performance planner (spec `nfppc.md`) and its
//!   task-space RK4 simulator.

pub mod nfppc;
