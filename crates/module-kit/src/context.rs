//! What a module sees of the runtime: publishing, subscribing, time, tickers, counters.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::fmt::Display;
use std::os::fd::RawFd;
use std::rc::Rc;
use std::time::{Duration, Instant};

use lcm::{Lcm, Message, RawMessage, Subscription};

use crate::bus::Bus;
use lcmtypes::dualarm::StackControl;
use lcmtypes::header;

use crate::clock::Clock;
use crate::identity::{Admission, Identity, LiveInstances, admit};
use crate::timing::{Ticker, TickerId};
use crate::{Error, Meta, RunMode};

/// Default queue capacity of each subscription (liblcm's own default of 30 overflows
/// during the scheduler stalls of small machines).
pub const DEFAULT_QUEUE_CAPACITY: usize = 1000;

/// Items dispatched by LCM handlers, in arrival order.
pub(crate) enum Incoming<Msg> {
    Module(Msg, Meta),
    Control(StackControl),
}

pub(crate) type Inbox<Msg> = Rc<RefCell<VecDeque<Incoming<Msg>>>>;

/// The standard counters of MODULE_STATUS.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    pub messages_in: i64,
    pub messages_out: i64,
    pub bad_inputs: i64,
    pub overruns: i64,
    pub watchdog_trips: i64,
}

/// The runtime as a module sees it.
pub struct Context<Msg> {
    pub(crate) name: String,
    pub(crate) identity: Identity,
    /// Messages of another stack dropped by the subscriptions (MODULE_STATUS `foreign_stack`).
    pub(crate) foreign_stack: Rc<Cell<u64>>,
    /// The own stack's instances, from its MODULE_STATUS (the runtime subscribes it).
    pub(crate) live: Rc<RefCell<LiveInstances>>,
    pub(crate) mode: RunMode,
    pub(crate) bus: Bus,
    pub(crate) clock: Rc<dyn Clock>,
    pub(crate) inbox: Inbox<Msg>,
    pub(crate) subscriptions: Vec<Subscription>,
    pub(crate) tickers: Vec<Ticker>,
    pub(crate) fds: Vec<RawFd>,
    pub(crate) counters: Counters,
    pub(crate) custom: Vec<(String, i64)>,
    pub(crate) last_error: String,
    pub(crate) latched_fault: Option<String>,
    pub(crate) held: bool,
    pub(crate) stop_request: Option<String>,
    pub(crate) queue_capacity: usize,
    pub(crate) status_dirty: bool,
    /// `start` returned before the module serves its contract ([`Context::defer_ready`]).
    pub(crate) ready_deferred: bool,
    last_bad_input_log: Option<Instant>,
    suppressed_bad_inputs: u64,
}

