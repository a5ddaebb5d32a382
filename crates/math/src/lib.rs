//! Pure math of the dualarm stack: DH kinematics, NF-PPC planner, damped least-squares joint
//! resolution.
//!
//! # Layout
//! One module per concern, all pure (no I/O, no clocks) and allocation-free in their hot paths:
//! - [`kinematics`]: Craig (modified) DH chains, one-pass forward kinematics and analytic
//!   geometric Jacobian, fixed-size (`DhChain<N>`) and runtime-sized (`DynChain`).
//! - [`nfppc`]: the navigation-function / prescribed-performance planner (`docs/nfppc.md`) and its
//!   task-space RK4 simulator.
//! - [`resolution`]: joint velocities from end-effector velocities: damped least squares with
//!   joint position and velocity limits, one common speed scale for all arms of a planner.
//! - [`distance`]: the links as capsules on the joint frames, the smallest distance of every
//!   configured link–link and link–obstacle pair, witness points and distance Jacobians.
//! - [`clearance`]: joint resolution kept clear: link-distance (and tool-box) velocity dampers as
//!   inequalities on the joint velocities, solved with the task, the limits and the common scale.
//! - [`qp`]: the small dense QP solver (dual active set) the constrained resolution uses.
//! - [`finite`]: norms without overflow and saturation, for values that are published.

pub mod clearance;
pub mod distance;
pub mod finite;
pub mod kinematics;
pub mod nfppc;
pub mod qp;
pub mod resolution;
