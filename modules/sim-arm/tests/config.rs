//! sim-arm's config: the three shipped files, located errors for each kind of mistake, and
//! the channel overrides; `--check-config` of the binary.

mod common;

use std::process::Command;

use common::*;
use lcmtypes::dualarm::ArmStatus;
use module_kit::RunMode;

#[test]
fn the_shipped_configs_load_with_the_scenarios_numbers() {
    for (scenario, period_us, vmax) in [
        ("thesis-sim", 200, 100.0),
        ("dumbo-exp1", 10_000, 20f64.to_radians()),
        ("dumbo-exp2", 10_000, 20f64.to_radians()),
    ] {
        let s = load(&config_file(scenario));
        assert_eq!(s.period_us, period_us, "{scenario}");
        let rate = 1e6 / period_us as f64;
        assert_eq!(
            s.period,
            1.0 / rate,
            "{scenario}: the scenario's period, as is"
        );
        assert_eq!(s.arms.len(), 2);
        for (arm, name) in s.arms.iter().zip(ARMS) {
            assert_eq!(arm.name, name);
            assert_eq!(
                arm.status_channel,
                format!("{}_STATUS", name.to_uppercase())
            );
            assert_eq!(
                arm.command_channel,
                format!("{}_COMMAND", name.to_uppercase())
            );
            assert_eq!(arm.velocity_max, vec![vmax; 7], "{scenario}");
        }
        let actuated = s.arms[0].actuated.clone();
        if scenario == "thesis-sim" {
            assert_eq!(actuated, vec![true; 7]);
        } else {
            assert_eq!(
                actuated,
                vec![false, true, false, true, false, false, false]
            );
        }
        assert!(
            s.drop_first_command_for_seqs.is_empty(),
            "no test hook in the shipped files"
        );
    }
}

fn error_of(c: &Custom) -> String {
    match c.try_setup() {
        Ok(_) => panic!("accepted:\n{}", c.text()),
        Err(e) => e,
    }
}

#[test]
fn bad_values_are_located_errors() {
    let mut c = Custom::new("thesis-sim");
    c.retry_timeout = 0.0;
    let e = error_of(&c);
    assert!(
        e.contains("sim-arm.ron:3:") && e.contains("retry_timeout"),
        "{e}"
    );

    let mut c = Custom::new("thesis-sim");
    c.max_retries = 0;
    assert!(error_of(&c).contains("max_retries"));
    c.max_retries = u32::MAX;
    assert!(error_of(&c).contains("max_retries"));

    // Two periods at 5 kHz are 0.4 ms.
    let mut c = Custom::new("thesis-sim");
    c.command_timeout = 0.0003;
    let e = error_of(&c);
    assert!(
        e.contains("command_timeout") && e.contains("two periods"),
        "{e}"
    );
    c.command_timeout = 0.0004;
    assert!(c.try_setup().is_ok());
    c.command_timeout = f64::NAN;
    assert!(error_of(&c).contains("command_timeout"));

    let mut c = Custom::new("thesis-sim");
    c.drop_seqs = vec![3, -1];
    assert!(error_of(&c).contains("ignore_first_command_for_seqs[1]"));
    c.drop_seqs = vec![3, 3];
    assert!(error_of(&c).contains("listed twice"));
}

#[test]
fn unknown_keys_are_errors() {
    let mut c = Custom::new("dumbo-exp1");
    c.extra = "    retry_timout: 1.0,".into();
    let e = error_of(&c);
    assert!(e.contains("retry_timout"), "{e}");
    let mut c = Custom::new("dumbo-exp1");
    c.extra = "    channels: (arms: {\"left_arm\": (stat: \"X\")}),".into();
    assert!(error_of(&c).contains("stat"));
}

