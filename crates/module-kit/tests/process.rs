//! A real module process over udpm:// on a per-test port: Running, relaying, and stopping
//! on STACK_CONTROL stop or SIGTERM with exit 0.

use std::cell::RefCell;
use std::process::{Child, Command};
use std::rc::Rc;
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::{Duration, Instant};

use lcm::Lcm;
use lcmtypes::dualarm::{ModuleStatus, StackControl};

fn unique_url() -> String {
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let port =
        24000 + (std::process::id() % 1000) as u16 * 8 + NEXT.fetch_add(1, Ordering::Relaxed) % 8;
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

/// Kills the child if the test fails before it exits.
struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_relay(url: &str, dir: &tempfile::TempDir) -> Guard {
    let cfg = dir.path().join("relay.ron");
    std::fs::write(&cfg, "(routes: [(from: \"PING\", to: \"PONG\")])").unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_dualarm-relay"))
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--lcm-url",
            url,
            "--name",
            "relay1",
        ])
        .spawn()
        .unwrap();
    Guard(child)
}

fn wait_for(lcm: &Lcm, deadline: Duration, mut done: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + deadline;
    while Instant::now() < end {
        if done() {
            return true;
        }
        lcm.handle_timeout(Duration::from_millis(20)).unwrap();
    }
    done()
}

