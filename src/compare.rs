//! Two recorded runs compared seq by seq: what the control loop computed, with the fields that
//! legitimately differ between runs cleared (wall-clock and retry bookkeeping, the run's
//! identity: stack id and the publishers' instances, random per launch).

use std::collections::BTreeMap;

use lcmtypes::Message;
use lcmtypes::dualarm::ArmStatus;

use crate::log::RunLog;

/// Per channel, per seq: the encoded message.
pub type Content = BTreeMap<String, BTreeMap<i64, Vec<u8>>>;

/// Per channel, the first message of each seq of stack `stack` (every stack when `None`; a
/// recording holds whatever was on the bus), cleared as the module doc says, encoded.
pub fn content(run: &RunLog, stack: Option<i64>) -> Content {
    let ours = |id: i64| stack.is_none_or(|s| s == id);
    let mut out = Content::new();
    let mut put = |ch: &str, seq: i64, bytes: Vec<u8>| {
        out.entry(ch.to_string())
            .or_default()
            .entry(seq)
            .or_insert(bytes);
    };
    for (arm, list) in &run.arm_status {
        for s in list.iter().filter(|s| ours(s.stack_id)) {
            let mut s = s.clone();
            s.host_utime = 0;
            (s.stack_id, s.instance) = (0, 0);
            s.command_age = 0.0;
            s.retries = 0;
            s.flags &= !ArmStatus::FLAG_RETRY;
            put(&format!("{arm} status"), s.seq, s.encode().unwrap());
        }
    }
    for (arm, list) in &run.arm_command {
        for c in list.iter().filter(|c| ours(c.stack_id)) {
            let mut c = c.clone();
            c.host_utime = 0;
            (c.stack_id, c.instance) = (0, 0);
            put(&format!("{arm} command"), c.arm_seq, c.encode().unwrap());
        }
    }
    for s in run.ee_state.iter().filter(|s| ours(s.stack_id)) {
        let mut s = s.clone();
        s.host_utime = 0;
        (s.stack_id, s.instance) = (0, 0);
        for a in &mut s.arms {
            a.arm_flags &= !ArmStatus::FLAG_RETRY;
            a.arm_instance = 0;
        }
        put("EE_STATE", s.seq, s.encode().unwrap());
    }
    for c in run.ee_command.iter().filter(|c| ours(c.stack_id)) {
        let mut c = c.clone();
        c.host_utime = 0;
        (c.stack_id, c.instance) = (0, 0);
        put("EE_VELOCITY_COMMAND", c.seq, c.encode().unwrap());
    }
    for p in run.planner.iter().filter(|p| ours(p.stack_id)) {
        let mut p = p.clone();
        p.host_utime = 0;
        (p.stack_id, p.instance) = (0, 0);
        put("PLANNER_STATUS", p.seq, p.encode().unwrap());
    }
    for r in run.resolution.iter().filter(|r| ours(r.stack_id)) {
        let mut r = r.clone();
        r.host_utime = 0;
        (r.stack_id, r.instance) = (0, 0);
        put("RESOLUTION_STATUS", r.seq, r.encode().unwrap());
    }
    out
}

/// Panics unless `a` and `b` carry the same channels and every seq both have (runs stopping at
/// the goal end a few messages apart) is the same message; more than 5,000 common seqs per
/// channel (a whole exp1 run). Returns the number of messages compared.
pub fn assert_same(a: &Content, b: &Content, what: &str) -> usize {
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{what}: channels"
    );
    let mut compared = 0;
    for (channel, seqs) in a {
        let other = &b[channel];
        let common: Vec<&i64> = seqs.keys().filter(|s| other.contains_key(s)).collect();
        assert!(
            common.len() > 5000,
            "{what}: {channel}: {} common seqs",
            common.len()
        );
        for seq in common {
            assert!(
                seqs[seq] == other[seq],
                "{what}: {channel} differs at seq {seq}"
            );
            compared += 1;
        }
    }
    compared
}
