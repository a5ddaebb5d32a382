//! `dualarm launch` and the operator commands as separate processes over `udpm://`, one
//! port per test: validation, config checks, start order, readiness, LAUNCH_STATUS and
//! LAUNCH_CONFIG, recording, exit conditions, restarts, stop order, SIGKILL escalation,
//! `dualarm stop|hold|resume|status`, Ctrl-C.
//!
//! The tests start processes, so they take a file lock and run one at a time (nextest runs
//! each test in its own process; a Mutex would not serialise them). Every launcher runs in
//! a guard that kills it and its children on failure.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fs::File;
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::rc::Rc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::{Duration, Instant};

use lcm::{Lcm, Message};
use lcmtypes::dualarm::{
    ArmStatus, LaunchConfig, LaunchStatus, ModuleStatus, PlannerStatus, ProcessStatus,
};

// ---------------------------------------------------------------------------------------
// Harness

/// Holds an exclusive lock on a file shared by every test process of this binary.
struct Serial(#[allow(dead_code)] File);

fn serial() -> Serial {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dualarm-cli-launch-tests.lock");
    let f = File::create(&path).unwrap();
    // SAFETY: flock on an open file; blocks until the other test releases it.
    assert_eq!(unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) }, 0);
    Serial(f)
}

fn unique_url() -> String {
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let port =
        33000 + (std::process::id() % 1500) as u16 * 10 + NEXT.fetch_add(1, Ordering::Relaxed) % 10;
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

fn dualarm() -> &'static str {
    env!("CARGO_BIN_EXE_dualarm")
}

/// `dualarm-relay` beside `dualarm` (where the launcher looks). A workspace build has it;
/// `cargo test -p dualarm-cli` alone does not build other packages' binaries, so build it.
fn ensure_relay() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let relay = Path::new(dualarm()).with_file_name("dualarm-relay");
        if relay.exists() {
            return;
        }
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "-p", "module-kit", "--bin", "dualarm-relay"])
            .current_dir(env!("CARGO_MANIFEST_DIR"));
        if relay.parent().is_some_and(|d| d.ends_with("release")) {
            cmd.arg("--release");
        }
        let status = cmd.status().unwrap();
        assert!(status.success() && relay.exists(), "building dualarm-relay");
    });
}

/// A test folder with files and the bus URL of the test.
struct Fixture {
    dir: tempfile::TempDir,
    url: String,
}

impl Fixture {
    fn new() -> Fixture {
        ensure_relay();
        Fixture {
            dir: tempfile::tempdir().unwrap(),
            url: unique_url(),
        }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        p
    }

    fn script(&self, name: &str, body: &str) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let p = self.write(name, &format!("#!/bin/sh\n{body}\n"));
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        p
    }

    /// `dualarm <args>` to completion (operator commands, --check).
    fn dualarm(&self, args: &[&str]) -> Output {
        Command::new(dualarm())
            .args(args)
            .current_dir(self.dir.path())
            .env_remove("RUST_LOG")
            .output()
            .unwrap()
    }

    fn check(&self, launch: &Path) -> (i32, String, String) {
        let out = self.dualarm(&["launch", "--check", launch.to_str().unwrap()]);
        (
            out.status.code().unwrap(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    }

    /// Starts `dualarm launch FILE --log-dir runs <extra>` in the background.
    fn launch(&self, launch: &Path, extra: &[&str]) -> Launcher {
        let stdout = self.path("launcher.stdout");
        let stderr = self.path("launcher.stderr");
        let child = Command::new(dualarm())
            .arg("launch")
            .arg(launch)
            .args(["--log-dir", "runs"])
            .args(extra)
            .current_dir(self.dir.path())
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(File::create(&stdout).unwrap())
            .stderr(File::create(&stderr).unwrap())
            .process_group(0)
            .spawn()
            .unwrap();
        Launcher {
            child,
            stdout,
            stderr,
            code: None,
        }
    }
}

/// A running launcher. Drop kills it and everything it started.
struct Launcher {
    child: Child,
    stdout: PathBuf,
    stderr: PathBuf,
    code: Option<i32>,
}

impl Launcher {
    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Waits for the launcher's exit while handling the bus.
    fn wait(&mut self, bus: &Bus, within: Duration) -> i32 {
        let end = Instant::now() + within;
        while Instant::now() < end {
            if let Some(status) = self.child.try_wait().unwrap() {
                bus.pump(Duration::from_millis(100));
                let code = status.code().expect("the launcher exits, it is not killed");
                self.code = Some(code);
                return code;
            }
            bus.pump(Duration::from_millis(20));
        }
        panic!(
            "the launcher did not exit within {within:?}\nstdout:\n{}\nstderr:\n{}",
            self.stdout(),
            self.stderr()
        );
    }

    fn stdout(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    fn output(&self) -> String {
        format!(
            "--- stdout\n{}\n--- stderr\n{}",
            self.stdout(),
            self.stderr()
        )
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.pid(), sig) };
    }
}

/// Processes whose parent is `pid` (from /proc).
fn children_of(pid: i32) -> Vec<i32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // pid (comm) state ppid ...: comm may hold spaces, so split after the last ')'.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<i32>().ok());
        if ppid == Some(pid) {
            out.push(child);
        }
    }
    out
}

