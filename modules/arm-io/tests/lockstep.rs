//! The arm-io module in lockstep on the simulated bus, what only the CAN driver does: the real
//! start-up, one CAN cycle per answered status (FSTEP tracking, braked joints only polled, the
//! bus load), halted modules on a fault and their reset, module faults, a mute module, bus-off,
//! one process per arm, and the candump log of all of it (the contract's properties are in
//! tests/contract.rs, module_kit::arm_contract). Memq harness, manual clock.

mod common;

use std::time::Duration;

use common::*;
use dualarm_arm_io::candump::Record;
use dualarm_arm_io::process::counters;
use dualarm_arm_io::protocol::{IdRole, Motion, ParamId, Request, StateWord};
use dualarm_arm_io::{CanFrame, DriverState};
use lcmtypes::dualarm::{ArmStatus, StackControl};
use module_kit::State;

fn master_requests(log: &[Record], iface: &str) -> Vec<(std::time::Duration, Request)> {
    log.iter()
        .filter(|r| r.iface == iface && is_master(&r.frame))
        .map(|r| (r.time, Request::from_frame(&r.frame).unwrap()))
        .collect()
}

fn is_master(frame: &CanFrame) -> bool {
    matches!(
        frame.standard_data_id().and_then(IdRole::of),
        Some(IdRole::Command(_) | IdRole::Get(_) | IdRole::Broadcast)
    )
}

#[test]
fn starts_at_the_initial_joints_holding_after_the_real_start_up() {
    let mut r = Rig::lockstep();
    assert_eq!(r.h.state(), State::Running);
    assert_eq!(r.h.module().seq(), 0);
    for (arm, serial) in [41261, 41253].into_iter().enumerate() {
        assert_eq!(r.h.module().driver(arm).state(), DriverState::Running);
        assert_eq!(r.h.module().driver(arm).info().serial, Some(serial));
    }
    // Status 0 carries the modules' f32 replies.
    r.advance(RETRY);
    for arm in 0..2 {
        assert_close(&r.last(arm).position, &q0()[arm], 1e-6, "initial joints");
    }
    r.h.terminate();
    let log = r.candump();
    for (arm, iface) in ["can0", "can1"].iter().enumerate() {
        let reqs = master_requests(&log, iface);
        // Identify first: the serial of module 1, then the rest of the start-up, then one hold
        // cycle; the stop's halts last.
        assert_eq!(
            reqs[0].1.to_frame().to_string(),
            "0C1#0A1A",
            "{iface}: the arm is identified first"
        );
        let serial_reply = log
            .iter()
            .find(|r| r.iface == *iface && r.frame.to_string().starts_with("0A1#0A1A"))
            .unwrap();
        let serial = [0x2D, 0x25][arm];
        assert_eq!(serial_reply.frame.data()[2], serial, "{iface}");
        let halts: Vec<String> = reqs[reqs.len() - 8..]
            .iter()
            .map(|(_, q)| q.to_frame().to_string())
            .collect();
        let mut expected = vec!["100#02".to_string()];
        expected.extend((1..=7).map(|i| format!("0E{i}#02")));
        assert_eq!(halts, expected, "{iface}: stopped = every module halted");
        // Braked joints never got a motion command; the actuated ones one hold at start-up and
        // one in the first cycle.
        let motions: Vec<u8> = reqs
            .iter()
            .filter_map(|(_, q)| match q {
                Request::Motion(m, Motion::Step { .. }) => Some(m.get()),
                _ => None,
            })
            .collect();
        assert_eq!(motions, [2, 4, 2, 4], "{iface}");
    }
}

/// The process with `--sim-ack short|long` and `--sim-steps buffer`: starts, and each arm
/// follows the commands (lockstep: a step ends as the next comes, so buffering changes nothing).
#[test]
fn the_simulated_chains_ack_and_step_flags_start_and_follow() {
    use dualarm_arm_io::config::{SimAck, SimSteps};
    for (ack, steps) in [
        (SimAck::Short, SimSteps::Replace),
        (SimAck::Long, SimSteps::Replace),
        (SimAck::Long, SimSteps::Buffer),
    ] {
        let mut r = Rig::try_new(
            module_kit::RunMode::Lockstep,
            |a| {
                a.sim.ack = ack;
                a.sim.steps = steps;
            },
            &[],
        )
        .unwrap_or_else(|e| panic!("{ack:?} {steps:?}: {e:#}"));
        let mut last = None;
        for k in 0..100 {
            r.answer(k, &v24(0.2, -0.3), &v24(-0.2, 0.3));
            last = r.take(0).pop();
            r.take(1);
        }
        let reset_ack = if ack == SimAck::Short {
            "0A1#00"
        } else {
            "0A1#0064"
        };
        r.h.terminate();
        assert!(
            r.candump()
                .iter()
                .any(|rec| rec.frame.to_string() == reset_ack),
            "{ack:?}: the reset acknowledge {reset_ack} on the bus"
        );
        let last = last.expect("statuses");
        let moved = last.position[1] - q0()[0][1];
        assert!(
            (moved - 0.2 * 0.01 * 99.0).abs() < 1e-3 * 0.2,
            "{ack:?} {steps:?}: joint 2 moved {moved}"
        );
    }
}

