//! The planner module's own config file (`config/planner/<scenario>.ron`): the scenario's path
//! and the channel names. Everything about the run itself (robot, gains, bounds, obstacles,
//! goal tolerance) comes from the scenario, the single source of truth.

use std::path::PathBuf;

use dualarm_config::{ConfigError, FileSet, LoadedFile, Scenario};
use module_kit::channels;
use serde::Deserialize;

/// `config/planner/*.ron` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Scenario file, relative to this config file (`../scenarios/thesis-sim.ron`).
    pub scenario: PathBuf,
    /// Channel names; the architecture's defaults when left out.
    #[serde(default)]
    pub channels: Channels,
}

/// The channels the planner reads and writes.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Channels {
    /// Input: every end-effector's state (kinematics).
    pub ee_state: String,
    /// Output: the 3-D velocity per end-effector (joint-resolution).
    pub command: String,
    /// Output: the planner's view of each step.
    pub status: String,
}

impl Default for Channels {
    fn default() -> Self {
        Channels {
            ee_state: channels::EE_STATE.to_string(),
            command: channels::EE_VELOCITY_COMMAND.to_string(),
            status: channels::PLANNER_STATUS.to_string(),
        }
    }
}

/// Everything the module needs, resolved and validated.
#[derive(Debug, Clone)]
pub struct Setup {
    pub scenario: Scenario,
    pub channels: Channels,
}

impl Setup {
    /// Loads the scenario the config names (through `files`) and checks the channel names.
    pub fn load(
        config: PlannerConfig,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        let mut v = file.validator();
        let c = &config.channels;
        v.channel_names(&[
            ("channels.ee_state", c.ee_state.as_str()),
            ("channels.command", c.command.as_str()),
            ("channels.status", c.status.as_str()),
        ]);
        v.finish()?;
        let scenario = Scenario::load(files, file.resolve(&config.scenario))?;
        Ok(Setup {
            scenario,
            channels: config.channels,
        })
    }
}
