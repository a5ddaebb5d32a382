//! The module's logic without the runtime: EE_STATEs kept by seq, each EE_VELOCITY_COMMAND
//! answered with every arm's `<ARM>_COMMAND` and one `RESOLUTION_STATUS`, written into
//! message buffers reused from one command to the next (no allocation per command).
//!
//! [`Engine::store_state`] checks an EE_STATE's shape against the robot (arm count, names in
//! robot order, joint counts, Jacobian size) and keeps it in a ring indexed by seq; a repeated
//! seq (a lockstep retry) replaces its entry. [`Engine::answer`] finds the state of the
//! command's seq and either resolves all arms together or writes a safe zero; the returned
//! [`Answer`] says which and why, for the module to count and log.

use std::fmt;
use std::time::{Duration, Instant};

use dualarm_math::finite;
use dualarm_math::resolution::{self, TaskRows};
use lcmtypes::dualarm::{
    ArmCommand, EeArmState, EeState, EeVelocityCommand, ResolutionArm, ResolutionStatus,
};

use crate::config::{ArmSetup, ClearanceSetup, Setup};
use crate::group::{ClearanceSummary, Group};

// The library's flag values are the message's (resolution_status_t).
const _: () = {
    assert!(resolution::FLAG_SCALED as i32 == ResolutionStatus::FLAG_SCALED);
    assert!(resolution::FLAG_POSITION_LIMITED as i32 == ResolutionStatus::FLAG_POSITION_LIMITED);
    assert!(resolution::FLAG_DAMPED as i32 == ResolutionStatus::FLAG_DAMPED);
    assert!(resolution::FLAG_NON_FINITE as i32 == ResolutionStatus::FLAG_NON_FINITE);
    assert!(resolution::FLAG_CLEARANCE_ACTIVE as i32 == ResolutionStatus::FLAG_CLEARANCE_ACTIVE);
    assert!(resolution::FLAG_CLEARANCE_SCALED as i32 == ResolutionStatus::FLAG_CLEARANCE_SCALED);
    assert!(
        resolution::FLAG_CLEARANCE_VIOLATED as i32 == ResolutionStatus::FLAG_CLEARANCE_VIOLATED
    );
};

/// Why an EE_STATE was refused (counted as bad input, not kept).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StateRefusal {
    #[error("negative seq {0}")]
    NegativeSeq(i64),
    #[error("seq {seq} is older than the newest state {newest} and not kept")]
    OutOfOrder { seq: i64, newest: i64 },
    #[error("{got} arms (num_arms {num_arms}) for a robot with {expected}")]
    ArmCount {
        num_arms: i32,
        got: usize,
        expected: usize,
    },
    #[error("arms[{index}] is `{got}`, the robot's arm {index} is `{expected}`")]
    ArmName {
        index: usize,
        got: String,
        expected: String,
    },
    #[error(
        "arm `{arm}`: num_joints {num_joints}, {positions} joint positions and Jacobian rows of \
         {jacobian:?} for an arm with {expected} joints"
    )]
    JointCount {
        arm: String,
        expected: usize,
        num_joints: i32,
        positions: usize,
        jacobian: [usize; 6],
    },
}

/// What [`Engine::store_state`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stored {
    /// A seq not seen before.
    New,
    /// The seq was kept already (a lockstep retry): its entry was replaced.
    Repeat,
}

/// Why a command was refused: nothing is published for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandRefusal {
    #[error("negative seq {0}")]
    NegativeSeq(i64),
    #[error("seq {seq} is older than the last answered command {last}")]
    OutOfOrder { seq: i64, last: i64 },
}

/// Why no state matches a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoState {
    /// No EE_STATE of the command's seq is kept.
    UnknownSeq,
    /// The state of that seq has another utime (a different run or publisher).
    UtimeMismatch { state: i64, command: i64 },
    /// The command's arm count is not the robot's.
    ArmCount {
        num_arms: i32,
        got: usize,
        expected: usize,
    },
}

