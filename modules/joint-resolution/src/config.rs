//! The joint-resolution module's config file (`config/joint-resolution/<scenario>.ron`) and
//! what `configure` resolves it into.
//!
//! Everything about the run comes from the scenario (task rows, actuated joints, control
//! period, damping, position margin, posture) and its robot description (joint limits). This
//! file may only tighten the limits (`velocity_limit_factor`, `limits`), and holds the
//! module's own settings: the real-time staleness limit, the state history and the channels.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use dualarm_config::{
    Angles, ConfigError, FileSet, LoadedFile, ObstacleExclusion, Scenario, TaskAxes, Validator,
};
use dualarm_math::clearance::ClearanceParams;
use dualarm_math::distance::WorldCapsule;
use dualarm_math::resolution::{self, TaskRows};
use serde::Deserialize;

use crate::group::{ArmSpec, ClearanceSpec, Group, GroupError, GroupSpec};

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointResolutionConfig {
    /// The scenario, relative to this file.
    pub scenario: PathBuf,
    /// In (0, 1]: every joint speed limit of the robot description is multiplied by this.
    #[serde(default = "one")]
    pub velocity_limit_factor: f64,
    /// s, real-time mode only: a command whose EE_STATE was received longer ago than this
    /// (monotonic clock) is answered with zero. Lockstep never looks at it.
    pub max_state_age: f64,
    /// EE_STATEs kept by seq for the commands that answer them.
    #[serde(default = "default_history")]
    pub history: usize,
    /// Per-arm joint limits tighter than the robot description's.
    #[serde(default)]
    pub limits: Vec<ArmLimitsConfig>,
    #[serde(default)]
    pub channels: ChannelsConfig,
    /// Link clearance (absent: no link distances, today's resolution).
    #[serde(default)]
    pub clearance: Option<ClearanceConfig>,
}

/// Link clearance: the distances of the robot description's capsule pairs, reported in
/// RESOLUTION_STATUS, and (when `enabled`) kept by velocity dampers (`dualarm_math::clearance`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClearanceConfig {
    /// true: the constraints act; false: the distances are only reported.
    pub enabled: bool,
    /// m, d_s ≥ 0: the distance no pair crosses.
    pub safety: f64,
    /// m, d_i > d_s: pairs closer than this are constrained.
    pub influence: f64,
    /// m/s, ξ > 0: the largest approach speed allowed at d_i (ξ·dt ≤ d_i − d_s).
    pub gain: f64,
    /// Also keep each arm's tool point inside its tool box of the robot description.
    #[serde(default)]
    pub tool_boxes: bool,
    /// The formation guarantee: while the clearance slows the formation (clearance_scale < 1),
    /// a PLANNER_STATUS min_margin (normalised by ρ) below this stops the run
    /// (FLAG_CLEARANCE_STOP, zero published, the module faults) before the bound is left.
    #[serde(default = "default_stop_margin")]
    pub stop_margin: f64,
    /// Input [default `PLANNER_STATUS`]: the margin for `stop_margin`.
    #[serde(default)]
    pub planner_status: Option<String>,
    /// Also keep the links off the scenario's obstacles (absent: no link–obstacle pairs).
    #[serde(default)]
    pub obstacles: Option<ObstacleClearanceConfig>,
}

/// The link–obstacle pairs: every link of the robot against every obstacle of the scenario,
/// less the exclusions; each damper value defaults to the link–link one.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleClearanceConfig {
    /// m, d_s of the link–obstacle pairs.
    #[serde(default)]
    pub safety: Option<f64>,
    /// m, d_i of the link–obstacle pairs.
    #[serde(default)]
    pub influence: Option<f64>,
    /// m/s, ξ of the link–obstacle pairs.
    #[serde(default)]
    pub gain: Option<f64>,
    /// Pairs not checked: a link against every obstacle, or against `obstacle` only.
    #[serde(default)]
    pub exclusions: Vec<ObstacleExclusionConfig>,
}

/// One excluded link–obstacle pair (or a link against every obstacle).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleExclusionConfig {
    /// `arm.link`, the robot description's names.
    pub link: String,
    /// Index into the scenario's `obstacles` (absent: every obstacle).
    #[serde(default)]
    pub obstacle: Option<usize>,
}

