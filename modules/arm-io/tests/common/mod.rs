//! Shared helpers of the arm-io module tests: the real config (or an edited copy), the module on
//! a memq harness with the simulated bus, commands, statuses, and the candump log it wrote.

#![allow(dead_code, unused_imports)]

use std::ops::{Deref, DerefMut};
use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_arm_io::ArmIo;
use dualarm_arm_io::candump::{Record, read_log};
use dualarm_arm_io::config::{Args, BusKind, Setup, SimArgs, SimStart};
use module_kit::arm_rig::ArmRig;
pub use module_kit::arm_rig::{assert_close, command, deterministic, has};
use module_kit::{Harness, RunMode, load_setup};

pub const ARMS: [&str; 2] = ["left_arm", "right_arm"];
pub const DEG: f64 = std::f64::consts::PI / 180.0;
/// dumbo-exp1: 100 Hz.
pub const PERIOD: Duration = Duration::from_millis(10);
/// The config's lockstep retry timeout.
pub const RETRY: Duration = Duration::from_millis(500);

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `config/arm-io/dumbo-exp1.ron`.
pub fn config_file() -> PathBuf {
    repo().join("config/arm-io/dumbo-exp1.ron")
}

/// The scenario's initial joints of dumbo-exp1.
pub fn q0() -> [Vec<f64>; 2] {
    [
        deg(&[90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0]),
        deg(&[-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0]),
    ]
}

pub fn deg(v: &[f64]) -> Vec<f64> {
    v.iter().map(|d| d * DEG).collect()
}

/// `--bus sim` with a candump log in `dir`.
pub fn sim_args(dir: &Path) -> Args {
    Args {
        bus: BusKind::Sim,
        candump: Some(dir.join("bus.candump")),
        approach: false,
        approach_confirmed: false,
        approach_only: false,
        sim: SimArgs {
            start: SimStart::Initial,
            ..SimArgs::default()
        },
    }
}

/// The real config with `edits` (find, replace) applied, written to `dir`; loaded as the
/// process would (errors as text).
pub fn try_setup(dir: &Path, edits: &[(&str, &str)], args: &Args) -> Result<Setup, String> {
    let mut text = std::fs::read_to_string(config_file()).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "the config has no {from:?}");
        text = text.replacen(from, to, 1);
    }
    let scenario = repo().join("config/scenarios/dumbo-exp1.ron");
    text = text.replace(
        "\"../scenarios/dumbo-exp1.ron\"",
        &format!("{:?}", scenario.display().to_string()),
    );
    let path = dir.join("arm-io.ron");
    std::fs::write(&path, text).unwrap();
    load_setup::<ArmIo>(&path, args)
        .map(|(s, _)| s)
        .map_err(|e| e.to_string())
}

pub fn setup(dir: &Path, edits: &[(&str, &str)], args: &Args) -> Setup {
    try_setup(dir, edits, args).unwrap_or_else(|e| panic!("{e}"))
}

/// arm-io on the harness with the simulated bus (module_kit::arm_rig: send, answer, take,
/// last, counters), and the folder of its candump log.
pub struct Rig {
    pub rig: ArmRig<ArmIo>,
    pub dir: tempfile::TempDir,
}

impl Deref for Rig {
    type Target = ArmRig<ArmIo>;
    fn deref(&self) -> &Self::Target {
        &self.rig
    }
}

impl DerefMut for Rig {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.rig
    }
}

impl Rig {
    /// Started and driven until Running (past its start-up and any approach move).
    pub fn try_new(
        mode: RunMode,
        args: impl FnOnce(&mut Args),
        edits: &[(&str, &str)],
    ) -> anyhow::Result<Rig> {
        Self::build(mode, args, edits, true)
    }

    /// Started only: the start-up (or the approach move) may still be going on.
    pub fn try_starting(
        mode: RunMode,
        args: impl FnOnce(&mut Args),
        edits: &[(&str, &str)],
    ) -> anyhow::Result<Rig> {
        Self::build(mode, args, edits, false)
    }

    fn build(
        mode: RunMode,
        args: impl FnOnce(&mut Args),
        edits: &[(&str, &str)],
        until_ready: bool,
    ) -> anyhow::Result<Rig> {
        let dir = tempfile::tempdir().unwrap();
        let mut a = sim_args(dir.path());
        args(&mut a);
        let setup = setup(dir.path(), edits, &a);
        let h = if until_ready {
            Harness::with_mode(setup, "arm-io", mode)?
        } else {
            Harness::starting(setup, "arm-io", mode)?
        };
        let channels: Vec<String> = ARMS
            .iter()
            .map(|a| format!("{}_STATUS", a.to_uppercase()))
            .collect();
        Ok(Rig {
            rig: ArmRig::new(h, &ARMS, &channels),
            dir,
        })
    }

    pub fn lockstep() -> Rig {
        Rig::try_new(RunMode::Lockstep, |_| {}, &[]).expect("arm-io starts")
    }

    pub fn realtime() -> Rig {
        Rig::try_new(RunMode::Realtime, |_| {}, &[]).expect("arm-io starts")
    }

    /// Position (rad) of simulated module `module` of arm `arm`.
    pub fn module_position(&self, arm: usize, module: u8) -> f64 {
        self.h
            .module()
            .sim_chain(arm)
            .unwrap()
            .module(module)
            .unwrap()
            .position()
    }

    /// The candump log so far (after the module flushed it: at stop).
    pub fn candump(&self) -> Vec<Record> {
        let text = std::fs::read_to_string(self.dir.path().join("bus.candump")).unwrap();
        read_log(text.as_bytes()).unwrap()
    }
}

/// Joint velocities with only joints 2 and 4 (the actuated ones) set.
pub fn v24(v2: f64, v4: f64) -> [f64; 7] {
    [0.0, v2, 0.0, v4, 0.0, 0.0, 0.0]
}
