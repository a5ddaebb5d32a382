//! arm-io's own config file (`config/arm-io/<scenario>.ron`): the CAN wiring of the arms this
//! process drives, and the validated [`Setup`] built from it, the scenario it names and the
//! command line.
//!
//! The file holds only what the scenario and the robot description do not: per arm the
//! interface, module 1's serial number, each joint's module id, sign and offset, the command
//! scheme and the driver's timeouts; the approach move's speed and tolerance; the lockstep
//! retry policy. Joint limits come from the robot description, the rate, actuated joints and
//! initial joints from the scenario.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_config::{Angle, ConfigError, FileSet, LoadedFile, Scenario};
use module_kit::channels;
use serde::Deserialize;

use crate::bus::Backoff;
use crate::driver::{ArmConfig, JointConfig};
use crate::protocol::ParamId;
use crate::sim::SimFault;

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmIoConfig {
    /// The scenario (robot, rate, actuated and initial joints), relative to this file.
    pub scenario: PathBuf,
    /// The arms this process drives (one process for both arms, or one per arm).
    pub arms: Vec<ArmWiring>,
    pub approach: ApproachConfig,
    pub lockstep: LockstepConfig,
    /// s, monotonic (real time): commands that arrive this soon after start-up (or a reset)
    /// are ignored, so nothing sent to an earlier run can move the arm.
    pub start_guard: f64,
}

/// One arm on its own bus.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmWiring {
    /// The arm's name in the robot description.
    pub name: String,
    /// SocketCAN interface (`can0`); with `--bus sim`, the simulated bus's name.
    pub interface: String,
    /// Serial number of module 1, which identifies the arm (parameter 0x1A).
    pub serial: u32,
    /// One entry per joint of the arm, in the robot description's order.
    pub joints: Vec<JointWiring>,
    /// `Step` (FSTEP_ACK of v·D in D each cycle, the dead-man) or `Velocity` (FVEL_ACK with the
    /// module watchdog).
    pub command: Scheme,
    /// How braked joints are polled: `ActualPosition` (0x3C) or `PositionStateDio` (0x62).
    pub braked_poll: BrakedPoll,
    /// rad/s², written to every module when given; otherwise the modules keep their own.
    #[serde(default)]
    pub max_acceleration: Option<Angle>,
    pub timeouts: Timeouts,
    /// bit/s, the interface's bitrate (set with `ip link`, never by the driver), for the bus
    /// load figure.
    pub bitrate: u32,
    /// Channel overrides; `<ARM>_STATUS` and `<ARM>_COMMAND` when absent.
    #[serde(default)]
    pub status_channel: Option<String>,
    #[serde(default)]
    pub command_channel: Option<String>,
}

/// How a joint angle maps to its module: `joint = sign · module + offset`.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointWiring {
    pub module: u8,
    pub sign: f64,
    pub offset: Angle,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Scheme {
    Step,
    Velocity,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum BrakedPoll {
    ActualPosition,
    PositionStateDio,
}

/// The driver's timeouts, seconds.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timeouts {
    /// A command older than this is stale: joints hold.
    pub command: f64,
    /// Every reply to a cycle's commands must be in within this (at most one period).
    pub reply: f64,
    /// Start-up: wait per request attempt.
    pub startup_reply: f64,
    /// Start-up: attempts per request before it is a fault.
    pub startup_attempts: u32,
}

/// The approach move (`--approach`): a slow joint-space move to the scenario's initial joints.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApproachConfig {
    /// Joint speed bound of the move (also within each joint's own limit).
    pub max_velocity: Angle,
    /// A joint this close to its initial angle needs no approach.
    pub tolerance: Angle,
}

/// Lockstep (`--bus sim` only): what to do when the commands for a status do not come.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockstepConfig {
    /// s, monotonic: wait before publishing the status again.
    pub retry_timeout: f64,
    /// Re-publications of one status before it is a fault.
    pub max_retries: u32,
}

/// Which bus the driver talks to.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum BusKind {
    /// The arms' SocketCAN interfaces (real time only).
    #[default]
    Socketcan,
    /// A simulated PowerCube chain per arm inside the process, on an in-memory bus.
    Sim,
}

/// Where the simulated modules stand when the process starts (`--bus sim`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum SimStart {
    /// At the scenario's initial joints (no approach needed).
    #[default]
    Initial,
    /// At module position 0, where homing leaves a real module (rehearses the approach).
    Home,
}