fn wait_exit(child: &mut Child, deadline: Duration) -> Option<i32> {
    let end = Instant::now() + deadline;
    while Instant::now() < end {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

fn statuses(lcm: &Lcm) -> (Rc<RefCell<Vec<ModuleStatus>>>, lcm::Subscription) {
    let got = Rc::new(RefCell::new(Vec::new()));
    let g = got.clone();
    let sub = lcm
        .subscribe("MODULE_STATUS", move |_: &str, s: ModuleStatus| {
            g.borrow_mut().push(s)
        })
        .unwrap();
    (got, sub)
}

#[test]
fn relay_process_runs_relays_and_stops_on_stack_control() {
    let url = unique_url();
    let dir = tempfile::tempdir().unwrap();
    let lcm = Lcm::new(Some(&url)).unwrap();
    let (status, _s) = statuses(&lcm);
    let pongs = Rc::new(RefCell::new(Vec::new()));
    let p = pongs.clone();
    let _pong = lcm
        .subscribe_raw("PONG", move |m| p.borrow_mut().push(m.data.to_vec()))
        .unwrap();
    let mut child = start_relay(&url, &dir);

    let running = |s: &Vec<ModuleStatus>| {
        s.iter()
            .any(|s| s.name == "relay1" && s.state == ModuleStatus::STATE_RUNNING)
    };
    assert!(
        wait_for(&lcm, Duration::from_secs(10), || running(&status.borrow())),
        "never reached Running"
    );

    // Started without --stack-id: a stack of its own, which it says in MODULE_STATUS.
    let stack = status
        .borrow()
        .iter()
        .find(|s| s.name == "relay1")
        .map(|s| (s.stack_id, s.instance))
        .unwrap();
    assert!(
        stack.0 != 0 && stack.1 != 0,
        "stack id and instance: {stack:?}"
    );
    // A raw message of a stack type: its fingerprint, then anything, the stack id at bytes
    // 16..24. A payload of no stack type is relayed as it is.
    let fingerprint = lcmtypes::header::STACK_TYPES[0].to_be_bytes();
    let ping = |stack_id: i64| {
        let mut b = b"fingerprhello from a test, padded".to_vec();
        b[..8].copy_from_slice(&fingerprint);
        b[16..24].copy_from_slice(&stack_id.to_be_bytes());
        b
    };
    lcm.publish_raw("PING", &ping(stack.0.wrapping_add(1)))
        .unwrap();
    lcm.publish_raw("PING", &ping(stack.0)[..12]).unwrap();
    lcm.publish_raw("PING", &ping(stack.0)).unwrap();
    lcm.publish_raw("PING", b"not a stack type").unwrap();
    assert!(wait_for(&lcm, Duration::from_secs(5), || pongs
        .borrow()
        .len()
        >= 2));
    assert_eq!(
        *pongs.borrow(),
        [ping(stack.0), b"not a stack type".to_vec()],
        "its own stack's is relayed, and the payload of no stack type"
    );
    let counted = || {
        status.borrow().iter().any(|s| {
            s.name == "relay1" && counter(s, "foreign_stack") == Some(1) && s.decode_errors == 1
        })
    };
    assert!(
        wait_for(&lcm, Duration::from_secs(3), counted),
        "the other stack's message counted as foreign_stack, the cut one as a decode error"
    );
    assert_eq!(pongs.borrow().len(), 2);

    let stop = StackControl {
        command: StackControl::COMMAND_STOP,
        reason: "test".into(),
        ..Default::default()
    };
    let t0 = Instant::now();
    lcm.publish("STACK_CONTROL", &stop).unwrap();
    let code = wait_exit(&mut child.0, Duration::from_secs(5));
    assert_eq!(code, Some(0), "exit 0 after stop");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "stopped within the stop timeout: {:?}",
        t0.elapsed()
    );
    wait_for(&lcm, Duration::from_millis(300), || false);
    let states: Vec<i8> = status
        .borrow()
        .iter()
        .filter(|s| s.name == "relay1")
        .map(|s| s.state)
        .collect();
    assert_eq!(states.first(), Some(&ModuleStatus::STATE_STARTING));
    assert!(
        states.ends_with(&[ModuleStatus::STATE_STOPPING, ModuleStatus::STATE_STOPPED]),
        "{states:?}"
    );
}

#[test]
fn relay_process_stops_on_sigterm() {
    let url = unique_url();
    let dir = tempfile::tempdir().unwrap();
    let lcm = Lcm::new(Some(&url)).unwrap();
    let (status, _s) = statuses(&lcm);
    let mut child = start_relay(&url, &dir);
    assert!(wait_for(&lcm, Duration::from_secs(10), || status
        .borrow()
        .iter()
        .any(|s| s.state == ModuleStatus::STATE_RUNNING)));
    // SAFETY: kill(2) of our own child.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGTERM) };
    assert_eq!(wait_exit(&mut child.0, Duration::from_secs(5)), Some(0));
    wait_for(&lcm, Duration::from_millis(300), || false);
    let last = status.borrow().last().cloned().unwrap();
    assert_eq!(last.state, ModuleStatus::STATE_STOPPED);
}

/// The relays' stack: they hear only each other's messages of it.
const RELAY_STACK: i64 = 4242;

fn spawn_relay(url: &str, cfg: &std::path::Path, name: &str, text: &str) -> Guard {
    std::fs::write(cfg, text).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_dualarm-relay"))
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--lcm-url",
            url,
            "--name",
            name,
            "--stack-id",
            &RELAY_STACK.to_string(),
        ])
        .spawn()
        .unwrap();
    Guard(child)
}

fn counter(s: &ModuleStatus, name: &str) -> Option<i64> {
    let i = s.counter_name.iter().position(|n| n == name)?;
    Some(s.counter_value[i])
}

