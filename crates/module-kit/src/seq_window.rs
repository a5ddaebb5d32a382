//! Which seq and utime a consumer accepts from the producer of one input channel
//! (docs/architecture.md#accepted-windows): the one rule every module applies, so that no
//! single message, whatever its seq or utime, can move a consumer's notion of "current" so
//! far that genuine traffic is refused.
//!
//! A [`SeqWindow`] keeps, for one channel (one producer), the producer's instance and the
//! seq and utime of the message it accepted last ("current"). [`SeqWindow::check`] says what a
//! new message is to it ([`Admit`]) or why it is outside the window ([`OutOfWindow`]: bad
//! input); the consumer checks the message's content and then [`SeqWindow::commit`]s it, so a
//! message refused for any reason never moves "current". Pure: the receive time and the
//! liveness of instances (MODULE_STATUS heard, [`crate::Context::is_live_instance`]) are
//! passed in.
//!
//! - From the current instance: lockstep accepts the seq in progress again (a retry, with the
//!   same utime) or the next (seq + 1); real time a strictly newer seq at most
//!   [`Limits::max_jump`] ahead. In both, utime may not go back and may advance at most
//!   `Δseq` × [`Limits::max_period_us`].
//! - From another instance: a new baseline only if that instance is live (a genuine restart
//!   of the producer); otherwise bad input. Never guessed from seq numbers.
//! - A baseline is provisional until a message lands in its window: the first message of a
//!   run (at start, after [`SeqWindow::reset`] on an operator reset) is adopted whatever its
//!   instance, and while provisional, a message of a live instance outside its window
//!   replaces it (a forged first message cannot lock the genuine producer out).
//! - A long gap: when nothing was accepted for longer than [`MAX_GAP`] (received time), the
//!   baseline counts as provisional again: the producer's next message, if its instance is
//!   live, starts a new baseline however far its seq or utime moved.

use std::time::{Duration, Instant};

use lcmtypes::dualarm::EeState;

use crate::RunMode;

/// Real time: the longest gap the window bridges (and the silence after which a live
/// producer's next message is a new baseline).
pub const MAX_GAP: Duration = Duration::from_secs(10);

/// µs: the longest producer period the utime check allows per seq step (no stack period is
/// longer than a second; a real-time tick that is late or skipped still advances one seq).
pub const MAX_PERIOD_US: i64 = 1_000_000;

/// The window's bounds for one channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Lockstep: the same seq (a retry) or the next. Real time: strictly newer.
    pub lockstep: bool,
    /// The largest seq step accepted (lockstep 1).
    pub max_jump: i64,
    /// µs, the largest utime advance per seq step.
    pub max_period_us: i64,
    /// Nothing accepted for longer than this: the baseline is provisional again.
    pub max_gap: Duration,
}

impl Limits {
    /// The bounds for a producer publishing every `period` (the scenario's control period):
    /// real time, [`MAX_GAP`] of its ticks.
    pub fn new(mode: RunMode, period: Duration) -> Limits {
        let period_s = period.as_secs_f64().max(1e-9);
        let max_jump = match mode {
            RunMode::Lockstep => 1,
            RunMode::Realtime => (MAX_GAP.as_secs_f64() / period_s).ceil().clamp(1.0, 1e15) as i64,
        };
        let period_us = (period_s * 1e6).ceil() as i64;
        Limits {
            lockstep: mode == RunMode::Lockstep,
            max_jump,
            max_period_us: MAX_PERIOD_US.max(2 * period_us),
            max_gap: MAX_GAP,
        }
    }
}

/// Where a message is in its producer's stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// The producer's instance (its MODULE_STATUS instance).
    pub instance: i64,
    pub seq: i64,
    /// µs
    pub utime: i64,
}

/// Why a message starts a new baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rebase {
    /// Another instance, live in the stack: the producer restarted.
    Restart,
    /// A live instance's message replaces a provisional baseline it does not fit.
    Provisional,
    /// Nothing accepted for longer than the gap limit: a live producer's next message.
    AfterGap,
}

/// What an accepted message is to the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// No baseline yet (the first message of a run): adopted provisionally.
    First,
    /// The current seq again with the same utime (a lockstep retry).
    Repeat,
    /// Newer by `jump` seqs (lockstep: 1).
    Next { jump: i64 },
    /// A new baseline, whatever its seq.
    Rebase(Rebase),
}

