//! Scenarios: the single source of truth for a run
//! (docs/architecture.md#single-source-of-truth-for-a-run).
//!
//! A scenario names the robot description, the control rate, the task axes, the actuated
//! joints, the initial and goal joint angles (the goal end-effector positions are their
//! forward kinematics), the obstacles, the workspace, the planner's gains and performance
//! function, and the joint-resolution settings. Modules read what they need from it; their
//! own config files hold only their own settings and the scenario's path.

use std::path::{Path, PathBuf};

use dualarm_math::distance::WorldCapsule;
use dualarm_math::nfppc::{self, Planner};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::load::{ConfigError, FileSet, LoadedFile, Validator};
use crate::robot::{Robot, RobotDescription};
use crate::units::{Angle, Angles};

/// Which world axes the planner steers (its task coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TaskAxes {
    /// Planar: world (x, y); the planner commands z = 0.
    XY,
    /// Spatial: world (x, y, z).
    XYZ,
}

impl TaskAxes {
    /// Task dimension d.
    pub fn dim(self) -> usize {
        match self {
            TaskAxes::XY => 2,
            TaskAxes::XYZ => 3,
        }
    }
}

/// The task the end-effectors perform.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    pub axes: TaskAxes,
    /// Planar tasks: joint resolution adds a third task row commanding vz = 0, so the tool
    /// point stays in its plane instead of drifting in the null space. Default true.
    #[serde(default = "yes")]
    pub hold_z: bool,
}

fn yes() -> bool {
    true
}

/// Which joints move; the others are braked (never commanded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ActuatedJoints {
    /// Every joint of every arm.
    All,
    /// These joints (1-based, as in the thesis: `Joints([2, 4])`) of every arm.
    Joints(Vec<usize>),
}

/// Neighbour pairs of the formation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub enum Neighbours {
    /// Every ordered pair (i, j), i ≠ j (n = 2: e = [e12; e21], the thesis).
    #[default]
    AllPairs,
    /// Each agent with the next and the previous one.
    Ring,
    /// Explicit ordered pairs (0-based agent indices).
    Pairs(Vec<(usize, usize)>),
}

/// A sphere obstacle in task coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// m, task coordinates (2 or 3 numbers).
    pub centre: Vec<f64>,
    /// m.
    pub radius: f64,
}

/// The spherical workspace in task coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceSpec {
    /// m, task coordinates.
    pub centre: Vec<f64>,
    /// m.
    pub radius: f64,
}

/// Null-space posture term of joint resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PostureSpec {
    /// 1/s: q̇_null = gain · (target − q), projected into the task's null space.
    pub gain: f64,
    /// Per arm, robot order.
    pub target: Vec<Angles>,
}

/// Joint-resolution settings that belong to the run (damping, limit margins, posture).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolutionSpec {
    /// Damping starts below this smallest singular value of the task Jacobian (m/rad). The
    /// thesis runs start at σ_min ≈ 0.04–0.046, so keep it below ~0.03.
    pub sigma_threshold: f64,
    /// Damping factor at σ_min = 0 (m/rad).
    pub lambda_max: f64,
    /// Speed towards a joint position limit is reduced within this distance of it.
    pub position_margin: Angle,
    #[serde(default)]
    pub posture: Option<PostureSpec>,
}

/// A scenario file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub name: String,
    /// Free text: where the numbers come from, deliberate deviations.
    #[serde(default)]
    pub notes: Option<String>,
    /// Robot description, relative to this file.
    pub robot: PathBuf,
    /// Hz: the simulated arm's step and the loop rate (lockstep ticks are 1/rate apart).
    pub control_rate: f64,
    pub task: Task,
    pub actuated_joints: ActuatedJoints,
    /// Initial joint angles per arm (robot order).
    pub initial: Vec<Angles>,
    /// Goal joint angles per arm; the goal positions are their forward kinematics.
    pub goal: Vec<Angles>,
    /// m, one per agent (arm).
    pub agent_radius: Vec<f64>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    pub workspace: WorkspaceSpec,
    #[serde(default)]
    pub neighbours: Neighbours,
    /// NF-PPC gains, performance function and options (see `dualarm_math::nfppc::Params`).
    pub planner: nfppc::Params,
    pub resolution: ResolutionSpec,
}

