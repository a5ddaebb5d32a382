//! Issue 19's scenario through the whole stack (separate processes over udpm://, lockstep,
//! recorded): `launch/elbows-unprotected.ron` drives the right hand into the left forearm with
//! the end-effectors apart, `launch/elbows.ron` keeps every link pair at least d_s apart and
//! stops with FLAG_CLEARANCE_STOP before the planner's bound is left. The distances are
//! recomputed from the recorded joint positions with the robot description by sampling
//! (`checks::link_distance`), not by the module's distance code. And exp1 with the link–obstacle
//! pairs on: its own path sweeps the right hand through the obstacle, which joint resolution
//! holds d_s off (recomputed as the links' horizontal distance from the obstacle's vertical
//! axis), ending with the clearance stop.

use std::time::Duration;

use dualarm_stack::checks::{self, LINK_DISTANCE_TOLERANCE};
use dualarm_stack::log::RunLog;
use dualarm_stack::run::{
    Finished, dualarm, launch_recorded, recorded_log, repo_root, unique_lcm_url,
};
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

/// launch/exp1.ron in `dir` with `config/joint-resolution/dumbo-exp1.ron`'s clearance given
/// the link–obstacle pairs (the fixed shoulders excluded).
fn exp1_with_obstacle_pairs(dir: &std::path::Path) -> std::path::PathBuf {
    let root = repo_root();
    let jr = root.join("config/joint-resolution/dumbo-exp1.ron");
    let plain = "clearance: (enabled: true, safety: 0.02, influence: 0.05, gain: 0.1),";
    let text = std::fs::read_to_string(&jr).unwrap();
    assert!(text.contains(plain), "{text}");
    let text = text
        .replace(
            plain,
            "clearance: (enabled: true, safety: 0.02, influence: 0.05, gain: 0.1, obstacles: \
             (exclusions: [(link: \"left_arm.shoulder\"), (link: \"right_arm.shoulder\")])),",
        )
        .replace(
            "\"../scenarios/",
            &format!("\"{}/config/scenarios/", root.display()),
        );
    let jr_path = dir.join("dumbo-exp1.ron");
    std::fs::write(&jr_path, text).unwrap();
    let launch = std::fs::read_to_string(root.join("launch/exp1.ron"))
        .unwrap()
        .replace("\"../config/", &format!("\"{}/config/", root.display()))
        .replace(
            &format!("{:?}", jr.to_str().unwrap()),
            &format!("{:?}", jr_path.to_str().unwrap()),
        );
    assert!(launch.contains(jr_path.to_str().unwrap()));
    let path = dir.join("exp1.ron");
    std::fs::write(&path, launch).unwrap();
    path
}

/// m: the smallest distance of any link (its capsule) from exp1's obstacle over the recorded
/// states, and the link. The obstacle is a vertical capsule spanning every height a link
/// reaches (checked), so a link point's distance from its axis is the horizontal one: the
/// distance of the disc's centre from the link segment's projection on the plane (closed-form
/// point–segment projection, not the module's segment–segment code), less both radii.
fn obstacle_distance(log: &RunLog, scenario: &dualarm_config::Scenario) -> (f64, String) {
    use dualarm_math::distance::LinkFrame;
    use dualarm_math::kinematics::dh_transform;
    use nalgebra::Vector2;
    let obstacle = &scenario.spec.obstacles[0];
    let centre = Vector2::new(obstacle.centre[0], obstacle.centre[1]);
    let (low, high) = scenario.robot.z_span();
    let mut best = (f64::INFINITY, String::new());
    for state in log.unique_states() {
        for (arm, a) in scenario.robot.arms().iter().zip(&state.arms) {
            let chain = arm.chain();
            let mut frames = Vec::new();
            let mut t = *chain.base();
            for (joint, &qj) in chain.joints().iter().zip(&a.joint_position) {
                t *= dh_transform(&joint.row(qj));
                frames.push(t);
            }
            let tool = t * chain.tool();
            for link in arm.links() {
                let f = match link.capsule.frame {
                    LinkFrame::Base => *chain.base(),
                    LinkFrame::Joint(k) => frames[k - 1],
                    LinkFrame::Tool => tool,
                };
                let p = f.transform_point(&link.capsule.a.into()).coords;
                let q = f.transform_point(&link.capsule.b.into()).coords;
                for z in [p.z, q.z] {
                    assert!(z - link.capsule.radius > low && z + link.capsule.radius < high);
                }
                let (p2, q2) = (p.xy(), q.xy());
                let d = q2 - p2;
                let s = if d.norm_squared() > 0.0 {
                    ((centre - p2).dot(&d) / d.norm_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let gap = (p2 + d * s - centre).norm() - link.capsule.radius - obstacle.radius;
                if gap < best.0 {
                    best = (gap, format!("{}.{}", arm.name(), link.name));
                }
            }
        }
    }
    best
}

#[test]
fn exp1_with_link_obstacle_pairs_holds_the_hand_off_the_obstacle_and_stops() {
    let dir = tempfile::tempdir().unwrap();
    let launch = exp1_with_obstacle_pairs(dir.path());
    let finished =
        launch_recorded(dir.path(), &launch, &unique_lcm_url(), &[]).wait(Duration::from_secs(180));
    let log = RunLog::read(recorded_log(dir.path())).unwrap();
    assert_eq!(log.decode_errors, 0);
    let scenario = log.scenario().unwrap();
    let (distance, link) = obstacle_distance(&log, &scenario);
    let safety = 0.02;
    // d_s up to the one-step prediction's second-order error (docs: 1e-5 m).
    assert!(
        distance >= safety - 1e-4,
        "{link} {distance} m from the obstacle (d_s = {safety} m)"
    );
    assert!(distance < safety + 1e-3, "{link} held at {distance} m");
    assert_eq!(link, "right_arm.hand");
    let reported = log
        .resolution
        .iter()
        .min_by(|a, b| a.min_distance.total_cmp(&b.min_distance))
        .unwrap();
    assert_eq!(reported.closest_pair, "right_arm.hand–obstacle[0]");
    assert!(
        (reported.min_distance - distance).abs() < 1e-9,
        "{}",
        reported.min_distance
    );
    // The thesis's path needs the hand inside the obstacle: no goal, the clearance stop, inside
    // the bound.
    assert_eq!(finished.code, Some(1), "{}", finished.output());
    assert!(
        log.resolution
            .iter()
            .any(|s| s.flags & ResolutionStatus::FLAG_CLEARANCE_STOP != 0),
        "{}",
        finished.output()
    );
    let formation = checks::formation(&log, &scenario);
    assert!(
        formation.violation.is_none(),
        "the bound was left: {}",
        formation.violation.as_deref().unwrap_or("")
    );
    eprintln!("exp1 with link-obstacle pairs: {link} held {distance:.5} m from the obstacle");
}
