//! Runs the built `dualarm-kinematics` binary: the `fk` command on the real robot files.

use std::path::PathBuf;
use std::process::{Command, Output};

fn robot(name: &str) -> String {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../config/robots/{name}.ron"));
    path.display().to_string()
}

fn fk(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dualarm-kinematics"))
        .arg("fk")
        .args(args)
        .output()
        .expect("the binary runs")
}

/// The three numbers of a successful run; each printed with exactly 6 decimals.
fn position(out: &Output) -> [f64; 3] {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.ends_with('\n') && stdout.lines().count() == 1,
        "{stdout:?}"
    );
    let fields: Vec<&str> = stdout.trim_end().split(' ').collect();
    assert_eq!(fields.len(), 3, "{stdout:?}");
    std::array::from_fn(|i| {
        let decimals = fields[i].split('.').nth(1).map_or(0, str::len);
        assert_eq!(decimals, 6, "{stdout:?}");
        fields[i].parse().expect("a number")
    })
}

fn assert_close(p: [f64; 3], expected: [f64; 3]) {
    for (a, b) in p.iter().zip(expected) {
        assert!((a - b).abs() <= 1e-4, "{p:?} vs {expected:?}");
    }
}

#[test]
fn thesis_sim_start_points_with_negative_angles() {
    let sim = robot("thesis-sim");
    let left = fk(&[
        "--robot",
        &sim,
        "--arm",
        "left_arm",
        "--joints-deg",
        "90",
        "90",
        "-90",
        "20",
        "0",
        "0",
        "0",
    ]);
    assert_close(position(&left), [0.094569, 0.572825, 0.0]);
    assert_eq!(
        String::from_utf8_lossy(&left.stdout),
        "0.094569 0.572825 0.000000\n"
    );
    let right = fk(&[
        "--robot",
        &sim,
        "--arm",
        "right_arm",
        "--joints-deg",
        "-90",
        "90",
        "-90",
        "-20",
        "0",
        "0",
        "0",
    ]);
    assert_close(position(&right), [0.094569, -0.572825, 0.0]);
}

#[test]
fn dumbo_start_points_in_radians_and_any_option_order() {
    let dumbo = robot("dumbo");
    let rad = |d: f64| d.to_radians().to_string();
    let q: Vec<String> = [-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0].map(rad).to_vec();
    let mut args = vec!["--joints"];
    args.extend(q.iter().map(String::as_str));
    args.extend(["--arm", "right_arm", "--robot", &dumbo]);
    assert_close(position(&fk(&args)), [1.2133, 0.3230, 0.0]);
    let left = fk(&[
        "--arm",
        "left_arm",
        "--robot",
        &dumbo,
        "--joints-deg",
        "90",
        "10",
        "-90",
        "-10",
        "0",
        "-5",
        "0",
    ]);
    assert_close(position(&left), [-1.2133, 0.3230, 0.0]);
}

/// A failing run: exit code 2, nothing on stdout, stderr containing every part.
fn assert_fails(out: &Output, parts: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(out.stdout.is_empty());
    for part in parts {
        assert!(stderr.contains(part), "`{part}` not in: {stderr}");
    }
}

#[test]
fn wrong_joint_count() {
    let out = fk(&[
        "--robot",
        &robot("dumbo"),
        "--arm",
        "left_arm",
        "--joints-deg",
        "90",
        "-10",
    ]);
    assert_fails(&out, &["7 joints", "got 2"]);
}

#[test]
fn unknown_arm_lists_the_known_ones() {
    let out = fk(&[
        "--robot",
        &robot("dumbo"),
        "--arm",
        "middle_arm",
        "--joints",
        "0",
    ]);
    assert_fails(&out, &["unknown arm `middle_arm`", "left_arm, right_arm"]);
}

#[test]
fn bad_files() {
    let out = fk(&[
        "--robot",
        "/nonexistent/robot.ron",
        "--arm",
        "left_arm",
        "--joints",
        "0",
    ]);
    assert_fails(&out, &["/nonexistent/robot.ron", "cannot read"]);
    let dir = tempfile::tempdir().expect("temp dir");
    let broken = dir.path().join("broken.ron");
    std::fs::write(&broken, "(\n    name: \"x\",\n    armz: [],\n)\n").expect("write");
    let out = fk(&[
        "--robot",
        broken.to_str().expect("utf-8"),
        "--arm",
        "a",
        "--joints",
        "0",
    ]);
    assert_fails(&out, &[&format!("{}:3:", broken.display()), "armz"]);
}

#[test]
fn usage_errors_exit_2() {
    let dumbo = robot("dumbo");
    assert_fails(
        &fk(&["--robot", &dumbo, "--arm", "left_arm"]),
        &["--joints"],
    );
    assert_fails(
        &fk(&[
            "--robot",
            &dumbo,
            "--arm",
            "left_arm",
            "--joints",
            "0",
            "--joints-deg",
            "0",
        ]),
        &["cannot be used with"],
    );
    assert_fails(
        &fk(&[
            "--robot",
            &dumbo,
            "--arm",
            "left_arm",
            "--joints-deg",
            "1",
            "2",
            "3",
            "4",
            "5",
            "6",
            "nan",
        ]),
        &["not a finite number"],
    );
}
