//! The arms of one planner as one run-time-sized resolution group.
//!
//! `dualarm_math::resolution` is const-generic over the joint count N (fixed-size matrices on
//! the stack, no allocation per call), but N is known only once the robot description is read.
//! [`Group`] is an enum with one variant per N = 1..=[`MAX_JOINTS`] (the kinematics module's
//! limit, which the robot files obey); [`Fixed`] holds the resolvers and the reused input and
//! result buffers of one N. Every arm of the group shares N (one [`resolve_group`] call gives
//! them one common scale): an arm with fewer joints than the largest is padded with braked
//! joints whose Jacobian columns are zero, so their output is exactly 0 and they change
//! nothing.
//!
//! With a [`ClearanceSpec`] the group also holds the robot's link geometry (every arm must
//! then have N joints) and computes every checked pair's distance from the joint positions of
//! each resolve; when enabled, the pairs within d_i (and the tool-box faces) become
//! constraints of [`ClearanceSolver`], which gives exactly [`resolve_group`]'s result when no
//! constraint is violated by it. Every buffer is sized at construction.

use dualarm_config::{ObstacleExclusion, Robot};
use dualarm_math::clearance::{
    ClearanceParams, ClearanceSolver, Constraint, ToolBox, pair_constraints_by_kind,
    tool_box_constraints,
};
use dualarm_math::distance::{Distances, LinkGeometry, WorldCapsule};
use dualarm_math::kinematics::MAX_JOINTS;
use dualarm_math::resolution::{
    self, ArmInput, ArmParams, ArmResolver, ArmResult, GroupReport, Posture, TaskRows,
    resolve_group,
};
use nalgebra::{SMatrix, SVector, Vector3, Vector6};

// One variant per joint count: extend `Group` (and `dispatch!`) if this changes.
const _: () = assert!(
    MAX_JOINTS == 8,
    "Group has one variant per N = 1..=MAX_JOINTS"
);
const _: () = assert!(MAX_JOINTS <= resolution::MAX_JOINTS);

/// One arm's resolution parameters in run-time-sized form (SI: rad, rad/s).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSpec {
    /// Joints of this arm (≤ the group's N).
    pub joints: usize,
    /// Bit j: joint j (0-based) is actuated.
    pub actuated: u32,
    pub q_min: Vec<f64>,
    pub q_max: Vec<f64>,
    pub qd_max: Vec<f64>,
    /// Null-space posture target (rad), when the scenario has a posture term.
    pub posture_target: Option<Vec<f64>>,
}

/// The group's parameters: shared settings and one [`ArmSpec`] per arm (robot order).
#[derive(Debug, Clone, PartialEq)]
pub struct GroupSpec {
    pub task: TaskRows,
    /// rad.
    pub position_margin: f64,
    /// s, the control period.
    pub dt: f64,
    pub sigma_threshold: f64,
    pub lambda_max: f64,
    /// 1/s; used for every arm with a `posture_target`.
    pub posture_gain: f64,
    pub arms: Vec<ArmSpec>,
    /// Link distances (and, when enabled, their constraints); `None`: none computed.
    pub clearance: Option<ClearanceSpec>,
}

/// The clearance part of a [`GroupSpec`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClearanceSpec {
    /// The constraints act (false: distances reported only).
    pub enabled: bool,
    /// The damper of the link–link pairs and the tool-box faces.
    pub params: ClearanceParams,
    /// The damper of the link–obstacle pairs.
    pub obstacle_params: ClearanceParams,
    /// The robot description's tool boxes are constraints too.
    pub tool_boxes: bool,
    /// Its links, link pairs and tool boxes are the geometry.
    pub robot: Robot,
    /// Fixed bodies every link is kept from (`Scenario::obstacle_capsules`), less
    /// `obstacle_exclusions` (`Robot::link_geometry_excluding`).
    pub obstacles: Vec<WorldCapsule>,
    pub obstacle_exclusions: Vec<ObstacleExclusion>,
}

/// A parameter the resolver refused, with the arm it belongs to.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GroupError {
    #[error("arm {arm}: {source}")]
    Arm {
        arm: usize,
        #[source]
        source: resolution::Error,
    },
    #[error("a group needs arms of 1 to {MAX_JOINTS} joints, got {0}")]
    JointCount(usize),
    #[error("a group needs at least one arm")]
    NoArms,
    #[error("link geometry: {0}")]
    Geometry(#[from] dualarm_math::distance::Error),
}

