//! One launch across two computers (`launch/two-host.ron`): host `robot` (sim-arm,
//! kinematics) and host `station` (planner, joint resolution) are two network namespaces joined
//! by a veth pair, with loopback multicast off inside them, so every message between the two
//! sides crosses the veth ([`dualarm_stack::netns`]). Each side runs its own `dualarm launch
//! --host NAME`; the properties are checked from the log recorded on the robot side.
//!
//! Needs root (network namespaces) and, for the partitions, `nft`; where they cannot be made
//! the tests say why and pass without running (README, "Across two computers").

use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_stack::checks;
use dualarm_stack::compare;
use dualarm_stack::log::RunLog;
use dualarm_stack::netns::{TWO_HOST_URL, TwoHosts};
use dualarm_stack::run::{
    Finished, Running, launch_recorded, recorded_log, repo_root, unique_lcm_url,
};
use lcmtypes::dualarm::ArmStatus;

/// sim-arm's `command_timeout` (config/sim-arm/dumbo-exp1.ron) and the period of dumbo-exp1.
const COMMAND_TIMEOUT: f64 = 0.1;
const PERIOD: f64 = 0.01;

fn hosts_or_skip(test: &str, partition: bool) -> Option<TwoHosts> {
    let made = TwoHosts::new().and_then(|h| {
        if partition {
            TwoHosts::can_partition()?;
        }
        Ok(h)
    });
    match made {
        Ok(h) => Some(h),
        Err(why) => {
            eprintln!(
                "SKIPPED {test}: two network namespaces cannot be set up here: {why}. Run the \
                 tests as root with iproute2 and nftables (README, \"Across two computers\")."
            );
            None
        }
    }
}

fn launch_file() -> PathBuf {
    repo_root().join("launch").join("two-host.ron")
}

/// `dualarm launch launch/two-host.ron --host HOST --quiet --log-dir DIR EXTRA...` in `host`'s
/// namespace; the robot side records its run into `DIR/run.lcmlog`.
fn launch_on(hosts: &TwoHosts, host: &str, dir: &Path, extra: &[&str]) -> Running {
    let file = launch_file();
    let log = recorded_log(dir);
    let mut args = vec![
        "launch",
        file.to_str().unwrap(),
        "--host",
        host,
        "--quiet",
        "--log-dir",
        dir.to_str().unwrap(),
    ];
    if host == "robot" {
        args.extend(["--record", log.to_str().unwrap()]);
    }
    args.extend_from_slice(extra);
    hosts.dualarm(host, dir, &args)
}

/// Both sides started (robot first), both launchers past start-up.
struct Sides {
    robot: Running,
    station: Running,
    robot_dir: tempfile::TempDir,
    _station_dir: tempfile::TempDir,
}

/// `extra` for both launchers, `station_extra` for the station's only.
fn start_both(hosts: &TwoHosts, extra: &[&str], station_extra: &[&str]) -> Sides {
    let robot_dir = tempfile::tempdir().unwrap();
    let station_dir = tempfile::tempdir().unwrap();
    let mut robot = launch_on(hosts, "robot", robot_dir.path(), extra);
    assert!(
        robot.wait_for_output("kinematics Running", Duration::from_secs(30)),
        "the robot side did not start:\n{}",
        robot.output_so_far()
    );
    let station_args = [extra, station_extra].concat();
    let mut station = launch_on(hosts, "station", station_dir.path(), &station_args);
    for (side, r) in [("robot", &mut robot), ("station", &mut station)] {
        assert!(
            r.wait_for_output("4 of 4 processes Running", Duration::from_secs(40)),
            "{side}: not every process Running:\n{}",
            r.output_so_far()
        );
    }
    Sides {
        robot,
        station,
        robot_dir,
        _station_dir: station_dir,
    }
}

fn wait_both(sides: Sides, deadline: Duration) -> (Finished, Finished, tempfile::TempDir) {
    let robot = sides.robot.wait(deadline);
    let station = sides.station.wait(deadline);
    (robot, station, sides.robot_dir)
}

fn assert_code(f: &Finished, side: &str, code: i32) {
    assert_eq!(f.code, Some(code), "{side}: exit code\n{}", f.output());
}

fn assert_says(f: &Finished, side: &str, parts: &[&str]) {
    let out = f.output();
    let found = out.lines().any(|l| parts.iter().all(|p| l.contains(p)));
    assert!(found, "{side}: no line with all of {parts:?}\n{out}");
}