/// A loaded, validated scenario in SI units, with its robot.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub spec: ScenarioFile,
    pub file: LoadedFile,
    pub robot: Robot,
    pub robot_file: LoadedFile,
    /// s, 1 / control_rate.
    pub period: f64,
    /// rad, per arm.
    pub initial_q: Vec<Vec<f64>>,
    pub goal_q: Vec<Vec<f64>>,
    /// Per arm, per joint: moves (true) or braked.
    pub actuated: Vec<Vec<bool>>,
    /// m, world frame, per arm.
    pub initial_positions: Vec<Vector3<f64>>,
    pub goal_positions: Vec<Vector3<f64>>,
    /// The planner's problem (goals in task coordinates).
    pub problem: nfppc::Problem,
}

impl Scenario {
    /// Loads a scenario and its robot description through `files` and validates both.
    pub fn load(files: &mut FileSet, path: impl AsRef<Path>) -> Result<Scenario, ConfigError> {
        let (spec, file): (ScenarioFile, LoadedFile) = files.load(path)?;
        let robot_path = file.resolve(&spec.robot);
        let (desc, robot_file): (RobotDescription, LoadedFile) = files.load(&robot_path)?;
        let robot = Robot::from_description(&desc, &robot_file)?;
        Self::from_parts(spec, file, robot, robot_file)
    }

    fn from_parts(
        spec: ScenarioFile,
        file: LoadedFile,
        robot: Robot,
        robot_file: LoadedFile,
    ) -> Result<Scenario, ConfigError> {
        let located = file.clone();
        let mut v = located.validator();
        v.positive("control_rate", spec.control_rate);
        let arms = robot.arms();
        let n = arms.len();
        let dim = spec.task.axes.dim();

        let joints = |v: &mut Validator<'_>, key: &str, list: &[Angles]| -> Vec<Vec<f64>> {
            v.check(list.len() == n, key, || {
                format!("{} joint vectors for {} arms of the robot", list.len(), n)
            });
            let mut out = Vec::new();
            for (i, (angles, arm)) in list.iter().zip(arms).enumerate() {
                let q = angles.radians();
                let k = format!("{key}[{i}]");
                if q.len() != arm.joint_count() {
                    v.error(
                        &k,
                        format!(
                            "{} angles for arm {} with {} joints",
                            q.len(),
                            arm.name(),
                            arm.joint_count()
                        ),
                    );
                } else if let Some(j) = q.iter().position(|x| !x.is_finite()) {
                    v.error(&k, format!("joint {} is not finite", j + 1));
                } else {
                    let lim = arm.limits();
                    for (j, &qj) in q.iter().enumerate() {
                        let (lo, hi) = (lim.position_min()[j], lim.position_max()[j]);
                        v.check(qj >= lo && qj <= hi, &k, || {
                            format!(
                                "joint {} at {:.2} deg is outside the robot's limits [{:.1}, {:.1}] deg",
                                j + 1,
                                qj.to_degrees(),
                                lo.to_degrees(),
                                hi.to_degrees()
                            )
                        });
                    }
                }
                out.push(q);
            }
            out
        };
        let initial_q = joints(&mut v, "initial", &spec.initial);
        let goal_q = joints(&mut v, "goal", &spec.goal);

        let mut actuated = Vec::new();
        for arm in arms {
            let nj = arm.joint_count();
            let mask = match &spec.actuated_joints {
                ActuatedJoints::All => vec![true; nj],
                ActuatedJoints::Joints(list) => {
                    let mut m = vec![false; nj];
                    for &j in list {
                        if j == 0 || j > nj {
                            v.error(
                                "actuated_joints",
                                format!(
                                    "joint {j} does not exist (arm {} has joints 1..={nj})",
                                    arm.name()
                                ),
                            );
                        } else if m[j - 1] {
                            v.error("actuated_joints", format!("joint {j} is listed twice"));
                        } else {
                            m[j - 1] = true;
                        }
                    }
                    v.check(!list.is_empty(), "actuated_joints", || {
                        "at least one joint must be actuated".into()
                    });
                    m
                }
            };
            actuated.push(mask);
        }