impl Admit {
    /// The message starts a new baseline (first of a run or rebased): what the consumer kept
    /// of the previous producer's stream no longer applies.
    pub fn is_new_baseline(&self) -> bool {
        matches!(self, Admit::First | Admit::Rebase(_))
    }
}

/// Why a message is outside the window (bad input; "current" does not move).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum OutOfWindow {
    #[error("negative seq {seq}")]
    NegativeSeq { seq: i64 },
    #[error(
        "from instance {instance}, not live in the stack (the current producer is instance \
         {current})"
    )]
    UnknownInstance { instance: i64, current: i64 },
    #[error("seq {seq} is older than the current seq {current}")]
    Older { seq: i64, current: i64 },
    #[error("seq {seq} repeats the current seq (real time accepts only newer seqs)")]
    NotNewer { seq: i64 },
    #[error("seq {seq} is {jump} ahead of the current seq {current}, more than {max_jump}")]
    TooFarAhead {
        seq: i64,
        current: i64,
        jump: i64,
        max_jump: i64,
    },
    #[error("seq {seq} repeated with utime {utime} µs, the current one has {current} µs")]
    RepeatUtime { seq: i64, utime: i64, current: i64 },
    #[error("utime {utime} µs went back from the current {current} µs")]
    UtimeBack { utime: i64, current: i64 },
    #[error(
        "utime {utime} µs is {advance} µs after the current {current} µs, more than {jump} seq \
         × {max_period_us} µs"
    )]
    UtimeTooFar {
        utime: i64,
        current: i64,
        advance: i64,
        jump: i64,
        max_period_us: i64,
    },
}

impl OutOfWindow {
    /// Only the utime is outside the window (the seq is in it): what an EE_STATE looks like
    /// when an arm's driver restarted (its utime starts again) while kinematics went on.
    pub fn is_utime_only(&self) -> bool {
        matches!(
            self,
            OutOfWindow::UtimeBack { .. } | OutOfWindow::UtimeTooFar { .. }
        )
    }
}

/// The first arm whose EE_STATE entry comes from another driver instance than `previous`
/// (per arm, robot order): `(arm, its instance)`. An EE_STATE's utime is its arms' lineage,
/// so a consumer that sees one accepts its utime going back only when that instance is live
/// (the driver restarted).
pub fn lineage_change(previous: &[i64], state: &EeState) -> Option<(usize, i64)> {
    state
        .arms
        .iter()
        .zip(previous)
        .position(|(a, &p)| a.arm_instance != p)
        .map(|arm| (arm, state.arms[arm].arm_instance))
}

/// The driver instance of each arm's entry (robot order).
pub fn lineage(state: &EeState) -> Vec<i64> {
    state.arms.iter().map(|a| a.arm_instance).collect()
}

#[derive(Debug, Clone, Copy)]
struct Current {
    stamp: Stamp,
    /// Not confirmed yet by a message in its window.
    provisional: bool,
    /// When the last accepted message was received.
    accepted_at: Instant,
}

/// One channel's producer and its current seq and utime (see the module documentation).
#[derive(Debug, Clone)]
pub struct SeqWindow {
    limits: Limits,
    current: Option<Current>,
}

impl SeqWindow {
    pub fn new(limits: Limits) -> SeqWindow {
        SeqWindow {
            limits,
            current: None,
        }
    }

    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// The last accepted message's stamp (`None` before the first of a run).
    pub fn current(&self) -> Option<Stamp> {
        self.current.map(|c| c.stamp)
    }

    /// The current baseline is not confirmed yet.
    pub fn is_provisional(&self) -> bool {
        self.current.is_none_or(|c| c.provisional)
    }

