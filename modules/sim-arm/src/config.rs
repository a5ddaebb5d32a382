//! sim-arm's own config file (`config/sim-arm/<scenario>.ron`) and the validated [`Setup`]
//! built from it and the scenario it names.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Duration;

use dualarm_config::{ConfigError, FileSet, LoadedFile, Scenario};
use module_kit::channels;
use serde::Deserialize;

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimArmConfig {
    /// The scenario (robot, rate, initial joints, actuated joints), relative to this file.
    pub scenario: PathBuf,
    /// s, monotonic (lockstep): how long to wait for the commands answering a status before
    /// publishing it again.
    pub retry_timeout: f64,
    /// Lockstep: re-publications of one status before sim-arm faults.
    pub max_retries: u32,
    /// s, monotonic (real time): the watchdog zeroes an arm's velocity when its last valid
    /// command is older than this.
    pub command_timeout: f64,
    /// Test hooks (fault injection); empty by default.
    #[serde(default)]
    pub inject: Inject,
    /// Channel names; the architecture's defaults when absent.
    #[serde(default)]
    pub channels: Channels,
}

/// Fault injection for tests of the retry path.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inject {
    /// The first command (of any arm) answering each of these arm seqs is dropped as if lost
    /// on the wire.
    #[serde(default)]
    pub ignore_first_command_for_seqs: Vec<i64>,
}

/// Channel overrides.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channels {
    /// Per arm name of the robot description; arms not listed keep `<ARM>_STATUS` and
    /// `<ARM>_COMMAND`.
    #[serde(default)]
    pub arms: BTreeMap<String, ArmChannels>,
}

/// One arm's channels.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmChannels {
    #[serde(default)]
    pub status: Option<String>,
    #[serde(default)]
    pub command: Option<String>,
}

/// One simulated arm, in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSetup {
    pub name: String,
    pub status_channel: String,
    pub command_channel: String,
    /// rad.
    pub initial_q: Vec<f64>,
    /// rad.
    pub position_min: Vec<f64>,
    pub position_max: Vec<f64>,
    /// rad/s, > 0.
    pub velocity_max: Vec<f64>,
    /// Per joint: moves (true) or braked.
    pub actuated: Vec<bool>,
}

/// Everything sim-arm needs, validated.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Robot order (agent i of the planner is `arms[i]`).
    pub arms: Vec<ArmSetup>,
    /// s, the scenario's period (1 / control_rate), used as is for lockstep steps.
    pub period: f64,
    /// µs, the same period as an exact integer: lockstep utime = steps · period_us.
    pub period_us: i64,
    pub retry_timeout: Duration,
    pub max_retries: u32,
    pub command_timeout: Duration,
    pub drop_first_command_for_seqs: BTreeSet<i64>,
}

/// The period in whole µs, if 1e6 / rate is one (to a relative 1e-9).
pub fn exact_period_us(control_rate: f64) -> Option<i64> {
    let us = 1e6 / control_rate;
    let rounded = us.round();
    (us.is_finite() && rounded >= 1.0 && (us - rounded).abs() <= 1e-9 * rounded)
        .then_some(rounded as i64)
}

/// Longest accepted timeout (s): anything longer is a typo, not a setting.
const MAX_TIMEOUT: f64 = 3600.0;
/// Most retries of one status (at any sensible timeout, hours of waiting).
const MAX_RETRIES: u32 = 100_000;

