//! Shared helpers of the joint-resolution tests and benchmark: the shipped configs, EE_STATEs
//! computed from the scenario's own robot (forward kinematics and Jacobian), commands, and the
//! reference resolution (`resolve_group` called directly, parameters read from the scenario
//! without the module's config code).
#![allow(dead_code)] // each test crate uses a different part

use std::path::PathBuf;

use dualarm_config::{FileSet, Scenario, TaskAxes};
use dualarm_joint_resolution::JointResolution;
use dualarm_math::resolution::{
    ArmInput, ArmParams, ArmResolver, ArmResult, GroupReport, Posture, TaskRows, resolve_group,
};
use lcmtypes::dualarm::{
    ArmCommand, EeArmState, EeState, EeVelocityCommand, ModuleStatus, ResolutionStatus,
};
use module_kit::{Collected, Harness, NoArgs, RunMode, load_setup};
use nalgebra::{SMatrix, SVector, Vector3};

pub const DEG: f64 = std::f64::consts::PI / 180.0;

pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

pub fn config_path(scenario: &str) -> PathBuf {
    repo(&format!("config/joint-resolution/{scenario}.ron"))
}

pub fn scenario(name: &str) -> Scenario {
    Scenario::load(
        &mut FileSet::new(),
        repo(&format!("config/scenarios/{name}.ron")),
    )
    .expect("the scenario loads")
}

/// The module on memq in `mode`, from the shipped config of `scenario`.
pub fn harness(scenario: &str, mode: RunMode) -> Harness<JointResolution> {
    harness_from(&config_path(scenario), mode)
}

/// The module on memq in `mode`, from the config file `config`.
pub fn harness_from(config: &std::path::Path, mode: RunMode) -> Harness<JointResolution> {
    let (setup, _) = load_setup::<JointResolution>(config, &NoArgs {}).expect("config loads");
    Harness::with_mode(setup, "joint-resolution", mode).expect("module starts")
}

/// A copy of scenario `name` in `dir` with each `(from, to)` replaced (its robot path made
/// absolute), and a joint-resolution config for it with `body` after the scenario line.
pub fn write_variant(
    dir: &std::path::Path,
    name: &str,
    replace: &[(&str, &str)],
    body: &str,
) -> (PathBuf, PathBuf) {
    let text = std::fs::read_to_string(repo(&format!("config/scenarios/{name}.ron")))
        .expect("read the scenario");
    let robot_line = text
        .lines()
        .find(|l| l.trim_start().starts_with("robot:"))
        .expect("a robot line");
    let robot = robot_line
        .split('"')
        .nth(1)
        .expect("a quoted robot path")
        .to_string();
    let absolute = repo("config/scenarios").join(&robot).display().to_string();
    let mut text = text.replace(&format!("{robot:?}"), &format!("{absolute:?}"));
    for (from, to) in replace {
        assert!(text.contains(from), "{from}");
        text = text.replace(from, to);
    }
    let scenario = dir.join(format!("{name}.ron"));
    std::fs::write(&scenario, text).expect("write the scenario");
    let config = dir.join("joint-resolution.ron");
    std::fs::write(
        &config,
        format!(
            "(\n    scenario: {:?},\n    max_state_age: 0.05,\n{body})\n",
            scenario.display().to_string()
        ),
    )
    .expect("write the config");
    (scenario, config)
}

pub fn scenario_at(path: &std::path::Path) -> Scenario {
    Scenario::load(&mut FileSet::new(), path).expect("the scenario loads")
}

/// Everything the module publishes.
pub struct Outputs {
    pub arms: Vec<Collected<ArmCommand>>,
    pub status: Collected<ResolutionStatus>,
}

impl Outputs {
    pub fn new(h: &Harness<JointResolution>, s: &Scenario) -> Self {
        Outputs {
            arms: s
                .robot
                .arms()
                .iter()
                .map(|a| h.collect::<ArmCommand>(&a.command_channel()))
                .collect(),
            status: h.collect::<ResolutionStatus>("RESOLUTION_STATUS"),
        }
    }

    /// The commands (one per arm) and the status of exactly one answer since the last take.
    pub fn one(&self) -> (Vec<ArmCommand>, ResolutionStatus) {
        let commands: Vec<ArmCommand> = self
            .arms
            .iter()
            .map(|c| {
                let mut all = c.take();
                assert_eq!(all.len(), 1, "one command per arm: {all:?}");
                all.remove(0)
            })
            .collect();
        let mut status = self.status.take();
        assert_eq!(status.len(), 1, "one status: {status:?}");
        (commands, status.remove(0))
    }

    pub fn is_empty(&self) -> bool {
        self.arms.iter().all(|c| c.is_empty()) && self.status.is_empty()
    }
}

/// Lineage given to arm `i` of state `seq`: distinct per arm and per seq, so a mix-up shows.
pub fn arm_seq(seq: i64, i: usize) -> i64 {
    1000 + 10 * seq + i as i64
}

pub fn arm_utime(seq: i64, i: usize) -> i64 {
    10_000 * seq + 3 * i as i64
}

