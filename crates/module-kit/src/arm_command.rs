//! The arm driver's side of the `<ARM>_COMMAND` contract, shared by every driver (sim-arm,
//! arm-io) so that they accept, refuse and stop on exactly the same commands.
//!
//! [`check`] is what every command must pass before any seq logic: the arm's name, its
//! joint count, finite values, braked joints exactly 0. [`triage`] then says what a checked
//! command means in the run mode: a safety zero stops a real-time arm at once, whatever
//! status it answers; a command that answers no status (`arm_seq` < 0) is never stepped with.
//! [`Triage::account`] keeps the counters and reports the bad input the same way in every
//! driver; what a zero means for the hardware stays the driver's.
//! In lockstep, [`retries_exhausted`] and [`count_retry`] are the retry rule: re-publish a
//! status whose commands are late, fault after `max_retries` (never before the first command).

use lcmtypes::dualarm::ArmCommand;

use crate::{Context, RunMode};

/// MODULE_STATUS counters every driver keeps for the commands [`Triage::account`] judges.
pub mod counters {
    /// Lockstep re-publications of a status whose commands did not arrive in time.
    pub const RETRIES: &str = "retries";
    /// Commands for a seq other than the one awaited (lockstep), older than the latest
    /// accepted one (real time), or a lockstep safety zero that answers no status.
    pub const STALE_COMMANDS: &str = "stale_commands";
    /// Safety zeros (joint-resolution had no usable state) applied at once in real time.
    pub const SAFE_ZEROS: &str = "safe_zeros";
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("command names arm `{got}` on the channel of arm `{expected}`")]
    WrongArm { expected: String, got: String },
    #[error("arm `{arm}` has {expected} joints, the command has {got} velocities")]
    JointCount {
        arm: String,
        expected: usize,
        got: usize,
    },
    #[error("arm `{arm}` joint {joint}: non-finite velocity {value}")]
    NonFinite {
        arm: String,
        joint: usize,
        value: f64,
    },
    #[error("arm `{arm}` joint {joint} is braked but was commanded {value} rad/s (must be 0)")]
    BrakedJointMoved {
        arm: String,
        joint: usize,
        value: f64,
    },
}

/// Checks a command's arm name and values for arm `arm` with `joints` joints, of which
/// `actuated(j)` says whether joint j (from 0) is commanded. Joints in errors count from 1.
pub fn check(
    arm: &str,
    joints: usize,
    actuated: impl Fn(usize) -> bool,
    arm_name: &str,
    velocity: &[f64],
) -> Result<(), CommandError> {
    if arm_name != arm {
        return Err(CommandError::WrongArm {
            expected: arm.to_string(),
            got: arm_name.to_string(),
        });
    }
    if velocity.len() != joints {
        return Err(CommandError::JointCount {
            arm: arm.to_string(),
            expected: joints,
            got: velocity.len(),
        });
    }
    if let Some((j, &value)) = velocity.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(CommandError::NonFinite {
            arm: arm.to_string(),
            joint: j + 1,
            value,
        });
    }
    // The message contract says braked joints are exactly 0; anything else means the sender
    // resolves a different scenario, and a real arm would not move them either.
    if let Some((j, &value)) = velocity
        .iter()
        .enumerate()
        .find(|(j, v)| !actuated(*j) && **v != 0.0)
    {
        return Err(CommandError::BrakedJointMoved {
            arm: arm.to_string(),
            joint: j + 1,
            value,
        });
    }
    Ok(())
}

/// What a checked command asks of the driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Triage {
    /// A safety zero in real time: stop the arm now, whatever status it answers (waiting
    /// for the command timeout would keep it moving). Count it as a safe zero.
    pub zero_now: bool,
    /// What follows.
    pub then: Then,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Then {
    /// Hand it to the mode's command logic (it answers status `arm_seq`).
    Command,
    /// Done: a real-time safety zero that answers no status.
    Nothing,
    /// A lockstep safety zero that answers no status: it cannot be stepped with (the retry
    /// handles it). Count it as stale.
    Stale,
    /// No safety zero, yet it answers no status: bad input.
    NoStatus,
}

impl Triage {
    /// Counts and reports what the triage decided (after the driver applied `zero_now`):
    /// a safe zero, a stale command, a command that answers no status (bad input on
    /// `channel`). True when the command goes on to the mode's command logic.
    pub fn account<M: 'static>(&self, ctx: &mut Context<M>, channel: &str, arm_seq: i64) -> bool {
        if self.zero_now {
            ctx.add_counter(counters::SAFE_ZEROS, 1);
        }
        match self.then {
            Then::Command => true,
            Then::Nothing => false,
            Then::Stale => {
                ctx.add_counter(counters::STALE_COMMANDS, 1);
                false
            }
            Then::NoStatus => {
                ctx.bad_input(format_args!(
                    "{channel}: arm_seq {arm_seq} answers no status"
                ));
                false
            }
        }
    }
}

