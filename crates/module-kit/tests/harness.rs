//! The runtime's behaviour, driven on memq:// with a manual clock.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use lcmtypes::dualarm::{ArmCommand, EeVelocityCommand, ModuleStatus, StackControl};
use module_kit::{Context, Harness, Meta, Module, NoArgs, State, Tick, Watchdog, WatchdogState};
use serde::Deserialize;

/// What the test module did, shared with the test.
#[derive(Debug, Default)]
struct Log {
    stops: usize,
    ticks: Vec<u64>,
    holds: usize,
    resumes: usize,
    resets: usize,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EchoConfig {
    gain: f64,
    tick_ms: u64,
    watchdog_ms: u64,
}

struct Setup {
    config: EchoConfig,
    log: Rc<RefCell<Log>>,
}

/// Scales the first arm's velocity by `gain` and republishes it as an arm command.
struct Echo {
    gain: f64,
    log: Rc<RefCell<Log>>,
    watchdog: Watchdog,
}

enum Msg {
    Command(EeVelocityCommand),
}

impl Module for Echo {
    type Config = EchoConfig;
    type Args = NoArgs;
    type Setup = Setup;
    type Msg = Msg;
    const KIND: &'static str = "echo";
    const ABOUT: &'static str = "test module";

    fn configure(
        config: EchoConfig,
        _: &NoArgs,
        file: &LoadedFile,
        _: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        let mut v = file.validator();
        v.in_range("gain", config.gain, 0.0, 10.0);
        v.finish()?;
        Ok(Setup {
            config,
            log: Rc::default(),
        })
    }

    fn new(setup: Setup, ctx: &mut Context<Msg>) -> anyhow::Result<Self> {
        ctx.subscribe("IN", Msg::Command)?;
        ctx.add_ticker(Duration::from_millis(setup.config.tick_ms));
        Ok(Echo {
            gain: setup.config.gain,
            log: setup.log,
            watchdog: Watchdog::new(Duration::from_millis(setup.config.watchdog_ms)),
        })
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        let Msg::Command(c) = msg;
        if c.flags == 99 {
            anyhow::bail!("injected failure");
        }
        if c.flags == 98 {
            ctx.latch_fault(format!("injected fault at seq {}", c.seq));
            return Ok(());
        }
        if c.velocity.is_empty() || c.velocity[0].iter().any(|v| !v.is_finite()) {
            ctx.bad_input("empty or non-finite velocity");
            return Ok(());
        }
        self.watchdog.feed(meta.received);
        let v: Vec<f64> = c.velocity[0].iter().map(|x| x * self.gain).collect();
        let out = ArmCommand {
            stack_id: ctx.stack_id(),
            instance: ctx.instance(),
            seq: c.seq,
            num_joints: 3,
            velocity: v,
            ..Default::default()
        };
        ctx.publish("OUT", &out)?;
        Ok(())
    }

    fn on_tick(&mut self, ctx: &mut Context<Msg>, tick: &Tick) -> anyhow::Result<()> {
        self.log.borrow_mut().ticks.push(tick.missed);
        if let WatchdogState::Expired { newly: true } = self.watchdog.check(tick.now) {
            ctx.watchdog_trip("no input");
        }
        Ok(())
    }

    fn on_hold(&mut self, _: &mut Context<Msg>) -> anyhow::Result<()> {
        self.log.borrow_mut().holds += 1;
        Ok(())
    }

    fn on_resume(&mut self, _: &mut Context<Msg>) -> anyhow::Result<()> {
        self.log.borrow_mut().resumes += 1;
        Ok(())
    }

    fn on_reset(&mut self, ctx: &mut Context<Msg>, _: &str) -> anyhow::Result<()> {
        self.log.borrow_mut().resets += 1;
        ctx.clear_fault();
        Ok(())
    }