    /// What `stamp`, received at `now`, is to the window; `live(instance)` says whether an
    /// instance is live in the stack (asked only for an instance that needs it).
    pub fn check(
        &self,
        stamp: Stamp,
        now: Instant,
        live: impl Fn(i64) -> bool,
    ) -> Result<Admit, OutOfWindow> {
        if stamp.seq < 0 {
            return Err(OutOfWindow::NegativeSeq { seq: stamp.seq });
        }
        let Some(current) = self.current else {
            return Ok(Admit::First);
        };
        let same_instance = stamp.instance == current.stamp.instance;
        let in_window = if same_instance {
            self.in_window(current.stamp, stamp)
        } else {
            Err(OutOfWindow::UnknownInstance {
                instance: stamp.instance,
                current: current.stamp.instance,
            })
        };
        let refusal = match in_window {
            Ok(admit) => return Ok(admit),
            Err(e) => e,
        };
        let gap = now.saturating_duration_since(current.accepted_at) > self.limits.max_gap;
        if !(current.provisional || gap || !same_instance) || !live(stamp.instance) {
            return Err(refusal);
        }
        Ok(Admit::Rebase(if gap {
            Rebase::AfterGap
        } else if current.provisional {
            Rebase::Provisional
        } else {
            Rebase::Restart
        }))
    }

    /// The window of `current` for a message of the same instance.
    fn in_window(&self, current: Stamp, stamp: Stamp) -> Result<Admit, OutOfWindow> {
        let jump = stamp.seq.saturating_sub(current.seq);
        if jump < 0 {
            return Err(OutOfWindow::Older {
                seq: stamp.seq,
                current: current.seq,
            });
        }
        if jump == 0 {
            if !self.limits.lockstep {
                return Err(OutOfWindow::NotNewer { seq: stamp.seq });
            }
            if stamp.utime != current.utime {
                return Err(OutOfWindow::RepeatUtime {
                    seq: stamp.seq,
                    utime: stamp.utime,
                    current: current.utime,
                });
            }
            return Ok(Admit::Repeat);
        }
        if jump > self.limits.max_jump {
            return Err(OutOfWindow::TooFarAhead {
                seq: stamp.seq,
                current: current.seq,
                jump,
                max_jump: self.limits.max_jump,
            });
        }
        let advance = stamp.utime.saturating_sub(current.utime);
        if advance < 0 {
            return Err(OutOfWindow::UtimeBack {
                utime: stamp.utime,
                current: current.utime,
            });
        }
        if advance > jump.saturating_mul(self.limits.max_period_us) {
            return Err(OutOfWindow::UtimeTooFar {
                utime: stamp.utime,
                current: current.utime,
                advance,
                jump,
                max_period_us: self.limits.max_period_us,
            });
        }
        Ok(Admit::Next { jump })
    }

    /// The message `stamp` (admitted as `admit` by [`SeqWindow::check`]) was accepted at
    /// `now`: it is current. A new baseline is provisional; a message in its window confirms
    /// it.
    pub fn commit(&mut self, stamp: Stamp, admit: Admit, now: Instant) {
        self.current = Some(Current {
            stamp,
            provisional: admit.is_new_baseline(),
            accepted_at: now,
        });
    }

    /// [`SeqWindow::check`], then [`SeqWindow::commit`] if it is in the window: for a
    /// consumer that checks nothing else before accepting.
    pub fn admit(
        &mut self,
        stamp: Stamp,
        now: Instant,
        live: impl Fn(i64) -> bool,
    ) -> Result<Admit, OutOfWindow> {
        let admit = self.check(stamp, now, live)?;
        self.commit(stamp, admit, now);
        Ok(admit)
    }

