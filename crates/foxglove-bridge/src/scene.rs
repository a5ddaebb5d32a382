//! The 3-D scene of a run, pure: messages in ([`SceneBuilder::observe`]), scene out
//! ([`SceneBuilder::scene`]), no I/O and no clock (times are the messages' own), so the live
//! bridge and the MCAP export draw the same thing.
//!
//! Frames: `world` → `<arm>/base` → `<arm>/joint1` … `<arm>/jointN` → `<arm>/tool`, one
//! transform per modified-DH row of the robot description (`dualarm_math::kinematics`), at
//! the joint positions of the arm status the newest EE_STATE was computed from (its
//! `arm_seq`), so frames, agents and EE_STATE are of one tick. Entities: each link capsule in
//! its frame (red while RESOLUTION_STATUS has a clearance constraint active), the arm's
//! skeleton (segments between joint frames), the end-effector agents with their radii, the
//! obstacles, the workspace boundary, the goals with the goal tolerance. The formation topic
//! gives e, ±ρ and the margin per named component of the newest PLANNER_STATUS.

use std::collections::VecDeque;

use dualarm_config::Scenario;
use dualarm_math::distance::LinkFrame;
use dualarm_math::kinematics::{DhJoint, dh_transform};
use foxglove::messages::{
    Color, CylinderPrimitive, FrameTransform, FrameTransforms, KeyValuePair, LinePrimitive, Point3,
    Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use lcmtypes::dualarm::{ArmStatus, EeState, PlannerStatus, ResolutionStatus};
use nalgebra::{Isometry3, UnitQuaternion, Vector3 as V3};
use serde_json::{Value, json};

/// The world frame every other frame hangs from.
pub const WORLD: &str = "world";

/// Arm statuses kept per arm to find the one an EE_STATE answered (kinematics answers within
/// a tick or two; the rest is slack for a slow reader).
const RECENT_STATUSES: usize = 64;

/// One arm of the robot description.
#[derive(Debug, Clone)]
struct ArmModel {
    name: String,
    base: Isometry3<f64>,
    joints: Vec<DhJoint>,
    tool: Isometry3<f64>,
    links: Vec<LinkModel>,
}

#[derive(Debug, Clone)]
struct LinkModel {
    name: String,
    frame: String,
    a: V3<f64>,
    b: V3<f64>,
    radius: f64,
}

/// What the scenario fixes: the robot, the agents' radii, obstacles, workspace, goals.
#[derive(Debug, Clone)]
pub struct SceneModel {
    arms: Vec<ArmModel>,
    agent_radius: Vec<f64>,
    /// World centres (a planar task's at the agents' plane) and radii.
    obstacles: Vec<(V3<f64>, f64)>,
    workspace: (V3<f64>, f64),
    planar: bool,
    goals: Vec<V3<f64>>,
    goal_tolerance: f64,
    components: Vec<String>,
}

fn world_point(coords: &[f64], plane_z: f64) -> V3<f64> {
    V3::new(
        coords.first().copied().unwrap_or(0.0),
        coords.get(1).copied().unwrap_or(0.0),
        coords.get(2).copied().unwrap_or(plane_z),
    )
}

impl SceneModel {
    /// The model of `scenario` (its robot, problem and planner options).
    pub fn new(scenario: &Scenario) -> SceneModel {
        let arms = scenario
            .robot
            .arms()
            .iter()
            .map(|arm| {
                let chain = arm.chain();
                let n = chain.joint_count();
                ArmModel {
                    name: arm.name().to_string(),
                    base: *chain.base(),
                    joints: chain.joints().to_vec(),
                    tool: *chain.tool(),
                    links: arm
                        .links()
                        .iter()
                        .map(|l| LinkModel {
                            name: l.name.clone(),
                            frame: link_frame(arm.name(), l.capsule.frame, n),
                            a: l.capsule.a,
                            b: l.capsule.b,
                            radius: l.capsule.radius,
                        })
                        .collect(),
                }
            })
            .collect();
        let problem = &scenario.problem;
        let plane_z = scenario.initial_positions.first().map_or(0.0, |p| p.z);
        let components = scenario
            .planner()
            .map(|p| dualarm_planner::names::component_names(&p))
            .unwrap_or_default();
        SceneModel {
            arms,
            agent_radius: problem.agents.iter().map(|a| a.radius).collect(),
            obstacles: problem
                .obstacles
                .iter()
                .map(|o| (world_point(&o.centre, plane_z), o.radius))
                .collect(),
            workspace: (
                world_point(&problem.workspace.centre, plane_z),
                problem.workspace.radius,
            ),
            planar: problem.dim == 2,
            goals: scenario.goal_positions.clone(),
            goal_tolerance: scenario.spec.planner.options.goal_tolerance,
            components,
        }
    }
}

/// The scenario of a recorded or live run: the planner's (as `plot` and `replay` load it),
/// else the first recorded file that is a scenario (a launch whose config paths are absolute,
/// as tests write them, has its files under other keys than the planner's config names).
pub fn run_scenario(config: &lcmtypes::dualarm::LaunchConfig) -> anyhow::Result<Scenario> {
    let run = dualarm_offline::recorded::RunConfig::from_message(config, None)?;
    run.scenario().or_else(|first| {
        let file = config
            .files
            .iter()
            .find(|f| {
                dualarm_config::load_str::<dualarm_config::ScenarioFile>(&f.path, &f.text).is_ok()
            })
            .ok_or(first)?;
        Scenario::load(&mut run.files(), &file.path)
            .map_err(|e| anyhow::anyhow!("the recorded scenario: {e}"))
    })
}

/// The frame id of a link's capsule.
fn link_frame(arm: &str, frame: LinkFrame, joints: usize) -> String {
    match frame {
        LinkFrame::Base => format!("{arm}/base"),
        LinkFrame::Joint(k) => format!("{arm}/joint{}", k.min(joints)),
        LinkFrame::Tool => format!("{arm}/tool"),
    }
}

/// One scene: its time (µs, the messages' clock), the frames, the entities, the formation.
#[derive(Debug, Clone)]
pub struct Scene {
    pub utime: i64,
    pub transforms: FrameTransforms,
    pub update: SceneUpdate,
    /// The newest PLANNER_STATUS per named component (None before the first).
    pub formation: Option<Value>,
}

/// The newest messages a scene is built from.
#[derive(Debug, Clone)]
pub struct SceneBuilder {
    model: SceneModel,
    statuses: Vec<VecDeque<ArmStatus>>,
    ee: Option<EeState>,
    planner: Option<PlannerStatus>,
    resolution: Option<ResolutionStatus>,
}

/// µs of the run's clock as a Foxglove time stamp (negative: 0).
pub fn timestamp(utime: i64) -> Timestamp {
    let us = utime.max(0) as u64;
    Timestamp::new((us / 1_000_000) as u32, ((us % 1_000_000) * 1000) as u32)
}

fn v3(v: &V3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose(position: V3<f64>, rotation: UnitQuaternion<f64>) -> Pose {
    Pose {
        position: Some(v3(&position)),
        orientation: Some(quaternion(&rotation)),
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn sphere(centre: V3<f64>, radius: f64, c: Color) -> SpherePrimitive {
    let d = 2.0 * radius;
    SpherePrimitive {
        pose: Some(pose(centre, UnitQuaternion::identity())),
        size: Some(Vector3 { x: d, y: d, z: d }),
        color: Some(c),
    }
}

/// A cylinder along `a`–`b` (Foxglove's cylinders run along their z axis).
fn cylinder(a: V3<f64>, b: V3<f64>, radius: f64, c: Color) -> CylinderPrimitive {
    let axis = b - a;
    let rotation = UnitQuaternion::rotation_between(&V3::z(), &axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&V3::x_axis(), std::f64::consts::PI));
    let d = 2.0 * radius;
    CylinderPrimitive {
        pose: Some(pose((a + b) / 2.0, rotation)),
        size: Some(Vector3 {
            x: d,
            y: d,
            z: axis.norm(),
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(c),
    }
}

fn entity(id: &str, frame: &str, utime: i64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(utime)),
        frame_id: frame.to_string(),
        id: id.to_string(),
        frame_locked: true,
        ..Default::default()
    }
}

/// The rows of one arm at `q`: (parent, child, transform parent → child), base first, tool
/// last. `q` shorter than the chain: the missing joints at 0 (a malformed status is refused
/// before this; this only keeps the frame tree whole).
fn arm_rows(arm: &ArmModel, q: &[f64]) -> Vec<(String, String, Isometry3<f64>)> {
    let name = &arm.name;
    let mut rows = vec![(WORLD.to_string(), format!("{name}/base"), arm.base)];
    let mut parent = format!("{name}/base");
    for (k, joint) in arm.joints.iter().enumerate() {
        let child = format!("{name}/joint{}", k + 1);
        let t = dh_transform(&joint.row(q.get(k).copied().unwrap_or(0.0)));
        rows.push((parent, child.clone(), t));
        parent = child;
    }
    rows.push((parent, format!("{name}/tool"), arm.tool));
    rows
}

impl SceneBuilder {
    pub fn new(model: SceneModel) -> SceneBuilder {
        let statuses = vec![VecDeque::new(); model.arms.len()];
        SceneBuilder {
            model,
            statuses,
            ee: None,
            planner: None,
            resolution: None,
        }
    }

    /// Keeps what the scene needs of one message of the run (other types are ignored; an
    /// arm status of an arm the robot does not have, or with non-finite joints, too).
    pub fn observe_arm_status(&mut self, status: ArmStatus) {
        let Some(i) = self
            .model
            .arms
            .iter()
            .position(|a| a.name == status.arm_name)
        else {
            return;
        };
        if status.position.len() != self.model.arms[i].joints.len()
            || status.position.iter().any(|q| !q.is_finite())
        {
            return;
        }
        let recent = &mut self.statuses[i];
        if recent.len() == RECENT_STATUSES {
            recent.pop_front();
        }
        recent.push_back(status);
    }

    pub fn observe_ee_state(&mut self, state: EeState) {
        self.ee = Some(state);
    }

    pub fn observe_planner_status(&mut self, status: PlannerStatus) {
        self.planner = Some(status);
    }

    pub fn observe_resolution_status(&mut self, status: ResolutionStatus) {
        self.resolution = Some(status);
    }

    /// (arm name, arm_seq) of each arm of the newest EE_STATE: the statuses to draw.
    pub fn answered_seqs(&self) -> Vec<(String, i64)> {
        self.ee.as_ref().map_or_else(Vec::new, |ee| {
            ee.arms
                .iter()
                .map(|a| (a.arm_name.clone(), a.arm_seq))
                .collect()
        })
    }

    /// Forgets the run's messages (a new launch, an operator reset keeps them: seqs go on).
    pub fn clear(&mut self) {
        self.statuses.iter_mut().for_each(VecDeque::clear);
        self.ee = None;
        self.planner = None;
        self.resolution = None;
    }

    /// The status of arm `i` the newest EE_STATE answered, else the newest one.
    fn status_for(&self, i: usize) -> Option<&ArmStatus> {
        let recent = &self.statuses[i];
        let wanted = self.ee.as_ref().and_then(|ee| {
            ee.arms
                .iter()
                .find(|a| a.arm_name == self.model.arms[i].name)
                .map(|a| a.arm_seq)
        });
        wanted
            .and_then(|seq| recent.iter().rev().find(|s| s.seq == seq))
            .or_else(|| recent.back())
    }

    /// The scene of the newest messages; `None` before every arm has a status.
    pub fn scene(&self) -> Option<Scene> {
        let statuses: Vec<&ArmStatus> = (0..self.model.arms.len())
            .map(|i| self.status_for(i))
            .collect::<Option<_>>()?;
        let utime = statuses.iter().map(|s| s.utime).max().unwrap_or(0);
        let clearance_active = self
            .resolution
            .as_ref()
            .is_some_and(|r| r.flags & ResolutionStatus::FLAG_CLEARANCE_ACTIVE != 0);
        let link_color = if clearance_active {
            color(0.9, 0.1, 0.1, 1.0)
        } else {
            color(0.62, 0.64, 0.7, 1.0)
        };
        let mut transforms = Vec::new();
        let mut entities = Vec::new();
        for (arm, status) in self.model.arms.iter().zip(&statuses) {
            let stamp = timestamp(status.utime);
            let meta = vec![
                KeyValuePair {
                    key: "arm_seq".into(),
                    value: status.seq.to_string(),
                },
                KeyValuePair {
                    key: "clearance_active".into(),
                    value: clearance_active.to_string(),
                },
            ];
            let mut world = Isometry3::identity();
            let mut skeleton = Vec::new();
            for (parent, child, t) in arm_rows(arm, &status.position) {
                world *= t;
                skeleton.push(Point3 {
                    x: world.translation.x,
                    y: world.translation.y,
                    z: world.translation.z,
                });
                transforms.push(FrameTransform {
                    timestamp: Some(stamp),
                    parent_frame_id: parent,
                    child_frame_id: child,
                    translation: Some(v3(&t.translation.vector)),
                    rotation: Some(quaternion(&t.rotation)),
                });
            }
            let mut bones = entity(&format!("{}/skeleton", arm.name), WORLD, status.utime);
            bones.metadata = meta.clone();
            bones.lines.push(LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                pose: Some(pose(V3::zeros(), UnitQuaternion::identity())),
                thickness: 4.0,
                scale_invariant: true,
                points: skeleton,
                color: Some(color(0.2, 0.2, 0.25, 1.0)),
                ..Default::default()
            });
            entities.push(bones);
            for link in &arm.links {
                let mut e = entity(
                    &format!("{}/{}", arm.name, link.name),
                    &link.frame,
                    status.utime,
                );
                e.metadata = meta.clone();
                e.cylinders
                    .push(cylinder(link.a, link.b, link.radius, link_color));
                e.spheres.push(sphere(link.a, link.radius, link_color));
                e.spheres.push(sphere(link.b, link.radius, link_color));
                entities.push(e);
            }
        }
        let mut agents = entity("agents", WORLD, utime);
        if let Some(ee) = &self.ee {
            for (i, a) in ee.arms.iter().enumerate() {
                let r = self.model.agent_radius.get(i).copied().unwrap_or(0.0);
                let p = V3::from(a.position);
                if p.iter().all(|x| x.is_finite()) {
                    agents
                        .spheres
                        .push(sphere(p, r, color(0.15, 0.45, 0.95, 0.45)));
                }
            }
        }
        entities.push(agents);
        let mut obstacles = entity("obstacles", WORLD, utime);
        for (c, r) in &self.model.obstacles {
            obstacles
                .spheres
                .push(sphere(*c, *r, color(0.95, 0.55, 0.1, 0.8)));
        }
        entities.push(obstacles);
        let mut workspace = entity("workspace", WORLD, utime);
        let (c, r) = self.model.workspace;
        if self.model.planar {
            // The boundary circle in the agents' plane.
            let n = 96;
            workspace.lines.push(LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineLoop as i32,
                pose: Some(pose(V3::zeros(), UnitQuaternion::identity())),
                thickness: 2.0,
                scale_invariant: true,
                points: (0..n)
                    .map(|k| {
                        let a = std::f64::consts::TAU * k as f64 / n as f64;
                        Point3 {
                            x: c.x + r * a.cos(),
                            y: c.y + r * a.sin(),
                            z: c.z,
                        }
                    })
                    .collect(),
                color: Some(color(0.1, 0.7, 0.3, 1.0)),
                ..Default::default()
            });
        } else {
            workspace
                .spheres
                .push(sphere(c, r, color(0.1, 0.7, 0.3, 0.08)));
        }
        entities.push(workspace);
        let tolerance = self
            .planner
            .as_ref()
            .map_or(self.model.goal_tolerance, |p| p.goal_tolerance);
        let mut goals = entity("goals", WORLD, utime);
        for g in &self.model.goals {
            goals
                .spheres
                .push(sphere(*g, tolerance, color(0.1, 0.8, 0.2, 0.5)));
            goals
                .spheres
                .push(sphere(*g, 0.004, color(0.05, 0.5, 0.1, 1.0)));
        }
        goals.metadata.push(KeyValuePair {
            key: "goal_tolerance_m".into(),
            value: tolerance.to_string(),
        });
        entities.push(goals);
        Some(Scene {
            utime,
            transforms: FrameTransforms { transforms },
            update: SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
            formation: self.planner.as_ref().map(|p| self.formation(p)),
        })
    }

    /// e, ±ρ and the margin per component, plot-ready (`components[0].e`).
    fn formation(&self, p: &PlannerStatus) -> Value {
        let components: Vec<Value> = (0..p.e.len())
            .map(|k| {
                let name = self
                    .model
                    .components
                    .get(k)
                    .cloned()
                    .unwrap_or_else(|| format!("e{k}"));
                let rho = p.rho.get(k).copied().unwrap_or(f64::NAN);
                json!({
                    "name": name,
                    "e": p.e[k],
                    "rho": rho,
                    "minus_rho": -rho,
                    "margin": p.margin.get(k).copied().unwrap_or(f64::NAN),
                    "margin_m": p.margin_m.get(k).copied().unwrap_or(f64::NAN),
                })
            })
            .collect();
        json!({
            "utime": p.utime,
            "seq": p.seq,
            "run": p.run,
            "t": p.t,
            "components": components,
            "min_margin": p.min_margin,
            "min_margin_m": p.min_margin_m,
            "goal_distance": p.goal_distance,
            "goal_tolerance": p.goal_tolerance,
        })
    }
}

/// The JSON schema of the formation topic.
pub fn formation_schema() -> Value {
    let number = |d: &str| json!({ "type": ["number", "null"], "description": d });
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "dualarm.formation",
        "description": "The newest PLANNER_STATUS per formation component: plot e against rho and minus_rho",
        "type": "object",
        "properties": {
            "utime": { "type": "integer", "description": "us, utime of the EE_STATE answered" },
            "seq": { "type": "integer", "description": "seq of the EE_STATE answered" },
            "run": { "type": "integer", "description": "run number: 0 for the first, +1 on every reset" },
            "t": number("s, planner time since the first state of the run"),
            "components": { "type": "array", "items": { "type": "object", "properties": {
                "name": { "type": "string", "description": "component, e12_x: pair (1, 2), axis x" },
                "e": number("m, formation error"),
                "rho": number("m, performance bound rho(t)"),
                "minus_rho": number("m, -rho(t)"),
                "margin": number("distance to the effective bound, normalised by rho (> 0 inside)"),
                "margin_m": number("m, the same in metres"),
            }}},
            "min_margin": number("smallest margin (normalised)"),
            "min_margin_m": number("m, smallest margin"),
            "goal_distance": { "type": "array", "items": number("m, |p_i - pd_i|") },
            "goal_tolerance": number("m"),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dualarm_config::FileSet;

    fn scenario(name: &str) -> Scenario {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        Scenario::load(
            &mut FileSet::new(),
            root.join("config/scenarios").join(name),
        )
        .unwrap()
    }

    fn status(arm: &str, seq: i64, q: Vec<f64>) -> ArmStatus {
        ArmStatus {
            utime: seq * 200,
            seq,
            arm_name: arm.into(),
            num_joints: q.len() as i32,
            position: q,
            ..Default::default()
        }
    }

    /// The world pose of `child` composed from the scene's transforms.
    fn world_pose(t: &FrameTransforms, child: &str) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        let mut frame = child.to_string();
        while frame != WORLD {
            let f = t
                .transforms
                .iter()
                .find(|f| f.child_frame_id == frame)
                .unwrap();
            let (v, q) = (
                f.translation.as_ref().unwrap(),
                f.rotation.as_ref().unwrap(),
            );
            let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
            pose = Isometry3::from_parts(V3::new(v.x, v.y, v.z).into(), r) * pose;
            frame = f.parent_frame_id.clone();
        }
        pose
    }

    #[test]
    fn each_tool_frame_is_the_forward_kinematics_of_the_status_the_ee_state_answered() {
        let s = scenario("dumbo-exp1.ron");
        let mut b = SceneBuilder::new(SceneModel::new(&s));
        assert!(b.scene().is_none(), "no scene before the arms' statuses");
        let arms: Vec<_> = s
            .robot
            .arms()
            .iter()
            .map(|a| (a.name().to_string(), a.chain().clone()))
            .collect();
        let q_of = |i: usize, seq: i64| -> Vec<f64> {
            (0..arms[i].1.joint_count())
                .map(|j| 0.1 * (j as f64 + 1.0) + 0.01 * seq as f64 + i as f64 * 0.3)
                .collect()
        };
        for seq in 0..5 {
            for (i, (name, _)) in arms.iter().enumerate() {
                b.observe_arm_status(status(name, seq, q_of(i, seq)));
            }
        }
        // EE_STATE of seq 2: the scene is of seq 2, not the newest status (4).
        b.observe_ee_state(EeState {
            arms: arms
                .iter()
                .map(|(name, _)| lcmtypes::dualarm::EeArmState {
                    arm_name: name.clone(),
                    arm_seq: 2,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        });
        let scene = b.scene().unwrap();
        for (i, (name, chain)) in arms.iter().enumerate() {
            let fk = chain.fk(&q_of(i, 2)).unwrap();
            let tool = world_pose(&scene.transforms, &format!("{name}/tool"));
            assert!(
                (tool.translation.vector - fk.translation.vector).norm() < 1e-12,
                "{name}"
            );
            assert!(tool.rotation.angle_to(&fk.rotation) < 1e-9, "{name}");
            let skeleton = scene
                .update
                .entities
                .iter()
                .find(|e| e.id == format!("{name}/skeleton"))
                .unwrap();
            assert_eq!(skeleton.metadata[0].value, "2");
            assert_eq!(skeleton.timestamp, Some(timestamp(400)));
        }
        // Every link's capsule hangs from a frame of the tree.
        let frames: Vec<_> = scene
            .transforms
            .transforms
            .iter()
            .map(|f| f.child_frame_id.clone())
            .collect();
        let links: Vec<_> = scene
            .update
            .entities
            .iter()
            .filter(|e| !e.cylinders.is_empty())
            .collect();
        assert_eq!(
            links.len(),
            s.robot
                .arms()
                .iter()
                .map(|a| a.links().len())
                .sum::<usize>()
        );
        assert!(!links.is_empty());
        for e in &links {
            assert!(frames.contains(&e.frame_id), "{}", e.frame_id);
            assert!(
                e.cylinders[0].color.as_ref().unwrap().g > 0.5,
                "grey without clearance"
            );
        }
        // A clearance constraint active: links red.
        b.observe_resolution_status(ResolutionStatus {
            flags: ResolutionStatus::FLAG_CLEARANCE_ACTIVE,
            ..Default::default()
        });
        let red = b.scene().unwrap();
        let c = red
            .update
            .entities
            .iter()
            .find(|e| !e.cylinders.is_empty())
            .unwrap()
            .cylinders[0]
            .color
            .unwrap();
        assert!(c.r > 0.8 && c.g < 0.2, "{c:?}");
        // Agents, obstacles, workspace, goals are there.
        for id in ["agents", "obstacles", "workspace", "goals"] {
            assert!(red.update.entities.iter().any(|e| e.id == id), "{id}");
        }
        let goals = red
            .update
            .entities
            .iter()
            .find(|e| e.id == "goals")
            .unwrap();
        assert_eq!(goals.spheres.len(), 2 * s.goal_positions.len());
    }

    #[test]
    fn the_formation_topic_names_each_component() {
        let s = scenario("thesis-sim.ron");
        let mut b = SceneBuilder::new(SceneModel::new(&s));
        for a in s.robot.arms() {
            b.observe_arm_status(status(a.name(), 0, vec![0.0; a.joint_count()]));
        }
        b.observe_planner_status(PlannerStatus {
            num_components: 4,
            e: vec![0.1, -0.2, 0.3, -0.4],
            rho: vec![0.9; 4],
            margin: vec![0.5; 4],
            margin_m: vec![0.45; 4],
            ..Default::default()
        });
        let f = b.scene().unwrap().formation.unwrap();
        assert_eq!(f["components"][0]["name"], "e12_x");
        assert_eq!(f["components"][3]["name"], "e21_y");
        assert_eq!(f["components"][1]["e"], -0.2);
        assert_eq!(f["components"][1]["minus_rho"], -0.9);
    }
}