    fn stop(&mut self, _: &mut Context<Msg>) -> anyhow::Result<()> {
        self.log.borrow_mut().stops += 1;
        Ok(())
    }
}

fn harness() -> (Harness<Echo>, Rc<RefCell<Log>>) {
    let log = Rc::new(RefCell::new(Log::default()));
    let setup = Setup {
        config: EchoConfig {
            gain: 2.0,
            tick_ms: 10,
            watchdog_ms: 50,
        },
        log: log.clone(),
    };
    (Harness::new(setup).unwrap(), log)
}

fn command(seq: i64, v: [f64; 3]) -> EeVelocityCommand {
    EeVelocityCommand {
        seq,
        num_arms: 1,
        velocity: vec![v],
        ..Default::default()
    }
}

fn last_status(h: &Harness<Echo>) -> ModuleStatus {
    h.statuses().last().cloned().expect("a status")
}

#[test]
fn statuses_go_starting_running_stopping_stopped_on_stack_control_stop() {
    let (mut h, log) = harness();
    assert_eq!(h.state_history(), vec![State::Starting, State::Running]);
    h.control(StackControl::COMMAND_STOP, "", "test over");
    let exit = h.step().expect("stopped");
    assert_eq!(exit.code, 0);
    assert!(exit.reason.contains("test over"), "{exit:?}");
    assert_eq!(log.borrow().stops, 1, "safe state reached once");
    assert_eq!(
        h.state_history(),
        vec![
            State::Starting,
            State::Running,
            State::Stopping,
            State::Stopped
        ]
    );
    assert_eq!(last_status(&h).name, "echo");
}

#[test]
fn sigterm_stops_like_stack_control() {
    let (mut h, log) = harness();
    let exit = h.terminate();
    assert_eq!((exit.code, exit.reason.as_str()), (0, "SIGTERM"));
    assert_eq!(log.borrow().stops, 1);
    assert_eq!(h.state_history().last(), Some(&State::Stopped));
    // Idempotent: a second terminate does not call stop again.
    h.terminate();
    assert_eq!(log.borrow().stops, 1);
}

#[test]
fn stop_for_another_target_is_ignored() {
    let (mut h, log) = harness();
    h.control(StackControl::COMMAND_STOP, "someone-else", "");
    assert!(h.step().is_none());
    assert_eq!(log.borrow().stops, 0);
    h.control(StackControl::COMMAND_STOP, "echo", "");
    assert_eq!(h.step().map(|e| e.code), Some(0));
}

#[test]
fn an_error_in_a_hook_ends_faulted_with_exit_1_after_the_safe_state() {
    let (mut h, log) = harness();
    let mut bad = command(1, [0.0; 3]);
    bad.flags = 99;
    h.publish("IN", &bad);
    let exit = h.step().expect("faulted");
    assert_eq!(exit.code, 1);
    assert!(exit.reason.contains("injected failure"));
    assert_eq!(log.borrow().stops, 1);
    let last = last_status(&h);
    assert_eq!(last.state, ModuleStatus::STATE_FAULTED);
    assert!(last.last_error.contains("injected failure"));
}

#[test]
fn messages_flow_and_are_counted() {
    let (mut h, _) = harness();
    let out = h.collect::<ArmCommand>("OUT");
    h.publish("IN", &command(7, [1.0, -2.0, 0.5]));
    h.step();
    let got = out.all();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].seq, 7);
    assert_eq!(got[0].velocity, vec![2.0, -4.0, 1.0]);
    h.advance(Duration::from_secs(1));
    let s = last_status(&h);
    assert_eq!((s.messages_in, s.messages_out), (1, 1));
}

#[test]
fn decode_errors_and_bad_inputs_are_counted_and_published() {
    let (mut h, _) = harness();
    h.publish_raw("IN", b"garbage");
    h.publish_raw("IN", &ArmCommand::default().encode_for_test());
    h.publish("IN", &command(1, [f64::NAN, 0.0, 0.0]));
    h.step();
    h.advance(Duration::from_millis(1001));
    let s = last_status(&h);
    assert_eq!(s.decode_errors, 2, "{s:?}");
    assert_eq!(s.bad_inputs, 1);
    assert_eq!(s.messages_in, 1);
    assert!(s.last_error.contains("non-finite"));
}

#[test]
fn the_first_latched_fault_stays_the_reported_cause() {
    let (mut h, _) = harness();
    let fault = |seq| EeVelocityCommand {
        flags: 98,
        ..command(seq, [0.0; 3])
    };
    h.publish("IN", &fault(1));
    // What follows the fault (a second fault, a bad input, an error) does not replace it.
    h.publish("IN", &fault(2));
    h.publish("IN", &command(3, [f64::NAN, 0.0, 0.0]));
    h.step();
    h.advance(Duration::from_millis(1001));
    let s = last_status(&h);
    assert_eq!(s.state, ModuleStatus::STATE_FAULTED, "{s:?}");
    assert_eq!(s.last_error, "injected fault at seq 1", "{s:?}");
    assert_eq!(s.bad_inputs, 1, "the bad input is still counted");
    assert_eq!(h.context().fault(), Some("injected fault at seq 1"));
    assert!(
        h.statuses()
            .iter()
            .filter(|m| m.state == ModuleStatus::STATE_FAULTED)
            .all(|m| m.last_error == "injected fault at seq 1"),
        "no Faulted status names another cause"
    );
    // After a reset the next problem is reported again.
    h.control(StackControl::COMMAND_RESET, "", "");
    h.step();
    h.publish("IN", &command(4, [f64::NAN, 0.0, 0.0]));
    h.publish("IN", &fault(5));
    h.step();
    h.advance(Duration::from_millis(1001));
    let s = last_status(&h);
    assert_eq!(s.last_error, "injected fault at seq 5", "{s:?}");
}

