//! `dualarm-arm-io probe`: the bring-up probe (docs/arm-io-can.md#bring-up-probe). For every
//! module of every arm of an arm-io config it reads, with GETs only, serial number, firmware,
//! module type, state word, config word, position and both sets of limits, then prints a table
//! and warnings. It never writes and never moves: no SET, no motion, no reset, home or halt,
//! not even a broadcast; a module is left exactly as it was found.
//!
//! Layout: [`ArmProbe`] is the pure core of one arm (its GETs one at a time, each retried like
//! the start-up's with the config's `timeouts.startup_reply` and `startup_attempts`, a reply
//! taken only from the module and for the parameter asked, time passed in); [`ModuleReadings`]
//! is what one module answered; [`warnings`] judges the readings against the config;
//! [`Report`] is the table, the warnings, the errors and the exit code. [`run`] opens the buses
//! as the process does ([`crate::process`]: `--bus`, the simulated chain with its `--sim-*`
//! flags, `--candump`) and drives every arm's probe: on the simulated chain in simulated time,
//! on SocketCAN on the monotonic clock. The config is loaded by module-kit's one loader, as
//! `--check-config` loads it.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::Context as _;

use crate::bus::memory::MemoryBus;
use crate::bus::{Backoff, CanBus, send_with_backoff};
use crate::config::{ArmSetup, BusKind, Setup, SimArgs};
use crate::driver::{ArmConfig, JointConfig};
use crate::frame::CanFrame;
use crate::protocol::{
    ConfigWord, IdRole, ModuleId, ParamId, ParamValue, Reply, Request, StateWord,
    firmware_has_position_state_dio,
};
use crate::sim::{SimChain, SimFault};

/// `dualarm-arm-io probe`'s flags.
#[derive(Debug, Clone, clap::Args)]
pub struct ProbeArgs {
    /// arm-io's config file (RON), as for the process.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// The CAN side: the arms' SocketCAN interfaces, or a simulated module chain per arm.
    #[arg(long, value_enum, default_value = "socketcan")]
    pub bus: BusKind,
    /// Logs every CAN frame sent and received, candump -l format.
    #[arg(long, value_name = "FILE")]
    pub candump: Option<PathBuf>,
    #[command(flatten)]
    pub sim: SimArgs,
}

impl ProbeArgs {
    /// The process's flags that load the same setup (bus and simulated chain; nothing moves).
    pub fn process_args(&self) -> crate::config::Args {
        crate::config::Args {
            bus: self.bus,
            candump: self.candump.clone(),
            sim: self.sim.clone(),
            ..Default::default()
        }
    }
}

/// What the probe reads of every module, in this order.
pub const PARAMS: [ParamId; 12] = [
    ParamId::Serial,
    ParamId::Firmware,
    ParamId::DefaultConfig,
    ParamId::State,
    ParamId::Config,
    ParamId::ActualPosition,
    ParamId::MinPosition,
    ParamId::MaxPosition,
    ParamId::MaxVelocity,
    ParamId::MaxAcceleration,
    ParamId::RampVelocity,
    ParamId::RampAcceleration,
];

/// Parameters no start-up depends on and libm5api never reads (the ramp targets): a module that
/// leaves their GET unanswered is a warning, not a module that does not answer.
pub const OPTIONAL: [ParamId; 2] = [ParamId::RampVelocity, ParamId::RampAcceleration];

fn param_name(p: ParamId) -> &'static str {
    match p {
        ParamId::Serial => "serial number",
        ParamId::DefaultConfig => "default config word",
        ParamId::Firmware => "firmware version",
        ParamId::State => "state word",
        ParamId::Config => "config word",
        ParamId::ActualPosition => "actual position",
        ParamId::ActualVelocity => "actual velocity",
        ParamId::MinPosition => "min position",
        ParamId::MaxPosition => "max position",
        ParamId::MaxVelocity => "max velocity",
        ParamId::MaxAcceleration => "max acceleration",
        ParamId::RampVelocity => "ramp target velocity",
        ParamId::RampAcceleration => "ramp target acceleration",
        ParamId::PositionStateDio => "position, state and dio",
    }
}

