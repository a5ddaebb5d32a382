//! The robot's stack with the arm-io driver instead of sim-arm: `launch/robot-sim-bus.ron`
//! (arm-io with `--bus sim`: each arm's CAN bus ends at a simulated PowerCube chain inside the
//! process) for dumbo-exp1 until the goals are reached, checked like the sim-arm runs from the
//! recorded messages, and its candump log checked against docs/arm-io-can.md, as the launch file
//! is and with `--sim-ack short --sim-steps buffer` (one-byte acknowledges, buffered steps); the same stack in
//! real time for a few seconds; and `launch/robot.ron` (SocketCAN) validated without hardware.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Duration;

use dualarm_stack::checks;
use dualarm_stack::log::{CanLine, RunLog, read_candump};
use dualarm_stack::run::{
    DerivedLaunch, candump_in, dualarm, launch_recorded, repo_root, unique_lcm_url,
};
use lcmtypes::dualarm::ArmStatus;

const ACTUATED: [u8; 2] = [2, 4];
const BRAKED: [u8; 5] = [1, 3, 5, 6, 7];

/// Launches `launch/robot-sim-bus.ron` in `dir` (its run folder, with the candump log, too).
fn launch(dir: &Path, extra: &[&str], deadline: Duration) -> dualarm_stack::run::Finished {
    launch_file(
        &repo_root().join("launch/robot-sim-bus.ron"),
        dir,
        extra,
        deadline,
    )
}

/// Launches `launch` in `dir`, recording the run as `dir/run.lcmlog`.
fn launch_file(
    launch: &Path,
    dir: &Path,
    extra: &[&str],
    deadline: Duration,
) -> dualarm_stack::run::Finished {
    launch_recorded(dir, launch, &unique_lcm_url(), extra).wait(deadline)
}

/// What a frame is, by the table of docs/arm-io-can.md#payload, for the frames arm-io may use with
/// the FSTEP scheme; `Err` for anything else.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Reset,
    Halt,
    HaltAll,
    Set(u8),
    Get(u8),
    Step,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dir {
    Request(u8),
    Broadcast,
    Reply(u8),
}

fn f32_at(d: &[u8], i: usize) -> f64 {
    f64::from(f32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]]))
}

/// How reset, home and halt are acknowledged (`--sim-ack`): `[cmd]` or `[cmd][0x64]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ack {
    Short,
    Long,
}

fn classify(l: &CanLine, ack: Ack) -> Result<(Dir, Kind), String> {
    let d = &l.data;
    let bad = || Err(format!("not a frame of the spec: {:03X}#{:02X?}", l.id, d));
    let value_len = |par: u8| match par {
        0x1A | 0x27 => Some(4),
        0x1D => Some(2),
        0x39 | 0x3C | 0x45 | 0x46 | 0x48 | 0x4F | 0x50 => Some(4),
        _ => None,
    };
    if l.extended {
        return bad();
    }
    let module = |base: u32| (l.id - base) as u8;
    match l.id {
        0x100 if d[..] == [0x02] => Ok((Dir::Broadcast, Kind::HaltAll)),
        0x0E1..=0x0FF => {
            let kind = match d.as_slice() {
                [0x00] => Kind::Reset,
                [0x02] => Kind::Halt,
                [0x08, par @ (0x39 | 0x45 | 0x46 | 0x48), _, _, _, _] => Kind::Set(*par),
                // FSTEP_ACK: target position, then the step's duration in ms: the measured
                // cycle time bounded to 1..1.5 periods (10..15 ms at 100 Hz, the stop bound's
                // D_max; docs/arm-io-can.md#stop-bound).
                [0x0B, 0x10, _, _, _, _, lo, hi]
                    if (10..=15).contains(&u16::from_le_bytes([*lo, *hi])) =>
                {
                    Kind::Step
                }
                _ => return bad(),
            };
            Ok((Dir::Request(module(0x0E0)), kind))
        }
        0x0C1..=0x0DF => match d.as_slice() {
            // The start-up reads the limits back: 0x48 as written, the ramp targets 0x4F/0x50.
            [
                0x0A,
                par @ (0x1A | 0x1D | 0x27 | 0x39 | 0x3C | 0x48 | 0x4F | 0x50),
            ] => Ok((Dir::Request(module(0x0C0)), Kind::Get(*par))),
            _ => bad(),
        },
        0x0A1..=0x0BF => {
            let kind = match d.as_slice() {
                [0x00, 0x64] if ack == Ack::Long => Kind::Reset,
                [0x02, 0x64] if ack == Ack::Long => Kind::Halt,
                [0x00] if ack == Ack::Short => Kind::Reset,
                [0x02] if ack == Ack::Short => Kind::Halt,
                [0x08, par, 0x64] if value_len(*par).is_some() => Kind::Set(*par),
                [0x0A, par, rest @ ..] if value_len(*par) == Some(rest.len()) => Kind::Get(*par),
                [0x0B, 0x10, _, _, _, _, _, _] => Kind::Step,
                _ => return bad(),
            };
            Ok((Dir::Reply(module(0x0A0)), kind))
        }
        _ => bad(),
    }
}

