//! The driver core against the simulated PowerCube chain on the in-memory bus, in simulated time.

use std::time::Duration;

use dualarm_arm_io::candump::Record;
use dualarm_arm_io::driver::{ArmConfig, CommandScheme, DriverState, FaultKind, JointConfig};
use dualarm_arm_io::protocol::{
    AckForm, AckedCommand, ConfigWord, IdRole, ModuleId, Motion, ParamId, ParamValue, ReplyKind,
    Request, ShortState, StateWord,
};
use dualarm_arm_io::sim::{ModuleSpec, SimRig, StepSemantics};
use dualarm_arm_io::{CanBus, CanFrame, DriverError, SimError};

const LEFT_SERIAL: u32 = 41261;
const DEG: f64 = std::f64::consts::PI / 180.0;

fn m(id: u8) -> ModuleId {
    ModuleId::new(id).unwrap()
}

/// The thesis robot's left arm: modules 1..7, every sign negated except module 2's, ±120°, 20°/s;
/// `actuated` lists the actuated joints (1-based), the others are braked.
fn thesis_arm(actuated: &[usize]) -> ArmConfig {
    let joints = (1..=7u8)
        .map(|i| JointConfig {
            module: i,
            sign: if i == 2 { 1.0 } else { -1.0 },
            offset: 0.0,
            actuated: actuated.contains(&usize::from(i)),
            min_position: -120.0 * DEG,
            max_position: 120.0 * DEG,
            max_velocity: 20.0 * DEG,
            max_acceleration: None,
        })
        .collect();
    let mut c = ArmConfig::new("left_arm", joints);
    c.expected_serial = Some(LEFT_SERIAL);
    c
}

fn rig(config: ArmConfig) -> SimRig {
    SimRig::new(config, ModuleSpec::chain(7, LEFT_SERIAL).unwrap()).unwrap()
}

fn started(config: ArmConfig) -> SimRig {
    let mut r = rig(config);
    r.start().unwrap();
    r
}

fn is_master(frame: &CanFrame) -> bool {
    matches!(
        frame.standard_data_id().and_then(IdRole::of),
        Some(IdRole::Command(_) | IdRole::Get(_) | IdRole::Broadcast)
    )
}

fn master_text(trace: &[Record]) -> Vec<String> {
    trace
        .iter()
        .filter(|r| is_master(&r.frame))
        .map(|r| r.frame.to_string())
        .collect()
}

fn requests(trace: &[Record]) -> Vec<Request> {
    trace
        .iter()
        .filter(|r| is_master(&r.frame))
        .map(|r| Request::from_frame(&r.frame).unwrap())
        .collect()
}

fn motions(trace: &[Record]) -> Vec<(ModuleId, Motion)> {
    requests(trace)
        .into_iter()
        .filter_map(|r| match r {
            Request::Motion(m, motion) => Some((m, motion)),
            _ => None,
        })
        .collect()
}

fn halts_text() -> Vec<String> {
    let mut v = vec!["100#02".to_owned()];
    v.extend((1..=7).map(|i| format!("0E{i}#02")));
    v
}

fn step_target(motion: Motion) -> f64 {
    match motion {
        Motion::Step { position, time_ms } => {
            assert_eq!(
                time_ms, 10,
                "a step lasts the measured cycle time, one period here"
            );
            f64::from(position)
        }
        other => panic!("not FSTEP: {other:?}"),
    }
}

// --- start-up ---

#[test]
fn startup_sends_the_sequence_in_order_and_each_request_is_answered() {
    let r = started(thesis_arm(&[2, 4]));
    assert_eq!(r.driver.state(), DriverState::Running);
    let trace = r.hub.take_trace();

    let get = |p: ParamId| -> Vec<String> {
        (1..=7)
            .map(|i| Request::GetParam(m(i), p).to_frame().to_string())
            .collect()
    };
    let mut expected = vec!["0C1#0A1A".to_owned()];
    expected.extend(get(ParamId::Firmware));
    // The config words: read, and written back only if masking changes them.
    expected.extend(get(ParamId::Config));
    expected.extend((1..=7).map(|i| format!("0E{i}#00")));
    expected.extend(get(ParamId::State));
    let max_vel = Request::SetParam(m(1), ParamValue::MaxVelocity((20.0 * DEG) as f32))
        .to_frame()
        .to_string();
    for i in 1..=7 {
        // ±120° is symmetric, so the sign does not change the module limits: the bytes of
        // docs/arm-io-can.md.
        expected.push(format!("0E{i}#0845920A06C0"));
        expected.push(format!("0E{i}#0846920A0640"));
        expected.push(max_vel.replace("0E1#", &format!("0E{i}#")));
        // Read back: the limit written, then the ramp targets (docs/arm-io-can.md#velocity-limits).
        for p in [
            ParamId::MaxVelocity,
            ParamId::RampVelocity,
            ParamId::RampAcceleration,
        ] {
            expected.push(Request::GetParam(m(i), p).to_frame().to_string());
        }
    }
    expected.extend(get(ParamId::ActualPosition));
    expected.extend(["0E1#02", "0E3#02", "0E5#02", "0E6#02", "0E7#02"].map(String::from));
    // Hold: FSTEP_ACK to the current position (0.0) in one period, 10 ms (0x000A).
    expected.extend(["0E2#0B10000000000A00", "0E4#0B10000000000A00"].map(String::from));
    assert_eq!(master_text(&trace), expected);

    // One request, then its reply from the same module, strictly alternating.
    assert_eq!(trace.len(), 2 * expected.len());
    for pair in trace.chunks(2) {
        let (req, rep) = (&pair[0].frame, &pair[1].frame);
        let req_module = Request::from_frame(req).unwrap().module().unwrap();
        let rep = dualarm_arm_io::Reply::from_frame(rep).unwrap();
        assert_eq!(rep.module(), req_module, "{req} answered by {rep:?}");
    }
    // The example pair of docs/arm-io-can.md for the serial number of the left arm.
    assert_eq!(trace[1].frame.to_string(), "0A1#0A1A2DA10000");

    let info = r.driver.info();
    assert_eq!(info.serial, Some(LEFT_SERIAL));
    assert!(info.firmware.iter().all(|f| *f == Some(0x3518)));
    assert!(
        info.state
            .iter()
            .all(|s| s.is_some_and(|s| s.contains(StateWord::HOMED)))
    );

    // The modules: braked ones halted with the brake on, actuated ones holding with it released.
    for i in 1..=7u8 {
        let module = r.chain.module(i).unwrap();
        let (min, max, vmax, _) = module.limits();
        assert!((min + 120.0 * DEG).abs() < 1e-6 && (max - 120.0 * DEG).abs() < 1e-6);
        assert!((vmax - 20.0 * DEG).abs() < 1e-6);
        let braked = !(i == 2 || i == 4);
        assert_eq!(
            module.state().contains(StateWord::HALTED),
            braked,
            "module {i}"
        );
        assert_eq!(
            module.state().contains(StateWord::BRAKE_ACTIVE),
            braked,
            "module {i}"
        );
        assert_eq!(module.motions_accepted(), u64::from(!braked));
    }
}