/// What one module answered.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleReadings {
    /// Joint index in the arm.
    pub joint: usize,
    pub module: ModuleId,
    pub values: BTreeMap<ParamId, ParamValue>,
    /// GETs without a usable reply, and why.
    pub missing: Vec<(ParamId, String)>,
}

impl ModuleReadings {
    fn u32_of(&self, p: ParamId) -> Option<u32> {
        match self.values.get(&p)? {
            ParamValue::Serial(v) => Some(*v),
            ParamValue::Firmware(v) => Some(u32::from(*v)),
            ParamValue::State(v) => Some(v.bits()),
            ParamValue::Config(v) | ParamValue::DefaultConfig(v) => Some(v.bits()),
            _ => None,
        }
    }

    /// A float parameter (rad, rad/s, rad/s²).
    pub fn float(&self, p: ParamId) -> Option<f64> {
        match *self.values.get(&p)? {
            ParamValue::ActualPosition(v)
            | ParamValue::ActualVelocity(v)
            | ParamValue::MinPosition(v)
            | ParamValue::MaxPosition(v)
            | ParamValue::MaxVelocity(v)
            | ParamValue::MaxAcceleration(v)
            | ParamValue::RampVelocity(v)
            | ParamValue::RampAcceleration(v) => Some(f64::from(v)),
            _ => None,
        }
    }

    pub fn serial(&self) -> Option<u32> {
        self.u32_of(ParamId::Serial)
    }

    pub fn firmware(&self) -> Option<u16> {
        self.u32_of(ParamId::Firmware).map(|v| v as u16)
    }

    pub fn state(&self) -> Option<StateWord> {
        self.u32_of(ParamId::State).map(StateWord::from_bits_retain)
    }

    pub fn config(&self) -> Option<ConfigWord> {
        self.u32_of(ParamId::Config)
            .map(ConfigWord::from_bits_retain)
    }

    /// The module type from the config word it powers up with (0x1B): linear or rotary.
    pub fn linear(&self) -> Option<bool> {
        self.u32_of(ParamId::DefaultConfig)
            .map(|w| ConfigWord::from_bits_retain(w).contains(ConfigWord::LINEAR))
    }

    /// A GET other than the optional ones went unanswered.
    pub fn unanswered(&self) -> impl Iterator<Item = &(ParamId, String)> {
        self.missing.iter().filter(|(p, _)| !OPTIONAL.contains(p))
    }
}

/// What the probe of one arm wants next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Next {
    /// Send this GET now.
    Send(Request),
    /// Wait for a reply until then (bus time).
    Wait(Duration),
    Done,
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    joint: usize,
    param: ParamId,
    sent: Duration,
    attempts: u32,
}

/// The probe of one arm: every module's GETs, one at a time.
#[derive(Debug, Clone)]
pub struct ArmProbe {
    name: String,
    modules: Vec<ModuleId>,
    queue: Vec<(usize, ParamId)>,
    next: usize,
    in_flight: Option<InFlight>,
    timeout: Duration,
    attempts: u32,
    readings: Vec<ModuleReadings>,
    /// Frames of the arm's modules that answered nothing asked (late, another parameter).
    pub unexpected: u64,
}