/// Default `clearance.stop_margin`: a tenth of ρ left to the bound.
pub const DEFAULT_STOP_MARGIN: f64 = 0.1;

fn default_stop_margin() -> f64 {
    DEFAULT_STOP_MARGIN
}

/// The validated clearance settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ClearanceSetup {
    pub enabled: bool,
    pub params: ClearanceParams,
    pub tool_boxes: bool,
    pub stop_margin: f64,
    pub planner_status: String,
    /// The link–obstacle pairs' damper (the link–link one without an `obstacles` section).
    pub obstacle_params: ClearanceParams,
    /// The scenario's obstacles as bodies (`Scenario::obstacle_capsules`); empty without an
    /// `obstacles` section.
    pub obstacles: Vec<WorldCapsule>,
    /// The excluded link–obstacle pairs (`None`: the link against every obstacle).
    pub obstacle_exclusions: Vec<ObstacleExclusion>,
    /// "arm.link–arm.link" or "arm.link–obstacle[i]" of every checked pair, in the geometry's
    /// order (`Robot::pairs_excluding`).
    pub pair_names: Vec<String>,
}

fn one() -> f64 {
    1.0
}

fn default_history() -> usize {
    DEFAULT_HISTORY
}

/// Tighter limits for one arm; each list has one entry per joint of the arm.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmLimitsConfig {
    /// The arm's name in the robot description.
    pub arm: String,
    /// Each ≥ the robot's minimum.
    #[serde(default)]
    pub position_min: Option<Angles>,
    /// Each ≤ the robot's maximum.
    #[serde(default)]
    pub position_max: Option<Angles>,
    /// Per second; each in (0, the robot's limit].
    #[serde(default)]
    pub velocity_max: Option<Angles>,
}

/// Channel names; each defaults to the architecture's name.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelsConfig {
    /// Input [default `EE_STATE`].
    #[serde(default)]
    pub ee_state: Option<String>,
    /// Input [default `EE_VELOCITY_COMMAND`].
    #[serde(default)]
    pub ee_velocity_command: Option<String>,
    /// Output [default `RESOLUTION_STATUS`].
    #[serde(default)]
    pub resolution_status: Option<String>,
    /// Output per arm name [default `<ARM>_COMMAND`, e.g. `LEFT_ARM_COMMAND`].
    #[serde(default)]
    pub arm_command: BTreeMap<String, String>,
}

/// One arm as the module sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSetup {
    pub name: String,
    pub joints: usize,
    pub command_channel: String,
}

/// The resolved channel names.
#[derive(Debug, Clone, PartialEq)]
pub struct Channels {
    pub ee_state: String,
    pub ee_velocity_command: String,
    pub resolution_status: String,
}

/// Everything the module needs, validated.
#[derive(Debug, Clone)]
pub struct Setup {
    pub scenario: Scenario,
    /// The effective parameters (robot order), as given to the resolver.
    pub spec: GroupSpec,
    /// The validated resolvers.
    pub group: Group,
    /// Planar task with `hold_z`: the third task row is held at vz = 0 whatever the command
    /// says in z.
    pub hold_z: bool,
    pub arms: Vec<ArmSetup>,
    pub max_state_age: Duration,
    pub history: usize,
    pub channels: Channels,
    pub clearance: Option<ClearanceSetup>,
}

/// Default number of EE_STATEs kept.
pub const DEFAULT_HISTORY: usize = 64;
/// Largest history: a state older than this many seqs is not answered in any sane pipeline.
pub const MAX_HISTORY: usize = 4096;
/// s: a staleness limit beyond an hour protects nothing; a larger value is a typo.
const MAX_STATE_AGE_LIMIT: f64 = 3600.0;

/// Angle in the unit the file wrote it in (for messages).
fn written(list: &Angles, j: usize) -> String {
    let unit = match list {
        Angles::Deg(_) => "deg",
        Angles::Rad(_) => "rad",
    };
    format!("{} {unit}", list.written()[j])
}

