//! Before anything starts: every module's `--check-config --print-files` (in parallel, with a
//! deadline), and the texts of every file the configs read, for LAUNCH_CONFIG.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use dualarm_config::overrides::Override;
use dualarm_config::{FileSet, LoadedFile, Robot, RobotDescription};
use lcmtypes::dualarm::ConfigFile;

use crate::launch::file::Launch;
use crate::launch::spawn::{RunEnv, command};
use crate::paths::{absolute, normalize, relative_to};
use crate::summary::SpeedLimits;

/// How long one `--check-config` may take.
pub const CHECK_TIMEOUT: Duration = Duration::from_secs(20);

/// A module whose config check failed.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckFailure {
    pub process: String,
    /// Its exit code, `None` if it could not run or timed out.
    pub exit_code: Option<i32>,
    /// What it printed on stderr (its error names file and key), or why it could not run.
    pub message: String,
}

impl std::fmt::Display for CheckFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let code = self
            .exit_code
            .map_or_else(String::new, |c| format!(" (exit {c})"));
        write!(
            f,
            "process `{}`: config check failed{code}:\n{}",
            self.process,
            self.message.trim_end()
        )
    }
}

/// The files each module read, by process index (empty for plain programs).
pub type FilesRead = Vec<Vec<PathBuf>>;

/// Runs every module's check concurrently. All failures are reported, not just the first.
pub fn check_modules(launch: &Launch, run: &RunEnv) -> Result<FilesRead, Vec<CheckFailure>> {
    let (tx, rx) = crossbeam_channel::unbounded();
    let mut pids = Vec::new();
    let mut failures = Vec::new();
    let mut pending = 0usize;
    for (i, p) in launch.processes.iter().enumerate() {
        if !p.module {
            continue;
        }
        let mut cmd = command(p, run, true);
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        match cmd.spawn() {
            Ok(child) => {
                pids.push((i, child.id() as i32));
                let tx = tx.clone();
                pending += 1;
                std::thread::spawn(move || {
                    let _ = tx.send((i, child.wait_with_output()));
                });
            }
            Err(e) => failures.push(CheckFailure {
                process: p.name.clone(),
                exit_code: None,
                message: format!("cannot run {}: {e}", p.binary.display()),
            }),
        }
    }
    drop(tx);
    let mut files: FilesRead = vec![Vec::new(); launch.processes.len()];
    let mut done = vec![false; launch.processes.len()];
    let deadline = Instant::now() + CHECK_TIMEOUT;
    while pending > 0 {
        let Ok((i, result)) = rx.recv_deadline(deadline) else {
            break;
        };
        pending -= 1;
        done[i] = true;
        let p = &launch.processes[i];
        match result {
            Ok(out) if out.status.success() => {
                files[i] = String::from_utf8_lossy(&out.stdout)
                    .lines()
                    .filter(|l| !l.trim().is_empty())
                    .map(|l| normalize(&absolute(Path::new(l.trim()))))
                    .collect();
            }
            Ok(out) => failures.push(CheckFailure {
                process: p.name.clone(),
                exit_code: out.status.code(),
                message: String::from_utf8_lossy(&out.stderr).into_owned(),
            }),
            Err(e) => failures.push(CheckFailure {
                process: p.name.clone(),
                exit_code: None,
                message: e.to_string(),
            }),
        }
    }
    for (i, pid) in pids {
        if !done[i] {
            // SAFETY: kill(2) on a child that has not been reaped yet (its pid is ours).
            unsafe { libc::kill(pid, libc::SIGKILL) };
            failures.push(CheckFailure {
                process: launch.processes[i].name.clone(),
                exit_code: None,
                message: format!("--check-config did not finish within {CHECK_TIMEOUT:?}"),
            });
        }
    }
    if failures.is_empty() {
        Ok(files)
    } else {
        // In file order, whatever order they finished in.
        failures.sort_by_key(|f| launch.index_of(&f.process));
        Err(failures)
    }
}

/// The launch file and every file the modules read, each once, keyed by its path relative
/// to the launch file's folder; their texts as they are now with the run's `--set`
/// overrides applied (what this run's processes read).
pub fn config_files(
    launch: &Launch,
    files: &FilesRead,
    overrides: &[Override],
) -> std::io::Result<Vec<ConfigFile>> {
    let mut seen: Vec<PathBuf> = Vec::new();
    let mut out = Vec::new();
    let mut reader = FileSet::with_overrides(overrides.to_vec());
    for path in files.iter().flatten() {
        if seen.contains(path) {
            continue;
        }
        seen.push(path.clone());
        let text = reader
            .read(path)
            .map_err(|e| std::io::Error::other(format!("reading {}: {e}", path.display())))?
            .text;
        out.push(ConfigFile {
            path: relative_to(path, &launch.dir).display().to_string(),
            text,
        });
    }
    Ok(out)
}

/// Joint speed limits from the robot description among `files` (the first file that is a
/// valid robot description), for the summary's "largest joint speed vs its limit".
pub fn speed_limits(files: &[ConfigFile]) -> Option<SpeedLimits> {
    files.iter().find_map(|f| {
        let desc: RobotDescription = dualarm_config::load_str(&f.path, &f.text).ok()?;
        let file = LoadedFile {
            path: PathBuf::from(&f.path),
            text: f.text.clone(),
        };
        let robot = Robot::from_description(&desc, &file).ok()?;
        Some(
            robot
                .arms()
                .iter()
                .map(|a| (a.name().to_string(), a.limits().velocity_max().to_vec()))
                .collect(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_limits_come_from_the_robot_description_among_the_files() {
        let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robots/dumbo.ron");
        let files = vec![
            ConfigFile {
                path: "../config/planner.ron".into(),
                text: "(scenario: \"s.ron\")".into(),
            },
            ConfigFile {
                path: "../config/robots/dumbo.ron".into(),
                text: std::fs::read_to_string(robot).unwrap(),
            },
        ];
        let limits = speed_limits(&files).unwrap();
        assert_eq!(limits.len(), 2);
        let left = &limits["left_arm"];
        assert_eq!(left.len(), 7);
        // Deg([20, ...]) per second.
        assert!((left[1] - 20f64.to_radians()).abs() < 1e-12, "{left:?}");
        assert!(speed_limits(&files[..1]).is_none());
    }
}