impl ArmProbe {
    /// The probe of `config`'s modules (a validated configuration).
    pub fn new(config: &ArmConfig) -> Self {
        let modules: Vec<ModuleId> = config
            .joints
            .iter()
            .filter_map(|j| ModuleId::new(j.module).ok())
            .collect();
        let queue = (0..modules.len())
            .flat_map(|j| PARAMS.map(|p| (j, p)))
            .collect();
        let readings = modules
            .iter()
            .enumerate()
            .map(|(joint, &module)| ModuleReadings {
                joint,
                module,
                values: BTreeMap::new(),
                missing: Vec::new(),
            })
            .collect();
        ArmProbe {
            name: config.name.clone(),
            modules,
            queue,
            next: 0,
            in_flight: None,
            timeout: config.startup_reply_timeout,
            attempts: config.startup_attempts.max(1),
            readings,
            unexpected: 0,
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn readings(&self) -> &[ModuleReadings] {
        &self.readings
    }

    fn request(&self, joint: usize, param: ParamId) -> Request {
        Request::GetParam(self.modules[joint], param)
    }

    fn give_up(&mut self, why: String) {
        if let Some(f) = self.in_flight.take() {
            self.readings[f.joint].missing.push((f.param, why));
            self.next += 1;
        }
    }

    /// What to do at `now`: the next GET (or a retry), a wait for the reply, or done.
    pub fn next(&mut self, now: Duration) -> Next {
        loop {
            match self.in_flight {
                Some(f) if now < f.sent + self.timeout => return Next::Wait(f.sent + self.timeout),
                Some(f) if f.attempts >= self.attempts => {
                    let s = if f.attempts == 1 { "" } else { "s" };
                    self.give_up(format!("no reply after {} attempt{s}", f.attempts));
                }
                Some(mut f) => {
                    f.attempts += 1;
                    f.sent = now;
                    self.in_flight = Some(f);
                    return Next::Send(self.request(f.joint, f.param));
                }
                None if self.next == self.queue.len() => return Next::Done,
                None => {
                    let (joint, param) = self.queue[self.next];
                    self.in_flight = Some(InFlight {
                        joint,
                        param,
                        sent: now,
                        attempts: 1,
                    });
                    return Next::Send(self.request(joint, param));
                }
            }
        }
    }

    /// A frame from the bus: the reply to the GET in flight when it comes from that module and
    /// echoes that parameter; a reply of that module that does not decode ends the GET (the
    /// reason is kept); anything else is someone else's or nothing asked.
    pub fn on_frame(&mut self, frame: &CanFrame) {
        let Some(IdRole::Reply(module)) = frame.standard_data_id().and_then(IdRole::of) else {
            return;
        };
        if !self.modules.contains(&module) {
            return;
        }
        let Some(f) = self.in_flight.filter(|f| self.modules[f.joint] == module) else {
            self.unexpected += 1;
            return;
        };
        match Reply::decode(frame) {
            Ok((Reply::Param { value, .. }, _)) if value.id() == f.param => {
                self.readings[f.joint].values.insert(f.param, value);
                self.in_flight = None;
                self.next += 1;
            }
            Ok(_) => self.unexpected += 1,
            Err(e) => self.give_up(format!("bad reply {frame}: {e}")),
        }
    }
}

fn fmt_float(v: Option<f64>) -> String {
    v.map_or_else(|| "?".to_string(), |v| format!("{v:.4}"))
}

fn fmt_word(bits: Option<u32>, describe: impl Fn(u32) -> String) -> String {
    bits.map_or_else(|| "?".to_string(), |b| format!("{b:#010x}={}", describe(b)))
}

/// The warnings about arm `setup`'s modules (their readings in `readings`); `serials` are every
/// configured arm's name and module-1 serial, to name swapped buses.
pub fn warnings(
    setup: &ArmSetup,
    readings: &[ModuleReadings],
    serials: &[(String, u32)],
) -> Vec<String> {
    let mut out = Vec::new();
    let arm = &setup.name;
    for r in readings {
        let m = r.module;
        let joint: &JointConfig = &setup.driver.joints[r.joint];
        let at = format!("arm `{arm}` module {m}");
        if m.get() == 1
            && let Some(found) = r.serial()
            && found != setup.serial
        {
            let other = serials
                .iter()
                .find(|(name, s)| *s == found && name != arm)
                .map(|(name, _)| format!(" (the serial of `{name}`: buses swapped?)"))
                .unwrap_or_default();
            out.push(format!(
                "{at}: serial {found}, but the config identifies `{arm}` by serial {}{other}",
                setup.serial
            ));
        }
        if let Some(v) = r.firmware()
            && !firmware_has_position_state_dio(v)
        {
            let used = setup.driver.braked_poll == ParamId::PositionStateDio && !joint.actuated;
            let consequence = if used {
                "; this config polls it with 0x62 (braked_poll: PositionStateDio), so arm-io's \
                 start-up would fault"
            } else {
                "; this config does not poll it with 0x62"
            };
            out.push(format!(
                "{at}: firmware {v:#06x} is too old for the 0x62 poll (position, state and dio: \
                 libm5api needs 0x2518 or later, not 0x3500..=0x3517){consequence}"
            ));
        }
        if r.linear() == Some(true) {
            out.push(format!(
                "{at}: a linear module (its positions are metres), arm-io drives rotary joints"
            ));
        }
        if let Some(c) = r.config() {
            if c.contains(ConfigWord::SYNC_MOTION) {
                out.push(format!(
                    "{at}: config word {:#010x} has sync motion (0x08000000): its motion \
                     commands wait for a start broadcast arm-io never sends (arm-io's start-up \
                     clears the bit)",
                    c.bits()
                ));
            }
            if c.contains(ConfigWord::DISABLE_ACK) {
                out.push(format!(
                    "{at}: config word {:#010x} has acknowledges disabled (0x04000000): only GETs \
                     are answered (arm-io's start-up clears the bit)",
                    c.bits()
                ));
            }
        }
        if let Some(s) = r.state() {
            if s.contains(StateWord::ERROR) {
                out.push(format!(
                    "{at}: state word {:#010x} has the error bit ({}); arm-io's start-up resets \
                     it, and faults if it stays",
                    s.bits(),
                    s.describe()
                ));
            }
            if !s.contains(StateWord::HOMED) {
                out.push(format!(
                    "{at}: not homed (state word {}); arm-io never homes, its start-up would \
                     fault",
                    s.describe()
                ));
            }
        }
        if let Some(p) = r.float(ParamId::ActualPosition) {
            if let (Some(lo), Some(hi)) =
                (r.float(ParamId::MinPosition), r.float(ParamId::MaxPosition))
                && !(lo..=hi).contains(&p)
            {
                out.push(format!(
                    "{at}: position {p:.4} rad is outside the module's own limits \
                     [{lo:.4}, {hi:.4}] rad (0x45, 0x46)"
                ));
            }
            // Unwrapped, as arm-io reads it (docs/arm-io-can.md#angles).
            let q = joint.to_joint(p);
            if !(joint.min_position..=joint.max_position).contains(&q) {
                out.push(format!(
                    "{at}: joint {} at {:.2} deg is outside its limits [{:.2}, {:.2}] deg (the \
                     robot description's, through sign {} and offset {:.2} deg)",
                    r.joint + 1,
                    q.to_degrees(),
                    joint.min_position.to_degrees(),
                    joint.max_position.to_degrees(),
                    joint.sign,
                    joint.offset.to_degrees()
                ));
            }
        }
        for (p, why) in r.missing.iter().filter(|(p, _)| OPTIONAL.contains(p)) {
            out.push(format!(
                "{at}: GET {:#04x} ({}): {why}",
                *p as u8,
                param_name(*p)
            ));
        }
    }
    out
}

/// The probe's result: every arm's readings, judged.
#[derive(Debug, Clone)]
pub struct Report {
    /// (arm, its readings), in the config's order.
    pub arms: Vec<(ArmSetup, Vec<ModuleReadings>)>,
    pub warnings: Vec<String>,
    /// Modules that did not answer a GET (not the optional ones).
    pub errors: Vec<String>,
}

/// The table's columns.
pub const COLUMNS: [&str; 15] = [
    "arm",
    "module",
    "serial",
    "firmware",
    "type",
    "position",
    "joint_deg",
    "min_pos",
    "max_pos",
    "max_vel",
    "max_acc",
    "ramp_vel",
    "ramp_acc",
    "state",
    "config",
];

impl Report {
    /// Judges every arm's readings.
    pub fn new(arms: Vec<(ArmSetup, Vec<ModuleReadings>)>) -> Self {
        let serials: Vec<(String, u32)> = arms
            .iter()
            .map(|(s, _)| (s.name.clone(), s.serial))
            .collect();
        let mut warns = Vec::new();
        let mut errors = Vec::new();
        for (setup, readings) in &arms {
            warns.extend(warnings(setup, readings, &serials));
            for r in readings {
                for (p, why) in r.unanswered() {
                    errors.push(format!(
                        "arm `{}` module {}: GET {:#04x} ({}): {why}",
                        setup.name,
                        r.module,
                        *p as u8,
                        param_name(*p)
                    ));
                }
            }
        }
        Report {
            arms,
            warnings: warns,
            errors,
        }
    }

    /// 0: every module answered and nothing warns; 1: something warns; 2: a module did not
    /// answer.
    pub fn exit_code(&self) -> i32 {
        if !self.errors.is_empty() {
            2
        } else if !self.warnings.is_empty() {
            1
        } else {
            0
        }
    }

    /// The table's cells: one row per module.
    pub fn rows(&self) -> Vec<[String; 15]> {
        let mut rows = Vec::new();
        for (setup, readings) in &self.arms {
            for r in readings {
                let joint = &setup.driver.joints[r.joint];
                let position = r.float(ParamId::ActualPosition);
                rows.push([
                    setup.name.clone(),
                    r.module.to_string(),
                    r.serial().map_or("?".to_string(), |s| s.to_string()),
                    r.firmware()
                        .map_or("?".to_string(), |v| format!("{v:#06x}")),
                    match r.linear() {
                        Some(true) => "linear".to_string(),
                        Some(false) => "rotary".to_string(),
                        None => "?".to_string(),
                    },
                    fmt_float(position),
                    position.map_or("?".to_string(), |p| {
                        format!("{:.2}", joint.to_joint(p).to_degrees())
                    }),
                    fmt_float(r.float(ParamId::MinPosition)),
                    fmt_float(r.float(ParamId::MaxPosition)),
                    fmt_float(r.float(ParamId::MaxVelocity)),
                    fmt_float(r.float(ParamId::MaxAcceleration)),
                    fmt_float(r.float(ParamId::RampVelocity)),
                    fmt_float(r.float(ParamId::RampAcceleration)),
                    fmt_word(r.state().map(|s| s.bits()), |b| {
                        StateWord::from_bits_retain(b).describe()
                    }),
                    fmt_word(r.config().map(|c| c.bits()), |b| {
                        ConfigWord::from_bits_retain(b).describe()
                    }),
                ]);
            }
        }
        rows
    }

    /// The table, its legend, the warnings and errors, and a summary line.
    pub fn text(&self) -> String {
        let rows = self.rows();
        let mut widths = COLUMNS.map(str::len);
        for row in &rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.len());
            }
        }
        let mut out = String::new();
        let line = |cells: &[&str], out: &mut String| {
            let last = cells.len() - 1;
            for (i, (cell, w)) in cells.iter().zip(widths).enumerate() {
                if i == last {
                    let _ = writeln!(out, "{cell}");
                } else {
                    let _ = write!(out, "{cell:<w$}  ");
                }
            }
        };
        line(&COLUMNS, &mut out);
        for row in &rows {
            let cells: Vec<&str> = row.iter().map(String::as_str).collect();
            line(&cells, &mut out);
        }
        out.push_str(
            "(position, min_pos, max_pos: rad of the module (0x3C, 0x45, 0x46); joint_deg: the \
             joint angle, sign and offset applied; max_vel, max_acc: the limits 0x48, 0x4A in \
             rad/s, rad/s²; ramp_vel, ramp_acc: the ramp targets 0x4F, 0x50; type from 0x1B, \
             state 0x27, config 0x39; ?: no reply)\n",
        );
        for w in &self.warnings {
            let _ = writeln!(out, "warning: {w}");
        }
        for e in &self.errors {
            let _ = writeln!(out, "error: {e}");
        }
        let modules: usize = self.arms.iter().map(|(_, r)| r.len()).sum();
        let _ = writeln!(
            out,
            "probe: {modules} modules of {} arms, {} warnings, {} unanswered",
            self.arms.len(),
            self.warnings.len(),
            self.errors.len()
        );
        out
    }
}

