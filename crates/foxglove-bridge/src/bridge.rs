//! `dualarm foxglove`: the live bridge. An LCM thread listens on the launch URL and on every
//! `lcm_routes` URL of the launch (learnt from LAUNCH_CONFIG, and `$DUALARM_LCM_ROUTES`'s, as
//! the recorder listens), takes what each socket queued every [`DRAIN_PERIOD`] in one batch
//! (`lcm::udpm::BatchReceiver`: no wake-up per message, as liblcm's receive thread has) and
//! hands each message's bytes to the bounded [`Newest`] store without waiting on anything
//! but a copy: the stack is never slowed, what does not fit is dropped and counted. The publisher, `rate` times a second, takes the newest message of every channel
//! and decodes and JSON-encodes only those of channels a viewer subscribed to; the scene
//! (`/tf`, `/scene`, `/formation`) is built then too, only while a viewer subscribes to one of
//! them, from the newest EE_STATE and the arm statuses it answered. The Foxglove WebSocket
//! server's per-client queue drops in turn for a slow viewer. The whole bridge runs at a
//! lower priority ([`NICENESS`]) than the stack.

use std::collections::{BTreeSet, HashMap};
use std::os::fd::AsRawFd;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender};
use dualarm_bus_tools::dynamic::Types;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, SinkId, WebSocketServer};
use lcm::Lcm;
use lcmtypes::dualarm::{ArmStatus, EeState, LaunchConfig, PlannerStatus, ResolutionStatus};
use lcmtypes::{Message, header};
use module_kit::channels;

use crate::newest::{Batch, Counts, Newest, StatusHistory};
use crate::scene::{SceneBuilder, SceneModel, run_scenario};
use crate::topics::Topics;

#[derive(Debug, Clone)]
pub struct Options {
    pub host: String,
    pub port: u16,
    /// The launch's LCM URL (None: $LCM_DEFAULT_URL, else liblcm's default).
    pub lcm_url: Option<String>,
    /// Scenes and channel updates per second.
    pub rate: f64,
    /// Only this stack [default: the stack of the newest LAUNCH_CONFIG heard].
    pub stack_id: Option<i64>,
    /// Stop after this many seconds (tests, scripted captures); None: until SIGINT/SIGTERM.
    pub seconds: Option<f64>,
}

/// Feeds the scene builder the messages it draws from (other types are ignored).
pub fn observe(builder: &mut SceneBuilder, data: &[u8]) {
    match lcm_codec::peek_fingerprint(data) {
        Some(ArmStatus::FINGERPRINT) => {
            if let Ok(m) = ArmStatus::decode(data) {
                builder.observe_arm_status(m);
            }
        }
        Some(EeState::FINGERPRINT) => {
            if let Ok(m) = EeState::decode(data) {
                builder.observe_ee_state(m);
            }
        }
        Some(PlannerStatus::FINGERPRINT) => {
            if let Ok(m) = PlannerStatus::decode(data) {
                builder.observe_planner_status(m);
            }
        }
        Some(ResolutionStatus::FINGERPRINT) => {
            if let Ok(m) = ResolutionStatus::decode(data) {
                builder.observe_resolution_status(m);
            }
        }
        _ => {}
    }
}

/// Counts of the bridge, printed when it ends.
#[derive(Debug, Clone, Default)]
pub struct BridgeReport {
    /// The hand-over's counts (messages heard, replaced before sent, other stacks, …).
    pub heard: Counts,
    /// Newest messages not decoded at a tick because no viewer subscribed to their channel.
    pub unsubscribed: u64,
    /// Newest messages that did not decode at a tick.
    pub undecodable: u64,
    pub published: u64,
    pub scenes: u64,
    /// Decodes of stack messages (channels sent, and the scene's inputs).
    pub decoded: u64,
    /// Datagrams the kernel dropped for a full receive buffer (the bridge fell behind).
    pub kernel_drops: u64,
    /// CPU time of the bridge process (every thread), s.
    pub cpu_s: f64,
}

/// The URLs of a launch's `lcm_routes` (none when its text does not parse).
fn routed_urls(config: &LaunchConfig) -> Vec<String> {
    dualarm_config::load_str::<dualarm_launcher::launch::file::LaunchFile>(
        &config.launch_path,
        &config.launch_text,
    )
    .map(|f| f.lcm_routes.into_values().collect())
    .unwrap_or_default()
}

/// The bridge runs this much nicer than it was started, so that on a busy machine the
/// scheduler prefers the stack's processes: a viewer waits, the stack does not.
pub const NICENESS: i32 = 10;

/// How often the LCM thread takes what the sockets queued: batches instead of a wake-up per
/// message (a lockstep run sends some 250 messages in that time).
pub const DRAIN_PERIOD: Duration = Duration::from_millis(10);

