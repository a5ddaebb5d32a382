//! Drives a module's runtime on `memq://` with a manual clock: no processes, no sleeps.

use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;
use std::time::Duration;

use lcm::{Lcm, Message, Subscription};
use lcmtypes::dualarm::{ModuleStatus, StackControl};
use lcmtypes::header;

use crate::clock::{Clock, ManualClock};
use crate::identity::{Identity, random_id};
use crate::runtime::{Exit, Outcome, Runtime};
use crate::{Context, Module, RunMode, channels, load_setup};

/// Messages of one channel collected by a test.
pub struct Collected<T> {
    items: Rc<RefCell<Vec<T>>>,
    _sub: Subscription,
}

impl<T: Clone> Collected<T> {
    /// Everything received so far.
    pub fn all(&self) -> Vec<T> {
        self.items.borrow().clone()
    }
    /// Everything received so far, clearing the list.
    pub fn take(&self) -> Vec<T> {
        std::mem::take(&mut *self.items.borrow_mut())
    }
    pub fn last(&self) -> Option<T> {
        self.items.borrow().last().cloned()
    }
    pub fn len(&self) -> usize {
        self.items.borrow().len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn collect_on<T: Message + Clone + 'static>(lcm: &Lcm, channel: &str) -> Collected<T> {
    let items = Rc::new(RefCell::new(Vec::new()));
    let sink = items.clone();
    let sub = lcm
        .subscribe(channel, move |_: &str, m: T| sink.borrow_mut().push(m))
        .expect("memq subscribe");
    sub.set_queue_capacity(0).expect("unlimited queue");
    Collected { items, _sub: sub }
}

/// A module under test. The module's runtime is the one real processes use; only the
/// provider (`memq://`), the clock and the shutdown trigger differ.
///
/// The module is given a stack of its own (a random stack id, [`Harness::stack_id`]; or a
/// chosen one, [`Harness::in_stack`]); the test is a member of it: [`Harness::publish`]
/// writes that stack id into every stack message, [`Harness::publish_foreign`] another.
pub struct Harness<M: Module> {
    rt: Runtime<M>,
    lcm: Rc<Lcm>,
    clock: ManualClock,
    exit: Option<Exit>,
    statuses: Collected<ModuleStatus>,
}

const MAX_STEP_ROUNDS: usize = 1_000_000;
/// How long [`Harness::with_mode`] lets a module that deferred its readiness take (manual
/// clock).
pub const READY_WITHIN: Duration = Duration::from_secs(600);
/// While a module gets ready, how long (wall time) its registered fds may take to answer
/// before the manual clock moves on.
const FD_WAIT: Duration = Duration::from_millis(10);

impl<M: Module> Harness<M> {
    /// Creates the module (publishes Starting, `new`) and starts it (Running). Errors from
    /// `new`/`start` come back as the error they were.
    pub fn new(setup: M::Setup) -> anyhow::Result<Self> {
        Self::with_name(setup, M::KIND)
    }

    pub fn with_name(setup: M::Setup, name: &str) -> anyhow::Result<Self> {
        Self::with_mode(setup, name, RunMode::Lockstep)
    }

    /// A named instance in the given run mode, driven until it is Running: a module that
    /// deferred its readiness ([`Context::defer_ready`]) runs its loop (the manual clock
    /// moving from deadline to deadline) until it is ready, at most [`READY_WITHIN`] of
    /// manual time. A fault on the way is the error; a clean stop on the way (a module that
    /// ends by itself) leaves the harness with its [`Harness::exit`].
    pub fn with_mode(setup: M::Setup, name: &str, mode: RunMode) -> anyhow::Result<Self> {
        Self::in_stack(setup, name, mode, random_id())
    }

    /// [`Harness::with_mode`] in the stack `stack_id` (a replay adopts the recorded one).
    pub fn in_stack(
        setup: M::Setup,
        name: &str,
        mode: RunMode,
        stack_id: i64,
    ) -> anyhow::Result<Self> {
        let mut h = Self::starting_in(setup, name, mode, stack_id)?;
        h.run_until_ready(READY_WITHIN)?;
        Ok(h)
    }

    /// Creates the module (publishes Starting, `new`) and starts it, and returns at once: a
    /// module that deferred its readiness is still Starting.
    pub fn starting(setup: M::Setup, name: &str, mode: RunMode) -> anyhow::Result<Self> {
        Self::starting_in(setup, name, mode, random_id())
    }