/// Reads every frame waiting on `bus` into `probe`.
fn drain(bus: &mut dyn CanBus, probe: &mut ArmProbe) -> anyhow::Result<()> {
    while let Some(frame) = bus.recv(Duration::ZERO)? {
        probe.on_frame(&frame);
    }
    Ok(())
}

/// Probes one arm on the simulated chain, in simulated time from 0 (`clock`, also the candump
/// log's); `--sim-fault`s act at their time.
fn probe_simulated(
    probe: &mut ArmProbe,
    bus: &mut dyn CanBus,
    chain: &mut SimChain<MemoryBus>,
    mut faults: Vec<(Duration, SimFault, Option<ModuleId>)>,
    clock: &Cell<Duration>,
) -> anyhow::Result<()> {
    clock.set(Duration::ZERO);
    loop {
        let t = clock.get();
        while let Some(&(at, fault, module)) = faults.first()
            && at <= t
        {
            chain.inject(fault, module);
            faults.remove(0);
        }
        match probe.next(t) {
            Next::Send(request) => {
                send_with_backoff(bus, &request.to_frame(), Backoff::CYCLE)
                    .with_context(|| format!("arm `{}`: sending {request:?}", probe.name()))?;
            }
            // A reply comes when the chain says, or never.
            Next::Wait(deadline) => {
                let due = chain.next_reply_due().filter(|d| *d < deadline);
                clock.set(due.unwrap_or(deadline).max(t));
            }
            Next::Done => return Ok(()),
        }
        chain.step(clock.get()).context("simulated chain")?;
        drain(bus, probe)?;
    }
}

