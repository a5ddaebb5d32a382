//! The FSTEP stop bound in real time (issue 16, docs/arm-io-can.md#stop-bound): exp1 on the
//! simulated bus (`launch/robot-sim-bus.ron`, `--mode realtime`), once with the modules replacing
//! a step that arrives during another (`--sim-steps replace`) and once buffering it behind the one
//! in progress (`--sim-steps buffer`). In each run the commands stop twice, at seeded cycles: a
//! STACK_CONTROL hold (`dualarm hold`; then `dualarm resume`), and joint-resolution killed with
//! SIGKILL (not required here, so the run goes on and arm-io's command watchdog holds the joints).
//! After each stop every joint is at rest within 4·D_max of its last moving step command and
//! within 3·v_max·D_max of the last position it reported: from the candump log (the step frames'
//! times and targets, the replies' positions and short states) and from the arms' statuses.

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use dualarm_stack::listen::{Heard, Listener};
use dualarm_stack::log::{CanLine, RunLog, read_candump};
use dualarm_stack::run::{DerivedLaunch, candump_in, launch_recorded, operator, unique_lcm_url};
use lcmtypes::dualarm::ArmStatus;

/// The longest step: 1.5 periods at 100 Hz.
const D_MAX: f64 = 0.015;
const ACTUATED: [u8; 2] = [2, 4];
/// Commands stopped for this long (wall time) before the run goes on: far beyond 4·D_max.
const STOPPED_FOR: Duration = Duration::from_millis(400);
/// A stretch of at least this many steps to one target is a standstill after a stop.
const STANDING_STEPS: usize = 20;
/// The seed of the cycles at which the commands stop (splitmix64).
const SEED: u64 = 16;

fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn left_seq(h: &Heard) -> i64 {
    h.arms.get("LEFT_ARM_STATUS").map_or(-1, |s| s.seq)
}

fn all_arms(h: &Heard, flag: i32) -> bool {
    h.arms.len() == 2 && h.arms.values().all(|s| s.flags & flag != 0)
}

fn moving(h: &Heard) -> bool {
    h.arms.len() == 2
        && h.arms.values().all(|s| {
            s.flags & (ArmStatus::FLAG_WAITING_FIRST_COMMAND | ArmStatus::FLAG_HELD) == 0
                && s.velocity.iter().any(|v| *v != 0.0)
        })
}

/// One request of a cycle and its reply, per module.
#[derive(Debug, Clone, Copy)]
struct Exchange {
    time_us: u64,
    /// A step's target (module coordinates); `None` for a position poll.
    target: Option<f64>,
    /// The reply: position, and the short state of a motion reply.
    reply: Option<(f64, Option<u8>)>,
}

/// Each module's steps and polls of one bus, with their replies (in order per module).
fn exchanges(lines: &[&CanLine]) -> BTreeMap<u8, Vec<Exchange>> {
    let mut by_module: BTreeMap<u8, Vec<Exchange>> = BTreeMap::new();
    let mut open: BTreeMap<(u8, bool), VecDeque<usize>> = BTreeMap::new();
    for l in lines {
        let poll = l.command_module().is_none()
            && (0x0C1..=0x0DF).contains(&l.id)
            && !l.extended
            && l.data[..] == [0x0A, 0x3C];
        if let Some((m, target, _)) = l.step() {
            let list = by_module.entry(m).or_default();
            open.entry((m, true)).or_default().push_back(list.len());
            list.push(Exchange {
                time_us: l.time_us,
                target: Some(target),
                reply: None,
            });
        } else if poll {
            let m = (l.id - 0x0C0) as u8;
            let list = by_module.entry(m).or_default();
            open.entry((m, false)).or_default().push_back(list.len());
            list.push(Exchange {
                time_us: l.time_us,
                target: None,
                reply: None,
            });
        } else if let Some((m, p, state)) = l.motion_reply() {
            if let Some(i) = open.get_mut(&(m, true)).and_then(VecDeque::pop_front) {
                by_module.get_mut(&m).unwrap()[i].reply = Some((p, Some(state)));
            }
        } else if let Some((m, p)) = l.position_reply()
            && let Some(i) = open.get_mut(&(m, false)).and_then(VecDeque::pop_front)
        {
            by_module.get_mut(&m).unwrap()[i].reply = Some((p, None));
        }
    }
    by_module
}

/// What one stop showed for one joint.
#[derive(Debug)]
struct Stop {
    /// Time from the last moving step to the first reply at rest, s.
    to_rest: f64,
    /// |rest − last reported position|, rad.
    distance: f64,
    /// Speed of the last moving step, rad/s.
    speed: f64,
}

