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

    lcm.publish_raw("PING", b"hello").unwrap();
    assert!(wait_for(&lcm, Duration::from_secs(5), || !pongs
        .borrow()
        .is_empty()));
    assert_eq!(pongs.borrow()[0], b"hello");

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
    unsafe { libc::kill(child.0.id() as i32, libc::SIGTERM) };
    assert_eq!(wait_exit(&mut child.0, Duration::from_secs(5)), Some(0));
    wait_for(&lcm, Duration::from_millis(300), || false);
    let last = status.borrow().last().cloned().unwrap();
    assert_eq!(last.state, ModuleStatus::STATE_STOPPED);
}