#[test]
fn a_module_limiting_lower_than_written_starts_and_ramp_targets_nobody_answers_are_skipped() {
    let mut specs = ModuleSpec::chain(7, LEFT_SERIAL).unwrap();
    // Module 3 caps its speed at 10°/s (the config asks 20°/s); none answers 0x4F/0x50.
    specs[2].hard_max_velocity = 10.0 * DEG;
    for s in &mut specs {
        s.ramp_targets_readable = false;
    }
    let mut r = SimRig::new(thesis_arm(&[2, 4]), specs).unwrap();
    r.start().unwrap();
    assert_eq!(r.driver.state(), DriverState::Running);
    let asked = requests(&r.hub.take_trace());
    for i in 1..=7 {
        for p in [
            ParamId::MaxVelocity,
            ParamId::RampVelocity,
            ParamId::RampAcceleration,
        ] {
            assert!(
                asked.contains(&Request::GetParam(m(i), p)),
                "module {i}: {p:?} read back"
            );
        }
    }
}

#[test]
fn startup_reads_the_actual_positions_through_the_mapping() {
    let mut r = rig(thesis_arm(&[2, 4]));
    r.chain.module_mut(2).unwrap().set_position(0.3);
    r.chain.module_mut(4).unwrap().set_position(-0.5);
    r.start().unwrap();
    let j = r.driver.joints();
    assert!((j[1].position - 0.3).abs() < 1e-6, "module 2 has sign +1");
    assert!((j[3].position - 0.5).abs() < 1e-6, "module 4 has sign -1");
    assert!((j[3].module_position + 0.5).abs() < 1e-6);
    // The hold command goes to where the module is, not to zero.
    let last = motions(&r.hub.take_trace());
    assert!((step_target(last[1].1) + 0.5).abs() < 1e-6);
    assert!((r.chain.module(4).unwrap().position() + 0.5).abs() < 1e-6);
}

#[test]
fn wrong_arm_is_refused_and_halted() {
    let mut config = thesis_arm(&[2, 4]);
    config.expected_serial = Some(41253);
    let mut r = rig(config);
    let err = r.start().unwrap_err();
    let SimError::Driver(DriverError::Faulted(fault)) = err else {
        panic!("{err:?}")
    };
    assert_eq!(
        fault.kind,
        FaultKind::WrongArm {
            expected: 41253,
            found: LEFT_SERIAL
        }
    );
    let trace = master_text(&r.hub.take_trace());
    assert_eq!(trace[0], "0C1#0A1A");
    assert_eq!(
        trace[1..],
        halts_text()[..],
        "nothing but the halts after the serial"
    );
}

#[test]
fn a_module_that_is_not_homed_fails_startup() {
    let mut r = rig(thesis_arm(&[2, 4]));
    r.chain.module_mut(3).unwrap().set_homed(false);
    let Err(SimError::Driver(DriverError::Faulted(fault))) = r.start() else {
        panic!("started")
    };
    assert_eq!(fault.kind, FaultKind::NotHomed { module: m(3) });
    assert!(motions(&r.hub.take_trace()).is_empty());
}

#[test]
fn a_persistent_module_error_fails_startup() {
    let mut r = rig(thesis_arm(&[2, 4]));
    r.chain
        .module_mut(6)
        .unwrap()
        .inject_error(StateWord::POWER_FAULT);
    let Err(SimError::Driver(DriverError::Faulted(fault))) = r.start() else {
        panic!("started")
    };
    let FaultKind::ModuleStateError { module, state } = fault.kind else {
        panic!("{fault}")
    };
    assert_eq!(module, m(6));
    assert!(state.contains(StateWord::ERROR | StateWord::POWER_FAULT));
}

/// A chain whose modules are all in a reference run of `run` at power-up.
fn referencing(run: Duration) -> SimRig {
    let mut specs = ModuleSpec::chain(7, LEFT_SERIAL).unwrap();
    for s in &mut specs {
        s.reference_run = run;
    }
    SimRig::new(thesis_arm(&[2, 4]), specs).unwrap()
}

#[test]
fn a_module_in_its_reference_run_is_waited_for_never_moved() {
    let mut r = referencing(Duration::from_secs(3));
    r.driver.start(r.now).unwrap();
    r.settle_ms(2900).unwrap();
    assert_eq!(r.driver.state(), DriverState::Starting, "still homing");
    let trace = r.hub.take_trace();
    assert!(motions(&trace).is_empty(), "nothing moved meanwhile");
    // Module 1's state read again every 100 ms while it homes.
    let polls = master_text(&trace)
        .iter()
        .filter(|f| *f == "0C1#0A27")
        .count();
    assert!((28..=30).contains(&polls), "{polls} state reads");
    r.run_startup(Duration::from_secs(1)).unwrap();
    assert!(
        r.now < Duration::from_millis(3200),
        "started at {:?}",
        r.now
    );
    assert!(
        r.chain
            .modules()
            .iter()
            .all(|m| m.state().contains(StateWord::HOMED))
    );
}

#[test]
fn a_reference_run_longer_than_the_homing_timeout_fails_startup() {
    let mut r = referencing(Duration::from_secs(600));
    r.driver.start(r.now).unwrap();
    let timeout = r.driver.config().homing_timeout;
    let err = r.run_startup(timeout + Duration::from_secs(1)).unwrap_err();
    let SimError::Driver(DriverError::Faulted(fault)) = err else {
        panic!("{err}")
    };
    assert_eq!(fault.kind, FaultKind::NotHomed { module: m(1) });
    assert!(fault.time >= timeout, "gave up at {:?}", fault.time);
    assert!(motions(&r.hub.take_trace()).is_empty());
}

