//! The driver's typed configuration: CAN wiring and limits of one arm.

use std::time::Duration;

use crate::bus::Backoff;
use crate::frame::CanFrame;
use crate::frame::FrameError;
use crate::protocol::CodecError;
use crate::protocol::{ModuleId, Motion, ParamId, Request};

/// An [`ArmConfig`] the driver cannot run (the driver configuration's errors).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid arm-io configuration: arm {arm:?}: {problem}")]
pub struct ArmConfigError {
    pub arm: String,
    pub problem: ConfigProblem,
}

/// What is wrong with an [`ArmConfig`]; joints count from 1.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigProblem {
    #[error("no joints")]
    NoJoints,
    #[error("joint {joint}: {source}")]
    Module { joint: usize, source: CodecError },
    #[error("joint {joint}: module {module} is used twice")]
    ModuleUsedTwice { joint: usize, module: ModuleId },
    #[error("joint {joint}: sign {sign} is not +1 or -1")]
    Sign { joint: usize, sign: f64 },
    #[error("joint {joint}: offset {offset} is not finite")]
    Offset { joint: usize, offset: f64 },
    #[error("joint {joint}: limits [{min}, {max}] rad")]
    Limits { joint: usize, min: f64, max: f64 },
    #[error("joint {joint}: max velocity {value} rad/s")]
    MaxVelocity { joint: usize, value: f64 },
    #[error("joint {joint}: max acceleration {value} rad/s²")]
    MaxAcceleration { joint: usize, value: f64 },
    #[error("an expected serial needs module 1, which identifies the arm")]
    SerialNeedsModule1,
    #[error("period {0:?} outside (0, 1 s]")]
    Period(Duration),
    #[error("reply timeout {0:?} outside (0, period]")]
    ReplyTimeout(Duration),
    #[error("command timeout is zero")]
    CommandTimeout,
    #[error("start-up needs a reply timeout and at least one attempt")]
    Startup,
    #[error("homing timeout {0:?} beyond an hour")]
    HomingTimeout(Duration),
    #[error("braked joints are polled with 0x3C or 0x62, not {0:?}")]
    BrakedPoll(ParamId),
    #[error("bitrate is zero")]
    Bitrate,
    #[error(
        "period {0:?}: the FSTEP time is whole milliseconds on the wire, so the Step scheme needs a period of at least 2 ms and a whole number of them"
    )]
    StepPeriod(Duration),
    #[error("joint {joint}: reply frame: {source}")]
    Frame { joint: usize, source: FrameError },
}

/// How joint velocities become motion commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandScheme {
    /// Each cycle one FSTEP_ACK that moves the joint on by v·D in D, D the measured time since the
    /// previous cycle bounded to [period, 1.5 periods] (whole ms): a step ends about when the next
    /// one comes, so whether a module replaces a step in progress or buffers the next one behind
    /// it, a joint is at rest within 3·1.5 periods of the last step and no command is needed to
    /// stop it (docs/arm-io-can.md#stop-bound). Each step starts from the previous step's target
    /// (where the module is going, wherever it is on the way), re-anchored to the reported position
    /// if the module does not follow, so a joint tracks the command exactly.
    Step,
    /// FVEL_ACK, with the module watchdog enabled at start-up and refreshed by `100#07` every cycle.
    Velocity,
}

/// One joint: which module drives it and how its angle maps to the module's position.
#[derive(Clone, Debug, PartialEq)]
pub struct JointConfig {
    pub module: u8,
    /// +1 or −1: `joint = sign · module + offset`.
    pub sign: f64,
    /// rad
    pub offset: f64,
    /// A braked joint is halted at start-up and only polled, never sent a motion command (it would
    /// release the brake).
    pub actuated: bool,
    /// Joint limits in the robot description's convention: rad, rad/s, rad/s².
    pub min_position: f64,
    pub max_position: f64,
    pub max_velocity: f64,
    /// Written to the module when given; otherwise the module keeps its own.
    pub max_acceleration: Option<f64>,
}

impl JointConfig {
    /// Module position (rad) of joint angle `q`.
    pub fn to_module(&self, q: f64) -> f64 {
        self.sign * (q - self.offset)
    }

    /// Joint angle of module position `p`, never wrapped (docs/arm-io-can.md#angles): a
    /// module's position counts on past ±π, its limits (written from the joint's) are in the
    /// same unwrapped coordinate, and steps start from it, so a wrapped reading would hide a
    /// joint beyond its limit and turn a step across ±π into nearly a full turn back.
    pub fn to_joint(&self, p: f64) -> f64 {
        self.sign * p + self.offset
    }

