//! `dualarm bench --soak` end to end, short: the stack in real time at 1 kHz in windows of
//! 2 s (a line per window, the whole run, the RSS drift, the verdict and its exit code),
//! and Ctrl-C during a soak (the stack is stopped before the bench exits 130). The verdict's
//! rule itself is unit-tested (dualarm-launcher, `soak::tests`).

use std::path::Path;
use std::time::{Duration, Instant};

use dualarm_stack::run::{Running, repo_root, unique_lcm_url};

/// The columns of the window table after the round-trip figures.
const PROCESSES: [&str; 5] = [
    "kinematics",
    "planner",
    "joint-resolution",
    "sim-arm",
    "launcher",
];

fn soak_args<'a>(url: &'a str, launch_dir: &'a str, soak: &'a str) -> Vec<&'a str> {
    vec![
        "bench",
        "--soak",
        soak,
        "--soak-window",
        "2",
        "--lcm-url",
        url,
        "--launch-dir",
        launch_dir,
        "--log-dir",
        "runs",
    ]
}

/// The pids of the soak's `pids:` line.
fn pids(stdout: &str) -> Vec<(String, i32)> {
    let line = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("pids: "))
        .unwrap_or_else(|| panic!("no pids line in\n{stdout}"));
    line.split(", ")
        .map(|p| {
            let (name, pid) = p.rsplit_once(' ').expect("name pid");
            (name.to_string(), pid.parse().expect("pid"))
        })
        .collect()
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// A window line: index, round trips, lost, p50, p99, max; per process (MiB, change).
type Row = (Vec<u64>, Vec<(f64, f64)>);

/// A window line: index, round trips, lost, p50, p99, max, then per process "MiB (+change)".
fn window_row(line: &str) -> Option<Row> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    if fields.len() != 6 + 2 * PROCESSES.len() {
        return None;
    }
    let numbers: Vec<u64> = fields[..6]
        .iter()
        .map(|f| f.parse().ok())
        .collect::<Option<_>>()?;
    let rss = fields[6..]
        .chunks(2)
        .map(|c| {
            let mib: f64 = c[0].parse().ok()?;
            let change: f64 = c[1].strip_prefix('(')?.strip_suffix(')')?.parse().ok()?;
            Some((mib, change))
        })
        .collect::<Option<_>>()?;
    Some((numbers, rss))
}

#[test]
fn a_short_soak_prints_a_line_per_window_and_passes() {
    let url = unique_lcm_url();
    let launch_dir = repo_root().join("launch/bench");
    let launch_dir = launch_dir.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = Running::spawn_in(dir.path(), &soak_args(&url, launch_dir, "6"))
        .wait(Duration::from_secs(60));
    let out = run.output();
    assert_eq!(run.code, Some(0), "{out}");
    let header = run
        .stdout
        .lines()
        .find(|l| l.trim_start().starts_with("window"))
        .unwrap_or_else(|| panic!("no header: {out}"));
    let columns: Vec<&str> = header.split_whitespace().collect();
    assert_eq!(
        columns,
        [
            "window",
            "round",
            "trips",
            "lost",
            "p50",
            "µs",
            "p99",
            "µs",
            "max",
            "µs",
            "kinematics",
            "planner",
            "joint-resolution",
            "sim-arm",
            "launcher"
        ],
        "{out}"
    );
    let rows: Vec<_> = run.stdout.lines().filter_map(window_row).collect();
    assert_eq!(rows.len(), 3, "one line per window of 2 s: {out}");
    for (k, (n, rss)) in rows.iter().enumerate() {
        let [index, trips, lost, p50, p99, max] = n[..] else {
            unreachable!()
        };
        assert_eq!(index, k as u64 + 1, "{out}");
        // 2 s at 1 kHz, two arms: 4000 round trips at most (the window's edges may shift a
        // few); on a loaded machine sim-arm's ticks come late and are skipped (overruns), so
        // fewer: the rate itself is the bench's to report, not this test's to time.
        assert!(
            (1000..=4400).contains(&trips),
            "window {index}: {trips}: {out}"
        );
        assert_eq!(lost, 0, "{out}");
        assert!(0 < p50 && p50 <= p99 && p99 <= max, "window {index}: {out}");
        for (p, (mib, change)) in PROCESSES.iter().zip(rss) {
            assert!(*mib > 1.0, "{p}: {mib} MiB: {out}");
            let (first, _) = rows[0].1[PROCESSES.iter().position(|q| q == p).unwrap()];
            assert!(
                (change - (mib - first)).abs() < 0.0015,
                "{p}: the change is since window 1: {out}"
            );
            if k == 0 {
                assert_eq!(*change, 0.0, "{out}");
            }
        }
    }
    let whole = run
        .stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("whole run: "))
        .unwrap_or_else(|| panic!("no whole-run line: {out}"));
    let whole_trips: u64 = whole.split(' ').next().unwrap().parse().unwrap();
    let windows_trips: u64 = rows.iter().map(|(n, _)| n[1]).sum();
    assert!(
        whole_trips >= windows_trips,
        "{whole_trips} < {windows_trips}: {out}"
    );
    assert!(whole.contains(", 0 lost;"), "{out}");
    let drift = run
        .stdout
        .lines()
        .find(|l| l.trim().starts_with("RSS drift after window 1"))
        .unwrap_or_else(|| panic!("no drift line: {out}"));
    for p in PROCESSES {
        assert!(
            drift.contains(&format!(" {p} +")) || drift.contains(&format!(" {p} -")),
            "{p}: {out}"
        );
    }
    assert!(
        run.stdout
            .lines()
            .last()
            .unwrap()
            .starts_with("verdict: pass"),
        "{out}"
    );
}

#[test]
fn ctrl_c_during_a_soak_stops_the_stack_before_the_bench_exits() {
    let url = unique_lcm_url();
    let launch_dir = repo_root().join("launch/bench");
    let launch_dir = launch_dir.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut running = Running::spawn_in(dir.path(), &soak_args(&url, launch_dir, "30"));
    let stdout = dir.path().join("stdout");
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !read(&stdout).lines().any(|l| window_row(l).is_some()) {
        assert!(running.running(), "the soak ended early: {}", read(&stdout));
        assert!(
            Instant::now() < deadline,
            "no window line: {}",
            read(&stdout)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let stack = pids(&read(&stdout));
    assert_eq!(stack.len(), PROCESSES.len(), "{stack:?}");
    assert!(stack.iter().all(|(_, pid)| alive(*pid)), "{stack:?}");
    // SAFETY: signalling the bench this test started (not the process group: the terminal's
    // Ctrl-C reaches the bench's group, and the launcher has a group of its own).
    unsafe { libc::kill(running.pid(), libc::SIGINT) };
    let run = running.wait(Duration::from_secs(60));
    let out = run.output();
    assert_eq!(run.code, Some(130), "{out}");
    assert!(
        run.stderr
            .contains("interrupted by SIGINT; the run in progress was stopped"),
        "{out}"
    );
    for (name, pid) in &stack {
        assert!(
            !alive(*pid),
            "{name} (pid {pid}) still runs after the bench exited: {out}"
        );
    }
    // The launcher stopped its processes in order (not killed).
    let launcher_out = read(&dir.path().join("runs/bench-stack-realtime.out"));
    assert!(
        launcher_out.contains("the launcher got SIGTERM"),
        "{launcher_out}"
    );
}