/// Receive buffer asked for each `udpm://` socket, bytes: 10 ms of a lockstep run is some
/// 0.6 MB as the kernel counts it; the rest is slack for a bridge the scheduler (at
/// [`NICENESS`]) lets wait. What still does not fit is dropped by the kernel and counted.
pub const RECEIVE_BUFFER: usize = 8 << 20;

/// One bus the bridge listens to: a `udpm://` URL read in batches, or (any other provider)
/// through liblcm.
enum Source {
    Batch(lcm::udpm::BatchReceiver),
    Liblcm {
        lcm: Lcm,
        /// Kept: dropping it unsubscribes.
        _subscription: lcm::Subscription,
    },
}

/// Listens until `stop` is dropped or sent to, handing every message to `store`; learns
/// routed URLs from LAUNCH_CONFIG.
fn listen(
    url: Option<String>,
    stack_id: Option<i64>,
    store: Arc<Mutex<Newest>>,
    ready: Sender<anyhow::Result<()>>,
    stop: Receiver<()>,
    kernel_drops: Arc<std::sync::atomic::AtomicU64>,
) -> anyhow::Result<()> {
    let (urls_tx, urls_rx) = crossbeam_channel::unbounded::<String>();
    // A LAUNCH_CONFIG of the stack shown names the launch's routed URLs.
    let routes_of = move |channel: &str, data: &[u8]| {
        if channel == channels::LAUNCH_CONFIG
            && let Ok(c) = LaunchConfig::decode(data)
            && stack_id.is_none_or(|s| s == c.stack_id)
        {
            for u in routed_urls(&c) {
                let _ = urls_tx.send(u);
            }
        }
    };
    let open = |u: Option<&str>| -> anyhow::Result<Source> {
        let named = lcm::effective_url(u);
        if lcm::url::udpm_endpoint(&named)?.is_some() {
            return Ok(Source::Batch(lcm::udpm::BatchReceiver::open(
                &named,
                RECEIVE_BUFFER,
            )?));
        }
        let lcm =
            Lcm::new(u).with_context(|| format!("LCM on {}", u.unwrap_or("the default URL")))?;
        let (store, routes_of) = (store.clone(), routes_of.clone());
        let sub = lcm.subscribe_raw(".*", move |m| {
            routes_of(m.channel, m.data);
            lock(&store).offer(m.channel, m.data);
        })?;
        sub.set_queue_capacity(0)?;
        Ok(Source::Liblcm {
            lcm,
            _subscription: sub,
        })
    };
    let mut sources = match open(url.as_deref()) {
        Ok(i) => vec![i],
        Err(e) => {
            let _ = ready.send(Err(anyhow!("{e:#}")));
            return Err(e);
        }
    };
    let mut listening: BTreeSet<String> = url.into_iter().collect();
    // Routes given as the launcher takes them ($DUALARM_LCM_ROUTES), besides the launch file's.
    let routes = module_kit::bus::Routes::from_env().map_err(|e| anyhow!(e))?;
    for u in routes.urls() {
        if listening.insert(u.to_string()) {
            match open(Some(u)) {
                Ok(i) => sources.push(i),
                Err(e) => {
                    let _ = ready.send(Err(anyhow!("{e:#}")));
                    return Err(e);
                }
            }
        }
    }
    let _ = ready.send(Ok(()));
    loop {
        match stop.recv_timeout(DRAIN_PERIOD) {
            Err(RecvTimeoutError::Timeout) => {}
            _ => return Ok(()),
        }
        let mut drops = 0;
        for source in &mut sources {
            match source {
                Source::Batch(rx) => {
                    // One hold of the store for the whole batch.
                    let mut store = lock(&store);
                    rx.drain(|channel, data| {
                        routes_of(channel, data);
                        store.offer(channel, data);
                    })?;
                    drops += rx.stats().kernel_drops;
                }
                Source::Liblcm { lcm, .. } => {
                    lcm.drain()?;
                }
            }
        }
        kernel_drops.store(drops, std::sync::atomic::Ordering::Relaxed);
        for u in urls_rx.try_iter() {
            if listening.insert(u.clone()) {
                match open(Some(&u)) {
                    Ok(i) => sources.push(i),
                    Err(e) => eprintln!("foxglove: warning: routed URL {u}: {e:#}"),
                }
            }
        }
    }
}

/// The store, also after a thread panicked holding it (its contents stay consistent: each
/// operation completes or does not start).
fn lock(store: &Mutex<Newest>) -> std::sync::MutexGuard<'_, Newest> {
    store.lock().unwrap_or_else(|e| e.into_inner())
}