/// Probes one arm on a real bus, on the monotonic clock.
fn probe_realtime(probe: &mut ArmProbe, bus: &mut dyn CanBus) -> anyhow::Result<()> {
    let origin = Instant::now();
    loop {
        let now = origin.elapsed();
        match probe.next(now) {
            Next::Send(request) => {
                send_with_backoff(bus, &request.to_frame(), Backoff::CYCLE)
                    .with_context(|| format!("arm `{}`: sending {request:?}", probe.name()))?;
            }
            Next::Wait(deadline) => {
                if let Some(frame) = bus.recv(deadline.saturating_sub(now))? {
                    probe.on_frame(&frame);
                }
            }
            Next::Done => return Ok(()),
        }
    }
}

/// Probes every arm of `setup` on the buses its flags name (`setup.args`: `--bus`, the
/// simulated chain's flags, `--candump`).
pub fn run(setup: &Setup) -> anyhow::Result<Report> {
    let args = &setup.args;
    if let Some(flag) = args.sim.given_without_sim(args.bus) {
        anyhow::bail!("{flag} is a setting of the simulated chain: it needs --bus sim");
    }
    args.sim
        .check_targets(&setup.arms)
        .map_err(anyhow::Error::msg)?;
    let clock = Rc::new(Cell::new(Duration::ZERO));
    let log = match &args.candump {
        Some(path) => Some(crate::process::create_log(
            path,
            match args.bus {
                BusKind::Sim => {
                    let clock = clock.clone();
                    Box::new(move || clock.get())
                }
                BusKind::Socketcan => Box::new(crate::process::unix_time),
            },
        )?),
        None => None,
    };
    let mut arms = Vec::new();
    for arm in &setup.arms {
        let (mut bus, chain) =
            crate::process::open_arm_bus(arm, args.bus, &args.sim, log.as_ref())?;
        let mut probe = ArmProbe::new(&arm.driver);
        match chain {
            Some(mut chain) => probe_simulated(
                &mut probe,
                bus.as_mut(),
                &mut chain,
                crate::process::faults_of(arm, &args.sim.fault),
                &clock,
            )?,
            None => probe_realtime(&mut probe, bus.as_mut())?,
        }
        if probe.unexpected > 0 {
            tracing::info!(arm = %arm.name, frames = probe.unexpected, "replies that answered nothing asked");
        }
        arms.push((arm.clone(), probe.readings().to_vec()));
    }
    if let Some(log) = &log {
        log.borrow_mut().flush();
        if let (n, Some(first)) = log.borrow().errors()
            && n > 0
        {
            anyhow::bail!("candump log: {n} failed writes, the first: {first}");
        }
    }
    Ok(Report::new(arms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::ShortState;

    fn setup(name: &str, serial: u32) -> ArmSetup {
        let joints = (1..=2u8)
            .map(|module| JointConfig {
                module,
                sign: -1.0,
                offset: 0.0,
                actuated: module == 2,
                min_position: -2.0,
                max_position: 2.0,
                max_velocity: 0.3,
                max_acceleration: None,
            })
            .collect();
        let mut driver = ArmConfig::new(name, joints);
        driver.expected_serial = Some(serial);
        ArmSetup {
            name: name.to_string(),
            robot_index: 0,
            interface: "can0".to_string(),
            serial,
            status_channel: "S".to_string(),
            command_channel: "C".to_string(),
            driver,
            initial_q: vec![0.0, 0.0],
        }
    }

    /// Module `module` (joint `module - 1`) answering as a healthy one at module position `p`.
    fn healthy(module: u8, serial: u32, p: f32) -> ModuleReadings {
        let values = [
            ParamValue::Serial(serial),
            ParamValue::Firmware(0x3518),
            ParamValue::DefaultConfig(ConfigWord::BRAKE_PRESENT),
            ParamValue::State(StateWord::HOMED | StateWord::BRAKE_ACTIVE),
            ParamValue::Config(ConfigWord::BRAKE_PRESENT),
            ParamValue::ActualPosition(p),
            ParamValue::MinPosition(-3.0),
            ParamValue::MaxPosition(3.0),
            ParamValue::MaxVelocity(0.5),
            ParamValue::MaxAcceleration(1.0),
            ParamValue::RampVelocity(0.5),
            ParamValue::RampAcceleration(1.0),
        ];
        ModuleReadings {
            joint: usize::from(module) - 1,
            module: ModuleId::new(module).unwrap(),
            values: values.into_iter().map(|v| (v.id(), v)).collect(),
            missing: Vec::new(),
        }
    }

    fn serials() -> Vec<(String, u32)> {
        vec![("left_arm".into(), 41261), ("right_arm".into(), 41253)]
    }

    #[test]
    fn healthy_modules_do_not_warn() {
        let s = setup("left_arm", 41261);
        let r = [healthy(1, 41261, 0.5), healthy(2, 41262, -1.5)];
        assert_eq!(warnings(&s, &r, &serials()), Vec::<String>::new());
        let report = Report::new(vec![(s, r.to_vec())]);
        assert_eq!(report.exit_code(), 0);
    }

    /// Module 1's serial is the arm's identification: another arm's names the swap.
    #[test]
    fn a_serial_not_the_configs_warns_and_names_the_other_arm() {
        let s = setup("left_arm", 41261);
        let w = warnings(&s, &[healthy(1, 41253, 0.0)], &serials());
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("serial 41253") && w[0].contains("41261") && w[0].contains("`right_arm`"),
            "{w:?}"
        );
        let w = warnings(&s, &[healthy(1, 7, 0.0)], &serials());
        assert!(
            w[0].contains("serial 7") && !w[0].contains("swapped"),
            "{w:?}"
        );
        // Only module 1 identifies the arm.
        assert!(warnings(&s, &[healthy(2, 7, 0.0)], &serials()).is_empty());
    }

    /// Outside the module's own limits (0x45/0x46, module space) and outside the robot
    /// description's (joint space, through the sign, unwrapped) are two warnings.
    #[test]
    fn a_joint_outside_its_limits_warns_for_each_set() {
        let s = setup("left_arm", 41261);
        // Module 2 at 2.5 rad: inside [-3, 3], but joint −2.5 rad is outside [−2, 2].
        let w = warnings(&s, &[healthy(2, 1, 2.5)], &serials());
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("joint 2 at -143.24 deg"), "{w:?}");
        // At 3.3 rad: beyond π, and beyond both sets (not wrapped to −2.98 rad).
        let w = warnings(&s, &[healthy(2, 1, 3.3)], &serials());
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("outside the module's own limits"), "{w:?}");
        assert!(w[1].contains("joint 2 at -189.08 deg"), "{w:?}");
    }

    #[test]
    fn state_type_and_ramp_targets_warn() {
        let s = setup("left_arm", 41261);
        let mut r = healthy(2, 1, 0.0);
        r.values.insert(
            ParamId::State,
            ParamValue::State(StateWord::ERROR | StateWord::FOLLOWING_ERROR),
        );
        r.values.insert(
            ParamId::DefaultConfig,
            ParamValue::DefaultConfig(ConfigWord::LINEAR),
        );
        r.values.remove(&ParamId::RampVelocity);
        r.missing
            .push((ParamId::RampVelocity, "no reply after 3 attempts".into()));
        let w = warnings(&s, std::slice::from_ref(&r), &serials());
        assert_eq!(w.len(), 4, "{w:?}");
        assert!(w[0].contains("linear module"), "{w:?}");
        assert!(w[1].contains("error bit (ERROR|FOLLOWING_ERROR)"), "{w:?}");
        assert!(w[2].contains("not homed"), "{w:?}");
        assert!(w[3].contains("GET 0x4f (ramp target velocity)"), "{w:?}");
        // A missing ramp target warns; a missing position is a module that does not answer.
        let report = Report::new(vec![(s.clone(), vec![r.clone()])]);
        assert_eq!((report.exit_code(), report.errors.len()), (1, 0));
        r.missing.push((ParamId::ActualPosition, "no reply".into()));
        let report = Report::new(vec![(s, vec![r])]);
        assert_eq!(report.exit_code(), 2);
        assert_eq!(
            report.errors,
            ["arm `left_arm` module 2: GET 0x3c (actual position): no reply"]
        );
    }

    /// One GET at a time; a reply is taken only from the module asked and for the parameter
    /// asked; no reply within the start-up's timeout is retried, then given up.
    #[test]
    fn gets_go_one_at_a_time_and_only_their_own_reply_counts() {
        let s = setup("left_arm", 41261);
        let mut p = ArmProbe::new(&s.driver);
        let t = Duration::from_millis;
        let m = |id| ModuleId::new(id).unwrap();
        assert_eq!(
            p.next(t(0)),
            Next::Send(Request::GetParam(m(1), ParamId::Serial))
        );
        assert_eq!(p.next(t(1)), Next::Wait(t(20)), "one at a time");
        let reply = |module: u8, value: ParamValue| {
            Reply::Param {
                module: m(module),
                value,
            }
            .to_frame()
        };
        // Another module, another parameter, a motion reply: not the answer.
        p.on_frame(&reply(2, ParamValue::Serial(1)));
        p.on_frame(&reply(1, ParamValue::Firmware(1)));
        p.on_frame(
            &Reply::Motion {
                module: m(1),
                mode: crate::protocol::MotionMode::Step,
                position: 0.0,
                state: ShortState::empty(),
                dio: 0,
            }
            .to_frame(),
        );
        assert_eq!(p.unexpected, 3);
        assert_eq!(p.next(t(2)), Next::Wait(t(20)));
        // A retry at the timeout, then the reply.
        assert_eq!(
            p.next(t(20)),
            Next::Send(Request::GetParam(m(1), ParamId::Serial))
        );
        p.on_frame(&reply(1, ParamValue::Serial(41261)));
        assert_eq!(p.readings()[0].serial(), Some(41261));
        // The next GET; unanswered three times, it is given up with the reason.
        assert_eq!(
            p.next(t(21)),
            Next::Send(Request::GetParam(m(1), ParamId::Firmware))
        );
        assert!(matches!(p.next(t(41)), Next::Send(_)));
        assert!(matches!(p.next(t(61)), Next::Send(_)));
        assert_eq!(
            p.next(t(81)),
            Next::Send(Request::GetParam(m(1), ParamId::DefaultConfig))
        );
        assert_eq!(
            p.readings()[0].missing,
            [(ParamId::Firmware, "no reply after 3 attempts".to_string())]
        );
    }
}