#[test]
fn overruns_are_counted_and_published() {
    let (mut h, log) = harness();
    h.advance(Duration::from_millis(10));
    assert_eq!(log.borrow().ticks, vec![0]);
    // The loop stalls for 45 ms: the tick due at 20 ms runs at 55 ms, 30/40/50 are skipped.
    h.clock().advance(Duration::from_millis(45));
    h.step();
    assert_eq!(log.borrow().ticks, vec![0, 3]);
    h.advance(Duration::from_secs(1));
    assert_eq!(last_status(&h).overruns, 3);
}

#[test]
fn watchdog_fires_on_the_manual_clock() {
    let (mut h, _) = harness();
    h.publish("IN", &command(1, [0.0; 3]));
    h.step();
    h.advance(Duration::from_millis(40));
    assert_eq!(h.context().counters().watchdog_trips, 0);
    h.advance(Duration::from_millis(30));
    assert_eq!(h.context().counters().watchdog_trips, 1);
    h.advance(Duration::from_millis(100));
    assert_eq!(
        h.context().counters().watchdog_trips,
        1,
        "trips once until fed again"
    );
    h.advance(Duration::from_millis(1000));
    assert_eq!(last_status(&h).watchdog_trips, 1);
}

#[test]
fn status_is_published_at_1_hz() {
    let (mut h, _) = harness();
    let before = h.statuses().len();
    h.advance(Duration::from_millis(3500));
    assert_eq!(h.statuses().len() - before, 3);
}

#[test]
fn hold_resume_reset_reach_the_hooks_and_the_status() {
    let (mut h, log) = harness();
    h.control(StackControl::COMMAND_HOLD, "", "operator");
    h.step();
    assert!(h.context().is_held());
    assert!(last_status(&h).held, "held published on change");
    h.control(StackControl::COMMAND_HOLD, "", "again");
    h.step();
    h.control(StackControl::COMMAND_RESUME, "", "");
    h.step();
    assert!(!last_status(&h).held);
    h.control(StackControl::COMMAND_RESET, "", "");
    h.step();
    let l = log.borrow();
    assert_eq!((l.holds, l.resumes, l.resets), (1, 1, 1));
}

trait EncodeForTest {
    fn encode_for_test(&self) -> Vec<u8>;
}

impl EncodeForTest for ArmCommand {
    /// A valid message of the wrong type for the subscription (wrong fingerprint).
    fn encode_for_test(&self) -> Vec<u8> {
        lcmtypes::Message::encode(self).unwrap()
    }
}

fn counter(s: &ModuleStatus, name: &str) -> Option<i64> {
    let i = s.counter_name.iter().position(|n| n == name)?;
    Some(s.counter_value[i])
}