/// What a simulated module does with a step command arriving during another (`--sim-steps`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum SimSteps {
    /// The new step starts at once, from where the module is.
    #[default]
    Replace,
    /// The new step waits behind the one in progress (one deep), as RobWork documents.
    Buffer,
}

/// How simulated modules acknowledge reset, home and halt (`--sim-ack`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum SimAck {
    /// `[cmd]`, one byte.
    Short,
    /// `[cmd][0x64]`, two bytes.
    #[default]
    Long,
}

/// arm-io's command-line flags (besides the module contract's).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Args {
    /// The CAN side: the arms' SocketCAN interfaces, or a simulated module chain per arm
    /// in this process (lockstep with simulated time, or real time with --mode realtime).
    #[arg(long, value_enum, default_value = "socketcan")]
    pub bus: BusKind,
    /// Logs every CAN frame sent and received, candump -l format, to FILE (relative to the
    /// working folder) [default under `dualarm launch`: <run folder>/<name>.candump; else none].
    #[arg(long, value_name = "FILE")]
    pub candump: Option<PathBuf>,
    /// Before the run, move slowly to the scenario's initial joints, after a confirmation on
    /// the terminal.
    #[arg(long)]
    pub approach: bool,
    /// The approach move without asking (scripts; the operator has confirmed otherwise).
    #[arg(long, conflicts_with = "approach")]
    pub approach_confirmed: bool,
    /// Exit after the approach move (arms halted, brakes on) instead of running.
    #[arg(long)]
    pub approach_only: bool,
    #[command(flatten)]
    pub sim: SimArgs,
}

impl Args {
    /// Where the candump log goes: `--candump FILE` as given, else `<run_dir>/<name>.candump`
    /// when the launcher gave a run folder (`DUALARM_RUN_DIR`), else nowhere.
    pub fn candump_path(&self, run_dir: Option<&Path>, name: &str) -> Option<PathBuf> {
        self.candump
            .clone()
            .or_else(|| run_dir.map(|d| d.join(format!("{name}.candump"))))
    }
}

/// The simulated chain's flags (`--bus sim`), shared by the process and `probe`.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct SimArgs {
    /// With --bus sim: where the simulated modules start.
    #[arg(long = "sim-start", value_enum, default_value = "initial")]
    pub start: SimStart,
    /// With --bus sim: every simulated module answers this many seconds after a request (a
    /// slow chain; the driver's reply timeouts still apply).
    #[arg(long = "sim-reply-delay", value_name = "SECONDS", default_value = "0",
          value_parser = sim_reply_delay, allow_negative_numbers = true)]
    pub reply_delay: Duration,
    /// With --bus sim: the simulated modules are in their reference (homing) run for this many
    /// seconds after power-up; start-up waits for it.
    #[arg(long = "sim-homing-time", value_name = "SECONDS", default_value = "0",
          value_parser = sim_homing_time, allow_negative_numbers = true)]
    pub homing_time: Duration,
    /// With --bus sim: a step command arriving during another replaces it or waits behind it
    /// (docs/arm-io-can.md#stop-bound).
    #[arg(long = "sim-steps", value_enum, default_value = "replace")]
    pub steps: SimSteps,
    /// With --bus sim: reset, home and halt are acknowledged in one byte (`[cmd]`) or two
    /// (`[cmd][0x64]`).
    #[arg(long = "sim-ack", value_enum, default_value = "long")]
    pub ack: SimAck,
    /// With --bus sim: a fault of the simulated chain at SECONDS of arm-io's own clock (0: during
    /// start-up), in every module of every arm or in one module of one arm; KIND is error,
    /// no-reply, garbled, bus-off or slow-reply=DELAY (seconds). Repeatable.
    #[arg(long = "sim-fault", value_name = "KIND@SECONDS[:ARM:MODULE]", value_parser = sim_fault)]
    pub fault: Vec<SimFaultArg>,
    /// With --bus sim: the firmware version (parameter 0x1D) simulated module MODULE of arm ARM
    /// reports, e.g. left_arm:3=0x2517 (hex with 0x, or decimal). Repeatable.
    #[arg(long = "sim-firmware", value_name = "ARM:MODULE=VERSION", value_parser = sim_firmware)]
    pub firmware: Vec<SimModuleValue>,
    /// With --bus sim: the config word (parameter 0x39, and 0x1B as powered up) simulated
    /// module MODULE of arm ARM starts with, e.g. left_arm:3=0x08000000 (sync motion).
    /// Repeatable.
    #[arg(long = "sim-config-word", value_name = "ARM:MODULE=WORD", value_parser = sim_config_word)]
    pub config_word: Vec<SimModuleValue>,
}

