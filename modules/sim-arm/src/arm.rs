//! One simulated arm as pure logic: joint positions, the robot description's limits, and the
//! checks a command must pass. No LCM, no clock: the module passes the step length in.

use crate::config::ArmSetup;

pub use module_kit::arm_command::CommandError;

/// What the last step did to the arm.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepLimits {
    /// A commanded speed was clamped to its limit.
    pub velocity_limited: bool,
    /// A joint was stopped at a position limit.
    pub position_limited: bool,
    /// Bit j: joint j was clamped (either way).
    pub limited_joints: u32,
}

/// The joint state of one arm and its limits.
#[derive(Debug, Clone)]
pub struct ArmModel {
    setup: ArmSetup,
    /// rad.
    position: Vec<f64>,
    /// rad/s, applied during the last step (after the limits).
    velocity: Vec<f64>,
    limits: StepLimits,
}

impl ArmModel {
    /// At the scenario's initial joints, standing.
    pub fn new(setup: ArmSetup) -> Self {
        let n = setup.initial_q.len();
        ArmModel {
            position: setup.initial_q.clone(),
            velocity: vec![0.0; n],
            limits: StepLimits::default(),
            setup,
        }
    }

    pub fn name(&self) -> &str {
        &self.setup.name
    }

    pub fn setup(&self) -> &ArmSetup {
        &self.setup
    }

    pub fn joint_count(&self) -> usize {
        self.position.len()
    }

    pub fn position(&self) -> &[f64] {
        &self.position
    }

    pub fn velocity(&self) -> &[f64] {
        &self.velocity
    }

    pub fn limits(&self) -> StepLimits {
        self.limits
    }

    /// Back to the initial joints, standing.
    pub fn reset(&mut self) {
        self.position.copy_from_slice(&self.setup.initial_q);
        self.stand();
    }

    /// A step without motion: zero velocity, nothing limited.
    pub fn stand(&mut self) {
        self.velocity.fill(0.0);
        self.limits = StepLimits::default();
    }

    /// Checks a command's arm name and values (before any seq logic).
    pub fn check_command(&self, arm_name: &str, velocity: &[f64]) -> Result<(), CommandError> {
        let actuated = &self.setup.actuated;
        module_kit::arm_command::check(
            &self.setup.name,
            self.joint_count(),
            |j| actuated[j],
            arm_name,
            velocity,
        )
    }

    /// Integrates `command` (checked, rad/s) for `dt` seconds: each speed clamped to its
    /// limit, each position stopped at its limit; `velocity()` then reports what was
    /// actually applied.
    pub fn step(&mut self, command: &[f64], dt: f64) {
        debug_assert_eq!(command.len(), self.joint_count());
        let s = &self.setup;
        let mut limits = StepLimits::default();
        for (j, &commanded) in command.iter().enumerate() {
            if !s.actuated[j] {
                self.velocity[j] = 0.0;
                continue;
            }
            let vmax = s.velocity_max[j];
            let mut v = commanded;
            if v.abs() > vmax {
                v = vmax.copysign(v);
                limits.velocity_limited = true;
                limits.limited_joints |= 1 << j;
            }
            let q = self.position[j];
            let next = q + v * dt;
            let stopped = next.clamp(s.position_min[j], s.position_max[j]);
            if stopped != next {
                // What the joint really did this step: up to the limit, then stop.
                v = if dt > 0.0 { (stopped - q) / dt } else { 0.0 };
                limits.position_limited = true;
                limits.limited_joints |= 1 << j;
            }
            self.position[j] = stopped;
            self.velocity[j] = v;
        }
        self.limits = limits;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> ArmModel {
        ArmModel::new(ArmSetup {
            name: "a".into(),
            status_channel: "A_STATUS".into(),
            command_channel: "A_COMMAND".into(),
            initial_q: vec![0.0, 0.5, 0.0],
            position_min: vec![-1.0, -1.0, -1.0],
            position_max: vec![1.0, 1.0, 1.0],
            velocity_max: vec![2.0, 2.0, 2.0],
            actuated: vec![true, true, false],
        })
    }

    #[test]
    fn unlimited_step_is_exact() {
        let mut a = arm();
        a.step(&[0.25, -0.5, 0.0], 0.5);
        assert_eq!(a.position(), &[0.125, 0.25, 0.0]);
        assert_eq!(a.velocity(), &[0.25, -0.5, 0.0]);
        assert_eq!(a.limits(), StepLimits::default());
    }

    #[test]
    fn speed_clamp_then_position_stop() {
        let mut a = arm();
        // Joint 1: 3 rad/s → 2 rad/s; joint 2: 2 rad/s from 0.5 for 0.5 s would reach 1.5.
        a.step(&[3.0, 2.0, 0.0], 0.5);
        assert_eq!(a.position(), &[1.0, 1.0, 0.0]);
        assert_eq!(
            a.velocity(),
            &[2.0, 1.0, 0.0],
            "joint 2 covered 0.5 rad in 0.5 s"
        );
        assert_eq!(
            a.limits(),
            StepLimits {
                velocity_limited: true,
                position_limited: true,
                limited_joints: 0b011,
            }
        );
        // At the limit: further out stays put, back in moves.
        a.step(&[1.0, -1.0, 0.0], 0.5);
        assert_eq!(a.position(), &[1.0, 0.5, 0.0]);
        assert_eq!(a.velocity(), &[0.0, -1.0, 0.0]);
        assert_eq!(a.limits().limited_joints, 0b001);
        assert!(!a.limits().velocity_limited);
    }

    #[test]
    fn commands_are_checked() {
        let a = arm();
        assert!(a.check_command("a", &[1.0, 1.0, 0.0]).is_ok());
        assert!(matches!(
            a.check_command("b", &[0.0; 3]),
            Err(CommandError::WrongArm { .. })
        ));
        assert!(matches!(
            a.check_command("a", &[0.0; 2]),
            Err(CommandError::JointCount {
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(matches!(
            a.check_command("a", &[0.0, f64::INFINITY, 0.0]),
            Err(CommandError::NonFinite { joint: 2, .. })
        ));
        assert!(matches!(
            a.check_command("a", &[0.0, 0.0, 0.1]),
            Err(CommandError::BrakedJointMoved { joint: 3, .. })
        ));
        assert!(
            a.check_command("a", &[0.0, 0.0, -0.0]).is_ok(),
            "-0 is zero"
        );
    }

    #[test]
    fn reset_returns_to_the_initial_joints() {
        let mut a = arm();
        a.step(&[1.0, 1.0, 0.0], 0.1);
        a.reset();
        assert_eq!(a.position(), &[0.0, 0.5, 0.0]);
        assert_eq!(a.velocity(), &[0.0; 3]);
    }
}
