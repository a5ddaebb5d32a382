//! Tests on a real SocketCAN interface, opt-in: they need a kernel with SocketCAN and a `vcan0`.
//!
//! ```text
//! sudo modprobe vcan
//! sudo ip link add dev vcan0 type vcan
//! sudo ip link set up vcan0
//! cargo test -p dualarm-arm-io --features vcan-tests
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
