//! arm-io's config file: the real one, and each bad value rejected with its file, line, column
//! and key.

mod common;

use common::*;
use dualarm_arm_io::CommandScheme;
use dualarm_arm_io::protocol::ParamId;

#[test]
fn the_real_config_wires_both_arms_with_the_robots_limits_and_the_scenarios_joints() {
    let dir = tempfile::tempdir().unwrap();
    let s = setup(dir.path(), &[], &sim_args(dir.path()));
    assert_eq!(s.period, PERIOD);
    assert_eq!(s.period_us, 10_000);
    assert_eq!(s.max_retries, 10);
    assert_eq!(s.start_guard, std::time::Duration::from_millis(500));
    assert!((s.approach.max_velocity - 5.0 * DEG).abs() < 1e-12);
    let names: Vec<&str> = s.arms.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ARMS);
    for (i, arm) in s.arms.iter().enumerate() {
        assert_eq!(arm.interface, ["can0", "can1"][i]);
        assert_eq!(arm.serial, [41261, 41253][i]);
        assert_eq!(arm.driver.expected_serial, Some(arm.serial));
        assert_eq!(
            arm.status_channel,
            format!("{}_STATUS", ARMS[i].to_uppercase())
        );
        assert_eq!(
            arm.command_channel,
            format!("{}_COMMAND", ARMS[i].to_uppercase())
        );
        assert_eq!(arm.driver.scheme, CommandScheme::Step);
        assert_eq!(arm.driver.braked_poll, ParamId::ActualPosition);
        assert_eq!(arm.driver.period, PERIOD);
        assert_close(&arm.initial_q, &q0()[i], 1e-12, "initial joints");
        for (j, joint) in arm.driver.joints.iter().enumerate() {
            assert_eq!(joint.module as usize, j + 1);
            assert_eq!(joint.sign, if j == 1 { 1.0 } else { -1.0 });
            assert_eq!(joint.actuated, j == 1 || j == 3, "joints 2 and 4 only");
            // config/robots/dumbo.ron: joints 2, 4 and 6 within ±120°, the others ±180°.
            let limit = if j % 2 == 1 { 120.0 } else { 180.0 };
            assert!((joint.max_position - limit * DEG).abs() < 1e-12);
            assert!((joint.min_position + limit * DEG).abs() < 1e-12);
            assert!((joint.max_velocity - 20.0 * DEG).abs() < 1e-12);
        }
    }
}

#[test]
fn each_bad_value_is_located() {
    let dir = tempfile::tempdir().unwrap();
    let args = sim_args(dir.path());
    let cases: &[(&str, &str, &str, &str)] = &[
        ("sign: -1", "sign: 0.5", "arms[0].joints[0].sign", "1 or -1"),
        (
            "(module: 2, sign: 1",
            "(module: 1, sign: 1",
            "arms[0].joints[1].module",
            "two joints",
        ),
        (
            "(module: 1, sign: -1",
            "(module: 9, sign: -1",
            "arms[0].joints",
            "module 1",
        ),
        (
            "(module: 1, sign: -1",
            "(module: 40, sign: -1",
            "arms[0].joints[0].module",
            "1..=31",
        ),
        (
            "offset: Deg(0)",
            "offset: Deg(400)",
            "arms[0].joints[0].offset",
            "360",
        ),
        (
            "name: \"left_arm\"",
            "name: \"middle_arm\"",
            "arms[0].name",
            "no arm `middle_arm`",
        ),
        (
            "name: \"right_arm\"",
            "name: \"left_arm\"",
            "arms[1].name",
            "listed twice",
        ),
        (
            "interface: \"can1\"",
            "interface: \"can0\"",
            "arms[1].interface",
            "one bus per arm",
        ),
        (
            "serial: 41253",
            "serial: 41261",
            "arms[1].serial",
            "also the serial",
        ),
        (
            "                (module: 7, sign: -1, offset: Deg(0)),\n",
            "",
            "arms[0].joints",
            "7 joints",
        ),
        (
            "reply: 0.008",
            "reply: 0.02",
            "arms[0].timeouts.reply",
            "period",
        ),
        (
            "command: 0.1",
            "command: 0.015",
            "arms[0].timeouts.command",
            "two periods",
        ),
        (
            "startup_attempts: 3",
            "startup_attempts: 0",
            "arms[0].timeouts.startup_attempts",
            "[1, 10]",
        ),
        ("bitrate: 500000", "bitrate: 0", "arms[0].bitrate", "bit/s"),
        (
            "max_velocity: Deg(5)",
            "max_velocity: Deg(45)",
            "approach.max_velocity",
            "slow",
        ),
        (
            "tolerance: Deg(0.5)",
            "tolerance: Deg(0)",
            "approach.tolerance",
            "(0, 5]",
        ),
        (
            "max_retries: 10",
            "max_retries: 0",
            "lockstep.max_retries",
            "[1, 100000]",
        ),
        (
            "retry_timeout: 0.5",
            "retry_timeout: -1",
            "lockstep.retry_timeout",
            "(0, 3600]",
        ),
        (
            "start_guard: 0.5",
            "start_guard: -0.5",
            "start_guard",
            "[0, 60]",
        ),
        ("command: Step", "command: Stepp", "arms[0].command", ""),
        (
            "bitrate: 500000,",
            "bitrate: 500000, bogus: 1,",
            "arms[0].bogus",
            "",
        ),
        (
            "bitrate: 500000,",
            "bitrate: 500000, status_channel: \"MODULE_STATUS\",",
            "arms[0].status_channel",
            "reserved",
        ),
        (
            "bitrate: 500000,",
            "bitrate: 500000, command_channel: \"RIGHT_ARM_COMMAND\",",
            "arms[1].name",
            "used twice",
        ),
        (
            "braked_poll: ActualPosition,",
            "braked_poll: ActualPosition, max_acceleration: Deg(-10),",
            "arms[0].max_acceleration",
            "> 0",
        ),
    ];
    for (from, to, key, why) in cases {
        let err = try_setup(dir.path(), &[(from, to)], &args).expect_err(to);
        let path = dir.path().join("arm-io.ron").display().to_string();
        assert!(err.starts_with(&format!("{path}:")), "{to}: {err}");
        // Unknown fields and variants are the parser's: they name the field, not always the path.
        let last_key = key.rsplit('.').next().unwrap();
        assert!(
            err.contains(&format!("`{key}`")) || err.contains(last_key),
            "{to}: expected key {key}: {err}"
        );
        assert!(err.contains(why), "{to}: expected {why:?}: {err}");
        let line: Option<usize> = err[path.len() + 1..]
            .split(':')
            .next()
            .and_then(|l| l.parse().ok());
        assert!(line.is_some_and(|l| l > 1), "{to}: no line in {err}");
    }
}