/// One `--sim-firmware` or `--sim-config-word`: a value for module `module` of arm `arm`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimModuleValue {
    pub arm: String,
    pub module: u8,
    pub value: u32,
}

/// One `--sim-fault`: what, when (since arm-io started), and where (every module of every arm
/// when `None`).
#[derive(Debug, Clone, PartialEq)]
pub struct SimFaultArg {
    pub fault: SimFault,
    pub at: Duration,
    pub target: Option<(String, u8)>,
}
/// Longest `--sim-fault` time.
pub const MAX_SIM_FAULT_TIME: f64 = 86_400.0;

fn sim_fault(text: &str) -> Result<SimFaultArg, String> {
    let (kind, rest) = text
        .split_once('@')
        .ok_or_else(|| format!("`{text}`: expected KIND@SECONDS[:ARM:MODULE]"))?;
    let fault = match kind.split_once('=') {
        None => match kind {
            "error" => SimFault::Error,
            "no-reply" => SimFault::NoReply,
            "garbled" => SimFault::Garbled,
            "bus-off" => SimFault::BusOff,
            _ => {
                return Err(format!(
                    "`{kind}`: KIND is error, no-reply, garbled, bus-off or slow-reply=DELAY"
                ));
            }
        },
        Some(("slow-reply", delay)) => SimFault::SlowReply(
            seconds(delay, MAX_SIM_REPLY_DELAY).map_err(|e| format!("slow-reply delay: {e}"))?,
        ),
        Some(_) => {
            return Err(format!(
                "`{kind}`: KIND is error, no-reply, garbled, bus-off or slow-reply=DELAY"
            ));
        }
    };
    let mut parts = rest.split(':');
    let at = seconds(parts.next().unwrap_or(""), MAX_SIM_FAULT_TIME)?;
    let target = match (parts.next(), parts.next(), parts.next()) {
        (None, _, _) => None,
        (Some(arm), Some(module), None) if !arm.is_empty() => {
            let module: u8 = module
                .parse()
                .ok()
                .filter(|m| (1..=31).contains(m))
                .ok_or_else(|| format!("`{module}`: a module id is 1..31"))?;
            Some((arm.to_string(), module))
        }
        _ => return Err(format!("`{text}`: expected KIND@SECONDS[:ARM:MODULE]")),
    };
    if fault == SimFault::BusOff && target.is_some() {
        return Err("bus-off is the whole bus's: give no ARM:MODULE".to_string());
    }
    Ok(SimFaultArg { fault, at, target })
}

/// Longest `--sim-reply-delay`: a module that takes longer is no module (start-up waits at most
/// 1 s per request).
pub const MAX_SIM_REPLY_DELAY: f64 = 1.0;
/// Longest `--sim-homing-time`.
pub const MAX_SIM_HOMING_TIME: f64 = 600.0;

/// Seconds from the command line: finite, in [0, max].
fn seconds(text: &str, max: f64) -> Result<Duration, String> {
    let s: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number of seconds"))?;
    if !(s.is_finite() && (0.0..=max).contains(&s)) {
        return Err(format!("must be in [0, {max}] s, got {text}"));
    }
    Ok(Duration::from_secs_f64(s))
}

fn sim_reply_delay(text: &str) -> Result<Duration, String> {
    seconds(text, MAX_SIM_REPLY_DELAY)
}

fn sim_homing_time(text: &str) -> Result<Duration, String> {
    seconds(text, MAX_SIM_HOMING_TIME)
}

/// `ARM:MODULE=VALUE` with VALUE at most `max` (hex with `0x`, or decimal).
fn sim_module_value(text: &str, what: &str, max: u32) -> Result<SimModuleValue, String> {
    let form = || format!("`{text}`: expected ARM:MODULE={what}");
    let (target, value) = text.split_once('=').ok_or_else(form)?;
    let (arm, module) = target.split_once(':').ok_or_else(form)?;
    if arm.is_empty() {
        return Err(form());
    }
    let module: u8 = module
        .parse()
        .ok()
        .filter(|m| (1..=31).contains(m))
        .ok_or_else(|| format!("`{module}`: a module id is 1..31"))?;
    let value = value.trim();
    let parsed = match value
        .strip_prefix("0x")
        .or_else(|| value.strip_prefix("0X"))
    {
        Some(hex) => u32::from_str_radix(hex, 16).ok(),
        None => value.parse::<u32>().ok(),
    };
    let value = parsed
        .filter(|v| *v <= max)
        .ok_or_else(|| format!("`{value}`: {what} is 0..={max:#x} (hex with 0x, or decimal)"))?;
    Ok(SimModuleValue {
        arm: arm.to_string(),
        module,
        value,
    })
}

