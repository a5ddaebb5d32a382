//! The start-up sequence: one request at a time, each waiting for its reply (retried a few times, since
//! every request here is idempotent), then the next. A module found in its reference run (not homed,
//! moving, no error: someone homed it) is waited for: its state is read again every [`HOMING_POLL`]
//! until it is homed, at most the configured homing timeout; the driver never starts a reference run
//! itself (that is motion nobody confirmed).

use std::time::Duration;

use super::{ArmDriver, FaultKind, Phase};

/// How often the state of a module in its reference run is read again.
pub const HOMING_POLL: Duration = Duration::from_millis(100);
use crate::bus::CanBus;
use crate::driver::{ArmConfig, CommandScheme};
use crate::protocol::{
    AckedCommand, ConfigWord, ModuleId, Motion, ParamId, ParamValue, Reply, Request, StateWord,
    firmware_has_position_state_dio,
};

/// One request of the sequence; `usize` is a joint index.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Step {
    /// Serial number of module 1.
    Identify,
    Firmware(usize),
    Reset(usize),
    CheckState(usize),
    Set(usize, ParamValue),
    /// A limit read back after the SETs: 0x48/0x4A must be what was written (a module allowing
    /// more is a fault); 0x4F/0x50 (ramp targets, write-only in libm5api) are logged when the
    /// module answers and skipped when it does not (docs/arm-io-can.md#velocity-limits).
    ReadBack(usize, ParamId),
    ReadConfig(usize),
    /// The config word read, masked ([`ConfigWord::masked`]) and, for the Velocity scheme, with
    /// the watchdog on; skipped when that is the word read.
    WriteConfig(usize),
    /// The config word read back after a write.
    VerifyConfig(usize),
    ReadPosition(usize),
    Halt(usize),
    Hold(usize),
}

#[derive(Clone, Copy, Debug)]
struct InFlight {
    step: Step,
    request: Request,
    sent: Duration,
    attempts: u32,
}

pub(super) struct Startup {
    steps: Vec<Step>,
    next: usize,
    in_flight: Option<InFlight>,
    config_words: Vec<Option<ConfigWord>>,
    /// A module in its reference run: since when, and when its state is read again.
    homing: Option<(Duration, Duration)>,
}

impl Startup {
    pub(super) fn new(config: &ArmConfig, modules: &[ModuleId]) -> Self {
        let joints = 0..config.joints.len();
        let mut steps = Vec::new();
        if modules.iter().any(|m| m.get() == 1) {
            steps.push(Step::Identify);
        }
        steps.extend(joints.clone().map(Step::Firmware));
        // Before everything acknowledged (reset, SETs, halts): a module with acknowledges
        // disabled would leave those unanswered; GETs are always answered.
        for j in joints.clone() {
            steps.extend([
                Step::ReadConfig(j),
                Step::WriteConfig(j),
                Step::VerifyConfig(j),
            ]);
        }
        steps.extend(joints.clone().map(Step::Reset));
        steps.extend(joints.clone().map(Step::CheckState));
        for (j, cfg) in config.joints.iter().enumerate() {
            let (lo, hi) = cfg.module_limits();
            steps.push(Step::Set(j, ParamValue::MinPosition(lo as f32)));
            steps.push(Step::Set(j, ParamValue::MaxPosition(hi as f32)));
            steps.push(Step::Set(
                j,
                ParamValue::MaxVelocity(cfg.max_velocity as f32),
            ));
            if let Some(a) = cfg.max_acceleration {
                steps.push(Step::Set(j, ParamValue::MaxAcceleration(a as f32)));
            }
            steps.push(Step::ReadBack(j, ParamId::MaxVelocity));
            if cfg.max_acceleration.is_some() {
                steps.push(Step::ReadBack(j, ParamId::MaxAcceleration));
            }
            steps.push(Step::ReadBack(j, ParamId::RampVelocity));
            steps.push(Step::ReadBack(j, ParamId::RampAcceleration));
        }
        let actuated = || {
            config
                .joints
                .iter()
                .enumerate()
                .filter(|(_, c)| c.actuated)
                .map(|(j, _)| j)
        };
        steps.extend(joints.clone().map(Step::ReadPosition));
        steps.extend(
            config
                .joints
                .iter()
                .enumerate()
                .filter(|(_, c)| !c.actuated)
                .map(|(j, _)| Step::Halt(j)),
        );
        steps.extend(actuated().map(Step::Hold));
        Self {
            steps,
            next: 0,
            in_flight: None,
            config_words: vec![None; config.joints.len()],
            homing: None,
        }
    }

    /// When the start-up must be looked at again: a reply's deadline, or the next read of a
    /// homing module's state.
    pub(super) fn deadline(&self, timeout: Duration) -> Option<Duration> {
        self.in_flight
            .map(|f| f.sent + timeout)
            .or(self.homing.map(|(_, again)| again))
    }
}