#[test]
fn a_slow_chain_within_the_reply_timeouts_starts_and_cycles() {
    let mut r = rig(thesis_arm(&[2, 4]));
    r.chain.set_reply_delay(Duration::from_millis(7));
    r.driver.start(r.now).unwrap();
    r.run_startup(Duration::from_secs(2)).unwrap();
    // One request at a time: about 7 ms per start-up request.
    let requests = requests(&r.hub.take_trace()).len() as u32;
    assert!(
        r.now >= Duration::from_millis(7) * requests,
        "{requests} requests by {:?}",
        r.now
    );
    // The cycle's replies come within the 8 ms reply timeout.
    for _ in 0..20 {
        r.cycle(Some(&[0.1, 0.1])).unwrap();
        r.settle_ms(1).unwrap();
    }
    assert_eq!(r.driver.state(), DriverState::Running);
    // Beyond the reply timeout: a fault.
    r.chain.set_reply_delay(Duration::from_millis(9));
    for _ in 0..3 {
        r.cycle(Some(&[0.1, 0.1])).unwrap();
    }
    let fault = r.driver.fault().expect("faulted");
    assert!(matches!(fault.kind, FaultKind::NoReply { .. }), "{fault}");
}

#[test]
fn startup_retries_a_lost_reply_then_gives_up() {
    // Lost twice, then answered: start-up completes.
    let mut r = rig(thesis_arm(&[2, 4]));
    r.chain.module_mut(5).unwrap().set_mute(true);
    r.driver.start(r.now).unwrap();
    r.settle_ms(30).unwrap();
    r.chain.module_mut(5).unwrap().set_mute(false);
    r.run_startup(Duration::from_secs(1)).unwrap();
    assert_eq!(r.driver.stats().startup_retries, 2);

    // Never answered: a fault after the configured attempts.
    let mut r = rig(thesis_arm(&[2, 4]));
    r.chain.module_mut(5).unwrap().set_mute(true);
    let Err(SimError::Driver(DriverError::Faulted(fault))) = r.start() else {
        panic!("started")
    };
    assert_eq!(
        fault.kind,
        FaultKind::NoReply {
            module: m(5),
            request: Request::GetParam(m(5), ParamId::Firmware)
        }
    );
    let sent = master_text(&r.hub.take_trace());
    assert_eq!(sent.iter().filter(|f| *f == "0C5#0A1D").count(), 3);
}

// --- the cycle ---

#[test]
fn steady_cycle_at_100_hz_with_7_modules() {
    let mut r = started(thesis_arm(&[1, 2, 3, 4, 5, 6, 7]));
    r.hub.take_trace();
    let v: Vec<f64> = (1..=7).map(|i| 0.04 * f64::from(i)).collect();
    for _ in 0..101 {
        let report = r.cycle(Some(&v)).unwrap();
        assert_eq!(report.state, DriverState::Running);
        assert_eq!(report.frames_sent, 7);
        assert!(!report.stale_command && !report.overrun && !report.clamped);
    }
    let trace = r.hub.take_trace();
    // Exactly one motion command per module per cycle, in module order.
    let sent = motions(&trace);
    assert_eq!(sent.len(), 7 * 101);
    for (k, (module, motion)) in sent.iter().enumerate() {
        assert_eq!(module.get() as usize, k % 7 + 1);
        assert!(matches!(motion, Motion::Step { time_ms: 10, .. }));
    }
    assert_eq!(
        master_text(&trace).len(),
        sent.len(),
        "nothing else on the bus"
    );

    // Positions follow exactly: each step starts at the previous one's target and moves v·P on,
    // and each reply reports where the module is as the next step arrives (the previous
    // target), so after 100 periods a joint has gone v·1 s (f32 targets on the wire).
    for (j, js) in r.driver.joints().iter().enumerate() {
        let expected = v[j] * 1.0;
        assert!(
            (js.position - expected).abs() < 1e-4,
            "joint {}: {} after 1 s, expected {expected}",
            j + 1,
            js.position
        );
        let ratio = js.velocity / v[j];
        assert!(
            (ratio - 1.0).abs() < 1e-3,
            "joint {}: velocity ratio {ratio}",
            j + 1
        );
        assert_eq!(js.commanded_velocity, v[j]);
        // The reported position is the module's (sign −1 except module 2).
        let module = r.chain.module(js.module.get()).unwrap();
        let sign = if j == 1 { 1.0 } else { -1.0 };
        assert!((js.module_position - sign * js.position).abs() < 1e-12);
        assert!(
            (module.position() - js.module_position).abs() < v[j] * 0.0105,
            "within one period of motion"
        );
    }

    let stats = r.driver.stats();
    assert_eq!(stats.overruns, 0);
    assert_eq!(stats.tx_retries, 0);
    assert_eq!(stats.unexpected_replies, 0);
    // 7 × (135 + 135) bits per 10 ms of 500 kbit/s, as docs/arm-io-can.md#each-cycle estimates
    // ("about a third").
    assert!(
        (stats.bus_load - 0.378).abs() < 0.004,
        "bus load {}",
        stats.bus_load
    );
    assert!((r.driver.config().estimated_bus_load().unwrap() - 0.378).abs() < 1e-9);
}