/// `dualarm foxglove`: runs the bridge and prints its counts (exit 0).
pub fn command(opts: &Options) -> anyhow::Result<i32> {
    let r = run(opts)?;
    let h = &r.heard;
    eprintln!(
        "foxglove: {} messages heard ({} replaced by a newer one before a tick, {} of other \
         stacks, {} undecodable, {} dropped: too many channels, {} dropped by the kernel: \
         receive buffer full); {} sent, {} scenes, {} not decoded (no viewer subscribed), {} \
         decodes; {:.3} s CPU",
        h.received,
        h.replaced,
        h.other_stacks,
        h.undecodable + r.undecodable,
        h.dropped,
        r.kernel_drops,
        r.published,
        r.scenes,
        r.unsubscribed,
        r.decoded,
        r.cpu_s
    );
    Ok(0)
}

/// Tells the publisher which topic a viewer subscribed to, so it gets the channel's newest
/// message at once (a viewer that connects mid-run sees LAUNCH_CONFIG without waiting).
struct Subscriptions(Sender<(String, Option<SinkId>)>);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let _ = self
            .0
            .try_send((channel.topic().to_string(), client.sink_id()));
    }
}

/// CPU time of this process so far (every thread), s.
fn process_cpu_s() -> f64 {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a rusage into the valid, zeroed buffer.
    let usage = unsafe {
        if libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr()) != 0 {
            return f64::NAN;
        }
        usage.assume_init()
    };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    s(usage.ru_utime) + s(usage.ru_stime)
}

/// The publisher's side: the stack shown (by the store's generation), its scene, the raw
/// newest message of every channel (for a viewer that subscribes later) and the recent arm
/// statuses.
struct Publisher {
    generation: Option<u64>,
    builder: Option<SceneBuilder>,
    /// The scene of this generation could not be made (warned once).
    no_scene: bool,
    latest: HashMap<String, Vec<u8>>,
    history: StatusHistory,
}

impl Publisher {
    /// One output tick: what arrived since the last one goes to the subscribed viewers
    /// (decoded and encoded only then), and the scene if a viewer shows it.
    fn tick(
        &mut self,
        batch: Batch,
        types: &'static Types,
        topics: &mut Topics,
        report: &mut BridgeReport,
    ) -> anyhow::Result<()> {
        if self.generation != Some(batch.generation) {
            self.generation = Some(batch.generation);
            self.builder = None;
            self.no_scene = false;
            self.latest.clear();
            self.history.clear();
        }
        self.history.absorb(batch.statuses);
        let mut ee = None;
        let mut planner = None;
        let mut resolution = None;
        for (channel, data) in batch.channels {
            let fingerprint = header::fingerprint(&data);
            if channel == channels::LAUNCH_CONFIG
                && self.builder.is_none()
                && !self.no_scene
                && let Ok(config) = LaunchConfig::decode(&data)
            {
                match run_scenario(&config) {
                    Ok(s) => self.builder = Some(SceneBuilder::new(SceneModel::new(&s))),
                    Err(e) => {
                        eprintln!(
                            "foxglove: warning: stack {}: no scene: {e:#}",
                            config.stack_id
                        );
                        self.no_scene = true;
                    }
                }
            }
            let Ok(type_index) = types.type_of(&data) else {
                report.undecodable += 1;
                continue;
            };
            if topics.advertise(&channel, type_index)? {
                // Advertised now, sent at the next tick (or when a viewer subscribes): a
                // viewer has time to subscribe.
            } else if topics.subscribed(&channel) {
                match types.decode(&data) {
                    Ok(d) => {
                        report.decoded += 1;
                        topics.log_stack(&channel, &d, None)?;
                        report.published += 1;
                    }
                    Err(_) => report.undecodable += 1,
                }
            } else {
                report.unsubscribed += 1;
            }
            match fingerprint {
                Some(EeState::FINGERPRINT) => ee = Some(data.clone()),
                Some(PlannerStatus::FINGERPRINT) => planner = Some(data.clone()),
                Some(ResolutionStatus::FINGERPRINT) => resolution = Some(data.clone()),
                _ => {}
            }
            self.latest.insert(channel, data);
        }
        let Some(builder) = self.builder.as_mut().filter(|_| topics.scene_subscribed()) else {
            return Ok(());
        };
        // The scene's inputs, decoded only now: the newest of each, and the arm statuses the
        // newest EE_STATE answered.
        let mut decoded = 0;
        if let Some(m) = ee.and_then(|d| EeState::decode(&d).ok()) {
            decoded += 1;
            builder.observe_ee_state(m);
        }
        if let Some(m) = planner.and_then(|d| PlannerStatus::decode(&d).ok()) {
            decoded += 1;
            builder.observe_planner_status(m);
        }
        if let Some(m) = resolution.and_then(|d| ResolutionStatus::decode(&d).ok()) {
            decoded += 1;
            builder.observe_resolution_status(m);
        }
        for status in self.history.answered(&builder.answered_seqs()) {
            decoded += 1;
            builder.observe_arm_status(status);
        }
        report.decoded += decoded;
        if let Some(scene) = builder.scene() {
            topics.log_scene(&scene, None)?;
            report.scenes += 1;
        }
        Ok(())
    }
}

