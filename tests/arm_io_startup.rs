//! arm-io's start-up is states of its one poll loop: with the simulated chain in real time
//! answering slowly (each reply just under the start-up reply timeout) or homing for a minute,
//! the start-up outlasts the launcher's stop timeout, and still `dualarm stop`, Ctrl-C on the
//! launcher and a STACK_CONTROL stop each end arm-io within the stop timeout, by itself (exit 0,
//! never SIGKILL), with every module halted in the candump log. Separate processes over LCM.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use dualarm_stack::log::{CanLine, read_candump};
use dualarm_stack::run::{Finished, Running, dualarm, repo_root, unique_lcm_url};
use lcm::{Lcm, Subscription};
use lcmtypes::dualarm::{LaunchStatus, ModuleStatus, ProcessStatus, StackControl};

/// The launch file's stop timeout (the launcher's default).
const STOP_TIMEOUT: Duration = Duration::from_secs(5);
/// The fixture's start-up reply timeout, and the chain's delay just under it.
const STARTUP_REPLY: f64 = 0.5;
const SLOW_REPLY: &str = "0.45";
/// A reference run far longer than the stop timeout.
const LONG_HOMING: &str = "60";

/// How the chain is slow.
#[derive(Clone, Copy, Debug)]
enum Slow {
    /// Every reply 0.45 s after its request: ~57 requests per arm take ~26 s.
    Replies,
    /// Every module in a 60 s reference run at power-up.
    Homing,
}

/// How the run is stopped.
#[derive(Clone, Copy, Debug)]
enum Stop {
    /// `dualarm stop`.
    Operator,
    /// SIGINT to the `dualarm launch` process (Ctrl-C).
    CtrlC,
    /// STACK_CONTROL stop published by the test.
    StackControl,
}

/// A launch file with arm-io alone (real time, simulated chain, slow as asked) in `dir`.
fn fixture(dir: &Path, slow: Slow) -> (PathBuf, PathBuf) {
    let root = repo_root();
    let scenario = root.join("config/scenarios/dumbo-exp1.ron");
    let mut config = std::fs::read_to_string(root.join("config/arm-io/dumbo-exp1.ron")).unwrap();
    config = config.replace(
        "\"../scenarios/dumbo-exp1.ron\"",
        &format!("{:?}", scenario.to_str().unwrap()),
    );
    let timeouts = "startup_reply: 0.02,";
    assert_eq!(config.matches(timeouts).count(), 2, "both arms' timeouts");
    config = config.replace(timeouts, &format!("startup_reply: {STARTUP_REPLY},"));
    let config_path = dir.join("arm-io.ron");
    std::fs::write(&config_path, config).unwrap();
    let candump = dir.join("bus.candump");
    let (flag, value) = match slow {
        Slow::Replies => ("--sim-reply-delay", SLOW_REPLY),
        Slow::Homing => ("--sim-homing-time", LONG_HOMING),
    };
    let launch = format!(
        "(\n    name: \"slow-start\",\n    mode: Realtime,\n    defaults: (ready_timeout: 120.0, \
         stop_timeout: {}, restart: Never, required: true),\n    processes: [\n        (name: \
         \"arm-io\", binary: \"dualarm-arm-io\", config: {:?},\n         args: [\"--bus\", \"sim\", \
         \"--candump\", {:?}, {flag:?}, {value:?}],\n         hardware: true),\n    ],\n    \
         exit_when: [Fault, Duration(300.0)],\n)\n",
        STOP_TIMEOUT.as_secs_f64(),
        config_path.to_str().unwrap(),
        candump.to_str().unwrap(),
    );
    let launch_path = dir.join("slow-start.ron");
    std::fs::write(&launch_path, launch).unwrap();
    (launch_path, candump)
}

#[derive(Default)]
struct Heard {
    arm_io: Option<ModuleStatus>,
    launch: Option<LaunchStatus>,
}

/// The test's listener on the run's URL: arm-io's MODULE_STATUS and LAUNCH_STATUS.
struct Bus {
    lcm: Lcm,
    heard: Rc<RefCell<Heard>>,
    _subs: Vec<Subscription>,
}

