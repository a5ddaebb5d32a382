//! Shared helpers of the sim-arm tests: loading the real config files, custom configs in a
//! temporary folder, commands, and the statuses each arm published.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_sim_arm::{Setup, SimArm};
use lcmtypes::dualarm::{ArmCommand, ArmStatus, ModuleStatus};
use module_kit::{Collected, Harness, NoArgs, RunMode, load_setup};

pub const ARMS: [&str; 2] = ["left_arm", "right_arm"];

/// The repository's `config/` folder.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// `config/sim-arm/<scenario>.ron`.
pub fn config_file(scenario: &str) -> PathBuf {
    config_dir().join("sim-arm").join(format!("{scenario}.ron"))
}

pub fn load(path: &Path) -> Setup {
    load_setup::<SimArm>(path, &NoArgs {})
        .unwrap_or_else(|e| panic!("{e}"))
        .0
}

/// A sim-arm config with these settings for `scenario`, written to a temporary folder.
pub struct Custom {
    pub scenario: &'static str,
    pub retry_timeout: f64,
    pub max_retries: u32,
    pub command_timeout: f64,
    pub drop_seqs: Vec<i64>,
    /// Extra RON fields, e.g. `channels: (...)`.
    pub extra: String,
}

impl Custom {
    pub fn new(scenario: &'static str) -> Self {
        Custom {
            scenario,
            retry_timeout: 0.5,
            max_retries: 3,
            command_timeout: 0.1,
            drop_seqs: Vec::new(),
            extra: String::new(),
        }
    }

    pub fn text(&self) -> String {
        let scenario = config_dir()
            .join("scenarios")
            .join(format!("{}.ron", self.scenario));
        format!(
            "(\n    scenario: {:?},\n    retry_timeout: {:?},\n    max_retries: {},\n    \
             command_timeout: {:?},\n    inject: (ignore_first_command_for_seqs: {:?}),\n{}\n)\n",
            scenario.display().to_string(),
            self.retry_timeout,
            self.max_retries,
            self.command_timeout,
            self.drop_seqs,
            self.extra
        )
    }

    /// Loads the config as the process would (errors as text).
    pub fn try_setup(&self) -> Result<Setup, String> {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("sim-arm.ron");
        std::fs::write(&path, self.text()).expect("write config");
        load_setup::<SimArm>(&path, &NoArgs {})
            .map(|(s, _)| s)
            .map_err(|e| e.to_string())
    }

    pub fn setup(&self) -> Setup {
        self.try_setup().unwrap_or_else(|e| panic!("{e}"))
    }
}

/// A module under test with a collector on each arm's status channel.
pub struct Rig {
    pub h: Harness<SimArm>,
    pub status: Vec<Collected<ArmStatus>>,
    pub module_status: Collected<ModuleStatus>,
}

impl Rig {
    /// A started module and a collector per arm status channel (from status 1 on, or the
    /// first re-publication of status 0).
    pub fn new(setup: Setup, mode: RunMode) -> Rig {
        let channels: Vec<String> = setup
            .arms
            .iter()
            .map(|a| a.status_channel.clone())
            .collect();
        // Status 0 goes out from `start`, inside `with_mode`, before a collector can exist on
        // the harness's memq instance: tests see its content in its first re-publication.
        let h = Harness::with_mode(setup, "sim-arm", mode).expect("sim-arm starts");
        let status = channels.iter().map(|c| h.collect::<ArmStatus>(c)).collect();
        let module_status = h.collect::<ModuleStatus>(module_kit::channels::MODULE_STATUS);
        Rig {
            h,
            status,
            module_status,
        }
    }

    pub fn lockstep(setup: Setup) -> Rig {
        Rig::new(setup, RunMode::Lockstep)
    }

    pub fn realtime(setup: Setup) -> Rig {
        Rig::new(setup, RunMode::Realtime)
    }

    /// Publishes a command for arm `arm` (robot order) answering `arm_seq`.
    pub fn send(&self, arm: usize, arm_seq: i64, velocity: &[f64]) {
        self.h.publish(
            &format!("{}_COMMAND", ARMS[arm].to_uppercase()),
            &command(ARMS[arm], arm_seq, velocity),
        );
    }

    /// Both arms' commands for `arm_seq`, then dispatch.
    pub fn answer(&mut self, arm_seq: i64, left: &[f64], right: &[f64]) {
        self.send(0, arm_seq, left);
        self.send(1, arm_seq, right);
        assert!(self.h.step().is_none(), "still running");
    }

    /// Statuses of arm `arm` received since the last `take`.
    pub fn take(&self, arm: usize) -> Vec<ArmStatus> {
        self.status[arm].take()
    }

    /// The latest status of arm `arm`.
    pub fn last(&self, arm: usize) -> ArmStatus {
        self.status[arm].last().expect("a status")
    }

    pub fn advance(&mut self, by: Duration) {
        assert!(self.h.advance(by).is_none(), "still running");
    }

    pub fn counter(&self, name: &str) -> i64 {
        self.h.context().counter(name)
    }

    pub fn bad_inputs(&self) -> i64 {
        self.h.context().counters().bad_inputs
    }
}

pub fn command(arm: &str, arm_seq: i64, velocity: &[f64]) -> ArmCommand {
    ArmCommand {
        utime: 0,
        seq: arm_seq,
        arm_seq,
        host_utime: 0,
        arm_name: arm.to_string(),
        num_joints: velocity.len() as i32,
        velocity: velocity.to_vec(),
        flags: 0,
    }
}

pub fn deg(v: &[f64]) -> Vec<f64> {
    v.iter().map(|d| d.to_radians()).collect()
}

pub fn has(status: &ArmStatus, flag: i32) -> bool {
    status.flags & flag != 0
}

/// `a` and `b` equal to `tol` (absolute), joint by joint.
pub fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (j, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol, "{what}: joint {}: {x} vs {y}", j + 1);
    }
}

/// A status with its non-deterministic diagnostics (host_utime, command_age) blanked.
pub fn deterministic(mut s: ArmStatus) -> ArmStatus {
    s.host_utime = 0;
    s.command_age = 0.0;
    s
}
