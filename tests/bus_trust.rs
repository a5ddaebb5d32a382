//! Bus trust, sequence and time (issue 15, docs/architecture.md#accepted-windows): forged
//! `<ARM>_STATUS` and `EE_STATE` messages of the run's own stack and producer instances, with
//! seq +1e9, utime +1e12, seq −5 and repeated seqs, published by this test process during a
//! lockstep and a real-time exp1 run: both runs reach their goals, and every
//! forgery is counted as bad input by each module that reads it (the MODULE_STATUS counters in
//! the recorded log). And another stack on the same bus at full rate (every message of the run
//! republished under another stack id, its operator's stop/hold/reset/resume every 10 ms):
//! the run reaches its goal, every module counts the other stack's messages as
//! `foreign_stack`, and every message of the run is the one a run without the other stack
//! computes, seq by seq.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::time::Duration;

use dualarm_stack::compare;
use dualarm_stack::log::RunLog;
use dualarm_stack::run::{launch_recorded, recorded_log, repo_root, unique_lcm_url};
use std::cell::Cell;
use std::rc::Rc;

use lcm::Lcm;
use lcmtypes::dualarm::{ArmStatus, EeState, ModuleStatus, StackControl};
use lcmtypes::header;

/// One forgery per this many genuine messages of a channel.
const EVERY: i64 = 40;
/// Genuine messages heard on a channel before the first forgery (the windows are confirmed).
const AFTER: i64 = 100;

/// The forged copy `n` of a genuine message: seq +1e9, utime +1e12 (next seq), seq −5, the
/// same seq again with another utime, in turn.
fn forge(n: i64, seq: &mut i64, utime: &mut i64) {
    match n % 4 {
        0 => *seq += 1_000_000_000,
        1 => {
            *seq += 1;
            *utime += 1_000_000_000_000;
        }
        2 => *seq -= 5,
        _ => *utime += 7,
    }
}

/// `host_utime` of a forgery (a diagnostic field): the forger does not copy its own.
const FORGED: i64 = -4242;

/// How many forgeries of each kind went out.
#[derive(Default)]
struct Forged {
    statuses: AtomicI64,
    states: AtomicI64,
}

/// Listens on `url` and forges copies of LEFT_ARM_STATUS and EE_STATE until `stop`.
fn forger(url: String, stop: Arc<AtomicBool>, forged: Arc<Forged>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let lcm = Rc::new(Lcm::new(Some(&url)).expect("forger LCM"));
        let (heard_s, heard_e) = (Rc::new(Cell::new(0i64)), Rc::new(Cell::new(0i64)));
        let (l, h, f) = (lcm.clone(), heard_s.clone(), forged.clone());
        let _a = lcm
            .subscribe("LEFT_ARM_STATUS", move |_: &str, mut s: ArmStatus| {
                if s.host_utime == FORGED {
                    return;
                }
                h.set(h.get() + 1);
                if h.get() < AFTER || h.get() % EVERY != 0 {
                    return;
                }
                let n = f.statuses.fetch_add(1, Ordering::SeqCst);
                forge(n, &mut s.seq, &mut s.utime);
                s.position.iter_mut().for_each(|q| *q += 0.05);
                s.host_utime = FORGED;
                l.publish("LEFT_ARM_STATUS", &s).expect("forged status");
            })
            .unwrap();
        let (l, h, f) = (lcm.clone(), heard_e.clone(), forged.clone());
        let _b = lcm
            .subscribe("EE_STATE", move |_: &str, mut s: EeState| {
                if s.host_utime == FORGED {
                    return;
                }
                h.set(h.get() + 1);
                if h.get() < AFTER || h.get() % EVERY != 0 {
                    return;
                }
                let n = f.states.fetch_add(1, Ordering::SeqCst);
                forge(n, &mut s.seq, &mut s.utime);
                s.arms[0].position[0] += 0.05;
                s.host_utime = FORGED;
                l.publish("EE_STATE", &s).expect("forged state");
            })
            .unwrap();
        while !stop.load(Ordering::Relaxed) {
            lcm.handle_timeout(Duration::from_millis(20)).unwrap();
        }
    })
}

/// The last MODULE_STATUS of process `name` in the log.
fn last_status<'a>(run: &'a RunLog, name: &str) -> &'a ModuleStatus {
    run.module_status
        .iter()
        .rfind(|m| m.name == name)
        .unwrap_or_else(|| panic!("a MODULE_STATUS of {name}"))
}

