//! The lifecycle state machine shared by real processes and the test harness.

use std::rc::Rc;
use std::time::{Duration, Instant};

use lcm::{Lcm, Message};
use lcmtypes::dualarm::{ModuleStatus, StackControl};

use crate::bus::Bus;
use crate::clock::{Clock, wall_utime};
use crate::context::{Context, Incoming};
use crate::identity::{
    Admission, FOREIGN_STACK, Identity, OPERATOR_HOLDS, OPERATOR_RESETS, OPERATOR_RESUMES,
    SeenCommands, admit, control_admitted,
};
use crate::latency::Histogram;
use crate::timing::{Tick, TickerId};
use crate::{Error, Module, RunMode, channels};

/// Module state as published in MODULE_STATUS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    Starting,
    Running,
    Stopping,
    Faulted,
    Stopped,
}

impl State {
    pub fn code(self) -> i8 {
        match self {
            State::Starting => ModuleStatus::STATE_STARTING,
            State::Running => ModuleStatus::STATE_RUNNING,
            State::Stopping => ModuleStatus::STATE_STOPPING,
            State::Faulted => ModuleStatus::STATE_FAULTED,
            State::Stopped => ModuleStatus::STATE_STOPPED,
        }
    }

    pub fn from_code(code: i8) -> Option<State> {
        [
            State::Starting,
            State::Running,
            State::Stopping,
            State::Faulted,
            State::Stopped,
        ]
        .into_iter()
        .find(|s| s.code() == code)
    }

    pub fn name(self) -> &'static str {
        match self {
            State::Starting => "Starting",
            State::Running => "Running",
            State::Stopping => "Stopping",
            State::Faulted => "Faulted",
            State::Stopped => "Stopped",
        }
    }
}

/// Why the loop ended.
#[derive(Debug)]
pub enum Outcome {
    /// STACK_CONTROL stop, a signal, or the module asked: exit 0.
    Stop(String),
    /// An error in a hook or in the runtime: exit 1.
    Fault(anyhow::Error),
}

/// How a run ended, after the module's `stop`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exit {
    pub code: i32,
    pub reason: String,
}

const STATUS_PERIOD: Duration = Duration::from_secs(1);
/// Messages dispatched per loop iteration at most, so ticks are not starved by a flood.
const MAX_DRAIN: usize = 10_000;

pub(crate) struct Runtime<M: Module> {
    pub(crate) module: M,
    pub(crate) ctx: Context<M::Msg>,
    state: State,
    started: Instant,
    next_status: Instant,
    published: Option<(State, bool, String)>,
    stopped: bool,
    /// Busy time per wake-up that handled anything (ns), when measured ([`Runtime::measure_busy`]).
    busy: Option<Histogram>,
    /// Operator commands already acted on (their copies are not).
    seen_commands: SeenCommands,
}

/// A MODULE_STATUS of `identity` with only the identity fields and `state` filled.
fn bare_status(identity: &Identity, name: &str, state: State) -> ModuleStatus {
    ModuleStatus {
        utime: wall_utime(),
        stack_id: identity.stack_id,
        name: name.to_string(),
        host: identity.host.clone(),
        pid: std::process::id() as i32,
        instance: identity.instance,
        state: state.code(),
        ..Default::default()
    }
}