/// The candump checks of one bus; returns the number of control cycles on it.
fn check_bus(
    lines: &[&CanLine],
    iface: &str,
    serial: u32,
    last_status: &ArmStatus,
    ack: Ack,
) -> usize {
    let frames: Vec<(Dir, Kind, &CanLine)> = lines
        .iter()
        .map(|l| {
            let (dir, kind) = classify(l, ack).unwrap_or_else(|e| panic!("{iface}: {e}"));
            (dir, kind, *l)
        })
        .collect();

    // Identified first, by module 1's serial number.
    let (dir, kind, _) = frames[0];
    assert_eq!(
        (dir, kind),
        (Dir::Request(1), Kind::Get(0x1A)),
        "{iface}: starts by identifying the arm"
    );
    let (dir, kind, reply) = frames[1];
    assert_eq!((dir, kind), (Dir::Reply(1), Kind::Get(0x1A)));
    assert_eq!(
        u32::from_le_bytes(reply.data[2..6].try_into().unwrap()),
        serial,
        "{iface}"
    );

    // Every request answered once, in order, by its module, with its kind.
    let mut outstanding: BTreeMap<u8, VecDeque<Kind>> = BTreeMap::new();
    for (dir, kind, l) in &frames {
        match dir {
            Dir::Request(m) => outstanding.entry(*m).or_default().push_back(*kind),
            Dir::Reply(m) => {
                let asked = outstanding.get_mut(m).and_then(VecDeque::pop_front);
                assert_eq!(
                    asked,
                    Some(*kind),
                    "{iface}: reply {l:?} answers nothing asked"
                );
            }
            Dir::Broadcast => {}
        }
    }
    assert!(
        outstanding.values().all(VecDeque::is_empty),
        "{iface}: unanswered {outstanding:?}"
    );

    // Braked joints never get a motion command (it would release their brake).
    for (dir, kind, _) in &frames {
        if let (Dir::Request(m), Kind::Step) = (dir, kind) {
            assert!(ACTUATED.contains(m), "{iface}: braked module {m} commanded");
        }
    }

    // The cycles: lockstep stamps every frame of a cycle with its simulated time. The first
    // time also holds the start-up, the last one the halts of the stop.
    let mut cycles: Vec<Vec<(Dir, Kind, &CanLine)>> = Vec::new();
    for f in &frames {
        match cycles.last_mut() {
            Some(c) if c[0].2.time_us == f.2.time_us => c.push(*f),
            _ => cycles.push(vec![*f]),
        }
    }
    let one_cycle: Vec<(Dir, Kind)> = (1..=7u8)
        .map(|m| {
            (
                Dir::Request(m),
                if ACTUATED.contains(&m) {
                    Kind::Step
                } else {
                    Kind::Get(0x3C)
                },
            )
        })
        .collect();
    let requests = |c: &[(Dir, Kind, &CanLine)]| -> Vec<(Dir, Kind)> {
        c.iter()
            .filter(|(d, _, _)| !matches!(d, Dir::Reply(_)))
            .map(|(d, k, _)| (*d, *k))
            .collect()
    };
    let n = cycles.len();
    for (k, c) in cycles.iter().enumerate() {
        let r = requests(c);
        let cycle = match k {
            0 => &r[r.len() - 7..],
            k if k == n - 1 => &r[..7],
            _ => &r[..],
        };
        assert_eq!(
            cycle,
            &one_cycle[..],
            "{iface}: cycle {k} at {} µs",
            c[0].2.time_us
        );
        if k > 0 && k < n - 1 {
            assert_eq!(
                c.len(),
                14,
                "{iface}: cycle {k}: 7 commands, 7 replies, nothing else"
            );
            assert_eq!(
                c[0].2.time_us - cycles[k - 1][0].2.time_us,
                10_000,
                "{iface}: 100 Hz"
            );
        }
    }
    // The stop: halt-all, then each module's own halt.
    let last = requests(&cycles[n - 1]);
    let mut halts = vec![(Dir::Broadcast, Kind::HaltAll)];
    halts.extend((1..=7u8).map(|m| (Dir::Request(m), Kind::Halt)));
    assert_eq!(
        &last[7..],
        &halts[..],
        "{iface}: stopped by halting every module"
    );
    for m in BRAKED {
        let halted_at_start = requests(&cycles[0]).contains(&(Dir::Request(m), Kind::Halt));
        assert!(
            halted_at_start,
            "{iface}: braked module {m} halted at start-up"
        );
    }

    // The last status is what the last cycle's replies said (joint = sign · module, sign −1
    // except module 2), to f32 precision.
    for (dir, kind, l) in &cycles[n - 1] {
        let position = match (dir, kind) {
            (Dir::Reply(m), Kind::Step) | (Dir::Reply(m), Kind::Get(0x3C)) => {
                let p = f32_at(&l.data, 2);
                (*m, if *m == 2 { p } else { -p })
            }
            _ => continue,
        };
        let q = last_status.position[usize::from(position.0) - 1];
        assert!(
            (q - position.1).abs() < 1e-6,
            "{iface}: module {}: status {q}, bus {}",
            position.0,
            position.1
        );
    }
    n
}