fn sim_firmware(text: &str) -> Result<SimModuleValue, String> {
    sim_module_value(text, "VERSION", u32::from(u16::MAX))
}

fn sim_config_word(text: &str) -> Result<SimModuleValue, String> {
    sim_module_value(text, "WORD", u32::MAX)
}

impl Args {
    /// An approach was asked for, confirmed or not.
    pub fn approach_requested(&self) -> bool {
        self.approach || self.approach_confirmed
    }
}

impl SimArgs {
    /// A flag of the simulated chain given with another bus than `bus`.
    pub fn given_without_sim(&self, bus: BusKind) -> Option<&'static str> {
        if bus == BusKind::Sim {
            return None;
        }
        [
            (!self.reply_delay.is_zero(), "--sim-reply-delay"),
            (!self.homing_time.is_zero(), "--sim-homing-time"),
            (self.steps != SimSteps::default(), "--sim-steps"),
            (self.ack != SimAck::default(), "--sim-ack"),
            (!self.fault.is_empty(), "--sim-fault"),
            (!self.firmware.is_empty(), "--sim-firmware"),
            (!self.config_word.is_empty(), "--sim-config-word"),
        ]
        .into_iter()
        .find_map(|(given, flag)| given.then_some(flag))
    }

    /// Every ARM:MODULE named by `--sim-fault`, `--sim-firmware` and `--sim-config-word` is a
    /// module of an arm in `setups`; else the flag and what it named.
    pub fn check_targets(&self, setups: &[ArmSetup]) -> Result<(), String> {
        let named = self
            .fault
            .iter()
            .filter_map(|f| {
                f.target
                    .as_ref()
                    .map(|(a, m)| ("--sim-fault", a.as_str(), *m))
            })
            .chain(
                self.firmware
                    .iter()
                    .map(|v| ("--sim-firmware", v.arm.as_str(), v.module)),
            )
            .chain(
                self.config_word
                    .iter()
                    .map(|v| ("--sim-config-word", v.arm.as_str(), v.module)),
            );
        for (flag, arm, module) in named {
            let Some(setup) = setups.iter().find(|s| s.name == arm) else {
                let arms: Vec<&str> = setups.iter().map(|s| s.name.as_str()).collect();
                return Err(format!(
                    "{flag}: no arm `{arm}` in this arm-io's config (its arms: {})",
                    arms.join(", ")
                ));
            };
            if !setup.driver.joints.iter().any(|j| j.module == module) {
                return Err(format!("{flag}: arm `{arm}` has no module {module}"));
            }
        }
        Ok(())
    }

    /// The `--sim-firmware` of module `module` of arm `arm`, the last one given.
    pub fn firmware_of(&self, arm: &str, module: u8) -> Option<u16> {
        Self::value_of(&self.firmware, arm, module).and_then(|v| u16::try_from(v).ok())
    }

    /// The `--sim-config-word` of module `module` of arm `arm`, the last one given.
    pub fn config_word_of(&self, arm: &str, module: u8) -> Option<u32> {
        Self::value_of(&self.config_word, arm, module)
    }

    fn value_of(values: &[SimModuleValue], arm: &str, module: u8) -> Option<u32> {
        values
            .iter()
            .rev()
            .find(|v| v.arm == arm && v.module == module)
            .map(|v| v.value)
    }
}

/// One arm, validated, in SI units.
#[derive(Debug, Clone)]
pub struct ArmSetup {
    pub name: String,
    /// Index of the arm in the robot description.
    pub robot_index: usize,
    pub interface: String,
    pub serial: u32,
    pub status_channel: String,
    pub command_channel: String,
    /// The driver's configuration: wiring, the robot's limits, actuated joints, timeouts.
    pub driver: ArmConfig,
    /// rad, the scenario's initial joints.
    pub initial_q: Vec<f64>,
}

