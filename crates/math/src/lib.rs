//! Pure math of the dualarm stack: DH kinematics, NF-PPC planner, damped least-squares joint
//! resolution.
//!
//! # Layout
//! One module per concern, all pure (no I/O, no clocks) and allocation-free in their hot paths:
//! - [`kinematics`]: Craig (modified) DH chains, one-pass forward kinematics and analytic
//!   geometric Jacobian, fixed-size (`DhChain<N>`) and runtime-sized (`DynChain`).
//! - [`nfppc`]: the navigation-function / prescribed-performance planner (spec `nfppc.md`) and its
//!   task-space RK4 simulator.

pub mod kinematics;
pub mod nfppc;
