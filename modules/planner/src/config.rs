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
        for (key, name) in [
            ("channels.ee_state", &c.ee_state),
            ("channels.command", &c.command),
            ("channels.status", &c.status),
        ] {
            v.check(!name.trim().is_empty(), key, || {
                "a channel name cannot be empty".into()
            });
        }
        v.check(c.command != c.ee_state, "channels.command", || {
            format!("`{}` is also the input channel", c.command)
        });
        v.check(c.status != c.ee_state, "channels.status", || {
            format!("`{}` is also the input channel", c.status)
        });
        v.check(c.status != c.command, "channels.status", || {
            format!("`{}` is also the command channel", c.status)
        });
        v.finish()?;
        let scenario = Scenario::load(files, file.resolve(&config.scenario))?;
        Ok(Setup {
            scenario,
            channels: config.channels,
        })
    }
}