#[test]
fn a_rate_the_bus_cannot_carry_is_refused() {
    // 7 actuated joints per arm at 500 Hz: 7 × 270 bits per 2 ms is 189 % of 500 kbit/s.
    let dir = tempfile::tempdir().unwrap();
    let scenario = std::fs::read_to_string(repo().join("config/scenarios/dumbo-exp1.ron"))
        .unwrap()
        .replace("control_rate: 100,", "control_rate: 500,")
        .replace("Joints([2, 4])", "All")
        .replace(
            "\"../robots/dumbo.ron\"",
            &format!(
                "{:?}",
                repo().join("config/robots/dumbo.ron").display().to_string()
            ),
        );
    let path = dir.path().join("fast.ron");
    std::fs::write(&path, scenario).unwrap();
    let err = try_setup(
        dir.path(),
        &[
            (
                "\"../scenarios/dumbo-exp1.ron\"",
                &format!("{:?}", path.display().to_string()),
            ),
            ("reply: 0.008", "reply: 0.002"),
            ("reply: 0.008", "reply: 0.002"),
        ],
        &sim_args(dir.path()),
    )
    .unwrap_err();
    assert!(
        err.contains("arms[0].command") && err.contains("% of the 500000 bit/s bus"),
        "{err}"
    );
}

/// `dualarm-arm-io --check-config` with `args`: (exit code, stderr).
fn check(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dualarm-arm-io"))
        .arg("--config")
        .arg(config_file())
        .args(["--check-config", "--bus", "sim"])
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_simulated_chains_timing_flags_are_validated_naming_the_flag() {
    for flag in ["--sim-reply-delay", "--sim-homing-time"] {
        for bad in ["-1", "nan", "inf", "soon", "1e9"] {
            let (code, err) = check(&[flag, bad]);
            assert_eq!(code, Some(2), "{flag} {bad}: {err}");
            assert!(err.contains(flag), "{flag} {bad}: {err}");
        }
        let (code, err) = check(&[flag, "0.25"]);
        assert_eq!(code, Some(0), "{flag} 0.25: {err}");
    }
    for (flag, good, bad) in [
        ("--sim-steps", ["replace", "buffer"], "queue"),
        ("--sim-ack", ["short", "long"], "medium"),
    ] {
        for value in good {
            let (code, err) = check(&[flag, value]);
            assert_eq!(code, Some(0), "{flag} {value}: {err}");
        }
        let (code, err) = check(&[flag, bad]);
        assert_eq!(code, Some(2), "{flag} {bad}: {err}");
        assert!(err.contains(flag), "{flag} {bad}: {err}");
    }
    for good in [
        "error@0",
        "no-reply@1.5:left_arm:2",
        "garbled@2:right_arm:7",
        "bus-off@3",
        "slow-reply=0.05@0.5:left_arm:4",
    ] {
        let (code, err) = check(&["--sim-fault", good, "--sim-fault", "error@9"]);
        assert_eq!(code, Some(0), "--sim-fault {good}: {err}");
    }
    for bad in [
        "error",
        "melt@1",
        "error@-1",
        "error@nan",
        "error@1:left_arm",
        "error@1:left_arm:0",
        "error@1:left_arm:2:3",
        "slow-reply=2@1",
        "slow-reply@1",
        "bus-off@1:left_arm:2",
    ] {
        let (code, err) = check(&["--sim-fault", bad]);
        assert_eq!(code, Some(2), "--sim-fault {bad}: {err}");
        assert!(err.contains("--sim-fault"), "--sim-fault {bad}: {err}");
    }
    let (code, err) = check(&["--sim-reply-delay", "1.5"]);
    assert_eq!(code, Some(2), "beyond a second: {err}");
    assert!(err.contains("[0, 1] s"), "{err}");
}