    /// The joint limits in module coordinates, (min, max).
    pub fn module_limits(&self) -> (f64, f64) {
        let (a, b) = (
            self.to_module(self.min_position),
            self.to_module(self.max_position),
        );
        (a.min(b), a.max(b))
    }

    fn module_id(&self) -> Result<ModuleId, CodecError> {
        ModuleId::new(self.module)
    }
}

/// One arm on one bus.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmConfig {
    /// The arm's name in the robot description (`left_arm`).
    pub name: String,
    /// Serial number of module 1, which identifies the arm (left 41261, right 41253 on the thesis robot).
    /// `None` skips the check.
    pub expected_serial: Option<u32>,
    /// In the robot description's joint order.
    pub joints: Vec<JointConfig>,
    pub scheme: CommandScheme,
    /// Control period.
    pub period: Duration,
    /// Replies to a cycle's commands must be in within this (at most one period).
    pub reply_timeout: Duration,
    /// A command older than this is stale: joints hold (zero velocity).
    pub command_timeout: Duration,
    /// Start-up requests: wait per attempt, and attempts before it is a fault.
    pub startup_reply_timeout: Duration,
    pub startup_attempts: u32,
    /// Start-up: how long a module found in its reference run is waited for.
    pub homing_timeout: Duration,
    /// GET used to poll braked joints: actual position (0x3C) or position+state+dio (0x62, newer firmware).
    pub braked_poll: ParamId,
    /// Nominal bitrate, for the bus load figure; the interface sets the real one.
    pub bitrate: u32,
    pub cycle_backoff: Backoff,
    pub halt_backoff: Backoff,
}

impl ArmConfig {
    /// Defaults: FSTEP scheme at 100 Hz, 8 ms reply timeout, 100 ms command timeout, 500 kbit/s.
    pub fn new(name: &str, joints: Vec<JointConfig>) -> Self {
        Self {
            name: name.to_owned(),
            expected_serial: None,
            joints,
            scheme: CommandScheme::Step,
            period: Duration::from_millis(10),
            reply_timeout: Duration::from_millis(8),
            command_timeout: Duration::from_millis(100),
            startup_reply_timeout: Duration::from_millis(20),
            startup_attempts: 3,
            homing_timeout: Duration::from_secs(60),
            braked_poll: ParamId::ActualPosition,
            bitrate: 500_000,
            cycle_backoff: Backoff::CYCLE,
            halt_backoff: Backoff::HALT,
        }
    }

    /// The shortest and longest FSTEP time: the period, and 1.5 periods (the overrun threshold)
    /// rounded down to whole ms.
    pub fn step_time_range(&self) -> (Duration, Duration) {
        let ms = |d: Duration| Duration::from_millis(d.as_millis() as u64);
        let min = ms(self.period);
        (min, ms(self.period * 3 / 2).max(min))
    }

    /// The FSTEP time of a cycle `interval` after the previous one (`None`: the first of a run):
    /// the interval bounded to [`step_time_range`](Self::step_time_range), in whole ms.
    pub fn step_time(&self, interval: Option<Duration>) -> Duration {
        let (min, max) = self.step_time_range();
        let d = interval.unwrap_or(self.period).clamp(min, max);
        Duration::from_millis(d.as_millis() as u64)
    }

    pub fn validate(&self) -> Result<(), ArmConfigError> {
        self.problem()
            .map_or(Ok(()), |problem| Err(self.error(problem)))
    }

    fn error(&self, problem: ConfigProblem) -> ArmConfigError {
        ArmConfigError {
            arm: self.name.clone(),
            problem,
        }
    }