impl<M: Module> Runtime<M> {
    /// Publishes Starting, subscribes STACK_CONTROL (own stack, or a stop to every stack)
    /// and MODULE_STATUS (the own stack's live instances), and calls `M::new`.
    pub(crate) fn create(
        setup: M::Setup,
        name: String,
        identity: Identity,
        mode: RunMode,
        bus: Bus,
        clock: Rc<dyn Clock>,
    ) -> Result<Self, Outcome> {
        let fault = |e: lcm::Error| Outcome::Fault(e.into());
        bus.default_instance()
            .publish(
                channels::MODULE_STATUS,
                &bare_status(&identity, &name, State::Starting),
            )
            .map_err(fault)?;
        let mut ctx = Context::new(name, identity, mode, bus, clock);
        let own = ctx.identity.stack_id;
        // The control plane is never routed (bus::Routes refuses it): the default URL, polled
        // and drained even when the module itself subscribes nothing there.
        let control = ctx
            .bus
            .for_subscription(channels::STACK_CONTROL)
            .map_err(fault)?[0]
            .clone();
        let (inbox, foreign) = (ctx.inbox.clone(), ctx.foreign_stack.clone());
        let sub = control
            .subscribe(channels::STACK_CONTROL, move |_: &str, c: StackControl| {
                if control_admitted(&c, own) {
                    inbox.borrow_mut().push_back(Incoming::Control(c))
                } else {
                    foreign.set(foreign.get() + 1);
                }
            })
            .map_err(fault)?;
        ctx.subscriptions.push(sub);
        let (live, foreign, clock) = (
            ctx.live.clone(),
            ctx.foreign_stack.clone(),
            ctx.clock.clone(),
        );
        let sub = control
            .subscribe_raw_checked(channels::MODULE_STATUS, move |m| {
                if admit(m.data, own) == Admission::Foreign
                    && lcmtypes::header::fingerprint(m.data) == Some(ModuleStatus::FINGERPRINT)
                {
                    foreign.set(foreign.get() + 1);
                    return Ok(());
                }
                let status = ModuleStatus::decode(m.data)?;
                live.borrow_mut().observe(&status, clock.now());
                Ok(())
            })
            .map_err(fault)?;
        ctx.subscriptions.push(sub);
        let module = M::new(setup, &mut ctx).map_err(Outcome::Fault)?;
        let now = ctx.now();
        Ok(Runtime {
            module,
            ctx,
            state: State::Starting,
            started: now,
            next_status: now,
            published: None,
            stopped: false,
            busy: None,
            seen_commands: SeenCommands::default(),
        })
    }

    /// `M::start`, then Running (or, if the module deferred it, Starting until it is ready).
    pub(crate) fn start(&mut self) -> Result<(), Outcome> {
        self.module.start(&mut self.ctx).map_err(Outcome::Fault)?;
        self.note_ready();
        self.publish_status_if_changed()
            .map_err(|e| Outcome::Fault(e.into()))
    }

    /// Starting → Running once the module is ready.
    fn note_ready(&mut self) {
        if self.state == State::Starting && !self.ctx.ready_deferred {
            self.state = State::Running;
        }
    }

    pub(crate) fn state(&self) -> State {
        if self.state == State::Running && self.ctx.latched_fault.is_some() {
            State::Faulted
        } else {
            self.state
        }
    }

    /// Measures the module's busy time: from a wake-up to the end of its dispatch (draining
    /// the bus, the handlers with their publications, due ticks), for wake-ups that handled
    /// something, on the host's monotonic clock (a process's, not the harness's manual one).
    /// MODULE_STATUS then carries the counters `busy_samples`, `busy_p50_ns`, `busy_p99_ns`
    /// and `busy_max_ns`: the module's own share of a pipeline's latency, which benchmarks
    /// set beside the round trip.
    pub(crate) fn measure_busy(&mut self) {
        self.busy = Some(Histogram::new());
    }

    /// Dispatches everything pending and runs due ticks. `Some` when the loop must end.
    /// Returns also the number of messages and ticks handled.
    pub(crate) fn service(&mut self) -> (Option<Outcome>, usize) {
        let t0 = self.busy.as_ref().map(|_| Instant::now());
        let result = self.service_inner();
        if let (Some(t0), Some(h), Ok((_, n))) = (t0, self.busy.as_mut(), &result)
            && *n > 0
        {
            h.record(t0.elapsed().as_nanos() as u64);
        }
        match result {
            Ok((stop, n)) => (stop.map(Outcome::Stop), n),
            Err(e) => (Some(Outcome::Fault(e)), 0),
        }
    }

