//! The built `dualarm-joint-resolution` binary: `--check-config` on good and bad configs
//! (exit 2 naming file, line, column and key), `--print-files`, `--help`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dualarm_test_support::cli::{assert_refused, check_config};

fn binary() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dualarm-joint-resolution"))
}

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

fn check(config: &Path) -> Output {
    check_config(env!("CARGO_BIN_EXE_dualarm-joint-resolution"), config)
}

/// A config in a temp folder naming `scenario`; `body` holds the lines after `scenario`
/// (line 3 onwards).
fn write_config_for(dir: &tempfile::TempDir, scenario: &Path, body: &str) -> PathBuf {
    let path = dir.path().join("joint-resolution.ron");
    let text = format!(
        "(\n    scenario: {:?},\n{body})\n",
        scenario.display().to_string()
    );
    std::fs::write(&path, text).expect("write");
    path
}

fn write_config(dir: &tempfile::TempDir, body: &str) -> PathBuf {
    write_config_for(dir, &repo("config/scenarios/dumbo-exp1.ron"), body)
}

/// A copy of dumbo-exp1's scenario with `from` replaced by `to` (the robot path made absolute).
fn write_scenario(dir: &tempfile::TempDir, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo("config/scenarios/dumbo-exp1.ron")).expect("read");
    assert!(text.contains(from), "{from}");
    let robot = repo("config/robots/dumbo.ron").display().to_string();
    let text = text
        .replace(from, to)
        .replace("\"../robots/dumbo.ron\"", &format!("{robot:?}"));
    let path = dir.path().join("scenario.ron");
    std::fs::write(&path, text).expect("write");
    path
}

/// Line (1-based) of the first occurrence of `needle` in `path`.
fn line_of(path: &Path, needle: &str) -> usize {
    let text = std::fs::read_to_string(path).expect("read");
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle present")
        + 1
}

const AGE: &str = "    max_state_age: 0.05,\n";

#[test]
fn the_shipped_configs_are_valid() {
    for name in [
        "thesis-sim",
        "dumbo-exp1",
        "dumbo-exp2",
        "elbows",
        "elbows-unprotected",
    ] {
        let out = check(&repo(&format!("config/joint-resolution/{name}.ron")));
        assert_eq!(
            out.status.code(),
            Some(0),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.stdout.is_empty() && out.stderr.is_empty(), "{name}");
    }
}

#[test]
fn an_unknown_key_is_named_with_file_and_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = write_config(&dir, &format!("{AGE}    max_age: 1,\n"));
    assert_refused(&check(&p), &[&format!("{}:4:", p.display()), "max_age"]);
    let p = write_config(
        &dir,
        &format!("{AGE}    limits: [(arm: \"left_arm\", velocity_limit: Deg([1]))],\n"),
    );
    assert_refused(
        &check(&p),
        &[&format!("{}:4:", p.display()), "velocity_limit"],
    );
    let p = write_config(&dir, &format!("{AGE}    channels: (ee_sate: \"X\"),\n"));
    assert_refused(&check(&p), &[&format!("{}:4:", p.display()), "ee_sate"]);
}

#[test]
fn a_speed_limit_looser_than_the_robots_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = write_config(
        &dir,
        &format!(
            "{AGE}    limits: [\n        (arm: \"right_arm\", velocity_max: Deg([20, 20, 20, 25, 20, 20, 20])),\n    ],\n"
        ),
    );
    // Line 5, the `Deg(` list's fourth element.
    let line = "        (arm: \"right_arm\", velocity_max: Deg([20, 20, 20, 25, 20, 20, 20])),";
    let column = line.find("25").expect("in line") + 1;
    assert_refused(
        &check(&p),
        &[
            &format!(
                "{}:5:{column}: key `limits[0].velocity_max[3]`",
                p.display()
            ),
            "joint 4",
            "looser than the robot's",
            "25 deg",
        ],
    );
    // A tighter one is fine.
    let p = write_config(
        &dir,
        &format!(
            "{AGE}    limits: [(arm: \"right_arm\", velocity_max: Deg([20, 20, 20, 15, 20, 20, 20]))],\n"
        ),
    );
    assert_eq!(check(&p).status.code(), Some(0));
}