impl Drop for Launcher {
    fn drop(&mut self) {
        if self.code.is_some() {
            return;
        }
        // Children first (each in its own process group), then the launcher.
        for c in children_of(self.pid()) {
            // SAFETY: kill(2) on process groups the launcher created.
            unsafe { libc::kill(-c, libc::SIGKILL) };
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The test's view of the bus: every MODULE_STATUS, LAUNCH_STATUS and LAUNCH_CONFIG.
struct Bus {
    lcm: Lcm,
    modules: Rc<RefCell<Vec<ModuleStatus>>>,
    launches: Rc<RefCell<Vec<LaunchStatus>>>,
    configs: Rc<RefCell<Vec<LaunchConfig>>>,
    _subs: Vec<lcm::Subscription>,
}

impl Bus {
    fn new(url: &str) -> Bus {
        let lcm = Lcm::new(Some(url)).unwrap();
        let modules = Rc::new(RefCell::new(Vec::new()));
        let launches = Rc::new(RefCell::new(Vec::new()));
        let configs = Rc::new(RefCell::new(Vec::new()));
        let (m, l, c) = (modules.clone(), launches.clone(), configs.clone());
        let subs = vec![
            lcm.subscribe("MODULE_STATUS", move |_: &str, s: ModuleStatus| {
                m.borrow_mut().push(s)
            })
            .unwrap(),
            lcm.subscribe("LAUNCH_STATUS", move |_: &str, s: LaunchStatus| {
                l.borrow_mut().push(s)
            })
            .unwrap(),
            lcm.subscribe("LAUNCH_CONFIG", move |_: &str, s: LaunchConfig| {
                c.borrow_mut().push(s)
            })
            .unwrap(),
        ];
        for s in &subs {
            s.set_queue_capacity(0).unwrap();
        }
        Bus {
            lcm,
            modules,
            launches,
            configs,
            _subs: subs,
        }
    }

    fn pump(&self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            self.lcm.handle_timeout(end - Instant::now()).unwrap();
        }
    }

    /// Handles messages until `done` holds (true) or `within` passes (false).
    fn wait_for(&self, within: Duration, mut done: impl FnMut(&Bus) -> bool) -> bool {
        let end = Instant::now() + within;
        loop {
            if done(self) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            self.lcm.handle_timeout(Duration::from_millis(20)).unwrap();
        }
    }

    /// Module names in the order their first status with `state` arrived.
    fn order_of(&self, state: i8) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for s in self.modules.borrow().iter() {
            if s.state == state && !out.contains(&s.name) {
                out.push(s.name.clone());
            }
        }
        out
    }

    fn latest_launch(&self) -> Option<LaunchStatus> {
        self.launches.borrow().last().cloned()
    }

    fn all_running(&self, n: usize) -> bool {
        self.latest_launch().is_some_and(|l| {
            l.state == LaunchStatus::STATE_RUNNING
                && l.processes.len() == n
                && l.processes
                    .iter()
                    .all(|p| p.state == ProcessStatus::STATE_RUNNING)
        })
    }

    fn process(&self, name: &str) -> Option<ProcessStatus> {
        self.latest_launch()?
            .processes
            .into_iter()
            .find(|p| p.name == name)
    }

    /// The last status of every module (name → state).
    fn final_states(&self) -> BTreeMap<String, i8> {
        self.modules
            .borrow()
            .iter()
            .map(|s| (s.name.clone(), s.state))
            .collect()
    }
}

const RELAY: &str = "dualarm-relay";
const TEST_MODULE: &str = "dualarm-test-module";

fn relay_config(from: &str, to: &str) -> String {
    format!("(routes: [(from: \"{from}\", to: \"{to}\")])\n")
}

/// A launch file: `processes` are RON entries, `extra` more top-level fields.
fn launch_text(name: &str, url: &str, processes: &[String], extra: &str) -> String {
    format!(
        "(\n    name: \"{name}\",\n    lcm_url: \"{url}\",\n    defaults: (ready_timeout: 10.0, stop_timeout: 3.0),\n    processes: [\n{}    ],\n{extra})\n",
        processes
            .iter()
            .map(|p| format!("        {p},\n"))
            .collect::<String>()
    )
}

fn entry(name: &str, binary: &str, config: &str, more: &str) -> String {
    format!("(name: \"{name}\", binary: \"{binary}\", config: \"{config}\"{more})")
}

/// The three relays a → b → c (PING → A1 → B1 → C1), configs in `config/`, launch in `launch/`.
fn three_relays(f: &Fixture, extra: &str) -> PathBuf {
    f.write("config/a.ron", &relay_config("PING", "A1"));
    f.write("config/b.ron", &relay_config("A1", "B1"));
    f.write("config/c.ron", &relay_config("B1", "C1"));
    // File order differs from the dependency order on purpose.
    let procs = [
        entry("c", RELAY, "../config/c.ron", ", after: [\"b\"]"),
        entry("a", RELAY, "../config/a.ron", ""),
        entry("b", RELAY, "../config/b.ron", ", after: [\"a\"]"),
    ];
    f.write(
        "launch/relays.ron",
        &launch_text("relays", &f.url, &procs, extra),
    )
}

// ---------------------------------------------------------------------------------------
// --check

#[test]
fn check_accepts_a_valid_file_and_lists_what_each_module_reads() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    let (code, out, err) = f.check(&launch);
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(
        out.contains("valid: 3 processes, start order a → b → c"),
        "{out}"
    );
    assert!(out.contains("reads ../config/c.ron"), "{out}");
    assert!(!f.path("runs").exists(), "--check creates no run folder");
}

#[test]
fn check_names_file_line_and_key_of_each_launch_file_error() {
    let _s = serial();
    let f = Fixture::new();
    f.write("c.ron", &relay_config("A", "B"));
    let ok = |name: &str| entry(name, RELAY, "c.ron", "");
    let cases: Vec<(&str, String, &str, &str)> = vec![
        (
            "unknown key",
            launch_text(
                "t",
                &f.url,
                &[ok("a"), entry("b", RELAY, "c.ron", ", aftr: [\"a\"]")],
                "",
            ),
            ":7:",
            "aftr",
        ),
        (
            "unknown after",
            launch_text(
                "t",
                &f.url,
                &[ok("a"), entry("b", RELAY, "c.ron", ", after: [\"x\"]")],
                "",
            ),
            ":7:",
            "key `processes[1].after[0]`: unknown process `x`",
        ),
        (
            "cycle",
            launch_text(
                "t",
                &f.url,
                &[
                    entry("a", RELAY, "c.ron", ", after: [\"b\"]"),
                    entry("b", RELAY, "c.ron", ", after: [\"a\"]"),
                ],
                "",
            ),
            ":6:",
            "dependency cycle: a → b → a",
        ),
        (
            "missing binary",
            launch_text(
                "t",
                &f.url,
                &[ok("a"), entry("b", "dualarm-no-such-module", "c.ron", "")],
                "",
            ),
            ":7:",
            "key `processes[1].binary`: `dualarm-no-such-module`: not found",
        ),
        (
            "hardware with restart",
            launch_text(
                "t",
                &f.url,
                &[
                    ok("a"),
                    entry(
                        "arm",
                        RELAY,
                        "c.ron",
                        ", hardware: true, restart: OnFailure(max: 2)",
                    ),
                ],
                "",
            ),
            ":7:",
            "key `processes[1].restart`: process `arm` is hardware: restart must be Never",
        ),
        (
            "missing config",
            launch_text("t", &f.url, &[entry("a", RELAY, "nope.ron", "")], ""),
            ":6:",
            "key `processes[0].config`: `nope.ron`: no such file",
        ),
        (
            "non-positive timeout",
            launch_text(
                "t",
                &f.url,
                &[entry("a", RELAY, "c.ron", ", stop_timeout: 0")],
                "",
            ),
            ":6:",
            "key `processes[0].stop_timeout`: must be in (0, 3600] s, got 0.0",
        ),
    ];
    for (what, text, line, message) in cases {
        let launch = f.write("bad.ron", &text);
        let (code, out, err) = f.check(&launch);
        assert_eq!(code, 2, "{what}: {out}\n{err}");
        let at = format!("{}{line}", launch.display());
        assert!(
            err.contains(&at) && err.contains(message),
            "{what}: want {at:?} and {message:?} in:\n{err}\n{text}"
        );
    }
}

#[test]
fn check_refuses_every_bad_duration_and_url_with_a_located_error_and_no_panic() {
    let _s = serial();
    let f = Fixture::new();
    f.write("c.ron", &relay_config("A", "B"));
    // (what is replaced in launch_text's output, by what, the key and line it is reported at)
    let fields = [
        (
            "ready_timeout: 10.0",
            "ready_timeout: V",
            "defaults.ready_timeout",
            4,
        ),
        (
            "stop_timeout: 3.0",
            "stop_timeout: V",
            "defaults.stop_timeout",
            4,
        ),
        (
            "\"c.ron\")",
            "\"c.ron\", ready_timeout: V)",
            "processes[0].ready_timeout",
            6,
        ),
        (
            "\"c.ron\")",
            "\"c.ron\", stop_timeout: V)",
            "processes[0].stop_timeout",
            6,
        ),
        (
            "    ],\n)",
            "    ],\nexit_when: [Duration(V)])",
            "exit_when[0]",
            8,
        ),
        (
            "    ],\n)",
            "    ],\nexit_when: [Fault, SimTime(V)])",
            "exit_when[1]",
            8,
        ),
    ];
    let base = launch_text("t", &f.url, &[entry("a", RELAY, "c.ron", "")], "");
    for (from, to, key, line) in fields {
        assert!(base.contains(from), "{from:?} in {base}");
        for value in ["1e300", "inf", "NaN", "-1", "1e20"] {
            let launch = f.write("bad.ron", &base.replacen(from, &to.replace('V', value), 1));
            let (code, out, err) = f.check(&launch);
            assert_eq!(code, 2, "{key} = {value}: {out}\n{err}");
            assert!(!err.contains("panicked"), "{key} = {value}: {err}");
            let at = format!("{}:{line}:", launch.display());
            assert!(
                err.contains(&at) && err.contains(&format!("key `{key}`: ")),
                "{key} = {value}: want {at:?} in\n{err}"
            );
        }
    }
    // The URL: in the file at its key, on the command line naming the flag; no bus opened.
    let launch = f.write("bad.ron", &base.replace(&f.url, "garbage://%%%"));
    let (code, _, err) = f.check(&launch);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!("{}:3:", launch.display()))
            && err.contains("key `lcm_url`: invalid LCM URL \"garbage://%%%\": unknown provider"),
        "{err}"
    );
    let good = f.write("good.ron", &base);
    let out = f.dualarm(&[
        "launch",
        "--check",
        good.to_str().unwrap(),
        "--lcm-url",
        "udpm://239.255.76.67:7667?tll=0",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--lcm-url: invalid LCM URL") && err.contains("unknown option `tll`"),
        "{err}"
    );
    // A FIFO nobody writes to: an error at once (a blocking open would hang here).
    let fifo = f.path("fifo.ron");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo on a NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let (code, _, err) = f.check(&fifo);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not a regular file (a FIFO)"), "{err}");
}