impl Bus {
    fn new(url: &str) -> Bus {
        let lcm = Lcm::new(Some(url)).expect("test LCM instance");
        let heard = Rc::new(RefCell::new(Heard::default()));
        let h = heard.clone();
        let module = lcm
            .subscribe("MODULE_STATUS", move |_: &str, s: ModuleStatus| {
                if s.name == "arm-io" {
                    h.borrow_mut().arm_io = Some(s);
                }
            })
            .unwrap();
        let h = heard.clone();
        let launch = lcm
            .subscribe("LAUNCH_STATUS", move |_: &str, s: LaunchStatus| {
                h.borrow_mut().launch = Some(s)
            })
            .unwrap();
        Bus {
            lcm,
            heard,
            _subs: vec![module, launch],
        }
    }

    /// Dispatches until arm-io has been Starting for `within` (its 1 Hz MODULE_STATUS).
    fn wait_starting(&self, launch: &mut Running, within: Duration) {
        let end = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(s) = &self.heard.borrow().arm_io {
                assert_eq!(
                    s.state,
                    ModuleStatus::STATE_STARTING,
                    "arm-io left its start-up: {s:?}"
                );
                if s.uptime >= within.as_secs_f64() {
                    return;
                }
            }
            assert!(Instant::now() < end, "no arm-io start-up heard");
            assert!(launch.running(), "the launcher exited");
            self.lcm.handle_timeout(Duration::from_millis(50)).unwrap();
        }
    }

    /// Dispatches what came until the launcher exited (or `deadline` from now).
    fn until_exit(&self, launch: &mut Running, deadline: Duration) {
        let end = Instant::now() + deadline;
        while launch.running() && Instant::now() < end {
            self.lcm.handle_timeout(Duration::from_millis(20)).unwrap();
        }
        while self.lcm.handle_timeout(Duration::from_millis(50)).unwrap() {}
    }
}

/// The candump's requests on `iface`, in order, as text.
fn requests(log: &[CanLine], iface: &str) -> Vec<String> {
    log.iter()
        .filter(|l| l.iface == iface && !(0x0A1..=0x0BF).contains(&l.id))
        .map(|l| {
            let data: String = l.data.iter().map(|b| format!("{b:02X}")).collect();
            format!("{:03X}#{data}", l.id)
        })
        .collect()
}