#[test]
fn a_position_range_looser_than_the_robots_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = write_config(
        &dir,
        &format!(
            "{AGE}    limits: [(arm: \"left_arm\", position_min: Deg([-180, -121, -180, -120, -180, -120, -180]))],\n"
        ),
    );
    assert_refused(
        &check(&p),
        &[
            &format!("{}:4:", p.display()),
            "key `limits[0].position_min[1]`",
            "looser than the robot's",
        ],
    );
    let p = write_config(
        &dir,
        &format!(
            "{AGE}    limits: [(arm: \"left_arm\", position_max: Rad([3.2, 2, 3, 2, 3, 2, 3]))],\n"
        ),
    );
    assert_refused(
        &check(&p),
        &[
            &format!("{}:4:", p.display()),
            "key `limits[0].position_max[0]`",
        ],
    );
}

#[test]
fn tightened_limits_must_stay_usable() {
    let dir = tempfile::tempdir().expect("temp dir");
    // The goal of the left elbow is -25°: a range of [-20°, 120°] excludes it.
    let p = write_config(
        &dir,
        &format!(
            "{AGE}    limits: [(arm: \"left_arm\", position_min: Deg([-180, -120, -180, -20, -180, -120, -180]))],\n"
        ),
    );
    assert_refused(
        &check(&p),
        &[
            "key `limits[0].position_min[3]`",
            "excludes the scenario's goal angle -25.00 deg",
        ],
    );
    // Wrong list length; a speed limit of 0; an unknown arm; an arm listed twice.
    let p = write_config(
        &dir,
        &format!("{AGE}    limits: [(arm: \"left_arm\", velocity_max: Deg([10, 10]))],\n"),
    );
    assert_refused(
        &check(&p),
        &["key `limits[0].velocity_max`", "2 entries", "7 joints"],
    );
    let p = write_config(
        &dir,
        &format!(
            "{AGE}    limits: [(arm: \"left_arm\", velocity_max: Deg([0, 10, 10, 10, 10, 10, 10]))],\n"
        ),
    );
    assert_refused(
        &check(&p),
        &["key `limits[0].velocity_max[0]`", "must be > 0"],
    );
    let p = write_config(
        &dir,
        &format!("{AGE}    limits: [(arm: \"middle_arm\")],\n"),
    );
    assert_refused(
        &check(&p),
        &[
            "key `limits[0].arm`",
            "unknown arm `middle_arm`",
            "left_arm, right_arm",
        ],
    );
    let p = write_config(
        &dir,
        &format!("{AGE}    limits: [(arm: \"left_arm\"), (arm: \"left_arm\")],\n"),
    );
    assert_refused(&check(&p), &["key `limits[1].arm`", "listed twice"]);
}

#[test]
fn a_range_narrower_than_twice_the_margin_is_located_here() {
    let dir = tempfile::tempdir().expect("temp dir");
    // dumbo-exp1's position margin is 2°: a tightened elbow range of 3° is narrower than twice
    // that. (The goal is moved to the start's elbow angle so that the range may hold both.)
    let scenario = write_scenario(
        &dir,
        "Deg([ 90, 80, -90, -25, 0, -5, 0]),",
        "Deg([ 90, 80, -90, -10, 0, -5, 0]),",
    );
    let p = write_config_for(
        &dir,
        &scenario,
        &format!(
            "{AGE}    limits: [(arm: \"left_arm\", position_min: Deg([-180, -120, -180, -11, -180, -120, -180]), position_max: Deg([180, 120, 180, -8, 180, 120, 180]))],\n"
        ),
    );
    assert_refused(
        &check(&p),
        &[
            &format!("{}:4:", p.display()),
            "key `limits[0]`",
            "position_margin",
            "joint 3's range",
        ],
    );
}