/// The clearance result of one resolve: everything is 1 / none without clearance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClearanceSummary {
    /// m, smallest distance of every pair and its index (`None`: no pair).
    pub closest: Option<(f64, usize)>,
    /// σ: the common factor of the constraints (1: none).
    pub scale: f64,
    /// Constraints binding at the solution.
    pub active: usize,
}

impl Default for ClearanceSummary {
    fn default() -> Self {
        Self {
            closest: None,
            scale: 1.0,
            active: 0,
        }
    }
}

/// What happened to one arm (everything of [`ArmResult`] but the joint velocities); the
/// default is nothing happened.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ArmSummary {
    pub sigma_min: f64,
    pub damping: f64,
    pub task_error: f64,
    pub saturated_joints: u32,
    pub position_limited_joints: u32,
    /// `dualarm_math::resolution::FLAG_*`.
    pub flags: u32,
    /// m, smallest distance of the pairs involving this arm and its pair index.
    pub closest: Option<(f64, usize)>,
}

/// Distances, constraints and the constrained solver of one N.
#[derive(Debug, Clone)]
struct Clearance<const N: usize> {
    enabled: bool,
    params: ClearanceParams,
    obstacle_params: ClearanceParams,
    /// m: the larger influence distance of the two kinds (the distances' Jacobian rows).
    influence: f64,
    geometry: LinkGeometry<N>,
    distances: Distances<N>,
    solver: ClearanceSolver<N>,
    constraints: Vec<Constraint<N>>,
    q: Vec<SVector<f64, N>>,
    tool_boxes: Vec<Option<ToolBox>>,
    /// Each arm's tool point (world, m) of the last input.
    tool_points: Vec<Vector3<f64>>,
    last: ClearanceSummary,
}

/// Joints padded onto a shorter arm: braked, with harmless finite limits.
const PAD_LIMIT: f64 = 1.0;

/// The group for one joint count N.
#[derive(Debug, Clone)]
pub struct Fixed<const N: usize> {
    arms: Vec<ArmResolver<N>>,
    inputs: Vec<ArmInput<N>>,
    results: Vec<ArmResult<N>>,
    joints: Vec<usize>,
    clearance: Option<Clearance<N>>,
}

fn padded<const N: usize>(values: &[f64], pad: f64) -> SVector<f64, N> {
    SVector::from_fn(|j, _| values.get(j).copied().unwrap_or(pad))
}

impl<const N: usize> Fixed<N> {
    fn new(spec: &GroupSpec) -> Result<Self, GroupError> {
        let mut arms = Vec::with_capacity(spec.arms.len());
        for (i, arm) in spec.arms.iter().enumerate() {
            let params = ArmParams::<N> {
                task: spec.task,
                actuated: arm.actuated,
                q_min: padded(&arm.q_min, -PAD_LIMIT),
                q_max: padded(&arm.q_max, PAD_LIMIT),
                qd_max: padded(&arm.qd_max, PAD_LIMIT),
                position_margin: spec.position_margin,
                dt: spec.dt,
                sigma_threshold: spec.sigma_threshold,
                lambda_max: spec.lambda_max,
                posture: arm.posture_target.as_ref().map(|t| Posture {
                    gain: spec.posture_gain,
                    target: padded(t, 0.0),
                }),
            };
            arms.push(
                ArmResolver::new(params).map_err(|source| GroupError::Arm { arm: i, source })?,
            );
        }
        let n = arms.len();
        let clearance = match &spec.clearance {
            None => None,
            Some(c) => {
                let geometry = c
                    .robot
                    .link_geometry_excluding::<N>(&c.obstacles, &c.obstacle_exclusions)?;
                let tool_boxes: Vec<Option<ToolBox>> = c
                    .robot
                    .arms()
                    .iter()
                    .map(|a| a.tool_box().copied().filter(|_| c.tool_boxes))
                    .collect();
                let capacity = geometry.pairs().len() + 6 * tool_boxes.iter().flatten().count();
                Some(Clearance {
                    enabled: c.enabled,
                    params: c.params,
                    obstacle_params: c.obstacle_params,
                    influence: c.params.influence.max(c.obstacle_params.influence),
                    distances: Distances::new(&geometry),
                    geometry,
                    solver: ClearanceSolver::new(n, capacity),
                    constraints: Vec::with_capacity(capacity),
                    q: vec![SVector::zeros(); n],
                    tool_boxes,
                    tool_points: vec![Vector3::zeros(); n],
                    last: ClearanceSummary::default(),
                })
            }
        };
        Ok(Fixed {
            arms,
            inputs: vec![
                ArmInput {
                    jacobian: SMatrix::zeros(),
                    q: SVector::zeros(),
                    velocity: Vector6::zeros(),
                };
                n
            ],
            results: vec![ArmResult::default(); n],
            joints: spec.arms.iter().map(|a| a.joints).collect(),
            clearance,
        })
    }