#[test]
fn a_bad_module_config_fails_before_anything_starts() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    // b's config has a typo: relay's own --check-config names file, line and key.
    let bad = f.write(
        "config/b.ron",
        "(\n    routes: [(from: \"A1\", to: \"B1\")],\n    queue_capacty: 10,\n)\n",
    );
    let (code, _, err) = f.check(&launch);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("process `b`: config check failed (exit 2)"),
        "{err}"
    );
    assert!(
        err.contains(&format!("{}:3:", bad.display())) && err.contains("queue_capacty"),
        "{err}"
    );

    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    let code = l.wait(&bus, Duration::from_secs(20));
    assert_eq!(code, 2, "{}", l.output());
    let stderr = l.stderr();
    assert!(stderr.contains("queue_capacty"), "{stderr}");
    assert!(stderr.contains("nothing was started"), "{stderr}");
    bus.pump(Duration::from_millis(200));
    assert!(
        bus.modules.borrow().is_empty(),
        "no module may start: {:?}",
        bus.modules.borrow()
    );
    assert!(bus.launches.borrow().is_empty());
    assert!(
        !f.path("runs").exists(),
        "no run folder for a launch that never started"
    );
}

#[test]
fn launch_help_documents_the_format_and_the_exit_codes() {
    let f = Fixture::new();
    let out = f.dualarm(&["launch", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    for want in [
        "exit_when: [GoalReached, Duration(30.0), Fault]",
        "0    success",
        "1    a process died",
        "2    invalid launch file or module config",
        "3    time limit reached without reaching the goal",
        "4    stopped by an operator",
        "5    another stack is live on the bus",
        "130  Ctrl-C",
        "--record <FILE.lcmlog>",
        "--log-dir <DIR>",
    ] {
        assert!(text.contains(want), "{want:?} missing from --help:\n{text}");
    }
}

// ---------------------------------------------------------------------------------------
// A full run of relays

#[test]
fn relays_start_in_order_publish_status_and_config_record_and_stop_in_reverse() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "    exit_when: [Duration(1.5)],\n");
    let bus = Bus::new(&f.url);
    let pongs = Rc::new(RefCell::new(0u32));
    let p = pongs.clone();
    let _pong = bus
        .lcm
        .subscribe_raw("C1", move |_| *p.borrow_mut() += 1)
        .unwrap();
    let t0 = Instant::now();
    let mut l = f.launch(&launch, &["--record", "run.lcmlog"]);

    assert!(
        bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)),
        "never all Running\n{}",
        l.output()
    );
    let ready = t0.elapsed();
    eprintln!("launch to all Running (3 relays, incl. config checks): {ready:?}");

    // Start order: a, b, c; each dependent starts only after its dependency is Running.
    assert_eq!(bus.order_of(ModuleStatus::STATE_STARTING), ["a", "b", "c"]);
    {
        let statuses = bus.modules.borrow();
        let index = |name: &str, state: i8| {
            statuses
                .iter()
                .position(|s| s.name == name && s.state == state)
                .unwrap()
        };
        assert!(index("a", ModuleStatus::STATE_RUNNING) < index("b", ModuleStatus::STATE_STARTING));
        assert!(index("b", ModuleStatus::STATE_RUNNING) < index("c", ModuleStatus::STATE_STARTING));
    }

    // LAUNCH_STATUS: every process, its binary and pid; the pid is the module's.
    let status = bus.latest_launch().unwrap();
    assert_eq!(status.launch_name, "relays");
    assert_eq!(status.pid, l.pid());
    assert!(status.run_dir.starts_with("runs/"), "{}", status.run_dir);
    let names: Vec<&str> = status.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["c", "a", "b"], "file order");
    for p in &status.processes {
        assert_eq!(p.binary, RELAY);
        assert!(
            p.pid > 0 && p.required && p.restarts == 0 && p.exit_code == -1,
            "{p:?}"
        );
        let module_pid = bus
            .modules
            .borrow()
            .iter()
            .find(|s| s.name == p.name)
            .unwrap()
            .pid;
        assert_eq!(module_pid, p.pid);
    }

    // The graph works: PING → a → b → c → C1.
    assert!(bus.wait_for(Duration::from_secs(5), |b| {
        b.lcm.publish_raw("PING", b"x").unwrap();
        b.lcm.handle_timeout(Duration::from_millis(50)).unwrap();
        *pongs.borrow() > 0
    }));

    // LAUNCH_CONFIG: the launch text and each config, keyed relative to the launch folder.
    assert!(bus.wait_for(Duration::from_secs(3), |b| !b.configs.borrow().is_empty()));
    let config = bus.configs.borrow().last().cloned().unwrap();
    assert_eq!(
        config.launch_text,
        std::fs::read_to_string(&launch).unwrap()
    );
    assert_eq!(config.lcm_url, f.url);
    let files: BTreeMap<String, String> = config
        .files
        .iter()
        .map(|c| (c.path.clone(), c.text.clone()))
        .collect();
    assert_eq!(files.len(), 3, "{files:?}");
    for (key, from, to) in [("a", "PING", "A1"), ("b", "A1", "B1"), ("c", "B1", "C1")] {
        assert_eq!(
            files[&format!("../config/{key}.ron")],
            relay_config(from, to)
        );
    }

    let code = l.wait(&bus, Duration::from_secs(15));
    assert_eq!(code, 0, "{}", l.output());
    assert!(
        t0.elapsed() >= Duration::from_millis(1500),
        "Duration(1.5) counts from all Running"
    );

    // Stop in reverse start order, each exit 0.
    assert_eq!(bus.order_of(ModuleStatus::STATE_STOPPING), ["c", "b", "a"]);
    let last = bus.latest_launch().unwrap();
    assert_eq!(last.state, LaunchStatus::STATE_FINISHED);
    assert_eq!(last.stop_reason, "time limit of 1.5 s reached");
    for p in &last.processes {
        assert_eq!(
            (p.state, p.exit_code),
            (ProcessStatus::STATE_EXITED, 0),
            "{p:?}"
        );
    }

    // Summary and logs.
    let out = l.stdout();
    assert!(
        out.contains("== relays: success (exit 0): time limit of 1.5 s reached"),
        "{out}"
    );
    let run_dir = f.path(&last.run_dir);
    for name in ["a", "b", "c"] {
        let log = std::fs::read_to_string(run_dir.join(format!("{name}.log"))).unwrap();
        assert!(log.contains(&format!("module{{name={name}}}")), "{log}");
        assert!(
            l.stderr().contains(&format!("[{name}]")),
            "child lines are prefixed on the terminal"
        );
    }
    assert!(
        std::fs::read_to_string(run_dir.join("summary.txt"))
            .unwrap()
            .contains("== relays")
    );

    // The recording reads back and has what the bus had.
    let log_path = f.path("run.lcmlog");
    let events: Vec<lcm::Event> = lcm::read_log(&log_path).unwrap().events;
    let count = |channel: &str| events.iter().filter(|e| e.channel == channel).count();
    assert!(
        count("MODULE_STATUS") >= 9,
        "Starting/Running/Stopping/Stopped of 3"
    );
    assert!(count("LAUNCH_CONFIG") >= 1 && count("PING") >= 1 && count("C1") >= 1);
    let finished = events
        .iter()
        .filter(|e| e.channel == "LAUNCH_STATUS")
        .filter_map(|e| LaunchStatus::decode(&e.data).ok())
        .any(|s| s.state == LaunchStatus::STATE_FINISHED);
    assert!(finished, "the final LAUNCH_STATUS is in the log");
    assert!(
        out.contains(&format!("run.lcmlog: {} events", events.len())),
        "{out}"
    );

    // lcm-logplayer accepts it: replayed on another port, LAUNCH_CONFIG arrives.
    let replay_url = unique_url();
    let replay = Lcm::new(Some(&replay_url)).unwrap();
    let got = Rc::new(RefCell::new(0usize));
    let g = got.clone();
    let _sub = replay
        .subscribe("LAUNCH_CONFIG", move |_: &str, c: LaunchConfig| {
            assert_eq!(c.launch_name, "relays");
            *g.borrow_mut() += 1
        })
        .unwrap();
    let mut player = Command::new("lcm-logplayer")
        .args(["-s", "20", "-l", &replay_url])
        .arg(&log_path)
        .stdout(Stdio::null())
        .spawn()
        .expect("lcm-logplayer (liblcm-bin)");
    let end = Instant::now() + Duration::from_secs(20);
    let status = loop {
        replay.handle_timeout(Duration::from_millis(20)).unwrap();
        if let Some(s) = player.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "lcm-logplayer did not finish");
    };
    replay.handle_timeout(Duration::from_millis(100)).unwrap();
    assert!(status.success(), "lcm-logplayer: {status}");
    assert!(*got.borrow() >= 1, "LAUNCH_CONFIG replayed");
}

