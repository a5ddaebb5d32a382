//! The run's shell around the [`Supervisor`]: one single-threaded `ppoll()` loop over the
//! monitor's LCM fds and the signalfd that turns what happens (signals, STACK_CONTROL, child
//! exits, time) into [`Event`]s and carries out the [`Action`]s (spawning, signalling,
//! killing, logging), and publishes LAUNCH_STATUS and LAUNCH_CONFIG and the progress line.
//! Other threads: one output reader per child, and the recorder.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::os::fd::AsRawFd;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::Child;
use std::rc::Rc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use crossbeam_channel::{Receiver, Sender};
use lcm::Lcm;
use lcmtypes::dualarm::{ConfigFile, LaunchConfig, LaunchStatus, ProcessStatus};
use module_kit::wall_utime;
use module_kit::{channels, signals};

use crate::console::Console;
use crate::launch::file::Launch;
use crate::launch::signals::SignalFd;
use crate::launch::spawn::{RunEnv, Started, signal_group, spawn};
use crate::launch::supervisor::{Action, Event, Level, ProcessView, Supervisor};
use crate::monitor::{BusStats, MONITOR_CHANNELS, monitored};
use crate::record::{RecordReport, Recorder, with_receive_buffer};
use crate::summary::{self, RunRecord, SpeedLimits, Summary};

/// Longest ppoll wait (deadlines are computed, this bounds clock surprises).
const MAX_WAIT: Duration = Duration::from_millis(100);
/// The launcher reads the bus at most this often (liblcm queues meanwhile, unbounded): its
/// decisions (goal, faults, operator commands) need no finer grain, and waking for every
/// message of a pipeline at thousands of ticks per second cost it a third of a core.
const BUS_BATCH: Duration = Duration::from_millis(10);
const STATUS_PERIOD: Duration = Duration::from_secs(1);
const PROGRESS_TTY: Duration = Duration::from_millis(250);
const PROGRESS_PLAIN: Duration = Duration::from_secs(5);
/// How long the output readers may take to drain after every child exited.
const READER_WAIT: Duration = Duration::from_secs(2);

/// How the run is set up (after validation and the config checks).
pub struct RunSetup {
    pub env: RunEnv,
    pub run_dir: PathBuf,
    pub record: Option<PathBuf>,
    pub record_channels: Option<crate::record::ChannelFilter>,
    pub quiet: bool,
    pub files: Vec<ConfigFile>,
    pub speed_limits: Option<SpeedLimits>,
}

pub struct Runner<'a> {
    launch: &'a Launch,
    setup: RunSetup,
    supervisor: Supervisor<'a>,
    /// Each process's live instance.
    children: Vec<Option<Child>>,
    bus: Rc<RefCell<BusStats>>,
    lcm: Lcm,
    _sub: lcm::Subscription,
    /// The routes' instances that carry a channel the launcher monitors.
    routed: Vec<(Lcm, lcm::Subscription)>,
    signals: &'a SignalFd,
    recorder: Option<Recorder>,
    readers: Vec<JoinHandle<()>>,
    reader_tx: Sender<i32>,
    reader_rx: Receiver<i32>,
    t0: Instant,
    launch_config: LaunchConfig,
    next_status: Instant,
    next_config: Instant,
    /// What the last LAUNCH_STATUS said (launcher state, processes): a change publishes at once.
    published: Option<(i8, Vec<ProcessView>)>,
    next_progress: Instant,
    progress_mark: (Instant, u64),
    progress_ended: bool,
    publish_warned: Option<Instant>,
    /// The loop's own failure (ppoll, the bus): the run is stopped without the bus, and
    /// [`Runner::run`] returns it.
    failure: Option<anyhow::Error>,
    /// The supervisor said [`Action::Finish`].
    finished: bool,
    /// The launcher's own identity in LAUNCH_STATUS (the stack id is `setup.env`'s).
    identity: module_kit::identity::Identity,
}

fn exit_code_of(status: std::process::ExitStatus) -> i32 {
    status
        .code()
        .unwrap_or_else(|| 128 + status.signal().unwrap_or(0))
}