/// What a goal run's simulated chain did, besides the properties every such run has.
struct GoalRun {
    /// MODULE_STATUS counters of arm-io at the end: steps_in_progress, steps_buffer_full.
    steps_in_progress: i64,
    steps_buffer_full: i64,
}

#[test]
fn robot_stack_on_the_simulated_bus_reaches_the_goals_of_experiment_1() {
    // The launch file as it is: the chain acknowledges in two bytes and replaces steps.
    let dir = tempfile::tempdir().unwrap();
    let finished = launch(dir.path(), &[], Duration::from_secs(240));
    let run = goal_run(dir.path(), &finished, Ack::Long);
    // A module that replaces steps never has one waiting (short state 0x80).
    assert_eq!(run.steps_buffer_full, 0);
}

#[test]
fn robot_stack_reaches_the_goals_with_one_byte_acknowledges_and_buffered_steps() {
    // `--sim-ack short`: resets and halts acknowledged as `[cmd]` (golems/pcio-sns's form);
    // `--sim-steps buffer`: a step arriving during another waits behind it (RobWork's).
    let dir = tempfile::tempdir().unwrap();
    let launch = DerivedLaunch::from_repo("launch/robot-sim-bus.ron")
        .args("arm-io", &["--sim-ack", "short", "--sim-steps", "buffer"])
        .write(dir.path(), "short-ack-buffered");
    let finished = launch_file(&launch, dir.path(), &[], Duration::from_secs(240));
    let run = goal_run(dir.path(), &finished, Ack::Short);
    // The modules said they had a step in progress when the next came (the reply's 0x40), and
    // buffered: some step found another waiting (0x80), which a replacing module never reports.
    assert!(run.steps_in_progress > 1000, "{}", run.steps_in_progress);
    assert!(run.steps_buffer_full > 0, "{}", run.steps_buffer_full);
    eprintln!(
        "buffered: steps_in_progress {}, steps_buffer_full {}",
        run.steps_in_progress, run.steps_buffer_full
    );
}