/// Runs the bridge until SIGINT/SIGTERM (or `duration`).
pub fn run(opts: &Options) -> anyhow::Result<BridgeReport> {
    if !(opts.rate.is_finite() && opts.rate > 0.0) {
        return Err(anyhow!(
            "--rate: must be a positive number of Hz, got {}",
            opts.rate
        ));
    }
    // Before any thread (the server's, liblcm's): they inherit the blocked mask and the
    // niceness (Linux's is per thread).
    // SAFETY: errno is this thread's; nice() only changes this thread's scheduling weight
    // and returns -1 with errno set on failure (-1 is also a valid niceness: errno tells).
    let failed = unsafe {
        *libc::__errno_location() = 0;
        libc::nice(NICENESS) == -1 && *libc::__errno_location() != 0
    };
    if failed {
        eprintln!(
            "foxglove: warning: could not lower the bridge's priority: {}",
            std::io::Error::last_os_error()
        );
    }
    let signals =
        module_kit::signals::SignalFd::install(&[libc::SIGINT, libc::SIGTERM, libc::SIGHUP])?;
    let duration = match opts.seconds {
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => return Err(anyhow!("--seconds: must be a positive number, got {s}")),
        None => None,
    };
    let types = Types::stack().map_err(|e| anyhow!(e))?;
    let ctx = Context::new();
    let (subscribed_tx, subscribed_rx) = crossbeam_channel::bounded(1024);
    let server = WebSocketServer::new()
        .name("dualarm")
        .context(&ctx)
        .listener(Arc::new(Subscriptions(subscribed_tx)))
        .bind(opts.host.clone(), opts.port)
        .start_blocking()
        .with_context(|| {
            format!(
                "starting the Foxglove WebSocket server on {}:{}",
                opts.host, opts.port
            )
        })?;
    eprintln!(
        "foxglove: serving ws://{}:{} (connect Foxglove to it); listening on {}",
        opts.host,
        server.port(),
        opts.lcm_url.as_deref().unwrap_or("the default LCM URL")
    );
    let mut topics = Topics::new(&ctx, types)?;
    let store = Arc::new(Mutex::new(Newest::new(opts.stack_id)));
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(1);
    let kernel_drops = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let listener = {
        let (url, stack, store) = (opts.lcm_url.clone(), opts.stack_id, store.clone());
        let drops = kernel_drops.clone();
        std::thread::Builder::new()
            .name("foxglove-lcm".into())
            .spawn(move || listen(url, stack, store, ready_tx, stop_rx, drops))?
    };
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| anyhow!("the LCM listener did not start within 10 s"))??;
    let period = Duration::from_secs_f64(1.0 / opts.rate);
    let started = Instant::now();
    let mut next = started + period;
    let mut report = BridgeReport::default();
    let mut publisher = Publisher {
        generation: None,
        builder: None,
        no_scene: false,
        latest: HashMap::new(),
        history: StatusHistory::default(),
    };
    let mut pollfds = Vec::new();
    while signals.read().is_none() && duration.is_none_or(|d| started.elapsed() < d) {
        module_kit::signals::readable([signals.as_raw_fd()], &mut pollfds);
        module_kit::signals::ppoll(&mut pollfds, next.saturating_duration_since(Instant::now()))?;
        if Instant::now() < next {
            continue;
        }
        next += period;
        if Instant::now() > next {
            next = Instant::now() + period;
        }
        let batch = lock(&store).take();
        for (topic, sink) in subscribed_rx.try_iter() {
            let latest = publisher
                .latest
                .get(&topic)
                .or_else(|| batch.channels.get(&topic));
            if let Some(d) = latest.and_then(|data| types.decode(data).ok()) {
                report.decoded += 1;
                topics.log_stack_to(&topic, &d, None, sink)?;
            }
        }
        publisher.tick(batch, types, &mut topics, &mut report)?;
    }
    drop(stop_tx);
    let _ = listener.join();
    server.stop().wait_blocking();
    report.heard = lock(&store).counts().clone();
    report.kernel_drops = kernel_drops.load(std::sync::atomic::Ordering::Relaxed);
    report.cpu_s = process_cpu_s();
    Ok(report)
}