    /// [`Harness::starting`] in the stack `stack_id`.
    pub fn starting_in(
        setup: M::Setup,
        name: &str,
        mode: RunMode,
        stack_id: i64,
    ) -> anyhow::Result<Self> {
        let lcm = Rc::new(Lcm::new(Some("memq://"))?);
        let clock = ManualClock::new();
        // Subscribed before the module exists, so the Starting status is seen too.
        let statuses = collect_on(&lcm, channels::MODULE_STATUS);
        let mut rt = match Runtime::<M>::create(
            setup,
            name.to_string(),
            Identity::new(Some(stack_id)),
            mode,
            crate::bus::Bus::single(lcm.clone()),
            Rc::new(clock.clone()),
        ) {
            Ok(rt) => rt,
            Err(Outcome::Fault(e)) => return Err(e),
            Err(Outcome::Stop(r)) => anyhow::bail!("stopped during creation: {r}"),
        };
        if let Err(outcome) = rt.start() {
            let exit = rt.shutdown(outcome);
            anyhow::bail!("start failed: {}", exit.reason);
        }
        let h = Harness {
            rt,
            lcm,
            clock,
            exit: None,
            statuses,
        };
        let _ = h.lcm.drain();
        Ok(h)
    }

    /// Runs the loop, moving the manual clock from deadline to deadline, until the module is
    /// no longer Starting or has exited; at most `within` of manual time. A fault exit is the
    /// error (as from `start`).
    pub fn run_until_ready(&mut self, within: Duration) -> anyhow::Result<()> {
        let end = self.clock.now() + within;
        loop {
            if let Some(exit) = self.step() {
                if exit.code != 0 {
                    anyhow::bail!("start failed: {}", exit.reason);
                }
                return Ok(());
            }
            if self.rt.state() != crate::State::Starting {
                return Ok(());
            }
            // A real device (a CAN socket) answers in wall time: hand it over first.
            if self.dispatch_ready_fds(FD_WAIT) {
                continue;
            }
            let deadline = self.rt.next_deadline();
            if deadline > end {
                anyhow::bail!("still Starting after {within:?}");
            }
            self.clock.advance_to(deadline);
        }
    }

    /// Loads a config file exactly as the process would, then [`Harness::new`].
    pub fn from_config(path: impl AsRef<Path>, args: &M::Args) -> anyhow::Result<Self> {
        let (setup, _files) = load_setup::<M>(path.as_ref(), args)?;
        Self::new(setup)
    }

    pub fn clock(&self) -> &ManualClock {
        &self.clock
    }

    /// The shared `memq://` instance (the module publishes and subscribes on it).
    pub fn lcm(&self) -> &Lcm {
        &self.lcm
    }

    pub fn module(&self) -> &M {
        &self.rt.module
    }

    pub fn module_mut(&mut self) -> &mut M {
        &mut self.rt.module
    }

    pub fn context(&self) -> &Context<M::Msg> {
        &self.rt.ctx
    }

    pub fn state(&self) -> crate::State {
        self.rt.state()
    }

    /// The module's stack id (what [`Harness::publish`] writes into stack messages).
    pub fn stack_id(&self) -> i64 {
        self.rt.ctx.stack_id()
    }

    /// The module's instance (MODULE_STATUS `instance`).
    pub fn instance(&self) -> i64 {
        self.rt.ctx.instance()
    }

    /// Publishes a message for the module (delivered at the next step), as a member of its
    /// stack: a stack type gets the module's stack id (the test need not set it).
    pub fn publish<T: Message>(&self, channel: &str, msg: &T) {
        self.publish_foreign(channel, msg, self.stack_id());
    }

    /// Publishes a message as a member of stack `stack_id` (another stack's message, or
    /// stack id 0: "every stack"); a type without a stack id goes out as it is.
    pub fn publish_foreign<T: Message>(&self, channel: &str, msg: &T, stack_id: i64) {
        let mut bytes = msg.encode().expect("a test message that encodes");
        header::set_stack_id(&mut bytes, stack_id);
        self.publish_raw(channel, &bytes);
    }

    /// Publishes a MODULE_STATUS of another process of the module's stack, `instance` in
    /// `state` (a `ModuleStatus::STATE_*`): from the next step that instance is live or not
    /// ([`crate::Context::is_live_instance`]), as a producer is once its status is heard.
    pub fn hear_instance(&self, instance: i64, state: i8) {
        let status = ModuleStatus {
            name: format!("instance-{instance}"),
            instance,
            state,
            ..Default::default()
        };
        self.publish(crate::channels::MODULE_STATUS, &status);
    }

    /// Publishes raw bytes (malformed input tests).
    pub fn publish_raw(&self, channel: &str, data: &[u8]) {
        self.lcm.publish_raw(channel, data).expect("memq publish");
    }