impl<'a> Runner<'a> {
    /// Opens the bus (and starts the recorder, before any module starts).
    pub fn new(launch: &'a Launch, setup: RunSetup, signals: &'a SignalFd) -> anyhow::Result<Self> {
        // A large receive buffer, like the recorder's: at thousands of ticks per second a
        // scheduler stall of this machine overflowed the default one (missing seqs).
        let lcm = Lcm::new(Some(&with_receive_buffer(&setup.env.lcm_url)))
            .with_context(|| format!("LCM on {}", setup.env.lcm_url))?;
        let bus = Rc::new(RefCell::new(BusStats::new(setup.env.stack_id)));
        let b = bus.clone();
        let sub = lcm.subscribe_raw(MONITOR_CHANNELS, move |m| {
            b.borrow_mut().observe(m.channel, m.data, Instant::now())
        })?;
        sub.set_queue_capacity(0)?;
        let mut routed = Vec::new();
        for url in setup.env.routes.urls() {
            let carries = setup.env.routes.channels_on(url);
            if !carries.iter().any(|c| monitored(c)) || url == setup.env.lcm_url {
                continue;
            }
            let l = Lcm::new(Some(&with_receive_buffer(url)))
                .with_context(|| format!("LCM on {url} (lcm_routes)"))?;
            let b = bus.clone();
            let s = l.subscribe_raw(MONITOR_CHANNELS, move |m| {
                b.borrow_mut().observe(m.channel, m.data, Instant::now())
            })?;
            s.set_queue_capacity(0)?;
            routed.push((l, s));
        }
        let recorder = match &setup.record {
            Some(path) => {
                let filter = setup.record_channels.clone();
                let r = Recorder::start(&setup.env.lcm_url, &setup.env.routes, path, filter)
                    .with_context(|| format!("starting the recorder on {}", path.display()))?;
                // A capped receive buffer is noted once, in the summary (RecordReport).
                match &setup.record_channels {
                    Some(f) => tracing::info!(
                        "recording the channels matching `{}` (and {}) to {}",
                        f.text,
                        crate::record::ALWAYS_RECORDED.join(", "),
                        path.display()
                    ),
                    None => tracing::info!("recording every channel to {}", path.display()),
                }
                Some(r)
            }
            None => None,
        };
        // Across hosts the launcher is its launch host, as its children are (DUALARM_HOST).
        let mut identity = module_kit::identity::Identity::new(Some(setup.env.stack_id));
        if let Some(h) = &launch.here {
            identity.host = h.clone();
        }
        {
            let mut b = bus.borrow_mut();
            b.own_launcher = identity.instance;
            b.own_host = identity.host.clone();
            b.own_files = setup.files.clone();
        }
        let launch_config = LaunchConfig {
            utime: 0,
            stack_id: setup.env.stack_id,
            launch_name: launch.name.clone(),
            launch_path: launch.path.display().to_string(),
            launch_digest: crate::stack::launch_digest(launch.text.as_bytes()),
            launch_text: launch.text.clone(),
            lcm_url: setup.env.lcm_url.clone(),
            host: identity.host.clone(),
            num_files: setup.files.len() as i32,
            files: setup.files.clone(),
        };
        let (reader_tx, reader_rx) = crossbeam_channel::unbounded();
        let t0 = Instant::now();
        Ok(Runner {
            identity,
            launch,
            setup,
            supervisor: Supervisor::new(launch, t0),
            children: launch.processes.iter().map(|_| None).collect(),
            bus,
            lcm,
            _sub: sub,
            routed,
            signals,
            recorder,
            readers: Vec::new(),
            reader_tx,
            reader_rx,
            t0,
            launch_config,
            next_status: t0,
            next_config: t0,
            published: None,
            next_progress: t0 + Duration::from_secs(1),
            progress_mark: (t0, 0),
            progress_ended: false,
            publish_warned: None,
            failure: None,
            finished: false,
        })
    }

    /// Runs to the end; returns the summary (whose exit code is the launcher's).
    pub fn run(mut self) -> anyhow::Result<Summary> {
        if let Err(e) = self.publish_config() {
            tracing::warn!("{e:#}");
        }
        self.drive();
        self.wait_readers();
        Console::global().end_progress();
        // The final LAUNCH_STATUS goes into the recording too, and the recording is closed
        // properly even after an error.
        let preliminary = self.summarize(None);
        if let Err(e) = self.publish_finished(&preliminary.reason) {
            tracing::warn!("publishing the final LAUNCH_STATUS: {e:#}");
        }
        let report = match self.recorder.take().map(Recorder::finish) {
            Some(Ok(r)) => Some(r),
            Some(Err(e)) => {
                tracing::error!("recorder: {e:#}");
                None
            }
            None => None,
        };
        if let Some(e) = self.failure.take() {
            return Err(e);
        }
        Ok(self.summarize(report.as_ref()))
    }

