//! `dualarm-arm-io probe`, run as its own process on the simulated chain: every field of every
//! module printed, only GETs on the bus (from its candump log), the warnings and exit codes
//! (docs/arm-io-can.md#bring-up-probe).

mod common;

use std::path::Path;
use std::process::Output;

use common::*;
use dualarm_arm_io::candump::read_log;
use dualarm_arm_io::probe::{COLUMNS, PARAMS};
use dualarm_arm_io::protocol::{IdRole, Request};

/// `dualarm-arm-io probe --config CONFIG --bus sim` with `args`.
fn probe(config: &Path, args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_dualarm-arm-io"))
        .arg("probe")
        .arg("--config")
        .arg(config)
        .args(["--bus", "sim"])
        .args(args)
        .output()
        .unwrap()
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The table's rows, each as its cells by column name.
fn rows(text: &str) -> Vec<Vec<(String, String)>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split_whitespace().collect();
    assert_eq!(header, COLUMNS, "{text}");
    lines
        .take_while(|l| l.starts_with("left_arm") || l.starts_with("right_arm"))
        .map(|l| {
            let cells: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(cells.len(), COLUMNS.len(), "{l}");
            header
                .iter()
                .zip(cells)
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

fn cell<'a>(row: &'a [(String, String)], column: &str) -> &'a str {
    &row.iter().find(|(h, _)| h == column).unwrap().1
}

fn number(row: &[(String, String)], column: &str) -> f64 {
    cell(row, column)
        .parse()
        .unwrap_or_else(|e| panic!("{column}: {e}: {row:?}"))
}

fn warnings(text: &str) -> Vec<&str> {
    text.lines()
        .filter_map(|l| l.strip_prefix("warning: "))
        .collect()
}

/// Every field of every module, read with GETs only: the candump log of the probe holds no
/// frame from the master that is not a GET, and every GET was answered.
#[test]
fn the_probe_prints_every_field_of_every_module_and_sends_only_gets() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("probe.candump");
    let out = probe(&config_file(), &["--candump", log.to_str().unwrap()]);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(0), "{text}{}", stderr(&out));
    assert!(warnings(&text).is_empty(), "{text}");
    assert!(
        text.contains("probe: 14 modules of 2 arms, 0 warnings, 0 unanswered"),
        "{text}"
    );
    let rows = rows(&text);
    assert_eq!(rows.len(), 14, "{text}");
    let q0 = q0();
    for (k, row) in rows.iter().enumerate() {
        let (arm, j) = (k / 7, k % 7);
        let module = j as u32 + 1;
        assert_eq!(cell(row, "arm"), ARMS[arm]);
        assert_eq!(cell(row, "module"), module.to_string());
        // The simulated chain: module 1 has the arm's serial, the others follow it.
        let serial = [41261, 41253][arm] + module - 1;
        assert_eq!(cell(row, "serial"), serial.to_string());
        assert_eq!(cell(row, "firmware"), "0x3518");
        assert_eq!(cell(row, "type"), "rotary");
        // config/arm-io/dumbo-exp1.ron: every sign -1 but module 2's.
        let sign = if j == 1 { 1.0 } else { -1.0 };
        let q = q0[arm][j];
        assert!((number(row, "position") - sign * q).abs() < 1e-4, "{row:?}");
        assert!(
            (number(row, "joint_deg") - q.to_degrees()).abs() < 0.01,
            "{row:?}"
        );
        // The simulated modules' own limits (at least the robot's) and speeds, both sets.
        assert!((number(row, "min_pos") + std::f64::consts::PI).abs() < 1e-4);
        assert!((number(row, "max_pos") - std::f64::consts::PI).abs() < 1e-4);
        for column in ["max_vel", "ramp_vel"] {
            assert!(
                (number(row, column) - 1.0).abs() < 1e-9,
                "{column}: {row:?}"
            );
        }
        for column in ["max_acc", "ramp_acc"] {
            assert!(
                (number(row, column) - 2.0).abs() < 1e-9,
                "{column}: {row:?}"
            );
        }
        assert_eq!(cell(row, "state"), "0x00000202=HOMED|BRAKE_ACTIVE");
        assert_eq!(cell(row, "config"), "0x00000000=-");
    }

    let records = read_log(std::fs::read(&log).unwrap().as_slice()).unwrap();
    let mut gets = 0;
    let mut replies = 0;
    for r in &records {
        match r.frame.standard_data_id().and_then(IdRole::of) {
            Some(IdRole::Reply(_)) => replies += 1,
            Some(_) => {
                let request =
                    Request::from_frame(&r.frame).unwrap_or_else(|e| panic!("{}: {e}", r.frame));
                assert!(
                    matches!(request, Request::GetParam(..)),
                    "the probe sent {} ({request:?}), which is no GET",
                    r.frame
                );
                gets += 1;
            }
            None => panic!("a frame of nobody: {}", r.frame),
        }
    }
    assert_eq!(gets, 14 * PARAMS.len(), "one GET per field and module");
    assert_eq!(replies, gets, "every GET answered once");
}