#[test]
fn own_settings_are_range_checked() {
    let dir = tempfile::tempdir().expect("temp dir");
    for (body, key, message) in [
        (
            format!("{AGE}    velocity_limit_factor: 1.5,\n"),
            "velocity_limit_factor",
            "only tighten",
        ),
        (
            format!("{AGE}    velocity_limit_factor: 0,\n"),
            "velocity_limit_factor",
            "(0, 1]",
        ),
        (
            "    max_state_age: 0,\n".to_string(),
            "max_state_age",
            "must be > 0 s",
        ),
        (
            "    max_state_age: NaN,\n".to_string(),
            "max_state_age",
            "must be > 0 s",
        ),
        (format!("{AGE}    history: 0,\n"), "history", "[1, 4096]"),
        (format!("{AGE}    history: 5000,\n"), "history", "[1, 4096]"),
    ] {
        let p = write_config(&dir, &body);
        let line = line_of(&p, &format!("{key}:"));
        assert_refused(
            &check(&p),
            &[&format!("{}:{line}:5: key `{key}`", p.display()), message],
        );
    }
    let p = write_config(&dir, "");
    assert_refused(&check(&p), &["max_state_age"]);
}

#[test]
fn channels_must_name_known_arms_and_be_distinct() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = write_config(
        &dir,
        &format!("{AGE}    channels: (arm_command: {{\"middle_arm\": \"M_COMMAND\"}}),\n"),
    );
    assert_refused(
        &check(&p),
        &["key `channels.arm_command`", "unknown arm `middle_arm`"],
    );
    let p = write_config(
        &dir,
        &format!("{AGE}    channels: (arm_command: {{\"right_arm\": \"LEFT_ARM_COMMAND\"}}),\n"),
    );
    assert_refused(&check(&p), &["LEFT_ARM_COMMAND", "used twice"]);
    let p = write_config(
        &dir,
        &format!("{AGE}    channels: (resolution_status: \"EE_STATE\"),\n"),
    );
    assert_refused(
        &check(&p),
        &["key `channels.resolution_status`", "used twice"],
    );
    let p = write_config(&dir, &format!("{AGE}    channels: (ee_state: \"\"),\n"));
    assert_refused(&check(&p), &["key `channels.ee_state`", "empty"]);
}

#[test]
fn resolver_parameters_are_located_in_the_scenario() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Holding z adds a third task row: two actuated joints cannot serve it.
    let scenario = write_scenario(&dir, "hold_z: false", "hold_z: true");
    let p = write_config_for(&dir, &scenario, AGE);
    let line = line_of(&scenario, "actuated_joints:");
    assert_refused(
        &check(&p),
        &[
            &format!("{}:{line}:", scenario.display()),
            "key `actuated_joints`",
            "arm `left_arm`",
            "hold_z",
        ],
    );
    // The scenario accepts sigma_threshold 0; the resolver needs it > 0.
    let scenario = write_scenario(&dir, "sigma_threshold: 0.02", "sigma_threshold: 0");
    let p = write_config_for(&dir, &scenario, AGE);
    let line = line_of(&scenario, "sigma_threshold: 0,");
    assert_refused(
        &check(&p),
        &[
            &format!("{}:{line}:", scenario.display()),
            "key `resolution.sigma_threshold`",
        ],
    );
}

#[test]
fn a_bad_scenario_is_located_in_its_own_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = write_config_for(&dir, &dir.path().join("missing.ron"), AGE);
    let missing = dir.path().join("missing.ron");
    assert_refused(&check(&p), &[&missing.display().to_string(), "cannot read"]);
}