/// The stops of one actuated module: each stretch of `STANDING_STEPS` or more steps to the
/// target of the step before them that moved the joint, checked against the bound.
fn stops_of(steps: &[Exchange], v_max: f64, what: &str) -> Vec<Stop> {
    let steps: Vec<&Exchange> = steps.iter().filter(|e| e.target.is_some()).collect();
    let target = |i: usize| steps[i].target.unwrap();
    let mut stops = Vec::new();
    let mut i = 2;
    while i < steps.len() {
        // k: a step that moved the target, followed by a stretch standing on it.
        let k = i - 1;
        let moved = target(k) != target(k - 1);
        let end = (i..steps.len())
            .find(|&j| target(j) != target(k))
            .unwrap_or(steps.len());
        if !moved || end - i < STANDING_STEPS {
            i = end.max(i + 1);
            continue;
        }
        let what = format!("{what}: stop at {} µs", steps[k].time_us);
        let (last_reported, _) = steps[k].reply.expect("the last moving step answered");
        let bound_us = steps[k].time_us + (4.0 * D_MAX * 1e6) as u64;
        let at_rest: Vec<(u64, f64, u8)> = steps[i..end]
            .iter()
            .filter(|e| e.time_us >= bound_us)
            .map(|e| {
                let (p, state) = e.reply.expect("answered");
                (e.time_us, p, state.expect("a motion reply"))
            })
            .collect();
        assert!(at_rest.len() >= 5, "{what}: standing long enough to judge");
        let rest = at_rest[0].1;
        for (t, p, state) in &at_rest {
            assert!(
                *p == rest && state & 0xD0 == 0,
                "{what}: at {t} µs ({:.1} ms after the last moving step, bound {:.0} ms): \
                 position {p} (rest {rest}), short state {state:#04x}",
                (*t - steps[k].time_us) as f64 * 1e-3,
                4.0 * D_MAX * 1e3
            );
        }
        let distance = (rest - last_reported).abs();
        assert!(
            distance <= 3.0 * v_max * D_MAX + 1e-6,
            "{what}: at rest {distance} rad from the last reported position (bound {})",
            3.0 * v_max * D_MAX
        );
        // When it came to rest: the first reply at the rest position from then on.
        let first_rest = (i..end)
            .find(|&j| {
                steps[j..end].iter().all(|e| {
                    e.reply
                        .is_some_and(|(p, s)| p == rest && s.unwrap_or(0) & 0xD0 == 0)
                })
            })
            .unwrap();
        stops.push(Stop {
            to_rest: (steps[first_rest].time_us - steps[k].time_us) as f64 * 1e-6,
            distance,
            speed: (target(k) - target(k - 1)).abs()
                / (steps[k].time_us - steps[k - 1].time_us) as f64
                * 1e6,
        });
        i = end;
    }
    stops
}

/// The statuses after each stop (a stretch of statuses flagged `flag`): positions constant from
/// 4·D_max after the last status not flagged, within 3·v_max·D_max of its positions. Returns how
/// many stretches there were.
fn statuses_stand(statuses: &[ArmStatus], flag: i32, v_max: &[f64], what: &str) -> usize {
    let mut stretches = 0;
    let mut i = 1;
    while i < statuses.len() {
        if statuses[i].flags & flag == 0 || statuses[i - 1].flags & flag != 0 {
            i += 1;
            continue;
        }
        let before = &statuses[i - 1];
        let end = (i..statuses.len())
            .find(|&j| statuses[j].flags & flag == 0)
            .unwrap_or(statuses.len());
        let late: Vec<&ArmStatus> = statuses[i..end]
            .iter()
            .filter(|s| s.utime >= before.utime + (4.0 * D_MAX * 1e6) as i64)
            .collect();
        assert!(
            late.len() >= 5,
            "{what}: seq {}: standing long enough",
            before.seq
        );
        for s in &late {
            assert_eq!(
                s.position,
                late[0].position,
                "{what}: seq {} ({} µs after seq {}): moving",
                s.seq,
                s.utime - before.utime,
                before.seq
            );
        }
        for (j, (q, q0)) in late[0].position.iter().zip(&before.position).enumerate() {
            assert!(
                (q - q0).abs() <= 3.0 * v_max[j] * D_MAX + 1e-6,
                "{what}: joint {}: stood {} rad from seq {}'s position",
                j + 1,
                (q - q0).abs(),
                before.seq
            );
        }
        stretches += 1;
        i = end;
    }
    stretches
}

