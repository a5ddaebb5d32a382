//! A module binary's `--check-config`, and the refusal the module contract promises: exit 2,
//! nothing on stdout, every named part (file:line:column, key, reason) on stderr.

use std::path::Path;
use std::process::{Command, Output};

/// Runs `binary --config CONFIG --check-config`.
pub fn check_config(binary: impl AsRef<Path>, config: &Path) -> Output {
    Command::new(binary.as_ref())
        .arg("--config")
        .arg(config)
        .arg("--check-config")
        .output()
        .unwrap_or_else(|e| panic!("{} runs: {e}", binary.as_ref().display()))
}

/// Exit 2, nothing on stdout, every one of `parts` on stderr.
pub fn assert_refused(out: &Output, parts: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    for part in parts {
        assert!(stderr.contains(part), "`{part}` not in: {stderr}");
    }
}