fn stop_during_startup(slow: Slow, stop: Stop) {
    let dir = tempfile::tempdir().unwrap();
    let (launch_file, candump) = fixture(dir.path(), slow);
    let url = unique_lcm_url();
    let bus = Bus::new(&url);
    let mut launch = Running::spawn_in(
        dir.path(),
        &[
            "launch",
            launch_file.to_str().unwrap(),
            "--lcm-url",
            &url,
            "--quiet",
            "--log-dir",
            dir.path().to_str().unwrap(),
        ],
    );
    // Well into the start-up (which would take ~26 s, or a minute of homing).
    bus.wait_starting(&mut launch, Duration::from_secs(2));
    let stopped_at = Instant::now();
    let operator = match stop {
        Stop::Operator => Some(dualarm(
            &["stop", "--lcm-url", &url, "--reason", "test"],
            Duration::from_secs(30),
        )),
        Stop::CtrlC => {
            // SAFETY: signalling the launcher this test spawned, by its pid.
            assert_eq!(unsafe { libc::kill(launch.pid(), libc::SIGINT) }, 0);
            None
        }
        Stop::StackControl => {
            // A stop to every stack (id 0): what a module obeys whatever its stack.
            let msg = StackControl {
                utime: 0,
                stack_id: 0,
                command_id: 1,
                command: StackControl::COMMAND_STOP,
                target: String::new(),
                reason: "test".into(),
                sender: "test".into(),
            };
            bus.lcm.publish("STACK_CONTROL", &msg).unwrap();
            None
        }
    };
    bus.until_exit(&mut launch, Duration::from_secs(30));
    let took = stopped_at.elapsed();
    // Already exited: `wait` only collects its code and output.
    let finished: Finished = launch.wait(Duration::from_secs(600));
    let what = format!("{slow:?}, {stop:?}");
    if let Some(op) = operator {
        assert_eq!(op.code, Some(0), "{what}: dualarm stop\n{}", op.output());
    }

    assert!(
        took < STOP_TIMEOUT,
        "{what}: the launcher took {took:?} after the stop (stop timeout {STOP_TIMEOUT:?})\n{}",
        finished.output()
    );
    let expected = match stop {
        Stop::Operator | Stop::StackControl => 4,
        Stop::CtrlC => 130,
    };
    assert_eq!(
        finished.code,
        Some(expected),
        "{what}\n{}",
        finished.output()
    );

    // arm-io ended by itself: exit 0, not killed.
    let launch_status = bus
        .heard
        .borrow()
        .launch
        .clone()
        .expect("LAUNCH_STATUS heard");
    assert_eq!(launch_status.state, LaunchStatus::STATE_FINISHED, "{what}");
    let p = launch_status
        .processes
        .iter()
        .find(|p| p.name == "arm-io")
        .expect("arm-io in LAUNCH_STATUS");
    assert_eq!(
        (p.state, p.exit_code),
        (ProcessStatus::STATE_EXITED, 0),
        "{what}: {p:?}"
    );
    let output = finished.output();
    assert!(!output.contains("SIGKILL"), "{what}\n{output}");
    let summary = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path().join("summary.txt"))
        .find(|p| p.exists())
        .expect("the run folder's summary.txt");
    let summary = std::fs::read_to_string(summary).unwrap();
    let line = summary
        .lines()
        .find(|l| l.trim_start().starts_with("arm-io"))
        .unwrap_or_else(|| panic!("{what}: no arm-io line\n{summary}"));
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(&fields[1..3], ["Exited", "0"], "{what}: {line}\n{summary}");
    let ms = bus.heard.borrow().arm_io.clone().expect("MODULE_STATUS");
    assert_eq!(ms.state, ModuleStatus::STATE_STOPPED, "{what}: {ms:?}");

    // The halt went out on both buses, in the middle of the start-up.
    let log = read_candump(&candump).unwrap();
    for iface in ["can0", "can1"] {
        let reqs = requests(&log, iface);
        assert_eq!(
            reqs.first().map(String::as_str),
            Some("0C1#0A1A"),
            "{what}: {iface}"
        );
        let mut halts = vec!["100#02".to_string()];
        halts.extend((1..=7).map(|m| format!("0E{m}#02")));
        assert!(
            reqs.len() > 8 && reqs[reqs.len() - 8..] == halts[..],
            "{what}: {iface} ends with every module halted: {:?}",
            &reqs[reqs.len().saturating_sub(8)..]
        );
        assert!(
            !reqs
                .iter()
                .any(|r| r.starts_with("0E2#0B") || r.starts_with("0E4#0B")),
            "{what}: {iface}: no motion command (the start-up never reached its hold)"
        );
    }
    eprintln!(
        "{what}: stopped {:.2} s after the stop, arm-io exit 0, launcher exit {expected}",
        took.as_secs_f64()
    );
}

#[test]
fn dualarm_stop_during_a_slow_start_up() {
    stop_during_startup(Slow::Replies, Stop::Operator);
}

#[test]
fn ctrl_c_on_the_launcher_during_a_slow_start_up() {
    stop_during_startup(Slow::Replies, Stop::CtrlC);
}

#[test]
fn stack_control_stop_during_a_slow_start_up() {
    stop_during_startup(Slow::Replies, Stop::StackControl);
}

#[test]
fn dualarm_stop_during_a_long_homing() {
    stop_during_startup(Slow::Homing, Stop::Operator);
}

#[test]
fn ctrl_c_on_the_launcher_during_a_long_homing() {
    stop_during_startup(Slow::Homing, Stop::CtrlC);
}

#[test]
fn stack_control_stop_during_a_long_homing() {
    stop_during_startup(Slow::Homing, Stop::StackControl);
}