#[test]
fn print_files_lists_config_scenario_and_robot() {
    let out = binary()
        .arg("--config")
        .arg(repo("config/joint-resolution/dumbo-exp2.ron"))
        .args(["--check-config", "--print-files"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let files: Vec<&str> = stdout.lines().collect();
    assert_eq!(files.len(), 3, "{stdout}");
    assert!(files[0].ends_with("config/joint-resolution/dumbo-exp2.ron"));
    assert!(files[1].ends_with("config/scenarios/dumbo-exp2.ron"));
    assert!(files[2].ends_with("config/robots/dumbo.ron"));
}

#[test]
fn help_names_the_contract_flags_and_the_channels() {
    let out = binary().arg("--help").output().expect("runs");
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for part in [
        "--config",
        "--lcm-url",
        "--check-config",
        "--mode",
        "EE_VELOCITY_COMMAND",
        "RESOLUTION_STATUS",
    ] {
        assert!(text.contains(part), "{part} missing from --help:\n{text}");
    }
}

/// Every clearance value is checked where it is written: a non-finite or negative d_s, d_i not
/// above d_s, a gain one period of which crosses d_i − d_s, a stop margin outside (0, 1), tool
/// boxes the robot does not have or the scenario starts outside, the link–obstacle damper's
/// values and exclusions, obstacles the scenario does not have.
#[test]
fn bad_clearance_values_are_named_with_file_line_and_key() {
    let dir = tempfile::tempdir().expect("temp dir");
    for (values, key, words) in [
        (
            "safety: -0.01, influence: 0.05, gain: 0.1",
            "clearance.safety",
            ">= 0 m",
        ),
        (
            "safety: 0.02, influence: 0.02, gain: 0.1",
            "clearance.influence",
            "above safety",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.0",
            "clearance.gain",
            "> 0 m/s",
        ),
        // 100 Hz: 4 m/s for 0.01 s is 0.04 m > 0.03 m.
        (
            "safety: 0.02, influence: 0.05, gain: 4.0",
            "clearance.gain",
            "cross the safety distance",
        ),
        (
            "safety: 0.02, influence: inf, gain: 0.1",
            "clearance.influence",
            "finite",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, stop_margin: 1.5",
            "clearance.stop_margin",
            "(0, 1)",
        ),
        // dumbo's tool boxes are the earlier driver's, in front of the robot; exp1 starts
        // with the arms stretched sideways, outside them.
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, tool_boxes: true",
            "clearance.tool_boxes",
            "initial tool point of `left_arm`, (-1.2133, 0.3230, 0.0000) m, is outside its tool box (x in [-0.6, 0] m)",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, obstacles: (influence: 0.01)",
            "clearance.obstacles.influence",
            "above safety",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, obstacles: (safety: -0.01)",
            "clearance.obstacles.safety",
            ">= 0 m",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, obstacles: (gain: 4.0)",
            "clearance.obstacles.gain",
            "cross the safety distance",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, obstacles: (exclusions: [(link: \"left_arm.elbow\")])",
            "clearance.obstacles.exclusions[0].link",
            "`left_arm.elbow` is not a link",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, obstacles: (exclusions: [(link: \"left_arm.hand\", obstacle: 1)])",
            "clearance.obstacles.exclusions[0].obstacle",
            "no obstacle 1: the scenario has 1",
        ),
        (
            "safety: 0.02, influence: 0.05, gain: 0.1, obstacles: (exclusions: [(link: \"left_arm.hand\"), (link: \"left_arm.hand\")])",
            "clearance.obstacles.exclusions[1]",
            "repeats clearance.obstacles.exclusions[0]",
        ),
    ] {
        let p = write_config(
            &dir,
            &format!("{AGE}    clearance: (enabled: true, {values}),\n"),
        );
        assert_refused(
            &check(&p),
            &[
                &format!("{}:4:", p.display()),
                &format!("key `{key}`"),
                words,
            ],
        );
    }
    // Per-robot and per-scenario refusals: thesis-sim has no tool boxes, elbows no obstacles.
    for (scenario, values, key, words) in [
        (
            "thesis-sim",
            "tool_boxes: true",
            "clearance.tool_boxes",
            "robot `thesis-sim` has no tool_box",
        ),
        (
            "elbows",
            "obstacles: ()",
            "clearance.obstacles",
            "scenario `elbows` has no obstacles",
        ),
    ] {
        let p = write_config_for(
            &dir,
            &repo(&format!("config/scenarios/{scenario}.ron")),
            &format!(
                "{AGE}    clearance: (enabled: true, safety: 0.02, influence: 0.05, gain: 0.1, \
                 {values}),\n"
            ),
        );
        assert_refused(
            &check(&p),
            &[
                &format!("{}:4:", p.display()),
                &format!("key `{key}`"),
                words,
            ],
        );
    }
    for values in [
        "",
        ", obstacles: (safety: 0.005, influence: 0.01, exclusions: [(link: \"left_arm.shoulder\"), (link: \"right_arm.hand\", obstacle: 0)])",
    ] {
        let p = write_config(
            &dir,
            &format!(
                "{AGE}    clearance: (enabled: true, safety: 0.02, influence: 0.05, gain: 0.1{values}),\n"
            ),
        );
        let out = check(&p);
        assert_eq!(out.status.code(), Some(0), "{values}: {out:?}");
    }
}
