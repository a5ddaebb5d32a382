//! The debugging tools on real runs: `dualarm spy --check` against a running stack, `plot`,
//! `replay` and `export` on a lockstep log of `launch/exp1.ron` recorded by
//! `dualarm launch --record` (the whole multi-process stack over `udpm://`).
//!
//! The recording is made once per test run (nextest runs every test in its own process: a
//! file lock and `NEXTEST_RUN_ID` share it) and is only ever read. Tests that start the stack
//! run one at a time (`.config/nextest.toml`, group `launch`); every child runs in its own
//! process group and is killed if the test fails.

use std::fs::File;
use std::io::{BufRead as _, BufReader};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU16, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use lcm::{EventLog, Lcm, Message};
use lcmtypes::dualarm::{
    ArmCommand, EeArmState, EeState, LaunchConfig, ModuleStatus, PlannerStatus, StackControl,
};

// ---------------------------------------------------------------------------------------
// Harness

fn dualarm() -> &'static str {
    env!("CARGO_BIN_EXE_dualarm")
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn unique_url() -> String {
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let port =
        36000 + (std::process::id() % 1000) as u16 * 4 + NEXT.fetch_add(1, Ordering::Relaxed) % 4;
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

/// The module binaries beside `dualarm` (where the launcher looks). A workspace build has
/// them; `cargo test -p dualarm-cli` alone does not build other packages' binaries.
fn ensure_modules() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let packages = [
            ("dualarm-kinematics", "dualarm-kinematics"),
            ("dualarm-planner", "dualarm-planner"),
            ("dualarm-joint-resolution", "dualarm-joint-resolution"),
            ("dualarm-sim-arm", "dualarm-sim-arm"),
        ];
        let dir = Path::new(dualarm()).parent().unwrap();
        let missing: Vec<&str> = packages
            .iter()
            .filter(|(_, bin)| !dir.join(bin).exists())
            .map(|(p, _)| *p)
            .collect();
        if missing.is_empty() {
            return;
        }
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.arg("build").current_dir(repo());
        for p in &missing {
            cmd.args(["-p", p]);
        }
        if dir.ends_with("release") {
            cmd.arg("--release");
        }
        assert!(cmd.status().unwrap().success(), "building {missing:?}");
    });
}

/// A child in its own process group, killed with its group unless it exited.
struct Guarded(Child);

impl Guarded {
    fn spawn(cmd: &mut Command) -> Guarded {
        Guarded(cmd.process_group(0).spawn().expect("spawn"))
    }

    /// The exit code, or a panic with `what` after `within`.
    fn wait(&mut self, within: Duration, what: &str) -> i32 {
        let end = Instant::now() + within;
        while Instant::now() < end {
            if let Some(status) = self.0.try_wait().unwrap() {
                return status.code().unwrap_or(-1);
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        panic!("{what} did not finish within {within:?}");
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            // SAFETY: kill(2) on the process group we created for the child.
            unsafe { libc::kill(-(self.0.id() as i32), libc::SIGKILL) };
            let _ = self.0.wait();
        }
    }
}

/// `dualarm <args>` to completion with a hard deadline; (code, stdout, stderr).
fn run(args: &[&str], within: Duration) -> (i32, String, String) {
    let dir = tempfile::tempdir().unwrap();
    let (out, err) = (dir.path().join("stdout"), dir.path().join("stderr"));
    let mut child = Guarded::spawn(
        Command::new(dualarm())
            .args(args)
            .current_dir(dir.path())
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(File::create(&out).unwrap())
            .stderr(File::create(&err).unwrap()),
    );
    let code = child.wait(within, &format!("dualarm {args:?}"));
    (
        code,
        std::fs::read_to_string(&out).unwrap_or_default(),
        std::fs::read_to_string(&err).unwrap_or_default(),
    )
}

/// Records `launch/exp1.ron` (lockstep, ~110 s of planner time) into `path`; the launch's
/// summary.
fn record_exp1(path: &Path, url: &str) -> String {
    record_exp1_with(path, url, &[])
}

/// [`record_exp1`] with more launcher arguments (`--set ...`).
fn record_exp1_with(path: &Path, url: &str, extra: &[&str]) -> String {
    ensure_modules();
    let logs = tempfile::tempdir().unwrap();
    let launch = repo().join("launch/exp1.ron");
    let (code, out, err) = run(
        &[
            "launch",
            launch.to_str().unwrap(),
            "--record",
            path.to_str().unwrap(),
            "--lcm-url",
            url,
            "--quiet",
            "--log-dir",
            logs.path().to_str().unwrap(),
        ]
        .iter()
        .chain(extra)
        .copied()
        .collect::<Vec<_>>(),
        Duration::from_secs(180),
    );
    assert_eq!(code, 0, "recording exp1 {extra:?}\n{out}\n{err}");
    out
}

/// A lockstep log of exp1, recorded once per test run and shared by the tests. The recorder
/// listens on UDP like every module: on a loaded machine it can lose a message (its summary
/// says so), and a log with a hole cannot be compared answer for answer, so such a recording
/// is made again (at most twice more).
fn exp1_log() -> PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        let run = std::env::var("NEXTEST_RUN_ID")
            .unwrap_or_else(|_| format!("pid{}", std::process::id()));
        let path = tmp.join(format!("tools-exp1-{run}.lcmlog"));
        let lock = File::create(tmp.join("tools-exp1.lock")).unwrap();
        // SAFETY: flock on an open file; blocks until the recording test releases it.
        assert_eq!(unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) }, 0);
        if !path.exists() {
            // Recordings of earlier runs: nobody reads them any more.
            for entry in std::fs::read_dir(tmp).unwrap().flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if name.starts_with("tools-exp1-") {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
            let partial = path.with_extension("partial");
            let mut summary = String::new();
            for attempt in 1..=3 {
                summary = record_exp1(&partial, &unique_url());
                if summary.contains("messages lost    0 missing seqs") {
                    break;
                }
                eprintln!("recording {attempt} lost messages, recording again:\n{summary}");
            }
            std::fs::write(path.with_extension("summary"), &summary).unwrap();
            std::fs::rename(&partial, &path).unwrap();
        }
        path
    })
    .clone()
}

/// The launch summary of the shared recording (for failure messages).
fn exp1_summary() -> String {
    std::fs::read_to_string(exp1_log().with_extension("summary")).unwrap_or_default()
}

/// Every event of a log, which must be undamaged.
fn events(path: &Path) -> Vec<lcm::Event> {
    let read = lcm::read_log(path).unwrap();
    assert!(
        read.warnings.is_empty(),
        "{}: {:?}",
        path.display(),
        read.warnings
    );
    read.events
}

/// The events of `from` into `to`, with `edit` applied to every LAUNCH_CONFIG.
fn copy_log(from: &Path, to: &Path, edit: impl Fn(&mut LaunchConfig)) -> usize {
    let mut out = EventLog::create(to).unwrap();
    let mut edited = 0;
    for ev in events(from) {
        if ev.channel == "LAUNCH_CONFIG" {
            let mut c = LaunchConfig::decode(&ev.data).unwrap();
            edit(&mut c);
            out.write(ev.timestamp, &ev.channel, &c.encode().unwrap())
                .unwrap();
            edited += 1;
        } else {
            out.write(ev.timestamp, &ev.channel, &ev.data).unwrap();
        }
    }
    out.flush().unwrap();
    edited
}

// ---------------------------------------------------------------------------------------
// spy

