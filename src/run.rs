//! Starting the launcher from a test, with a deadline and cleanup.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Folder of the built binaries (`target/<profile>`), next to the test executable, unless
/// `DUALARM_BIN_DIR` says otherwise.
pub fn bin_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("DUALARM_BIN_DIR") {
        return PathBuf::from(dir);
    }
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

/// A binary of the workspace; panics with a hint when it was not built.
pub fn binary(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.exists(),
        "{} not built (run the tests with `cargo nextest run --workspace`)",
        path.display()
    );
    path
}

/// Repository root (where `launch/` and `config/` are).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A udpm URL on a port of its own (per process and call).
pub fn unique_lcm_url() -> String {
    use std::sync::atomic::{AtomicU16, Ordering};
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let port =
        40000 + (std::process::id() % 1500) as u16 * 16 + NEXT.fetch_add(1, Ordering::Relaxed) % 16;
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

/// How a launch ended.
#[derive(Debug)]
pub struct Finished {
    /// `None` when the deadline killed it.
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
    pub elapsed: Duration,
}

impl Finished {
    /// Both streams, for assertion messages.
    pub fn output(&self) -> String {
        format!("--- stdout\n{}\n--- stderr\n{}", self.stdout, self.stderr)
    }
}

/// Kills the launcher's process group (the launcher's children follow through their
/// parent-death signal) unless it exited.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            if child.try_wait().ok().flatten().is_none() {
                let pgid = child.id() as i32;
                // SAFETY: signalling a process group we created.
                unsafe { libc::kill(-pgid, libc::SIGTERM) };
                let end = Instant::now() + Duration::from_secs(8);
                while Instant::now() < end && child.try_wait().ok().flatten().is_none() {
                    std::thread::sleep(Duration::from_millis(20));
                }
                // SAFETY: as above, the process group we created.
                unsafe { libc::kill(-pgid, libc::SIGKILL) };
            }
            let _ = child.wait();
        }
    }
}

/// A `dualarm` child started by [`Running::spawn`]: in its own process group, output
/// captured, killed (with its whole tree) when dropped before it exited.
pub struct Running {
    guard: Guard,
    started: Instant,
    out_path: PathBuf,
    err_path: PathBuf,
    _dir: Option<tempfile::TempDir>,
}

impl Running {
    /// Starts `dualarm <args>` in a temporary working folder and returns at once.
    pub fn spawn(args: &[&str]) -> Running {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut running = Running::spawn_in(dir.path(), args);
        running._dir = Some(dir);
        running
    }

    /// Starts `dualarm <args>` with `dir` as its working folder: what the run writes to
    /// relative paths stays there for the test to read (its output goes to `dir/stdout` and
    /// `dir/stderr`).
    pub fn spawn_in(dir: &Path, args: &[&str]) -> Running {
        Running::spawn_wrapped(dir, &[], args)
    }

    /// [`Running::spawn_in`] with `dualarm` run by a wrapper that execs it (`ip netns exec
    /// NS`, [`crate::netns`]): the pid is still dualarm's.
    pub fn spawn_wrapped(dir: &Path, wrapper: &[&str], args: &[&str]) -> Running {
        let started = Instant::now();
        let (out_path, err_path) = (dir.join("stdout"), dir.join("stderr"));
        let dualarm = binary("dualarm");
        let (program, mut all): (&std::ffi::OsStr, Vec<&std::ffi::OsStr>) = match wrapper {
            [] => (dualarm.as_os_str(), Vec::new()),
            [first, rest @ ..] => (
                first.as_ref(),
                rest.iter()
                    .map(|a| a.as_ref())
                    .chain([dualarm.as_os_str()])
                    .collect(),
            ),
        };
        all.extend(args.iter().map(|a| std::ffi::OsStr::new(*a)));
        let child = {
            use std::os::unix::process::CommandExt;
            Command::new(program)
                .args(all)
                .current_dir(dir)
                .stdin(Stdio::null())
                .stdout(std::fs::File::create(&out_path).expect("stdout file"))
                .stderr(std::fs::File::create(&err_path).expect("stderr file"))
                .process_group(0)
                .spawn()
                .expect("start dualarm")
        };
        Running {
            guard: Guard(Some(child)),
            started,
            out_path,
            err_path,
            _dir: None,
        }
    }

    /// What it wrote so far (stdout, then stderr).
    pub fn output_so_far(&self) -> String {
        format!(
            "{}{}",
            std::fs::read_to_string(&self.out_path).unwrap_or_default(),
            std::fs::read_to_string(&self.err_path).unwrap_or_default()
        )
    }