impl SimArmConfig {
    /// Loads the scenario through `files` and validates everything.
    pub fn into_setup(self, file: &LoadedFile, files: &mut FileSet) -> Result<Setup, ConfigError> {
        let scenario = Scenario::load(files, file.resolve(&self.scenario))?;

        let period_us = exact_period_us(scenario.spec.control_rate);
        if period_us.is_none() {
            let mut v = scenario.file.validator();
            v.error(
                "control_rate",
                format!(
                    "sim-arm needs a period of a whole number of microseconds (utime = steps \
                     · period), but 1e6 / {} Hz = {} µs",
                    scenario.spec.control_rate,
                    1e6 / scenario.spec.control_rate
                ),
            );
            v.finish()?;
        }
        let period = scenario.period;

        let mut v = file.validator();
        v.check(
            self.retry_timeout.is_finite()
                && self.retry_timeout > 0.0
                && self.retry_timeout <= MAX_TIMEOUT,
            "retry_timeout",
            || {
                format!(
                    "must be in (0, {MAX_TIMEOUT}] s, got {}",
                    self.retry_timeout
                )
            },
        );
        v.check(
            (1..=MAX_RETRIES).contains(&self.max_retries),
            "max_retries",
            || {
                format!(
                    "must be in [1, {MAX_RETRIES}] (the retry is what recovers a lost \
                     command), got {}",
                    self.max_retries
                )
            },
        );
        v.check(
            self.command_timeout.is_finite()
                && self.command_timeout >= 2.0 * period
                && self.command_timeout <= MAX_TIMEOUT,
            "command_timeout",
            || {
                format!(
                    "must be in [{} s, {MAX_TIMEOUT} s] (at least two periods of the \
                     scenario's {} Hz: commands come once per period), got {}",
                    2.0 * period,
                    scenario.spec.control_rate,
                    self.command_timeout
                )
            },
        );
        let mut drop = BTreeSet::new();
        for (i, &seq) in self.inject.ignore_first_command_for_seqs.iter().enumerate() {
            let key = format!("inject.ignore_first_command_for_seqs[{i}]");
            if seq < 0 {
                v.error(key, format!("seqs start at 0, got {seq}"));
            } else if !drop.insert(seq) {
                v.error(key, format!("seq {seq} is listed twice"));
            }
        }

        let robot = &scenario.robot;
        for name in self.channels.arms.keys() {
            v.check(
                robot.arm(name).is_some(),
                format!("channels.arms.{name}"),
                || {
                    format!(
                        "robot `{}` has no arm `{name}`; its arms: {}",
                        robot.name(),
                        robot.arm_names().join(", ")
                    )
                },
            );
        }
        let mut arms = Vec::new();
        for (i, arm) in robot.arms().iter().enumerate() {
            let given = self.channels.arms.get(arm.name());
            let pick = |c: Option<&String>, default: String| c.cloned().unwrap_or(default);
            let status_channel = pick(
                given.and_then(|c| c.status.as_ref()),
                channels::arm_status(arm.name()),
            );
            let command_channel = pick(
                given.and_then(|c| c.command.as_ref()),
                channels::arm_command(arm.name()),
            );
            let limits = arm.limits();
            arms.push(ArmSetup {
                name: arm.name().to_string(),
                status_channel,
                command_channel,
                initial_q: scenario.initial_q[i].clone(),
                position_min: limits.position_min().to_vec(),
                position_max: limits.position_max().to_vec(),
                velocity_max: limits.velocity_max().to_vec(),
                actuated: scenario.actuated[i].clone(),
            });
        }
        let keyed: Vec<(String, &str)> = arms
            .iter()
            .flat_map(|arm| {
                [
                    (
                        format!("channels.arms.{}.status", arm.name),
                        arm.status_channel.as_str(),
                    ),
                    (
                        format!("channels.arms.{}.command", arm.name),
                        arm.command_channel.as_str(),
                    ),
                ]
            })
            .collect();
        v.channel_names(&keyed);
        v.finish()?;
        Ok(Setup {
            arms,
            period,
            period_us: period_us.unwrap_or(1),
            retry_timeout: Duration::from_secs_f64(self.retry_timeout),
            max_retries: self.max_retries,
            command_timeout: Duration::from_secs_f64(self.command_timeout),
            drop_first_command_for_seqs: drop,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_microsecond_periods() {
        assert_eq!(exact_period_us(5000.0), Some(200));
        assert_eq!(exact_period_us(100.0), Some(10_000));
        assert_eq!(exact_period_us(1.0), Some(1_000_000));
        assert_eq!(exact_period_us(1e6), Some(1));
        assert_eq!(exact_period_us(3000.0), None, "333.33 µs");
        assert_eq!(exact_period_us(7.0), None);
        assert_eq!(exact_period_us(2e6), None, "0.5 µs");
    }
}