    /// Collects every message published on `channel` from now on.
    pub fn collect<T: Message + Clone + 'static>(&self, channel: &str) -> Collected<T> {
        collect_on(&self.lcm, channel)
    }

    /// Every MODULE_STATUS the module published, from Starting on.
    pub fn statuses(&self) -> Vec<ModuleStatus> {
        self.statuses.all()
    }

    /// The states of [`Harness::statuses`], consecutive repeats removed.
    pub fn state_history(&self) -> Vec<crate::State> {
        let mut out: Vec<crate::State> = Vec::new();
        for s in self.statuses.all() {
            let state = crate::State::from_code(s.state).expect("known state");
            if out.last() != Some(&state) {
                out.push(state);
            }
        }
        out
    }

    /// Sends one operator command to the module's stack (target "" = every module), with a
    /// command id of its own.
    pub fn control(&self, command: i8, target: &str, reason: &str) {
        self.control_copies(command, target, reason, 1);
    }

    /// Sends `copies` copies of one operator command (one command id), as `dualarm reset`
    /// does for delivery; returns the command id.
    pub fn control_copies(&self, command: i8, target: &str, reason: &str, copies: usize) -> i64 {
        let msg = StackControl {
            utime: 0,
            stack_id: self.stack_id(),
            command_id: random_id(),
            command,
            target: target.into(),
            reason: reason.into(),
            sender: "harness".into(),
        };
        for _ in 0..copies {
            self.publish(channels::STACK_CONTROL, &msg);
        }
        msg.command_id
    }

    /// Dispatches until nothing is pending at the current time. Returns the exit once the
    /// module has shut down (stop or fault).
    pub fn step(&mut self) -> Option<Exit> {
        if self.exit.is_some() {
            return self.exit.clone();
        }
        for _ in 0..MAX_STEP_ROUNDS {
            let (outcome, handled) = self.rt.service();
            if let Some(outcome) = outcome {
                self.exit = Some(self.rt.shutdown(outcome));
                // Let collectors see the final statuses.
                let _ = self.lcm.drain();
                return self.exit.clone();
            }
            if handled == 0 {
                return None;
            }
        }
        panic!("harness: module never became idle (a message loop?)");
    }

    /// Advances the manual clock by `by`, stopping at every tick deadline on the way so
    /// ticks fire at their schedule, and dispatching at each.
    pub fn advance(&mut self, by: Duration) -> Option<Exit> {
        let target = self.clock.now() + by;
        if let Some(exit) = self.step() {
            return Some(exit);
        }
        loop {
            let deadline = self.rt.next_deadline();
            if deadline > target {
                break;
            }
            self.clock.advance_to(deadline);
            if let Some(exit) = self.step() {
                return Some(exit);
            }
        }
        self.clock.advance_to(target);
        self.step()
    }

    /// Delivers SIGTERM as the process loop would.
    pub fn terminate(&mut self) -> Exit {
        if let Some(exit) = self.step() {
            return exit;
        }
        let exit = self.rt.shutdown(Outcome::Stop("SIGTERM".into()));
        let _ = self.lcm.drain();
        self.exit = Some(exit.clone());
        exit
    }

    /// Hands the module each fd it registered that is readable within `wait` (wall time), as
    /// the process loop would; true if one was.
    fn dispatch_ready_fds(&mut self, wait: Duration) -> bool {
        if self.rt.ctx.fds.is_empty() || self.exit.is_some() {
            return false;
        }
        let mut pollfds: Vec<libc::pollfd> = self
            .rt
            .ctx
            .fds
            .iter()
            .map(|&fd| libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        // SAFETY: `pollfds` is a live array of `len` pollfds for the duration of the call.
        let n = unsafe {
            libc::poll(
                pollfds.as_mut_ptr(),
                pollfds.len() as libc::nfds_t,
                wait.as_millis() as i32,
            )
        };
        if n <= 0 {
            return false;
        }
        for p in pollfds.iter().filter(|p| p.revents != 0) {
            self.fd_ready(p.fd);
        }
        true
    }

    /// Tells the module that a registered fd is readable.
    pub fn fd_ready(&mut self, fd: std::os::fd::RawFd) -> Option<Exit> {
        if self.exit.is_none()
            && let Err(e) = self.rt.module.on_fd(&mut self.rt.ctx, fd)
        {
            let exit = self.rt.shutdown(Outcome::Fault(e));
            let _ = self.lcm.drain();
            self.exit = Some(exit);
        }
        self.step()
    }

    /// The exit, once the module has shut down.
    pub fn exit(&self) -> Option<&Exit> {
        self.exit.as_ref()
    }
}