fn in_unit(list: &Angles, radians: f64) -> String {
    match list {
        Angles::Deg(_) => format!("{} deg", radians.to_degrees()),
        Angles::Rad(_) => format!("{radians} rad"),
    }
}

/// One arm's effective limits, starting from the robot's.
struct Limits {
    q_min: Vec<f64>,
    q_max: Vec<f64>,
    qd_max: Vec<f64>,
    /// Index in `limits` of this arm's override entry.
    entry: Option<usize>,
    positions_tightened: bool,
}

impl JointResolutionConfig {
    /// Loads the scenario through `files` and validates this file's values and the
    /// parameters the resolver is built from.
    pub fn resolve(self, file: &LoadedFile, files: &mut FileSet) -> Result<Setup, ConfigError> {
        let mut v = file.validator();
        let factor = self.velocity_limit_factor;
        v.check(
            factor.is_finite() && factor > 0.0 && factor <= 1.0,
            "velocity_limit_factor",
            || format!("must be in (0, 1] (it may only tighten the robot's limits), got {factor}"),
        );
        let max_state_age = Some(self.max_state_age)
            .filter(|age| *age > 0.0 && *age <= MAX_STATE_AGE_LIMIT)
            .and_then(|age| Duration::try_from_secs_f64(age).ok());
        v.check(max_state_age.is_some(), "max_state_age", || {
            format!(
                "must be > 0 s and at most {MAX_STATE_AGE_LIMIT} s, got {}",
                self.max_state_age
            )
        });
        v.check((1..=MAX_HISTORY).contains(&self.history), "history", || {
            format!("must be in [1, {MAX_HISTORY}], got {}", self.history)
        });
        // This file's own errors come first; the scenario's are located in its own file.
        let scenario = match Scenario::load(files, file.resolve(&self.scenario)) {
            Ok(s) => s,
            Err(e) => return Err(v.into_errors().into_iter().next().unwrap_or(e)),
        };

        let limits = self.arm_limits(&mut v, &scenario, factor);
        let arms = self.arm_setups(&mut v, &scenario);
        let channels = Channels {
            ee_state: self
                .channels
                .ee_state
                .clone()
                .unwrap_or_else(|| module_kit::channels::EE_STATE.to_string()),
            ee_velocity_command: self
                .channels
                .ee_velocity_command
                .clone()
                .unwrap_or_else(|| module_kit::channels::EE_VELOCITY_COMMAND.to_string()),
            resolution_status: self
                .channels
                .resolution_status
                .clone()
                .unwrap_or_else(|| module_kit::channels::RESOLUTION_STATUS.to_string()),
        };
        let mut all: Vec<(&str, &str)> = vec![
            ("channels.ee_state", &channels.ee_state),
            (
                "channels.ee_velocity_command",
                &channels.ee_velocity_command,
            ),
            ("channels.resolution_status", &channels.resolution_status),
        ];
        all.extend(
            arms.iter()
                .map(|a| ("channels.arm_command", a.command_channel.as_str())),
        );
        let clearance = self.clearance_setup(&mut v, &scenario);
        if let Some(c) = &clearance {
            all.push(("clearance.planner_status", &c.planner_status));
        }
        v.channel_names(&all);
        if !v.is_ok() {
            return Err(v.into_errors().remove(0));
        }

        let axes = scenario.spec.task.axes;
        let hold_z = axes == TaskAxes::XY && scenario.spec.task.hold_z;
        let task = match axes {
            TaskAxes::XY if hold_z => TaskRows::Xyz,
            TaskAxes::XY => TaskRows::PlanarXy,
            TaskAxes::XYZ => TaskRows::Xyz,
        };
        let r = &scenario.spec.resolution;
        let posture = r.posture.as_ref();
        let spec = GroupSpec {
            task,
            position_margin: r.position_margin.radians(),
            dt: scenario.period,
            sigma_threshold: r.sigma_threshold,
            lambda_max: r.lambda_max,
            posture_gain: posture.map_or(0.0, |p| p.gain),
            arms: limits
                .iter()
                .enumerate()
                .map(|(i, l)| ArmSpec {
                    joints: scenario.robot.arms()[i].joint_count(),
                    actuated: scenario.actuated_bits(i),
                    q_min: l.q_min.clone(),
                    q_max: l.q_max.clone(),
                    qd_max: l.qd_max.clone(),
                    posture_target: posture.map(|p| p.target[i].radians()),
                })
                .collect(),
            clearance: clearance.as_ref().map(|c| ClearanceSpec {
                enabled: c.enabled,
                params: c.params,
                obstacle_params: c.obstacle_params,
                tool_boxes: c.tool_boxes,
                robot: scenario.robot.clone(),
                obstacles: c.obstacles.clone(),
                obstacle_exclusions: c.obstacle_exclusions.clone(),
            }),
        };
        let group = match Group::new(&spec) {
            Ok(g) => g,
            Err(e) => return Err(locate_group_error(e, file, &scenario, &limits, hold_z)),
        };
        Ok(Setup {
            scenario,
            spec,
            group,
            hold_z,
            arms,
            max_state_age: max_state_age.unwrap_or_default(),
            history: self.history,
            channels,
            clearance,
        })
    }

