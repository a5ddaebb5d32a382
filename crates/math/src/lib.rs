//! Pure math of the dualarm stack: DH kinematics, NF-PPC planner, damped least-squares joint resolution

pub mod resolution;