/// Where a non-finite value was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NonFinite {
    /// In the command's velocity of this arm (first such arm).
    Command { arm: usize },
    /// In the EE_STATE entry of this arm (position, orientation, joints or Jacobian).
    State { arm: usize },
    /// In the resolver's result.
    Result,
}

/// Why every arm got zero joint velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ZeroCause {
    /// STACK_CONTROL hold.
    Held,
    NoState(NoState),
    /// Real time only: the state was received this long ago.
    Stale {
        age: Duration,
        limit: Duration,
    },
    NonFinite(NonFinite),
    /// The formation guarantee: the clearance slowed the formation (σ < 1) while the planner's
    /// margin was below `clearance.stop_margin` (latched until a reset).
    ClearanceStop {
        /// The planner's min_margin (normalised) of the previous step.
        margin: f64,
        scale: f64,
        stop_margin: f64,
    },
}

impl ZeroCause {
    /// A safety zero (counted as bad input); hold is not.
    pub fn is_fault(&self) -> bool {
        !matches!(self, ZeroCause::Held)
    }
}

impl fmt::Display for ZeroCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ZeroCause::Held => write!(f, "held"),
            ZeroCause::NoState(NoState::UnknownSeq) => write!(f, "no EE_STATE of this seq"),
            ZeroCause::NoState(NoState::UtimeMismatch { state, command }) => write!(
                f,
                "the EE_STATE of this seq has utime {state}, the command answers utime {command}"
            ),
            ZeroCause::NoState(NoState::ArmCount {
                num_arms,
                got,
                expected,
            }) => write!(
                f,
                "{got} arm velocities (num_arms {num_arms}) for a robot with {expected} arms"
            ),
            ZeroCause::Stale { age, limit } => write!(
                f,
                "its EE_STATE was received {:.3} s ago, more than max_state_age {} s",
                age.as_secs_f64(),
                limit.as_secs_f64()
            ),
            ZeroCause::NonFinite(NonFinite::Command { arm }) => {
                write!(f, "non-finite velocity for arm {arm}")
            }
            ZeroCause::NonFinite(NonFinite::State { arm }) => {
                write!(f, "non-finite value in the EE_STATE entry of arm {arm}")
            }
            ZeroCause::NonFinite(NonFinite::Result) => {
                write!(f, "the resolution gave a non-finite result")
            }
            ZeroCause::ClearanceStop {
                margin,
                scale,
                stop_margin,
            } => write!(
                f,
                "clearance stop: the link constraints slowed the formation to {scale:.3} of its \
                 command while the planner's margin was {margin:.4} of rho (< stop_margin \
                 {stop_margin}): stopped before the prescribed bound is left"
            ),
        }
    }
}

/// What [`Engine::answer`] wrote into [`Engine::commands`] and [`Engine::status`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// `None`: resolved; otherwise every arm got zero velocity, for this reason.
    pub zero: Option<ZeroCause>,
    /// The command's seq was answered before (a lockstep retry): answered again.
    pub repeat: bool,
}

/// One kept EE_STATE.
#[derive(Debug, Clone)]
struct Entry {
    state: EeState,
    received: Instant,
}

/// EE_STATEs by seq: slot `seq mod len`, so a newer seq overwrites the one `len` older.
#[derive(Debug, Clone)]
struct History {
    slots: Vec<Option<Entry>>,
    newest: Option<i64>,
}

impl History {
    fn new(len: usize) -> Self {
        History {
            slots: vec![None; len.max(1)],
            newest: None,
        }
    }

    fn index(&self, seq: i64) -> usize {
        // seq ≥ 0 here, and the length fits in u64.
        (seq as u64 % self.slots.len() as u64) as usize
    }

    fn get(&self, seq: i64) -> Option<&Entry> {
        if seq < 0 {
            return None;
        }
        self.slots[self.index(seq)]
            .as_ref()
            .filter(|e| e.state.seq == seq)
    }