#[test]
fn braked_joints_are_only_polled() {
    let mut r = started(thesis_arm(&[2, 4]));
    r.hub.take_trace();
    for _ in 0..20 {
        assert_eq!(r.cycle(Some(&[0.1, -0.1])).unwrap().frames_sent, 7);
    }
    let reqs = requests(&r.hub.take_trace());
    for req in &reqs {
        match req {
            Request::Motion(module, _) => {
                assert!(module.get() == 2 || module.get() == 4, "{req:?}")
            }
            Request::GetParam(module, ParamId::ActualPosition) => {
                assert!(![2, 4].contains(&module.get()))
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    for i in [1, 3, 5, 6, 7] {
        let module = r.chain.module(i).unwrap();
        assert!(
            module
                .state()
                .contains(StateWord::BRAKE_ACTIVE | StateWord::HALTED)
        );
        assert_eq!(module.motions_accepted(), 0);
    }
    // Joint 4 has sign −1: a positive module motion for a negative joint command.
    assert!(r.chain.module(4).unwrap().position() > 0.0);
    assert!(r.driver.joints()[3].position < 0.0);
    assert!(r.driver.joints()[1].position > 0.0);
}

#[test]
fn braked_joints_polled_with_0x62_tolerate_their_halted_state() {
    let mut config = thesis_arm(&[2, 4]);
    config.braked_poll = ParamId::PositionStateDio;
    let mut r = started(config);
    r.chain.module_mut(6).unwrap().set_position(-5.0 * DEG);
    for _ in 0..5 {
        r.cycle(Some(&[0.0, 0.0])).unwrap();
    }
    assert_eq!(r.driver.state(), DriverState::Running);
    let j6 = r.driver.joints()[5];
    assert!((j6.position - 5.0 * DEG).abs() < 1e-6);
    assert!(
        j6.short_state.unwrap().contains(ShortState::ERROR),
        "halted reads as not OK"
    );
}

#[test]
fn sign_and_offset_map_commands_positions_and_limits() {
    let joint = |module: u8, sign: f64, offset: f64| JointConfig {
        module,
        sign,
        offset,
        actuated: true,
        min_position: -1.0,
        max_position: 1.0,
        max_velocity: 0.3,
        max_acceleration: Some(0.8),
    };
    let config = ArmConfig::new("test", vec![joint(1, 1.0, -0.25), joint(2, -1.0, 0.5)]);
    let mut r = SimRig::new(config, ModuleSpec::chain(2, 1).unwrap()).unwrap();
    r.chain.module_mut(1).unwrap().set_position(0.1);
    r.chain.module_mut(2).unwrap().set_position(0.2);
    r.start().unwrap();
    let startup = master_text(&r.hub.take_trace());
    let set = |module: u8, v: ParamValue| Request::SetParam(m(module), v).to_frame().to_string();
    // Joint [−1, 1]: module 1 (q = p − 0.25) gets [−0.75, 1.25]; module 2 (q = −p + 0.5) [−0.5, 1.5].
    for expected in [
        set(1, ParamValue::MinPosition(-0.75)),
        set(1, ParamValue::MaxPosition(1.25)),
        set(2, ParamValue::MinPosition(-0.5)),
        set(2, ParamValue::MaxPosition(1.5)),
        set(2, ParamValue::MaxAcceleration(0.8)),
    ] {
        assert!(startup.contains(&expected), "{expected} not in {startup:?}");
    }
    let j = r.driver.joints();
    assert!((j[0].position - (0.1 - 0.25)).abs() < 1e-6);
    assert!((j[1].position - (-0.2 + 0.5)).abs() < 1e-6);

    r.cycle(Some(&[0.2, 0.1])).unwrap();
    let sent = motions(&r.hub.take_trace());
    // Module 1 moves with the joint, module 2 against it: p ± v·D, D = one period.
    assert!((step_target(sent[0].1) - (0.1 + 0.2 * 0.01)).abs() < 1e-6);
    assert!((step_target(sent[1].1) - (0.2 - 0.1 * 0.01)).abs() < 1e-6);
    for _ in 0..50 {
        r.cycle(Some(&[0.2, 0.1])).unwrap();
    }
    let j = r.driver.joints();
    assert!(
        (j[0].velocity - 0.2).abs() < 2e-3 && (j[1].velocity - 0.1).abs() < 1e-3,
        "{j:?}"
    );
    assert!(r.chain.module(2).unwrap().position() < 0.2);
}

#[test]
fn commands_are_clamped_to_the_velocity_limit_and_never_push_past_a_position_limit() {
    let mut r = rig(thesis_arm(&[2, 4]));
    // Module 2 (sign +1) at joint 2's max; module 4 (sign −1) at joint 4's min, i.e. its module max.
    r.chain.module_mut(2).unwrap().set_position(120.0 * DEG);
    r.chain.module_mut(4).unwrap().set_position(120.0 * DEG);
    r.start().unwrap();
    r.hub.take_trace();
    // Outward on both: they hold.
    let report = r.cycle(Some(&[1.0, -0.1])).unwrap();
    assert!(report.clamped);
    assert_eq!(r.driver.joints()[1].commanded_velocity, 20.0 * DEG);
    let sent = motions(&r.hub.take_trace());
    assert!((step_target(sent[0].1) - 120.0 * DEG).abs() < 1e-6);
    assert!((step_target(sent[1].1) - 120.0 * DEG).abs() < 1e-6);
    // Inward: both move, joint 2 at most at the velocity limit.
    r.cycle(Some(&[-1.0, 0.1])).unwrap();
    let sent = motions(&r.hub.take_trace());
    assert!((step_target(sent[0].1) - (120.0 - 20.0 * 0.01) * DEG).abs() < 1e-6);
    assert!((step_target(sent[1].1) - (120.0 * DEG - 0.1 * 0.01)).abs() < 1e-6);
    assert_eq!(r.driver.stats().clamped_cycles, 2);
}

#[test]
fn bad_commands_are_refused_and_the_previous_one_ages() {
    let mut r = started(thesis_arm(&[2, 4]));
    assert!(matches!(
        r.driver.set_command(r.now, &[0.1]),
        Err(DriverError::CommandLength {
            expected: 2,
            got: 1
        })
    ));
    assert!(matches!(
        r.driver.set_command(r.now, &[0.1, f64::NAN]),
        Err(DriverError::CommandNotFinite(_))
    ));
    assert!(
        r.cycle(None).unwrap().stale_command,
        "nothing valid was ever set"
    );
}

#[test]
fn a_stale_command_stops_the_joints() {
    let mut r = started(thesis_arm(&[2, 4]));
    r.cycle(Some(&[0.2, 0.2])).unwrap();
    let mut reports = Vec::new();
    for _ in 0..40 {
        reports.push(r.cycle(None).unwrap());
    }
    // The command is 100 ms old after 10 more cycles; from then on joints hold.
    let stale: Vec<bool> = reports.iter().map(|c| c.stale_command).collect();
    assert!(
        stale[..10].iter().all(|s| !s) && stale[10..].iter().all(|s| *s),
        "{stale:?}"
    );
    assert_eq!(r.driver.stats().stale_cycles, 30);
    let trace = r.hub.take_trace();
    let sent = motions(&trace);
    let last_module_2 = sent.iter().rev().find(|(m, _)| m.get() == 2).unwrap().1;
    let p2 = r.driver.joints()[1].module_position;
    assert!(
        (step_target(last_module_2) - p2).abs() < 1e-6,
        "hold = FSTEP to the current position"
    );
    let before = r.chain.module(2).unwrap().position();
    for _ in 0..10 {
        r.cycle(None).unwrap();
    }
    assert!((r.chain.module(2).unwrap().position() - before).abs() < 1e-9);
    assert_eq!(r.driver.joints()[1].commanded_velocity, 0.0);
    assert_eq!(r.driver.state(), DriverState::Running);
}

/// The Step scheme's stop bound (docs/arm-io-can.md#stop-bound): when the commands stop (the
/// process dies here, mid-run, at a seeded cycle), every joint is at rest within 4·D_max of
/// the last step command and within 3·v_max·D_max of the last position it reported, D_max the
/// longest step (1.5 periods) and v_max its speed limit, whether the module replaces a step in
/// progress or buffers the next one behind it. The ticks jitter by up to 3 ms, so steps arrive
/// early (and buffer) as well as late.
#[test]
fn fstep_stops_every_joint_within_the_stated_bound_whether_steps_replace_or_buffer() {
    let v_max = 20.0 * DEG;
    for semantics in [StepSemantics::Replace, StepSemantics::Buffer] {
        let (mut buffered, mut reported_full) = (0, 0);
        for seed in 1..=25u64 {
            let mut r = started(thesis_arm(&[2, 4]));
            r.chain.set_step_semantics(semantics);
            let period = r.driver.config().period;
            let (_, d_max) = r.driver.config().step_time_range();
            let mut rng = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            let mut next = move || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            };
            let t0 = r.now;
            let stop_after = 20 + next() % 80;
            let mut last_command = t0;
            for k in 0..stop_after {
                let t = t0 + period * k as u32 + Duration::from_micros(next() % 3000);
                r.hub.set_time(t);
                r.chain.advance_to(t);
                // Full speed, reversing now and then (a step against the one in progress).
                let v = if (k / 15) % 2 == 0 { v_max } else { -v_max };
                r.driver.set_command(t, &[v, -v]).unwrap();
                let report = r.driver.tick(t);
                assert_eq!(
                    report.state,
                    DriverState::Running,
                    "{semantics:?} seed {seed}"
                );
                r.chain.step(t).unwrap();
                r.driver.poll(t);
                last_command = t;
            }
            let reported: Vec<f64> = [1, 3].map(|j| r.driver.joints()[j].module_position).into();
            reported_full += r.driver.stats().replies_buffer_full;
            r.chain.advance_to(last_command + d_max * 4);
            for (i, module) in [2u8, 4].into_iter().enumerate() {
                let m = r.chain.module(module).unwrap();
                assert!(
                    m.velocity() == 0.0 && !m.step_in_progress(),
                    "{semantics:?} seed {seed}: module {module} still moving 4·D_max after the last step"
                );
                let rest = m.position();
                let distance = (rest - reported[i]).abs();
                assert!(
                    distance <= 3.0 * v_max * d_max.as_secs_f64() + 1e-6,
                    "{semantics:?} seed {seed}: module {module} came to rest {distance} rad from its last reported position"
                );
                buffered += m.steps_buffered().0;
            }
            r.chain.advance_to(last_command + Duration::from_secs(2));
            for module in [2u8, 4] {
                let m = r.chain.module(module).unwrap();
                assert_eq!(
                    m.velocity(),
                    0.0,
                    "{semantics:?} seed {seed}: module {module}"
                );
            }
        }
        // The driver reads the buffer-full bit (0x80) of the motion replies.
        if semantics == StepSemantics::Buffer {
            assert!(buffered > 0, "the jitter made steps wait behind others");
            assert!(reported_full > 0, "and the replies said so");
        } else {
            assert_eq!((buffered, reported_full), (0, 0));
        }
    }
}

/// A module whose config word has sync motion (it would wait for a start broadcast arm-io never
/// sends) or disable-ack (its SETs would go unanswered): start-up writes the word back with both
/// cleared, the rest kept, reads it back, and the arm moves.
#[test]
fn the_config_word_is_written_back_without_sync_motion_and_disable_ack() {
    for bits in [
        ConfigWord::SYNC_MOTION,
        ConfigWord::DISABLE_ACK,
        ConfigWord::SYNC_MOTION | ConfigWord::DISABLE_ACK,
    ] {
        let mut r = rig(thesis_arm(&[2, 4]));
        let kept = ConfigWord::BRAKE_PRESENT | ConfigWord::SWR_ENABLED;
        r.chain.module_mut(2).unwrap().set_config(kept | bits);
        r.start().unwrap_or_else(|e| panic!("{bits:?}: {e}"));
        let written = Request::SetParam(m(2), ParamValue::Config(kept))
            .to_frame()
            .to_string();
        let startup = master_text(&r.hub.take_trace());
        assert!(
            startup.contains(&written),
            "{bits:?}: {written} not in {startup:?}"
        );
        assert!(
            !startup.iter().any(|f| f.starts_with("0E4#0839")),
            "module 4 needed no write"
        );
        assert_eq!(r.chain.module(2).unwrap().config(), kept, "{bits:?}");
        for _ in 0..20 {
            r.cycle(Some(&[0.1, 0.1])).unwrap();
        }
        assert!(
            r.chain.module(2).unwrap().position() > 0.015,
            "{bits:?}: it moves"
        );
    }
}

/// Reset, home and halt acknowledged as `[cmd]` (pcio-sns's only form) or `[cmd][0x64]`: the
/// start-up runs either way, and the driver records the form it saw.
#[test]
fn the_start_up_takes_short_and_long_acknowledges_and_records_the_form() {
    for (form, dlc) in [(AckForm::Short, 1), (AckForm::Long, 2)] {
        let mut r = rig(thesis_arm(&[2, 4]));
        r.chain.set_ack_form(form);
        r.start().unwrap();
        let reset = r
            .driver
            .reply_forms()
            .iter()
            .find(|f| f.kind == ReplyKind::Ack(AckedCommand::Reset))
            .copied()
            .expect("a reset acknowledge");
        assert_eq!(reset.dlc, dlc, "{form:?}");
        for _ in 0..20 {
            let report = r.cycle(Some(&[0.1, 0.1])).unwrap();
            assert_eq!(report.state, DriverState::Running, "{form:?}");
        }
        assert!(r.driver.joints()[1].position > 0.01, "{form:?}: it moves");
    }
}

#[test]
fn fvel_scheme_refreshes_the_module_watchdog_every_cycle() {
    let mut config = thesis_arm(&[2, 4]);
    config.scheme = CommandScheme::Velocity;
    let mut r = started(config);
    let startup = master_text(&r.hub.take_trace());
    assert!(
        startup.contains(&"0C2#0A39".to_owned())
            && startup.contains(&"0E2#083900000001".to_owned())
    );
    assert!(startup.ends_with(&["0E2#0B1100000000".to_owned(), "0E4#0B1100000000".to_owned()]));
    assert!(
        r.chain
            .module(2)
            .unwrap()
            .config()
            .contains(dualarm_arm_io::protocol::ConfigWord::WATCHDOG_ENABLE)
    );
    for _ in 0..100 {
        assert_eq!(r.cycle(Some(&[0.2, 0.1])).unwrap().frames_sent, 8);
    }
    let sent = master_text(&r.hub.take_trace());
    assert_eq!(sent.iter().filter(|f| *f == "100#07").count(), 100);
    assert!(
        sent.chunks(8).all(|c| c[0] == "100#07"),
        "refresh first in each cycle"
    );
    // FVEL tracks exactly: 0.2 rad/s for 1 s.
    let p = r.chain.module(2).unwrap().position();
    assert!((p - 0.2).abs() < 0.003, "{p}");
    // The driver stops: the modules' watchdogs halt them within 50 ms, then the next reply faults.
    r.chain.advance_to(r.now + Duration::from_millis(200));
    let module = r.chain.module(2).unwrap();
    assert_eq!(module.velocity(), 0.0);
    assert!(module.state().contains(StateWord::COMMUNICATION_ERROR));
    assert!((module.position() - p).abs() < 0.2 * 0.06);
    r.now += Duration::from_millis(200);
    r.cycle(Some(&[0.2, 0.1])).unwrap();
    let fault = r.driver.fault().unwrap();
    assert!(
        matches!(fault.kind, FaultKind::ModuleError { module, .. } if module == m(2)),
        "{fault}"
    );
}

#[test]
fn a_missing_reply_is_a_fault_at_the_reply_deadline_not_only_at_the_next_tick() {
    let mut r = started(thesis_arm(&[2, 4]));
    r.cycle(Some(&[0.1, 0.1])).unwrap();
    assert_eq!(r.driver.next_deadline(), None, "everything answered");
    r.chain.module_mut(2).unwrap().set_mute(true);
    let t = r.now;
    r.driver.tick(t);
    r.chain.step(t).unwrap();
    r.driver.poll(t);
    assert_eq!(r.driver.next_deadline(), Some(t + Duration::from_millis(8)));
    r.driver.poll(t + Duration::from_millis(7));
    assert_eq!(r.driver.state(), DriverState::Running);
    r.driver.poll(t + Duration::from_millis(8));
    let fault = r.driver.fault().unwrap();
    assert!(
        matches!(fault.kind, FaultKind::NoReply { module, .. } if module == m(2)),
        "{fault}"
    );
    assert_eq!(fault.time, t + Duration::from_millis(8));
}

#[test]
fn late_ticks_are_reported_as_overruns() {
    let mut r = started(thesis_arm(&[2, 4]));
    r.cycle(None).unwrap();
    assert!(!r.cycle(None).unwrap().overrun);
    r.now += Duration::from_millis(20);
    assert!(r.cycle(None).unwrap().overrun);
    assert_eq!(r.driver.stats().overruns, 1);
}

#[test]
fn frames_for_others_are_ignored() {
    let mut r = started(thesis_arm(&[2, 4]));
    let mut gripper = r.hub.endpoint("gripper");
    // The PG70 gripper (id 8) answering someone, another master's GET, an extended frame.
    for text in ["0A8#0A3C00000000", "0C8#0A3C", "12345678#00"] {
        gripper
            .try_send(&dualarm_arm_io::candump::parse_frame(text).unwrap())
            .unwrap();
    }
    for _ in 0..3 {
        r.cycle(Some(&[0.1, 0.1])).unwrap();
    }
    assert_eq!(r.driver.state(), DriverState::Running);
    assert_eq!(r.driver.stats().foreign_frames, 3);
}

// --- faults ---

enum Injected {
    ModuleError,
    Mute,
    Garbled,
    BusOff,
}

fn inject(r: &mut SimRig, what: &Injected) {
    match what {
        Injected::ModuleError => r
            .chain
            .module_mut(4)
            .unwrap()
            .inject_error(StateWord::FOLLOWING_ERROR),
        Injected::Mute => r.chain.module_mut(4).unwrap().set_mute(true),
        Injected::Garbled => r.chain.module_mut(4).unwrap().set_garbled(true),
        Injected::BusOff => r.chain.inject_bus_off(),
    }
}

fn clear(r: &mut SimRig, what: &Injected) {
    match what {
        Injected::ModuleError => {}
        Injected::Mute => r.chain.module_mut(4).unwrap().set_mute(false),
        Injected::Garbled => r.chain.module_mut(4).unwrap().set_garbled(false),
        Injected::BusOff => r.chain.restart_bus(),
    }
}

fn fault_halts_the_chain_until_reset(what: Injected) {
    let mut r = started(thesis_arm(&[2, 4]));
    for _ in 0..10 {
        r.cycle(Some(&[0.2, 0.2])).unwrap();
    }
    r.hub.take_trace();
    inject(&mut r, &what);
    let mut cycles = 0;
    while r.driver.state() == DriverState::Running {
        r.cycle(Some(&[0.2, 0.2])).unwrap();
        cycles += 1;
        assert!(cycles <= 2, "fault not detected within two cycles");
    }
    assert_eq!(r.driver.state(), DriverState::Faulted);
    let fault = r.driver.fault().unwrap().clone();
    match (&what, &fault.kind) {
        (Injected::ModuleError, FaultKind::ModuleError { module, state }) => {
            assert_eq!(*module, m(4));
            assert!(state.contains(ShortState::ERROR));
        }
        (
            Injected::Mute,
            FaultKind::NoReply {
                module,
                request: Request::Motion(..),
            },
        ) => assert_eq!(*module, m(4)),
        (Injected::Garbled, FaultKind::BadReply { module, detail }) => {
            assert_eq!(*module, m(4));
            assert!(detail.contains("DLC"), "{detail}");
        }
        (Injected::BusOff, FaultKind::BusOff) => {
            assert_eq!(
                r.driver.pending_halts(),
                8,
                "bus-off: halts wait for the bus"
            );
            assert!(matches!(
                r.driver.reset(r.now),
                Err(DriverError::HaltPending)
            ));
            r.chain.restart_bus();
            r.cycle(Some(&[0.2, 0.2])).unwrap();
        }
        (_, other) => panic!("wrong fault {other:?}"),
    }
    assert_eq!(r.driver.pending_halts(), 0);

    // The whole chain was halted, broadcast first, then each module; nothing moves any more.
    let positions: Vec<f64> = r.chain.modules().iter().map(|m| m.position()).collect();
    let accepted: Vec<u64> = r
        .chain
        .modules()
        .iter()
        .map(|m| m.motions_accepted())
        .collect();
    for _ in 0..20 {
        r.cycle(Some(&[0.2, 0.2])).unwrap();
        assert_eq!(r.driver.state(), DriverState::Faulted);
    }
    let trace = r.hub.take_trace();
    let sent = master_text(&trace);
    let first_halt = sent
        .iter()
        .position(|f| f == "100#02")
        .expect("halt-all sent");
    assert_eq!(sent[first_halt..first_halt + 8], halts_text()[..]);
    assert_eq!(
        sent.iter().filter(|f| f.as_str() == "100#02").count(),
        1,
        "halts sent once"
    );
    let after: Vec<_> = requests(&trace[..])
        .into_iter()
        .skip(first_halt + 8)
        .collect();
    assert!(
        !after.is_empty(),
        "positions are still polled while faulted"
    );
    assert!(
        after
            .iter()
            .all(|r| matches!(r, Request::GetParam(_, ParamId::ActualPosition))),
        "{after:?}"
    );
    for (i, module) in r.chain.modules().iter().enumerate() {
        assert!(
            module.state().contains(StateWord::HALTED),
            "module {}",
            i + 1
        );
        assert_eq!(module.position(), positions[i]);
        assert_eq!(module.motions_accepted(), accepted[i]);
    }

    // Reset: start-up again; joints hold until a new command arrives.
    clear(&mut r, &what);
    r.settle_ms(2).unwrap();
    r.driver.reset(r.now).unwrap();
    r.run_startup(Duration::from_secs(1)).unwrap();
    let startup = master_text(&r.hub.take_trace());
    assert_eq!(startup[0], "0C1#0A1A");
    let report = r.cycle(None).unwrap();
    assert!(
        report.stale_command,
        "the pre-fault command is not replayed"
    );
    let p4 = r.chain.module(4).unwrap().position();
    r.cycle(None).unwrap();
    assert!(
        (r.chain.module(4).unwrap().position() - p4).abs() < 1e-6,
        "holds"
    );
    for _ in 0..10 {
        r.cycle(Some(&[0.2, 0.2])).unwrap();
    }
    assert_eq!(r.driver.state(), DriverState::Running);
    assert!(
        r.chain.module(4).unwrap().position() < p4 - 0.01,
        "moves again (sign −1)"
    );
    assert_eq!(r.driver.stats().faults, 1);
}

#[test]
fn module_error_halts_the_chain_until_reset() {
    fault_halts_the_chain_until_reset(Injected::ModuleError);
}

#[test]
fn missing_reply_halts_the_chain_until_reset() {
    fault_halts_the_chain_until_reset(Injected::Mute);
}

#[test]
fn garbled_reply_halts_the_chain_until_reset() {
    fault_halts_the_chain_until_reset(Injected::Garbled);
}

#[test]
fn bus_off_halts_the_chain_until_reset() {
    fault_halts_the_chain_until_reset(Injected::BusOff);
}

#[test]
fn reset_and_start_are_refused_in_the_wrong_state() {
    let mut r = started(thesis_arm(&[2, 4]));
    assert!(matches!(
        r.driver.reset(r.now),
        Err(DriverError::InvalidState {
            operation: "reset",
            state: "running"
        })
    ));
    assert!(matches!(
        r.driver.start(r.now),
        Err(DriverError::InvalidState {
            operation: "start",
            ..
        })
    ));
}

#[test]
fn a_requested_halt_behaves_like_a_fault() {
    let mut r = started(thesis_arm(&[2, 4]));
    r.cycle(Some(&[0.1, 0.1])).unwrap();
    r.hub.take_trace();
    r.driver.halt(r.now);
    assert_eq!(r.driver.fault().unwrap().kind, FaultKind::Requested);
    assert_eq!(master_text(&r.hub.take_trace()), halts_text());
    // Asking again sends the halts again.
    r.driver.halt(r.now);
    assert_eq!(master_text(&r.hub.take_trace()), halts_text());
}

// --- ENOBUFS ---

#[test]
fn a_full_transmit_queue_is_backed_off_without_losing_frames() {
    let mut r = started(thesis_arm(&[1, 2, 3, 4, 5, 6, 7]));
    r.cycle(Some(&[0.1; 7])).unwrap();
    r.hub.take_trace();
    r.driver.bus().inject_tx_full(3);
    let report = r.cycle(Some(&[0.1; 7])).unwrap();
    assert_eq!(report.state, DriverState::Running);
    assert_eq!((report.frames_sent, report.tx_retries), (7, 3));
    let sent = motions(&r.hub.take_trace());
    let order: Vec<u8> = sent.iter().map(|(m, _)| m.get()).collect();
    assert_eq!(order, [1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(r.driver.stats().tx_retries, 3);
    assert_eq!(r.driver.bus().stats().backoff, Duration::from_micros(700));
}

#[test]
fn halts_are_never_dropped_when_the_queue_stays_full() {
    let mut r = started(thesis_arm(&[2, 4]));
    r.cycle(Some(&[0.1, 0.1])).unwrap();
    r.hub.take_trace();
    r.driver.bus().hold_tx_full(true);
    let report = r.cycle(Some(&[0.1, 0.1])).unwrap();
    assert_eq!(report.state, DriverState::Faulted);
    assert!(
        matches!(&r.driver.fault().unwrap().kind, FaultKind::Transmit { detail } if detail.contains("still full"))
    );
    // The halts outlive their back-off budget and every later poll.
    for _ in 0..10 {
        r.cycle(Some(&[0.1, 0.1])).unwrap();
        assert_eq!(r.driver.pending_halts(), 8);
    }
    assert!(master_text(&r.hub.take_trace()).is_empty());
    assert!(matches!(
        r.driver.reset(r.now),
        Err(DriverError::HaltPending)
    ));
    r.driver.bus().hold_tx_full(false);
    r.driver.poll(r.now);
    assert_eq!(r.driver.pending_halts(), 0);
    assert_eq!(
        master_text(&r.hub.take_trace()),
        halts_text(),
        "all of them, in order, once"
    );
}

// --- real time ---

#[test]
fn works_in_real_time_against_a_chain_on_another_thread() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Instant;

    use dualarm_arm_io::ArmDriver;
    use dualarm_arm_io::bus::memory::MemoryHub;
    use dualarm_arm_io::sim::SimChain;

    let hub = MemoryHub::new("can0");
    let mut chain = SimChain::new(
        hub.endpoint("modules"),
        ModuleSpec::chain(7, LEFT_SERIAL).unwrap(),
    )
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = Arc::clone(&stop);
    let sim = std::thread::spawn(move || {
        chain.run_realtime(&stop2).unwrap();
        chain
    });
    // A 20 ms period leaves room for a loaded machine: replies only have to be in by the next tick.
    let mut config = thesis_arm(&[2, 4]);
    config.period = Duration::from_millis(20);
    config.reply_timeout = Duration::from_millis(20);
    let mut driver = ArmDriver::new(hub.endpoint("arm-io"), config).unwrap();
    let t0 = Instant::now();
    let clock = move || t0.elapsed();
    driver.start(clock()).unwrap();
    driver
        .wait_until_running(&clock, Duration::from_secs(5))
        .unwrap();
    for k in 0..15u32 {
        let tick = Duration::from_millis(20) * k + Duration::from_millis(200);
        std::thread::sleep(tick.saturating_sub(clock()));
        driver.set_command(clock(), &[0.3, 0.0]).unwrap();
        driver.tick(clock());
        // As the module's loop would: poll until the cycle's replies are in (or the deadline faults).
        while driver.next_deadline().is_some() {
            std::thread::sleep(Duration::from_micros(500));
            driver.poll(clock());
        }
    }
    stop.store(true, Ordering::Relaxed);
    let chain = sim.join().unwrap();
    assert_eq!(driver.state(), DriverState::Running, "{:?}", driver.fault());
    let p = chain.module(2).unwrap().position();
    // 15 periods of 0.3 rad/s at T/(T + P) = 0.12/0.14.
    assert!(p > 0.06 && p < 0.12, "{p}");
    assert!(driver.joints()[1].position > 0.05);
}

// --- firmware and angles ---

/// libm5api refuses 0x62 below firmware 0x2518 and from 0x3500 to 0x3517 (docs/arm-io-can.md#firmware):
/// a module polled with it (a braked joint with `braked_poll: PositionStateDio`) whose firmware
/// is one of those faults the start-up naming the module and the version; the same firmware is
/// fine when nothing polls the module with 0x62, and the simulated module leaves a GET of 0x62
/// unanswered as the real one would.
#[test]
fn a_module_polled_with_0x62_whose_firmware_lacks_it_fails_the_startup() {
    for (version, supported) in [
        (0x2517, false),
        (0x3500, false),
        (0x3517, false),
        (0x2518, true),
        (0x3518, true),
    ] {
        let mut config = thesis_arm(&[2, 4]);
        config.braked_poll = ParamId::PositionStateDio;
        let mut r = rig(config);
        r.chain.module_mut(3).unwrap().set_firmware(version);
        let started = r.start();
        if supported {
            started.unwrap_or_else(|e| panic!("{version:#x}: {e}"));
            r.cycle(Some(&[0.0, 0.0])).unwrap();
            assert_eq!(r.driver.state(), DriverState::Running, "{version:#x}");
            continue;
        }
        assert!(started.is_err(), "{version:#x} started");
        let fault = r.driver.fault().expect("faulted").kind.clone();
        assert_eq!(
            fault,
            FaultKind::FirmwareWithoutPositionStateDio {
                module: m(3),
                version
            }
        );
        let text = fault.to_string();
        assert!(
            text.contains("module 3") && text.contains(&format!("{version:#06x}")),
            "{text}"
        );
        // Faulted during the firmware reads: nothing was reset, written or moved.
        let sent = requests(&r.hub.take_trace());
        assert!(
            !sent.iter().any(|q| matches!(
                q,
                Request::Reset(_) | Request::SetParam(..) | Request::Motion(..)
            )),
            "{sent:?}"
        );

        // Polled with 0x3C, the same module starts and runs.
        let mut r = rig(thesis_arm(&[2, 4]));
        r.chain.module_mut(3).unwrap().set_firmware(version);
        r.start().unwrap();
        for _ in 0..3 {
            r.cycle(Some(&[0.0, 0.0])).unwrap();
        }
        assert_eq!(r.driver.state(), DriverState::Running, "{version:#x}");
        // And its GET of 0x62 gets no reply.
        r.hub.take_trace();
        r.driver
            .bus_mut()
            .try_send(&Request::GetParam(m(3), ParamId::PositionStateDio).to_frame())
            .unwrap();
        r.chain.step(r.now).unwrap();
        let trace = r.hub.take_trace();
        assert!(
            !trace
                .iter()
                .any(|rec| rec.frame.to_string().starts_with("0A3#0A62")),
            "{trace:?}"
        );
    }
}

/// The wrap convention (docs/arm-io-can.md#angles): arm-io never wraps a reading. A joint whose
/// limits reach beyond ±180° moves on across +180° continuously: its published angle grows past
/// π, and its steps go on from where the module is, never a turn back.
#[test]
fn a_reading_beyond_180_degrees_is_not_wrapped() {
    for sign in [1.0, -1.0] {
        let joint = JointConfig {
            module: 1,
            sign,
            offset: 0.0,
            actuated: true,
            min_position: -4.0,
            max_position: 4.0,
            max_velocity: 0.5,
            max_acceleration: None,
        };
        let mut spec = ModuleSpec::chain(1, 1).unwrap();
        spec[0].hard_min_position = -4.0;
        spec[0].hard_max_position = 4.0;
        spec[0].position = sign * 3.0;
        let mut r = SimRig::new(ArmConfig::new("test", vec![joint]), spec).unwrap();
        r.start().unwrap();
        let mut previous = r.driver.joints()[0].position;
        assert!((previous - 3.0).abs() < 1e-6, "{previous}");
        for _ in 0..200 {
            r.cycle(Some(&[0.4])).unwrap();
            let q = r.driver.joints()[0].position;
            assert!(
                q >= previous - 1e-9 && q - previous < 0.01,
                "{previous} → {q}"
            );
            previous = q;
        }
        // 2 s at 0.4 rad/s from 3.0 rad: past π, one period of transport delay.
        assert!(previous > 3.7 && previous < 3.81, "{previous}");
        let p = r.chain.module(1).unwrap().position();
        assert!(
            (sign * p - previous).abs() < 0.01,
            "module {p}, joint {previous}"
        );
        for (_, motion) in motions(&r.hub.take_trace()) {
            let target = sign * step_target(motion);
            assert!(target >= 3.0 - 1e-6, "a step back: {target}");
        }
    }
}