#[test]
fn each_answered_status_is_one_period_and_one_cycle() {
    let mut r = Rig::lockstep();
    let (v2, v4) = (0.2, -0.3);
    let mut statuses = Vec::new();
    for k in 0..200 {
        r.answer(k, &v24(v2, v4), &v24(-v2, -v4));
        let s = r.take(0);
        assert_eq!(s.len(), 1, "one status per step");
        let right = r.take(1);
        assert_eq!(right.len(), 1);
        assert_eq!((right[0].seq, right[0].utime), (s[0].seq, s[0].utime));
        statuses.push(s[0].clone());
    }
    // 2 s of simulated time. A status's position comes back with its own step command: where
    // the previous step ended. Each step moves v·P on from the previous target, so the 200th
    // status is 199 steps of v·P from the start, exactly (f32 targets on the wire).
    let last = statuses.last().unwrap();
    let moved = |j: usize| last.position[j] - q0()[0][j];
    let expect = |v: f64| v * 0.01 * 199.0;
    assert!(
        (moved(1) - expect(v2)).abs() < 1e-3 * v2.abs(),
        "joint 2 moved {} rad, expected about {}",
        moved(1),
        expect(v2)
    );
    assert!(
        (moved(3) - expect(v4)).abs() < 1e-3 * v4.abs(),
        "{}",
        moved(3)
    );
    for j in [0, 2, 4, 5, 6] {
        assert!(moved(j).abs() < 1e-6, "braked joint {} moved", j + 1);
    }
    // The status is what the module reports: joint 4 has sign −1.
    assert!(
        (r.module_position(0, 4) + last.position[3]).abs() < 1e-6,
        "module 4 = −joint 4"
    );
    assert!((r.module_position(0, 2) - last.position[1]).abs() < 0.2 * 0.011);
    // Measured over the last simulated second; the estimate counts the same frames.
    let estimate =
        r.h.module()
            .driver(0)
            .config()
            .estimated_bus_load()
            .unwrap();
    assert!(
        (last.bus_load - estimate).abs() < 0.005,
        "{} vs {estimate}",
        last.bus_load
    );
    assert!(estimate > 0.25 && estimate < 0.35, "{estimate}");
}

#[test]
fn missing_commands_are_retried_then_every_arm_is_halted_until_reset() {
    let mut r = Rig::lockstep();
    r.answer(0, &v24(0.2, 0.2), &v24(0.2, 0.2));
    r.answer(1, &v24(0.2, 0.2), &v24(0.2, 0.2));
    r.take(0);
    // Seq 2 is never answered: ten retries, then the fault.
    r.advance(RETRY * 11);
    let s = r.last(0);
    assert!(has(&s, ArmStatus::FLAG_FAULT), "{s:?}");
    assert!(s.fault.contains("no command for seq 2"), "{}", s.fault);
    assert_eq!(r.counter(counters::FAULTS), 1);
    for arm in 0..2 {
        for module in 1..=7u8 {
            let m = r.h.module().sim_chain(arm).unwrap().module(module).unwrap();
            assert!(
                m.state().contains(StateWord::HALTED),
                "arm {arm} module {module}"
            );
        }
    }
    // Faulted: commands move nothing.
    let p = r.module_position(0, 2);
    r.answer(2, &v24(0.2, 0.2), &v24(0.2, 0.2));
    r.advance(std::time::Duration::from_millis(300));
    assert_eq!(r.module_position(0, 2), p);

    // Reset: the halted modules reset and started up again (the braked ones halted again, the
    // actuated ones holding); they move with the new run's commands.
    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    assert_eq!(r.h.state(), State::Running);
    assert_eq!(r.counter(counters::RESETS), 1);
    for arm in 0..2 {
        let chain = r.h.module().sim_chain(arm).unwrap();
        for m in chain.modules() {
            let braked = ![2, 4].contains(&m.id().get());
            assert_eq!(
                m.state().contains(StateWord::HALTED),
                braked,
                "module {}",
                m.id()
            );
        }
    }
    for k in 3..10 {
        r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
    }
    assert!(
        r.module_position(0, 2) > p + 0.005,
        "moves again after the reset"
    );
}