    /// Waits until its output contains `text` (true), or `within` passed or it exited.
    pub fn wait_for_output(&mut self, text: &str, within: Duration) -> bool {
        let end = Instant::now() + within;
        while Instant::now() < end {
            if self.output_so_far().contains(text) {
                return true;
            }
            if !self.running() {
                return self.output_so_far().contains(text);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        false
    }

    /// Its process id (also its process group's).
    pub fn pid(&self) -> i32 {
        self.guard.0.as_ref().expect("child").id() as i32
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        let child = self.guard.0.as_mut().expect("child");
        child.try_wait().expect("wait").is_none()
    }

    /// Waits until it exits, or kills it at `deadline` (from its start).
    pub fn wait(mut self, deadline: Duration) -> Finished {
        let mut code = None;
        while self.started.elapsed() < deadline {
            let child = self.guard.0.as_mut().expect("child");
            if let Some(status) = child.try_wait().expect("wait") {
                code = Some(status.code().unwrap_or_else(|| {
                    128 + std::os::unix::process::ExitStatusExt::signal(&status).unwrap_or(0)
                }));
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        drop(self.guard);
        Finished {
            code,
            stdout: std::fs::read_to_string(&self.out_path).unwrap_or_default(),
            stderr: std::fs::read_to_string(&self.err_path).unwrap_or_default(),
            elapsed: self.started.elapsed(),
        }
    }
}

/// Runs `dualarm <args>` in its own process group with a hard `deadline`; output captured.
pub fn dualarm(args: &[&str], deadline: Duration) -> Finished {
    Running::spawn(args).wait(deadline)
}

/// [`dualarm`] with `dir` as its working folder (see [`Running::spawn_in`]).
pub fn dualarm_in(dir: &Path, args: &[&str], deadline: Duration) -> Finished {
    Running::spawn_in(dir, args).wait(deadline)
}

/// A launch file of the repository rewritten for one test run: config paths made absolute (the
/// copy lives in a temporary folder), extra `args` for a process, another `exit_when`, a process
/// made non-required. Each edit asserts that the text it edits is there.
#[derive(Debug, Clone)]
pub struct DerivedLaunch {
    text: String,
}

impl DerivedLaunch {
    /// `file` relative to the repository root, e.g. `launch/robot-sim-bus.ron`.
    pub fn from_repo(file: &str) -> DerivedLaunch {
        let root = repo_root();
        let path = root.join(file);
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .replace("\"../config/", &format!("\"{}/config/", root.display()));
        DerivedLaunch { text }
    }

    /// The byte range of `process`'s entry in `processes` (from its `name:` to the entry's end).
    fn entry(&self, process: &str) -> std::ops::Range<usize> {
        let key = format!("name: \"{process}\"");
        let start = self
            .text
            .find(&key)
            .unwrap_or_else(|| panic!("no process `{process}` in the launch file"));
        let end = self.text[start..]
            .find("\n        (")
            .map_or(self.text.len(), |i| start + i);
        start..end
    }

    /// Appends `extra` to `process`'s `args` (which must exist).
    pub fn args(mut self, process: &str, extra: &[&str]) -> DerivedLaunch {
        let entry = self.entry(process);
        let args = self.text[entry.clone()]
            .find("args: [")
            .map(|i| entry.start + i)
            .unwrap_or_else(|| panic!("`{process}` has no args"));
        let close = args + self.text[args..].find(']').expect("args list closed");
        let quoted: Vec<String> = extra.iter().map(|a| format!("{a:?}")).collect();
        self.text
            .insert_str(close, &format!(", {}", quoted.join(", ")));
        self
    }

    /// Replaces the `exit_when` list with `conditions` (e.g. `GoalReached, SimTime(300.0)`).
    pub fn exit_when(mut self, conditions: &str) -> DerivedLaunch {
        let start = self.text.find("exit_when: [").expect("exit_when") + "exit_when: [".len();
        let end = start + self.text[start..].find(']').expect("exit_when closed");
        self.text.replace_range(start..end, conditions);
        self
    }

    /// `process` no longer required: its death does not end the run.
    pub fn optional(mut self, process: &str) -> DerivedLaunch {
        let key = format!("name: \"{process}\",");
        let at = self.entry(process).start + key.len();
        assert!(self.text[..at].ends_with(&key), "`{process}` entry");
        self.text.insert_str(at, " required: false,");
        self
    }

    /// The launch text as it will be written.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Writes it as `dir/NAME.ron` and returns the path.
    pub fn write(&self, dir: &Path, name: &str) -> PathBuf {
        let path = dir.join(format!("{name}.ron"));
        std::fs::write(&path, &self.text).expect("write the launch file");
        path
    }
}

/// Where [`launch_recorded`] records the run started in `dir`.
pub fn recorded_log(dir: &Path) -> PathBuf {
    dir.join("run.lcmlog")
}

/// `dualarm launch FILE --lcm-url URL --record DIR/run.lcmlog --quiet --log-dir DIR EXTRA...`
/// started in `dir` (its run folder, with arm-io's candump log, and what the run writes to
/// relative paths stay there).
pub fn launch_recorded(dir: &Path, launch: &Path, url: &str, extra: &[&str]) -> Running {
    let log = recorded_log(dir);
    let mut args = vec![
        "launch",
        launch.to_str().expect("utf-8 path"),
        "--lcm-url",
        url,
        "--record",
        log.to_str().expect("utf-8 path"),
        "--quiet",
        "--log-dir",
        dir.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    Running::spawn_in(dir, &args)
}

/// The one run folder under `dir` (the folder with `summary.txt`).
pub fn run_folder_in(dir: &Path) -> PathBuf {
    std::fs::read_dir(dir)
        .expect("the log folder")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.join("summary.txt").exists())
        .unwrap_or_else(|| panic!("no run folder with summary.txt in {}", dir.display()))
}

/// The summary (`summary.txt`) of the one run folder under `dir`.
pub fn summary_in(dir: &Path) -> String {
    std::fs::read_to_string(run_folder_in(dir).join("summary.txt")).expect("summary.txt")
}

/// arm-io's candump log of the one run under `dir`: `arm-io.candump` in its run folder, where
/// arm-io writes it when launched without `--candump FILE`.
pub fn candump_in(dir: &Path) -> PathBuf {
    run_folder_in(dir).join("arm-io.candump")
}

/// An operator command (`stop`, `hold`, `resume`, `reset`) to the stack `stack_id` on `url`; it
/// must succeed (exit 0).
pub fn operator(command: &str, url: &str, stack_id: i64, reason: &str) -> Finished {
    let id = stack_id.to_string();
    let f = dualarm(
        &[
            command,
            "--lcm-url",
            url,
            "--stack-id",
            &id,
            "--reason",
            reason,
        ],
        Duration::from_secs(60),
    );
    assert_eq!(f.code, Some(0), "dualarm {command}\n{}", f.output());
    f
}