impl ArmSetup {
    pub fn joint_count(&self) -> usize {
        self.driver.joints.len()
    }

    pub fn actuated(&self) -> impl Iterator<Item = bool> + '_ {
        self.driver.joints.iter().map(|j| j.actuated)
    }
}

/// The approach move's settings, rad and rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachSettings {
    pub max_velocity: f64,
    pub tolerance: f64,
}

/// Everything arm-io needs, validated.
#[derive(Debug, Clone)]
pub struct Setup {
    /// This process's arms, in the order of the config file.
    pub arms: Vec<ArmSetup>,
    /// The scenario's control period.
    pub period: Duration,
    /// µs, the period as an exact integer: lockstep utime = steps · period_us.
    pub period_us: i64,
    pub start_guard: Duration,
    pub retry_timeout: Duration,
    pub max_retries: u32,
    pub approach: ApproachSettings,
    pub args: Args,
}

/// The period in whole µs, if 1e6 / rate is one (to a relative 1e-9).
fn exact_period_us(control_rate: f64) -> Option<i64> {
    let us = 1e6 / control_rate;
    let rounded = us.round();
    (us.is_finite() && rounded >= 1.0 && (us - rounded).abs() <= 1e-9 * rounded)
        .then_some(rounded as i64)
}

/// Longest accepted timeout (s): anything longer is a typo, not a setting.
const MAX_TIMEOUT: f64 = 3600.0;
const MAX_RETRIES: u32 = 100_000;
/// Above this estimated bus load a cycle's frames would not reliably fit one period.
const MAX_BUS_LOAD: f64 = 0.8;