    /// The first thing wrong, if any.
    fn problem(&self) -> Option<ConfigProblem> {
        use ConfigProblem as P;
        if self.joints.is_empty() {
            return Some(P::NoJoints);
        }
        let mut seen = 0u32;
        for (i, j) in self.joints.iter().enumerate() {
            let joint = i + 1;
            let module = match j.module_id() {
                Ok(id) => id,
                Err(source) => return Some(P::Module { joint, source }),
            };
            if seen & (1 << module.get()) != 0 {
                return Some(P::ModuleUsedTwice { joint, module });
            }
            seen |= 1 << module.get();
            if j.sign != 1.0 && j.sign != -1.0 {
                return Some(P::Sign {
                    joint,
                    sign: j.sign,
                });
            }
            if !j.offset.is_finite() {
                return Some(P::Offset {
                    joint,
                    offset: j.offset,
                });
            }
            if !(j.min_position.is_finite()
                && j.max_position.is_finite()
                && j.min_position < j.max_position)
            {
                return Some(P::Limits {
                    joint,
                    min: j.min_position,
                    max: j.max_position,
                });
            }
            if !(j.max_velocity.is_finite() && j.max_velocity > 0.0) {
                return Some(P::MaxVelocity {
                    joint,
                    value: j.max_velocity,
                });
            }
            if let Some(value) = j.max_acceleration
                && !(value.is_finite() && value > 0.0)
            {
                return Some(P::MaxAcceleration { joint, value });
            }
        }
        if self.expected_serial.is_some() && seen & (1 << 1) == 0 {
            return Some(P::SerialNeedsModule1);
        }
        if self.period.is_zero() || self.period > Duration::from_secs(1) {
            return Some(P::Period(self.period));
        }
        if self.reply_timeout.is_zero() || self.reply_timeout > self.period {
            return Some(P::ReplyTimeout(self.reply_timeout));
        }
        if self.command_timeout.is_zero() {
            return Some(P::CommandTimeout);
        }
        if self.startup_reply_timeout.is_zero() || self.startup_attempts == 0 {
            return Some(P::Startup);
        }
        if self.homing_timeout > Duration::from_secs(3600) {
            return Some(P::HomingTimeout(self.homing_timeout));
        }
        if !matches!(
            self.braked_poll,
            ParamId::ActualPosition | ParamId::PositionStateDio
        ) {
            return Some(P::BrakedPoll(self.braked_poll));
        }
        if self.bitrate == 0 {
            return Some(P::Bitrate);
        }
        if self.scheme == CommandScheme::Step
            && (self.period < Duration::from_millis(2)
                || !self.period.subsec_nanos().is_multiple_of(1_000_000))
        {
            return Some(P::StepPeriod(self.period));
        }
        None
    }