    /// An operator reset (or a new run the consumer starts): the next message is the first.
    pub fn reset(&mut self) {
        self.current = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PRODUCER: i64 = 11;
    const OTHER: i64 = 22;

    fn stamp(instance: i64, seq: i64, utime: i64) -> Stamp {
        Stamp {
            instance,
            seq,
            utime,
        }
    }

    /// A window at `period_us` whose producer has sent seq 100 at utime 100 periods,
    /// confirmed by seq 101.
    fn running(mode: RunMode, period_us: i64, t0: Instant) -> SeqWindow {
        let mut w = SeqWindow::new(Limits::new(mode, Duration::from_micros(period_us as u64)));
        let no_one = |_| false;
        assert_eq!(
            w.admit(stamp(PRODUCER, 100, 100 * period_us), t0, no_one),
            Ok(Admit::First)
        );
        assert!(w.is_provisional());
        assert_eq!(
            w.admit(stamp(PRODUCER, 101, 101 * period_us), t0, no_one),
            Ok(Admit::Next { jump: 1 })
        );
        assert!(!w.is_provisional());
        w
    }

    #[test]
    fn limits_follow_the_rate_and_the_stated_gap() {
        let rt = Limits::new(RunMode::Realtime, Duration::from_millis(10));
        assert_eq!(rt.max_jump, 1000);
        assert_eq!(rt.max_period_us, MAX_PERIOD_US);
        assert!(!rt.lockstep);
        let fast = Limits::new(RunMode::Realtime, Duration::from_micros(200));
        assert_eq!(fast.max_jump, 50_000);
        let ls = Limits::new(RunMode::Lockstep, Duration::from_millis(10));
        assert_eq!((ls.lockstep, ls.max_jump), (true, 1));
        let slow = Limits::new(RunMode::Realtime, Duration::from_secs(2));
        assert_eq!((slow.max_jump, slow.max_period_us), (5, 4_000_000));
    }

    #[test]
    fn lockstep_accepts_the_set_in_progress_and_the_next_only() {
        let t0 = Instant::now();
        let w = running(RunMode::Lockstep, 10_000, t0);
        let live = |_| true;
        assert_eq!(
            w.check(stamp(PRODUCER, 101, 1_010_000), t0, live),
            Ok(Admit::Repeat)
        );
        assert_eq!(
            w.check(stamp(PRODUCER, 102, 1_020_000), t0, live),
            Ok(Admit::Next { jump: 1 })
        );
        for (seq, utime, why) in [
            (101 + 1_000_000_000, 1_020_000, "seq +1e9"),
            (103, 1_030_000, "seq +2"),
            (96, 960_000, "seq -5"),
            (101, 1_010_001, "repeat with another utime"),
            (102, 1_010_000 + 1_000_000_000_000, "utime +1e12"),
            (102, 1_000_000, "utime back"),
        ] {
            assert!(
                w.check(stamp(PRODUCER, seq, utime), t0, live).is_err(),
                "{why}"
            );
        }
    }

    #[test]
    fn real_time_accepts_newer_seqs_within_the_bounded_jump() {
        let t0 = Instant::now();
        let w = running(RunMode::Realtime, 10_000, t0);
        let live = |_| true;
        assert_eq!(
            w.check(stamp(PRODUCER, 105, 1_060_000), t0, live),
            Ok(Admit::Next { jump: 4 })
        );
        assert_eq!(
            w.check(stamp(PRODUCER, 1101, 1_010_000 + 10_000_000), t0, live),
            Ok(Admit::Next { jump: 1000 })
        );
        assert_eq!(
            w.check(stamp(PRODUCER, 1102, 1_020_000), t0, live),
            Err(OutOfWindow::TooFarAhead {
                seq: 1102,
                current: 101,
                jump: 1001,
                max_jump: 1000
            })
        );
        assert_eq!(
            w.check(stamp(PRODUCER, 101, 1_010_000), t0, live),
            Err(OutOfWindow::NotNewer { seq: 101 })
        );
        assert!(matches!(
            w.check(stamp(PRODUCER, 96, 1_010_000), t0, live),
            Err(OutOfWindow::Older { .. })
        ));
        // One seq later, a second and a half later: more than one maximum period.
        assert!(matches!(
            w.check(stamp(PRODUCER, 102, 1_010_000 + 1_500_000), t0, live),
            Err(OutOfWindow::UtimeTooFar { .. })
        ));
        assert!(matches!(
            w.check(
                stamp(PRODUCER, 102, 1_010_000 + 1_000_000_000_000),
                t0,
                live
            ),
            Err(OutOfWindow::UtimeTooFar { .. })
        ));
        assert!(matches!(
            w.check(stamp(PRODUCER, i64::MAX, i64::MAX), t0, live),
            Err(OutOfWindow::TooFarAhead { .. })
        ));
        assert!(matches!(
            w.check(stamp(PRODUCER, 102, i64::MIN), t0, live),
            Err(OutOfWindow::UtimeBack { .. })
        ));
        assert_eq!(
            w.check(stamp(PRODUCER, -5, 0), t0, live),
            Err(OutOfWindow::NegativeSeq { seq: -5 })
        );
    }

    #[test]
    fn another_instance_is_a_restart_only_when_live() {
        for mode in [RunMode::Lockstep, RunMode::Realtime] {
            let t0 = Instant::now();
            let mut w = running(mode, 10_000, t0);
            let restarted = stamp(OTHER, 0, 0);
            assert_eq!(
                w.check(restarted, t0, |_| false),
                Err(OutOfWindow::UnknownInstance {
                    instance: OTHER,
                    current: PRODUCER
                })
            );
            // Only the new instance's liveness matters.
            assert!(w.check(restarted, t0, |i| i == PRODUCER).is_err());
            assert_eq!(
                w.admit(restarted, t0, |i| i == OTHER),
                Ok(Admit::Rebase(Rebase::Restart))
            );
            assert_eq!(w.current(), Some(restarted));
            // The old instance is out now, however plausible its seq.
            assert!(
                w.check(stamp(PRODUCER, 102, 1_020_000), t0, |_| false)
                    .is_err()
            );
            assert_eq!(
                w.check(stamp(OTHER, 1, 10_000), t0, |_| false),
                Ok(Admit::Next { jump: 1 })
            );
        }
    }

    #[test]
    fn a_refused_message_does_not_move_current() {
        let t0 = Instant::now();
        let w = running(RunMode::Realtime, 10_000, t0);
        let before = w.current();
        let _ = w.check(stamp(PRODUCER, 1_000_000_000, 1_020_000), t0, |_| true);
        assert_eq!(w.current(), before);
        // Check without commit (the consumer refused the content): still the same.
        let _ = w.check(stamp(PRODUCER, 102, 1_020_000), t0, |_| true);
        assert_eq!(w.current(), before);
    }

    #[test]
    fn a_provisional_baseline_gives_way_to_a_live_instance() {
        let t0 = Instant::now();
        let mut w = SeqWindow::new(Limits::new(RunMode::Lockstep, Duration::from_millis(10)));
        // A forged first message of an instance nobody heard.
        let forged = stamp(OTHER, 1_000_000_000, 1_000_000_000_000);
        assert_eq!(w.admit(forged, t0, |_| false), Ok(Admit::First));
        let genuine = stamp(PRODUCER, 0, 0);
        assert!(w.check(genuine, t0, |_| false).is_err(), "not live yet");
        assert_eq!(
            w.admit(genuine, t0, |i| i == PRODUCER),
            Ok(Admit::Rebase(Rebase::Provisional))
        );
        // The same for a forgery carrying the genuine instance: outside its window, it
        // gives way to the live producer while unconfirmed.
        w.reset();
        let live = |i| i == PRODUCER;
        let forged = stamp(PRODUCER, 1_000_000_000, 5);
        assert_eq!(w.admit(forged, t0, live), Ok(Admit::First));
        assert_eq!(
            w.admit(genuine, t0, live),
            Ok(Admit::Rebase(Rebase::Provisional))
        );
        assert_eq!(
            w.admit(stamp(PRODUCER, 1, 10_000), t0, live),
            Ok(Admit::Next { jump: 1 })
        );
        // Confirmed: the same forgery is now bad input.
        assert!(w.check(forged, t0, live).is_err());
    }

    #[test]
    fn a_reset_makes_the_next_message_the_first() {
        let t0 = Instant::now();
        let mut w = running(RunMode::Lockstep, 10_000, t0);
        w.reset();
        assert_eq!(w.current(), None);
        assert_eq!(w.check(stamp(OTHER, 5, 0), t0, |_| false), Ok(Admit::First));
    }

    #[test]
    fn after_a_long_gap_a_live_producer_starts_a_new_baseline() {
        let t0 = Instant::now();
        let w = running(RunMode::Realtime, 10_000, t0);
        let later = t0 + MAX_GAP + Duration::from_millis(1);
        // 20 s of ticks later: beyond the window.
        let resumed = stamp(PRODUCER, 2101, 1_010_000 + 20_000_000);
        assert!(w.check(resumed, t0 + MAX_GAP, |_| true).is_err());
        assert!(w.check(resumed, later, |_| false).is_err(), "not live");
        assert_eq!(
            w.check(resumed, later, |_| true),
            Ok(Admit::Rebase(Rebase::AfterGap))
        );
        // Within the window it is just the next message.
        assert_eq!(
            w.check(stamp(PRODUCER, 102, 1_020_000), later, |_| true),
            Ok(Admit::Next { jump: 1 })
        );
    }
}