enum Action {
    Wait,
    /// Steps done without a request.
    Skip(usize),
    Send(Request),
    Fault(FaultKind),
    Done,
}

impl<B: CanBus> ArmDriver<B> {
    /// What start-up writes as joint `j`'s config word: the one read, masked, with the watchdog
    /// on for the Velocity scheme.
    fn config_to_write(&self, startup: &Startup, j: usize) -> ConfigWord {
        let word = startup.config_words[j]
            .unwrap_or(ConfigWord::empty())
            .masked();
        match self.config.scheme {
            CommandScheme::Velocity => word | ConfigWord::WATCHDOG_ENABLE,
            CommandScheme::Step => word,
        }
    }

    /// A limit read back (see [`Step::ReadBack`]): the velocity and acceleration limits are
    /// what was written (f32, to 1e-4 relative: a module may store them its own way) or lower
    /// (a warning: the joint is then slower than configured); more is an error. The ramp
    /// targets are logged.
    fn check_read_back(&self, j: usize, value: ParamValue) -> Result<(), String> {
        let cfg = &self.config.joints[j];
        let module = self.modules[j].get();
        let (name, read, written) = match value {
            ParamValue::MaxVelocity(v) => ("max velocity 0x48", v, cfg.max_velocity),
            ParamValue::MaxAcceleration(a) => match cfg.max_acceleration {
                Some(w) => ("max acceleration 0x4A", a, w),
                None => return Ok(()),
            },
            ParamValue::RampVelocity(v) | ParamValue::RampAcceleration(v) => {
                tracing::info!(
                    arm = %self.config.name,
                    module,
                    "{:#04x} reads {v} (ramp target; arm-io limits with 0x48/0x4A)",
                    value.id() as u8
                );
                return Ok(());
            }
            _ => return Ok(()),
        };
        let (read, written_f32) = (f64::from(read), f64::from(written as f32));
        let tolerance = 1e-4 * written_f32.abs();
        if !read.is_finite() || read > written_f32 + tolerance {
            return Err(format!(
                "{name} reads {read} after writing {written_f32}: the module would allow more than configured"
            ));
        }
        if read < written_f32 - tolerance {
            tracing::warn!(
                arm = %self.config.name,
                module,
                "{name} reads {read} after writing {written_f32}: the module limits lower than configured"
            );
        }
        Ok(())
    }

    fn startup_request(&self, step: Step, startup: &Startup) -> Request {
        let m = |j: usize| self.modules[j];
        match step {
            Step::Identify => {
                Request::GetParam(ModuleId::new(1).unwrap_or(self.modules[0]), ParamId::Serial)
            }
            Step::Firmware(j) => Request::GetParam(m(j), ParamId::Firmware),
            Step::Reset(j) => Request::Reset(m(j)),
            Step::CheckState(j) => Request::GetParam(m(j), ParamId::State),
            Step::Set(j, value) => Request::SetParam(m(j), value),
            Step::ReadBack(j, param) => Request::GetParam(m(j), param),
            Step::ReadConfig(j) | Step::VerifyConfig(j) => Request::GetParam(m(j), ParamId::Config),
            Step::WriteConfig(j) => {
                Request::SetParam(m(j), ParamValue::Config(self.config_to_write(startup, j)))
            }
            Step::ReadPosition(j) => Request::GetParam(m(j), ParamId::ActualPosition),
            Step::Halt(j) => Request::Halt(m(j)),
            Step::Hold(j) => {
                let p = self.joints[j].module_position as f32;
                let motion = match self.config.scheme {
                    CommandScheme::Step => Motion::Step {
                        position: p,
                        time_ms: super::whole_ms(self.config.step_time(None)),
                    },
                    CommandScheme::Velocity => Motion::Velocity { velocity: 0.0 },
                };
                Request::Motion(m(j), motion)
            }
        }
    }