/// Every process's MODULE_STATUS names its launch host; both launchers are in one stack.
fn assert_hosts_tagged(run: &RunLog) {
    for (name, host) in [
        ("kinematics", "robot"),
        ("sim-arm", "robot"),
        ("planner", "station"),
        ("joint-resolution", "station"),
    ] {
        let statuses: Vec<_> = run
            .module_status
            .iter()
            .filter(|m| m.name == name)
            .collect();
        assert!(!statuses.is_empty(), "no MODULE_STATUS of {name}");
        assert!(
            statuses.iter().all(|m| m.host == host),
            "{name}: MODULE_STATUS host is not {host}"
        );
    }
    // A launcher's claim while it listened (Starting, no processes) is not its run.
    let stacks: std::collections::BTreeSet<(String, i64)> = run
        .launch_status
        .iter()
        .filter(|l| !l.processes.is_empty())
        .map(|l| (l.host.clone(), l.stack_id))
        .collect();
    let hosts: Vec<&str> = stacks.iter().map(|(h, _)| h.as_str()).collect();
    assert_eq!(hosts, ["robot", "station"], "launchers heard: {stacks:?}");
    let ids: std::collections::BTreeSet<i64> = stacks.iter().map(|(_, id)| *id).collect();
    assert_eq!(ids.len(), 1, "one stack: {stacks:?}");
}

#[test]
fn two_hosts_in_lockstep_reach_the_goals_with_the_one_host_runs_messages() {
    let Some(hosts) = hosts_or_skip("two_hosts_in_lockstep", false) else {
        return;
    };
    let sides = start_both(&hosts, &[], &[]);
    let (robot, station, dir) = wait_both(sides, Duration::from_secs(180));
    assert_code(&robot, "robot", 0);
    assert_code(&station, "station", 0);
    assert_says(&station, "station", &["joining stack", "running on robot"]);
    for f in [&robot, &station] {
        assert_says(f, "", &["stopping: goal reached"]);
        assert!(
            !f.output().contains("other configuration files"),
            "one checkout, one configuration:\n{}",
            f.output()
        );
    }
    let run = RunLog::read(recorded_log(dir.path())).unwrap();
    checks::assert_properties(&run, "two-host lockstep");
    assert_hosts_tagged(&run);

    // The same experiment on one host: message for message the same control loop.
    let one = tempfile::tempdir().unwrap();
    let single = launch_recorded(
        one.path(),
        &repo_root().join("launch").join("exp1.ron"),
        &unique_lcm_url(),
        &[],
    )
    .wait(Duration::from_secs(180));
    assert_eq!(single.code, Some(0), "one host:\n{}", single.output());
    let single = RunLog::read(recorded_log(one.path())).unwrap();
    let stack = run.launch_status[0].stack_id;
    let compared = compare::assert_same(
        &compare::content(&run, Some(stack)),
        &compare::content(&single, None),
        "two hosts vs one host",
    );
    eprintln!("two hosts vs one host: {compared} messages identical");
}

/// Statuses of each arm during the partition (command older than the watchdog): all
/// standing with FLAG_WATCHDOG; and no moving status with a command older than the timeout
/// and one period.
fn assert_stood_within_the_watchdog(run: &RunLog, at_least: usize) {
    for (arm, statuses) in &run.arm_status {
        let mut stale = 0;
        for s in statuses {
            let moving = s.velocity.iter().any(|v| *v != 0.0);
            if s.command_age > COMMAND_TIMEOUT + PERIOD + 1e-9 {
                stale += 1;
                assert!(
                    !moving && s.flags & ArmStatus::FLAG_WATCHDOG != 0,
                    "{arm} seq {}: command {:.3} s old, velocity {:?}, flags {:#x}",
                    s.seq,
                    s.command_age,
                    s.velocity,
                    s.flags
                );
            }
        }
        assert!(
            stale >= at_least,
            "{arm}: {stale} statuses stood on the watchdog (the partition did not bite?)"
        );
    }
}

