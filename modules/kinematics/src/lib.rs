//! dualarm kinematics module