/// An EE_STATE of seq `seq` at joint positions `q` (per arm, rad), from the robot's chains.
pub fn ee_state(s: &Scenario, seq: i64, q: &[Vec<f64>]) -> EeState {
    let arms: Vec<EeArmState> = s
        .robot
        .arms()
        .iter()
        .zip(q)
        .enumerate()
        .map(|(i, (arm, q))| {
            let (pose, jac) = arm.chain().fk_jacobian(q).expect("fk");
            let p = pose.translation.vector;
            let r = pose.rotation.quaternion();
            let n = q.len();
            EeArmState {
                arm_name: arm.name().to_string(),
                arm_seq: arm_seq(seq, i),
                arm_utime: arm_utime(seq, i),
                arm_instance: 0,
                arm_flags: 0,
                position: [p.x, p.y, p.z],
                orientation: [r.w, r.i, r.j, r.k],
                num_joints: n as i32,
                joint_position: q.clone(),
                jacobian: std::array::from_fn(|row| (0..n).map(|c| jac[(row, c)]).collect()),
            }
        })
        .collect();
    // Stack id and instance unset: the harness publishes it as a member of the stack.
    EeState {
        utime: arms.iter().map(|a| a.arm_utime).max().unwrap_or(0),
        stack_id: 0,
        instance: 0,
        seq,
        host_utime: 0,
        num_arms: arms.len() as i32,
        arms,
    }
}

/// The command answering `state` with these velocities (m/s, per arm).
pub fn command(state: &EeState, velocity: &[[f64; 3]]) -> EeVelocityCommand {
    EeVelocityCommand {
        utime: state.utime,
        stack_id: 0,
        instance: 0,
        seq: state.seq,
        host_utime: 0,
        num_arms: velocity.len() as i32,
        velocity: velocity.to_vec(),
        flags: 0,
    }
}

/// The scenario's task rows: XY → x, y (or x, y, z with hold_z), XYZ → x, y, z.
pub fn task_rows(s: &Scenario) -> TaskRows {
    match (s.spec.task.axes, s.spec.task.hold_z) {
        (TaskAxes::XY, true) | (TaskAxes::XYZ, _) => TaskRows::Xyz,
        (TaskAxes::XY, false) => TaskRows::PlanarXy,
    }
}

/// Arm `i`'s parameters read straight from the scenario and its robot (7-joint arms).
pub fn reference_params(s: &Scenario, i: usize) -> ArmParams<7> {
    let arm = &s.robot.arms()[i];
    let l = arm.limits();
    let actuated = s.actuated[i]
        .iter()
        .enumerate()
        .filter(|(_, a)| **a)
        .fold(0u32, |m, (j, _)| m | (1 << j));
    let r = &s.spec.resolution;
    ArmParams {
        task: task_rows(s),
        actuated,
        q_min: SVector::from_column_slice(l.position_min()),
        q_max: SVector::from_column_slice(l.position_max()),
        qd_max: SVector::from_column_slice(l.velocity_max()),
        position_margin: r.position_margin.radians(),
        dt: 1.0 / s.spec.control_rate,
        sigma_threshold: r.sigma_threshold,
        lambda_max: r.lambda_max,
        posture: r.posture.as_ref().map(|p| Posture {
            gain: p.gain,
            target: SVector::from_column_slice(&p.target[i].radians()),
        }),
    }
}

/// `resolve_group` on the same inputs as the module: the state's Jacobians and joints, the
/// command's velocities (vz = 0 when the scenario holds z).
pub fn reference(
    s: &Scenario,
    state: &EeState,
    velocity: &[[f64; 3]],
) -> (Vec<ArmResult<7>>, GroupReport) {
    let n = s.robot.arms().len();
    let arms: Vec<ArmResolver<7>> = (0..n)
        .map(|i| ArmResolver::new(reference_params(s, i)).expect("valid"))
        .collect();
    let hold_z = s.spec.task.axes == TaskAxes::XY && s.spec.task.hold_z;
    let inputs: Vec<ArmInput<7>> = (0..n)
        .map(|i| {
            let a = &state.arms[i];
            let u = velocity[i];
            ArmInput::new(
                SMatrix::from_fn(|r, c| a.jacobian[r][c]),
                SVector::from_column_slice(&a.joint_position),
                Vector3::new(u[0], u[1], if hold_z { 0.0 } else { u[2] }),
            )
        })
        .collect();
    let mut out = vec![ArmResult::default(); n];
    let report = resolve_group(&arms, &inputs, &mut out).expect("same lengths");
    (out, report)
}

/// J q̇ over the first `rows` rows (the achieved end-effector velocity).
pub fn achieved(entry: &EeArmState, qdot: &[f64], rows: usize) -> Vec<f64> {
    (0..rows)
        .map(|r| entry.jacobian[r].iter().zip(qdot).map(|(j, v)| j * v).sum())
        .collect()
}

/// Every number a command or status carries is finite.
pub fn assert_all_finite(commands: &[ArmCommand], status: &ResolutionStatus) {
    for c in commands {
        assert!(c.velocity.iter().all(|v| v.is_finite()), "{c:?}");
    }
    assert!(status.scale.is_finite(), "{status:?}");
    for a in &status.arms {
        assert!(
            a.min_singular_value.is_finite() && a.damping.is_finite() && a.task_error.is_finite(),
            "{a:?}"
        );
    }
}

/// The latest MODULE_STATUS (advance the clock past a 1 Hz status first).
pub fn last_module_status(h: &Harness<JointResolution>) -> ModuleStatus {
    h.statuses().last().cloned().expect("a status")
}

/// Without the publish-time diagnostics (`host_utime`), for comparing two answers.
pub fn without_host_time(
    mut commands: Vec<ArmCommand>,
    mut status: ResolutionStatus,
) -> (Vec<ArmCommand>, ResolutionStatus) {
    for c in &mut commands {
        c.host_utime = 0;
    }
    status.host_utime = 0;
    (commands, status)
}