    /// The `clearance` section checked (each error at its key), with the pair names.
    fn clearance_setup(
        &self,
        v: &mut Validator<'_>,
        scenario: &Scenario,
    ) -> Option<ClearanceSetup> {
        let c = self.clearance.as_ref()?;
        let ok = [
            ("clearance.safety", c.safety),
            ("clearance.influence", c.influence),
            ("clearance.gain", c.gain),
            ("clearance.stop_margin", c.stop_margin),
        ]
        .iter()
        .all(|(key, value)| v.finite(key, *value));
        if !ok {
            return None;
        }
        v.check(
            c.stop_margin > 0.0 && c.stop_margin < 1.0,
            "clearance.stop_margin",
            || {
                format!(
                    "must be in (0, 1) (a fraction of rho), got {}",
                    c.stop_margin
                )
            },
        );
        let params = match ClearanceParams::new(c.safety, c.influence, c.gain, scenario.period) {
            Ok(p) => p,
            Err(resolution::Error::InvalidParameter { parameter, reason }) => {
                let key = match parameter.as_str() {
                    "dt" => "scenario".to_string(),
                    p => format!("clearance.{p}"),
                };
                v.error(key, reason);
                return None;
            }
            Err(e) => {
                v.error("clearance", e.to_string());
                return None;
            }
        };
        let robot = &scenario.robot;
        let links = robot.arms().iter().any(|a| !a.links().is_empty());
        v.check(links, "clearance", || {
            format!(
                "robot `{}` has no links (capsules) in its description: nothing to keep apart",
                robot.name()
            )
        });
        if c.tool_boxes && robot.arms().iter().all(|a| a.tool_box().is_none()) {
            v.error(
                "clearance.tool_boxes",
                format!("robot `{}` has no tool_box on any arm", robot.name()),
            );
        } else if c.tool_boxes {
            // A start outside its box would be pushed back in from the first step, a goal
            // outside could never be reached: both are refused here.
            for (arm, (start, goal)) in robot.arms().iter().zip(
                scenario
                    .initial_positions
                    .iter()
                    .zip(&scenario.goal_positions),
            ) {
                let Some(b) = arm.tool_box() else { continue };
                for (what, p) in [("initial", start), ("goal", goal)] {
                    if let Some(axis) = (0..3).find(|&k| p[k] < b.min[k] || p[k] > b.max[k]) {
                        v.error(
                            "clearance.tool_boxes",
                            format!(
                                "the scenario's {what} tool point of `{}`, ({:.4}, {:.4}, {:.4}) m, \
                                 is outside its tool box ({} in [{}, {}] m)",
                                arm.name(),
                                p.x,
                                p.y,
                                p.z,
                                ["x", "y", "z"][axis],
                                b.min[axis],
                                b.max[axis]
                            ),
                        );
                    }
                }
            }
        }
        let joints = robot.arms()[0].joint_count();
        if let Some(a) = robot.arms().iter().find(|a| a.joint_count() != joints) {
            v.error(
                "clearance",
                format!(
                    "link distances need arms of one joint count: `{}` has {}, `{}` has {joints}",
                    a.name(),
                    a.joint_count(),
                    robot.arms()[0].name()
                ),
            );
        }
        let (obstacle_params, obstacles, obstacle_exclusions) = match &c.obstacles {
            None => (params, Vec::new(), Vec::new()),
            Some(o) => {
                let (p, exclusions) = obstacle_setup(v, o, &params, scenario)?;
                (p, scenario.obstacle_capsules(), exclusions)
            }
        };
        let pair_names = robot
            .pairs_excluding(obstacles.len(), &obstacle_exclusions)
            .iter()
            .map(|p| robot.pair_name(p))
            .collect();
        Some(ClearanceSetup {
            enabled: c.enabled,
            params,
            tool_boxes: c.tool_boxes,
            stop_margin: c.stop_margin,
            planner_status: c
                .planner_status
                .clone()
                .unwrap_or_else(|| module_kit::channels::PLANNER_STATUS.to_string()),
            obstacle_params,
            obstacles,
            obstacle_exclusions,
            pair_names,
        })
    }