    fn summarize(&self, report: Option<&RecordReport>) -> Summary {
        let bus = self.bus.borrow();
        summary::summarize(&RunRecord {
            launch_name: self.launch.name.clone(),
            run_dir: self.setup.run_dir.clone(),
            wall: self.t0.elapsed(),
            processes: self.supervisor.outcomes(),
            bus: &bus,
            speed_limits: self.setup.speed_limits.as_ref(),
            recorder: report,
            reason: self.supervisor.reason(),
        })
    }

    /// The loop, until the supervisor finishes: wait, read the bus in batches, turn signals,
    /// STACK_CONTROL and exits into events, a tick, then publish. Without the bus after a
    /// failure (signals and exits still come).
    fn drive(&mut self) {
        let lcm_fd = self.lcm.fileno();
        let sig_fd = self.signals.as_raw_fd();
        let routed_fds: Vec<i32> = self.routed.iter().map(|(l, _)| l.fileno()).collect();
        let mut pollfds: Vec<libc::pollfd> = Vec::with_capacity(2 + routed_fds.len());
        let mut next_bus_read = Instant::now();
        while !self.finished {
            let now = Instant::now();
            let with_bus = self.failure.is_none();
            let bus_due = with_bus && now >= next_bus_read;
            let mut wait = self
                .next_wakeup(now)
                .saturating_duration_since(now)
                .min(MAX_WAIT);
            if with_bus && !bus_due {
                wait = wait.min(next_bus_read - now);
            }
            // The signal fd always; the bus fds once a batch is due.
            signals::readable(
                [sig_fd, lcm_fd]
                    .into_iter()
                    .chain(routed_fds.iter().copied())
                    .take(if bus_due { 2 + routed_fds.len() } else { 1 }),
                &mut pollfds,
            );
            if let Err(e) = signals::ppoll(&mut pollfds, wait).context("ppoll") {
                self.fail(e);
                std::thread::sleep(wait);
            }
            // Messages first: a STACK_CONTROL stop must be known before the exits it causes.
            // An exit may be the answer to a STACK_CONTROL still queued: read it first.
            let signalled = pollfds
                .first()
                .is_some_and(|p| p.revents & libc::POLLIN != 0);
            if self.failure.is_none() && (bus_due || signalled) {
                match self.drain() {
                    Ok(0) => {}
                    Ok(_) => next_bus_read = Instant::now() + BUS_BATCH,
                    Err(e) => self.fail(e),
                }
            }
            self.warn_other_stacks();
            self.warn_config_differences();
            let mut events = Vec::new();
            while let Some(sig) = self.signals.read() {
                if sig != libc::SIGCHLD {
                    events.push(Event::Signal(sig));
                }
            }
            let controls = std::mem::take(&mut self.bus.borrow_mut().controls);
            events.extend(controls.into_iter().map(Event::Control));
            self.reap(&mut events);
            events.push(Event::Tick);
            let now = Instant::now();
            for event in events {
                self.feed(now, event);
            }
            if self.finished {
                return;
            }
            // A lost status is not worth stopping the stack for: say so, at most 1/s.
            let now = Instant::now();
            if let Err(e) = self.publish_status_if_due(now)
                && self
                    .publish_warned
                    .is_none_or(|t| now.duration_since(t) >= STATUS_PERIOD)
            {
                tracing::warn!("publishing the launcher's status: {e:#}");
                self.publish_warned = Some(now);
            }
            self.progress_if_due(now);
        }
    }

    /// Another stack on the bus: its messages are ignored, but the operator should know.
    fn warn_other_stacks(&mut self) {
        let fresh = std::mem::take(&mut self.bus.borrow_mut().new_other_stacks);
        for id in fresh {
            tracing::warn!(
                "another stack (stack id {id}) is on the bus: its messages are ignored, but \
                 two stacks on one URL load each other's processes (`dualarm status` shows it)"
            );
        }
    }

    /// Another host's launcher of this stack read other configuration texts (a launch across
    /// hosts from checkouts that differ): the run goes on, each host with its own, and each
    /// host's recording holds its own.
    fn warn_config_differences(&mut self) {
        let fresh = std::mem::take(&mut self.bus.borrow_mut().new_config_differences);
        for (host, differences) in fresh {
            tracing::warn!(
                "host {host}'s launcher of this stack read other configuration files than this \
                 one: {} (each host's modules run with their own host's texts; compare the \
                 checkouts)",
                differences.join("; ")
            );
        }
    }

