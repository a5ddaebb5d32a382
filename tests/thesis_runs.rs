//! The three thesis runs through the whole multi-process stack (separate processes over
//! udpm://), each recorded and checked from the recorded messages themselves.

use std::time::Duration;

use dualarm_stack::checks;
use dualarm_stack::log::RunLog;
use dualarm_stack::run::{dualarm, repo_root, unique_lcm_url};

/// Launches `launch/<name>.ron` in lockstep, records it, and checks every property.
fn run_and_check(name: &str, deadline: Duration) -> checks::Properties {
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join(format!("{name}.lcmlog"));
    let launch = repo_root().join("launch").join(format!("{name}.ron"));
    let url = unique_lcm_url();
    let finished = dualarm(
        &[
            "launch",
            launch.to_str().unwrap(),
            "--lcm-url",
            &url,
            "--record",
            log_path.to_str().unwrap(),
            "--quiet",
            "--log-dir",
            dir.path().to_str().unwrap(),
        ],
        deadline,
    );
    assert_eq!(
        finished.code,
        Some(0),
        "{name}: the launch must end by reaching the goal\n{}",
        finished.output()
    );
    let run = RunLog::read(&log_path).unwrap();
    let o = checks::assert_properties(&run, name);
    eprintln!("{name}: wall {:.1} s", finished.elapsed.as_secs_f64());
    o
}

#[test]
fn thesis_simulation_keeps_the_bounds_and_reaches_the_goals() {
    let o = run_and_check("sim", Duration::from_secs(240));
    // Section 4.3 / docs/nfppc.md#reference-numbers: formation error below 1 mm in under 2 s, goals
    // in about 9 s, agent 2 passing the obstacle at about 1 cm.
    let settled = o
        .formation
        .below_1mm_from
        .expect("the formation error falls below 1 mm");
    assert!(
        settled < 2.0,
        "formation error below 1 mm only from t = {settled} s"
    );
    assert!(o.goal_time < 10.0, "goals reached at t = {} s", o.goal_time);
    assert!(
        o.clearances.1 < 0.02,
        "agent 2 passes the obstacle closely: {} m",
        o.clearances.1
    );
}

#[test]
fn experiment_2_converges_faster_than_experiment_1_within_every_limit() {
    let exp1 = run_and_check("exp1", Duration::from_secs(240));
    let exp2 = run_and_check("exp2", Duration::from_secs(240));
    // docs/scenarios.md: about 110 s and about 78 s, joint speeds <= 20 deg/s,
    // |q2|, |q4| <= 120 deg.
    assert!(
        exp2.goal_time < exp1.goal_time,
        "exp2 {} s vs exp1 {} s",
        exp2.goal_time,
        exp1.goal_time
    );
    assert!(
        (90.0..130.0).contains(&exp1.goal_time),
        "exp1 goal at {} s",
        exp1.goal_time
    );
    assert!(
        (65.0..95.0).contains(&exp2.goal_time),
        "exp2 goal at {} s",
        exp2.goal_time
    );
    for (name, o) in [("exp1", &exp1), ("exp2", &exp2)] {
        assert!(
            o.limits.max_speed_ratio <= 1.0 + 1e-9,
            "{name}: speed ratio {}",
            o.limits.max_speed_ratio
        );
        assert!(
            o.limits.min_position_margin >= 0.0,
            "{name}: a joint passed its limit"
        );
    }
}