#[test]
fn a_short_partition_in_real_time_stops_the_arms_and_the_run_goes_on_to_its_goals() {
    let Some(mut hosts) = hosts_or_skip("a_short_partition", true) else {
        return;
    };
    let sides = start_both(&hosts, &["--mode", "realtime"], &[]);
    std::thread::sleep(Duration::from_secs(10));
    hosts.partition().unwrap();
    std::thread::sleep(Duration::from_secs(3));
    hosts.heal().unwrap();
    let (robot, station, dir) = wait_both(sides, Duration::from_secs(240));
    assert_code(&robot, "robot", 0);
    assert_code(&station, "station", 0);
    assert_says(
        &robot,
        "robot",
        &["host station:", "not heard for", "network partition"],
    );
    assert_says(
        &station,
        "station",
        &["host robot:", "not heard for", "network partition"],
    );
    for (f, side, names) in [
        (
            &robot,
            "robot",
            ["host station", "planner", "joint-resolution"],
        ),
        (&station, "station", ["host robot", "kinematics", "sim-arm"]),
    ] {
        let out = f.output();
        for n in names {
            assert!(
                out.lines()
                    .any(|l| l.contains("not heard for") && l.contains(n)),
                "{side}: the partition report does not name {n}\n{out}"
            );
        }
        assert_says(f, side, &["heard again after"]);
    }
    let run = RunLog::read(recorded_log(dir.path())).unwrap();
    // 3 s without commands: 2.9 s of it past the timeout, at 100 Hz.
    assert_stood_within_the_watchdog(&run, 250);
    checks::assert_properties(&run, "two-host real time, short partition");
    assert_hosts_tagged(&run);
}

#[test]
fn a_partition_longer_than_remote_timeout_ends_both_sides_naming_what_was_lost() {
    let Some(mut hosts) = hosts_or_skip("a_long_partition", true) else {
        return;
    };
    let sides = start_both(&hosts, &["--mode", "realtime"], &[]);
    std::thread::sleep(Duration::from_secs(2));
    hosts.partition().unwrap();
    let (robot, station, dir) = wait_both(sides, Duration::from_secs(60));
    assert_code(&robot, "robot", 1);
    assert_code(&station, "station", 1);
    assert_says(
        &robot,
        "robot",
        &[
            "lost planner, joint-resolution on host station",
            "remote_timeout",
        ],
    );
    assert_says(
        &station,
        "station",
        &["lost kinematics, sim-arm on host robot", "remote_timeout"],
    );
    let run = RunLog::read(recorded_log(dir.path())).unwrap();
    assert_stood_within_the_watchdog(&run, 400);
    for (arm, statuses) in &run.arm_status {
        let last = statuses.last().unwrap();
        assert!(
            last.velocity.iter().all(|v| *v == 0.0),
            "{arm}: the last status moves: {:?}",
            last.velocity
        );
    }
}

#[test]
fn a_stop_from_one_host_stops_both_and_a_killed_planner_ends_both() {
    let Some(hosts) = hosts_or_skip("stop_and_kill", false) else {
        return;
    };
    // `dualarm stop` on the station: both launchers stop (exit 4). The station runs with a
    // gain of its own (as from a checkout that differs): each launcher names the file.
    let sides = start_both(
        &hosts,
        &[],
        &["--set", "planner.scenario.planner.gains.gain_k=0.06"],
    );
    let stop_dir = tempfile::tempdir().unwrap();
    let stop = hosts
        .dualarm(
            "station",
            stop_dir.path(),
            &[
                "stop",
                "--lcm-url",
                TWO_HOST_URL,
                "--reason",
                "two-host test",
            ],
        )
        .wait(Duration::from_secs(30));
    assert_code(&stop, "dualarm stop", 0);
    let (robot, station, _dir) = wait_both(sides, Duration::from_secs(30));
    assert_code(&robot, "robot", 4);
    assert_code(&station, "station", 4);
    for (f, side, other) in [(&robot, "robot", "station"), (&station, "station", "robot")] {
        assert_says(f, side, &["stopped by operator", "two-host test"]);
        assert_says(
            f,
            side,
            &[
                &format!("host {other}'s launcher of this stack read other configuration"),
                "dumbo-exp1.ron differs",
            ],
        );
    }

    // SIGKILL to the station's planner: both end with exit 1 naming it (and its host).
    let sides = start_both(&hosts, &[], &[]);
    let out = sides.station.output_so_far();
    let pid: i32 = out
        .lines()
        .find_map(|l| l.split("started planner (pid ").nth(1))
        .and_then(|rest| rest.split(')').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no planner pid in the station's output\n{out}"));
    // SAFETY: kill(2) on the pid the station's launcher reported for its planner.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
    let (robot, station, _dir) = wait_both(sides, Duration::from_secs(30));
    assert_code(&robot, "robot", 1);
    assert_code(&station, "station", 1);
    assert_says(
        &robot,
        "robot",
        &["required process planner on host station died", "SIGKILL"],
    );
    assert_says(
        &station,
        "station",
        &["required process planner died", "SIGKILL"],
    );
}