impl<Msg: 'static> Context<Msg> {
    pub(crate) fn new(
        name: String,
        identity: Identity,
        mode: RunMode,
        bus: Bus,
        clock: Rc<dyn Clock>,
    ) -> Self {
        Context {
            name,
            identity,
            foreign_stack: Rc::new(Cell::new(0)),
            live: Rc::new(RefCell::new(LiveInstances::default())),
            mode,
            bus,
            clock,
            inbox: Rc::new(RefCell::new(VecDeque::new())),
            subscriptions: Vec::new(),
            tickers: Vec::new(),
            fds: Vec::new(),
            counters: Counters::default(),
            custom: Vec::new(),
            last_error: String::new(),
            latched_fault: None,
            held: false,
            stop_request: None,
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            status_dirty: false,
            ready_deferred: false,
            last_bad_input_log: None,
            suppressed_bad_inputs: 0,
        }
    }

    /// Instance name (MODULE_STATUS name, STACK_CONTROL target).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The stack this process belongs to (`--stack-id`; a standalone module without it is a
    /// stack of its own). Every stack message it publishes carries it.
    pub fn stack_id(&self) -> i64 {
        self.identity.stack_id
    }

    /// This process's instance: random, nonzero, new at every start (MODULE_STATUS
    /// `instance`, and the `instance` of every seq-carrying message it publishes).
    pub fn instance(&self) -> i64 {
        self.identity.instance
    }

    /// This process's host name (MODULE_STATUS `host`).
    pub fn host(&self) -> &str {
        &self.identity.host
    }

    /// Whether `instance` is a live process of this stack: its MODULE_STATUS heard within
    /// the last 3 s ([`crate::identity::LIVE_WITHIN`]) with a state other than Stopped.
    pub fn is_live_instance(&self, instance: i64) -> bool {
        self.live.borrow().is_live(instance, self.now())
    }

    /// Every live instance of this stack ([`Context::is_live_instance`]), sorted.
    pub fn live_instances(&self) -> Vec<i64> {
        self.live.borrow().live(self.now())
    }

    /// Messages of another stack the subscriptions dropped so far.
    pub fn foreign_stack_messages(&self) -> u64 {
        self.foreign_stack.get()
    }

    /// Lockstep or real time (`--mode`, `DUALARM_MODE`).
    pub fn mode(&self) -> RunMode {
        self.mode
    }

    /// Monotonic now (manual in tests).
    pub fn now(&self) -> Instant {
        self.clock.now()
    }

    /// The default LCM instance (publish through [`Context::publish`] so messages are
    /// counted and routed).
    pub fn lcm(&self) -> &Lcm {
        self.bus.default_instance()
    }

    /// Queue capacity for subscriptions made after this call.
    pub fn set_queue_capacity(&mut self, capacity: usize) {
        self.queue_capacity = capacity;
    }

    /// Subscribes to typed messages; `map` turns each into the module's input type.
    /// Messages that fail to decode are counted (MODULE_STATUS decode_errors), not delivered.
    /// A stack type's messages of another stack are dropped before decoding (from its stack
    /// id at bytes 16..24, after the fingerprint: one that is not the type's is a decode
    /// error), counted as `foreign_stack`; a type without a stack id (not of this message
    /// set) is delivered as it is.
    pub fn subscribe<T, F>(&mut self, channel: &str, map: F) -> Result<(), Error>
    where
        T: Message + 'static,
        F: Fn(T) -> Msg + 'static,
    {
        let map = Rc::new(map);
        let filtered = header::STACK_TYPES.contains(&T::FINGERPRINT);
        for lcm in self.bus.for_subscription(channel)? {
            let inbox = self.inbox.clone();
            let clock = self.clock.clone();
            let map = map.clone();
            let foreign = self.foreign_stack.clone();
            let own = self.identity.stack_id;
            let sub = lcm.subscribe_raw_checked(channel, move |m| {
                if filtered && header::fingerprint(m.data) == Some(T::FINGERPRINT) {
                    match admit(m.data, own) {
                        Admission::Own => {}
                        Admission::Foreign => {
                            foreign.set(foreign.get() + 1);
                            return Ok(());
                        }
                        // The decoder names the truncation.
                        Admission::Short => return T::decode(m.data).map(|_| ()),
                    }
                }
                let msg = T::decode(m.data)?;
                let meta = Meta {
                    channel: m.channel.to_string(),
                    received: clock.now(),
                };
                inbox
                    .borrow_mut()
                    .push_back(Incoming::Module(map(msg), meta));
                Ok(())
            })?;
            sub.set_queue_capacity(self.queue_capacity)?;
            self.subscriptions.push(sub);
        }
        Ok(())
    }

    /// Subscribes raw bytes; `map` may drop a message by returning `None`. The stack filter
    /// comes first for every message of a stack type (its fingerprint one of
    /// [`header::STACK_TYPES`]): bytes 16..24 must be the own stack id (else counted as
    /// `foreign_stack`, dropped), and such a message cut before them is a decode error. Bytes
    /// of any other kind (no stack type: a relay's test payload) go to `map` as they are.
    pub fn subscribe_raw<F>(&mut self, channel: &str, map: F) -> Result<(), Error>
    where
        F: FnMut(&RawMessage<'_>) -> Option<Msg> + 'static,
    {
        let map = Rc::new(RefCell::new(map));
        for lcm in self.bus.for_subscription(channel)? {
            let inbox = self.inbox.clone();
            let clock = self.clock.clone();
            let map = map.clone();
            let foreign = self.foreign_stack.clone();
            let own = self.identity.stack_id;
            let sub = lcm.subscribe_raw_checked(channel, move |m| {
                let stack_type =
                    header::fingerprint(m.data).is_some_and(|f| header::STACK_TYPES.contains(&f));
                match admit(m.data, own) {
                    _ if !stack_type => {}
                    Admission::Own => {}
                    Admission::Foreign => {
                        foreign.set(foreign.get() + 1);
                        return Ok(());
                    }
                    Admission::Short => {
                        return Err(lcm::DecodeError::Truncated {
                            offset: m.data.len(),
                            needed: header::STACK_ID.end - m.data.len(),
                            remaining: 0,
                        });
                    }
                }
                // Not re-entered: liblcm dispatches one message at a time on this thread.
                let msg = (map.borrow_mut())(m);
                if let Some(msg) = msg {
                    let meta = Meta {
                        channel: m.channel.to_string(),
                        received: clock.now(),
                    };
                    inbox.borrow_mut().push_back(Incoming::Module(msg, meta));
                }
                Ok(())
            })?;
            sub.set_queue_capacity(self.queue_capacity)?;
            self.subscriptions.push(sub);
        }
        Ok(())
    }

    /// Publishes and counts a typed message.
    pub fn publish<T: Message>(&mut self, channel: &str, msg: &T) -> Result<(), Error> {
        self.bus.for_channel(channel)?.publish(channel, msg)?;
        self.counters.messages_out += 1;
        Ok(())
    }

    /// Publishes and counts raw bytes.
    pub fn publish_raw(&mut self, channel: &str, data: &[u8]) -> Result<(), Error> {
        self.bus.for_channel(channel)?.publish_raw(channel, data)?;
        self.counters.messages_out += 1;
        Ok(())
    }

    /// A fixed-rate ticker; first tick one period from now.
    pub fn add_ticker(&mut self, period: Duration) -> TickerId {
        let first = self.now() + period;
        self.tickers.push(Ticker::new(period, first));
        TickerId(self.tickers.len() - 1)
    }

    /// Restarts a ticker's schedule from now (first tick one period from now; also ends a
    /// pause).
    pub fn restart_ticker(&mut self, id: TickerId) {
        let now = self.now();
        if let Some(t) = self.tickers.get_mut(id.0) {
            *t = Ticker::new(t.period(), now + t.period());
        }
    }

    /// The ticker's next tick at `at` (now or earlier: in this loop iteration or the next,
    /// without waiting), then every period; also ends a pause.
    pub fn schedule_ticker(&mut self, id: TickerId, at: Instant) {
        if let Some(t) = self.tickers.get_mut(id.0) {
            t.schedule(at);
        }
    }

    /// No ticks of this ticker, and no wake-ups for it, until it is restarted or scheduled.
    pub fn pause_ticker(&mut self, id: TickerId) {
        if let Some(t) = self.tickers.get_mut(id.0) {
            t.pause();
        }
    }

    /// Polls `fd` for readability in the loop; [`crate::Module::on_fd`] is called when it is.
    pub fn register_fd(&mut self, fd: RawFd) {
        if !self.fds.contains(&fd) {
            self.fds.push(fd);
        }
    }

    pub fn unregister_fd(&mut self, fd: RawFd) {
        self.fds.retain(|&f| f != fd);
    }

    /// Counts a decoded message the module refused (non-finite, wrong shape, unknown
    /// sender). Logged at most once per second. While a fault is latched, MODULE_STATUS
    /// `last_error` keeps the fault's cause: the first fault wins over later bad inputs.
    pub fn bad_input(&mut self, what: impl Display) {
        self.counters.bad_inputs += 1;
        let error = format!("bad input: {what}");
        let now = self.now();
        let due = self
            .last_bad_input_log
            .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1));
        if due {
            let suppressed = std::mem::take(&mut self.suppressed_bad_inputs);
            tracing::warn!(suppressed, "{error}");
            self.last_bad_input_log = Some(now);
        } else {
            self.suppressed_bad_inputs += 1;
        }
        if self.latched_fault.is_none() {
            self.last_error = error;
        }
    }

    /// Counts a safety watchdog trip.
    pub fn watchdog_trip(&mut self, what: impl Display) {
        self.counters.watchdog_trips += 1;
        tracing::warn!("watchdog: {what}");
    }

    /// Sets a module-specific counter shown in MODULE_STATUS.
    pub fn set_counter(&mut self, name: &str, value: i64) {
        match self.custom.iter_mut().find(|(n, _)| n == name) {
            Some((_, v)) => *v = value,
            None => self.custom.push((name.to_string(), value)),
        }
    }

    /// Adds to a module-specific counter.
    pub fn add_counter(&mut self, name: &str, delta: i64) {
        let current = self.counter(name);
        self.set_counter(name, current + delta);
    }

    pub fn counter(&self, name: &str) -> i64 {
        self.custom
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0, |(_, v)| *v)
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Records an error for MODULE_STATUS without changing state (not while a fault is
    /// latched: its cause stays `last_error`).
    pub fn set_last_error(&mut self, error: impl Display) {
        let e = error.to_string();
        if self.latched_fault.is_some() {
            tracing::warn!("while faulted: {e}");
            return;
        }
        if e != self.last_error {
            self.last_error = e;
            self.status_dirty = true;
        }
    }

    /// Enters Faulted but keeps running (a driver holding still until an explicit reset).
    /// The first fault wins: while one is latched, a further one is logged, and the latched
    /// cause (and `last_error`) stay the first one's until [`Context::clear_fault`].
    pub fn latch_fault(&mut self, reason: impl Display) {
        let reason = reason.to_string();
        if let Some(first) = &self.latched_fault {
            if *first != reason {
                tracing::warn!("while faulted ({first}): {reason}");
            }
            return;
        }
        tracing::error!("fault: {reason}");
        self.last_error = reason.clone();
        self.latched_fault = Some(reason);
        self.status_dirty = true;
    }

    /// An operator's attempt to recover failed: a new fault episode, whose cause is `reason`
    /// (the first fault of this episode; the one before it was the previous episode's).
    /// Latches it as [`Context::latch_fault`] does when nothing is latched.
    pub fn fault_again(&mut self, reason: impl Display) {
        self.latched_fault = None;
        self.latch_fault(reason);
    }

    /// What the operator should know while a fault is latched (a reset refused, say), shown
    /// after the latched cause in MODULE_STATUS `last_error`, which keeps the cause first;
    /// without a latched fault, the same as [`Context::set_last_error`].
    pub fn note_while_faulted(&mut self, note: impl Display) {
        let Some(cause) = &self.latched_fault else {
            self.set_last_error(note);
            return;
        };
        let e = format!("{cause}; then: {note}");
        tracing::warn!("while faulted ({cause}): {note}");
        if e != self.last_error {
            self.last_error = e;
            self.status_dirty = true;
        }
    }

    /// Leaves a latched fault (back to Running).
    pub fn clear_fault(&mut self) {
        if self.latched_fault.take().is_some() {
            self.status_dirty = true;
        }
    }

    pub fn fault(&self) -> Option<&str> {
        self.latched_fault.as_deref()
    }

    /// STACK_CONTROL hold in effect.
    pub fn is_held(&self) -> bool {
        self.held
    }

    /// Called in [`crate::Module::start`]: the module does not serve its contract yet (a
    /// driver's start-up that goes on in the loop, on replies and ticks). MODULE_STATUS
    /// stays Starting, while the loop runs as usual (messages, ticks, fds, STACK_CONTROL,
    /// signals), until [`Context::ready`].
    pub fn defer_ready(&mut self) {
        self.ready_deferred = true;
    }

    /// The module serves its contract now: Running (after a [`Context::defer_ready`]).
    pub fn ready(&mut self) {
        self.ready_deferred = false;
    }

    /// Asks the runtime to stop cleanly (Stopping → stop → exit 0) after this callback.
    pub fn request_stop(&mut self, reason: impl Display) {
        if self.stop_request.is_none() {
            self.stop_request = Some(reason.to_string());
        }
    }
}