    fn insert(&mut self, state: EeState, received: Instant) -> Result<Stored, StateRefusal> {
        let seq = state.seq;
        if seq < 0 {
            return Err(StateRefusal::NegativeSeq(seq));
        }
        let repeat = self.get(seq).is_some();
        if let Some(newest) = self.newest
            && seq < newest
            && !repeat
        {
            return Err(StateRefusal::OutOfOrder { seq, newest });
        }
        let i = self.index(seq);
        self.slots[i] = Some(Entry { state, received });
        self.newest = Some(self.newest.map_or(seq, |n| n.max(seq)));
        Ok(if repeat { Stored::Repeat } else { Stored::New })
    }

    fn clear(&mut self) {
        self.slots.iter_mut().for_each(|s| *s = None);
        self.newest = None;
    }
}

fn all_finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

fn entry_is_finite(a: &EeArmState) -> bool {
    all_finite(&a.position)
        && all_finite(&a.orientation)
        && all_finite(&a.joint_position)
        && a.jacobian.iter().all(|row| all_finite(row))
}

/// The joint-resolution logic of one robot.
#[derive(Debug, Clone)]
pub struct Engine {
    arms: Vec<ArmSetup>,
    group: Group,
    task: TaskRows,
    hold_z: bool,
    /// Real time only: older states are answered with zero.
    max_state_age: Option<Duration>,
    history: History,
    last_answered: Option<i64>,
    /// One per arm, robot order; rewritten by every answer.
    commands: Vec<ArmCommand>,
    status: ResolutionStatus,
    clearance: Option<ClearanceSetup>,
    /// The two newest PLANNER_STATUS (seq, min_margin), newest first: a command of seq k uses
    /// the newest of a seq below k (the planner publishes status k after command k, so which
    /// one arrived first never matters).
    margins: [Option<(i64, f64)>; 2],
    /// The clearance stop, latched until [`Engine::clear_stop`].
    stopped: Option<ZeroCause>,
}