/// The checks of a robot-sim-bus run to the goals in `dir`, its candump acknowledges as `ack`.
fn goal_run(dir: &Path, finished: &dualarm_stack::run::Finished, ack: Ack) -> GoalRun {
    assert_eq!(
        finished.code,
        Some(0),
        "the launch must end by reaching the goal\n{}",
        finished.output()
    );

    let run = RunLog::read(dir.join("run.lcmlog")).unwrap();
    assert_eq!(run.decode_errors, 0);
    let scenario = run.scenario().expect("scenario from LAUNCH_CONFIG");
    assert_eq!(scenario.name(), "dumbo-exp1");

    // The properties of the sim-arm runs (tests/thesis_runs.rs).
    let formation = checks::formation(&run, &scenario);
    assert!(formation.samples > 1000, "{} states", formation.samples);
    assert!(
        formation.violation.is_none(),
        "formation error left its bound: {}",
        formation.violation.as_deref().unwrap_or("")
    );
    let tolerance = scenario.spec.planner.options.goal_tolerance;
    let goal_time = checks::goal_time(&run, &scenario, tolerance).expect("goals reached");
    // sim-arm: about 110 s. FSTEP tracks T/(T + P) = 0.92 of each command, one period late.
    assert!((100.0..140.0).contains(&goal_time), "goal at {goal_time} s");
    let clearances = checks::clearances(&run, &scenario);
    assert!(
        clearances.0 > 0.0 && clearances.1 > 0.0,
        "collision: {clearances:?}"
    );
    let limits = checks::joint_limits(&run, &scenario);
    assert!(limits.commands > 1000 && limits.statuses > 1000);
    assert!(limits.violations.is_empty(), "{:#?}", limits.violations);

    // arm-io's statuses: lockstep, never faulted, one seq per cycle.
    let mut seqs = Vec::new();
    for (arm, statuses) in &run.arm_status {
        assert!(
            statuses.iter().all(|s| s.mode == ArmStatus::MODE_LOCKSTEP),
            "{arm}"
        );
        assert!(
            statuses
                .iter()
                .all(|s| s.flags & ArmStatus::FLAG_FAULT == 0),
            "{arm}"
        );
        let mut s: Vec<i64> = statuses.iter().map(|s| s.seq).collect();
        s.dedup();
        assert!(
            s.windows(2).all(|w| w[1] == w[0] + 1),
            "{arm}: seqs contiguous"
        );
        seqs.push(s.len());
    }
    assert_eq!(seqs.len(), 2);
    let last = |arm: &str| -> ArmStatus {
        run.arm_status[arm]
            .iter()
            .max_by_key(|s| s.seq)
            .unwrap()
            .clone()
    };
    let (left, right) = (last("left_arm"), last("right_arm"));
    // 7 modules at 100 Hz: 2 FSTEP and 5 position polls per cycle, with their replies.
    assert!(
        (0.25..0.35).contains(&left.bus_load),
        "bus load {}",
        left.bus_load
    );

    // The bus: only the spec's frames, one command per module per cycle, a cycle per status.
    let log = read_candump(candump_in(dir)).unwrap();
    let on = |iface: &str| -> Vec<&CanLine> { log.iter().filter(|l| l.iface == iface).collect() };
    assert_eq!(
        on("can0").len() + on("can1").len(),
        log.len(),
        "only the two arms' buses"
    );
    let cycles_left = check_bus(&on("can0"), "can0", 41261, &left, ack);
    let cycles_right = check_bus(&on("can1"), "can1", 41253, &right, ack);
    assert_eq!(
        (cycles_left, cycles_right),
        (seqs[0], seqs[1]),
        "one cycle per status"
    );
    eprintln!(
        "robot-sim-bus: goals within {tolerance} m at t = {goal_time:.3} s; formation min margin {:.4}; \
         clearances {:.4} / {:.4} m; {} cycles per bus, {} frames, bus load {:.1} %; wall {:.1} s",
        formation.min_margin,
        clearances.0,
        clearances.1,
        cycles_left,
        log.len(),
        100.0 * left.bus_load,
        finished.elapsed.as_secs_f64()
    );
    let counter = |name: &str| -> i64 {
        let m = run
            .module_status
            .iter()
            .rfind(|m| m.name == "arm-io")
            .expect("arm-io's MODULE_STATUS");
        let i = m.counter_name.iter().position(|n| n == name).expect(name);
        m.counter_value[i]
    };
    GoalRun {
        steps_in_progress: counter("steps_in_progress"),
        steps_buffer_full: counter("steps_buffer_full"),
    }
}