#[test]
fn an_injected_module_fault_halts_both_arms_until_reset() {
    let mut r = Rig::lockstep();
    for k in 0..5 {
        r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
    }
    r.h.module_mut()
        .sim_chain_mut(0)
        .unwrap()
        .module_mut(4)
        .unwrap()
        .inject_error(StateWord::FOLLOWING_ERROR);
    r.answer(5, &v24(0.2, 0.2), &v24(0.2, 0.2));
    let s = r.last(0);
    assert!(has(&s, ArmStatus::FLAG_FAULT));
    assert!(
        s.fault.contains("left_arm") && s.fault.contains("module 4"),
        "{}",
        s.fault
    );
    assert!(
        has(&r.last(1), ArmStatus::FLAG_FAULT),
        "both arms report the fault"
    );
    assert_eq!(r.h.state(), State::Faulted);
    let right = r.h.module().sim_chain(1).unwrap();
    assert!(
        right
            .modules()
            .iter()
            .all(|m| m.state().contains(StateWord::HALTED))
    );
    let p = [r.module_position(0, 2), r.module_position(1, 2)];
    for k in 6..20 {
        r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
    }
    assert_eq!(
        [r.module_position(0, 2), r.module_position(1, 2)],
        p,
        "nothing moves"
    );

    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    assert_eq!(r.h.state(), State::Running);
    let seq = r.h.module().seq();
    for k in seq..seq + 10 {
        r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
    }
    assert!(r.module_position(0, 2) > p[0] + 0.005);
    assert!(r.module_position(1, 2) > p[1] + 0.005);
}

/// Each `--sim-fault` kind, given on the command line, at 0.2 s of arm-io's clock in one
/// module of the left arm (bus-off: the left bus... every arm's, it names no module): both arms
/// halted, Faulted, nothing moves; after a reset the run goes on. A fault at 0 faults the
/// start-up itself.
#[test]
fn each_sim_fault_from_the_command_line_halts_both_arms_until_reset() {
    use dualarm_arm_io::config::SimFaultArg;
    use dualarm_arm_io::sim::SimFault;
    let left_2 = Some(("left_arm".to_string(), 2));
    for (fault, target, cause) in [
        (SimFault::Error, left_2.clone(), "module 2 reports"),
        (SimFault::NoReply, left_2.clone(), "no reply from module 2"),
        (SimFault::Garbled, left_2.clone(), "bad reply from module 2"),
        (SimFault::BusOff, None, "CAN bus off"),
        (
            SimFault::SlowReply(Duration::from_millis(50)),
            left_2.clone(),
            "no reply from module 2",
        ),
    ] {
        let arg = SimFaultArg {
            fault,
            at: Duration::from_millis(200),
            target: target.clone(),
        };
        let mut r = Rig::try_new(
            module_kit::RunMode::Lockstep,
            |a| a.sim.fault = vec![arg],
            &[],
        )
        .unwrap_or_else(|e| panic!("{fault:?}: {e:#}"));
        let mut k = 0;
        while r.h.state() != State::Faulted && k < 100 {
            r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
            k += 1;
        }
        assert_eq!(r.h.state(), State::Faulted, "{fault:?}");
        assert!((15..=30).contains(&k), "{fault:?}: faulted at status {k}");
        let s = r.last(0);
        assert!(
            s.fault.contains("left_arm") && s.fault.contains(cause),
            "{fault:?}: {}",
            s.fault
        );
        assert!(
            has(&r.last(1), ArmStatus::FLAG_FAULT),
            "{fault:?}: both arms"
        );
        let p = [r.module_position(0, 2), r.module_position(1, 2)];
        for k in k..k + 10 {
            r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
        }
        assert_eq!(
            [r.module_position(0, 2), r.module_position(1, 2)],
            p,
            "{fault:?}: nothing moves"
        );
        r.h.control(StackControl::COMMAND_RESET, "", "test");
        r.h.step();
        assert_eq!(r.h.state(), State::Running, "{fault:?}: after the reset");
        let seq = r.h.module().seq();
        for k in seq..seq + 10 {
            r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
        }
        assert!(
            r.module_position(0, 2) > p[0] + 0.005,
            "{fault:?}: moves again"
        );
        r.h.terminate();
        let halts = r
            .candump()
            .iter()
            .filter(|rec| rec.frame.to_string() == "100#02")
            .count();
        assert!(halts >= 2, "{fault:?}: halt-all on both buses, {halts}");
    }
    // At 0 s: the start-up faults.
    let arg = SimFaultArg {
        fault: SimFault::Error,
        at: Duration::ZERO,
        target: left_2,
    };
    let started = Rig::try_new(
        module_kit::RunMode::Lockstep,
        |a| a.sim.fault = vec![arg],
        &[],
    );
    let err = format!("{:#}", started.err().expect("the start-up faults"));
    assert!(err.contains("module 2"), "{err}");
}

