//! The kinematics module's config file (`config/kinematics/<scenario>.ron`) and what
//! `configure` resolves it into.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use dualarm_config::{ConfigError, FileSet, LoadedFile, Scenario};
use serde::Deserialize;

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicsConfig {
    /// The scenario (robot description and its arm order), relative to this file.
    pub scenario: PathBuf,
    /// s, real-time mode only: a set of arm statuses is refused when any of them was
    /// received longer ago than this (monotonic clock). Lockstep never looks at it.
    pub max_status_age: f64,
    #[serde(default)]
    pub channels: ChannelsConfig,
}

/// Channel names; each defaults to the architecture's name.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelsConfig {
    /// Output [default `EE_STATE`].
    #[serde(default)]
    pub ee_state: Option<String>,
    /// Status channel per arm name [default `<ARM>_STATUS`, e.g. `LEFT_ARM_STATUS`].
    #[serde(default)]
    pub arm_status: BTreeMap<String, String>,
}

/// Everything the module needs, validated.
#[derive(Debug, Clone)]
pub struct Setup {
    pub scenario: Scenario,
    pub max_status_age: Duration,
    /// Channel of each arm's status, robot order.
    pub status_channels: Vec<String>,
    pub ee_state_channel: String,
}

/// s: a staleness limit beyond an hour protects nothing; a larger value is a typo.
const MAX_STATUS_AGE_LIMIT: f64 = 3600.0;

impl KinematicsConfig {
    /// Loads the scenario through `files` and validates this file's values.
    pub fn resolve(self, file: &LoadedFile, files: &mut FileSet) -> Result<Setup, ConfigError> {
        let mut v = file.validator();
        let max_status_age = Some(self.max_status_age)
            .filter(|age| *age > 0.0 && *age <= MAX_STATUS_AGE_LIMIT)
            .and_then(|age| Duration::try_from_secs_f64(age).ok());
        v.check(max_status_age.is_some(), "max_status_age", || {
            format!(
                "must be > 0 s and at most {MAX_STATUS_AGE_LIMIT} s, got {}",
                self.max_status_age
            )
        });
        // This file's own errors come first; the scenario's are located in its own file.
        let scenario = match Scenario::load(files, file.resolve(&self.scenario)) {
            Ok(s) => s,
            Err(e) => return Err(v.into_errors().into_iter().next().unwrap_or(e)),
        };

        let arms = scenario.robot.arms();
        for name in self.channels.arm_status.keys() {
            if scenario.robot.arm(name).is_none() {
                v.error(
                    "channels.arm_status",
                    format!(
                        "unknown arm `{name}`; the robot's arms are {}",
                        scenario.robot.arm_names().join(", ")
                    ),
                );
            }
        }
        let status_channels: Vec<String> = arms
            .iter()
            .map(|arm| {
                self.channels
                    .arm_status
                    .get(arm.name())
                    .cloned()
                    .unwrap_or_else(|| arm.status_channel())
            })
            .collect();
        let ee_state_channel = self
            .channels
            .ee_state
            .clone()
            .unwrap_or_else(|| module_kit::channels::EE_STATE.to_string());

        let mut all: Vec<(&str, &str)> = vec![("channels.ee_state", ee_state_channel.as_str())];
        all.extend(
            status_channels
                .iter()
                .map(|c| ("channels.arm_status", c.as_str())),
        );
        v.channel_names(&all);
        v.finish()?;
        Ok(Setup {
            scenario,
            max_status_age: max_status_age.unwrap_or_default(),
            status_channels,
            ee_state_channel,
        })
    }
}