/// `exact`: every bad input is a forgery (lockstep); in real time a loaded machine may add
/// genuine stale-state ones.
fn forged_run(launch: &str, extra: &[&str], exact: bool) {
    let dir = tempfile::tempdir().unwrap();
    let log = recorded_log(dir.path());
    let url = unique_lcm_url();
    let stop = Arc::new(AtomicBool::new(false));
    let forged = Arc::new(Forged::default());
    let thread = forger(url.clone(), stop.clone(), forged.clone());
    let finished = launch_recorded(dir.path(), &repo_root().join(launch), &url, extra)
        .wait(Duration::from_secs(400));
    stop.store(true, Ordering::Relaxed);
    thread.join().unwrap();
    assert_eq!(
        finished.code,
        Some(0),
        "{launch}: the run reaches its goal despite the forgeries\n{}",
        finished.output()
    );
    assert!(
        finished.output().contains("goal reached"),
        "{}",
        finished.output()
    );
    let (statuses, states) = (
        forged.statuses.load(Ordering::SeqCst),
        forged.states.load(Ordering::SeqCst),
    );
    assert!(
        statuses >= 20 && states >= 20,
        "{statuses} statuses, {states} states forged"
    );
    let run = RunLog::read(Path::new(&log)).unwrap();
    // Each forgery is one bad input of each module reading its channel, and nothing else is.
    for (name, expected) in [
        ("kinematics", statuses),
        ("planner", states),
        ("joint-resolution", states),
    ] {
        let m = last_status(&run, name);
        let counted = if exact {
            m.bad_inputs == expected
        } else {
            m.bad_inputs >= expected
        };
        assert!(
            counted,
            "{launch}: {name} counted {} bad inputs for {expected} forgeries (last error: {})",
            m.bad_inputs, m.last_error
        );
    }
    eprintln!(
        "{launch}: {statuses} forged statuses, {states} forged states; wall {:.1} s",
        finished.elapsed.as_secs_f64()
    );
}

#[test]
fn forged_statuses_and_states_are_bad_input_and_a_lockstep_run_reaches_its_goal() {
    forged_run("launch/exp1.ron", &[], true);
}

#[test]
fn forged_statuses_and_states_are_bad_input_and_a_real_time_run_reaches_its_goal() {
    // exp1 at 100 Hz in real time (about 110 s of wall time): thesis-sim's 5 kHz in real time
    // does not keep its bounds on a loaded 2-core machine even without forgeries.
    forged_run("launch/exp1.ron", &["--mode", "realtime"], false);
}

/// The run's stack id (both runs of the comparison; it is cleared there anyway) and the other
/// stack's.
const OWN_STACK: i64 = 0x5EED_0015;
const OTHER_STACK: i64 = 0x0BAD_0015;