    /// Arm `arm`'s input. Rows and joint values beyond the arm's joint count (a malformed
    /// input the caller should have refused) are ignored; padded columns stay zero.
    fn set_input(
        &mut self,
        arm: usize,
        jacobian: &[Vec<f64>; 6],
        q: &[f64],
        tool_point: [f64; 3],
        velocity: [f64; 3],
    ) {
        let (Some(input), Some(&n)) = (self.inputs.get_mut(arm), self.joints.get(arm)) else {
            return;
        };
        if let Some(p) = self
            .clearance
            .as_mut()
            .and_then(|c| c.tool_points.get_mut(arm))
        {
            *p = Vector3::from(tool_point);
        }
        for (r, row) in jacobian.iter().enumerate() {
            for (c, &value) in row.iter().take(n).enumerate() {
                input.jacobian[(r, c)] = value;
            }
        }
        for (j, &value) in q.iter().take(n).enumerate() {
            input.q[j] = value;
        }
        input.velocity = Vector6::new(velocity[0], velocity[1], velocity[2], 0.0, 0.0, 0.0);
    }

    fn resolve(&mut self) -> Result<GroupReport, resolution::Error> {
        let Some(c) = self.clearance.as_mut() else {
            return resolve_group(&self.arms, &self.inputs, &mut self.results);
        };
        c.last = ClearanceSummary::default();
        for (q, input) in c.q.iter_mut().zip(&self.inputs) {
            *q = input.q;
        }
        let params = c.params;
        if c.distances.update(&c.geometry, &c.q, c.influence).is_err() {
            // Only a non-finite joint position, which the engine refuses before: zero.
            self.results.fill(ArmResult::default());
            return Ok(GroupReport {
                scale: 1.0,
                flags: resolution::FLAG_NON_FINITE,
            });
        }
        c.last.closest = c.distances.closest().map(|k| (k.distance, k.pair));
        c.constraints.clear();
        if !c.enabled {
            return resolve_group(&self.arms, &self.inputs, &mut self.results);
        }
        pair_constraints_by_kind(
            &c.distances,
            &params,
            &c.obstacle_params,
            &mut c.constraints,
        );
        for (arm, tool_box) in c.tool_boxes.iter().enumerate() {
            if let Some(b) = tool_box {
                tool_box_constraints(
                    arm,
                    b,
                    &c.tool_points[arm],
                    &self.inputs[arm].jacobian,
                    &params,
                    &mut c.constraints,
                );
            }
        }
        let report =
            c.solver
                .resolve(&self.arms, &self.inputs, &c.constraints, &mut self.results)?;
        c.last.scale = report.constraint_scale;
        c.last.active = c.solver.active_constraints().len();
        Ok(report.group)
    }

    fn clearance(&self) -> ClearanceSummary {
        self.clearance
            .as_ref()
            .map_or_else(Default::default, |c| c.last)
    }

    fn qdot(&self, arm: usize) -> &[f64] {
        match (self.results.get(arm), self.joints.get(arm)) {
            (Some(r), Some(&n)) => &r.qdot.as_slice()[..n],
            _ => &[],
        }
    }

    fn summary(&self, arm: usize) -> Option<ArmSummary> {
        let closest = self.clearance.as_ref().and_then(|c| {
            c.distances
                .closest_of_arm(arm)
                .map(|k| (k.distance, k.pair))
        });
        self.results.get(arm).map(|r| ArmSummary {
            closest,
            sigma_min: r.sigma_min,
            damping: r.damping,
            task_error: r.task_error,
            saturated_joints: r.saturated_joints,
            position_limited_joints: r.position_limited_joints,
            flags: r.flags,
        })
    }
}

