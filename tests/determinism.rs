//! Lockstep determinism: two runs of the same launch file give the same messages (apart from
//! wall-clock fields), also when a command was lost and re-requested.

use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_stack::compare;
use dualarm_stack::log::RunLog;
use dualarm_stack::run::{launch_recorded, recorded_log, repo_root, unique_lcm_url};
use lcmtypes::dualarm::ResolutionStatus;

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

/// A run of `launch` recorded in `dir/NAME/`.
fn record(launch: &Path, dir: &Path, name: &str) -> RunLog {
    let dir = dir.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let finished =
        launch_recorded(&dir, launch, &unique_lcm_url(), &[]).wait(Duration::from_secs(180));
    assert_eq!(finished.code, Some(0), "{name}\n{}", finished.output());
    RunLog::read(recorded_log(&dir)).unwrap()
}

fn assert_same(a: &RunLog, b: &RunLog, what: &str) {
    compare::assert_same(&compare::content(a, None), &compare::content(b, None), what);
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

/// A copy of launch/`name`.ron whose joint-resolution config is `joint_resolution` without
/// its `clearance` section (today's resolution, no link distances).
fn launch_without_clearance(dir: &Path, name: &str, joint_resolution: &str) -> PathBuf {
    let root = repo_root();
    let jr = root.join("config/joint-resolution").join(joint_resolution);
    let text = std::fs::read_to_string(&jr).unwrap();
    let start = text.find("    clearance: (").expect("a clearance section");
    let end = start + text[start..].find("),\n").unwrap() + 3;
    let text = format!("{}{}", &text[..start], &text[end..]).replace(
        "\"../scenarios/",
        &format!("\"{}/config/scenarios/", root.display()),
    );
    assert!(!text.contains("clearance:"), "{text}");
    let jr_path = dir.join(joint_resolution);
    std::fs::write(&jr_path, text).unwrap();
    let launch = std::fs::read_to_string(root.join(format!("launch/{name}.ron"))).unwrap();
    let launch = launch
        .replace("\"../config/", &format!("\"{}/config/", root.display()))
        .replace(
            &format!("{:?}", jr.to_str().unwrap()),
            &format!("{:?}", jr_path.to_str().unwrap()),
        );
    assert!(launch.contains(jr_path.to_str().unwrap()));
    let path = dir.join(format!("{name}.ron"));
    std::fs::write(&path, launch).unwrap();
    path
}

/// The link-clearance fields of RESOLUTION_STATUS (issue 19) cleared: all a run without a
/// `clearance` section lacks.
fn without_links(run: &mut RunLog) {
    for r in &mut run.resolution {
        r.min_distance = 0.0;
        r.closest_pair.clear();
        r.clearance_scale = 0.0;
        r.active_constraints = 0;
        for a in &mut r.arms {
            a.min_distance = 0.0;
            a.closest_pair.clear();
        }
    }
}

/// exp2 brings the hands within 0.089 m of each other near its goal (0.0738 m at the exact
/// goal angles), beyond the configured influence distance of 0.05 m: with link clearance on,
/// every message is the one of a run without it, bit for bit, apart from the new
/// RESOLUTION_STATUS fields.
#[test]
fn link_clearance_outside_its_influence_distance_changes_no_message() {
    let dir = tempfile::tempdir().unwrap();
    let mut with = record(&repo_root().join("launch/exp2.ron"), dir.path(), "with");
    let plain = launch_without_clearance(dir.path(), "exp2", "dumbo-exp2.ron");
    let mut without = record(&plain, dir.path(), "without");
    let closest = with
        .resolution
        .iter()
        .min_by(|a, b| a.min_distance.total_cmp(&b.min_distance))
        .unwrap()
        .clone();
    // Outside d_i (the property), and not far: the pair really comes close.
    assert!(
        (0.05..0.1).contains(&closest.min_distance)
            && closest.closest_pair == "left_arm.hand–right_arm.hand",
        "closest approach {} m ({})",
        closest.min_distance,
        closest.closest_pair
    );
    assert!(
        without.resolution.iter().all(|r| {
            r.min_distance == ResolutionStatus::NO_DISTANCE && r.closest_pair.is_empty()
        })
    );
    eprintln!(
        "exp2: closest link approach {:.4} m ({})",
        closest.min_distance, closest.closest_pair
    );
    without_links(&mut with);
    without_links(&mut without);
    assert_same(&with, &without, "exp2 with and without link clearance");
}