    fn drain(&mut self) -> anyhow::Result<usize> {
        let mut n = self.lcm.drain()?;
        for (l, _) in &self.routed {
            n += l.drain()?;
        }
        Ok(n)
    }

    /// The loop cannot go on as it was: say so once, stop every process.
    fn fail(&mut self, e: anyhow::Error) {
        if self.failure.is_some() {
            return;
        }
        tracing::error!("launcher error: {e:#}");
        let error = format!("{e:#}");
        self.failure = Some(e);
        self.feed(Instant::now(), Event::Abort { error });
    }

    /// One event, and the spawns' outcomes it leads to, through the supervisor.
    fn feed(&mut self, now: Instant, event: Event) {
        let mut queue = VecDeque::from([(now, event)]);
        while let Some((at, event)) = queue.pop_front() {
            let actions = {
                let bus = self.bus.borrow();
                self.supervisor.step(at, event, &bus)
            };
            if self.supervisor.is_stopping() && !self.progress_ended {
                Console::global().end_progress();
                self.progress_ended = true;
            }
            for action in actions {
                match action {
                    Action::Spawn(i) => queue.push_back(self.spawn(i)),
                    Action::Signal(i, sig) => self.signal(i, sig),
                    Action::Kill(i) => self.signal(i, libc::SIGKILL),
                    // It cannot be waited for any longer.
                    Action::Abandon(i) => self.children[i] = None,
                    Action::Log(Level::Info, text) => tracing::info!("{text}"),
                    Action::Log(Level::Warn, text) => tracing::warn!("{text}"),
                    Action::Log(Level::Error, text) => tracing::error!("{text}"),
                    Action::Finish => self.finished = true,
                }
            }
        }
    }

    /// Must run on the main thread (the children's parent-death signal follows it).
    fn spawn(&mut self, i: usize) -> (Instant, Event) {
        let spec = &self.launch.processes[i];
        let log = self.setup.run_dir.join(format!("{}.log", spec.name));
        let attempt = self.supervisor.restarts(i);
        match spawn(spec, &self.setup.env, &log, attempt, self.reader_tx.clone()) {
            Ok(Started {
                child,
                pid,
                spawned,
                reader,
            }) => {
                self.readers.push(reader);
                self.children[i] = Some(child);
                (spawned, Event::Spawned { process: i, pid })
            }
            Err(e) => (
                Instant::now(),
                Event::SpawnFailed {
                    process: i,
                    error: e.to_string(),
                },
            ),
        }
    }

    fn signal(&self, i: usize, sig: i32) {
        if let Some(child) = &self.children[i] {
            signal_group(child.id() as i32, sig);
        }
    }

    fn reap(&mut self, events: &mut Vec<Event>) {
        for (i, slot) in self.children.iter_mut().enumerate() {
            let Some(child) = slot else { continue };
            match child.try_wait() {
                Ok(Some(status)) => {
                    // Anything the process left in its group would be an orphan: it goes too.
                    signal_group(child.id() as i32, libc::SIGKILL);
                    *slot = None;
                    events.push(Event::Exited {
                        process: i,
                        code: exit_code_of(status),
                    });
                }
                Ok(None) => {}
                Err(e) => tracing::error!("waiting for {}: {e}", self.launch.processes[i].name),
            }
        }
    }

    fn next_wakeup(&self, now: Instant) -> Instant {
        let mut t = self.next_status.min(self.next_config);
        if !self.setup.quiet {
            t = t.min(self.next_progress);
        }
        if let Some(d) = self.supervisor.next_deadline() {
            t = t.min(d);
        }
        t.max(now)
    }

    fn wait_readers(&mut self) {
        let deadline = Instant::now() + READER_WAIT;
        let mut left = self.readers.len();
        while left > 0 {
            match self.reader_rx.recv_deadline(deadline) {
                Ok(_) => left -= 1,
                Err(_) => {
                    tracing::warn!(
                        "{left} output readers still open (a child's child holds its pipe)"
                    );
                    return;
                }
            }
        }
        for r in self.readers.drain(..) {
            let _ = r.join();
        }
    }