// ---------------------------------------------------------------------------------------
// Failures

#[test]
fn a_required_process_killed_ends_the_run_with_exit_1_naming_it() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    assert!(
        bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)),
        "{}",
        l.output()
    );
    let b = bus.process("b").unwrap();
    // SAFETY: kill(2) on a module the launcher started.
    unsafe { libc::kill(b.pid, libc::SIGKILL) };
    let code = l.wait(&bus, Duration::from_secs(15));
    assert_eq!(code, 1, "{}", l.output());
    let out = l.stdout();
    assert!(
        out.contains("required process b died (killed by SIGKILL)"),
        "{out}"
    );
    // The others were stopped in order and exited 0.
    assert_eq!(bus.order_of(ModuleStatus::STATE_STOPPING), ["c", "a"]);
    let last = bus.latest_launch().unwrap();
    for p in &last.processes {
        let want = if p.name == "b" { 128 + 9 } else { 0 };
        assert_eq!(p.exit_code, want, "{p:?}");
    }
}

#[test]
fn a_required_process_exiting_0_on_its_own_still_ends_the_run_as_a_death() {
    // Its exit 0 is judged a little later (an operator's stop it answers would win); with no
    // stop on the bus it is a death like any other.
    let _s = serial();
    let f = Fixture::new();
    f.write("config/a.ron", &relay_config("PING", "A1"));
    f.write("config/quit.ron", "(exit_after: (seconds: 0.3, code: 0))\n");
    let procs = [
        entry("a", RELAY, "../config/a.ron", ""),
        entry(
            "quit",
            TEST_MODULE,
            "../config/quit.ron",
            ", after: [\"a\"]",
        ),
    ];
    let launch = f.write("launch/l.ron", &launch_text("quits", &f.url, &procs, ""));
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    let code = l.wait(&bus, Duration::from_secs(20));
    assert_eq!(code, 1, "{}", l.output());
    let out = l.stdout();
    assert!(
        out.contains("required process quit died (exit code 0)"),
        "{out}"
    );
    assert_eq!(bus.order_of(ModuleStatus::STATE_STOPPING), ["a"]);
}

#[test]
fn on_failure_restarts_are_counted_until_the_limit() {
    let _s = serial();
    let f = Fixture::new();
    f.write("config/a.ron", &relay_config("PING", "A1"));
    f.write(
        "config/crash.ron",
        "(exit_after: (seconds: 0.3, code: 3))\n",
    );
    let procs = [
        entry("a", RELAY, "../config/a.ron", ""),
        entry(
            "crash",
            TEST_MODULE,
            "../config/crash.ron",
            ", after: [\"a\"], restart: OnFailure(max: 2)",
        ),
    ];
    let launch = f.write("launch/l.ron", &launch_text("restarts", &f.url, &procs, ""));
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    let code = l.wait(&bus, Duration::from_secs(20));
    assert_eq!(code, 1, "{}", l.output());
    let restarts: Vec<i32> = bus
        .launches
        .borrow()
        .iter()
        .filter_map(|s| {
            s.processes
                .iter()
                .find(|p| p.name == "crash")
                .map(|p| p.restarts)
        })
        .collect();
    assert!(restarts.contains(&1), "{restarts:?}");
    assert_eq!(restarts.last(), Some(&2));
    let running = bus
        .modules
        .borrow()
        .iter()
        .filter(|s| s.name == "crash" && s.state == ModuleStatus::STATE_RUNNING)
        .map(|s| s.pid)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    assert_eq!(running, 3, "three instances ran");
    let out = l.stdout();
    assert!(
        out.contains("required process crash died (exit code 3)"),
        "{out}"
    );
    let row = out
        .lines()
        .find(|r| r.trim_start().starts_with("crash"))
        .unwrap();
    assert!(row.contains("Failed") && row.contains("  3  "), "{row}");
    assert!(
        row.split_whitespace().nth(3) == Some("2"),
        "restarts column: {row}"
    );
}

