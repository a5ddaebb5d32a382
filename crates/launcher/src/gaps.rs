//! Gap detection on the channels whose messages carry a `seq` (`<ARM>_STATUS`,
//! `<ARM>_COMMAND`, EE_STATE, EE_VELOCITY_COMMAND, PLANNER_STATUS, RESOLUTION_STATUS).
//!
//! Per channel: `seq == last` is a repeat (a lockstep retry re-publishes the same seq), not a
//! gap; `seq > last + 1` counts the seqs in between as missing; `seq < last` is a restart of
//! the sequence (a module restarted, or a planner reset) and counts nothing missing. UDP on
//! one host does not reorder one publisher's datagrams, so a late message is not expected.
//! A seq of −1 is a waiting status (PLANNER_STATUS before the first state of a run): no
//! position in the sequence, so no gap and no baseline. An operator reset starts a new
//! baseline on every channel ([`GapTracker::new_baseline`]): what follows is a new run.

use std::collections::BTreeMap;

/// What one channel's seqs looked like.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SeqStats {
    pub messages: u64,
    pub first: Option<i64>,
    pub last: Option<i64>,
    /// Seqs skipped over (lost somewhere between publisher and this receiver).
    pub missing: u64,
    /// The same seq again (lockstep retries).
    pub repeats: u64,
    /// The seq went backwards (the publisher started over).
    pub restarts: u64,
    /// Waiting statuses (seq −1): not in the sequence.
    pub waiting: u64,
}

impl SeqStats {
    pub fn observe(&mut self, seq: i64) {
        self.messages += 1;
        if seq == WAITING_SEQ {
            self.waiting += 1;
            return;
        }
        match self.last {
            None => {
                // After a new baseline the first seq of the recording stays the first.
                self.first.get_or_insert(seq);
            }
            Some(last) if seq == last => self.repeats += 1,
            Some(last) if seq > last => self.missing += (seq - last - 1) as u64,
            Some(_) => self.restarts += 1,
        }
        self.last = Some(seq);
    }

    /// The next seq starts a new baseline (counts kept).
    pub fn new_baseline(&mut self) {
        self.last = None;
    }
}

/// The seq of a status that is not in the sequence: PLANNER_STATUS waiting for a run's first
/// state (after the start and after every reset).
pub const WAITING_SEQ: i64 = -1;

/// Seq statistics of every channel seen with a seq-carrying type.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GapTracker {
    pub channels: BTreeMap<String, SeqStats>,
}

impl GapTracker {
    pub fn observe(&mut self, channel: &str, seq: i64) {
        match self.channels.get_mut(channel) {
            Some(s) => s.observe(seq),
            None => {
                let mut s = SeqStats::default();
                s.observe(seq);
                self.channels.insert(channel.to_string(), s);
            }
        }
    }

    /// An operator reset: every channel's next seq is a new baseline, not a gap.
    pub fn new_baseline(&mut self) {
        for s in self.channels.values_mut() {
            s.new_baseline();
        }
    }

    pub fn missing(&self) -> u64 {
        self.channels.values().map(|s| s.missing).sum()
    }

    pub fn repeats(&self) -> u64 {
        self.channels.values().map(|s| s.repeats).sum()
    }
}

/// The `seq` of a raw message of a seq-carrying type (after its fingerprint, utime,
/// stack_id and instance: `lcmtypes::header`), without decoding the rest. `None` for other
/// types or short data.
pub fn peek_seq(data: &[u8]) -> Option<i64> {
    lcmtypes::header::seq(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seqs: &[i64]) -> SeqStats {
        let mut s = SeqStats::default();
        for &q in seqs {
            s.observe(q);
        }
        s
    }

    #[test]
    fn consecutive_seqs_have_no_gap() {
        let s = run(&[5, 6, 7, 8]);
        assert_eq!((s.messages, s.missing, s.repeats), (4, 0, 0));
        assert_eq!((s.first, s.last), (Some(5), Some(8)));
    }

    #[test]
    fn skipped_seqs_are_counted_missing() {
        let s = run(&[0, 1, 4, 5, 10]);
        assert_eq!(s.missing, 2 + 4);
    }

    #[test]
    fn a_repeated_seq_is_a_retry_not_a_gap() {
        let s = run(&[0, 1, 1, 1, 2, 3, 3, 4]);
        assert_eq!((s.missing, s.repeats), (0, 3));
    }

    #[test]
    fn a_retry_after_a_gap_counts_both_once() {
        let s = run(&[0, 3, 3, 4]);
        assert_eq!((s.missing, s.repeats), (2, 1));
    }

    #[test]
    fn going_backwards_is_a_restart() {
        let s = run(&[0, 1, 2, 0, 1, 2]);
        assert_eq!((s.missing, s.repeats, s.restarts), (0, 0, 1));
    }

    #[test]
    fn a_waiting_status_is_not_a_gap() {
        // The planner's seq −1 between runs (after a reset), then the run goes on.
        let s = run(&[4998, 4999, 5000, -1, -1, 5001, 5002]);
        assert_eq!((s.missing, s.repeats, s.restarts, s.waiting), (0, 0, 0, 2));
        assert_eq!((s.first, s.last), (Some(4998), Some(5002)));
        // A run that starts waiting.
        let s = run(&[-1, 0, 1]);
        assert_eq!((s.missing, s.restarts, s.first), (0, 0, Some(0)));
    }

    #[test]
    fn a_reset_starts_a_new_baseline() {
        let mut g = GapTracker::default();
        for q in [0, 1, 2] {
            g.observe("EE_STATE", q);
        }
        g.new_baseline();
        // The new run's first seq, far ahead: not thousands missing, not a restart.
        g.observe("EE_STATE", 9000);
        g.observe("EE_STATE", 9001);
        g.observe("EE_STATE", 9003);
        let s = &g.channels["EE_STATE"];
        assert_eq!((s.missing, s.restarts, s.messages), (1, 0, 6));
    }

    #[test]
    fn channels_are_tracked_separately() {
        let mut g = GapTracker::default();
        // Two arms of one driver share seq values but not channels.
        for q in [0, 1, 2] {
            g.observe("LEFT_ARM_STATUS", q);
            g.observe("RIGHT_ARM_STATUS", q);
        }
        g.observe("RIGHT_ARM_STATUS", 4);
        assert_eq!(g.channels["LEFT_ARM_STATUS"].missing, 0);
        assert_eq!(g.channels["RIGHT_ARM_STATUS"].missing, 1);
        assert_eq!(g.missing(), 1);
    }

    #[test]
    fn peek_reads_seq_of_seq_types_only() {
        use lcm_codec::Message;
        use lcmtypes::dualarm::{ArmStatus, PlannerStatus};
        let st = ArmStatus {
            seq: 42,
            utime: 7,
            stack_id: 8,
            instance: 9,
            ..Default::default()
        };
        assert_eq!(peek_seq(&st.encode().unwrap()), Some(42));
        let ps = PlannerStatus {
            seq: -3,
            ..Default::default()
        };
        assert_eq!(peek_seq(&ps.encode().unwrap()), Some(-3));
        let ms = lcmtypes::dualarm::ModuleStatus::default();
        assert_eq!(peek_seq(&ms.encode().unwrap()), None);
        assert_eq!(peek_seq(b"short"), None);
    }
}