impl ArmIoConfig {
    /// Loads the scenario through `files` and validates everything.
    pub fn into_setup(
        self,
        args: &Args,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        let scenario = Scenario::load(files, file.resolve(&self.scenario))?;
        let Some(period_us) = exact_period_us(scenario.spec.control_rate) else {
            let mut v = scenario.file.validator();
            v.error(
                "control_rate",
                format!(
                    "arm-io needs a period of a whole number of microseconds, but 1e6 / {} Hz \
                     = {} µs",
                    scenario.spec.control_rate,
                    1e6 / scenario.spec.control_rate
                ),
            );
            v.finish()?;
            return Err(ConfigError::file(&scenario.file.path, "control_rate"));
        };
        let period = Duration::from_micros(period_us as u64);
        let period_s = period.as_secs_f64();

        let mut v = file.validator();
        let timeout_ok = |x: f64| x.is_finite() && x > 0.0 && x <= MAX_TIMEOUT;
        v.check(
            self.start_guard.is_finite() && (0.0..=60.0).contains(&self.start_guard),
            "start_guard",
            || format!("must be in [0, 60] s, got {}", self.start_guard),
        );
        v.check(
            timeout_ok(self.lockstep.retry_timeout),
            "lockstep.retry_timeout",
            || {
                format!(
                    "must be in (0, {MAX_TIMEOUT}] s, got {}",
                    self.lockstep.retry_timeout
                )
            },
        );
        v.check(
            (1..=MAX_RETRIES).contains(&self.lockstep.max_retries),
            "lockstep.max_retries",
            || {
                format!(
                    "must be in [1, {MAX_RETRIES}], got {}",
                    self.lockstep.max_retries
                )
            },
        );
        let approach = ApproachSettings {
            max_velocity: self.approach.max_velocity.radians(),
            tolerance: self.approach.tolerance.radians(),
        };
        v.check(
            approach.max_velocity.is_finite()
                && approach.max_velocity > 0.0
                && approach.max_velocity <= 30f64.to_radians(),
            "approach.max_velocity",
            || "must be in (0, 30] deg/s: the approach is a slow move".to_string(),
        );
        v.check(
            approach.tolerance.is_finite()
                && approach.tolerance > 0.0
                && approach.tolerance <= 5f64.to_radians(),
            "approach.tolerance",
            || "must be in (0, 5] deg".to_string(),
        );
        v.check(!self.arms.is_empty(), "arms", || {
            "lists no arm: name at least one arm of the robot".to_string()
        });

        let robot = &scenario.robot;
        let mut arms: Vec<ArmSetup> = Vec::new();
        let mut interfaces: BTreeMap<&str, String> = BTreeMap::new();
        let mut serials: BTreeMap<u32, String> = BTreeMap::new();
        for (i, wiring) in self.arms.iter().enumerate() {
            let key = |k: &str| format!("arms[{i}].{k}");
            let Some(robot_index) = robot.arm_index(&wiring.name) else {
                v.error(
                    key("name"),
                    format!(
                        "robot `{}` has no arm `{}`; its arms: {}",
                        robot.name(),
                        wiring.name,
                        robot.arm_names().join(", ")
                    ),
                );
                continue;
            };
            if arms.iter().any(|a| a.name == wiring.name) {
                v.error(
                    key("name"),
                    format!("arm `{}` is listed twice", wiring.name),
                );
                continue;
            }
            if let Some(other) = interfaces.insert(&wiring.interface, wiring.name.clone()) {
                v.error(
                    key("interface"),
                    format!(
                        "`{}` is also the interface of {other}: one bus per arm",
                        wiring.interface
                    ),
                );
            }
            v.check(
                !wiring.interface.trim().is_empty(),
                key("interface"),
                || "must not be empty".to_string(),
            );
            if let Some(other) = serials.insert(wiring.serial, wiring.name.clone()) {
                v.error(
                    key("serial"),
                    format!("{} is also the serial of {other}", wiring.serial),
                );
            }
            let arm = &robot.arms()[robot_index];
            let n = arm.joint_count();
            if wiring.joints.len() != n {
                v.error(
                    key("joints"),
                    format!(
                        "arm `{}` has {n} joints in the robot description, the wiring lists {}",
                        wiring.name,
                        wiring.joints.len()
                    ),
                );
                continue;
            }
            let mut modules_seen = [false; 32];
            for (j, jw) in wiring.joints.iter().enumerate() {
                let jkey = |k: &str| format!("arms[{i}].joints[{j}].{k}");
                if !(1..=31).contains(&jw.module) {
                    v.error(
                        jkey("module"),
                        format!("module ids are 1..=31, got {}", jw.module),
                    );
                } else if std::mem::replace(&mut modules_seen[usize::from(jw.module)], true) {
                    v.error(
                        jkey("module"),
                        format!("module {} is wired to two joints", jw.module),
                    );
                }
                v.check(jw.sign == 1.0 || jw.sign == -1.0, jkey("sign"), || {
                    format!("must be 1 or -1, got {}", jw.sign)
                });
                let offset = jw.offset.radians();
                v.check(
                    offset.is_finite() && offset.abs() <= 2.0 * std::f64::consts::PI,
                    jkey("offset"),
                    || format!("must be within ±360°, got {:?}", jw.offset),
                );
            }
            if !modules_seen[1] {
                v.error(
                    key("joints"),
                    "no joint is module 1, whose serial number identifies the arm",
                );
            }
            let t = &wiring.timeouts;
            v.check(
                t.reply.is_finite() && t.reply > 0.0 && t.reply <= period_s,
                key("timeouts.reply"),
                || {
                    format!(
                        "must be in (0, {period_s}] s (the scenario's period: replies come \
                         within one cycle), got {}",
                        t.reply
                    )
                },
            );
            v.check(
                t.command.is_finite() && t.command >= 2.0 * period_s && t.command <= 1.0,
                key("timeouts.command"),
                || {
                    format!(
                        "must be in [{} s, 1 s] (at least two periods; a stale command must \
                         stop the arm soon), got {}",
                        2.0 * period_s,
                        t.command
                    )
                },
            );
            v.check(
                t.startup_reply.is_finite() && t.startup_reply > 0.0 && t.startup_reply <= 1.0,
                key("timeouts.startup_reply"),
                || format!("must be in (0, 1] s, got {}", t.startup_reply),
            );
            v.check(
                (1..=10).contains(&t.startup_attempts),
                key("timeouts.startup_attempts"),
                || format!("must be in [1, 10], got {}", t.startup_attempts),
            );
            v.check(
                (10_000..=1_000_000).contains(&wiring.bitrate),
                key("bitrate"),
                || format!("must be in [10000, 1000000] bit/s, got {}", wiring.bitrate),
            );
            let max_acceleration = wiring.max_acceleration.map(Angle::radians);
            if let Some(a) = max_acceleration {
                v.check(a.is_finite() && a > 0.0, key("max_acceleration"), || {
                    format!("must be > 0, got {a} rad/s²")
                });
            }
            if !v.is_ok() {
                continue;
            }

            let limits = arm.limits();
            let actuated = &scenario.actuated[robot_index];
            let joints = wiring
                .joints
                .iter()
                .enumerate()
                .map(|(j, jw)| JointConfig {
                    module: jw.module,
                    sign: jw.sign,
                    offset: jw.offset.radians(),
                    actuated: actuated[j],
                    min_position: limits.position_min()[j],
                    max_position: limits.position_max()[j],
                    max_velocity: limits.velocity_max()[j],
                    max_acceleration,
                })
                .collect();
            let mut driver = ArmConfig::new(&wiring.name, joints);
            driver.expected_serial = Some(wiring.serial);
            driver.scheme = match wiring.command {
                Scheme::Step => crate::CommandScheme::Step,
                Scheme::Velocity => crate::CommandScheme::Velocity,
            };
            driver.period = period;
            driver.reply_timeout = Duration::from_secs_f64(t.reply);
            driver.command_timeout = Duration::from_secs_f64(t.command);
            driver.startup_reply_timeout = Duration::from_secs_f64(t.startup_reply);
            driver.startup_attempts = t.startup_attempts;
            driver.braked_poll = match wiring.braked_poll {
                BrakedPoll::ActualPosition => ParamId::ActualPosition,
                BrakedPoll::PositionStateDio => ParamId::PositionStateDio,
            };
            driver.bitrate = wiring.bitrate;
            driver.cycle_backoff = Backoff::CYCLE;
            driver.halt_backoff = Backoff::HALT;
            if let Err(e) = driver.validate() {
                v.error(key("name"), e.to_string());
                continue;
            }
            match driver.estimated_bus_load() {
                Ok(load) if load <= MAX_BUS_LOAD => {}
                Ok(load) => v.error(
                    key("command"),
                    format!(
                        "one cycle's frames need {:.0} % of the {} bit/s bus at {} Hz (at most \
                         {:.0} %): lower the scenario's rate or actuate fewer joints",
                        100.0 * load,
                        wiring.bitrate,
                        scenario.spec.control_rate,
                        100.0 * MAX_BUS_LOAD
                    ),
                ),
                Err(e) => v.error(key("joints"), e.to_string()),
            }
            let pick = |given: &Option<String>, default: String| given.clone().unwrap_or(default);
            arms.push(ArmSetup {
                name: wiring.name.clone(),
                robot_index,
                interface: wiring.interface.clone(),
                serial: wiring.serial,
                status_channel: pick(&wiring.status_channel, channels::arm_status(&wiring.name)),
                command_channel: pick(&wiring.command_channel, channels::arm_command(&wiring.name)),
                driver,
                initial_q: scenario.initial_q[robot_index].clone(),
            });
        }
        // A default channel is not in the file: its errors are located at the arm's name.
        let keyed: Vec<(String, &str)> = arms
            .iter()
            .flat_map(|arm| {
                let w = self
                    .arms
                    .iter()
                    .position(|w| w.name == arm.name)
                    .unwrap_or(0);
                let wiring = &self.arms[w];
                let key = |what: &str, written: bool| {
                    if written {
                        format!("arms[{w}].{what}")
                    } else {
                        format!("arms[{w}].name")
                    }
                };
                [
                    (
                        key("status_channel", wiring.status_channel.is_some()),
                        arm.status_channel.as_str(),
                    ),
                    (
                        key("command_channel", wiring.command_channel.is_some()),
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
            period_us,
            start_guard: Duration::from_secs_f64(self.start_guard),
            retry_timeout: Duration::from_secs_f64(self.lockstep.retry_timeout),
            max_retries: self.lockstep.max_retries,
            approach,
            args: args.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_microsecond_periods() {
        assert_eq!(exact_period_us(100.0), Some(10_000));
        assert_eq!(exact_period_us(5000.0), Some(200));
        assert_eq!(exact_period_us(3000.0), None);
    }

    #[test]
    fn the_candump_goes_to_the_run_folder_unless_a_file_is_given() {
        let run = Path::new("/runs/20261221-020000-robot");
        let mut args = Args::default();
        assert_eq!(args.candump_path(None, "arm-io"), None);
        assert_eq!(
            args.candump_path(Some(run), "arm-io"),
            Some(run.join("arm-io.candump"))
        );
        args.candump = Some(PathBuf::from("bus.candump"));
        assert_eq!(
            args.candump_path(Some(run), "arm-io"),
            Some(PathBuf::from("bus.candump"))
        );
        assert_eq!(
            args.candump_path(None, "arm-io"),
            Some(PathBuf::from("bus.candump"))
        );
    }
}