/// Lockstep: the retry timer expired for status `seq` with the commands of the `missing` arms
/// not in after `retries` re-publications. The fault reason once `max_retries` is reached —
/// never while an arm still waits for its first command (`starting`: the pipeline may take
/// long to come up) — else None, and the driver re-publishes ([`count_retry`]).
pub fn retries_exhausted<'a>(
    seq: i64,
    retries: i32,
    max_retries: u32,
    starting: bool,
    missing: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    if starting || i64::from(retries) < i64::from(max_retries) {
        return None;
    }
    let missing: Vec<&str> = missing.into_iter().collect();
    Some(format!(
        "no command for seq {seq} from {} after {retries} retries",
        missing.join(", ")
    ))
}

/// Counts a lockstep re-publication of status `seq`: the RETRIES counter and a debug line.
/// Returns the status's new retry count.
pub fn count_retry<M: 'static>(ctx: &mut Context<M>, seq: i64, retries: i32) -> i32 {
    let retries = retries.saturating_add(1);
    ctx.add_counter(counters::RETRIES, 1);
    tracing::debug!(seq, retries, "status re-published");
    retries
}

/// What `command` (already [`check`]ed) means in `mode`.
pub fn triage(mode: RunMode, command: &ArmCommand) -> Triage {
    let safe_zero = command.flags & ArmCommand::FLAG_SAFE_ZERO != 0;
    let answers_a_status = command.arm_seq >= 0;
    let zero_now = safe_zero && mode == RunMode::Realtime;
    let then = match (safe_zero, answers_a_status, mode) {
        (_, true, _) => Then::Command,
        (true, false, RunMode::Realtime) => Then::Nothing,
        (true, false, RunMode::Lockstep) => Then::Stale,
        (false, false, _) => Then::NoStatus,
    };
    Triage { zero_now, then }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn braked_3(j: usize) -> bool {
        j != 2
    }

    #[test]
    fn retries_run_out_only_after_max_retries_and_never_while_starting() {
        assert_eq!(retries_exhausted(7, 2, 3, false, ["left"]), None);
        assert_eq!(retries_exhausted(7, 3, 3, true, ["left"]), None, "starting");
        assert_eq!(
            retries_exhausted(7, 3, 3, false, ["left", "right"]).as_deref(),
            Some("no command for seq 7 from left, right after 3 retries")
        );
        assert!(
            retries_exhausted(7, 0, 0, false, ["left"]).is_some(),
            "no retries allowed"
        );
    }

    #[test]
    fn check_refuses_each_kind_of_bad_command_and_passes_a_good_one() {
        let ok = [0.1, 0.0, 0.0, -0.2];
        assert_eq!(check("left", 4, braked_3, "left", &ok), Ok(()));
        assert!(matches!(
            check("left", 4, braked_3, "right", &ok),
            Err(CommandError::WrongArm { .. })
        ));
        assert!(matches!(
            check("left", 4, braked_3, "left", &ok[..3]),
            Err(CommandError::JointCount {
                expected: 4,
                got: 3,
                ..
            })
        ));
        assert!(matches!(
            check("left", 4, braked_3, "left", &[0.0, f64::NAN, 0.0, 0.0]),
            Err(CommandError::NonFinite { joint: 2, .. })
        ));
        assert!(matches!(
            check("left", 4, braked_3, "left", &[0.0, 0.0, 1e-9, 0.0]),
            Err(CommandError::BrakedJointMoved { joint: 3, .. })
        ));
    }

    #[test]
    fn triage_stops_real_time_at_once_and_never_steps_without_a_status() {
        let cmd = |flags: i32, arm_seq: i64| ArmCommand {
            flags,
            arm_seq,
            ..Default::default()
        };
        let zero = ArmCommand::FLAG_SAFE_ZERO;
        let t = |mode, c: &ArmCommand| {
            let t = triage(mode, c);
            (t.zero_now, t.then)
        };
        use RunMode::{Lockstep, Realtime};
        assert_eq!(t(Realtime, &cmd(0, 5)), (false, Then::Command));
        assert_eq!(t(Lockstep, &cmd(0, 5)), (false, Then::Command));
        assert_eq!(t(Realtime, &cmd(zero, 5)), (true, Then::Command));
        assert_eq!(t(Lockstep, &cmd(zero, 5)), (false, Then::Command));
        assert_eq!(t(Realtime, &cmd(zero, -1)), (true, Then::Nothing));
        assert_eq!(t(Lockstep, &cmd(zero, -1)), (false, Then::Stale));
        assert_eq!(t(Realtime, &cmd(0, -1)), (false, Then::NoStatus));
        assert_eq!(t(Lockstep, &cmd(0, -1)), (false, Then::NoStatus));
    }
}