    /// Worst-case fraction of the bitrate one cycle's traffic uses at this period: each actuated joint a
    /// motion command and its reply, each braked joint a GET and its reply, plus `100#07` for FVEL.
    pub fn estimated_bus_load(&self) -> Result<f64, ArmConfigError> {
        let mut bits = 0u32;
        let motion = match self.scheme {
            CommandScheme::Step => Motion::Step {
                position: 0.0,
                time_ms: 0,
            },
            CommandScheme::Velocity => Motion::Velocity { velocity: 0.0 },
        };
        for (i, j) in self.joints.iter().enumerate() {
            let joint = i + 1;
            let m = j
                .module_id()
                .map_err(|source| self.error(ConfigProblem::Module { joint, source }))?;
            let (request, reply_len) = if j.actuated {
                (Request::Motion(m, motion), 8)
            } else {
                (
                    Request::GetParam(m, self.braked_poll),
                    2 + self.braked_poll.value_len(),
                )
            };
            bits += request.to_frame().wire_bits()
                + CanFrame::standard(m.reply_id(), &[0; 8][..reply_len])
                    .map_err(|source| self.error(ConfigProblem::Frame { joint, source }))?
                    .wire_bits();
        }
        if self.scheme == CommandScheme::Velocity {
            bits += Request::WatchdogRefresh.to_frame().wire_bits();
        }
        Ok(f64::from(bits) / self.period.as_secs_f64() / f64::from(self.bitrate))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint(module: u8, sign: f64, offset: f64) -> JointConfig {
        JointConfig {
            module,
            sign,
            offset,
            actuated: true,
            min_position: -2.0,
            max_position: 2.0,
            max_velocity: 0.349,
            max_acceleration: None,
        }
    }

    #[test]
    fn sign_and_offset_map_both_ways() {
        let j = joint(4, -1.0, 0.3);
        assert_eq!(j.to_module(0.5), -0.2);
        assert!((j.to_joint(j.to_module(1.234)) - 1.234).abs() < 1e-12);
        // Joint [−2, 2] → module [−(2 − 0.3), −(−2 − 0.3)] = [−1.7, 2.3].
        let (lo, hi) = j.module_limits();
        assert!(
            (lo + 1.7).abs() < 1e-12 && (hi - 2.3).abs() < 1e-12,
            "{lo} {hi}"
        );
    }

    /// No wrap: readings beyond ±π stay where they are, through sign and offset, both ways.
    #[test]
    fn readings_beyond_pi_are_not_wrapped() {
        use std::f64::consts::PI;
        for (sign, offset) in [(1.0, 0.0), (-1.0, 0.0), (-1.0, 0.5), (1.0, -2.0)] {
            let j = joint(1, sign, offset);
            for p in [PI + 0.1, -PI - 0.1, 2.0 * PI + 0.3, -3.0 * PI] {
                let q = j.to_joint(p);
                assert!((q - (sign * p + offset)).abs() < 1e-12, "{p} → {q}");
                assert!((j.to_module(q) - p).abs() < 1e-12, "{q} → {p}");
            }
            // Continuous across +π: a small move of the module is a small move of the joint.
            let (a, b) = (j.to_joint(PI - 1e-6), j.to_joint(PI + 1e-6));
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
    }

    #[test]
    fn step_time_is_the_measured_interval_bounded_to_one_and_a_half_periods() {
        let mut c = ArmConfig::new("a", vec![joint(1, 1.0, 0.0)]);
        let ms = Duration::from_millis;
        assert_eq!(c.step_time_range(), (ms(10), ms(15)));
        assert_eq!(c.step_time(None), ms(10), "a run's first cycle: one period");
        assert_eq!(c.step_time(Some(ms(10))), ms(10));
        assert_eq!(c.step_time(Some(Duration::from_micros(12_700))), ms(12));
        assert_eq!(
            c.step_time(Some(ms(4))),
            ms(10),
            "an early tick: still one period"
        );
        assert_eq!(c.step_time(Some(ms(250))), ms(15), "a stall: bounded");
        c.period = ms(3);
        assert_eq!(c.step_time_range(), (ms(3), ms(4)));
    }

    #[test]
    fn validation_rejects_each_bad_value() {
        let good = ArmConfig::new("a", vec![joint(1, 1.0, 0.0), joint(2, -1.0, 0.0)]);
        good.validate().unwrap();
        type Change = Box<dyn Fn(&mut ArmConfig)>;
        let cases: Vec<(&str, Change)> = vec![
            ("no joints", Box::new(|c| c.joints.clear())),
            (
                "needs module 1",
                Box::new(|c| {
                    c.expected_serial = Some(41261);
                    c.joints[0].module = 3;
                }),
            ),
            ("used twice", Box::new(|c| c.joints[1].module = 1)),
            ("out of range", Box::new(|c| c.joints[1].module = 0)),
            ("sign", Box::new(|c| c.joints[0].sign = 0.5)),
            ("offset", Box::new(|c| c.joints[0].offset = f64::NAN)),
            ("limits", Box::new(|c| c.joints[0].min_position = 3.0)),
            ("max velocity", Box::new(|c| c.joints[0].max_velocity = 0.0)),
            (
                "max acceleration",
                Box::new(|c| c.joints[0].max_acceleration = Some(-1.0)),
            ),
            ("period", Box::new(|c| c.period = Duration::ZERO)),
            (
                "reply timeout",
                Box::new(|c| c.reply_timeout = Duration::from_millis(11)),
            ),
            (
                "command timeout",
                Box::new(|c| c.command_timeout = Duration::ZERO),
            ),
            ("start-up", Box::new(|c| c.startup_attempts = 0)),
            (
                "homing timeout",
                Box::new(|c| c.homing_timeout = Duration::from_secs(4000)),
            ),
            ("polled", Box::new(|c| c.braked_poll = ParamId::Serial)),
            ("bitrate", Box::new(|c| c.bitrate = 0)),
            (
                "whole number",
                Box::new(|c| {
                    c.period = Duration::from_micros(2500);
                    c.reply_timeout = Duration::from_millis(2);
                }),
            ),
            (
                "at least 2 ms",
                Box::new(|c| {
                    c.period = Duration::from_millis(1);
                    c.reply_timeout = Duration::from_millis(1);
                }),
            ),
        ];
        for (what, change) in cases {
            let mut c = good.clone();
            change(&mut c);
            match c.validate() {
                Err(e) => {
                    assert_eq!(e.arm, "a");
                    let msg = e.to_string();
                    assert!(msg.contains(what), "{what}: {msg}");
                }
                Ok(()) => panic!("{what}: accepted"),
            }
        }
    }

    #[test]
    fn bus_load_estimate_matches_the_spec_figure() {
        // 7 joints at 100 Hz, FSTEP: 7 × (135 + 135) bits per 10 ms = 189 kbit/s, "about a third" of 500.
        let joints = (1..=7).map(|m| joint(m, 1.0, 0.0)).collect();
        let mut c = ArmConfig::new("a", joints);
        let load = c.estimated_bus_load().unwrap();
        assert!((load - 0.378).abs() < 1e-9, "{load}");
        c.scheme = CommandScheme::Velocity;
        // FVEL commands are 6 bytes (115 bits), plus 100#07 (65 bits).
        let load = c.estimated_bus_load().unwrap();
        assert!(
            (load - (7.0 * (115.0 + 135.0) + 65.0) * 100.0 / 500_000.0).abs() < 1e-9,
            "{load}"
        );
    }
}