    /// The robot's limits tightened by `velocity_limit_factor` and `limits`, checked.
    fn arm_limits(&self, v: &mut Validator<'_>, scenario: &Scenario, factor: f64) -> Vec<Limits> {
        let robot = &scenario.robot;
        let mut out: Vec<Limits> = robot
            .arms()
            .iter()
            .map(|arm| {
                let l = arm.limits();
                Limits {
                    q_min: l.position_min().to_vec(),
                    q_max: l.position_max().to_vec(),
                    qd_max: l.velocity_max().iter().map(|vmax| vmax * factor).collect(),
                    entry: None,
                    positions_tightened: false,
                }
            })
            .collect();
        for (k, entry) in self.limits.iter().enumerate() {
            let key = format!("limits[{k}]");
            let Some(i) = robot.arm_index(&entry.arm) else {
                v.error(
                    format!("{key}.arm"),
                    format!(
                        "unknown arm `{}`; the robot's arms are {}",
                        entry.arm,
                        robot.arm_names().join(", ")
                    ),
                );
                continue;
            };
            if out[i].entry.is_some() {
                v.error(
                    format!("{key}.arm"),
                    format!("arm `{}` is listed twice", entry.arm),
                );
                continue;
            }
            out[i].entry = Some(k);
            let arm = &robot.arms()[i];
            let n = arm.joint_count();
            let robot_limits = arm.limits();
            let lists = [
                ("position_min", &entry.position_min),
                ("position_max", &entry.position_max),
                ("velocity_max", &entry.velocity_max),
            ];
            let mut shapes_ok = true;
            for (field, list) in lists {
                let Some(list) = list else { continue };
                let key = format!("{key}.{field}");
                if list.len() != n {
                    shapes_ok = false;
                    v.error(
                        &key,
                        format!(
                            "has {} entries but arm `{}` has {n} joints",
                            list.len(),
                            entry.arm
                        ),
                    );
                }
                for (j, &value) in list.written().iter().enumerate() {
                    if !v.finite(&format!("{key}[{j}]"), value) {
                        shapes_ok = false;
                    }
                }
            }
            if !shapes_ok {
                continue;
            }
            let limits = &mut out[i];
            if let Some(list) = &entry.position_min {
                for (j, q) in list.radians().into_iter().enumerate() {
                    let robot_min = robot_limits.position_min()[j];
                    if q < robot_min {
                        v.error(
                            format!("{key}.position_min[{j}]"),
                            format!(
                                "joint {} minimum {} is looser than the robot's {}: this file \
                                 may only tighten limits",
                                j + 1,
                                written(list, j),
                                in_unit(list, robot_min)
                            ),
                        );
                    } else {
                        limits.q_min[j] = q;
                        limits.positions_tightened = true;
                    }
                }
            }
            if let Some(list) = &entry.position_max {
                for (j, q) in list.radians().into_iter().enumerate() {
                    let robot_max = robot_limits.position_max()[j];
                    if q > robot_max {
                        v.error(
                            format!("{key}.position_max[{j}]"),
                            format!(
                                "joint {} maximum {} is looser than the robot's {}: this file \
                                 may only tighten limits",
                                j + 1,
                                written(list, j),
                                in_unit(list, robot_max)
                            ),
                        );
                    } else {
                        limits.q_max[j] = q;
                        limits.positions_tightened = true;
                    }
                }
            }
            if let Some(list) = &entry.velocity_max {
                for (j, vmax) in list.radians().into_iter().enumerate() {
                    let robot_vmax = robot_limits.velocity_max()[j];
                    if vmax <= 0.0 {
                        v.error(
                            format!("{key}.velocity_max[{j}]"),
                            format!(
                                "joint {} speed limit must be > 0, got {}",
                                j + 1,
                                written(list, j)
                            ),
                        );
                    } else if vmax > robot_vmax {
                        v.error(
                            format!("{key}.velocity_max[{j}]"),
                            format!(
                                "joint {} speed limit {}/s is looser than the robot's {}/s: \
                                 this file may only tighten limits",
                                j + 1,
                                written(list, j),
                                in_unit(list, robot_vmax)
                            ),
                        );
                    } else {
                        limits.qd_max[j] = limits.qd_max[j].min(vmax);
                    }
                }
            }
            // Tightened ranges must stay ranges and hold the run's actuated start and goal.
            for j in 0..n {
                if !scenario.actuated[i][j] && limits.q_min[j] < limits.q_max[j] {
                    continue;
                }
                let (lo, hi) = (limits.q_min[j], limits.q_max[j]);
                let key_min = format!("{key}.position_min[{j}]");
                if lo >= hi {
                    let field = if entry.position_min.is_some() {
                        key_min
                    } else {
                        format!("{key}.position_max[{j}]")
                    };
                    v.error(
                        field,
                        format!(
                            "joint {}: minimum {:.4} rad is not below maximum {:.4} rad",
                            j + 1,
                            lo,
                            hi
                        ),
                    );
                    continue;
                }
                for (what, q) in [
                    ("initial", scenario.initial_q[i][j]),
                    ("goal", scenario.goal_q[i][j]),
                ] {
                    if q < lo || q > hi {
                        let field = if q < lo {
                            key_min.clone()
                        } else {
                            format!("{key}.position_max[{j}]")
                        };
                        v.error(
                            field,
                            format!(
                                "joint {} range [{:.2}, {:.2}] deg excludes the scenario's {what} \
                                 angle {:.2} deg",
                                j + 1,
                                lo.to_degrees(),
                                hi.to_degrees(),
                                q.to_degrees()
                            ),
                        );
                    }
                }
            }
        }
        out
    }

