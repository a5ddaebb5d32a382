//! What the live bridge's LCM thread hands its publisher, pure: the raw bytes of the newest
//! message of every channel of the stack shown, and the recent arm statuses (the scene pairs
//! the newest EE_STATE with the status it answered). Nothing is decoded here but a rare
//! LAUNCH_CONFIG: the publisher decodes only what it sends, at its own rate. Everything is
//! bounded (one message per channel, [`MAX_CHANNELS`] channels, [`RECENT_STATUSES`] statuses
//! per arm channel), so the LCM thread never waits for the publisher and memory cannot grow:
//! what does not fit is dropped and counted.

use std::collections::{BTreeMap, VecDeque};

use lcmtypes::dualarm::{ArmStatus, LaunchConfig};
use lcmtypes::{Message, header};
use module_kit::channels;

/// Channels of one stack kept at most (more are a foreign flood: dropped and counted).
pub const MAX_CHANNELS: usize = 1024;

/// Arm statuses kept per arm-status channel, to find the one an EE_STATE answered
/// (kinematics answers within a tick or two; the rest is slack for a slow publisher).
pub const RECENT_STATUSES: usize = 64;

/// Counts of the hand-over.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counts {
    /// Messages offered.
    pub received: u64,
    /// Messages of the stack shown replaced by a newer one of their channel before the
    /// publisher took them (decimation to the output rate, by design).
    pub replaced: u64,
    /// Messages of another stack than the one shown (or before the first LAUNCH_CONFIG).
    pub other_stacks: u64,
    /// Messages too short to carry a stack id.
    pub undecodable: u64,
    /// Messages on a channel beyond [`MAX_CHANNELS`].
    pub dropped: u64,
}

/// The newest messages since the publisher last took them.
#[derive(Debug, Default)]
pub struct Batch {
    /// The stack shown (None before the first LAUNCH_CONFIG when no stack is fixed).
    pub stack: Option<i64>,
    /// Changes whenever another stack starts being shown: what the publisher keeps of the
    /// previous one is stale.
    pub generation: u64,
    /// The newest message per channel.
    pub channels: BTreeMap<String, Vec<u8>>,
    /// Per arm-status channel, the statuses since the last take, oldest first (at most
    /// [`RECENT_STATUSES`]).
    pub statuses: BTreeMap<String, VecDeque<Vec<u8>>>,
}

/// The hand-over store (behind a mutex between the two threads: each hold is a copy or a
/// swap).
#[derive(Debug)]
pub struct Newest {
    fixed_stack: Option<i64>,
    batch: Batch,
    counts: Counts,
}

fn push_bounded<T>(ring: &mut VecDeque<T>, item: T, bound: usize) -> bool {
    let full = ring.len() >= bound;
    if full {
        ring.pop_front();
    }
    ring.push_back(item);
    full
}

impl Newest {
    /// `fixed_stack`: show only this stack (from the start); None: the stack of the newest
    /// LAUNCH_CONFIG heard.
    pub fn new(fixed_stack: Option<i64>) -> Newest {
        Newest {
            fixed_stack,
            batch: Batch {
                stack: fixed_stack,
                ..Batch::default()
            },
            counts: Counts::default(),
        }
    }

    /// One message from the bus.
    pub fn offer(&mut self, channel: &str, data: &[u8]) {
        self.counts.received += 1;
        let Some(stack) = header::stack_id(data) else {
            self.counts.undecodable += 1;
            return;
        };
        if channel == channels::LAUNCH_CONFIG
            && self.batch.stack != Some(stack)
            && self.fixed_stack.is_none_or(|s| s == stack)
            && LaunchConfig::decode(data).is_ok()
        {
            // Another launch: what is kept of the previous one goes.
            self.batch.stack = Some(stack);
            self.batch.generation += 1;
            self.batch.channels.clear();
            self.batch.statuses.clear();
        }
        if self.batch.stack != Some(stack) {
            self.counts.other_stacks += 1;
            return;
        }
        if let Some(kept) = self.batch.channels.get_mut(channel) {
            kept.clear();
            kept.extend_from_slice(data);
            self.counts.replaced += 1;
        } else if self.batch.channels.len() < MAX_CHANNELS {
            self.batch
                .channels
                .insert(channel.to_string(), data.to_vec());
        } else {
            self.counts.dropped += 1;
            return;
        }
        if header::fingerprint(data) == Some(ArmStatus::FINGERPRINT) {
            if let Some(ring) = self.batch.statuses.get_mut(channel) {
                push_bounded(ring, data.to_vec(), RECENT_STATUSES);
            } else {
                self.batch
                    .statuses
                    .insert(channel.to_string(), VecDeque::from([data.to_vec()]));
            }
        }
    }