/// The resolution group of a robot, for the N its longest arm needs.
#[derive(Debug, Clone)]
pub enum Group {
    J1(Fixed<1>),
    J2(Fixed<2>),
    J3(Fixed<3>),
    J4(Fixed<4>),
    J5(Fixed<5>),
    J6(Fixed<6>),
    J7(Fixed<7>),
    J8(Fixed<8>),
}

/// Runs `$body` with `$g` bound to the [`Fixed`] inside a [`Group`].
macro_rules! dispatch {
    ($group:expr, $g:ident => $body:expr) => {
        match $group {
            Group::J1($g) => $body,
            Group::J2($g) => $body,
            Group::J3($g) => $body,
            Group::J4($g) => $body,
            Group::J5($g) => $body,
            Group::J6($g) => $body,
            Group::J7($g) => $body,
            Group::J8($g) => $body,
        }
    };
}

impl Group {
    /// Validates every arm's parameters (the error names the arm and the parameter); with
    /// clearance, the robot's links and pairs are the geometry (every arm must have N joints).
    pub fn new(spec: &GroupSpec) -> Result<Group, GroupError> {
        let width = spec
            .arms
            .iter()
            .map(|a| a.joints)
            .max()
            .ok_or(GroupError::NoArms)?;
        if let Some(a) = spec.arms.iter().find(|a| a.joints == 0) {
            return Err(GroupError::JointCount(a.joints));
        }
        Ok(match width {
            1 => Group::J1(Fixed::new(spec)?),
            2 => Group::J2(Fixed::new(spec)?),
            3 => Group::J3(Fixed::new(spec)?),
            4 => Group::J4(Fixed::new(spec)?),
            5 => Group::J5(Fixed::new(spec)?),
            6 => Group::J6(Fixed::new(spec)?),
            7 => Group::J7(Fixed::new(spec)?),
            8 => Group::J8(Fixed::new(spec)?),
            n => return Err(GroupError::JointCount(n)),
        })
    }

    /// N: the joint count every arm is resolved with (the longest arm's).
    pub fn width(&self) -> usize {
        dispatch!(self, g => g.joints.iter().copied().max().unwrap_or(0))
    }

    pub fn arm_count(&self) -> usize {
        dispatch!(self, g => g.arms.len())
    }

    /// Sets arm `arm`'s input: its 6 × n world-frame Jacobian rows (vx vy vz wx wy wz), joint
    /// positions (rad), tool point (world, m; for its tool box) and requested linear velocity
    /// (m/s; only the task rows are used).
    pub fn set_input(
        &mut self,
        arm: usize,
        jacobian: &[Vec<f64>; 6],
        q: &[f64],
        tool_point: [f64; 3],
        velocity: [f64; 3],
    ) {
        dispatch!(self, g => g.set_input(arm, jacobian, q, tool_point, velocity))
    }

    /// Resolves every arm with one common scale ([`resolve_group`]); with clearance, the link
    /// distances first and, when enabled, [`ClearanceSolver::resolve`].
    pub fn resolve(&mut self) -> Result<GroupReport, resolution::Error> {
        dispatch!(self, g => g.resolve())
    }

    /// The clearance result of the last resolve (defaults without clearance).
    pub fn clearance(&self) -> ClearanceSummary {
        dispatch!(self, g => g.clearance())
    }

    /// Arm `arm`'s joint velocities (rad/s, its own joint count) from the last resolve.
    pub fn qdot(&self, arm: usize) -> &[f64] {
        dispatch!(self, g => g.qdot(arm))
    }