#[test]
fn a_mute_module_is_a_fault_at_the_reply_deadline() {
    let mut r = Rig::lockstep();
    r.answer(0, &v24(0.2, 0.2), &v24(0.2, 0.2));
    r.h.module_mut()
        .sim_chain_mut(1)
        .unwrap()
        .module_mut(6)
        .unwrap()
        .set_mute(true);
    r.answer(1, &v24(0.2, 0.2), &v24(0.2, 0.2));
    let s = r.last(1);
    assert!(
        s.fault.contains("right_arm") && s.fault.contains("no reply from module 6"),
        "{}",
        s.fault
    );
}

#[test]
fn two_runs_with_the_same_commands_give_the_same_statuses_and_bus_traffic() {
    let run = || {
        let mut r = Rig::lockstep();
        let mut out = Vec::new();
        for k in 0..300 {
            let v = 0.3 * ((k as f64) * 0.05).sin();
            r.answer(k, &v24(v, -v), &v24(-v, v));
            out.extend(r.take(0).into_iter().map(deterministic));
            out.extend(r.take(1).into_iter().map(deterministic));
        }
        r.h.terminate();
        let log: Vec<String> = r.candump().iter().map(|x| x.to_string()).collect();
        (out, log)
    };
    let (a, log_a) = run();
    let (b, log_b) = run();
    assert_eq!(a.len(), 600);
    assert_eq!(a, b);
    assert!(log_a.len() > 300 * 28);
    assert_eq!(log_a, log_b);
}

#[test]
fn every_cycle_sends_one_command_per_actuated_module_and_one_poll_per_braked_one() {
    let mut r = Rig::lockstep();
    for k in 0..50 {
        r.answer(k, &v24(0.1, 0.1), &v24(0.1, 0.1));
    }
    r.h.terminate();
    let log = r.candump();
    for iface in ["can0", "can1"] {
        let reqs = master_requests(&log, iface);
        // Cycles at 10 ms steps from the end of start-up; the last one shares its time with
        // the stop's halts.
        let t_end = reqs.last().unwrap().0;
        let t0 = t_end - PERIOD * 50;
        for k in 0..=50u32 {
            let t = t0 + PERIOD * k;
            let mut cycle: Vec<String> = reqs
                .iter()
                .filter(|(time, q)| *time == t && !matches!(q, Request::Halt(_) | Request::HaltAll))
                .map(|(_, q)| {
                    let text = q.to_frame().to_string();
                    text.get(..8).unwrap_or(&text).to_string()
                })
                .collect();
            if k == 0 {
                // Start-up ends at the time of the first cycle.
                cycle = cycle[cycle.len() - 7..].to_vec();
            }
            assert_eq!(
                cycle,
                [
                    "0C1#0A3C", "0E2#0B10", "0C3#0A3C", "0E4#0B10", "0C5#0A3C", "0C6#0A3C",
                    "0C7#0A3C"
                ],
                "{iface} cycle {k}"
            );
        }
        let polls = reqs
            .iter()
            .filter(|(_, q)| matches!(q, Request::GetParam(_, ParamId::ActualPosition)))
            .count();
        assert_eq!(polls, 7 + 51 * 5, "start-up reads 7, each cycle polls 5");
    }
}

#[test]
fn one_process_per_arm_when_the_config_lists_one() {
    let text = std::fs::read_to_string(config_file()).unwrap();
    let start = text
        .find("        (\n            name: \"right_arm\"")
        .unwrap();
    let end = text.find("    ],\n    approach").unwrap();
    let right = &text[start..end];
    let mut r = Rig::try_new(module_kit::RunMode::Lockstep, |_| {}, &[(right, "")]).unwrap();
    for k in 0..10 {
        r.send(0, k, &v24(0.2, 0.2));
        r.h.step();
    }
    assert_eq!(
        r.h.module().seq(),
        10,
        "the left arm's commands alone step it"
    );
    assert_eq!(r.take(0).len(), 10);
    assert!(r.take(1).is_empty(), "the right arm is another process's");
    assert!(r.module_position(0, 2) > q0()[0][1] + 0.01);
}