    fn arm_setups(&self, v: &mut Validator<'_>, scenario: &Scenario) -> Vec<ArmSetup> {
        let robot = &scenario.robot;
        for name in self.channels.arm_command.keys() {
            if robot.arm(name).is_none() {
                v.error(
                    "channels.arm_command",
                    format!(
                        "unknown arm `{name}`; the robot's arms are {}",
                        robot.arm_names().join(", ")
                    ),
                );
            }
        }
        robot
            .arms()
            .iter()
            .map(|arm| ArmSetup {
                name: arm.name().to_string(),
                joints: arm.joint_count(),
                command_channel: self
                    .channels
                    .arm_command
                    .get(arm.name())
                    .cloned()
                    .unwrap_or_else(|| arm.command_channel()),
            })
            .collect()
    }
}

/// The `clearance.obstacles` section checked (each error at its key): the link–obstacle damper
/// (each value defaulting to the link–link one) and the exclusions as pairs.
fn obstacle_setup(
    v: &mut Validator<'_>,
    o: &ObstacleClearanceConfig,
    links: &ClearanceParams,
    scenario: &Scenario,
) -> Option<(ClearanceParams, Vec<ObstacleExclusion>)> {
    let count = scenario.spec.obstacles.len();
    v.check(count > 0, "clearance.obstacles", || {
        format!(
            "scenario `{}` has no obstacles: nothing to keep the links from",
            scenario.name()
        )
    });
    let safety = o.safety.unwrap_or(links.safety);
    let influence = o.influence.unwrap_or(links.influence);
    let gain = o.gain.unwrap_or(links.gain);
    let finite = [
        ("clearance.obstacles.safety", safety),
        ("clearance.obstacles.influence", influence),
        ("clearance.obstacles.gain", gain),
    ]
    .iter()
    .all(|(key, value)| v.finite(key, *value));
    let robot = &scenario.robot;
    let mut exclusions: Vec<ObstacleExclusion> = Vec::with_capacity(o.exclusions.len());
    for (k, e) in o.exclusions.iter().enumerate() {
        let key = format!("clearance.obstacles.exclusions[{k}]");
        let Some(link) = robot.find_link(&e.link) else {
            v.error(
                format!("{key}.link"),
                format!(
                    "`{}` is not a link of robot `{}` (write `arm.link` with an arm's name and \
                     one of its links' names)",
                    e.link,
                    robot.name()
                ),
            );
            continue;
        };
        if let Some(i) = e.obstacle
            && i >= count
        {
            v.error(
                format!("{key}.obstacle"),
                format!("no obstacle {i}: the scenario has {count}"),
            );
            continue;
        }
        let entry = (link, e.obstacle);
        if let Some(j) = exclusions.iter().position(|x| *x == entry) {
            v.error(key, format!("repeats clearance.obstacles.exclusions[{j}]"));
            continue;
        }
        exclusions.push(entry);
    }
    if !finite {
        return None;
    }
    match ClearanceParams::new(safety, influence, gain, scenario.period) {
        Ok(p) => Some((p, exclusions)),
        Err(resolution::Error::InvalidParameter { parameter, reason }) => {
            let key = match parameter.as_str() {
                "dt" => "scenario".to_string(),
                p => format!("clearance.obstacles.{p}"),
            };
            v.error(key, reason);
            None
        }
        Err(e) => {
            v.error("clearance.obstacles", e.to_string());
            None
        }
    }
}

