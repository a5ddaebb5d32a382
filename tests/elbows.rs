//! Issue 19's scenario through the whole stack (separate processes over udpm://, lockstep,
//! recorded): `launch/elbows-unprotected.ron` drives the right hand into the left forearm with
//! the end-effectors apart, `launch/elbows.ron` keeps every link pair at least d_s apart and
//! stops with FLAG_CLEARANCE_STOP before the planner's bound is left. The distances are
//! recomputed from the recorded joint positions with the robot description by sampling
//! (`checks::link_distance`), not by the module's distance code.

use std::time::Duration;

use dualarm_stack::checks::{self, LINK_DISTANCE_TOLERANCE};
use dualarm_stack::log::RunLog;
use dualarm_stack::run::{Finished, dualarm, repo_root, unique_lcm_url};
use lcmtypes::dualarm::ResolutionStatus;

/// Launches `launch/<name>.ron`, records it; the launch's outcome and the decoded log.
fn run(name: &str) -> (Finished, RunLog) {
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
        Duration::from_secs(120),
    );
    let log = RunLog::read(&log_path).unwrap();
    assert_eq!(log.decode_errors, 0, "{name}: every message decodes");
    (finished, log)
}

/// m: the end-effectors' smallest centre distance (agent–agent surface distance + radii).
fn end_effector_distance(log: &RunLog, scenario: &dualarm_config::Scenario) -> f64 {
    let radii: f64 = scenario.spec.agent_radius.iter().sum();
    checks::clearances(log, scenario).0 + radii
}

#[test]
fn without_clearance_two_links_meet_with_the_end_effectors_apart() {
    let (finished, log) = run("elbows-unprotected");
    assert_eq!(finished.code, Some(0), "{}", finished.output());
    let scenario = log.scenario().unwrap();
    let ee = end_effector_distance(&log, &scenario);
    assert!(ee >= 0.2, "end-effectors {ee} m apart at their closest");
    let links = checks::link_distance(&log, &scenario);
    assert!(links.samples > 1000, "{} states", links.samples);
    assert!(
        links.distance < 0.0,
        "no contact: smallest link distance {} m ({})",
        links.distance,
        links.pair
    );
    // The module measured it too (reported, not acted on).
    let reported = log
        .resolution
        .iter()
        .map(|s| s.min_distance)
        .fold(f64::INFINITY, f64::min);
    assert!(reported < 0.0, "RESOLUTION_STATUS smallest {reported} m");
    assert!(
        log.resolution
            .iter()
            .all(|s| s.flags & ResolutionStatus::FLAG_CLEARANCE_ACTIVE == 0)
    );
    assert!(
        finished.output().contains("(CONTACT)"),
        "{}",
        finished.output()
    );
    eprintln!(
        "elbows-unprotected: contact {:.4} m ({}, seq {}), end-effectors >= {ee:.3} m apart",
        links.distance, links.pair, links.seq
    );
}

#[test]
fn with_clearance_no_link_pair_comes_within_the_safety_distance() {
    let (finished, log) = run("elbows");
    let scenario = log.scenario().unwrap();
    let safety = 0.02; // config/joint-resolution/elbows.ron
    let links = checks::link_distance(&log, &scenario);
    assert!(links.samples > 1000, "{} states", links.samples);
    // d_s up to the one-step prediction's second-order error (docs: 1e-5 m) and the sampling's
    // resolution.
    assert!(
        links.distance >= safety - 1e-4 - LINK_DISTANCE_TOLERANCE,
        "smallest link distance {} m ({}, seq {}) below d_s = {safety} m",
        links.distance,
        links.pair,
        links.seq
    );
    // The goal is in contact: the run cannot reach it and must stop with the flag, before
    // the formation's prescribed bound is left.
    let stopped = log
        .resolution
        .iter()
        .any(|s| s.flags & ResolutionStatus::FLAG_CLEARANCE_STOP != 0);
    let goal_reached = finished.code == Some(0);
    assert!(
        goal_reached || (stopped && finished.output().contains("clearance stop")),
        "neither the goal nor the clearance stop\n{}",
        finished.output()
    );
    assert!(stopped, "the goal needs contact: the stop is expected");
    let formation = checks::formation(&log, &scenario);
    assert!(
        formation.violation.is_none(),
        "the bound was left: {}",
        formation.violation.as_deref().unwrap_or("")
    );
    assert!(
        log.resolution
            .iter()
            .any(|s| s.flags & ResolutionStatus::FLAG_CLEARANCE_SCALED != 0)
    );
    eprintln!(
        "elbows: smallest link distance {:.5} m ({}, seq {}), formation min margin {:.4}",
        links.distance, links.pair, links.seq, formation.min_margin
    );
}