    fn service_inner(&mut self) -> anyhow::Result<(Option<String>, usize)> {
        // A stop asked for outside a callback of this loop (in `start`, say).
        if let Some(reason) = self.ctx.stop_request.take() {
            return Ok((Some(reason), 0));
        }
        let mut handled = self.ctx.bus.drain_at_most(MAX_DRAIN)?;
        loop {
            let next = self.ctx.inbox.borrow_mut().pop_front();
            let Some(item) = next else { break };
            match item {
                Incoming::Module(msg, meta) => {
                    self.ctx.counters.messages_in += 1;
                    self.module.on_message(&mut self.ctx, msg, &meta)?;
                }
                Incoming::Control(c) => {
                    if let Some(reason) = self.on_control(c)? {
                        return Ok((Some(reason), handled));
                    }
                }
            }
            if let Some(reason) = self.ctx.stop_request.take() {
                return Ok((Some(reason), handled));
            }
        }
        let now = self.ctx.now();
        for i in 0..self.ctx.tickers.len() {
            if let Some((scheduled, missed)) = self.ctx.tickers[i].poll(now) {
                self.ctx.counters.overruns += missed as i64;
                let tick = Tick {
                    id: TickerId(i),
                    scheduled,
                    now,
                    missed,
                };
                self.module.on_tick(&mut self.ctx, &tick)?;
                handled += 1;
                if let Some(reason) = self.ctx.stop_request.take() {
                    return Ok((Some(reason), handled));
                }
            }
        }
        self.note_ready();
        self.publish_status_if_changed()?;
        if now >= self.next_status {
            self.publish_status()?;
        }
        Ok((None, handled))
    }

    fn on_control(&mut self, c: StackControl) -> anyhow::Result<Option<String>> {
        if !c.target.is_empty() && c.target != self.ctx.name {
            return Ok(None);
        }
        // The operator command acts once; its copies (sent for delivery) do not.
        if !self.seen_commands.first_time(c.command_id) {
            return Ok(None);
        }
        let why = if c.reason.is_empty() {
            String::new()
        } else {
            format!(": {}", c.reason)
        };
        match c.command {
            StackControl::COMMAND_STOP => return Ok(Some(format!("STACK_CONTROL stop{why}"))),
            StackControl::COMMAND_HOLD => {
                if !self.ctx.held {
                    tracing::info!("hold{why}");
                    self.ctx.held = true;
                    self.ctx.status_dirty = true;
                    self.ctx.add_counter(OPERATOR_HOLDS, 1);
                    self.module.on_hold(&mut self.ctx)?;
                }
            }
            StackControl::COMMAND_RESUME => {
                if self.ctx.held {
                    tracing::info!("resume{why}");
                    self.ctx.held = false;
                    self.ctx.status_dirty = true;
                    self.ctx.add_counter(OPERATOR_RESUMES, 1);
                    self.module.on_resume(&mut self.ctx)?;
                }
            }
            StackControl::COMMAND_RESET => {
                tracing::info!("reset{why}");
                self.ctx.status_dirty = true;
                self.ctx.add_counter(OPERATOR_RESETS, 1);
                self.module.on_reset(&mut self.ctx, &c.reason)?;
            }
            other => self
                .ctx
                .bad_input(format!("unknown STACK_CONTROL command {other}")),
        }
        Ok(None)
    }

    /// When the loop must wake at the latest (next tick or status).
    pub(crate) fn next_deadline(&self) -> Instant {
        self.ctx
            .tickers
            .iter()
            .filter_map(|t| t.next_deadline())
            .fold(self.next_status, Instant::min)
    }