/// Republishes every stack message of [`OWN_STACK`] it hears as [`OTHER_STACK`]'s, and from
/// the first of them on publishes the other stack's operator commands (stop, hold, reset,
/// resume, each a new command id) every 10 ms, until `stop`. Returns what it published, per
/// channel.
fn other_stack(
    url: String,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<BTreeMap<String, i64>> {
    std::thread::spawn(move || {
        let lcm = Rc::new(Lcm::new(Some(&url)).expect("other stack's LCM"));
        let sent = Rc::new(std::cell::RefCell::new(BTreeMap::<String, i64>::new()));
        let (l, s) = (lcm.clone(), sent.clone());
        let sub = lcm
            .subscribe_raw(".*", move |m| {
                let ours = header::stack_id(m.data) == Some(OWN_STACK)
                    && header::fingerprint(m.data)
                        .is_some_and(|f| header::STACK_TYPES.contains(&f));
                if !ours {
                    return;
                }
                let mut copy = m.data.to_vec();
                assert!(header::set_stack_id(&mut copy, OTHER_STACK));
                l.publish_raw(m.channel, &copy).expect("republished");
                *s.borrow_mut().entry(m.channel.to_string()).or_default() += 1;
            })
            .unwrap();
        sub.set_queue_capacity(0).unwrap();
        let commands = [
            StackControl::COMMAND_STOP,
            StackControl::COMMAND_HOLD,
            StackControl::COMMAND_RESET,
            StackControl::COMMAND_RESUME,
        ];
        let mut n = 0i64;
        let mut next = std::time::Instant::now();
        while !stop.load(Ordering::Relaxed) {
            lcm.handle_timeout(Duration::from_millis(2)).unwrap();
            let started = !sent.borrow().is_empty();
            if started && std::time::Instant::now() >= next {
                let control = StackControl {
                    stack_id: OTHER_STACK,
                    command_id: 7_000_000 + n,
                    command: commands[(n % 4) as usize],
                    reason: "the other stack's operator".into(),
                    sender: "tests/bus_trust.rs".into(),
                    ..Default::default()
                };
                lcm.publish("STACK_CONTROL", &control).unwrap();
                *sent.borrow_mut().entry("STACK_CONTROL".into()).or_default() += 1;
                n += 1;
                next += Duration::from_millis(10);
            }
        }
        drop(sub);
        sent.take()
    })
}

/// exp1 in lockstep on `url` with stack id [`OWN_STACK`], recorded in `dir/NAME/`.
fn exp1_run(dir: &Path, name: &str, url: &str) -> (RunLog, dualarm_stack::run::Finished) {
    let dir = dir.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let file = repo_root().join("launch/exp1.ron");
    let own = OWN_STACK.to_string();
    let finished =
        launch_recorded(&dir, &file, url, &["--stack-id", &own]).wait(Duration::from_secs(300));
    assert_eq!(
        finished.code,
        Some(0),
        "{name}: the run reaches its goal\n{}",
        finished.output()
    );
    assert!(
        finished.output().contains("goal reached"),
        "{}",
        finished.output()
    );
    (RunLog::read(recorded_log(&dir)).unwrap(), finished)
}

#[test]
fn another_stack_at_full_rate_on_the_bus_changes_nothing_of_a_lockstep_run() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, _) = exp1_run(dir.path(), "clean", &unique_lcm_url());

    let url = unique_lcm_url();
    let stop = Arc::new(AtomicBool::new(false));
    let thread = other_stack(url.clone(), stop.clone());
    let (run, finished) = exp1_run(dir.path(), "shared", &url);
    stop.store(true, Ordering::Relaxed);
    let sent = thread.join().unwrap();

    let total: i64 = sent.values().sum();
    let of = |channels: &[&str]| -> i64 {
        channels
            .iter()
            .map(|c| sent.get(*c).copied().unwrap_or(0))
            .sum()
    };
    assert!(
        of(&["EE_STATE"]) > 5000 && of(&["STACK_CONTROL"]) > 100,
        "the other stack published: {sent:?}"
    );
    // Each module counted the other stack's messages on what it reads (its inputs and the
    // control plane) as foreign_stack: at least 90 % of them (its last status comes a little
    // before the bus goes quiet), and never more than the other stack sent.
    for (name, inputs) in [
        ("kinematics", &["LEFT_ARM_STATUS", "RIGHT_ARM_STATUS"][..]),
        ("planner", &["EE_STATE"][..]),
        ("joint-resolution", &["EE_STATE", "EE_VELOCITY_COMMAND"][..]),
        ("sim-arm", &["LEFT_ARM_COMMAND", "RIGHT_ARM_COMMAND"][..]),
    ] {
        let last = run
            .module_status
            .iter()
            .rfind(|m| m.name == name && m.stack_id == OWN_STACK)
            .unwrap_or_else(|| panic!("a MODULE_STATUS of {name}"));
        let counted = counter(last, "foreign_stack");
        let expected = of(inputs) + of(&["STACK_CONTROL"]);
        assert!(
            counted as f64 >= 0.9 * expected as f64 && counted <= total,
            "{name}: foreign_stack {counted}, the other stack sent {expected} on its inputs and {total} in all"
        );
        assert_eq!(
            (last.bad_inputs, last.decode_errors),
            (0, 0),
            "{name}: nothing of the other stack is bad input (last error: {})",
            last.last_error
        );
    }
    let compared = compare::assert_same(
        &compare::content(&clean, Some(OWN_STACK)),
        &compare::content(&run, Some(OWN_STACK)),
        "a run sharing its bus with another stack",
    );
    eprintln!(
        "other stack: {total} messages ({sent:?}); {compared} messages of the run compared; wall {:.1} s",
        finished.elapsed.as_secs_f64()
    );
}

fn counter(s: &ModuleStatus, name: &str) -> i64 {
    s.counter_name
        .iter()
        .position(|n| n == name)
        .map_or(0, |i| s.counter_value[i])
}
