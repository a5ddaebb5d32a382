//! `dualarm foxglove` and `dualarm export --mcap` against a lockstep thesis-sim run, read by
//! the Foxglove reference readers: the WebSocket protocol's client (npm @foxglove/ws-protocol,
//! tests/foxglove-client/check.mjs) and the MCAP reader for Python (PyPI mcap,
//! tests/foxglove-client/check_mcap.py), both installed by scripts/setup.sh.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use dualarm_stack::run::{
    DerivedLaunch, Running, launch_recorded, recorded_log, repo_root, unique_lcm_url,
};
use lcm::LogReader;
use lcmtypes::Message;
use lcmtypes::dualarm::LaunchConfig;
use lcmtypes::header;

fn client_dir() -> PathBuf {
    let dir = repo_root().join("tests/foxglove-client");
    assert!(
        dir.join("node_modules/@foxglove/ws-protocol").exists(),
        "{}: the client is not installed (run scripts/setup.sh)",
        dir.display()
    );
    dir
}

/// A TCP port nobody listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// The channels that carried the run's stack messages in the log.
fn stack_channels(log: &Path) -> BTreeSet<String> {
    let events: Vec<_> = LogReader::open(log).expect("the log").collect();
    let stack = events
        .iter()
        .find_map(|e| {
            (e.channel == "LAUNCH_CONFIG")
                .then(|| LaunchConfig::decode(&e.data).ok())
                .flatten()
        })
        .expect("a LAUNCH_CONFIG in the log")
        .stack_id;
    events
        .iter()
        .filter(|e| header::stack_id(&e.data) == Some(stack))
        .map(|e| e.channel.clone())
        .collect()
}

/// A thesis-sim run short enough for CI: 2 s of simulated time.
fn short_run(dir: &Path) -> PathBuf {
    DerivedLaunch::from_repo("launch/sim.ron")
        .exit_when("SimTime(2.0), Duration(120.0), Fault")
        .write(dir, "sim-short")
}

fn wait_for(path: &Path, text: &str, deadline: Duration) -> bool {
    let end = Instant::now() + deadline;
    while Instant::now() < end {
        if std::fs::read_to_string(path).is_ok_and(|s| s.contains(text)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[test]
fn the_bridge_shows_every_stack_channel_and_the_arms_where_kinematics_has_them() {
    let client = client_dir();
    let dir = tempfile::tempdir().unwrap();
    let url = unique_lcm_url();
    let port = free_port().to_string();
    let bridge_dir = dir.path().join("bridge");
    std::fs::create_dir_all(&bridge_dir).unwrap();
    let mut bridge = Running::spawn_in(
        &bridge_dir,
        &[
            "foxglove",
            "--host",
            "127.0.0.1",
            "--port",
            &port,
            "--lcm-url",
            &url,
        ],
    );
    assert!(
        wait_for(
            &bridge_dir.join("stderr"),
            "serving ws://",
            Duration::from_secs(20)
        ),
        "the bridge did not start: {}",
        std::fs::read_to_string(bridge_dir.join("stderr")).unwrap_or_default()
    );
    let expected = dir.path().join("expected-channels");
    let client_err = dir.path().join("client-stderr");
    let node = Command::new("node")
        .arg(client.join("check.mjs"))
        .arg(format!("ws://127.0.0.1:{port}"))
        .arg(&expected)
        .arg(repo_root().join("lcmtypes"))
        .current_dir(&client)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&client_err).unwrap())
        .spawn()
        .expect("node (Node.js) on PATH");
    assert!(
        wait_for(&client_err, "client: connected", Duration::from_secs(20)),
        "the client did not connect: {}",
        std::fs::read_to_string(&client_err).unwrap_or_default()
    );
    let launch = short_run(dir.path());
    let finished = launch_recorded(dir.path(), &launch, &url, &[]).wait(Duration::from_secs(150));
    assert_eq!(finished.code, Some(0), "{}", finished.output());
    let channels = stack_channels(&recorded_log(dir.path()));
    assert!(
        channels.contains("LEFT_ARM_STATUS") && channels.contains("EE_STATE"),
        "{channels:?}"
    );
    let list: String = channels.iter().map(|c| format!("{c}\n")).collect();
    std::fs::write(&expected, list).unwrap();
    // A last tick for what arrived at the end, then the server closes: the client checks.
    std::thread::sleep(Duration::from_millis(300));
    assert!(bridge.running(), "the bridge ended early");
    // SAFETY: signalling the bridge process this test started.
    unsafe { libc::kill(bridge.pid(), libc::SIGTERM) };
    let bridge = bridge.wait(Duration::from_secs(30));
    assert_eq!(bridge.code, Some(0), "bridge\n{}", bridge.output());
    let out = node.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the client's checks failed:\n{stdout}\n--- client stderr\n{}\n--- bridge\n{}",
        std::fs::read_to_string(&client_err).unwrap_or_default(),
        bridge.stderr
    );
    eprintln!("{stdout}{}", bridge.stderr);
}

#[test]
fn an_mcap_export_holds_every_stack_message_of_the_log_and_the_scene() {
    let client = client_dir();
    let python = client.join("python");
    assert!(
        python.join("mcap").exists(),
        "{}: the MCAP reader is not installed (run scripts/setup.sh)",
        python.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let launch = short_run(dir.path());
    let finished =
        launch_recorded(dir.path(), &launch, &unique_lcm_url(), &[]).wait(Duration::from_secs(150));
    assert_eq!(finished.code, Some(0), "{}", finished.output());
    let log = recorded_log(dir.path());
    let mcap = dir.path().join("run.mcap");
    let export = dualarm_stack::run::dualarm(
        &[
            "export",
            log.to_str().unwrap(),
            "--mcap",
            mcap.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(export.code, Some(0), "{}", export.output());
    let out = Command::new("python3")
        .arg(client.join("check_mcap.py"))
        .arg(&mcap)
        .arg(&log)
        .env("PYTHONPATH", &python)
        .output()
        .expect("python3 on PATH");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the MCAP checks failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{stdout}{}", export.stderr);
}
