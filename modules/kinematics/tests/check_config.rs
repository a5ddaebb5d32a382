//! The built `dualarm-kinematics` binary: `--check-config` on good and bad configs, `--help`,
//! `--print-files`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dualarm_test_support::cli::{assert_refused, check_config};

fn binary() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dualarm-kinematics"))
}

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

fn check(config: &Path) -> Output {
    check_config(env!("CARGO_BIN_EXE_dualarm-kinematics"), config)
}

/// A config in a temp folder naming the real thesis-sim scenario; `body` holds the lines
/// after `scenario` (line 3 onwards).
fn write_config(dir: &tempfile::TempDir, body: &str) -> PathBuf {
    let scenario = repo("config/scenarios/thesis-sim.ron");
    let path = dir.path().join("kinematics.ron");
    let text = format!(
        "(\n    scenario: {:?},\n{body})\n",
        scenario.display().to_string()
    );
    std::fs::write(&path, text).expect("write");
    path
}

#[test]
fn the_shipped_configs_are_valid() {
    for name in ["thesis-sim", "dumbo-exp1", "dumbo-exp2"] {
        let out = check(&repo(&format!("config/kinematics/{name}.ron")));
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
    let p = write_config(&dir, "    max_status_age: 0.05,\n    max_age: 1,\n");
    assert_refused(&check(&p), &[&format!("{}:4:", p.display()), "max_age"]);
    let p = write_config(
        &dir,
        "    max_status_age: 0.05,\n    channels: (ee_sate: \"X\"),\n",
    );
    assert_refused(&check(&p), &[&format!("{}:4:", p.display()), "ee_sate"]);
}

#[test]
fn max_status_age_must_be_positive() {
    let dir = tempfile::tempdir().expect("temp dir");
    for bad in ["0", "-0.01", "1e400", "-inf", "NaN", "3601"] {
        let p = write_config(&dir, &format!("    max_status_age: {bad},\n"));
        assert_refused(
            &check(&p),
            &[
                &format!("{}:3:5: key `max_status_age`", p.display()),
                "must be > 0 s",
            ],
        );
    }
    let p = write_config(&dir, "");
    assert_refused(&check(&p), &["max_status_age"]);
}

#[test]
fn channels_must_name_known_arms_and_be_distinct() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = write_config(
        &dir,
        "    max_status_age: 0.05,\n    channels: (arm_status: {\"middle_arm\": \"M_STATUS\"}),\n",
    );
    assert_refused(
        &check(&p),
        &[
            &format!("{}:4:", p.display()),
            "key `channels.arm_status`",
            "unknown arm `middle_arm`",
            "left_arm, right_arm",
        ],
    );
    let p = write_config(
        &dir,
        "    max_status_age: 0.05,\n    channels: (arm_status: {\"right_arm\": \"LEFT_ARM_STATUS\"}),\n",
    );
    assert_refused(&check(&p), &["LEFT_ARM_STATUS", "used twice"]);
    let p = write_config(
        &dir,
        "    max_status_age: 0.05,\n    channels: (ee_state: \"LEFT_ARM_STATUS\"),\n",
    );
    assert_refused(&check(&p), &["used twice"]);
    let p = write_config(
        &dir,
        "    max_status_age: 0.05,\n    channels: (ee_state: \"\"),\n",
    );
    assert_refused(&check(&p), &["key `channels.ee_state`", "empty"]);
}

#[test]
fn a_bad_scenario_is_located_in_its_own_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let p = dir.path().join("kinematics.ron");
    std::fs::write(
        &p,
        "(\n    scenario: \"missing.ron\",\n    max_status_age: 0.05,\n)\n",
    )
    .expect("write");
    let missing = dir.path().join("missing.ron");
    assert_refused(&check(&p), &[&missing.display().to_string(), "cannot read"]);
}

#[test]
fn print_files_lists_config_scenario_and_robot() {
    let out = binary()
        .arg("--config")
        .arg(repo("config/kinematics/dumbo-exp1.ron"))
        .args(["--check-config", "--print-files"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let files: Vec<&str> = stdout.lines().collect();
    assert_eq!(files.len(), 3, "{stdout}");
    assert!(
        files[0].ends_with("config/kinematics/dumbo-exp1.ron"),
        "{stdout}"
    );
    assert!(
        files[1].ends_with("config/scenarios/dumbo-exp1.ron"),
        "{stdout}"
    );
    assert!(files[2].ends_with("config/robots/dumbo.ron"), "{stdout}");
}

#[test]
fn help_lists_the_module_flags_and_the_fk_tool() {
    let out = binary().arg("--help").output().expect("runs");
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for part in [
        "--config",
        "--lcm-url",
        "--check-config",
        "--mode",
        "fk",
        "tool position",
        "EE_STATE",
    ] {
        assert!(text.contains(part), "{part} missing from --help:\n{text}");
    }
    let out = binary().args(["fk", "--help"]).output().expect("runs");
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for part in ["--robot", "--arm", "--joints-deg", "--joints"] {
        assert!(
            text.contains(part),
            "{part} missing from fk --help:\n{text}"
        );
    }
}

#[test]
fn without_config_or_tool_it_is_a_usage_error() {
    let out = binary().output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--config"));
}