/// Old firmware (too old for the 0x62 poll, libm5api's two ranges) and a config word with sync
/// motion or with acknowledges disabled each warn, naming the module; the probe exits 1.
#[test]
fn old_firmware_and_sync_motion_warn_and_exit_1() {
    let out = probe(
        &config_file(),
        &[
            "--sim-firmware",
            "left_arm:3=0x2517",
            "--sim-firmware",
            "right_arm:6=0x3517",
            "--sim-firmware",
            "right_arm:7=0x3518",
            "--sim-config-word",
            "left_arm:3=0x08000000",
            "--sim-config-word",
            "right_arm:2=0x04000000",
        ],
    );
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}{}", stderr(&out));
    let w = warnings(&text);
    assert_eq!(w.len(), 4, "{text}");
    let has = |at: &str, what: &str| w.iter().any(|l| l.starts_with(at) && l.contains(what));
    assert!(has(
        "arm `left_arm` module 3:",
        "firmware 0x2517 is too old for the 0x62 poll"
    ));
    assert!(has(
        "arm `right_arm` module 6:",
        "firmware 0x3517 is too old for the 0x62 poll"
    ));
    assert!(has("arm `left_arm` module 3:", "sync motion"));
    assert!(has("arm `right_arm` module 2:", "acknowledges disabled"));
    // The table shows what was read.
    let rows = rows(&text);
    assert_eq!(cell(&rows[2], "firmware"), "0x2517");
    assert_eq!(cell(&rows[2], "config"), "0x08000000=SYNC_MOTION");
    assert_eq!(cell(&rows[8], "config"), "0x04000000=DISABLE_ACK");
    assert_eq!(cell(&rows[13], "firmware"), "0x3518");
    assert!(text.contains("4 warnings, 0 unanswered"), "{text}");
}

/// A module that does not answer (mute from the start, or garbled) exits 2, naming it and each
/// GET; the other modules are read all the same.
#[test]
fn a_module_that_does_not_answer_exits_2() {
    for (fault, why) in [
        ("no-reply@0:right_arm:5", "no reply after 3 attempts"),
        ("garbled@0:right_arm:5", "bad reply 0A5#"),
    ] {
        let out = probe(&config_file(), &["--sim-fault", fault]);
        let text = stdout(&out);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{fault}: {text}{}",
            stderr(&out)
        );
        let errors: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("error: "))
            .collect();
        assert_eq!(errors.len(), PARAMS.len() - 2, "{fault}: {text}");
        assert!(
            errors
                .iter()
                .all(|e| e.starts_with("arm `right_arm` module 5: GET ") && e.contains(why)),
            "{fault}: {text}"
        );
        let rows = rows(&text);
        assert_eq!(cell(&rows[11], "serial"), "?", "{text}");
        for (k, row) in rows.iter().enumerate().filter(|(k, _)| *k != 11) {
            assert!(!row.iter().any(|(_, c)| c == "?"), "row {k}: {row:?}");
        }
    }
}

/// An invalid config exits 2 with the located error (file:line:column: key), as
/// `--check-config` reports it; so do the simulated chain's flags, naming the flag.
#[test]
fn an_invalid_config_or_flag_exits_2_naming_what() {
    let dir = tempfile::tempdir().unwrap();
    let args = sim_args(dir.path());
    let bad = try_setup(dir.path(), &[("sign: 1,", "sign: 2,")], &args).unwrap_err();
    let path = dir.path().join("arm-io.ron");
    let out = probe(&path, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", stdout(&out));
    let err = stderr(&out);
    assert!(
        err.contains(&format!("{}:", path.display()))
            && err.contains("arms[0].joints[1].sign")
            && err.contains(&bad),
        "{err}"
    );
    assert!(stdout(&out).is_empty(), "nothing probed: {}", stdout(&out));

    for (args, needle) in [
        (
            &["--sim-firmware", "left_arm:9=0x2517"][..],
            "--sim-firmware: arm `left_arm` has no module 9",
        ),
        (
            &["--sim-config-word", "both_arms:1=0"][..],
            "--sim-config-word: no arm `both_arms`",
        ),
        (
            &["--sim-firmware", "left_arm:3=0x12345"][..],
            "--sim-firmware",
        ),
        (&["--sim-firmware", "left_arm:3"][..], "--sim-firmware"),
        (
            &["--sim-config-word", "left_arm:0=1"][..],
            "--sim-config-word",
        ),
        (
            &["--sim-config-word", "left_arm:1=word"][..],
            "--sim-config-word",
        ),
    ] {
        let out = probe(&config_file(), args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stdout(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
    }
    // The simulated chain's flags need the simulated chain.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dualarm-arm-io"))
        .args(["probe", "--config"])
        .arg(config_file())
        .args(["--sim-firmware", "left_arm:3=0x2517"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--sim-firmware is a setting of the simulated chain"),
        "{}",
        stderr(&out)
    );
}

/// The process takes the same flags (a launch file's `args`): with them its start-up writes the
/// config word back without sync motion and runs.
#[test]
fn the_process_takes_the_firmware_and_config_word_flags() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dualarm-arm-io"))
        .arg("--config")
        .arg(config_file())
        .args(["--check-config", "--bus", "sim"])
        .args(["--sim-firmware", "left_arm:3=0x2517"])
        .args(["--sim-config-word", "right_arm:1=0x08000000"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}