#[test]
fn a_relay_group_answers_a_relay_source_seq_by_seq_in_lockstep() {
    let url = unique_url();
    let dir = tempfile::tempdir().unwrap();
    let lcm = Lcm::new(Some(&url)).unwrap();
    let (status, _s) = statuses(&lcm);
    let answers = Rc::new(RefCell::new(Vec::new()));
    let a = answers.clone();
    let c = lcm
        .subscribe_raw("C", move |m| a.borrow_mut().push(m.data.to_vec()))
        .unwrap();
    // The source runs as fast as answers come (≈ 17 kHz on 2 cores): an observer with
    // liblcm's default queue of 30 loses answers whenever this thread is descheduled.
    c.set_queue_capacity(0).unwrap();
    // The group: one A and one B of the same tag in, C (the tag, zero-padded to 32 bytes) out.
    let _group = spawn_relay(
        &url,
        &dir.path().join("group.ron"),
        "group",
        "(groups: [(inputs: [\"A\", \"B\"], outputs: [(channel: \"C\", size: 32)])])",
    );
    let running = |name: &str| {
        let name = name.to_string();
        let status = status.clone();
        move || {
            status
                .borrow()
                .iter()
                .any(|s| s.name == name && s.state == ModuleStatus::STATE_RUNNING)
        }
    };
    assert!(wait_for(&lcm, Duration::from_secs(10), running("group")));
    let mut source = spawn_relay(
        &url,
        &dir.path().join("source.ron"),
        "source",
        "(source: (outputs: [(channel: \"A\", size: 24), (channel: \"B\", size: 40)], \
         inputs: [\"C\"], rate: 1000, retry_timeout: 0.2))",
    );
    // The source's counters: 200 seqs answered, every one measured.
    let done = || {
        status.borrow().iter().any(|s| {
            s.name == "source"
                && counter(s, "seq").is_some_and(|q| q >= 200)
                && counter(s, "rt_samples").is_some_and(|n| n >= 100)
        })
    };
    assert!(
        wait_for(&lcm, Duration::from_secs(20), done),
        "the source never reached seq 200"
    );
    let stop = StackControl {
        command: StackControl::COMMAND_STOP,
        ..Default::default()
    };
    lcm.publish("STACK_CONTROL", &stop).unwrap();
    assert_eq!(wait_exit(&mut source.0, Duration::from_secs(5)), Some(0));
    let got = answers.borrow();
    assert!(got.len() >= 200, "{} answers", got.len());
    let tags: Vec<i64> = got
        .iter()
        .map(|d| {
            assert_eq!(d.len(), 32, "C is padded to its size");
            assert_eq!(
                d[16..24],
                RELAY_STACK.to_be_bytes(),
                "the stack id at 16..24"
            );
            assert!(d[8..16].iter().chain(&d[24..]).all(|b| *b == 0));
            i64::from_be_bytes(d[..8].try_into().unwrap())
        })
        .collect();
    // The source only moves to seq k+1 once C answered k, so its reaching seq 200 shows the
    // group answered every seq. What this observer can add: the answers come in seq order
    // (a re-publication repeats the current seq, never an older one). It may miss a few
    // (UDP to a third process under load), so gaps are not the group's.
    for w in tags.windows(2) {
        assert!(w[1] >= w[0], "tags {} then {}", w[0], w[1]);
    }
    let mut distinct = tags.clone();
    distinct.dedup();
    assert!(distinct.len() >= 200, "{} distinct tags", distinct.len());
    let last = status
        .borrow()
        .iter()
        .rev()
        .find(|s| s.name == "source")
        .cloned()
        .unwrap();
    let p50 = counter(&last, "rt_p50_us").unwrap();
    let max = counter(&last, "rt_max_us").unwrap();
    assert!(p50 > 0 && p50 <= max, "p50 {p50} µs, max {max} µs");
    // Every process measures its own busy time per wake-up; the group's answered each seq.
    let group_measured = || {
        status
            .borrow()
            .iter()
            .any(|s| s.name == "group" && counter(s, "busy_samples").is_some_and(|n| n >= 200))
    };
    assert!(wait_for(&lcm, Duration::from_secs(5), group_measured));
    let group = status
        .borrow()
        .iter()
        .rev()
        .find(|s| s.name == "group" && counter(s, "busy_samples").is_some_and(|n| n >= 200))
        .cloned()
        .expect("the group's busy time over its 200 wake-ups");
    let (p50, p99, max) = (
        counter(&group, "busy_p50_ns").unwrap(),
        counter(&group, "busy_p99_ns").unwrap(),
        counter(&group, "busy_max_ns").unwrap(),
    );
    assert!(
        0 < p50 && p50 <= p99 && p99 <= max,
        "busy p50 {p50} p99 {p99} max {max} ns"
    );
}