#[test]
fn spy_check_finds_every_stack_channel_with_its_type_and_decodes_every_message() {
    ensure_modules();
    let url = unique_url();
    let mut spy = Guarded::spawn(
        Command::new(dualarm())
            .args(["spy", "--check", "--seconds", "12", "--lcm-url", &url])
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let (tx, rx) = mpsc::channel();
    let stdout = spy.0.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    // The first call may build the Java classes (lcm-gen, javac, jar): generous.
    let listening = rx
        .recv_timeout(Duration::from_secs(120))
        .expect("spy --check starts listening");
    assert!(
        listening.starts_with("spy --check: listening on"),
        "{listening}"
    );

    // An operator command no module obeys (there is none yet), so STACK_CONTROL is on the bus.
    let bus = Lcm::new(Some(&url)).unwrap();
    bus.publish(
        "STACK_CONTROL",
        &StackControl {
            command: StackControl::COMMAND_RESUME,
            target: "nobody".into(),
            sender: "tools test".into(),
            ..Default::default()
        },
    )
    .unwrap();
    let logs = tempfile::tempdir().unwrap();
    let launch = repo().join("launch/exp1.ron");
    let (code, out, err) = run(
        &[
            "launch",
            launch.to_str().unwrap(),
            "--lcm-url",
            &url,
            "--quiet",
            "--log-dir",
            logs.path().to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    assert_eq!(code, 0, "{out}\n{err}");
    let spy_code = spy.wait(Duration::from_secs(90), "spy --check");
    // The reader ends at the pipe's end, which came with the exit.
    let lines: Vec<String> = rx.iter().collect();
    let report = lines.join("\n");
    assert_eq!(spy_code, 0, "{report}");
    let expected = [
        ("LEFT_ARM_STATUS", "dualarm.arm_status_t"),
        ("RIGHT_ARM_STATUS", "dualarm.arm_status_t"),
        ("LEFT_ARM_COMMAND", "dualarm.arm_command_t"),
        ("RIGHT_ARM_COMMAND", "dualarm.arm_command_t"),
        ("EE_STATE", "dualarm.ee_state_t"),
        ("EE_VELOCITY_COMMAND", "dualarm.ee_velocity_command_t"),
        ("PLANNER_STATUS", "dualarm.planner_status_t"),
        ("RESOLUTION_STATUS", "dualarm.resolution_status_t"),
        ("MODULE_STATUS", "dualarm.module_status_t"),
        ("LAUNCH_STATUS", "dualarm.launch_status_t"),
        ("LAUNCH_CONFIG", "dualarm.launch_config_t"),
        ("STACK_CONTROL", "dualarm.stack_control_t"),
    ];
    for (channel, type_name) in expected {
        let row = lines
            .iter()
            .map(|l| l.split_whitespace().collect::<Vec<_>>())
            .find(|w| w.first() == Some(&channel))
            .unwrap_or_else(|| panic!("{channel} missing from the report:\n{report}"));
        assert_eq!(row[1], type_name, "{report}");
        let messages: u64 = row[2].parse().unwrap();
        let undecodable: u64 = row[3].parse().unwrap();
        assert!(messages > 0, "{report}");
        assert_eq!(undecodable, 0, "{report}");
    }
    // The stack at 100 Hz for a few seconds of lockstep: thousands of states.
    let states: u64 = lines
        .iter()
        .find(|l| l.trim_start().starts_with("EE_STATE "))
        .and_then(|l| l.split_whitespace().nth(2)?.parse().ok())
        .unwrap();
    assert!(states > 1000, "{report}");
    assert!(
        lines.iter().any(|l| l.starts_with("spy --check: ok")),
        "{report}"
    );
}

#[test]
fn spy_check_fails_when_nothing_is_heard() {
    let (code, out, err) = run(
        &[
            "spy",
            "--check",
            "--seconds",
            "1",
            "--lcm-url",
            &unique_url(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(code, 1, "{out}\n{err}");
    assert!(out.contains("no message heard"), "{out}");
}

// ---------------------------------------------------------------------------------------
// --version

/// `dualarm` and the modules (through module-kit's one command line, as arm-io and the relay)
/// print their name and the crate version.
#[test]
fn every_binary_prints_its_version() {
    ensure_modules();
    let dir = Path::new(dualarm()).parent().unwrap().to_path_buf();
    let mut binaries = vec![
        PathBuf::from(dualarm()),
        PathBuf::from(env!("CARGO_BIN_EXE_dualarm-test-module")),
    ];
    for m in ["kinematics", "planner", "joint-resolution", "sim-arm"] {
        binaries.push(dir.join(format!("dualarm-{m}")));
    }
    for binary in binaries {
        let out = Command::new(&binary).arg("--version").output().unwrap();
        let name = binary.file_name().unwrap().to_string_lossy().into_owned();
        assert!(out.status.success(), "{name}: {out:?}");
        assert_eq!(
            String::from_utf8_lossy(&out.stdout),
            format!("{name} {}\n", env!("CARGO_PKG_VERSION")),
        );
    }
}

// ---------------------------------------------------------------------------------------
// list, echo, hz

/// The rows of `dualarm list`'s table by channel: its whitespace-separated words.
fn list_rows(out: &str) -> Vec<Vec<String>> {
    out.lines()
        .skip(1)
        .filter(|l| !l.starts_with("note:"))
        .map(|l| l.split_whitespace().map(String::from).collect())
        .collect()
}

/// One realtime exp1 stack (100 Hz) shared by every check: `list`, `echo` as text, JSON and
/// one field, `hz`, and garbage datagrams on a channel of their own, counted and never a
/// crash; the stack is stopped at the end (it would run ~110 s).
#[test]
fn list_echo_and_hz_show_a_running_stack_and_count_foreign_bytes() {
    ensure_modules();
    let url = unique_url();
    let logs = tempfile::tempdir().unwrap();
    let launch = repo().join("launch/exp1.ron");
    let mut stack = Guarded::spawn(
        Command::new(dualarm())
            .args([
                "launch",
                launch.to_str().unwrap(),
                "--mode",
                "realtime",
                "--lcm-url",
                &url,
                "--quiet",
                "--log-dir",
                logs.path().to_str().unwrap(),
            ])
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    let bus = ["--lcm-url", url.as_str()];
    let with_bus = |args: &[&'static str]| -> Vec<String> {
        args.iter().chain(&bus).map(|a| a.to_string()).collect()
    };
    // Blocks until the stack publishes: three states as text.
    let args = with_bus(&["echo", "EE_STATE", "--count", "3"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, text, err) = run(&args, Duration::from_secs(60));
    assert_eq!(code, 0, "{text}\n{err}");
    let docs: Vec<&str> = text.split_terminator("---\n").collect();
    assert_eq!(docs.len(), 3, "{text}");
    let field = |doc: &str, name: &str| -> String {
        doc.lines()
            .find_map(|l| l.strip_prefix(&format!("{name}: ")))
            .unwrap_or_else(|| panic!("no {name} in\n{doc}"))
            .to_string()
    };
    let stack_id = field(docs[0], "stack_id");
    let seqs: Vec<i64> = docs
        .iter()
        .map(|d| field(d, "seq").parse().unwrap())
        .collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    for doc in &docs {
        assert_eq!(field(doc, "stack_id"), stack_id);
        for line in [
            "num_arms: 2",
            "arms:",
            "  - arm_name: left_arm",
            "  - arm_name: right_arm",
        ] {
            assert!(doc.lines().any(|l| l == line), "{line} in\n{doc}");
        }
        for name in ["position", "orientation", "joint_position", "jacobian"] {
            let prefix = format!("    {name}: [");
            assert_eq!(
                doc.lines().filter(|l| l.starts_with(&prefix)).count(),
                2,
                "{name} of both arms, one line each:\n{doc}"
            );
        }
    }

    // The rest side by side, while garbage goes out on a channel of its own.
    let jobs: Vec<Vec<String>> = vec![
        with_bus(&["list", "--seconds", "3"]),
        with_bus(&["hz", "EE_STATE", "--seconds", "3"]),
        with_bus(&["echo", "EE_STATE", "--count", "2", "--json"]),
        with_bus(&[
            "echo",
            "EE_STATE",
            "--count",
            "2",
            "--field",
            "arms[1].position",
        ]),
        with_bus(&["echo", "FORGED", "--count", "1"]),
    ];
    let forger = Lcm::new(Some(&url)).unwrap();
    let results: Vec<(i32, String, String)> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|job| {
                scope.spawn(move || {
                    let args: Vec<&str> = job.iter().map(String::as_str).collect();
                    run(&args, Duration::from_secs(60))
                })
            })
            .collect();
        // Garbage (too short for a fingerprint, no stack type, a stack type cut short), then
        // one message that decodes, so `echo FORGED --count 1` ends.
        let cut = EeState::default().encode().unwrap();
        for _ in 0..10 {
            for bytes in [
                &b"xyz"[..],
                &b"not a stack message"[..],
                &cut[..cut.len() - 1],
            ] {
                forger.publish_raw("FORGED", bytes).unwrap();
            }
            std::thread::sleep(Duration::from_millis(150));
        }
        let status = ModuleStatus {
            name: "forger".into(),
            ..Default::default()
        };
        for _ in 0..5 {
            forger.publish("FORGED", &status).unwrap();
            std::thread::sleep(Duration::from_millis(100));
        }
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let [list, hz, json, picked, forged] = <[(i32, String, String); 5]>::try_from(results).unwrap();

    assert_eq!(list.0, 0, "{}\n{}", list.1, list.2);
    let rows = list_rows(&list.1);
    for (channel, type_name) in [
        ("LEFT_ARM_STATUS", "dualarm.arm_status_t"),
        ("RIGHT_ARM_STATUS", "dualarm.arm_status_t"),
        ("LEFT_ARM_COMMAND", "dualarm.arm_command_t"),
        ("EE_STATE", "dualarm.ee_state_t"),
        ("EE_VELOCITY_COMMAND", "dualarm.ee_velocity_command_t"),
        ("PLANNER_STATUS", "dualarm.planner_status_t"),
        ("RESOLUTION_STATUS", "dualarm.resolution_status_t"),
        ("MODULE_STATUS", "dualarm.module_status_t"),
        ("LAUNCH_STATUS", "dualarm.launch_status_t"),
    ] {
        let row = rows
            .iter()
            .find(|r| r[0] == channel && r[2] == type_name)
            .unwrap_or_else(|| panic!("{channel} {type_name} missing:\n{}", list.1));
        assert_eq!(row[1], stack_id, "{}", list.1);
        assert!(row[3].parse::<u64>().unwrap() > 0, "{}", list.1);
        assert_eq!(row[6], "0", "nothing undecodable on {channel}:\n{}", list.1);
    }
    let module_status = rows.iter().find(|r| r[0] == "MODULE_STATUS").unwrap();
    assert_eq!(module_status[5], "4", "four modules publish:\n{}", list.1);
    let forged_row = rows
        .iter()
        .find(|r| r[0] == "FORGED" && r[2] == "?")
        .unwrap_or_else(|| panic!("FORGED missing:\n{}", list.1));
    assert!(forged_row[6].parse::<u64>().unwrap() > 0, "{}", list.1);
    assert!(list.1.contains("note: FORGED: "), "{}", list.1);

    assert_eq!(hz.0, 0, "{}\n{}", hz.1, hz.2);
    let last = hz.1.lines().last().unwrap_or_default();
    let prefix = format!("stack {stack_id}: average rate: ");
    let rate: f64 = last
        .strip_prefix(&prefix)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|r| r.parse().ok())
        .unwrap_or_else(|| panic!("{}", hz.1));
    // 100 Hz: a loaded machine is late, it cannot be 10 times as fast.
    assert!(rate > 0.0 && rate < 1000.0, "{}", hz.1);
    for part in ["min: ", "max: ", "std dev: ", "window: "] {
        assert!(last.contains(part), "{last}");
    }

    assert_eq!(json.0, 0, "{}", json.2);
    let objects: Vec<serde_json::Value> = json
        .1
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(objects.len(), 2);
    for o in &objects {
        assert_eq!(o["stack_id"].to_string(), stack_id);
        assert_eq!(o["arms"][0]["arm_name"], "left_arm");
        assert_eq!(o["arms"][1]["position"].as_array().unwrap().len(), 3);
        assert_eq!(o["arms"][0]["jacobian"].as_array().unwrap().len(), 6);
    }

    assert_eq!(picked.0, 0, "{}", picked.2);
    let positions: Vec<Vec<f64>> = picked
        .1
        .split_terminator("---\n")
        .map(|d| serde_json::from_str(d.trim()).unwrap_or_else(|e| panic!("{e}: {d}")))
        .collect();
    assert_eq!(positions.len(), 2, "{}", picked.1);
    assert!(
        positions
            .iter()
            .all(|p| p.len() == 3 && p.iter().all(|x| x.is_finite()))
    );

    assert_eq!(forged.0, 0, "{}\n{}", forged.1, forged.2);
    assert!(forged.1.contains("name: forger\n"), "{}", forged.1);
    assert!(forged.2.contains("did not decode"), "{}", forged.2);

    // None of it disturbed the stack: still running, and it stops on request.
    assert!(
        stack.0.try_wait().unwrap().is_none(),
        "the stack ended early"
    );
    let (code, out, err) = run(&["stop", "--lcm-url", &url], Duration::from_secs(60));
    assert_eq!(code, 0, "{out}\n{err}");
    assert_eq!(stack.wait(Duration::from_secs(30), "the launch"), 4);
}

// ---------------------------------------------------------------------------------------
// plot

/// (width, height) of a PNG, after checking its signature and IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR", "IHDR first");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    (w, h)
}

/// The value of `name="..."` in the SVG's root element.
fn svg_attribute(svg: &str, name: &str) -> u32 {
    let root = &svg[svg.find("<svg").expect("<svg")..];
    let root = &root[..root.find('>').unwrap()];
    let at = root.find(&format!(" {name}=\"")).expect(name) + name.len() + 3;
    root[at..].split('"').next().unwrap().parse().unwrap()
}

#[test]
fn plot_writes_every_figure_as_valid_png_and_svg_with_the_bound_curves() {
    let log = exp1_log();
    let out = tempfile::tempdir().unwrap();
    let (code, stdout, stderr) = run(
        &[
            "plot",
            log.to_str().unwrap(),
            "--out",
            out.path().to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    for name in ["paths", "formation", "joints", "planner", "timing"] {
        let png = std::fs::read(out.path().join(format!("{name}.png"))).unwrap();
        let svg = std::fs::read_to_string(out.path().join(format!("{name}.svg"))).unwrap();
        let (w, h) = png_size(&png);
        assert!(w >= 800 && h >= 600, "{name}: {w}x{h}");
        assert_eq!(
            (svg_attribute(&svg, "width"), svg_attribute(&svg, "height")),
            (w, h),
            "{name}: the SVG has the PNG's size"
        );
        assert!(svg.trim_end().ends_with("</svg>"), "{name}: complete SVG");
        // Decodes, and is not blank: a white page has one colour.
        let decoder = png::Decoder::new(std::io::Cursor::new(&png));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w, h));
        let colours: std::collections::BTreeSet<&[u8]> = buf[..info.buffer_size()]
            .chunks(info.color_type.samples())
            .collect();
        assert!(colours.len() > 10, "{name}: {} colours", colours.len());
        assert!(stdout.contains(&format!("{name}.png")), "{stdout}");
    }

    // The formation figure: per component the e curve and its two bound curves, in the
    // bound colour (#C81E1E), plus the normalised panel's bound lines.
    let svg = std::fs::read_to_string(out.path().join("formation.svg")).unwrap();
    let bound_polylines = svg
        .lines()
        .filter(|l| l.contains("<polyline") && l.contains("#C81E1E"))
        .count();
    assert!(bound_polylines >= 2 * 4, "{bound_polylines} bound curves");
    for label in ["prescribed bounds", "e12_x", "e12_y", "e21_x", "e21_y"] {
        assert!(svg.contains(label), "formation.svg lacks `{label}`");
    }
    // And in the PNG, pixels of that colour.
    let png = std::fs::read(out.path().join("formation.png")).unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(&png));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let red = buf[..info.buffer_size()]
        .chunks(info.color_type.samples())
        .filter(|p| p[..3] == [200, 30, 30])
        .count();
    assert!(red > 2000, "{red} bound-coloured pixels");

    // No trace in a colour near the bounds' red: every stroke is that red or far from it.
    for name in ["formation", "joints", "planner"] {
        let svg = std::fs::read_to_string(out.path().join(format!("{name}.svg"))).unwrap();
        for colour in stroke_colours(&svg) {
            let far = colour
                .iter()
                .zip(BOUND_RGB)
                .map(|(a, b)| (f64::from(*a) - f64::from(b)).powi(2))
                .sum::<f64>()
                .sqrt()
                > 100.0;
            assert!(
                colour == BOUND_RGB || far,
                "{name}.svg: a line in {colour:?}, too near the bounds' red"
            );
        }
    }
    // exp1's joint speeds reach 48 % of their limit (the launch summary's figure): the
    // panels are scaled to the speeds and name the limit instead of drawing it.
    let joints = std::fs::read_to_string(out.path().join("joints.svg")).unwrap();
    assert!(
        joints.contains("(joint 4), 48 % of its limit ±0.349 rad/s (off scale)"),
        "joints.svg names the off-scale limit"
    );
    assert!(
        joints.contains("measured joint velocity (rad/s)"),
        "joints.svg"
    );

    // The path figure names the obstacle with its radius and the workspace boundary.
    let paths = std::fs::read_to_string(out.path().join("paths.svg")).unwrap();
    assert!(paths.contains("obstacle (r = 0.05 m)"), "paths.svg");
    assert!(
        paths.contains("workspace boundary (r = 1.3 m)"),
        "paths.svg"
    );
}

/// The bounds' colour (#C81E1E).
const BOUND_RGB: [u8; 3] = [200, 30, 30];
/// The hold bands' fill (#5A82C8).
const HOLD_FILL: &str = "fill=\"#5A82C8\"";

/// Every distinct stroke colour of an SVG's polylines.
fn stroke_colours(svg: &str) -> std::collections::BTreeSet<[u8; 3]> {
    svg.lines()
        .filter(|l| l.contains("<polyline"))
        .filter_map(|l| {
            let at = l.find("stroke=\"#")? + 9;
            let hex = l.get(at..at + 6)?;
            let byte = |k: usize| u8::from_str_radix(&hex[k..k + 2], 16).unwrap();
            Some([byte(0), byte(2), byte(4)])
        })
        .collect()
}

/// The files a folder holds, by name.
fn file_names(dir: &Path) -> std::collections::BTreeSet<String> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn plot_options_pick_the_figures_and_their_size_and_a_bad_value_names_its_flag() {
    let log = exp1_log();
    let log_name = log.file_name().unwrap().to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("picked");
    let (code, stdout, stderr) = run(
        &[
            "plot",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--figures",
            "joints,formation",
            "--size",
            "1200x1000",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    let expected: std::collections::BTreeSet<String> =
        ["formation.png", "formation.svg", "joints.png", "joints.svg"]
            .map(String::from)
            .into();
    assert_eq!(file_names(&out), expected, "only the figures asked for");
    assert_eq!(stdout.lines().count(), 4, "{stdout}");
    let last_t = events(&log)
        .iter()
        .filter(|e| e.channel == "PLANNER_STATUS")
        .filter_map(|e| PlannerStatus::decode(&e.data).ok())
        .filter(|p| p.seq >= 0)
        .map(|p| p.t)
        .fold(f64::MIN, f64::max);
    for name in ["formation", "joints"] {
        let png = std::fs::read(out.join(format!("{name}.png"))).unwrap();
        assert_eq!(png_size(&png), (1200, 1000), "{name}.png");
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        assert_eq!(
            (svg_attribute(&svg, "width"), svg_attribute(&svg, "height")),
            (1200, 1000),
            "{name}.svg"
        );
        // The title says which log and what stretch of planner time (one run: no run number).
        let source = format!("[{log_name}, planner t 0–{last_t:.2} s]");
        assert!(svg.contains(&source), "{name}.svg lacks `{source}`");
    }
    let formation = std::fs::read_to_string(out.join("formation.svg")).unwrap();
    for text in [
        "on a log scale: the tail reads like the start",
        "Own branch bound (grey dashed): the component&apos;s own Tb domain, (−Mρ, ρ) on branch s = +1",
    ] {
        assert!(formation.contains(text), "formation.svg lacks `{text}`");
    }

    // Bad values: exit 2, the flag named, nothing written.
    let bad = dir.path().join("bad");
    for (args, says) in [
        (vec!["--figures", "formation,bogus"], "--figures"),
        (vec!["--size", "1200"], "--size"),
        (vec!["--size", "100x800"], "--size"),
        (vec!["--run", "-1"], "--run"),
        (
            vec!["--size", "400x300", "--figures", "formation"],
            "--size 400x300: the `formation` figure",
        ),
        (vec!["--run", "1"], "--run 1: the log has run 0"),
    ] {
        let mut all = vec![
            "plot",
            log.to_str().unwrap(),
            "--out",
            bad.to_str().unwrap(),
        ];
        all.extend(&args);
        let (code, stdout, stderr) = run(&all, Duration::from_secs(120));
        assert_eq!(code, 2, "{args:?}\n{stdout}\n{stderr}");
        assert!(stderr.contains(says), "{args:?}: `{says}` in\n{stderr}");
        assert!(
            file_names(&bad).is_empty(),
            "{args:?} wrote {:?}",
            file_names(&bad)
        );
    }
}

/// Records exp1 with a hold of at least half a second and then a reset in its first run; the
/// second run goes on to the goal.
fn record_exp1_with_a_hold_and_a_reset(path: &Path) {
    ensure_modules();
    let url = unique_url();
    let logs = tempfile::tempdir().unwrap();
    let launch = repo().join("launch/exp1.ron");
    let mut stack = Guarded::spawn(
        Command::new(dualarm())
            .args([
                "launch",
                launch.to_str().unwrap(),
                "--record",
                path.to_str().unwrap(),
                "--lcm-url",
                &url,
                "--quiet",
                "--log-dir",
                logs.path().to_str().unwrap(),
            ])
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    // Returns once the planner answers a state.
    let (code, out, err) = run(
        &["echo", "PLANNER_STATUS", "--count", "1", "--lcm-url", &url],
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{out}\n{err}");
    // `hold` returns once every module says it is held.
    for command in ["hold", "resume", "reset"] {
        let (code, out, err) = run(
            &[command, "--lcm-url", &url, "--reason", "plot test"],
            Duration::from_secs(30),
        );
        assert_eq!(code, 0, "{command}\n{out}\n{err}");
        if command == "hold" {
            std::thread::sleep(Duration::from_millis(500));
        }
    }
    assert_eq!(stack.wait(Duration::from_secs(180), "the launch"), 0);
}

#[test]
fn plot_shows_the_run_asked_for_with_its_hold_shaded_and_the_last_run_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("held-reset.lcmlog");
    record_exp1_with_a_hold_and_a_reset(&log);
    // From the log itself: each run's last planner time, and where run 0 was held (the last
    // t answered before the first held status).
    let planner: Vec<PlannerStatus> = events(&log)
        .iter()
        .filter(|e| e.channel == "PLANNER_STATUS")
        .filter_map(|e| PlannerStatus::decode(&e.data).ok())
        .filter(|p| p.seq >= 0)
        .collect();
    let last_t = |run: i32| {
        planner
            .iter()
            .filter(|p| p.run == run)
            .map(|p| p.t)
            .fold(f64::MIN, f64::max)
    };
    let first_held = planner
        .iter()
        .position(|p| p.state == PlannerStatus::STATE_HELD)
        .expect("held planner statuses");
    assert_eq!(planner[first_held].run, 0, "the hold was in the first run");
    let held_at = planner[..first_held]
        .iter()
        .map(|p| p.t)
        .fold(f64::MIN, f64::max);
    assert!(planner.iter().any(|p| p.run == 1), "a second run");

    let plot = |extra: &[&str]| -> (i32, String, PathBuf) {
        let out = dir.path().join(format!("plots{}", extra.join("")));
        let mut args = vec![
            "plot",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--figures",
            "formation,joints,planner",
        ];
        args.extend(extra);
        let (code, stdout, stderr) = run(&args, Duration::from_secs(120));
        (code, format!("{stdout}\n{stderr}"), out)
    };
    // Default: the last run, no hold in it.
    let (code, text, out) = plot(&[]);
    assert_eq!(code, 0, "{text}");
    for name in ["formation", "joints", "planner"] {
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        let source = format!(
            "[held-reset.lcmlog, run 1 of runs 0–1, planner t 0–{:.2} s]",
            last_t(1)
        );
        assert!(svg.contains(&source), "{name}.svg lacks `{source}`");
        assert!(!svg.contains(HOLD_FILL), "{name}.svg: no hold in run 1");
    }
    // --run 0: the first run, its hold shaded where it happened, with its wall time.
    let (code, text, out) = plot(&["--run", "0"]);
    assert_eq!(code, 0, "{text}");
    for name in ["formation", "joints", "planner"] {
        let svg = std::fs::read_to_string(out.join(format!("{name}.svg"))).unwrap();
        let source = format!(
            "[held-reset.lcmlog, run 0 of runs 0–1, planner t 0–{:.2} s]",
            last_t(0)
        );
        assert!(svg.contains(&source), "{name}.svg lacks `{source}`");
        assert!(svg.contains(HOLD_FILL), "{name}.svg: the hold's band");
        let label = svg
            .lines()
            .find(|l| l.starts_with("held "))
            .unwrap_or_else(|| panic!("{name}.svg: no hold label"));
        // "held 0.62 s (wall) at t = 40.52 s"
        let words: Vec<&str> = label.split_whitespace().collect();
        let wall: f64 = words[1].parse().unwrap();
        let at: f64 = words[words.len() - 2].parse().unwrap();
        assert!((0.5..30.0).contains(&wall), "{name}: {label}");
        assert!(
            (at - held_at).abs() < 0.1,
            "{name}: {label}; held at t = {held_at}"
        );
    }
    let (code, text, _) = plot(&["--run", "2"]);
    assert_eq!(code, 2, "{text}");
    assert!(text.contains("--run 2: the log has runs 0–1"), "{text}");
}

// ---------------------------------------------------------------------------------------
// replay

/// The row of a channel in replay's table: compared, missing, extra, differing.
fn replay_row(out: &str, channel: &str) -> [usize; 4] {
    let line = out
        .lines()
        .find(|l| l.split_whitespace().next() == Some(channel))
        .unwrap_or_else(|| panic!("no row for {channel}:\n{out}"));
    let w: Vec<&str> = line.split_whitespace().collect();
    [1, 2, 3, 4].map(|i| w[i].parse().unwrap())
}

/// The "N answers while the run was being stopped" note of a channel's row, 0 without one.
fn shutdown_answers(out: &str, channel: &str) -> usize {
    let line = out
        .lines()
        .find(|l| l.split_whitespace().next() == Some(channel))
        .unwrap_or_else(|| panic!("no row for {channel}:\n{out}"));
    line.split("; ")
        .find_map(|note| {
            note.strip_suffix(" answers while the run was being stopped, one side only")
        })
        .map_or(0, |n| n.trim().parse().unwrap())
}

const ANSWER_CHANNELS: [&str; 5] = [
    "EE_VELOCITY_COMMAND",
    "PLANNER_STATUS",
    "RESOLUTION_STATUS",
    "LEFT_ARM_COMMAND",
    "RIGHT_ARM_COMMAND",
];

#[test]
fn replay_of_a_lockstep_log_reproduces_every_answer_bit_for_bit() {
    let log = exp1_log();
    let copies = events(&log)
        .into_iter()
        .filter(|e| e.channel == "EE_STATE")
        .collect::<Vec<_>>();
    // Every seq is compared once (its first answer); a retry repeats a seq.
    let states = copies
        .iter()
        .map(|e| EeState::decode(&e.data).unwrap().seq)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let fed = copies.len();
    let (code, out, err) = run(&["replay", log.to_str().unwrap()], Duration::from_secs(120));
    let recording = exp1_summary();
    assert_eq!(code, 0, "{out}\n{err}\nthe recording:\n{recording}");
    assert!(out.contains("result: match"), "{out}");
    assert!(out.contains(&format!("fed {fed} EE_STATE")), "{out}");
    for channel in ANSWER_CHANNELS {
        let [compared, missing, extra, differing] = replay_row(&out, channel);
        // A state first seen while the launcher stopped the run may be answered on one side
        // only (joint-resolution stopped before its command came): replay counts it apart.
        let shutdown = shutdown_answers(&out, channel);
        assert!(
            compared + shutdown >= states && shutdown <= 2,
            "{channel}: {compared} of {states} states, {shutdown} at the stop\n{out}"
        );
        assert_eq!((missing, extra, differing), (0, 0, 0), "{channel}\n{out}");
    }
}

#[test]
fn replay_reports_a_difference_when_the_recorded_gain_is_altered() {
    let log = exp1_log();
    let dir = tempfile::tempdir().unwrap();
    let altered = dir.path().join("altered.lcmlog");
    let edited = copy_log(&log, &altered, |c| {
        let scenario = c
            .files
            .iter_mut()
            .find(|f| f.path.ends_with("scenarios/dumbo-exp1.ron"))
            .expect("the scenario among the recorded files");
        assert!(scenario.text.contains("gain_k: 0.05,"));
        scenario.text = scenario.text.replace("gain_k: 0.05,", "gain_k: 0.06,");
    });
    assert!(edited > 0);
    let (code, out, err) = run(
        &["replay", altered.to_str().unwrap()],
        Duration::from_secs(120),
    );
    // What a person sees (shown with --no-capture).
    eprintln!("{out}");
    assert_eq!(code, 1, "{out}\n{err}\nthe recording:\n{}", exp1_summary());
    assert!(out.contains("result: MISMATCH"), "{out}");
    let [compared, _, _, differing] = replay_row(&out, "EE_VELOCITY_COMMAND");
    assert!(differing > compared / 2, "{out}");
    // The largest difference names a velocity field and a seq.
    let row = out
        .lines()
        .find(|l| l.trim_start().starts_with("EE_VELOCITY_COMMAND"))
        .unwrap();
    assert!(row.contains("(seq ") && row.contains("velocity_"), "{row}");
    // The change reaches the joints through joint-resolution.
    let [_, _, _, arm_differing] = replay_row(&out, "LEFT_ARM_COMMAND");
    assert!(arm_differing > 0, "{out}");

    // A tolerance above the float differences accepts the velocities; the planner's flags
    // (NEGLIGIBLE_SPEED toggles at other states) are not numbers to be near: still a mismatch.
    let (code, out, _) = run(
        &["replay", altered.to_str().unwrap(), "--tolerance", "1"],
        Duration::from_secs(120),
    );
    assert_eq!(code, 1, "{out}");
    for channel in [
        "EE_VELOCITY_COMMAND",
        "LEFT_ARM_COMMAND",
        "RIGHT_ARM_COMMAND",
    ] {
        assert_eq!(replay_row(&out, channel)[3], 0, "{channel}\n{out}");
    }
    assert!(replay_row(&out, "PLANNER_STATUS")[3] > 0, "{out}");
    assert!(out.contains("flags first differs at seq"), "{out}");
}

// ---------------------------------------------------------------------------------------
// --set and config-diff

const SET_GAIN: &str = "planner.scenario.planner.gains.gain_k=0.06";

/// The first LAUNCH_CONFIG of a log.
fn launch_config(log: &Path) -> LaunchConfig {
    events(log)
        .iter()
        .find(|e| e.channel == "LAUNCH_CONFIG")
        .map(|e| LaunchConfig::decode(&e.data).unwrap())
        .expect("a LAUNCH_CONFIG recorded")
}

#[test]
fn a_set_gain_is_what_the_run_read_recorded_replayed_bit_for_bit_and_named_by_config_diff() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("set.lcmlog");
    record_exp1_with(&log, &unique_url(), &["--set", SET_GAIN]);
    // LAUNCH_CONFIG holds the text the processes read: the file with that one value changed.
    let recorded = launch_config(&log);
    let scenario = recorded
        .files
        .iter()
        .find(|f| f.path == "../config/scenarios/dumbo-exp1.ron")
        .expect("the scenario among the recorded files");
    let disk = std::fs::read_to_string(repo().join("config/scenarios/dumbo-exp1.ron")).unwrap();
    assert!(disk.contains("gain_k: 0.05,"));
    assert_eq!(
        scenario.text,
        disk.replace("gain_k: 0.05,", "gain_k: 0.06,")
    );
    let baseline = launch_config(&exp1_log());
    for f in &recorded.files {
        let same = baseline.files.iter().find(|b| b.path == f.path).unwrap();
        assert_eq!(f.text == same.text, f.path != scenario.path, "{}", f.path);
    }
    // The run's modules read the changed gain: replayed through them, every answer matches.
    let (code, out, err) = run(&["replay", log.to_str().unwrap()], Duration::from_secs(120));
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("result: match"), "{out}");
    for channel in ANSWER_CHANNELS {
        let [compared, missing, extra, differing] = replay_row(&out, channel);
        assert!(compared > 1000, "{channel}\n{out}");
        assert_eq!((missing, extra, differing), (0, 0, 0), "{channel}\n{out}");
    }
    // config-diff names exactly that key, and nothing for a run against itself.
    let (code, out, err) = run(
        &[
            "config-diff",
            exp1_log().to_str().unwrap(),
            log.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, 1, "{out}\n{err}");
    let differences: Vec<&str> = out
        .lines()
        .filter(|l| !l.starts_with("A: ") && !l.starts_with("B: "))
        .collect();
    assert_eq!(
        differences,
        [
            "../config/scenarios/dumbo-exp1.ron: planner.gains.gain_k: 0.05 -> 0.06",
            "1 difference"
        ],
        "{out}"
    );
    let (code, out, _) = run(
        &["config-diff", log.to_str().unwrap(), log.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("the same configuration"), "{out}");
}

#[test]
fn an_invalid_set_exits_2_naming_it_and_starts_nothing() {
    let launch = repo().join("launch/exp1.ron");
    ensure_modules();
    for (set, says) in [
        (
            "planner.scenario.planner.gains.gain_k=\"x\"",
            "Expected float",
        ),
        ("planner.scenario.planner.gains.gain_k=-1", "must be > 0"),
        (
            "planner.scenario.planner.gains.gain_kk=1",
            "Unexpected field named `gain_kk`",
        ),
        (
            "planner.scenario.planner.gainz.k=1",
            "no key `gainz` under `planner`",
        ),
        ("plannr.max_state_age=0.1", "no process `plannr`"),
        ("planner.max_state_age=0.1), x: (1", "not one RON value"),
        ("planner.max_state_age", "no `=`"),
    ] {
        let (code, out, err) = run(
            &["launch", launch.to_str().unwrap(), "--check", "--set", set],
            Duration::from_secs(60),
        );
        assert_eq!(code, 2, "{set}\n{out}\n{err}");
        assert!(
            err.contains(&format!("--set {set}")),
            "{set}: names the --set\n{err}"
        );
        assert!(err.contains(says), "{set}: {says}\n{err}");
    }
    let (code, out, err) = run(
        &[
            "launch",
            launch.to_str().unwrap(),
            "--check",
            "--set",
            SET_GAIN,
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "a valid --set passes --check\n{out}\n{err}");
}

#[test]
fn replay_of_a_log_without_launch_config_cannot_replay() {
    let log = exp1_log();
    let dir = tempfile::tempdir().unwrap();
    let stripped = dir.path().join("stripped.lcmlog");
    let mut out = EventLog::create(&stripped).unwrap();
    for ev in events(&log).iter().filter(|e| e.channel != "LAUNCH_CONFIG") {
        out.write(ev.timestamp, &ev.channel, &ev.data).unwrap();
    }
    out.flush().unwrap();
    drop(out);
    let (code, stdout, stderr) = run(
        &["replay", stripped.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert_eq!(code, 2, "{stdout}\n{stderr}");
    assert!(stderr.contains("no LAUNCH_CONFIG"), "{stderr}");
}

// ---------------------------------------------------------------------------------------
// export

/// RFC 4180 records (quoted fields may hold commas, quotes and line breaks).
fn parse_csv(text: &str) -> Vec<Vec<String>> {
    let mut records = Vec::new();
    let mut record = Vec::new();
    let mut field = String::new();
    let mut quoted = false;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => field.push(c),
            (false, '"') => quoted = true,
            (false, ',') => record.push(std::mem::take(&mut field)),
            (false, '\n') => {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
            }
            (false, c) => field.push(c),
        }
    }
    assert!(
        field.is_empty() && record.is_empty(),
        "the file ends with a line break"
    );
    records
}

/// The CSV of a channel as (header, rows).
fn read_csv(dir: &Path, channel: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join(format!("{channel}.csv"))).unwrap();
    let mut records = parse_csv(&text);
    let header = records.remove(0);
    for r in &records {
        assert_eq!(
            r.len(),
            header.len(),
            "{channel}: every row has every column"
        );
    }
    (header, records)
}

fn cell<'a>(header: &[String], row: &'a [String], name: &str) -> &'a str {
    let i = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    &row[i]
}

#[test]
fn export_round_trips_the_numbers_and_texts_of_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("made.lcmlog");
    let tricky = [
        0.1,
        1.0 / 3.0,
        -2.5e-300,
        1.7976931348623157e308,
        5e-324,
        -0.0,
        123456789.12345679,
        std::f64::consts::PI,
    ];
    let arm = EeArmState {
        arm_name: "left_arm".into(),
        arm_seq: i64::MAX,
        arm_utime: i64::MIN,
        arm_instance: -99,
        arm_flags: -7,
        position: [tricky[0], tricky[1], tricky[2]],
        orientation: [tricky[3], tricky[4], tricky[5], tricky[6]],
        num_joints: 2,
        joint_position: vec![tricky[7], -tricky[1]],
        jacobian: std::array::from_fn(|r| vec![r as f64 * 0.1, -(r as f64) / 7.0]),
    };
    let state = EeState {
        utime: 1_700_000_000_123_456,
        stack_id: i64::MIN + 1,
        instance: 77,
        seq: 42,
        host_utime: 9,
        num_arms: 1,
        arms: vec![arm.clone()],
    };
    let status = ModuleStatus {
        name: "say \"hi\", twice".into(),
        num_counters: 2,
        counter_name: vec!["a,b".into(), "line\nbreak".into()],
        counter_value: vec![-1, i64::MAX],
        held: true,
        uptime: 0.30000000000000004,
        ..Default::default()
    };
    // A placeholder (seq -1, before the first state of a run) and a real status.
    let waiting = PlannerStatus {
        seq: -1,
        ..Default::default()
    };
    let planner = PlannerStatus {
        seq: 3,
        num_agents: 2,
        goal_distance: vec![0.5, 0.25],
        num_components: 2,
        e: vec![0.125, -0.5],
        rho: vec![1.0, 2.0],
        eps: vec![0.0, 0.0],
        margin: vec![0.5, 0.5],
        margin_m: vec![0.5, 1.0],
        num_edges: 1,
        clearance: vec![0.75],
        flags: PlannerStatus::FLAG_GOAL_REACHED | PlannerStatus::FLAG_HELD,
        ..Default::default()
    };
    // A short command (1 joint), then a longer one (3): the header takes the longest.
    let short = ArmCommand {
        seq: 1,
        arm_name: "x".into(),
        num_joints: 1,
        velocity: vec![0.5],
        ..Default::default()
    };
    let long = ArmCommand {
        seq: 2,
        num_joints: 3,
        velocity: vec![-1e-9, 2.0, 3.5],
        ..short.clone()
    };
    {
        let mut out = EventLog::create(&log).unwrap();
        out.write(1_000, "EE_STATE", &state.encode().unwrap())
            .unwrap();
        out.write(2_000, "MODULE_STATUS", &status.encode().unwrap())
            .unwrap();
        out.write(3_000, "LEFT_ARM_COMMAND", &short.encode().unwrap())
            .unwrap();
        out.write(4_000, "LEFT_ARM_COMMAND", &long.encode().unwrap())
            .unwrap();
        out.write(5_000, "NOT_OURS", b"garbage").unwrap();
        out.write(6_000, "PLANNER_STATUS", &waiting.encode().unwrap())
            .unwrap();
        out.write(7_000, "PLANNER_STATUS", &planner.encode().unwrap())
            .unwrap();
        out.flush().unwrap();
    }
    let csv = dir.path().join("csv");
    let (code, out, err) = run(
        &[
            "export",
            log.to_str().unwrap(),
            "--csv",
            csv.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{out}\n{err}");

    let (h, rows) = read_csv(&csv, "EE_STATE");
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(h[0], "log_utime");
    assert_eq!(cell(&h, r, "log_utime"), "1000");
    assert_eq!(cell(&h, r, "utime"), "1700000000123456");
    assert_eq!(cell(&h, r, "stack_id"), (i64::MIN + 1).to_string());
    assert_eq!(cell(&h, r, "instance"), "77");
    assert_eq!(cell(&h, r, "arms1_arm_instance"), "-99");
    assert_eq!(cell(&h, r, "arms1_arm_seq"), i64::MAX.to_string());
    assert_eq!(cell(&h, r, "arms1_arm_utime"), i64::MIN.to_string());
    assert_eq!(cell(&h, r, "arms1_arm_name"), "left_arm");
    // -7: every bit but 1 and 2, named after arm_status_t's constants beside the bits.
    assert_eq!(cell(&h, r, "arms1_arm_flag_bits"), "-7");
    assert!(
        cell(&h, r, "arms1_arm_flag_names").starts_with(
            "WAITING_FIRST_COMMAND|VELOCITY_LIMITED|FAULT|HELD|RETRY|NON_FINITE_COMMAND|BIT8|"
        ),
        "{}",
        cell(&h, r, "arms1_arm_flag_names")
    );
    let bits = |name: &str| cell(&h, r, name).parse::<f64>().unwrap().to_bits();
    for (axis, v) in ["x", "y", "z"].iter().zip(arm.position) {
        assert_eq!(
            bits(&format!("arms1_position_{axis}")),
            v.to_bits(),
            "position {axis}"
        );
    }
    for (axis, v) in ["w", "x", "y", "z"].iter().zip(arm.orientation) {
        assert_eq!(
            bits(&format!("arms1_orientation_{axis}")),
            v.to_bits(),
            "orientation {axis}"
        );
    }
    for (k, v) in arm.joint_position.iter().enumerate() {
        assert_eq!(
            bits(&format!("arms1_joint_position_j{}", k + 1)),
            v.to_bits()
        );
    }
    for (row, values) in arm.jacobian.iter().enumerate() {
        for (col, v) in values.iter().enumerate() {
            assert_eq!(
                bits(&format!("arms1_jacobian_r{}_c{}", row + 1, col + 1)),
                v.to_bits()
            );
        }
    }
    // Declaration order: the Jacobian's rows after the joint positions, columns in order.
    let at = |n: &str| h.iter().position(|x| x == n).unwrap();
    assert!(at("arms1_joint_position_j2") < at("arms1_jacobian_r1_c1"));
    assert_eq!(at("arms1_jacobian_r1_c2"), at("arms1_jacobian_r1_c1") + 1);
    assert_eq!(at("arms1_arm_flag_names"), at("arms1_arm_flag_bits") + 1);
    // The units sidecar: every column in order, with the .lcm comment's unit.
    let units = parse_csv(&std::fs::read_to_string(csv.join("EE_STATE.units.csv")).unwrap());
    assert_eq!(units[0], ["column", "unit"]);
    let columns: Vec<&str> = units[1..].iter().map(|u| u[0].as_str()).collect();
    assert_eq!(columns, h.iter().map(String::as_str).collect::<Vec<_>>());
    let unit_of = |c: &str| units.iter().find(|u| u[0] == c).unwrap()[1].clone();
    for (column, unit) in [
        ("log_utime", "us"),
        ("utime", "us"),
        ("host_utime", "us"),
        ("seq", ""),
        ("arms1_position_x", "m"),
        ("arms1_joint_position_j1", "rad"),
        ("arms1_jacobian_r3_c2", "m/rad"),
        ("arms1_jacobian_r4_c1", "1"),
        ("arms1_arm_flag_names", ""),
    ] {
        assert_eq!(unit_of(column), unit, "{column}");
    }

    let (h, rows) = read_csv(&csv, "MODULE_STATUS");
    let r = &rows[0];
    assert_eq!(cell(&h, r, "name"), status.name);
    // Counters as columns, named after the counters.
    assert_eq!(cell(&h, r, "counter_a,b"), "-1");
    assert_eq!(cell(&h, r, "counter_line\nbreak"), i64::MAX.to_string());
    assert!(!h.iter().any(|c| c.starts_with("counter_name")), "{h:?}");
    assert_eq!(cell(&h, r, "held"), "1");
    assert_eq!(cell(&h, r, "uptime").parse::<f64>().unwrap(), status.uptime);

    let (h, rows) = read_csv(&csv, "LEFT_ARM_COMMAND");
    assert_eq!(rows.len(), 2);
    assert_eq!(cell(&h, &rows[0], "velocity_j1"), "0.5");
    assert_eq!(
        cell(&h, &rows[0], "velocity_j3"),
        "",
        "a shorter array leaves cells empty"
    );
    assert_eq!(
        cell(&h, &rows[1], "velocity_j1").parse::<f64>().unwrap(),
        -1e-9
    );
    assert_eq!(cell(&h, &rows[1], "velocity_j3"), "3.5");

    // Without the run's scenario (no LAUNCH_CONFIG) components and edges are numbered; the
    // placeholder is left out.
    let (h, rows) = read_csv(&csv, "PLANNER_STATUS");
    assert_eq!(rows.len(), 1, "the seq -1 placeholder is left out");
    let r = &rows[0];
    assert_eq!(cell(&h, r, "seq"), "3");
    assert_eq!(cell(&h, r, "e2"), "-0.5");
    assert_eq!(cell(&h, r, "goal_distance2"), "0.25");
    assert_eq!(cell(&h, r, "clearance1"), "0.75");
    assert_eq!(cell(&h, r, "flag_bits"), "96");
    assert_eq!(cell(&h, r, "flag_names"), "GOAL_REACHED|HELD");
    assert!(out.contains("1 placeholders (seq -1) left out"), "{out}");
    for channel in [
        "EE_STATE",
        "MODULE_STATUS",
        "LEFT_ARM_COMMAND",
        "PLANNER_STATUS",
    ] {
        let (h, _) = read_csv(&csv, channel);
        for shadow in ["flags", "mode"] {
            assert!(!h.iter().any(|c| c == shadow), "{channel}: {h:?}");
        }
    }

    // --channels (whole names) and --fields (anywhere in a column name).
    let picked = dir.path().join("picked");
    let (code, picked_out, picked_err) = run(
        &[
            "export",
            log.to_str().unwrap(),
            "--csv",
            picked.to_str().unwrap(),
            "--channels",
            "EE_STATE|PLANNER_STAT",
            "--fields",
            "position_x|flag",
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{picked_out}\n{picked_err}");
    let (h, rows) = read_csv(&picked, "EE_STATE");
    assert_eq!(
        h,
        [
            "log_utime",
            "arms1_arm_flag_bits",
            "arms1_arm_flag_names",
            "arms1_position_x"
        ]
    );
    assert_eq!(rows[0][3].parse::<f64>().unwrap(), arm.position[0]);
    let files: Vec<String> = std::fs::read_dir(&picked)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !files.iter().any(|f| f.starts_with("PLANNER_STATUS")),
        "a partial name does not match: {files:?}"
    );
    assert_eq!(files.len(), 2, "{files:?}");
    let (code, _, bad_regex) = run(
        &[
            "export",
            log.to_str().unwrap(),
            "--csv",
            picked.to_str().unwrap(),
            "--fields",
            "(",
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, 2, "{bad_regex}");
    assert!(bad_regex.contains("--fields"), "{bad_regex}");

    assert!(
        !csv.join("NOT_OURS.csv").exists(),
        "no file for a channel of no stack type"
    );
    assert!(out.contains("NOT_OURS"), "but it is reported:\n{out}");
}

#[test]
fn export_of_a_recorded_run_matches_the_decoded_messages() {
    let log = exp1_log();
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = run(
        &[
            "export",
            log.to_str().unwrap(),
            "--csv",
            dir.path().to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(code, 0, "{out}\n{err}");
    let evs = events(&log);
    let states: Vec<(&lcm::Event, EeState)> = evs
        .iter()
        .filter(|e| e.channel == "EE_STATE")
        .map(|e| (e, EeState::decode(&e.data).unwrap()))
        .collect();
    let (h, rows) = read_csv(dir.path(), "EE_STATE");
    assert_eq!(rows.len(), states.len());
    // The first, a middle one and the last: every number, bit for bit.
    for k in [0, states.len() / 2, states.len() - 1] {
        let (ev, s) = &states[k];
        let r = &rows[k];
        assert_eq!(cell(&h, r, "log_utime"), ev.timestamp.to_string());
        assert_eq!(cell(&h, r, "seq"), s.seq.to_string());
        for (i, a) in s.arms.iter().enumerate() {
            let f = |name: String| cell(&h, r, &name).parse::<f64>().unwrap().to_bits();
            let arm = i + 1;
            for (c, axis) in ["x", "y", "z"].iter().enumerate() {
                assert_eq!(
                    f(format!("arms{arm}_position_{axis}")),
                    a.position[c].to_bits()
                );
            }
            for (j, q) in a.joint_position.iter().enumerate() {
                assert_eq!(
                    f(format!("arms{arm}_joint_position_j{}", j + 1)),
                    q.to_bits()
                );
            }
            for (row, values) in a.jacobian.iter().enumerate() {
                for (j, v) in values.iter().enumerate() {
                    let name = format!("arms{arm}_jacobian_r{}_c{}", row + 1, j + 1);
                    assert_eq!(f(name), v.to_bits());
                }
            }
        }
    }
    // The planner's own names from the recorded scenario (two planar agents, one obstacle:
    // as its simulate CSV), the placeholders left out, the flags named.
    let statuses: Vec<(&lcm::Event, PlannerStatus)> = evs
        .iter()
        .filter(|e| e.channel == "PLANNER_STATUS")
        .map(|e| (e, PlannerStatus::decode(&e.data).unwrap()))
        .filter(|(_, s)| s.seq != -1)
        .collect();
    let (h, rows) = read_csv(dir.path(), "PLANNER_STATUS");
    assert_eq!(rows.len(), statuses.len());
    let components = ["12_x", "12_y", "21_x", "21_y"];
    let edges = ["agent1_agent2", "agent1_obstacle1", "agent2_obstacle1"];
    for k in [0, statuses.len() / 2, statuses.len() - 1] {
        let (ev, s) = &statuses[k];
        let r = &rows[k];
        assert_eq!(cell(&h, r, "log_utime"), ev.timestamp.to_string());
        let f = |name: String| cell(&h, r, &name).parse::<f64>().unwrap().to_bits();
        for (m, c) in components.iter().enumerate() {
            assert_eq!(f(format!("e{c}")), s.e[m].to_bits(), "e{c}");
            assert_eq!(f(format!("rho{c}")), s.rho[m].to_bits(), "rho{c}");
            assert_eq!(f(format!("margin_m{c}")), s.margin_m[m].to_bits());
        }
        for (i, e) in edges.iter().enumerate() {
            assert_eq!(f(format!("clearance_{e}")), s.clearance[i].to_bits());
        }
        assert_eq!(f("goal_distance2".into()), s.goal_distance[1].to_bits());
        assert_eq!(cell(&h, r, "flag_bits"), s.flags.to_string());
        let named: Vec<&str> = cell(&h, r, "flag_names")
            .split('|')
            .filter(|n| !n.is_empty())
            .collect();
        assert_eq!(named.len(), s.flags.count_ones() as usize, "{named:?}");
        assert_eq!(
            named.contains(&"NEGLIGIBLE_SPEED"),
            s.flags & PlannerStatus::FLAG_NEGLIGIBLE_SPEED != 0
        );
    }
    for channel in ["PLANNER_STATUS", "LEFT_ARM_STATUS", "LAUNCH_CONFIG"] {
        assert!(
            dir.path().join(format!("{channel}.csv")).exists(),
            "{channel}"
        );
    }
}

// ---------------------------------------------------------------------------------------
// launch/replay.ron

#[test]
fn the_replay_launch_file_is_valid() {
    ensure_modules();
    let launch = repo().join("launch/replay.ron");
    let (code, out, err) = run(
        &["launch", "--check", launch.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{out}\n{err}");
}

// ---------------------------------------------------------------------------------------
// damaged logs

/// The bytes of the first `n` events of `log` (an undamaged prefix of a real recording).
fn log_prefix(log: &Path, n: usize) -> (Vec<u8>, Vec<usize>) {
    let bytes = std::fs::read(log).unwrap();
    let mut starts = Vec::new();
    let mut at = 0;
    for ev in events(log).iter().take(n) {
        starts.push(at);
        at += lcm::logreader::HEADER_LEN as usize + ev.channel.len() + ev.data.len();
    }
    (bytes[..at].to_vec(), starts)
}

/// xorshift64: reproducible damage without a dependency.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n as u64) as usize
    }
}

/// liblcm 1.3.1's reader segfaults on an event length of 0x7FFFFFFF. Every tool reading
/// logs, on that and on other damage of a real recording (lengths, truncations, bit flips):
/// an exit code (0 with a warning for the partial result, or an error), never a signal or
/// a panic.
#[test]
fn export_replay_and_plot_on_damaged_logs_exit_with_a_warning_or_an_error_never_a_signal() {
    let (clean, starts) = log_prefix(&exp1_log(), 3000);
    let set_u32 = |bytes: &mut Vec<u8>, event: usize, field: usize, value: u32| {
        let at = starts[event] + field;
        bytes[at..at + 4].copy_from_slice(&value.to_be_bytes());
    };
    const CHANNEL_LEN: usize = 20;
    const DATA_LEN: usize = 24;
    let n = starts.len();
    // (name, bytes, whether the damage is detectable in the framing)
    let mut variants: Vec<(String, Vec<u8>, bool)> = Vec::new();
    for (event, field, value) in [
        (n / 2, DATA_LEN, 0x7FFF_FFFF),
        (n - 1, DATA_LEN, 0x7FFF_FFFF),
        (n / 3, DATA_LEN, 0x7FFF_FFFE),
        (2 * n / 3, DATA_LEN, 0xFFFF_FFFF),
        (n / 4, CHANNEL_LEN, 0x7FFF_FFFF),
    ] {
        let mut bytes = clean.clone();
        set_u32(&mut bytes, event, field, value);
        variants.push((
            format!("event {event} field {field} = {value:#x}"),
            bytes,
            true,
        ));
    }
    let mut rng = Rng(0x5eed_1e55_0bad_f00d);
    for _ in 0..3 {
        // Cut inside an event (not at its start: that is a shorter undamaged log).
        let cut = loop {
            let cut = rng.below(clean.len());
            if !starts.contains(&cut) {
                break cut;
            }
        };
        variants.push((format!("cut at byte {cut}"), clean[..cut].to_vec(), true));
    }
    for k in 0..3 {
        let mut bytes = clean.clone();
        let flips: Vec<usize> = (0..16).map(|_| rng.below(bytes.len())).collect();
        for &at in &flips {
            bytes[at] ^= 1 << rng.below(8);
        }
        variants.push((format!("bit flips {k} at {flips:?}"), bytes, false));
    }

    let dir = tempfile::tempdir().unwrap();
    for (i, (name, bytes, detectable)) in variants.iter().enumerate() {
        let log = dir.path().join(format!("damaged-{i}.lcmlog"));
        std::fs::write(&log, bytes).unwrap();
        let log = log.to_str().unwrap();
        let csv = dir.path().join(format!("csv-{i}"));
        let plots = dir.path().join(format!("plots-{i}"));
        for args in [
            vec!["export", "--csv", csv.to_str().unwrap(), log],
            vec!["replay", log],
            vec!["plot", log, "--out", plots.to_str().unwrap()],
        ] {
            let (code, out, err) = run(&args, Duration::from_secs(60));
            let what = format!("{name}: dualarm {args:?} exited {code}\n{out}\n{err}");
            // `run` gives -1 for a process ended by a signal; 101 is a panic.
            assert!(matches!(code, 0..=2), "{what}");
            assert!(!err.contains("panicked"), "{what}");
            // A result from a damaged log says that it is partial, and where.
            if *detectable && code == 0 {
                assert!(
                    err.contains(&format!("warning: {log}: byte ")),
                    "the skipped damage is reported: {what}"
                );
            }
            if code == 2 || (code == 1 && args[0] != "replay") {
                assert!(err.contains("error"), "{what}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// the README's bus replay

/// The stack ids of the stack messages in a log (LAUNCH_STATUS and MODULE_STATUS of the run).
fn module_stacks(path: &Path) -> Vec<i64> {
    let mut ids: Vec<i64> = events(path)
        .iter()
        .filter(|e| e.channel == "MODULE_STATUS")
        .filter_map(|e| ModuleStatus::decode(&e.data).ok())
        .map(|s| s.stack_id)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// README "Debugging a run": a recorded thesis-sim run's EE_STATE played by the stock
/// lcm-logplayer into `launch/replay.ron` launched with `--stack-id-from` the log. The replay
/// stack takes the log's stack id, so its planner answers the played states (a stack of its
/// own would drop every one as `foreign_stack`) and the run ends at the goal, as recorded.
#[test]
fn the_bus_replay_with_lcm_logplayer_adopts_the_logs_stack() {
    ensure_modules();
    let dir = tempfile::tempdir().unwrap();
    let run_log = dir.path().join("run.lcmlog");
    let (code, out, err) = run(
        &[
            "launch",
            repo().join("launch/sim.ron").to_str().unwrap(),
            "--record",
            run_log.to_str().unwrap(),
            "--lcm-url",
            &unique_url(),
            "--quiet",
            "--log-dir",
            dir.path().to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    assert_eq!(code, 0, "recording thesis-sim\n{out}\n{err}");
    let recorded = module_stacks(&run_log);
    assert_eq!(recorded.len(), 1, "one stack recorded: {recorded:?}");

    let url = unique_url();
    let bus = Lcm::new(Some(&url)).unwrap();
    let running = std::rc::Rc::new(std::cell::RefCell::new(Vec::<ModuleStatus>::new()));
    let r = running.clone();
    let _sub = bus
        .subscribe("MODULE_STATUS", move |_: &str, s: ModuleStatus| {
            r.borrow_mut().push(s)
        })
        .unwrap();
    let replayed = dir.path().join("replayed.lcmlog");
    let (stdout, stderr) = (dir.path().join("stdout"), dir.path().join("stderr"));
    let mut launcher = Guarded::spawn(
        Command::new(dualarm())
            .args(["launch", repo().join("launch/replay.ron").to_str().unwrap()])
            .args([
                "--lcm-url",
                &url,
                "--stack-id-from",
                run_log.to_str().unwrap(),
            ])
            .args([
                "--record",
                replayed.to_str().unwrap(),
                "--quiet",
                "--log-dir",
            ])
            .arg(dir.path())
            .current_dir(dir.path())
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(File::create(&stdout).unwrap())
            .stderr(File::create(&stderr).unwrap()),
    );
    // "once it reports 2 of 2 processes Running".
    let end = Instant::now() + Duration::from_secs(60);
    while Instant::now() < end {
        bus.handle_timeout(Duration::from_millis(50)).unwrap();
        let r = running.borrow();
        let up = ["planner", "joint-resolution"].iter().all(|name| {
            r.iter().any(|s| {
                s.name == *name
                    && s.state == ModuleStatus::STATE_RUNNING
                    && s.stack_id == recorded[0]
            })
        });
        if up {
            break;
        }
    }
    assert!(
        Instant::now() < end,
        "the replay stack's modules are not Running with the log's stack id {}: {:?}",
        recorded[0],
        running
            .borrow()
            .iter()
            .map(|s| (&s.name, s.stack_id))
            .collect::<Vec<_>>()
    );
    let mut player = Guarded::spawn(
        Command::new("lcm-logplayer")
            .args(["-e", "^EE_STATE$", "-l", &url])
            .arg(&run_log)
            .stdout(Stdio::null()),
    );
    assert_eq!(player.wait(Duration::from_secs(120), "lcm-logplayer"), 0);
    let code = launcher.wait(Duration::from_secs(60), "the replay launch");
    let said = || {
        format!(
            "{}\n{}",
            std::fs::read_to_string(&stdout).unwrap_or_default(),
            std::fs::read_to_string(&stderr).unwrap_or_default()
        )
    };
    assert_eq!(code, 0, "the replay ends at GoalReached\n{}", said());
    assert_eq!(
        module_stacks(&replayed),
        recorded,
        "one stack, the recorded one"
    );
    let answers = events(&replayed)
        .iter()
        .filter(|e| e.channel == "EE_VELOCITY_COMMAND")
        .count();
    let states = events(&run_log)
        .iter()
        .filter(|e| e.channel == "EE_STATE")
        .count();
    // UDP on a loaded machine may drop a few played states; nearly all are answered.
    assert!(
        answers * 100 >= states * 99,
        "{answers} answers to {states} played states\n{}",
        said()
    );
}