#[test]
fn a_process_that_does_not_stop_is_killed_after_its_stop_timeout() {
    let _s = serial();
    let f = Fixture::new();
    f.write("hang.ron", "(hang_in_stop: true)\n");
    f.write("a.ron", &relay_config("PING", "A1"));
    // Ignores SIGTERM (and so does the sleep it becomes).
    f.script("stubborn.sh", "trap '' TERM\nexec sleep 60");
    let procs = [
        entry("a", RELAY, "a.ron", ""),
        entry("hang", TEST_MODULE, "hang.ron", ", stop_timeout: 0.5"),
        "(name: \"stubborn\", binary: \"./stubborn.sh\", module: false, stop_timeout: 0.5)"
            .to_string(),
    ];
    let launch = f.write(
        "l.ron",
        &launch_text("hang", &f.url, &procs, "    exit_when: [Duration(0.3)],\n"),
    );
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    assert!(bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)));
    let stop_began = Instant::now();
    let code = l.wait(&bus, Duration::from_secs(15));
    assert!(
        stop_began.elapsed() >= Duration::from_millis(1000),
        "two stop_timeouts of 0.5 s passed"
    );
    assert_eq!(
        code,
        1,
        "a run that could not stop cleanly fails\n{}",
        l.output()
    );
    let (stopping_at, stopped_at) = {
        // hang published Stopping and never Stopped; a was stopped after it.
        let statuses = bus.modules.borrow();
        let hang_stopping = statuses
            .iter()
            .position(|s| s.name == "hang" && s.state == ModuleStatus::STATE_STOPPING)
            .expect("hang got the stop signal");
        assert!(
            !statuses
                .iter()
                .any(|s| s.name == "hang" && s.state == ModuleStatus::STATE_STOPPED)
        );
        let a_stopping = statuses
            .iter()
            .position(|s| s.name == "a" && s.state == ModuleStatus::STATE_STOPPING)
            .unwrap();
        (hang_stopping, a_stopping)
    };
    assert!(stopping_at < stopped_at, "reverse order: hang, then a");
    let hang = bus.process("hang").unwrap();
    assert_eq!(hang.exit_code, 128 + libc::SIGKILL);
    assert!(
        hang.last_error
            .contains("killed by SIGKILL: still running 0.5 s after SIGTERM"),
        "{hang:?}"
    );
    let stubborn = bus.process("stubborn").unwrap();
    assert_eq!(stubborn.exit_code, 128 + libc::SIGKILL, "{stubborn:?}");
    assert_eq!(bus.process("a").unwrap().exit_code, 0);
    let out = l.stdout();
    assert!(
        out.contains("did not stop cleanly: hang, stubborn"),
        "{out}"
    );
    let row = out
        .lines()
        .find(|r| r.trim_start().starts_with("hang"))
        .unwrap();
    assert!(row.contains("Killed") && row.contains("137"), "{row}");
    assert!(
        l.stderr()
            .contains("still running 0.5 s after the stop signal: SIGKILL")
    );
}

#[test]
fn a_plain_program_that_fails_is_reported_and_left_when_not_required() {
    let _s = serial();
    let f = Fixture::new();
    f.script(
        "fail.sh",
        "echo \"args $* url $LCM_DEFAULT_URL mode $DUALARM_MODE foo $FOO\"\n\
         echo about to fail; echo oops >&2; exit 3",
    );
    f.write("a.ron", &relay_config("PING", "A1"));
    let procs = [
        entry("a", RELAY, "a.ron", ""),
        "(name: \"script\", binary: \"./fail.sh\", module: false, required: false, \
         after: [\"a\"], args: [\"x\", \"y\"], env: {\"FOO\": \"bar\"})"
            .to_string(),
    ];
    let launch = f.write(
        "l.ron",
        &launch_text("plain", &f.url, &procs, "    exit_when: [Duration(1.0)],\n"),
    );
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &["--mode", "realtime"]);
    let code = l.wait(&bus, Duration::from_secs(15));
    assert_eq!(
        code,
        0,
        "a non-required failure does not fail the run\n{}",
        l.output()
    );
    // A plain program gets its args and env and the launcher's URL and mode, no contract flags.
    let want = format!("[script] args x y url {} mode realtime foo bar", f.url);
    assert!(l.stdout().contains(&want), "{}", l.stdout());
    assert!(
        l.stderr().contains("mode=\"realtime\""),
        "the relay got --mode realtime"
    );
    let script = bus.process("script").unwrap();
    assert_eq!(
        (script.state, script.exit_code),
        (ProcessStatus::STATE_FAILED, 3)
    );
    assert_eq!(bus.process("a").unwrap().exit_code, 0);
    let out = l.stdout();
    assert!(out.contains("[script] about to fail"), "{out}");
    assert!(l.stderr().contains("[script] oops"));
    assert!(
        l.stderr()
            .contains("script (not required) exited (exit code 3)")
    );
}

#[test]
fn a_module_not_ready_in_time_stops_the_run() {
    let _s = serial();
    let f = Fixture::new();
    // A "module" that passes --check-config but never publishes MODULE_STATUS.
    f.script(
        "silent.sh",
        "case \" $* \" in *\" --check-config \"*) exit 0;; esac\nexec sleep 30",
    );
    f.write("a.ron", &relay_config("PING", "A1"));
    f.write("s.ron", "()");
    let procs = [
        entry("a", RELAY, "a.ron", ""),
        entry("silent", "./silent.sh", "s.ron", ", ready_timeout: 0.5"),
    ];
    let launch = f.write("l.ron", &launch_text("notready", &f.url, &procs, ""));
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    let code = l.wait(&bus, Duration::from_secs(15));
    assert_eq!(code, 1, "{}", l.output());
    let out = l.stdout();
    assert!(
        out.contains("silent was not Running within its ready_timeout of 0.5 s"),
        "{out}"
    );
    // sleep ignores nothing: SIGTERM to its group ends it.
    let silent = bus.process("silent").unwrap();
    assert_eq!(silent.exit_code, 128 + libc::SIGTERM, "{silent:?}");
}

// ---------------------------------------------------------------------------------------
// Exit conditions with a fake planner

fn fake_run(f: &Fixture, test_config: &str, exit_when: &str) -> (Launcher, Bus, i32) {
    f.write("fake.ron", test_config);
    let procs = [entry("fake", TEST_MODULE, "fake.ron", "")];
    let launch = f.write(
        "l.ron",
        &launch_text(
            "fake",
            &f.url,
            &procs,
            &format!("    exit_when: {exit_when},\n"),
        ),
    );
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &["--record", "fake.lcmlog"]);
    let code = l.wait(&bus, Duration::from_secs(20));
    (l, bus, code)
}

#[test]
fn goal_reached_ends_the_run_with_its_time_and_the_run_statistics() {
    let _s = serial();
    let f = Fixture::new();
    // The repository's dumbo description: 20 °/s on every joint.
    let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robots/dumbo.ron");
    f.write("robots/dumbo.ron", &std::fs::read_to_string(robot).unwrap());
    let (l, bus, code) = fake_run(
        &f,
        "(planner: (rate: 200.0, dt: 0.01, goal_at: 0.5), robot: \"robots/dumbo.ron\",\n \
         arms: (names: [\"left_arm\", \"right_arm\"], rate: 200.0, \
         speeds: [0.1, 0.7, 0.2, 0.0, 0.0, 0.0, 0.0], skip_every: 7, retry_every: 5))\n",
        "[GoalReached, Duration(20.0), Fault]",
    );
    assert_eq!(code, 0, "{}", l.output());
    let out = l.stdout();
    for want in [
        "== fake: success (exit 0): goal reached at t = 0.500 s",
        "goal             reached at t = 0.500 s (planner time)",
        "bound margin     smallest 0.3000 (normalised), 3.000e-2 m",
        "agent–agent 0.2000 m, agent–obstacle 0.0500 m",
        "largest 0.7000 rad/s (left_arm joint 2), 201 % of its limit 0.3491 rad/s (OVER THE LIMIT)",
    ] {
        assert!(out.contains(want), "missing {want:?}:\n{out}");
    }
    // Gaps and retries in the summary agree with the log, recounted here independently.
    let mut missing = BTreeMap::<String, i64>::new();
    let mut last = BTreeMap::<String, i64>::new();
    let mut retries = 0;
    for e in lcm::read_log(f.path("fake.lcmlog")).unwrap().events {
        if let Ok(s) = ArmStatus::decode(&e.data) {
            if s.flags & ArmStatus::FLAG_RETRY != 0 {
                retries += 1;
            }
            if let Some(prev) = last.insert(e.channel.clone(), s.seq)
                && s.seq > prev + 1
            {
                *missing.entry(e.channel.clone()).or_default() += s.seq - prev - 1;
            }
        }
        if e.channel == "PLANNER_STATUS" {
            assert!(PlannerStatus::decode(&e.data).is_ok());
        }
    }
    let (left, right) = (missing["LEFT_ARM_STATUS"], missing["RIGHT_ARM_STATUS"]);
    let config = bus.configs.borrow().last().cloned().unwrap();
    let keys: Vec<&str> = config.files.iter().map(|c| c.path.as_str()).collect();
    assert_eq!(keys, ["fake.ron", "robots/dumbo.ron"]);
    assert!(left > 0 && retries > 0, "the fake arm skips and retries");
    assert!(
        out.contains(&format!(
            "{} missing seqs (recorder; channels with seq: 3): LEFT_ARM_STATUS {left}, RIGHT_ARM_STATUS {right}",
            left + right
        )),
        "{out}"
    );
    assert!(
        out.contains(&format!("lockstep retries {retries}")),
        "{out}"
    );
}

