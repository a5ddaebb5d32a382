//! Tests on a real SocketCAN interface, opt-in: they need a kernel with SocketCAN and a `vcan0`.
//!
//! ```text
//! sudo modprobe vcan
//! sudo ip link add dev vcan0 type vcan
//! sudo ip link set up vcan0
//! cargo test -p dualarm-arm-io --features vcan-tests -- --test-threads=1
//! ```
//!
//! `DUALARM_VCAN=vcan1` picks another interface. Each test opens its own sockets; run them one at a time
//! (`-- --test-threads=1`) so that one test's traffic does not reach another's sockets.
#![cfg(feature = "vcan-tests")]

use std::os::fd::RawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dualarm_arm_io::bus::socketcan::SocketCanBus;
use dualarm_arm_io::driver::{ArmConfig, DriverState, JointConfig};
use dualarm_arm_io::protocol::{Motion, ParamId, ParamValue, Reply, ShortState};
use dualarm_arm_io::sim::{ModuleSpec, SimChain};
use dualarm_arm_io::{ArmDriver, CanBus, ModuleId, Request};

fn iface() -> String {
    std::env::var("DUALARM_VCAN").unwrap_or_else(|_| "vcan0".into())
}

fn open() -> SocketCanBus {
    SocketCanBus::open(&iface())
        .unwrap_or_else(|e| panic!("{e} (see tests/vcan.rs for the set-up)"))
}

fn readable(fd: RawFd, timeout_ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd for the duration of the call.
    unsafe { libc::poll(&mut p, 1, timeout_ms) == 1 }
}

#[test]
fn every_protocol_frame_crosses_vcan_unchanged() {
    let mut a = open();
    let mut b = open();
    while b.recv(Duration::ZERO).unwrap().is_some() {}
    let m = ModuleId::new(3).unwrap();
    let frames = [
        Request::Reset(m).to_frame(),
        Request::HaltAll.to_frame(),
        Request::WatchdogRefresh.to_frame(),
        Request::SetParam(m, ParamValue::MinPosition(-2.0944)).to_frame(),
        Request::GetParam(m, ParamId::ActualPosition).to_frame(),
        Request::Motion(
            m,
            Motion::Step {
                position: 0.1,
                time_ms: 102,
            },
        )
        .to_frame(),
        Reply::Motion {
            module: m,
            mode: dualarm_arm_io::protocol::MotionMode::Step,
            position: 0.0,
            state: ShortState::MOVING,
            dio: 0,
        }
        .to_frame(),
    ];
    let fd = b.raw_fd().unwrap();
    for f in &frames {
        a.try_send(f).unwrap();
        assert!(readable(fd, 1000), "fd readable after {f}");
        assert_eq!(b.recv(Duration::from_secs(1)).unwrap(), Some(*f));
    }
    assert_eq!(b.recv(Duration::from_millis(20)).unwrap(), None);
}

#[test]
fn driver_runs_a_simulated_chain_over_vcan() {
    let chain_bus = open();
    let mut chain = SimChain::new(chain_bus, ModuleSpec::chain(7, 41261).unwrap()).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = Arc::clone(&stop);
    let sim = std::thread::spawn(move || {
        chain.run_realtime(&stop2).unwrap();
        chain
    });
    let joints = (1..=7u8)
        .map(|i| JointConfig {
            module: i,
            sign: if i == 2 { 1.0 } else { -1.0 },
            offset: 0.0,
            actuated: i == 2 || i == 4,
            min_position: -2.0944,
            max_position: 2.0944,
            max_velocity: 0.349,
            max_acceleration: None,
        })
        .collect();
    let mut config = ArmConfig::new("left_arm", joints);
    config.expected_serial = Some(41261);
    let mut driver = ArmDriver::new(open(), config).unwrap();
    let t0 = Instant::now();
    let clock = move || t0.elapsed();
    driver.start(clock()).unwrap();
    driver
        .wait_until_running(&clock, Duration::from_secs(5))
        .unwrap();
    let fd = driver.bus().raw_fd().unwrap();
    for k in 0..50u32 {
        let tick = Duration::from_millis(100) + Duration::from_millis(10) * k;
        driver.set_command(clock(), &[0.3, -0.3]).unwrap();
        driver.tick(clock());
        // The module's loop: poll on the bus fd until the next tick.
        while clock() < tick + Duration::from_millis(9) {
            if readable(fd, 1) {
                driver.poll(clock());
            }
        }
        driver.poll(clock());
    }
    stop.store(true, Ordering::Relaxed);
    let chain = sim.join().unwrap();
    assert_eq!(driver.state(), DriverState::Running, "{:?}", driver.fault());
    let p2 = chain.module(2).unwrap().position();
    let p4 = chain.module(4).unwrap().position();
    assert!(p2 > 0.1 && p2 < 0.2, "{p2}");
    assert!(p4 > 0.1 && p4 < 0.2, "sign −1: {p4}");
    assert!(driver.stats().bus_load > 0.0);
}

