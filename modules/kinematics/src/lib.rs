//! The dualarm kinematics module: forward kinematics and Jacobians of every arm of a robot
//! description.
//!
//! Layout: [`fk`] is the `dualarm-kinematics fk` command (tool position of one arm at given
//! joint angles), its arguments and its logic; [`Error`] is this crate's error. The binary
//! (`src/main.rs`) only parses the command line and reports errors. The math lives in
//! `dualarm_math::kinematics`, the robot files in `dualarm_config::robot`.

pub mod fk;

use dualarm_config::ConfigError;
use dualarm_math::kinematics::KinematicsError;

/// What can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("unknown arm `{name}` in robot `{robot}`; known arms: {}", known.join(", "))]
    UnknownArm {
        name: String,
        robot: String,
        known: Vec<String>,
    },
    #[error("arm `{arm}` has {expected} joints, got {got} joint values")]
    JointCount {
        arm: String,
        expected: usize,
        got: usize,
    },
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("joint value {index} is not a finite number: {value}")]
    NonFiniteJoint { index: usize, value: f64 },
}