#[test]
fn another_stacks_messages_are_dropped_unread_and_counted() {
    let (mut h, log) = harness();
    let out = h.collect::<ArmCommand>("OUT");
    let other = h.stack_id().wrapping_add(1);
    h.publish_foreign("IN", &command(1, [1.0; 3]), other);
    h.publish_foreign("IN", &command(2, [1.0; 3]), 0);
    // Of another stack, and a flag that would fault the module had it been decoded.
    let mut poison = command(3, [1.0; 3]);
    poison.flags = 99;
    h.publish_foreign("IN", &poison, other);
    // The right type, cut before its stack id: a decode error.
    let bytes = lcmtypes::Message::encode(&command(4, [1.0; 3])).unwrap();
    h.publish_raw("IN", &bytes[..20]);
    // Operator commands of another stack; hold and reset of "every stack" (id 0).
    let foreign_control = |command, stack_id| StackControl {
        stack_id,
        command_id: 1000 + stack_id,
        command,
        ..Default::default()
    };
    h.publish_foreign(
        "STACK_CONTROL",
        &foreign_control(StackControl::COMMAND_STOP, other),
        other,
    );
    h.publish_foreign(
        "STACK_CONTROL",
        &foreign_control(StackControl::COMMAND_HOLD, 0),
        0,
    );
    h.publish_foreign(
        "STACK_CONTROL",
        &foreign_control(StackControl::COMMAND_RESET, 0),
        0,
    );
    assert!(h.step().is_none(), "another stack's stop is not obeyed");
    assert!(
        out.is_empty(),
        "nothing of another stack reaches the module"
    );
    assert!(!h.context().is_held());
    assert_eq!(log.borrow().resets, 0);
    // Its own stack's message goes through, with the module's identity on its answer.
    h.publish("IN", &command(5, [1.0; 3]));
    h.step();
    let got = out.take();
    assert_eq!(got.len(), 1);
    assert_eq!((got[0].seq, got[0].stack_id), (5, h.stack_id()));
    assert_eq!(got[0].instance, h.instance());
    h.advance(Duration::from_millis(1001));
    let s = last_status(&h);
    assert_eq!(counter(&s, "foreign_stack"), Some(6), "{s:?}");
    assert_eq!((s.messages_in, s.decode_errors), (1, 1));
    assert_eq!((s.stack_id, s.instance), (h.stack_id(), h.instance()));
    assert!(s.instance != 0 && s.stack_id != 0);
    assert_eq!(s.host, module_kit::identity::host_name());
    // A stop to every stack is obeyed.
    h.publish_foreign(
        "STACK_CONTROL",
        &foreign_control(StackControl::COMMAND_STOP, 0),
        0,
    );
    assert_eq!(h.step().map(|e| e.code), Some(0));
}

#[test]
fn copies_of_one_operator_command_act_once() {
    let (mut h, log) = harness();
    h.control_copies(StackControl::COMMAND_RESET, "", "one reset", 4);
    h.step();
    assert_eq!(log.borrow().resets, 1, "four copies, one reset");
    h.control_copies(StackControl::COMMAND_RESET, "", "another", 4);
    h.step();
    assert_eq!(log.borrow().resets, 2, "a new command id is a new command");
    // Hold, resume, hold: each once, whatever the copies.
    for command in [
        StackControl::COMMAND_HOLD,
        StackControl::COMMAND_RESUME,
        StackControl::COMMAND_HOLD,
    ] {
        h.control_copies(command, "", "", 3);
        h.step();
    }
    let l = log.borrow();
    assert_eq!((l.holds, l.resumes), (2, 1));
    drop(l);
    // MODULE_STATUS counts them the same: what a recorded log shows of each process.
    h.advance(Duration::from_millis(1001));
    let s = last_status(&h);
    use module_kit::identity::{OPERATOR_HOLDS, OPERATOR_RESETS, OPERATOR_RESUMES};
    assert_eq!(counter(&s, OPERATOR_RESETS), Some(2));
    assert_eq!(counter(&s, OPERATOR_HOLDS), Some(2));
    assert_eq!(counter(&s, OPERATOR_RESUMES), Some(1));
    // A sender that sets no command id: every copy acts.
    let unnumbered = StackControl {
        command: StackControl::COMMAND_RESET,
        ..Default::default()
    };
    h.publish("STACK_CONTROL", &unnumbered);
    h.publish("STACK_CONTROL", &unnumbered);
    h.step();
    assert_eq!(log.borrow().resets, 4);
}

#[test]
fn the_live_instances_are_its_stacks_running_ones() {
    let (mut h, _) = harness();
    // It hears its own status.
    h.advance(Duration::from_millis(1001));
    assert!(h.context().is_live_instance(h.instance()));
    let status = |instance, state| ModuleStatus {
        name: "other".into(),
        instance,
        state,
        ..Default::default()
    };
    h.publish("MODULE_STATUS", &status(55, ModuleStatus::STATE_RUNNING));
    h.publish("MODULE_STATUS", &status(56, ModuleStatus::STATE_FAULTED));
    h.publish_foreign(
        "MODULE_STATUS",
        &status(66, ModuleStatus::STATE_RUNNING),
        h.stack_id().wrapping_add(1),
    );
    h.step();
    assert!(h.context().is_live_instance(55) && h.context().is_live_instance(56));
    assert!(!h.context().is_live_instance(66), "another stack's");
    h.publish("MODULE_STATUS", &status(56, ModuleStatus::STATE_STOPPED));
    h.step();
    assert!(!h.context().is_live_instance(56), "it said Stopped");
    // Silent for more than 3 s: no longer live (the module itself goes on publishing).
    h.advance(Duration::from_millis(3100));
    assert!(!h.context().is_live_instance(55));
    assert_eq!(h.context().live_instances(), vec![h.instance()]);
}