/// A resolver parameter error, located where the value was written: the scenario for
/// everything it owns, this file for the limits it tightened.
fn locate_group_error(
    e: GroupError,
    own: &LoadedFile,
    scenario: &Scenario,
    limits: &[Limits],
    hold_z: bool,
) -> ConfigError {
    let mut sv = scenario.file.validator();
    let GroupError::Arm {
        arm,
        source: resolution::Error::InvalidParameter { parameter, reason },
    } = &e
    else {
        sv.error("", e.to_string());
        return sv.into_errors().remove(0);
    };
    let name = scenario
        .robot
        .arms()
        .get(*arm)
        .map_or("?", |a| a.name())
        .to_string();
    let message = format!("arm `{name}`: {reason}");
    let entry = limits.get(*arm).and_then(|l| l.entry);
    let tightened = limits.get(*arm).is_some_and(|l| l.positions_tightened);
    let key = match parameter.as_str() {
        "sigma_threshold" => "resolution.sigma_threshold".to_string(),
        "lambda_max" => "resolution.lambda_max".to_string(),
        "dt" => "control_rate".to_string(),
        "posture.gain" => "resolution.posture.gain".to_string(),
        p if p.starts_with("posture.target") => format!("resolution.posture.target[{arm}]"),
        "actuated" => {
            let hint = if hold_z {
                " (a planar task with hold_z has three task rows: x, y and the held z; set \
                 task.hold_z: false or actuate more joints)"
            } else {
                ""
            };
            sv.error("actuated_joints", format!("{message}{hint}"));
            return sv.into_errors().remove(0);
        }
        "position_margin" if tightened => {
            // The range this file narrowed is what the margin no longer fits.
            let mut v = own.validator();
            v.error(
                entry.map_or_else(String::new, |k| format!("limits[{k}]")),
                format!(
                    "{message} (the scenario's resolution.position_margin must be less than \
                     half of every tightened actuated range)"
                ),
            );
            return v.into_errors().remove(0);
        }
        "position_margin" => "resolution.position_margin".to_string(),
        _ => String::new(),
    };
    sv.error(key, message);
    sv.into_errors().remove(0)
}