    fn status_message(
        &self,
        state: i8,
        processes: &[ProcessView],
        stop_reason: String,
    ) -> LaunchStatus {
        // Its own host's processes (the others' launchers publish theirs).
        let processes: Vec<ProcessStatus> = self
            .launch
            .processes
            .iter()
            .zip(processes)
            .enumerate()
            .filter(|(i, _)| self.launch.is_local(*i))
            .map(|(_, (spec, p))| ProcessStatus {
                name: spec.name.clone(),
                binary: spec.binary_name.clone(),
                pid: p.pid,
                state: p.state,
                exit_code: p.exit_code.unwrap_or(-1),
                restarts: p.restarts as i32,
                required: spec.required,
                last_error: p.last_error.clone(),
            })
            .collect();
        LaunchStatus {
            utime: wall_utime(),
            stack_id: self.setup.env.stack_id,
            launch_name: self.launch.name.clone(),
            launch_path: self.launch_config.launch_path.clone(),
            launch_digest: self.launch_config.launch_digest.clone(),
            run_dir: self.setup.run_dir.display().to_string(),
            host: self.identity.host.clone(),
            pid: std::process::id() as i32,
            instance: self.identity.instance,
            state,
            stop_reason,
            num_processes: processes.len() as i32,
            processes,
        }
    }

    fn publish_status_if_due(&mut self, now: Instant) -> anyhow::Result<()> {
        let state = self.supervisor.status_state();
        let processes = self.supervisor.processes();
        let changed = self
            .published
            .as_ref()
            .is_none_or(|(s, p)| *s != state || *p != processes);
        if changed || now >= self.next_status {
            let reason = self
                .supervisor
                .stop_reason()
                .map_or_else(String::new, |r| r.describe());
            let msg = self.status_message(state, &processes, reason);
            self.lcm.publish(channels::LAUNCH_STATUS, &msg)?;
            self.published = Some((state, processes));
            self.next_status = now + STATUS_PERIOD;
        }
        if now >= self.next_config {
            self.publish_config()?;
        }
        Ok(())
    }

    fn publish_config(&mut self) -> anyhow::Result<()> {
        self.launch_config.utime = wall_utime();
        self.lcm
            .publish(channels::LAUNCH_CONFIG, &self.launch_config)
            .context("publishing LAUNCH_CONFIG")?;
        self.next_config = Instant::now() + STATUS_PERIOD;
        Ok(())
    }

    fn publish_finished(&mut self, reason: &str) -> anyhow::Result<()> {
        let processes = self.supervisor.processes();
        let msg = self.status_message(LaunchStatus::STATE_FINISHED, &processes, reason.to_string());
        self.lcm.publish(channels::LAUNCH_STATUS, &msg)?;
        Ok(())
    }

    fn progress_if_due(&mut self, now: Instant) {
        if self.setup.quiet || now < self.next_progress || self.supervisor.is_stopping() {
            return;
        }
        let console = Console::global();
        let tty = console.is_tty();
        self.next_progress = now + if tty { PROGRESS_TTY } else { PROGRESS_PLAIN };
        let bus = self.bus.borrow();
        let count = bus.loop_messages();
        let (mark_t, mark_n) = self.progress_mark;
        let dt = now.duration_since(mark_t).as_secs_f64();
        let rate = if dt > 0.0 {
            (count - mark_n) as f64 / dt
        } else {
            0.0
        };
        self.progress_mark = (now, count);
        let mut line = format!(
            "[dualarm] {}/{} running | {:.1} s",
            self.supervisor.running(),
            self.launch.processes.len(),
            now.duration_since(self.t0).as_secs_f64()
        );
        let p = &bus.planner;
        match &p.latest {
            Some(s) => {
                line.push_str(&format!(" | t {:.3} s", s.t));
                if let Some(d) = p.goal_distance() {
                    line.push_str(&format!(" | goal {d:.4} m"));
                }
                if let Some(e) = p.max_abs_error() {
                    line.push_str(&format!(" | |e| {e:.2e} m, margin {:.3}", s.min_margin));
                }
                line.push_str(&format!(" | {rate:.0} Hz"));
                if s.goal_reached {
                    line.push_str(" | goal reached");
                }
            }
            None => line.push_str(" | no PLANNER_STATUS yet"),
        }
        let remote = self.supervisor.remote_progress();
        if !remote.is_empty() {
            line.push_str(" | ");
            line.push_str(&remote);
        }
        drop(bus);
        console.progress(&line);
    }
}

impl Drop for Runner<'_> {
    /// A panic or an early return must not leave children behind: the supervisor's stop
    /// sequence, without the bus.
    fn drop(&mut self) {
        if self.finished || self.children.iter().all(Option::is_none) {
            return;
        }
        if self.failure.is_none() {
            self.fail(anyhow::anyhow!("the run ended early"));
        }
        self.drive();
    }
}
