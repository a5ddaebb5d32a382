//! Config loading as `--check-config` does it: each kind of error names file, line, key.

use std::process::Command;

fn relay() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dualarm-relay"))
}

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn check(path: &std::path::Path) -> (i32, String) {
    let out = relay()
        .arg("--config")
        .arg(path)
        .arg("--check-config")
        .output()
        .unwrap();
    assert!(out.stdout.is_empty(), "prints nothing on stdout");
    (
        out.status.code().unwrap(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const GOOD: &str = "(\n    routes: [(from: \"A\", to: \"B\")],\n    queue_capacity: 100,\n)\n";

#[test]
fn a_valid_config_exits_0_and_prints_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (code, err) = check(&write(&dir, "ok.ron", GOOD));
    assert_eq!((code, err.as_str()), (0, ""));
}

#[test]
fn a_missing_file_exits_2_naming_it() {
    let (code, err) = check(std::path::Path::new("/nonexistent/relay.ron"));
    assert_eq!(code, 2);
    assert!(
        err.contains("/nonexistent/relay.ron") && err.contains("cannot read"),
        "{err}"
    );
}

#[test]
fn a_syntax_error_gives_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(&dir, "syntax.ron", &GOOD.replace("100,", "100,,"));
    let (code, err) = check(&p);
    assert_eq!(code, 2);
    assert!(err.contains(&format!("{}:3:", p.display())), "{err}");
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        &dir,
        "unknown.ron",
        &GOOD.replace("queue_capacity", "queue_capacty"),
    );
    let (code, err) = check(&p);
    assert_eq!(code, 2);
    assert!(
        err.contains(&format!("{}:3:", p.display())) && err.contains("queue_capacty"),
        "{err}"
    );
}

#[test]
fn an_out_of_range_value_is_named_with_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(&dir, "range.ron", &GOOD.replace("100", "0"));
    let (code, err) = check(&p);
    assert_eq!(code, 2);
    assert!(
        err.contains(&format!("{}:3:5: key `queue_capacity`", p.display())),
        "{err}"
    );
    assert!(err.contains("got 0"), "{err}");
}

#[test]
fn missing_config_flag_is_a_usage_error() {
    let out = relay().output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--config"));
}

#[test]
fn help_lists_the_contract_flags() {
    let out = relay().arg("--help").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in ["--config", "--lcm-url", "--check-config", "--name"] {
        assert!(text.contains(flag), "{flag} missing from --help:\n{text}");
    }
}

#[test]
fn print_files_lists_every_file_read() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(&dir, "ok.ron", GOOD);
    let out = relay()
        .arg("--config")
        .arg(&p)
        .args(["--check-config", "--print-files"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        p.display().to_string()
    );
}

#[test]
fn mode_comes_from_the_flag_or_the_environment() {
    let out = relay()
        .args(["--mode", "sideways", "--help"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "unknown mode is a usage error");
    let out = relay()
        .arg("--help")
        .env("DUALARM_MODE", "realtime")
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("realtime"));
}