    /// Sends the next request, retries one that timed out, or finishes.
    pub(super) fn advance_startup(&mut self, now: Duration) {
        let (timeout, attempts) = (
            self.config.startup_reply_timeout,
            self.config.startup_attempts,
        );
        let action = {
            let Phase::Starting(s) = &self.phase else {
                return;
            };
            match s.in_flight {
                Some(f) if now < f.sent + timeout => Action::Wait,
                // A ramp target nobody answers (libm5api calls them write-only): noted, skipped.
                Some(InFlight {
                    step:
                        Step::ReadBack(j, param @ (ParamId::RampVelocity | ParamId::RampAcceleration)),
                    attempts: n,
                    ..
                }) if n >= attempts => {
                    tracing::info!(
                        arm = %self.config.name,
                        module = self.modules[j].get(),
                        "parameter {:#04x} not answered: not read back",
                        param as u8
                    );
                    Action::Skip(1)
                }
                Some(f) if f.attempts >= attempts => {
                    let module = f.request.module().unwrap_or(self.modules[0]);
                    Action::Fault(FaultKind::NoReply {
                        module,
                        request: f.request,
                    })
                }
                Some(f) => Action::Send(f.request),
                None if s.next == s.steps.len() => Action::Done,
                None if s.homing.is_some_and(|(_, again)| now < again) => Action::Wait,
                None => match s.steps[s.next] {
                    // Nothing to change: no write, nothing to verify.
                    Step::WriteConfig(j)
                        if s.config_words[j] == Some(self.config_to_write(s, j)) =>
                    {
                        Action::Skip(2)
                    }
                    step => Action::Send(self.startup_request(step, s)),
                },
            }
        };
        match action {
            Action::Wait => {}
            Action::Skip(n) => {
                if let Phase::Starting(s) = &mut self.phase {
                    s.in_flight = None;
                    s.next += n;
                }
                self.advance_startup(now);
            }
            Action::Fault(kind) => self.enter_fault(now, kind),
            Action::Done => self.phase = Phase::Running,
            Action::Send(request) => {
                if let Phase::Starting(s) = &mut self.phase {
                    match &mut s.in_flight {
                        Some(f) => {
                            f.attempts += 1;
                            f.sent = now;
                            self.stats.startup_retries += 1;
                        }
                        None => {
                            s.in_flight = Some(InFlight {
                                step: s.steps[s.next],
                                request,
                                sent: now,
                                attempts: 1,
                            })
                        }
                    }
                }
                self.send(now, &request);
                // A module with acknowledges disabled does not acknowledge the write that
                // enables them again: the read-back verifies it instead.
                if let Phase::Starting(s) = &mut self.phase
                    && let Some(InFlight {
                        step: Step::WriteConfig(j),
                        ..
                    }) = s.in_flight
                    && s.config_words[j].is_some_and(|w| w.contains(ConfigWord::DISABLE_ACK))
                {
                    s.in_flight = None;
                    s.next += 1;
                    self.advance_startup(now);
                }
            }
        }
    }

