//! `dualarm-kinematics fk`: the tool position of one arm at given joint angles, printed as
//! `x y z` in metres (world frame, 6 decimals).

use std::path::PathBuf;

use dualarm_config::{Robot, load_robot};

use crate::Error;

/// Arguments of `fk`.
#[derive(Debug, Clone, clap::Args)]
pub struct FkArgs {
    /// Robot description (RON), e.g. config/robots/thesis-sim.ron
    #[arg(long, value_name = "FILE")]
    pub robot: PathBuf,
    /// Arm name from the robot description, e.g. left_arm
    #[arg(long, value_name = "NAME")]
    pub arm: String,
    #[command(flatten)]
    pub joints: JointValues,
}

/// Joint angles, one per joint, in degrees or radians (exactly one of the two).
#[derive(Debug, Clone, clap::Args)]
#[group(required = true, multiple = false)]
pub struct JointValues {
    /// Joint angles in degrees (negative values allowed: --joints-deg 90 -45 ...)
    #[arg(long, value_name = "DEG", num_args = 1.., allow_negative_numbers = true)]
    pub joints_deg: Option<Vec<f64>>,
    /// Joint angles in radians
    #[arg(long, value_name = "RAD", num_args = 1.., allow_negative_numbers = true)]
    pub joints: Option<Vec<f64>>,
}

impl JointValues {
    /// The joint angles in radians.
    pub fn radians(&self) -> Vec<f64> {
        match (&self.joints_deg, &self.joints) {
            (Some(deg), _) => deg.iter().map(|d| d.to_radians()).collect(),
            (None, Some(rad)) => rad.clone(),
            // clap's group makes exactly one present.
            (None, None) => Vec::new(),
        }
    }
}

/// Tool position (m, world frame) of arm `arm` of `robot` at joint angles `q` (rad).
pub fn tool_position(robot: &Robot, arm: &str, q: &[f64]) -> Result<[f64; 3], Error> {
    let found = robot.arm(arm).ok_or_else(|| Error::UnknownArm {
        name: arm.to_string(),
        robot: robot.name().to_string(),
        known: robot.arm_names().iter().map(|s| s.to_string()).collect(),
    })?;
    if let Some((index, &value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::NonFiniteJoint {
            index: index + 1,
            value,
        });
    }
    let expected = found.joint_count();
    if q.len() != expected {
        return Err(Error::JointCount {
            arm: arm.to_string(),
            expected,
            got: q.len(),
        });
    }
    let pose = found.chain().fk(q)?;
    let p = pose.translation.vector;
    Ok([p.x, p.y, p.z])
}

/// `x y z` with 6 decimals; values that round to zero print as `0.000000`, not `-0.000000`.
pub fn format_position(p: [f64; 3]) -> String {
    let show = |v: f64| {
        let v = if v.abs() < 5e-7 { 0.0 } else { v };
        format!("{v:.6}")
    };
    format!("{} {} {}", show(p[0]), show(p[1]), show(p[2]))
}

/// Runs `fk`: loads the robot file and returns the line to print.
pub fn run(args: &FkArgs) -> Result<String, Error> {
    let (robot, _) = load_robot(&args.robot)?;
    let p = tool_position(&robot, &args.arm, &args.joints.radians())?;
    Ok(format_position(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formatting_has_six_decimals_and_no_negative_zero() {
        assert_eq!(
            format_position([0.0945694, -0.5728251, -1e-17]),
            "0.094569 -0.572825 0.000000"
        );
        assert_eq!(
            format_position([-4e-7, 1.0, -6e-7]),
            "0.000000 1.000000 -0.000001"
        );
    }

    #[test]
    fn degrees_and_radians() {
        let deg = JointValues {
            joints_deg: Some(vec![180.0, -90.0]),
            joints: None,
        };
        assert_eq!(
            deg.radians(),
            vec![std::f64::consts::PI, -std::f64::consts::FRAC_PI_2]
        );
        let rad = JointValues {
            joints_deg: None,
            joints: Some(vec![1.0, -2.0]),
        };
        assert_eq!(rad.radians(), vec![1.0, -2.0]);
    }
}