#[test]
fn a_period_of_a_fraction_of_a_microsecond_rejects_the_scenario() {
    // thesis-sim at 3 kHz: 333.33 µs.
    let dir = tempfile::tempdir().unwrap();
    let scenarios = config_dir().join("scenarios");
    let text = std::fs::read_to_string(scenarios.join("thesis-sim.ron")).unwrap();
    let robot = config_dir().join("robots/thesis-sim.ron");
    let text = text
        .replace("control_rate: 5000", "control_rate: 3000")
        .replace(
            "\"../robots/thesis-sim.ron\"",
            &format!("{:?}", robot.display().to_string()),
        );
    let scenario = dir.path().join("odd-rate.ron");
    std::fs::write(&scenario, text).unwrap();
    let config = dir.path().join("sim-arm.ron");
    std::fs::write(
        &config,
        "(scenario: \"odd-rate.ron\", retry_timeout: 0.5, max_retries: 3, command_timeout: 0.1)",
    )
    .unwrap();
    let e = module_kit::load_setup::<dualarm_sim_arm::SimArm>(&config, &module_kit::NoArgs {})
        .expect_err("rejected")
        .to_string();
    assert!(
        e.contains("odd-rate.ron:") && e.contains("control_rate"),
        "{e}"
    );
    assert!(e.contains("333.3"), "{e}");
}

#[test]
fn channels_can_be_renamed_per_arm() {
    let mut c = Custom::new("thesis-sim");
    c.extra = "    channels: (arms: {\"right_arm\": (status: \"SIM_R_STATUS\", command: \"SIM_R_CMD\")}),"
        .into();
    let setup = c.setup();
    assert_eq!(setup.arms[0].status_channel, "LEFT_ARM_STATUS");
    assert_eq!(setup.arms[1].status_channel, "SIM_R_STATUS");
    assert_eq!(setup.arms[1].command_channel, "SIM_R_CMD");
    let mut r = Rig::new(setup, RunMode::Lockstep);
    r.h.publish("LEFT_ARM_COMMAND", &command("left_arm", 0, &[0.0; 7]));
    r.h.publish("SIM_R_CMD", &command("right_arm", 0, &[1.0; 7]));
    // The default channel is not listened to.
    r.h.publish("RIGHT_ARM_COMMAND", &command("right_arm", 0, &[5.0; 7]));
    r.h.step();
    let s: ArmStatus = r.last(1);
    assert_eq!((s.seq, s.velocity.clone()), (1, vec![1.0; 7]));
    let default = r.h.collect::<ArmStatus>("RIGHT_ARM_STATUS");
    r.advance(std::time::Duration::from_secs(1));
    assert!(default.is_empty());

    for (extra, needle) in [
        (
            "channels: (arms: {\"middle_arm\": (status: \"M\")}),",
            "no arm `middle_arm`",
        ),
        (
            "channels: (arms: {\"right_arm\": (status: \"LEFT_ARM_STATUS\")}),",
            "used twice",
        ),
        (
            "channels: (arms: {\"left_arm\": (command: \"\")}),",
            "must not be empty",
        ),
        (
            "channels: (arms: {\"left_arm\": (status: \"STACK_CONTROL\")}),",
            "reserved",
        ),
    ] {
        let mut c = Custom::new("thesis-sim");
        c.extra = format!("    {extra}");
        let e = error_of(&c);
        assert!(e.contains(needle), "{extra}: {e}");
    }
}

#[test]
fn check_config_exits_0_or_2() {
    let bin = env!("CARGO_BIN_EXE_dualarm-sim-arm");
    for scenario in ["thesis-sim", "dumbo-exp1", "dumbo-exp2"] {
        let out = Command::new(bin)
            .arg("--config")
            .arg(config_file(scenario))
            .args(["--check-config", "--print-files"])
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let files = String::from_utf8_lossy(&out.stdout);
        assert_eq!(files.lines().count(), 3, "config, scenario, robot: {files}");
        assert!(
            files.contains(&format!("scenarios/{scenario}.ron")),
            "{files}"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let mut c = Custom::new("thesis-sim");
    c.max_retries = 0;
    let path = dir.path().join("bad.ron");
    std::fs::write(&path, c.text()).unwrap();
    let out = Command::new(bin)
        .arg("--config")
        .arg(&path)
        .arg("--check-config")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.ron:4:") && err.contains("max_retries"),
        "{err}"
    );
}