        v.check(spec.agent_radius.len() == n, "agent_radius", || {
            format!("{} radii for {} arms", spec.agent_radius.len(), n)
        });
        for (i, o) in spec.obstacles.iter().enumerate() {
            v.check(
                o.centre.len() == dim,
                format!("obstacles[{i}].centre"),
                || format!("{} coordinates for a {dim}-D task", o.centre.len()),
            );
        }
        v.check(
            spec.workspace.centre.len() == dim,
            "workspace.centre",
            || {
                format!(
                    "{} coordinates for a {dim}-D task",
                    spec.workspace.centre.len()
                )
            },
        );
        let r = &spec.resolution;
        v.positive("resolution.sigma_threshold", r.sigma_threshold);
        v.positive("resolution.lambda_max", r.lambda_max);
        let margin = r.position_margin.radians();
        v.check(
            margin.is_finite() && margin >= 0.0,
            "resolution.position_margin",
            || format!("must be >= 0, got {}", r.position_margin.written()),
        );
        if let Some(p) = &r.posture {
            v.check(
                p.gain.is_finite() && p.gain >= 0.0,
                "resolution.posture.gain",
                || format!("must be >= 0, got {}", p.gain),
            );
            v.check(p.target.len() == n, "resolution.posture.target", || {
                format!("{} targets for {n} arms", p.target.len())
            });
            for (i, (t, arm)) in p.target.iter().zip(arms).enumerate() {
                v.check(
                    t.len() == arm.joint_count(),
                    format!("resolution.posture.target[{i}]"),
                    || format!("{} angles for {} joints", t.len(), arm.joint_count()),
                );
            }
        }
        // Stop here if the shapes are wrong: FK and the planner need them.
        if !v.is_ok() {
            return Err(v.into_errors().remove(0));
        }