/// `dualarm status --watch` until its output has `want` (at most `within`), then killed.
fn watch_until(f: &Fixture, want: &str, within: Duration) -> String {
    use std::io::Read;
    let mut child = Command::new(dualarm())
        .args(["status", "--watch", "--lcm-url", &f.url])
        .env_remove("RUST_LOG")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = stdout.read(&mut buf) {
            if n == 0 || tx.send(buf[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    let end = Instant::now() + within;
    let mut text = String::new();
    while !text.contains(want) && Instant::now() < end {
        if let Ok(bytes) = rx.recv_timeout(Duration::from_millis(100)) {
            text.push_str(&String::from_utf8_lossy(&bytes));
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = reader.join();
    text
}

#[test]
fn status_watch_shows_the_planner_and_record_channels_keeps_only_those() {
    let _s = serial();
    let f = Fixture::new();
    f.write(
        "fake.ron",
        "(planner: (rate: 100.0, dt: 0.01, goal_at: 3.0),\n \
         arms: (names: [\"left_arm\", \"right_arm\"], rate: 100.0, \
         speeds: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))\n",
    );
    let procs = [entry("fake", TEST_MODULE, "fake.ron", "")];
    let launch = f.write(
        "l.ron",
        &launch_text(
            "fake",
            &f.url,
            &procs,
            "    exit_when: [GoalReached, Fault],\n",
        ),
    );
    // An invalid regex is a usage error naming the flag; --channels needs --record.
    let out = f.dualarm(&[
        "launch",
        "l.ron",
        "--record",
        "x.lcmlog",
        "--channels",
        "EE_(STATE",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--channels <REGEX>"), "{err}");
    let out = f.dualarm(&["launch", "l.ron", "--channels", "EE_STATE"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--record"));

    let bus = Bus::new(&f.url);
    let mut l = f.launch(
        &launch,
        &[
            "--record",
            "fake.lcmlog",
            "--channels",
            "PLANNER_STATUS|LEFT_ARM_.*",
        ],
    );
    let text = watch_until(&f, "planner: Running", Duration::from_secs(10));
    let line = text
        .lines()
        .find(|l| l.starts_with("planner: Running run 0, t "))
        .unwrap_or_else(|| panic!("no planner line:\n{text}\n{}", l.output()));
    // The fake planner: goal distances d and d/2, e = (0.001, -0.002), margin 0.5 - 0.2 t/3.
    assert!(line.contains(" s | goal distance 0."), "{line}");
    assert!(
        line.contains("| formation error 2.000e-3 m | margin 0."),
        "{line}"
    );
    assert_eq!(l.wait(&bus, Duration::from_secs(20)), 0, "{}", l.output());
    assert!(
        l.stderr().contains(
            "recording the channels matching `PLANNER_STATUS|LEFT_ARM_.*` (and LAUNCH_CONFIG, \
             LAUNCH_STATUS, MODULE_STATUS, STACK_CONTROL)"
        ),
        "{}",
        l.stderr()
    );
    // A receive buffer capped by net.core.rmem_max is noted once (in the summary), not twice.
    let all = format!("{}{}", l.stdout(), l.stderr());
    assert!(
        all.matches("the kernel caps socket receive buffers")
            .count()
            <= 1,
        "{all}"
    );
    let channels: std::collections::BTreeSet<String> = lcm::read_log(f.path("fake.lcmlog"))
        .unwrap()
        .events
        .into_iter()
        .map(|e| e.channel)
        .collect();
    let channels: Vec<&str> = channels.iter().map(String::as_str).collect();
    assert_eq!(
        channels,
        [
            "LAUNCH_CONFIG",
            "LAUNCH_STATUS",
            "LEFT_ARM_STATUS",
            "MODULE_STATUS",
            "PLANNER_STATUS"
        ],
        "RIGHT_ARM_STATUS is not recorded"
    );
    // The run is over: nothing runs on the bus, status says so with exit 1.
    let out = f.dualarm(&["status", "--lcm-url", &f.url]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("nothing runs"), "{text}");
}

#[test]
fn a_time_limit_without_the_goal_exits_3_and_faults_exit_1() {
    let _s = serial();
    let f = Fixture::new();
    let (l, _, code) = fake_run(
        &f,
        "(planner: (rate: 100.0, dt: 0.01))\n",
        "[GoalReached, Duration(0.5)]",
    );
    assert_eq!(code, 3, "{}", l.output());
    assert!(
        l.stdout().contains("goal not reached within 0.5 s"),
        "{}",
        l.stdout()
    );
    drop(l);

    let f = Fixture::new();
    let (l, _, code) = fake_run(
        &f,
        "(planner: (rate: 100.0, dt: 0.01, fault_at: 0.2))\n",
        "[GoalReached, Fault]",
    );
    assert_eq!(code, 1, "{}", l.output());
    assert!(
        l.stdout()
            .contains("planner (PLANNER_STATUS) faulted: fake fault"),
        "{}",
        l.stdout()
    );
    drop(l);

    let f = Fixture::new();
    let (l, bus, code) = fake_run(&f, "(fault_after: 0.2)\n", "[Fault]");
    assert_eq!(code, 1, "{}", l.output());
    assert!(
        l.stdout().contains("fake faulted: scripted fault"),
        "{}",
        l.stdout()
    );
    // Faulted but alive: the launcher stopped it, and it exited 0.
    assert_eq!(bus.process("fake").unwrap().exit_code, 0);
    drop(l);

    let f = Fixture::new();
    let (l, _, code) = fake_run(&f, "(planner: (rate: 100.0, dt: 0.05))\n", "[SimTime(0.5)]");
    assert_eq!(code, 0, "{}", l.output());
    assert!(
        l.stdout()
            .contains("time limit of 0.5 s of planner time reached")
    );
}

// ---------------------------------------------------------------------------------------
// Operator commands and signals

#[test]
fn operator_status_hold_resume_reset_and_stop_with_a_reason() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    assert!(
        bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)),
        "{}",
        l.output()
    );
    let url = f.url.as_str();

    let out = f.dualarm(&["status", "--lcm-url", url]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("launch relays"), "{text}");
    for name in ["a", "b", "c"] {
        let row = text
            .lines()
            .find(|r| r.starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("no row for {name}:\n{text}"));
        assert_eq!(
            row.matches("Running").count(),
            2,
            "process and module: {row}"
        );
    }

    let out = f.dualarm(&["hold", "--lcm-url", url, "--reason", "look"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("held: a, b, c"), "{text}");
    let out = f.dualarm(&["resume", "--lcm-url", url]);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("not held: a, b, c"),
        "{out:?}"
    );

    let out = f.dualarm(&["reset", "--lcm-url", url, "--reason", "again"]);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("modules on the bus: a, b, c"),
        "{out:?}"
    );

    let out = f.dualarm(&["stop", "--lcm-url", url, "--reason", "operator test X"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("finished: stopped by operator: operator test X (dualarm stop (pid"),
        "{text}"
    );
    let code = l.wait(&bus, Duration::from_secs(15));
    assert_eq!(code, 4, "{}", l.output());
    assert!(
        l.stdout()
            .contains("stop reason      stopped by operator: operator test X"),
        "{}",
        l.stdout()
    );
    // Every module stopped by itself (STACK_CONTROL) and exited 0.
    let last = bus.latest_launch().unwrap();
    for p in &last.processes {
        assert_eq!(
            (p.state, p.exit_code),
            (ProcessStatus::STATE_EXITED, 0),
            "{p:?}"
        );
    }
    for (name, state) in bus.final_states() {
        assert_eq!(state, ModuleStatus::STATE_STOPPED, "{name}");
    }
    assert!(
        !l.stderr().contains("SIGTERM"),
        "no stop signal was needed:\n{}",
        l.stderr()
    );
}

#[test]
fn a_targeted_stop_ends_that_module_only() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    assert!(bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)));
    let out = f.dualarm(&["stop", "--lcm-url", &f.url, "--target", "c"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("c: Exited (exit 0); launch relays goes on"),
        "{text}"
    );
    let a = bus.process("a").unwrap();
    assert_eq!(a.state, ProcessStatus::STATE_RUNNING);
    l.signal(libc::SIGTERM);
    assert_eq!(l.wait(&bus, Duration::from_secs(15)), 128 + libc::SIGTERM);
}

#[test]
fn a_stop_goes_out_before_its_arguments_are_judged() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    let url = f.url.clone();
    let cases: [(&[&str], &str); 7] = [
        (
            &["--timeout", "abc"],
            "--timeout: `abc` is not a number of seconds",
        ),
        (
            &["--timeout", "1e300"],
            "--timeout: must be in (0, 3600] s, got 1e300",
        ),
        (
            &["--timeout", "nan"],
            "--timeout: must be in (0, 3600] s, got NaN",
        ),
        (
            &["--timeout", "inf"],
            "--timeout: must be in (0, 3600] s, got inf",
        ),
        (
            &["--timeout", "-1"],
            "--timeout: must be in (0, 3600] s, got -1.0",
        ),
        // Not even the parser's: the stop still goes out first.
        (&["--tiemout", "5"], "unexpected argument '--tiemout'"),
        // A stack id that does not read: the stop goes to every stack.
        (
            &["--stack-id", "abc"],
            "invalid value 'abc' for '--stack-id <ID>'",
        ),
    ];
    for (k, (extra, problem)) in cases.iter().enumerate() {
        let bus = Bus::new(&url);
        let mut l = f.launch(&launch, &[]);
        assert!(
            bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)),
            "{}",
            l.output()
        );
        if k == 0 {
            // An unusable URL is the one thing that prevents the stop, and it says so.
            let out = f.dualarm(&["stop", "--lcm-url", "garbage://%%%", "--timeout", "abc"]);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{err}");
            assert!(
                err.contains("--lcm-url: invalid LCM URL") && err.contains("no stop was sent"),
                "{err}"
            );
            assert!(!String::from_utf8_lossy(&out.stdout).contains("sent STACK_CONTROL"));
            bus.pump(Duration::from_millis(1500));
            assert!(
                l.child.try_wait().unwrap().is_none() && bus.all_running(3),
                "nothing was sent, the run goes on:\n{}",
                l.output()
            );
        }
        let mut args = vec!["stop", "--lcm-url", url.as_str()];
        args.extend_from_slice(extra);
        let out = f.dualarm(&args);
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {stdout}\n{stderr}");
        assert!(
            stdout.contains("sent STACK_CONTROL stop to every module"),
            "{extra:?}: {stdout}\n{stderr}"
        );
        assert!(stderr.contains(problem), "{extra:?}: {stderr}");
        assert_eq!(
            l.wait(&bus, Duration::from_secs(15)),
            4,
            "{extra:?}: {}",
            l.output()
        );
    }
}

#[test]
fn ctrl_c_stops_every_process_in_reverse_order() {
    let _s = serial();
    let f = Fixture::new();
    let launch = three_relays(&f, "");
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&launch, &[]);
    assert!(bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)));
    l.signal(libc::SIGINT);
    let code = l.wait(&bus, Duration::from_secs(15));
    assert_eq!(code, 130, "{}", l.output());
    assert_eq!(bus.order_of(ModuleStatus::STATE_STOPPING), ["c", "b", "a"]);
    for (name, state) in bus.final_states() {
        assert_eq!(state, ModuleStatus::STATE_STOPPED, "{name}");
    }
    assert!(
        l.stdout().contains("the launcher got SIGINT"),
        "{}",
        l.stdout()
    );
}

