//! Lockstep determinism: two runs of the same launch file give the same messages (apart from
//! wall-clock fields), also when a command was lost and re-requested.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_stack::log::RunLog;
use dualarm_stack::run::{dualarm, repo_root, unique_lcm_url};
use lcmtypes::Message;

/// A copy of launch/exp1.ron whose sim-arm drops the first command for each of `drops`.
fn launch_with_drops(dir: &Path, drops: &[i64]) -> PathBuf {
    let root = repo_root();
    let sim_config = std::fs::read_to_string(root.join("config/sim-arm/dumbo-exp1.ron")).unwrap();
    let scenario = root.join("config/scenarios/dumbo-exp1.ron");
    let list = drops
        .iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let inject = format!("inject: (ignore_first_command_for_seqs: [{list}]),");
    let mut text = sim_config.replace(
        "\"../scenarios/dumbo-exp1.ron\"",
        &format!("{:?}", scenario.to_str().unwrap()),
    );
    text = match text.find("inject:") {
        // Replace an existing inject entry (up to its closing "),").
        Some(start) => {
            let end = start + text[start..].find("),").unwrap() + 2;
            format!("{}{inject}{}", &text[..start], &text[end..])
        }
        None => {
            let close = text.rfind(')').unwrap();
            format!("{}    {inject}\n{}", &text[..close], &text[close..])
        }
    };
    let sim_path = dir.join("sim-arm.ron");
    std::fs::write(&sim_path, text).unwrap();
    let launch = std::fs::read_to_string(root.join("launch/exp1.ron")).unwrap();
    let launch = launch
        .replace("\"../config/", &format!("\"{}/config/", root.display()))
        .replace(
            &format!("\"{}/config/sim-arm/dumbo-exp1.ron\"", root.display()),
            &format!("{:?}", sim_path.to_str().unwrap()),
        );
    let path = dir.join("exp1.ron");
    std::fs::write(&path, launch).unwrap();
    path
}

fn record(launch: &Path, dir: &Path, name: &str) -> RunLog {
    let log = dir.join(format!("{name}.lcmlog"));
    let url = unique_lcm_url();
    let finished = dualarm(
        &[
            "launch",
            launch.to_str().unwrap(),
            "--lcm-url",
            &url,
            "--record",
            log.to_str().unwrap(),
            "--quiet",
            "--log-dir",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    assert_eq!(finished.code, Some(0), "{name}\n{}", finished.output());
    RunLog::read(&log).unwrap()
}

/// Per channel, the first message of each seq with its wall-clock and retry bookkeeping and
/// the run's identity (stack id, the publishers' instances: random per launch) cleared,
/// encoded: what the control loop computed, seq by seq.
fn content(run: &RunLog) -> BTreeMap<String, BTreeMap<i64, Vec<u8>>> {
    let mut out: BTreeMap<String, BTreeMap<i64, Vec<u8>>> = BTreeMap::new();
    let mut put = |ch: &str, seq: i64, bytes: Vec<u8>| {
        out.entry(ch.to_string())
            .or_default()
            .entry(seq)
            .or_insert(bytes);
    };
    for (arm, list) in &run.arm_status {
        for s in list {
            let mut s = s.clone();
            s.host_utime = 0;
            (s.stack_id, s.instance) = (0, 0);
            (s.stack_id, s.instance) = (0, 0);
            s.command_age = 0.0;
            s.retries = 0;
            s.flags &= !lcmtypes::dualarm::ArmStatus::FLAG_RETRY;
            put(&format!("{arm} status"), s.seq, s.encode().unwrap());
        }
    }
    for (arm, list) in &run.arm_command {
        for c in list {
            let mut c = c.clone();
            c.host_utime = 0;
            (c.stack_id, c.instance) = (0, 0);
            (c.stack_id, c.instance) = (0, 0);
            put(&format!("{arm} command"), c.arm_seq, c.encode().unwrap());
        }
    }
    for s in &run.ee_state {
        let mut s = s.clone();
        s.host_utime = 0;
        (s.stack_id, s.instance) = (0, 0);
        for a in &mut s.arms {
            a.arm_flags &= !lcmtypes::dualarm::ArmStatus::FLAG_RETRY;
            a.arm_instance = 0;
        }
        put("EE_STATE", s.seq, s.encode().unwrap());
    }
    for c in &run.ee_command {
        let mut c = c.clone();
        c.host_utime = 0;
        (c.stack_id, c.instance) = (0, 0);
        put("EE_VELOCITY_COMMAND", c.seq, c.encode().unwrap());
    }
    for p in &run.planner {
        let mut p = p.clone();
        p.host_utime = 0;
        (p.stack_id, p.instance) = (0, 0);
        put("PLANNER_STATUS", p.seq, p.encode().unwrap());
    }
    for r in &run.resolution {
        let mut r = r.clone();
        r.host_utime = 0;
        (r.stack_id, r.instance) = (0, 0);
        put("RESOLUTION_STATUS", r.seq, r.encode().unwrap());
    }
    out
}

fn assert_same(a: &RunLog, b: &RunLog, what: &str) {
    let (ca, cb) = (content(a), content(b));
    assert_eq!(
        ca.keys().collect::<Vec<_>>(),
        cb.keys().collect::<Vec<_>>(),
        "{what}: channels"
    );
    for (channel, seqs) in &ca {
        let other = &cb[channel];
        // Both runs stop at the goal, a few messages apart at most: compare the common seqs.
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
        }
    }
}

#[test]
fn two_lockstep_runs_give_the_same_messages_also_with_a_lost_command() {
    let dir = tempfile::tempdir().unwrap();
    let plain = launch_with_drops(dir.path(), &[]);
    let first = record(&plain, dir.path(), "first");
    let second = record(&plain, dir.path(), "second");
    assert_same(&first, &second, "two plain runs");

    let drop_dir = dir.path().join("drop");
    std::fs::create_dir_all(&drop_dir).unwrap();
    let dropping = launch_with_drops(&drop_dir, &[100, 5000]);
    let dropped = record(&dropping, &drop_dir, "dropped");
    let retried: Vec<i64> = dropped.arm_status["left_arm"]
        .iter()
        .filter(|s| s.flags & lcmtypes::dualarm::ArmStatus::FLAG_RETRY != 0)
        .map(|s| s.seq)
        .collect();
    assert!(
        retried.contains(&100) && retried.contains(&5000),
        "the dropped commands were re-requested: {retried:?}"
    );
    assert_same(&first, &dropped, "a run with two lost commands");
}