        let fk = |q: &[Vec<f64>]| -> Vec<Vector3<f64>> {
            arms.iter()
                .zip(q)
                .map(|(arm, q)| {
                    arm.chain()
                        .fk(q)
                        .map(|iso| iso.translation.vector)
                        .unwrap_or_else(|_| Vector3::zeros())
                })
                .collect()
        };
        let initial_positions = fk(&initial_q);
        let goal_positions = fk(&goal_q);
        let project = |p: &Vector3<f64>| p.as_slice()[..dim].to_vec();
        let neighbours = match &spec.neighbours {
            Neighbours::AllPairs => nfppc::all_pairs(n),
            Neighbours::Ring => nfppc::ring(n),
            Neighbours::Pairs(p) => p.clone(),
        };
        let problem = nfppc::Problem {
            dim,
            agents: spec
                .agent_radius
                .iter()
                .zip(&goal_positions)
                .map(|(&radius, g)| nfppc::Agent {
                    radius,
                    goal: project(g),
                })
                .collect(),
            obstacles: spec
                .obstacles
                .iter()
                .map(|o| nfppc::Obstacle {
                    centre: o.centre.clone(),
                    radius: o.radius,
                })
                .collect(),
            workspace: nfppc::Workspace {
                centre: spec.workspace.centre.clone(),
                radius: spec.workspace.radius,
            },
            neighbours,
        };
        let scenario = Scenario {
            period: 1.0 / spec.control_rate,
            spec,
            file,
            robot,
            robot_file,
            initial_q,
            goal_q,
            actuated,
            initial_positions,
            goal_positions,
            problem,
        };
        // The planner's own checks (gains, bounds, goals and starts inside the free
        // workspace), reported at this file's keys.
        match scenario.planner() {
            Ok(planner) => {
                if let Err(e) = planner.validate_start(&scenario.initial_task_positions()) {
                    v.error(scenario_key(&e), format!("initial positions: {e}"));
                }
            }
            Err(e) => v.error(scenario_key(&e), e.to_string()),
        }
        if planar_drift(&scenario) {
            v.error(
                "task.axes",
                "a planar task needs every start and goal at the same height (world z)".to_string(),
            );
        }
        v.finish()?;
        Ok(scenario)
    }

    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// Task dimension (2 or 3).
    pub fn dim(&self) -> usize {
        self.spec.task.axes.dim()
    }

    pub fn arm_count(&self) -> usize {
        self.robot.arms().len()
    }

    /// Task coordinates of a world point.
    pub fn task_coords<'a>(&self, world: &'a [f64; 3]) -> &'a [f64] {
        &world[..self.dim()]
    }

    /// Initial end-effector positions in task coordinates, agent-major.
    pub fn initial_task_positions(&self) -> Vec<f64> {
        self.initial_positions
            .iter()
            .flat_map(|p| p.as_slice()[..self.dim()].to_vec())
            .collect()
    }

    /// Goal positions in task coordinates, agent-major.
    pub fn goal_task_positions(&self) -> Vec<f64> {
        self.goal_positions
            .iter()
            .flat_map(|p| p.as_slice()[..self.dim()].to_vec())
            .collect()
    }

    /// A planner for this scenario (a run starts with `start_run`).
    pub fn planner(&self) -> Result<Planner, nfppc::Error> {
        Planner::new(self.problem.clone(), self.spec.planner.clone())
    }

    /// The obstacles as bodies for the links' distances (docs/nfppc.md#link-clearance). A 3-D
    /// task's obstacle is the sphere it is. A planar task gives only an obstacle's footprint
    /// in the plane, not its height: it is a vertical capsule over that disc spanning every
    /// height a link can reach ([`Robot::z_span`]), so a link is kept off the obstacle
    /// wherever it passes over or under its footprint, and an in-plane link sees exactly the
    /// planner's disc.
    pub fn obstacle_capsules(&self) -> Vec<WorldCapsule> {
        let (low, high) = self.robot.z_span();
        self.spec
            .obstacles
            .iter()
            .map(|o| match self.spec.task.axes {
                TaskAxes::XY => WorldCapsule {
                    a: Vector3::new(o.centre[0], o.centre[1], low),
                    b: Vector3::new(o.centre[0], o.centre[1], high),
                    radius: o.radius,
                },
                TaskAxes::XYZ => {
                    let c = Vector3::new(o.centre[0], o.centre[1], o.centre[2]);
                    WorldCapsule {
                        a: c,
                        b: c,
                        radius: o.radius,
                    }
                }
            })
            .collect()
    }

    /// Actuated mask of arm `i` as bits (bit j = joint j + 1).
    pub fn actuated_bits(&self, arm: usize) -> u32 {
        self.actuated[arm]
            .iter()
            .enumerate()
            .filter(|(_, a)| **a)
            .fold(0, |m, (j, _)| m | (1 << j))
    }
}

/// A planar task is only consistent if the motion can stay in one plane z = const.
fn planar_drift(s: &Scenario) -> bool {
    if s.spec.task.axes != TaskAxes::XY {
        return false;
    }
    let z0 = s.initial_positions[0].z;
    s.initial_positions
        .iter()
        .chain(&s.goal_positions)
        .any(|p| (p.z - z0).abs() > 1e-6)
}

/// Maps a planner error key (`gains.lambda`, `problem.agents[1].goal`, ...) to the scenario
/// file's key.
fn scenario_key(e: &nfppc::Error) -> String {
    let key = match e {
        nfppc::Error::InvalidValue { key, .. } | nfppc::Error::InvalidProblem { key, .. } => {
            key.as_str()
        }
        _ => return "planner".to_string(),
    };
    if let Some(rest) = key.strip_prefix("problem.") {
        if let Some(r) = rest.strip_prefix("agents") {
            // agents[i].goal → goal[i]; agents[i].radius → agent_radius[i]; agents[i].start → initial[i]
            let idx: String = r.chars().take_while(|c| *c != '.').collect();
            return match r.rsplit('.').next() {
                Some("radius") => format!("agent_radius{idx}"),
                Some("start") => format!("initial{idx}"),
                _ => format!("goal{idx}"),
            };
        }
        return rest.to_string();
    }
    if let Some(idx) = key.strip_prefix("start") {
        return format!("initial{idx}");
    }
    format!("planner.{key}")
}