    /// A reply during start-up: completes the step in flight if it answers it; anything else is ignored
    /// (a late duplicate after a retry, say).
    pub(super) fn startup_reply(&mut self, now: Duration, j: usize, reply: &Reply) {
        let Phase::Starting(s) = &self.phase else {
            return;
        };
        let Some(f) = s.in_flight else {
            self.stats.unexpected_replies += 1;
            return;
        };
        if Some(reply.module()) != f.request.module() {
            self.stats.unexpected_replies += 1;
            return;
        }
        let module = reply.module();
        let mut config_word = None;
        let verdict: Option<Result<(), FaultKind>> = match (f.step, *reply) {
            (
                Step::Identify,
                Reply::Param {
                    value: ParamValue::Serial(found),
                    ..
                },
            ) => {
                self.info.serial = Some(found);
                Some(match self.config.expected_serial {
                    Some(expected) if expected != found => {
                        Err(FaultKind::WrongArm { expected, found })
                    }
                    _ => Ok(()),
                })
            }
            (
                Step::Firmware(_),
                Reply::Param {
                    value: ParamValue::Firmware(v),
                    ..
                },
            ) => {
                self.info.firmware[j] = Some(v);
                // Only a module polled with 0x62 needs it (docs/arm-io-can.md#firmware).
                let polled_with_0x62 = self.config.braked_poll == ParamId::PositionStateDio
                    && !self.config.joints[j].actuated;
                if firmware_has_position_state_dio(v) {
                    Some(Ok(()))
                } else if polled_with_0x62 {
                    Some(Err(FaultKind::FirmwareWithoutPositionStateDio {
                        module,
                        version: v,
                    }))
                } else {
                    tracing::warn!(
                        arm = %self.config.name,
                        module = module.get(),
                        firmware = format!("{v:#06x}"),
                        "firmware too old for parameter 0x62, which this configuration does not use"
                    );
                    Some(Ok(()))
                }
            }
            (
                Step::Reset(_),
                Reply::Ack {
                    command: AckedCommand::Reset,
                    ..
                },
            )
            | (
                Step::Halt(_),
                Reply::Ack {
                    command: AckedCommand::Halt,
                    ..
                },
            )
            | (
                Step::WriteConfig(_),
                Reply::SetAck {
                    param: ParamId::Config,
                    ..
                },
            ) => Some(Ok(())),
            (
                Step::CheckState(_),
                Reply::Param {
                    value: ParamValue::State(state),
                    ..
                },
            ) => {
                self.info.state[j] = Some(state);
                if state.contains(StateWord::ERROR) {
                    Some(Err(FaultKind::ModuleStateError { module, state }))
                } else if state.contains(StateWord::HOMED) {
                    Some(Ok(()))
                } else if state.contains(StateWord::MOVING) {
                    // Its reference run: read the state again later, or give up.
                    let Phase::Starting(s) = &mut self.phase else {
                        return;
                    };
                    let since = s.homing.map_or(now, |(since, _)| since);
                    s.in_flight = None;
                    if now.saturating_sub(since) >= self.config.homing_timeout {
                        self.enter_fault(now, FaultKind::NotHomed { module });
                    } else {
                        s.homing = Some((since, now + HOMING_POLL));
                    }
                    return;
                } else {
                    Some(Err(FaultKind::NotHomed { module }))
                }
            }
            (Step::Set(_, value), Reply::SetAck { param, .. }) if param == value.id() => {
                Some(Ok(()))
            }
            (Step::ReadBack(_, asked), Reply::Param { value, .. }) if value.id() == asked => Some(
                self.check_read_back(j, value)
                    .map_err(|detail| FaultKind::BadReply { module, detail }),
            ),
            (
                Step::ReadConfig(_),
                Reply::Param {
                    value: ParamValue::Config(word),
                    ..
                },
            ) => {
                config_word = Some(word);
                Some(Ok(()))
            }
            (
                Step::VerifyConfig(_),
                Reply::Param {
                    value: ParamValue::Config(word),
                    ..
                },
            ) => {
                let Phase::Starting(s) = &self.phase else {
                    return;
                };
                let written = self.config_to_write(s, j);
                Some(if word == written {
                    Ok(())
                } else {
                    Err(FaultKind::BadReply {
                        module,
                        detail: format!(
                            "config word reads {} after writing {}",
                            word.describe(),
                            written.describe()
                        ),
                    })
                })
            }
            (
                Step::ReadPosition(_),
                Reply::Param {
                    value: ParamValue::ActualPosition(p),
                    ..
                },
            ) => {
                // take_position faults on a non-number itself.
                if !self.take_position(now, j, p, None) {
                    return;
                }
                Some(Ok(()))
            }
            (
                Step::Hold(_),
                Reply::Motion {
                    mode,
                    position,
                    state,
                    ..
                },
            ) if matches!(f.request, Request::Motion(_, m) if m.mode() == mode) => {
                if !self.take_position(now, j, position, Some(state)) {
                    return;
                }
                Some(if state.contains(crate::protocol::ShortState::ERROR) {
                    Err(FaultKind::ModuleError { module, state })
                } else {
                    Ok(())
                })
            }
            _ => None,
        };
        match verdict {
            None => self.stats.unexpected_replies += 1,
            Some(Err(kind)) => self.enter_fault(now, kind),
            Some(Ok(())) => {
                if let Phase::Starting(s) = &mut self.phase {
                    if let Some(word) = config_word {
                        s.config_words[j] = Some(word);
                    }
                    s.in_flight = None;
                    s.homing = None;
                    s.next += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::bus::memory::MemoryHub;
    use crate::driver::{ArmConfig, ArmDriver, JointConfig};
    use crate::protocol::ParamValue;

    fn driver() -> ArmDriver<crate::bus::memory::MemoryBus> {
        let joint = JointConfig {
            module: 1,
            sign: 1.0,
            offset: 0.0,
            actuated: true,
            min_position: -1.0,
            max_position: 1.0,
            max_velocity: 0.5,
            max_acceleration: Some(2.0),
        };
        let hub = MemoryHub::new("can0");
        ArmDriver::new(
            hub.endpoint("arm-io"),
            ArmConfig::new("left_arm", vec![joint]),
        )
        .unwrap()
    }

    #[test]
    fn a_limit_read_back_above_what_was_written_is_refused_and_below_it_accepted() {
        let d = driver();
        let written = 0.5f32;
        assert!(
            d.check_read_back(0, ParamValue::MaxVelocity(written))
                .is_ok()
        );
        assert!(
            d.check_read_back(0, ParamValue::MaxVelocity(0.25)).is_ok(),
            "slower: a warning"
        );
        let e = d
            .check_read_back(0, ParamValue::MaxVelocity(0.6))
            .unwrap_err();
        assert!(
            e.contains("max velocity 0x48 reads 0.6") && e.contains("more than configured"),
            "{e}"
        );
        assert!(
            d.check_read_back(0, ParamValue::MaxVelocity(f32::NAN))
                .is_err()
        );
        assert!(
            d.check_read_back(0, ParamValue::MaxAcceleration(2.5))
                .is_err()
        );
        assert!(
            d.check_read_back(0, ParamValue::MaxAcceleration(2.0))
                .is_ok()
        );
        // The ramp targets are only logged, whatever they read.
        assert!(d.check_read_back(0, ParamValue::RampVelocity(9.0)).is_ok());
    }
}