#[test]
fn robot_stack_on_the_simulated_bus_runs_in_real_time() {
    // A few seconds of experiment 1 at 100 Hz wall time, then the launcher is stopped.
    let dir = tempfile::tempdir().unwrap();
    let finished = launch(dir.path(), &["--mode", "realtime"], Duration::from_secs(7));
    assert_eq!(
        finished.code,
        None,
        "still running at the deadline\n{}",
        finished.output()
    );
    let run = RunLog::read(dir.path().join("run.lcmlog")).unwrap();
    assert_eq!(run.decode_errors, 0);
    let scenario = run.scenario().unwrap();
    for (arm, statuses) in &run.arm_status {
        // 100 Hz nominal; a loaded machine may fall behind, never this far.
        assert!(statuses.len() > 300, "{arm}: {} statuses", statuses.len());
        assert!(statuses.iter().all(|s| s.mode == ArmStatus::MODE_REALTIME));
        assert!(
            statuses
                .iter()
                .all(|s| s.flags & ArmStatus::FLAG_FAULT == 0),
            "{arm}"
        );
        assert!(
            statuses.windows(2).all(|w| w[1].seq == w[0].seq + 1),
            "{arm}: one status per cycle"
        );
        let mut dt: Vec<i64> = statuses
            .windows(2)
            .map(|w| w[1].utime - w[0].utime)
            .collect();
        dt.sort_unstable();
        let median = dt[dt.len() / 2];
        assert!(
            (9_000..11_000).contains(&median),
            "{arm}: median period {median} µs"
        );
        let moving = statuses
            .iter()
            .filter(|s| s.flags & ArmStatus::FLAG_WAITING_FIRST_COMMAND == 0)
            .count();
        assert!(moving > 200, "{arm}: commanded in {moving} statuses");
    }
    let formation = checks::formation(&run, &scenario);
    assert!(formation.samples > 200, "{}", formation.samples);
    assert!(
        formation.violation.is_none(),
        "{}",
        formation.violation.as_deref().unwrap_or("")
    );
    let limits = checks::joint_limits(&run, &scenario);
    assert!(limits.violations.is_empty(), "{:#?}", limits.violations);
    // Real time stamps the candump log with the wall clock; the run ended with every module halted.
    let log = read_candump(candump_in(dir.path())).unwrap();
    for iface in ["can0", "can1"] {
        let lines: Vec<&CanLine> = log.iter().filter(|l| l.iface == iface).collect();
        assert!(
            lines.iter().all(|l| classify(l, Ack::Long).is_ok()),
            "{iface}: only the spec's frames"
        );
        assert!(
            lines[0].time_us > 1_600_000_000_000_000,
            "{iface}: Unix time"
        );
        let tail: Vec<(u32, Vec<u8>)> = lines
            .iter()
            .filter(|l| l.id == 0x100 || (0x0E1..=0x0E7).contains(&l.id))
            .map(|l| (l.id, l.data.clone()))
            .rev()
            .take(8)
            .collect();
        assert!(
            tail.iter().all(|(_, d)| d[..] == [0x02]),
            "{iface}: ends halted: {tail:02X?}"
        );
    }
}

#[test]
fn the_hardware_launch_file_validates_without_hardware() {
    let launch = repo_root().join("launch/robot.ron");
    let finished = dualarm(
        &["launch", "--check", launch.to_str().unwrap()],
        Duration::from_secs(60),
    );
    assert_eq!(finished.code, Some(0), "{}", finished.output());
    assert!(
        finished.stdout.contains("dualarm-arm-io"),
        "{}",
        finished.output()
    );
    assert!(
        finished.stdout.contains("config/arm-io/dumbo-exp1.ron"),
        "{}",
        finished.output()
    );
    assert!(
        finished.stdout.contains("(realtime)"),
        "{}",
        finished.output()
    );
}