    /// Arm `arm`'s report from the last resolve.
    pub fn summary(&self, arm: usize) -> Option<ArmSummary> {
        dispatch!(self, g => g.summary(arm))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    fn arm(joints: usize, qd_max: f64) -> ArmSpec {
        ArmSpec {
            joints,
            actuated: (1 << joints) - 1,
            q_min: vec![-3.0; joints],
            q_max: vec![3.0; joints],
            qd_max: vec![qd_max; joints],
            posture_target: None,
        }
    }

    fn spec(arms: Vec<ArmSpec>) -> GroupSpec {
        GroupSpec {
            task: TaskRows::PlanarXy,
            position_margin: 0.01,
            dt: 0.01,
            sigma_threshold: 1e-3,
            lambda_max: 1e-3,
            posture_gain: 0.0,
            arms,
            clearance: None,
        }
    }

    fn rows(j: &[[f64; 3]; 2]) -> [Vec<f64>; 6] {
        let mut out: [Vec<f64>; 6] = Default::default();
        out[0] = j[0].to_vec();
        out[1] = j[1].to_vec();
        for r in &mut out[2..] {
            *r = vec![0.0; 3];
        }
        out
    }

    #[test]
    fn width_is_the_longest_arm_and_out_of_range_counts_are_refused() {
        let g = Group::new(&spec(vec![arm(2, 1.0), arm(3, 1.0)])).unwrap();
        assert_eq!((g.width(), g.arm_count()), (3, 2));
        assert!(matches!(Group::new(&spec(vec![])), Err(GroupError::NoArms)));
        assert!(matches!(
            Group::new(&spec(vec![arm(2, 1.0), arm(0, 1.0)])),
            Err(GroupError::JointCount(0))
        ));
        let mut nine = arm(2, 1.0);
        nine.joints = 9;
        assert!(matches!(
            Group::new(&spec(vec![nine])),
            Err(GroupError::JointCount(9))
        ));
        let mut bad = arm(2, 1.0);
        bad.qd_max[1] = 0.0;
        let e = Group::new(&spec(vec![arm(2, 1.0), bad])).unwrap_err();
        assert!(
            e.to_string().contains("arm 1") && e.to_string().contains("qd_max[1]"),
            "{e}"
        );
    }

    /// A 2-joint planar arm padded to 3 joints next to a 3-joint arm: its two joints give the
    /// exact inverse (scaled by the common factor), the padded third is exactly zero, and the
    /// 3-joint arm reaches its request scaled by the same factor.
    #[test]
    fn a_shorter_arm_is_padded_with_braked_joints() {
        let mut g = Group::new(&spec(vec![arm(2, 0.5), arm(3, 10.0)])).unwrap();
        let j2 = [[0.3, 0.1], [0.05, 0.4]];
        let mut short: [Vec<f64>; 6] = Default::default();
        short[0] = j2[0].to_vec();
        short[1] = j2[1].to_vec();
        for r in &mut short[2..] {
            *r = vec![0.0; 2];
        }
        let j3 = [[0.5, 0.2, 0.1], [0.1, 0.6, 0.3]];
        let u = [0.4, -0.3, 0.0];
        g.set_input(0, &short, &[0.1, 0.2], [0.0; 3], u);
        g.set_input(1, &rows(&j3), &[0.0; 3], [0.0; 3], u);
        let report = g.resolve().unwrap();

        let inverse = Matrix2::new(j2[0][0], j2[0][1], j2[1][0], j2[1][1])
            .try_inverse()
            .unwrap()
            * Vector2::new(u[0], u[1]);
        let expected_scale = (0.5 / inverse[0].abs()).min(0.5 / inverse[1].abs());
        assert!(expected_scale < 1.0);
        assert!((report.scale - expected_scale).abs() < 1e-12, "{report:?}");
        let q0 = g.qdot(0);
        assert_eq!(q0.len(), 2);
        for j in 0..2 {
            assert!((q0[j] - expected_scale * inverse[j]).abs() < 1e-12);
        }
        let q1 = g.qdot(1);
        for r in 0..2 {
            let achieved: f64 = (0..3).map(|c| j3[r][c] * q1[c]).sum();
            assert!((achieved - expected_scale * u[r]).abs() < 1e-12);
        }
        let Group::J3(fixed) = &g else {
            panic!("a group of 2 and 3 joints is resolved with N = 3")
        };
        assert_eq!(fixed.results[0].qdot[2].to_bits(), 0.0f64.to_bits());
        assert_eq!(
            g.summary(1).unwrap().flags & resolution::FLAG_SCALED,
            resolution::FLAG_SCALED
        );
        assert!(g.summary(2).is_none() && g.qdot(2).is_empty());
    }
}