fn stop_bound(steps: &str) {
    let dir = tempfile::tempdir().unwrap();
    let launch_file = DerivedLaunch::from_repo("launch/robot-sim-bus.ron")
        .args("arm-io", &["--sim-steps", steps])
        .optional("joint-resolution")
        .write(dir.path(), "stop-bound");
    let url = unique_lcm_url();
    let listener = Listener::new(&url);
    let mut launch = launch_recorded(dir.path(), &launch_file, &url, &["--mode", "realtime"]);
    let stack = listener.stack_id(&mut launch);
    let mut rng = SEED;
    let hold_at = 150 + (splitmix(&mut rng) % 100) as i64;
    let kill_after = 80 + (splitmix(&mut rng) % 100) as i64;

    listener.wait_for(
        &mut launch,
        &format!("cycle {hold_at}"),
        Duration::from_secs(60),
        |h| moving(h) && left_seq(h) >= hold_at,
    );
    operator("hold", &url, stack, "stop bound: hold");
    listener.wait_for(&mut launch, "held", Duration::from_secs(10), |h| {
        all_arms(h, ArmStatus::FLAG_HELD)
    });
    listener.dispatch_for(STOPPED_FOR);
    operator("resume", &url, stack, "stop bound: resume");
    listener.wait_for(&mut launch, "moving again", Duration::from_secs(10), moving);
    let kill_at = left_seq(&listener.heard()) + kill_after;
    listener.wait_for(
        &mut launch,
        &format!("cycle {kill_at}"),
        Duration::from_secs(30),
        |h| moving(h) && left_seq(h) >= kill_at,
    );
    let pid = {
        let h = listener.heard();
        let l = h.launch.as_ref().expect("LAUNCH_STATUS");
        l.processes
            .iter()
            .find(|p| p.name == "joint-resolution")
            .map(|p| p.pid)
            .expect("joint-resolution in LAUNCH_STATUS")
    };
    assert!(pid > 0);
    // SAFETY: signalling joint-resolution's pid, read from this run's LAUNCH_STATUS.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
    listener.wait_for(&mut launch, "the watchdog", Duration::from_secs(10), |h| {
        all_arms(h, ArmStatus::FLAG_WATCHDOG)
    });
    listener.dispatch_for(STOPPED_FOR);
    operator("stop", &url, stack, "stop bound: done");
    let finished = launch.wait(Duration::from_secs(60));
    assert_eq!(finished.code, Some(4), "{}", finished.output());

    let run = RunLog::read(dir.path().join("run.lcmlog")).unwrap();
    let scenario = run.scenario().unwrap();
    let log = read_candump(candump_in(dir.path())).unwrap();
    let mut report = Vec::new();
    for arm in scenario.robot.arms() {
        let key = arm.name().to_lowercase();
        let v_max = arm.limits().velocity_max().to_vec();
        let iface = if key == "left_arm" { "can0" } else { "can1" };
        let lines: Vec<&CanLine> = log.iter().filter(|l| l.iface == iface).collect();
        let by_module = exchanges(&lines);
        for (&m, list) in &by_module {
            let what = format!("{steps}: {iface} module {m}");
            if ACTUATED.contains(&m) {
                let stops = stops_of(list, v_max[usize::from(m) - 1], &what);
                assert!(stops.len() >= 2, "{what}: the hold and the kill: {stops:?}");
                report.push(format!(
                    "{iface}/{m}: {}",
                    stops
                        .iter()
                        .map(|s| format!(
                            "{:.3} rad/s at rest after {:.0} ms, {:.2e} rad",
                            s.speed,
                            s.to_rest * 1e3,
                            s.distance
                        ))
                        .collect::<Vec<_>>()
                        .join("; ")
                ));
            } else {
                // A braked joint never moves.
                let p0 = list.iter().find_map(|e| e.reply).map(|r| r.0);
                assert!(
                    list.iter().all(|e| e.reply.is_none_or(|r| Some(r.0) == p0)),
                    "{what}: braked, moved"
                );
            }
        }
        let statuses = &run.arm_status[&key];
        let what = format!("{steps}: {key}");
        assert_eq!(
            statuses_stand(statuses, ArmStatus::FLAG_HELD, &v_max, &what),
            1,
            "{what}: the hold"
        );
        assert!(
            statuses_stand(statuses, ArmStatus::FLAG_WATCHDOG, &v_max, &what) >= 1,
            "{what}: after the kill"
        );
    }
    eprintln!(
        "--sim-steps {steps}: hold at cycle {hold_at}, kill {kill_after} cycles after the resume; {}; wall {:.1} s",
        report.join(" | "),
        finished.elapsed.as_secs_f64()
    );
}

#[test]
fn every_joint_stops_within_the_bound_when_the_modules_replace_steps() {
    stop_bound("replace");
}

#[test]
fn every_joint_stops_within_the_bound_when_the_modules_buffer_steps() {
    stop_bound("buffer");
}