/// The `dualarm-arm-io` module itself (SocketCAN bus, real time, its poll-loop path through
/// `on_fd`) driving a simulated left arm that answers on the same interface from its own thread.
#[test]
fn the_module_drives_a_simulated_arm_over_vcan() {
    use dualarm_arm_io::ArmIo;
    use dualarm_arm_io::config::{Args, BusKind};
    use lcmtypes::dualarm::{ArmCommand, ArmStatus};
    use module_kit::{Harness, RunMode, load_setup};

    let deg = std::f64::consts::PI / 180.0;
    let q0 = [90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0];
    let mut specs = ModuleSpec::chain(7, 41261).unwrap();
    for (i, spec) in specs.iter_mut().enumerate() {
        let sign = if i == 1 { 1.0 } else { -1.0 };
        spec.position = sign * q0[i] * deg;
    }
    let mut chain = SimChain::new(open(), specs).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = Arc::clone(&stop);
    let sim = std::thread::spawn(move || {
        chain.run_realtime(&stop2).unwrap();
        chain
    });

    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let scenario = repo.join("config/scenarios/dumbo-exp1.ron");
    let joints: String = (1..=7)
        .map(|i| {
            format!(
                "(module: {i}, sign: {}, offset: Deg(0)),",
                if i == 2 { 1 } else { -1 }
            )
        })
        .collect();
    let config = format!(
        "(scenario: {:?}, arms: [(name: \"left_arm\", interface: {:?}, serial: 41261, \
         joints: [{joints}], command: Step, braked_poll: ActualPosition, \
         timeouts: (command: 0.1, reply: 0.008, startup_reply: 0.02, startup_attempts: 3), \
         bitrate: 500000)], approach: (max_velocity: Deg(5), tolerance: Deg(0.5)), \
         lockstep: (retry_timeout: 0.5, max_retries: 10), start_guard: 0.5)",
        scenario.display().to_string(),
        iface()
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("arm-io.ron");
    std::fs::write(&path, config).unwrap();
    let args = Args {
        bus: BusKind::Socketcan,
        candump: Some(dir.path().join("bus.candump")),
        ..Args::default()
    };
    let (setup, _) = load_setup::<ArmIo>(&path, &args).unwrap();
    let mut h = Harness::<ArmIo>::with_mode(setup, "arm-io", RunMode::Realtime).unwrap();
    let statuses = h.collect::<ArmStatus>("LEFT_ARM_STATUS");
    let fd = h.module().driver(0).bus().raw_fd().unwrap();
    for k in 0..100usize {
        assert!(h.advance(Duration::from_millis(10)).is_none());
        // The replies come from the chain's thread: hand them to the module as its loop would.
        while statuses.len() < k + 1 {
            assert!(readable(fd, 1000), "tick {k}: no reply within 1 s");
            assert!(h.fd_ready(fd).is_none());
        }
        // Past the 0.5 s start guard: command joint 2.
        if k >= 55 {
            let seq = statuses.last().unwrap().seq;
            let mut v = vec![0.0; 7];
            v[1] = 0.3;
            let c = ArmCommand {
                seq,
                arm_seq: seq,
                arm_name: "left_arm".into(),
                num_joints: 7,
                velocity: v,
                ..Default::default()
            };
            h.publish("LEFT_ARM_COMMAND", &c);
        }
    }
    let last = statuses.last().unwrap();
    h.terminate();
    stop.store(true, Ordering::Relaxed);
    let chain = sim.join().unwrap();
    assert_eq!(last.fault, "");
    assert_eq!(last.mode, ArmStatus::MODE_HARDWARE);
    assert_eq!(last.commanded_velocity[1], 0.3);
    assert!(
        (last.position[2] - q0[2] * deg).abs() < 1e-6,
        "braked joint 3 stays"
    );
    // Module 2 moved on (by real time, which the manual clock does not drive) and was halted.
    let m2 = chain.module(2).unwrap();
    assert!(m2.position() > q0[1] * deg, "{}", m2.position());
    assert!(
        m2.state()
            .contains(dualarm_arm_io::protocol::StateWord::HALTED)
    );
    let log = std::fs::read_to_string(dir.path().join("bus.candump")).unwrap();
    assert!(
        log.lines()
            .next()
            .unwrap()
            .ends_with(&format!("{} 0C1#0A1A", iface())),
        "{log}"
    );
}