impl Engine {
    /// `check_state_age`: real-time mode (lockstep never compares clocks).
    pub fn new(setup: Setup, check_state_age: bool) -> Engine {
        let commands = setup
            .arms
            .iter()
            .map(|a| ArmCommand {
                arm_seq: -1,
                arm_name: a.name.clone(),
                num_joints: a.joints as i32,
                velocity: vec![0.0; a.joints],
                ..Default::default()
            })
            .collect();
        // Room for the longest pair name, so that writing one never allocates.
        let name_room = setup
            .clearance
            .as_ref()
            .and_then(|c| c.pair_names.iter().map(String::len).max())
            .unwrap_or(0);
        let status = ResolutionStatus {
            scale: 1.0,
            min_distance: ResolutionStatus::NO_DISTANCE,
            closest_pair: String::with_capacity(name_room),
            clearance_scale: 1.0,
            num_arms: setup.arms.len() as i32,
            arms: setup
                .arms
                .iter()
                .map(|a| ResolutionArm {
                    arm_name: a.name.clone(),
                    min_distance: ResolutionStatus::NO_DISTANCE,
                    closest_pair: String::with_capacity(name_room),
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        Engine {
            task: setup.spec.task,
            hold_z: setup.hold_z,
            max_state_age: check_state_age.then_some(setup.max_state_age),
            history: History::new(setup.history),
            arms: setup.arms,
            group: setup.group,
            last_answered: None,
            commands,
            status,
            clearance: setup.clearance,
            margins: [None; 2],
            stopped: None,
        }
    }

    /// The clearance settings, if the config has them.
    pub fn clearance(&self) -> Option<&ClearanceSetup> {
        self.clearance.as_ref()
    }

    /// A PLANNER_STATUS's seq and min_margin (normalised by ρ) for the clearance stop. A
    /// non-finite margin, or a seq not above the newest, is ignored (`false`).
    pub fn note_planner_margin(&mut self, seq: i64, margin: f64) -> bool {
        if !margin.is_finite() || self.margins[0].is_some_and(|(s, _)| seq <= s) {
            return false;
        }
        self.margins = [Some((seq, margin)), self.margins[0]];
        true
    }

    /// Leaves a latched clearance stop (an operator reset).
    pub fn clear_stop(&mut self) {
        self.stopped = None;
        self.margins = [None; 2];
    }

    /// The latched clearance stop, if any.
    pub fn clearance_stop(&self) -> Option<ZeroCause> {
        self.stopped
    }

    pub fn arms(&self) -> &[ArmSetup] {
        &self.arms
    }

    /// The arm commands of the last answer (robot order).
    pub fn commands(&self) -> &[ArmCommand] {
        &self.commands
    }

    pub fn commands_mut(&mut self) -> &mut [ArmCommand] {
        &mut self.commands
    }

    /// The RESOLUTION_STATUS of the last answer.
    pub fn status(&self) -> &ResolutionStatus {
        &self.status
    }

    pub fn status_mut(&mut self) -> &mut ResolutionStatus {
        &mut self.status
    }

    /// Forgets every state and answered seq (a new run).
    pub fn reset(&mut self) {
        self.history.clear();
        self.last_answered = None;
        self.margins = [None; 2];
    }

    /// Checks an EE_STATE against the robot and keeps it for the commands of its seq.
    pub fn store_state(
        &mut self,
        state: EeState,
        received: Instant,
    ) -> Result<Stored, StateRefusal> {
        self.check_state(&state)?;
        self.history.insert(state, received)
    }

    /// A state of `seq` with `utime` is kept.
    pub fn has_state(&self, seq: i64, utime: i64) -> bool {
        self.history
            .get(seq)
            .is_some_and(|e| e.state.utime == utime)
    }

    /// The checks of [`Engine::store_state`] without keeping it: the shape against the robot
    /// (arm count, names in robot order, joint counts, Jacobian size).
    pub fn check_state(&self, state: &EeState) -> Result<(), StateRefusal> {
        let expected = self.arms.len();
        if state.arms.len() != expected || state.num_arms != expected as i32 {
            return Err(StateRefusal::ArmCount {
                num_arms: state.num_arms,
                got: state.arms.len(),
                expected,
            });
        }
        for (index, (entry, arm)) in state.arms.iter().zip(&self.arms).enumerate() {
            if entry.arm_name != arm.name {
                return Err(StateRefusal::ArmName {
                    index,
                    got: entry.arm_name.clone(),
                    expected: arm.name.clone(),
                });
            }
            let n = arm.joints;
            if entry.num_joints != n as i32
                || entry.joint_position.len() != n
                || entry.jacobian.iter().any(|row| row.len() != n)
            {
                return Err(StateRefusal::JointCount {
                    arm: arm.name.clone(),
                    expected: n,
                    num_joints: entry.num_joints,
                    positions: entry.joint_position.len(),
                    jacobian: std::array::from_fn(|r| entry.jacobian[r].len()),
                });
            }
        }
        Ok(())
    }

    /// Answers `command` (received at `now`, monotonic) into [`Engine::commands`] and
    /// [`Engine::status`]. `held`: the stack is held (zero, FLAG_HOLD). Allocates nothing.
    pub fn answer(
        &mut self,
        command: &EeVelocityCommand,
        now: Instant,
        held: bool,
    ) -> Result<Answer, CommandRefusal> {
        if command.seq < 0 {
            return Err(CommandRefusal::NegativeSeq(command.seq));
        }
        if let Some(last) = self.last_answered
            && command.seq < last
        {
            return Err(CommandRefusal::OutOfOrder {
                seq: command.seq,
                last,
            });
        }
        let repeat = self.last_answered == Some(command.seq);
        self.last_answered = Some(command.seq);

        let Engine {
            arms,
            group,
            task,
            hold_z,
            max_state_age,
            history,
            commands,
            status,
            clearance,
            margins,
            stopped,
            ..
        } = self;
        let n = arms.len();
        let matched: Result<&Entry, NoState> =
            if command.velocity.len() != n || command.num_arms != n as i32 {
                Err(NoState::ArmCount {
                    num_arms: command.num_arms,
                    got: command.velocity.len(),
                    expected: n,
                })
            } else {
                match history.get(command.seq) {
                    None => Err(NoState::UnknownSeq),
                    Some(e) if e.state.utime != command.utime => Err(NoState::UtimeMismatch {
                        state: e.state.utime,
                        command: command.utime,
                    }),
                    Some(e) => Ok(e),
                }
            };
        let (state, received) = match matched {
            Err(why) => {
                let mut flags = ResolutionStatus::FLAG_NO_STATE;
                if held {
                    flags |= ResolutionStatus::FLAG_HOLD;
                }
                write_zero(
                    *task,
                    *hold_z,
                    command,
                    None,
                    flags,
                    commands,
                    status,
                    |_| flags,
                );
                let zero = if held {
                    ZeroCause::Held
                } else {
                    ZeroCause::NoState(why)
                };
                return Ok(Answer {
                    zero: Some(zero),
                    repeat,
                });
            }
            Ok(e) => (&e.state, e.received),
        };
        if held {
            let flags = ResolutionStatus::FLAG_HOLD;
            write_zero(
                *task,
                *hold_z,
                command,
                Some(state),
                flags,
                commands,
                status,
                |_| flags,
            );
            return Ok(Answer {
                zero: Some(ZeroCause::Held),
                repeat,
            });
        }
        if let Some(limit) = *max_state_age {
            let age = now.saturating_duration_since(received);
            if age > limit {
                let flags = ResolutionStatus::FLAG_STALE_STATE;
                write_zero(
                    *task,
                    *hold_z,
                    command,
                    Some(state),
                    flags,
                    commands,
                    status,
                    |_| flags,
                );
                return Ok(Answer {
                    zero: Some(ZeroCause::Stale { age, limit }),
                    repeat,
                });
            }
        }

        let command_bad = |i: usize| !all_finite(&command.velocity[i]);
        let state_bad = |i: usize| !entry_is_finite(&state.arms[i]);
        let first_bad = (0..n)
            .find(|&i| command_bad(i))
            .map(|arm| NonFinite::Command { arm })
            .or_else(|| {
                (0..n)
                    .find(|&i| state_bad(i))
                    .map(|arm| NonFinite::State { arm })
            });
        if let Some(where_) = first_bad {
            let flag = ResolutionStatus::FLAG_NON_FINITE;
            write_zero(
                *task,
                *hold_z,
                command,
                Some(state),
                flag,
                commands,
                status,
                |i| {
                    if command_bad(i) || state_bad(i) {
                        flag
                    } else {
                        0
                    }
                },
            );
            return Ok(Answer {
                zero: Some(ZeroCause::NonFinite(where_)),
                repeat,
            });
        }

        for (i, entry) in state.arms.iter().enumerate() {
            group.set_input(
                i,
                &entry.jacobian,
                &entry.joint_position,
                entry.position,
                request(*hold_z, command.velocity[i]),
            );
        }
        let report = match group.resolve() {
            Ok(r) => r,
            // The group was built with one resolver per arm and is given one input per arm.
            Err(_) => resolution::GroupReport {
                scale: 1.0,
                flags: resolution::FLAG_NON_FINITE,
            },
        };
        if report.flags & resolution::FLAG_NON_FINITE != 0 {
            let flag = ResolutionStatus::FLAG_NON_FINITE;
            let group = &*group;
            write_zero(
                *task,
                *hold_z,
                command,
                Some(state),
                flag,
                commands,
                status,
                |i| group.summary(i).map_or(flag, |s| s.flags as i32 & flag),
            );
            return Ok(Answer {
                zero: Some(ZeroCause::NonFinite(NonFinite::Result)),
                repeat,
            });
        }

        let links = group.clearance();
        let pair_name = |pair: usize| {
            clearance
                .as_ref()
                .and_then(|c| c.pair_names.get(pair))
                .map_or("", String::as_str)
        };
        // The formation guarantee (docs/nfppc.md#link-clearance): slowed by the clearance with
        // too little margin left, or stopped so already: zero, latched.
        if let Some(c) = clearance.as_ref() {
            let margin = margins
                .iter()
                .flatten()
                .find(|(seq, _)| *seq < command.seq)
                .map(|&(_, m)| m);
            if stopped.is_none()
                && report.flags & resolution::FLAG_CLEARANCE_SCALED != 0
                && let Some(margin) = margin.filter(|&m| m < c.stop_margin)
            {
                *stopped = Some(ZeroCause::ClearanceStop {
                    margin,
                    scale: links.scale,
                    stop_margin: c.stop_margin,
                });
            }
        }
        if let Some(cause) = *stopped {
            let flag = ResolutionStatus::FLAG_CLEARANCE_STOP;
            write_zero(
                *task,
                *hold_z,
                command,
                Some(state),
                flag,
                commands,
                status,
                |_| flag,
            );
            write_links(status, links, group, pair_name);
            return Ok(Answer {
                zero: Some(cause),
                repeat,
            });
        }

        let planner_hold = command.flags & EeVelocityCommand::FLAG_HOLD != 0;
        let planner_fault = command.flags & EeVelocityCommand::FLAG_FAULT_ZERO != 0;
        status.utime = command.utime;
        status.seq = command.seq;
        status.scale = report.scale;
        status.flags = report.flags as i32;
        if planner_hold {
            status.flags |= ResolutionStatus::FLAG_HOLD;
        }
        for (i, ((out, report_arm), entry)) in commands
            .iter_mut()
            .zip(status.arms.iter_mut())
            .zip(&state.arms)
            .enumerate()
        {
            let summary = group.summary(i).unwrap_or_default();
            out.velocity.copy_from_slice(group.qdot(i));
            lineage(out, command, Some(entry));
            out.flags = 0;
            if report.scale < 1.0 {
                out.flags |= ArmCommand::FLAG_SCALED;
            }
            if summary.position_limited_joints != 0 {
                out.flags |= ArmCommand::FLAG_POSITION_LIMITED;
            }
            if planner_hold {
                out.flags |= ArmCommand::FLAG_HOLD;
            }
            if planner_fault {
                out.flags |= ArmCommand::FLAG_SAFE_ZERO;
            }
            report_arm.min_singular_value = summary.sigma_min;
            report_arm.damping = summary.damping;
            report_arm.task_error = summary.task_error;
            report_arm.saturated_joints = summary.saturated_joints as i32;
            report_arm.position_limited_joints = summary.position_limited_joints as i32;
            report_arm.flags = summary.flags as i32;
            if planner_hold {
                report_arm.flags |= ResolutionStatus::FLAG_HOLD;
            }
        }
        write_links(status, links, group, pair_name);
        Ok(Answer { zero: None, repeat })
    }

    /// Zero velocity for every arm with the last answer's lineage and FLAG_SAFE_ZERO: the
    /// safe state on stop. `false` (nothing written) before the first answer.
    pub fn safe_stop(&mut self) -> bool {
        if self.last_answered.is_none() {
            return false;
        }
        for c in &mut self.commands {
            c.velocity.iter_mut().for_each(|v| *v = 0.0);
            c.flags = ArmCommand::FLAG_SAFE_ZERO;
        }
        true
    }
}

/// The arm's requested linear velocity: a held z row asks for vz = 0.
fn request(hold_z: bool, v: [f64; 3]) -> [f64; 3] {
    if hold_z { [v[0], v[1], 0.0] } else { v }
}

/// ‖u‖ over the task rows (a zero achieves none of the request): without overflow for a
/// finite request (saturated at f64::MAX), 0 for a non-finite one.
fn requested_speed(task: TaskRows, hold_z: bool, v: [f64; 3]) -> f64 {
    let u = request(hold_z, v);
    let rows = match task {
        TaskRows::PlanarXy => 2,
        TaskRows::Xyz | TaskRows::Full => 3,
    };
    if !all_finite(&u[..rows]) {
        return 0.0;
    }
    finite::saturate(finite::norm(&u[..rows]))
}

/// Seq and origin: the arm status the state entry came from, or unknown (`arm_seq` −1, the
/// command's utime) without a matching state.
fn lineage(out: &mut ArmCommand, command: &EeVelocityCommand, entry: Option<&EeArmState>) {
    out.seq = command.seq;
    match entry {
        Some(e) => {
            out.arm_seq = e.arm_seq;
            out.utime = e.arm_utime;
        }
        None => {
            out.arm_seq = -1;
            out.utime = command.utime;
        }
    }
}

/// Zero joint velocity for every arm: status `flags`, per-arm status flags from `arm_flags`,
/// arm commands FLAG_HOLD when held, FLAG_SAFE_ZERO otherwise.
#[allow(clippy::too_many_arguments)]
fn write_zero(
    task: TaskRows,
    hold_z: bool,
    command: &EeVelocityCommand,
    state: Option<&EeState>,
    flags: i32,
    commands: &mut [ArmCommand],
    status: &mut ResolutionStatus,
    arm_flags: impl Fn(usize) -> i32,
) {
    status.utime = command.utime;
    status.seq = command.seq;
    status.scale = 1.0;
    status.flags = flags;
    status.min_distance = ResolutionStatus::NO_DISTANCE;
    status.closest_pair.clear();
    status.clearance_scale = 1.0;
    status.active_constraints = 0;
    let command_flags = if flags & ResolutionStatus::FLAG_HOLD != 0 {
        ArmCommand::FLAG_HOLD
    } else {
        0
    } | if flags & !ResolutionStatus::FLAG_HOLD != 0 {
        ArmCommand::FLAG_SAFE_ZERO
    } else {
        0
    };
    for (i, (out, report_arm)) in commands.iter_mut().zip(status.arms.iter_mut()).enumerate() {
        out.velocity.iter_mut().for_each(|v| *v = 0.0);
        lineage(out, command, state.and_then(|s| s.arms.get(i)));
        out.flags = command_flags;
        report_arm.min_singular_value = 0.0;
        report_arm.damping = 0.0;
        report_arm.task_error = command
            .velocity
            .get(i)
            .map_or(0.0, |&v| requested_speed(task, hold_z, v));
        report_arm.saturated_joints = 0;
        report_arm.position_limited_joints = 0;
        report_arm.flags = arm_flags(i);
        report_arm.min_distance = ResolutionStatus::NO_DISTANCE;
        report_arm.closest_pair.clear();
    }
}

/// The link distances of the last resolve into the status (overall and per arm), the pair
/// names copied into the reused strings.
fn write_links<'a>(
    status: &mut ResolutionStatus,
    links: ClearanceSummary,
    group: &Group,
    pair_name: impl Fn(usize) -> &'a str,
) {
    let (distance, pair) = links
        .closest
        .map_or((ResolutionStatus::NO_DISTANCE, ""), |(d, p)| {
            (d, pair_name(p))
        });
    status.min_distance = distance;
    status.closest_pair.clear();
    status.closest_pair.push_str(pair);
    status.clearance_scale = links.scale;
    status.active_constraints = links.active as i32;
    for (i, arm) in status.arms.iter_mut().enumerate() {
        let closest = group.summary(i).and_then(|s| s.closest);
        let (distance, pair) = closest.map_or((ResolutionStatus::NO_DISTANCE, ""), |(d, p)| {
            (d, pair_name(p))
        });
        arm.min_distance = distance;
        arm.closest_pair.clear();
        arm.closest_pair.push_str(pair);
    }
}