    fn status_message(&self) -> ModuleStatus {
        let c = &self.ctx.counters;
        let now = self.ctx.now();
        let id = &self.ctx.identity;
        ModuleStatus {
            utime: wall_utime(),
            stack_id: id.stack_id,
            name: self.ctx.name.clone(),
            host: id.host.clone(),
            pid: std::process::id() as i32,
            instance: id.instance,
            state: self.state().code(),
            held: self.ctx.held,
            uptime: now.saturating_duration_since(self.started).as_secs_f64(),
            messages_in: c.messages_in,
            messages_out: c.messages_out,
            decode_errors: self.ctx.bus.decode_errors() as i64,
            bad_inputs: c.bad_inputs,
            overruns: c.overruns,
            watchdog_trips: c.watchdog_trips,
            num_counters: self.ctx.custom.len() as i32,
            counter_name: self.ctx.custom.iter().map(|(n, _)| n.clone()).collect(),
            counter_value: self.ctx.custom.iter().map(|(_, v)| *v).collect(),
            last_error: self.ctx.last_error.clone(),
        }
    }

    pub(crate) fn publish_status(&mut self) -> Result<(), Error> {
        if let Some(h) = &self.busy {
            let figures = [
                ("busy_samples", h.count()),
                ("busy_p50_ns", h.quantile(0.5)),
                ("busy_p99_ns", h.quantile(0.99)),
                ("busy_max_ns", h.max()),
            ];
            for (name, value) in figures {
                self.ctx
                    .set_counter(name, value.min(i64::MAX as u64) as i64);
            }
        }
        let foreign = self.ctx.foreign_stack.get();
        self.ctx
            .set_counter(FOREIGN_STACK, foreign.min(i64::MAX as u64) as i64);
        let msg = self.status_message();
        self.ctx
            .bus
            .default_instance()
            .publish(channels::MODULE_STATUS, &msg)?;
        self.published = Some((self.state(), self.ctx.held, self.ctx.last_error.clone()));
        self.ctx.status_dirty = false;
        self.next_status = self.ctx.now() + STATUS_PERIOD;
        Ok(())
    }

    fn publish_status_if_changed(&mut self) -> Result<(), Error> {
        let changed = self.published.as_ref().is_none_or(|(s, h, e)| {
            *s != self.state()
                || *h != self.ctx.held
                || (self.ctx.status_dirty && *e != self.ctx.last_error)
        });
        if changed {
            self.publish_status()
        } else {
            Ok(())
        }
    }

    /// Stopping (or Faulted) → `M::stop` → Stopped; returns the exit code. Idempotent.
    pub(crate) fn shutdown(&mut self, outcome: Outcome) -> Exit {
        if self.stopped {
            return Exit {
                code: 0,
                reason: "already stopped".into(),
            };
        }
        self.stopped = true;
        let (code, reason) = match outcome {
            Outcome::Stop(reason) => {
                tracing::info!("stopping: {reason}");
                self.state = State::Stopping;
                (0, reason)
            }
            Outcome::Fault(e) => {
                let text = format!("{e:#}");
                tracing::error!("fault: {text}");
                self.state = State::Faulted;
                self.ctx.last_error = text.clone();
                (1, text)
            }
        };
        let _ = self.publish_status();
        let mut code = code;
        if let Err(e) = self.module.stop(&mut self.ctx) {
            tracing::error!("stop failed: {e:#}");
            self.ctx.last_error = format!("stop failed: {e:#}");
            self.state = State::Faulted;
            code = 1;
        }
        if code == 0 {
            self.state = State::Stopped;
        }
        let _ = self.publish_status();
        Exit { code, reason }
    }
}

/// Shutdown for a module that failed before it existed (config or `new` error).
pub(crate) fn fault_before_start(
    lcm: &Lcm,
    name: &str,
    identity: &Identity,
    error: &anyhow::Error,
) -> Exit {
    let text = format!("{error:#}");
    tracing::error!("fault: {text}");
    let msg = ModuleStatus {
        last_error: text.clone(),
        ..bare_status(identity, name, State::Faulted)
    };
    let _ = lcm.publish(channels::MODULE_STATUS, &msg);
    Exit {
        code: 1,
        reason: text,
    }
}