#[test]
fn bus_off_halts_both_arms_and_a_reset_waits_for_the_halts_to_go_out() {
    let mut r = Rig::lockstep();
    for k in 0..3 {
        r.answer(k, &v24(0.2, 0.2), &v24(0.2, 0.2));
    }
    r.h.module().sim_chain(0).unwrap().inject_bus_off();
    r.answer(3, &v24(0.2, 0.2), &v24(0.2, 0.2));
    let s = r.last(0);
    assert!(
        s.fault.contains("left_arm") && s.fault.contains("bus off"),
        "{}",
        s.fault
    );
    assert_eq!(r.h.state(), State::Faulted);
    assert_eq!(
        r.h.module().driver(0).pending_halts(),
        8,
        "kept for when the bus is back"
    );
    // The right arm's bus is fine: halted at once.
    let right = r.h.module().sim_chain(1).unwrap();
    assert!(
        right
            .modules()
            .iter()
            .all(|m| m.state().contains(StateWord::HALTED))
    );
    // No reset while the halts have not gone out.
    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    assert_eq!(r.h.state(), State::Faulted);
    let status = r.module_status.last().unwrap();
    assert!(
        status.last_error.contains("reset refused"),
        "{}",
        status.last_error
    );
    // restart-ms brings the bus back: the halts go out first, then the reset runs.
    r.h.module().sim_chain(0).unwrap().restart_bus();
    r.h.control(StackControl::COMMAND_RESET, "", "test");
    r.h.step();
    assert_eq!(r.h.state(), State::Running);
    assert_eq!(r.h.module().driver(0).pending_halts(), 0);
    r.h.terminate();
    let log = r.candump();
    let reqs = master_requests(&log, "can0");
    let halt_all = reqs
        .iter()
        .position(|(_, q)| matches!(q, Request::HaltAll))
        .expect("halted");
    assert!(
        matches!(reqs[halt_all + 8].1, Request::GetParam(_, ParamId::Serial)),
        "after the 8 halts, the reset's start-up: {:?}",
        &reqs[halt_all..halt_all + 9]
    );
}

/// The firmware check at start-up, from the command line: a braked joint polled with 0x62
/// (`braked_poll: PositionStateDio`) on a module whose `--sim-firmware` is too old for it faults
/// the start-up, the cause naming arm, module and version (docs/arm-io-can.md#firmware).
#[test]
fn a_firmware_too_old_for_the_configured_0x62_poll_faults_the_startup() {
    use dualarm_arm_io::config::SimModuleValue;
    let old = SimModuleValue {
        arm: "left_arm".to_string(),
        module: 3,
        value: 0x2517,
    };
    let err = Rig::try_new(
        module_kit::RunMode::Lockstep,
        |a| a.sim.firmware = vec![old.clone()],
        &[(
            "braked_poll: ActualPosition",
            "braked_poll: PositionStateDio",
        )],
    )
    .err()
    .expect("the start-up faults");
    let text = format!("{err:#}");
    assert!(
        text.contains("arm `left_arm`")
            && text.contains("module 3")
            && text.contains("0x2517")
            && text.contains("0x62"),
        "{text}"
    );
    // Polled with 0x3C, the same firmware starts.
    Rig::try_new(
        module_kit::RunMode::Lockstep,
        |a| a.sim.firmware = vec![old.clone()],
        &[],
    )
    .unwrap_or_else(|e| panic!("{e:#}"));
}

/// `--sim-config-word` gives a simulated module its power-up config word in the process too:
/// with sync motion set, the start-up writes it back without (and the arm runs).
#[test]
fn a_sim_config_word_with_sync_motion_is_cleared_by_the_startup() {
    use dualarm_arm_io::config::SimModuleValue;
    use dualarm_arm_io::protocol::ConfigWord;
    let sync = SimModuleValue {
        arm: "right_arm".to_string(),
        module: 4,
        value: 0x0800_0008,
    };
    let mut r = Rig::try_new(
        module_kit::RunMode::Lockstep,
        |a| a.sim.config_word = vec![sync.clone()],
        &[],
    )
    .unwrap_or_else(|e| panic!("{e:#}"));
    let chain = r.h.module().sim_chain(1).unwrap();
    let module = chain.module(4).unwrap();
    assert_eq!(module.spec().config.bits(), 0x0800_0008, "as powered up");
    assert_eq!(module.config(), ConfigWord::BRAKE_PRESENT, "written back");
    let before = r.module_position(1, 4);
    for k in 0..20 {
        r.answer(k, &v24(0.0, 0.0), &v24(0.0, 0.2));
    }
    assert!(r.module_position(1, 4) != before, "the joint moves");
}