#[test]
fn status_and_stop_without_a_launcher_list_the_modules_on_the_bus() {
    let _s = serial();
    let f = Fixture::new();
    let config = f.write("r.ron", &relay_config("PING", "A1"));
    let relay = Path::new(dualarm()).with_file_name(RELAY);
    let mut child = Command::new(relay)
        .arg("--config")
        .arg(&config)
        .args(["--lcm-url", &f.url, "--name", "lonely"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    struct Kill<'a>(&'a mut Child);
    impl Drop for Kill<'_> {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let guard = Kill(&mut child);
    let bus = Bus::new(&f.url);
    assert!(bus.wait_for(Duration::from_secs(10), |b| {
        b.modules
            .borrow()
            .iter()
            .any(|s| s.state == ModuleStatus::STATE_RUNNING)
    }));
    let out = f.dualarm(&["status", "--lcm-url", &f.url]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("no launcher seen"), "{text}");
    let row = text
        .lines()
        .find(|l| l.starts_with("lonely"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(row.contains("Running"), "{row}");

    let out = f.dualarm(&["stop", "--lcm-url", &f.url, "--reason", "bye"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("no launcher seen; modules: lonely Stopped"),
        "{text}"
    );
    let end = Instant::now() + Duration::from_secs(5);
    let code = loop {
        if let Some(s) = guard.0.try_wait().unwrap() {
            break s.code();
        }
        assert!(Instant::now() < end, "the relay did not stop");
        bus.pump(Duration::from_millis(20));
    };
    assert_eq!(code, Some(0));
}

// ---------------------------------------------------------------------------------------
// One bus, one stack

/// `dualarm launch FILE` in the background, output to `NAME.stdout`/`NAME.stderr`, the bus
/// handled until it exits (at most `within`): (exit code, stdout, stderr).
fn launch_to_end(
    f: &Fixture,
    launch: &Path,
    name: &str,
    bus: &Bus,
    within: Duration,
) -> (i32, String, String) {
    let (stdout, stderr) = (
        f.path(&format!("{name}.stdout")),
        f.path(&format!("{name}.stderr")),
    );
    let mut child = Command::new(dualarm())
        .arg("launch")
        .arg(launch)
        .args(["--log-dir", "runs"])
        .current_dir(f.dir.path())
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(File::create(&stdout).unwrap())
        .stderr(File::create(&stderr).unwrap())
        .spawn()
        .unwrap();
    let end = Instant::now() + within;
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.code().expect("the launcher exits, it is not killed");
        }
        if Instant::now() >= end {
            let _ = child.kill();
            panic!("{name} did not exit within {within:?}");
        }
        bus.pump(Duration::from_millis(20));
    };
    bus.pump(Duration::from_millis(200));
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
    (code, read(&stdout), read(&stderr))
}

/// A second launch file of two relays (x → y) on `url` (and `extra`); it would end by itself
/// after 5 s if it ran.
fn second_launch(f: &Fixture, url: &str, extra: &str) -> PathBuf {
    f.write("config/x.ron", &relay_config("PING2", "X1"));
    f.write("config/y.ron", &relay_config("X1", "Y1"));
    let procs = [
        entry("x", RELAY, "../config/x.ron", ""),
        entry("y", RELAY, "../config/y.ron", ", after: [\"x\"]"),
    ];
    f.write(
        "launch/second.ron",
        &launch_text(
            "second",
            url,
            &procs,
            &format!("    exit_when: [Duration(5.0)],\n{extra}"),
        ),
    )
}

/// Nothing of the launch `second` reached the bus, and it made no run folder.
fn assert_second_started_nothing(f: &Fixture, bus: &Bus, stdout: &str) {
    assert!(!stdout.contains("[dualarm] second:"), "{stdout}");
    assert!(
        bus.modules
            .borrow()
            .iter()
            .all(|m| m.name != "x" && m.name != "y"),
        "a module of the refused launch ran"
    );
    assert!(
        bus.launches
            .borrow()
            .iter()
            .all(|l| l.launch_name != "second"),
        "the refused launcher published its status"
    );
    let runs: Vec<String> = std::fs::read_dir(f.path("runs"))
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with("-second"))
        .collect();
    assert!(
        runs.is_empty(),
        "run folders of the refused launch: {runs:?}"
    );
}

#[test]
fn a_second_stack_on_a_live_bus_is_refused_naming_the_first() {
    let _s = serial();
    let f = Fixture::new();
    let first = three_relays(&f, "");
    let bus = Bus::new(&f.url);
    let mut l = f.launch(&first, &[]);
    assert!(
        bus.wait_for(Duration::from_secs(15), |b| b.all_running(3)),
        "{}",
        l.output()
    );
    let host = bus.latest_launch().unwrap().host;
    let first_stack = bus.latest_launch().unwrap().stack_id;
    // The same URL, then only a routed channel on it: both refused, nothing started.
    let other_url = unique_url();
    for (case, url, extra) in [
        ("same URL", f.url.clone(), String::new()),
        (
            "a routed URL",
            other_url.clone(),
            format!("    lcm_routes: {{\"A1\": \"{}\"}},\n", f.url),
        ),
    ] {
        let second = second_launch(&f, &url, &extra);
        let (code, stdout, stderr) =
            launch_to_end(&f, &second, "second", &bus, Duration::from_secs(30));
        assert_eq!(code, 5, "{case}: {stdout}\n{stderr}");
        let named = format!(
            "another stack is live on the bus: stack {first_stack}: launch relays ({}) on host \
             {host}, launcher pid {}; heard on {}",
            first.display(),
            l.pid(),
            f.url
        );
        assert!(stderr.contains(&named), "{case}: {stderr}\nwanted: {named}");
        assert!(
            stderr.contains(&format!("dualarm stop --stack-id {first_stack}")),
            "{case}: {stderr}"
        );
        assert_second_started_nothing(&f, &bus, &stdout);
    }
    // The first stack went on undisturbed.
    assert!(l.child.try_wait().unwrap().is_none(), "{}", l.output());
    bus.pump(Duration::from_millis(1200));
    assert!(bus.all_running(3), "{}", l.output());
    // `--check` does not listen: the same file is valid, whoever is on the bus.
    let (code, out, err) = f.check(&second_launch(&f, &f.url, ""));
    assert_eq!(code, 0, "{out}\n{err}");
    l.signal(libc::SIGTERM);
    assert_eq!(l.wait(&bus, Duration::from_secs(15)), 128 + libc::SIGTERM);
    // Once the first stack ended, the bus is free.
    let second = second_launch(&f, &f.url, "");
    let (code, stdout, stderr) =
        launch_to_end(&f, &second, "second-after", &bus, Duration::from_secs(30));
    assert_eq!(code, 0, "{stdout}\n{stderr}");
}

/// A relay started by hand (no launcher, no --stack-id: a stack of its own) on the fixture's
/// URL, once it runs: the child and its Running status.
fn standalone_relay(f: &Fixture, bus: &Bus, name: &str) -> (Child, ModuleStatus) {
    f.write(
        &format!("config/{name}.ron"),
        &relay_config("PING", &format!("{name}-out")),
    );
    let child = Command::new(Path::new(dualarm()).with_file_name(RELAY))
        .args([
            "--config",
            &format!("config/{name}.ron"),
            "--lcm-url",
            &f.url,
        ])
        .args(["--name", name, "--mode", "lockstep"])
        .current_dir(f.dir.path())
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let running = |b: &Bus| {
        b.modules
            .borrow()
            .iter()
            .rfind(|m| m.name == name && m.state == ModuleStatus::STATE_RUNNING)
            .cloned()
    };
    assert!(
        bus.wait_for(Duration::from_secs(10), |b| running(b).is_some()),
        "the standalone relay {name} runs"
    );
    (child, running(bus).unwrap())
}

#[test]
fn hold_without_a_stack_id_needs_exactly_one_stack_on_the_bus() {
    let _s = serial();
    let f = Fixture::new();
    let url = f.url.clone();
    // Nobody there: nothing to command.
    let out = f.dualarm(&["hold", "--lcm-url", &url]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("hold: no stack heard on {url}")) && err.contains("nothing was sent"),
        "{err}"
    );
    // Two stacks (two relays started by hand, each its own): which one is meant?
    let bus = Bus::new(&url);
    let (mut p, p_status) = standalone_relay(&f, &bus, "p");
    let (mut q, q_status) = standalone_relay(&f, &bus, "q");
    let out = f.dualarm(&["hold", "--lcm-url", &url]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for s in [&p_status, &q_status] {
        assert!(
            err.contains(&format!(
                "a stack on the bus: stack {}: no launcher heard; modules {} (pid {}",
                s.stack_id, s.name, s.pid
            )),
            "{err}"
        );
    }
    assert!(
        err.contains("2 stacks on") && err.contains("--stack-id ID"),
        "{err}"
    );
    bus.pump(Duration::from_millis(1200));
    assert!(
        bus.modules.borrow().iter().all(|m| !m.held),
        "nothing was sent: no module held"
    );
    // With its stack id, one of them.
    let q_id = q_status.stack_id.to_string();
    let out = f.dualarm(&["hold", "--lcm-url", &url, "--stack-id", &q_id]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains("held: q") && !text.contains(" p"), "{text}");
    // One stack left: hold finds it by itself.
    let _ = q.kill();
    let _ = q.wait();
    bus.pump(Duration::from_millis(3500));
    let out = f.dualarm(&["hold", "--lcm-url", &url]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(
        text.contains(&format!(
            "hold: the one stack on the bus: stack {}",
            p_status.stack_id
        )) && text.contains("held: p"),
        "{text}"
    );
    let _ = p.kill();
    let _ = p.wait();
}

#[test]
fn modules_without_a_launcher_are_a_live_stack_too() {
    let _s = serial();
    let f = Fixture::new();
    let bus = Bus::new(&f.url);
    let (mut lonely, status) = standalone_relay(&f, &bus, "lonely");
    let second = second_launch(&f, &f.url, "");
    let (code, stdout, stderr) =
        launch_to_end(&f, &second, "second", &bus, Duration::from_secs(30));
    let _ = lonely.kill();
    let _ = lonely.wait();
    assert_eq!(code, 5, "{stdout}\n{stderr}");
    let named = format!(
        "stack {}: no launcher heard; modules lonely (pid {} on host {})",
        status.stack_id,
        lonely.id(),
        status.host
    );
    assert!(stderr.contains(&named), "{stderr}\nwanted: {named}");
    assert_second_started_nothing(&f, &bus, &stdout);
}
