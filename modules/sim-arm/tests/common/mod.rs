//! Shared helpers of the sim-arm tests: loading the real config files, custom configs in a
//! temporary folder, commands, and the statuses each arm published.

#![allow(dead_code, unused_imports)]

use std::ops::{Deref, DerefMut};
use std::path::{Path, PathBuf};

use dualarm_sim_arm::{Setup, SimArm};
use module_kit::arm_rig::ArmRig;
pub use module_kit::arm_rig::{assert_close, command, deterministic, has};
use module_kit::{Harness, NoArgs, RunMode, load_setup};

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

/// sim-arm on the harness (module_kit::arm_rig: send, answer, take, last, counters).
pub struct Rig(ArmRig<SimArm>);

impl Deref for Rig {
    type Target = ArmRig<SimArm>;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl DerefMut for Rig {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.0
    }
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
        Rig(ArmRig::new(h, &ARMS, &channels))
    }

    pub fn lockstep(setup: Setup) -> Rig {
        Rig::new(setup, RunMode::Lockstep)
    }

    pub fn realtime(setup: Setup) -> Rig {
        Rig::new(setup, RunMode::Realtime)
    }
}

pub fn deg(v: &[f64]) -> Vec<f64> {
    v.iter().map(|d| d.to_radians()).collect()
}