    /// Everything since the last take (the store keeps the stack shown).
    pub fn take(&mut self) -> Batch {
        Batch {
            stack: self.batch.stack,
            generation: self.batch.generation,
            channels: std::mem::take(&mut self.batch.channels),
            statuses: std::mem::take(&mut self.batch.statuses),
        }
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }
}

/// The publisher's recent arm statuses per channel (raw, at most [`RECENT_STATUSES`] each),
/// fed from every batch.
#[derive(Debug, Default)]
pub struct StatusHistory {
    rings: BTreeMap<String, VecDeque<Vec<u8>>>,
}

impl StatusHistory {
    pub fn absorb(&mut self, statuses: BTreeMap<String, VecDeque<Vec<u8>>>) {
        for (channel, fresh) in statuses {
            let ring = self.rings.entry(channel).or_default();
            for data in fresh {
                push_bounded(ring, data, RECENT_STATUSES);
            }
        }
    }

    pub fn clear(&mut self) {
        self.rings.clear();
    }

    /// Per channel, the status to draw: the newest whose seq `answered` names for its arm
    /// (an EE_STATE's arm_seq per arm name), else the channel's newest. Only the candidates
    /// with a wanted seq are decoded.
    pub fn answered(&self, answered: &[(String, i64)]) -> Vec<ArmStatus> {
        self.rings
            .values()
            .filter_map(|ring| {
                let found = ring.iter().rev().find_map(|data| {
                    let seq = header::seq(data)?;
                    if !answered.iter().any(|(_, s)| *s == seq) {
                        return None;
                    }
                    let status = ArmStatus::decode(data).ok()?;
                    answered
                        .iter()
                        .any(|(arm, s)| *s == seq && *arm == status.arm_name)
                        .then_some(status)
                });
                found.or_else(|| ArmStatus::decode(ring.back()?).ok())
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::dualarm::EeState;

    const STACK: i64 = 7;

    fn status(arm: &str, stack: i64, seq: i64) -> Vec<u8> {
        ArmStatus {
            stack_id: stack,
            seq,
            arm_name: arm.into(),
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    fn config(stack: i64) -> Vec<u8> {
        LaunchConfig {
            stack_id: stack,
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    fn ee(stack: i64, seq: i64) -> Vec<u8> {
        EeState {
            stack_id: stack,
            seq,
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    #[test]
    fn keeps_the_newest_per_channel_of_the_stack_shown_and_counts_the_rest() {
        let mut n = Newest::new(None);
        n.offer("EE_STATE", &ee(STACK, 1));
        assert_eq!(
            n.counts().other_stacks,
            1,
            "nothing is shown before a LAUNCH_CONFIG"
        );
        n.offer(channels::LAUNCH_CONFIG, &config(STACK));
        for seq in 1..=3 {
            n.offer("EE_STATE", &ee(STACK, seq));
        }
        n.offer("EE_STATE", &ee(STACK + 1, 9));
        n.offer("SHORT", &[1, 2, 3]);
        let b = n.take();
        assert_eq!(b.stack, Some(STACK));
        assert_eq!(header::seq(&b.channels["EE_STATE"]), Some(3));
        assert!(b.channels.contains_key(channels::LAUNCH_CONFIG));
        assert_eq!(
            *n.counts(),
            Counts {
                received: 7,
                replaced: 2,
                other_stacks: 2,
                undecodable: 1,
                dropped: 0,
            }
        );
        // A take empties the store but keeps the stack shown.
        n.offer("EE_STATE", &ee(STACK, 4));
        let b2 = n.take();
        assert_eq!(b2.channels.len(), 1);
        assert_eq!(b2.generation, b.generation);
        assert!(n.take().channels.is_empty());
    }

    #[test]
    fn a_new_launch_forgets_the_previous_one_and_a_fixed_stack_ignores_others() {
        let mut n = Newest::new(None);
        n.offer(channels::LAUNCH_CONFIG, &config(STACK));
        n.offer("LEFT_ARM_STATUS", &status("left", STACK, 1));
        let first = n.take().generation;
        n.offer("LEFT_ARM_STATUS", &status("left", STACK, 2));
        n.offer(channels::LAUNCH_CONFIG, &config(STACK + 1));
        let b = n.take();
        assert_eq!(b.stack, Some(STACK + 1));
        assert_ne!(b.generation, first);
        assert!(!b.channels.contains_key("LEFT_ARM_STATUS"));
        assert!(b.statuses.is_empty());
        // A LAUNCH_CONFIG that does not decode is not a launch.
        let mut bad = config(STACK + 2);
        bad.truncate(30);
        n.offer(channels::LAUNCH_CONFIG, &bad);
        assert_eq!(n.take().stack, Some(STACK + 1));

        let mut fixed = Newest::new(Some(STACK));
        fixed.offer("EE_STATE", &ee(STACK, 1));
        fixed.offer(channels::LAUNCH_CONFIG, &config(STACK + 1));
        fixed.offer("EE_STATE", &ee(STACK + 1, 2));
        let b = fixed.take();
        assert_eq!(b.stack, Some(STACK));
        assert_eq!(header::seq(&b.channels["EE_STATE"]), Some(1));
        assert_eq!(fixed.counts().other_stacks, 2);
    }

    #[test]
    fn channels_and_statuses_are_bounded() {
        let mut n = Newest::new(Some(STACK));
        for k in 0..MAX_CHANNELS + 5 {
            n.offer(&format!("C{k}"), &ee(STACK, 0));
        }
        assert_eq!(n.counts().dropped, 5);
        assert_eq!(n.take().channels.len(), MAX_CHANNELS);
        for seq in 0..(RECENT_STATUSES as i64 + 10) {
            n.offer("LEFT_ARM_STATUS", &status("left", STACK, seq));
        }
        let b = n.take();
        let ring = &b.statuses["LEFT_ARM_STATUS"];
        assert_eq!(ring.len(), RECENT_STATUSES);
        assert_eq!(header::seq(&ring[0]), Some(10), "the oldest go first");
        let mut h = StatusHistory::default();
        h.absorb(b.statuses);
        let mut more = BTreeMap::new();
        more.insert(
            "LEFT_ARM_STATUS".to_string(),
            VecDeque::from([status("left", STACK, 1000)]),
        );
        h.absorb(more);
        assert_eq!(h.rings["LEFT_ARM_STATUS"].len(), RECENT_STATUSES);
        assert_eq!(header::seq(&h.rings["LEFT_ARM_STATUS"][0]), Some(11));
    }

    #[test]
    fn the_status_drawn_is_the_one_the_ee_state_answered_else_the_newest() {
        let mut n = Newest::new(Some(STACK));
        for seq in 1..=5 {
            n.offer("LEFT_ARM_STATUS", &status("left", STACK, seq));
            n.offer("RIGHT_ARM_STATUS", &status("right", STACK, seq));
        }
        let mut h = StatusHistory::default();
        h.absorb(n.take().statuses);
        let seqs = |drawn: Vec<ArmStatus>| -> Vec<(String, i64)> {
            drawn.into_iter().map(|s| (s.arm_name, s.seq)).collect()
        };
        let want = vec![("left".to_string(), 3), ("right".to_string(), 4)];
        assert_eq!(
            seqs(h.answered(&want)),
            vec![("left".into(), 3), ("right".into(), 4)]
        );
        // A seq of the other arm does not pick this arm's status; an unknown one: the newest.
        let crossed = vec![("right".to_string(), 2), ("left".to_string(), 99)];
        assert_eq!(
            seqs(h.answered(&crossed)),
            vec![("left".into(), 5), ("right".into(), 2)]
        );
        assert_eq!(
            seqs(h.answered(&[])),
            vec![("left".into(), 5), ("right".into(), 5)]
        );
    }
}
