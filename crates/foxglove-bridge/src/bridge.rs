//! `dualarm foxglove`: the live bridge. An LCM thread listens on the launch URL and on every
//! `lcm_routes` URL of the launch (learnt from LAUNCH_CONFIG, and `$DUALARM_LCM_ROUTES`'s, as
//! the recorder listens) and
//! hands each message to a bounded queue without waiting: when the publisher falls behind,
//! messages are dropped and counted, the stack is never slowed. The publisher keeps the newest
//! message of every channel of the stack and, `rate` times a second, sends those and the
//! scene to the Foxglove WebSocket server (whose per-client queue drops in turn for a slow
//! viewer).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use dualarm_bus_tools::dynamic::Types;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, SinkId, WebSocketServer};
use lcm::Lcm;
use lcmtypes::dualarm::{ArmStatus, EeState, LaunchConfig, PlannerStatus, ResolutionStatus};
use lcmtypes::{Message, header};
use module_kit::channels;

use crate::scene::{SceneBuilder, SceneModel, run_scenario};
use crate::topics::Topics;

/// Messages between the LCM thread and the publisher (a second of a lockstep run's traffic
/// at most; more is dropped).
pub const QUEUE: usize = 16_384;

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

struct Received {
    channel: String,
    data: Vec<u8>,
}

/// Counts of the bridge, printed when it ends.
#[derive(Debug, Clone, Default)]
pub struct BridgeReport {
    pub received: u64,
    pub dropped: u64,
    pub other_stacks: u64,
    pub undecodable: u64,
    pub published: u64,
    pub scenes: u64,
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

/// Listens until `stop` is dropped or sent to; learns routed URLs from LAUNCH_CONFIG.
fn listen(
    url: Option<String>,
    stack_id: Option<i64>,
    queue: Sender<Received>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    ready: Sender<anyhow::Result<()>>,
    stop: Receiver<()>,
) -> anyhow::Result<()> {
    use std::sync::atomic::Ordering;
    let (urls_tx, urls_rx) = crossbeam_channel::unbounded::<String>();
    let open = |u: Option<&str>| -> anyhow::Result<(Lcm, lcm::Subscription)> {
        let lcm =
            Lcm::new(u).with_context(|| format!("LCM on {}", u.unwrap_or("the default URL")))?;
        let (q, d, urls) = (queue.clone(), dropped.clone(), urls_tx.clone());
        let sub = lcm.subscribe_raw(".*", move |m| {
            if m.channel == channels::LAUNCH_CONFIG
                && let Ok(c) = LaunchConfig::decode(m.data)
                && stack_id.is_none_or(|s| s == c.stack_id)
            {
                for u in routed_urls(&c) {
                    let _ = urls.send(u);
                }
            }
            let r = Received {
                channel: m.channel.to_string(),
                data: m.data.to_vec(),
            };
            if let Err(TrySendError::Full(_)) = q.try_send(r) {
                d.fetch_add(1, Ordering::Relaxed);
            }
        })?;
        sub.set_queue_capacity(0)?;
        Ok((lcm, sub))
    };
    let mut instances = match open(url.as_deref()) {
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
                Ok(i) => instances.push(i),
                Err(e) => {
                    let _ = ready.send(Err(anyhow!("{e:#}")));
                    return Err(e);
                }
            }
        }
    }
    let _ = ready.send(Ok(()));
    let mut pollfds = Vec::new();
    loop {
        match stop.try_recv() {
            Err(crossbeam_channel::TryRecvError::Empty) => {}
            _ => return Ok(()),
        }
        let fds: Vec<i32> = instances.iter().map(|(l, _)| l.fileno()).collect();
        module_kit::signals::readable(fds.iter().copied(), &mut pollfds);
        let _ = module_kit::signals::ppoll(&mut pollfds, Duration::from_millis(50));
        for (l, _) in &instances {
            l.drain()?;
        }
        for u in urls_rx.try_iter() {
            if listening.insert(u.clone()) {
                match open(Some(&u)) {
                    Ok(i) => instances.push(i),
                    Err(e) => eprintln!("foxglove: warning: routed URL {u}: {e:#}"),
                }
            }
        }
    }
}

/// `dualarm foxglove`: runs the bridge and prints its counts (exit 0).
pub fn command(opts: &Options) -> anyhow::Result<i32> {
    let r = run(opts)?;
    eprintln!(
        "foxglove: {} messages heard, {} dropped (publisher behind), {} of other stacks, {} \
         undecodable; {} sent, {} scenes",
        r.received, r.dropped, r.other_stacks, r.undecodable, r.published, r.scenes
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

/// The stack being shown and its scene.
struct Shown {
    stack_id: i64,
    builder: Option<SceneBuilder>,
}

/// Runs the bridge until SIGINT/SIGTERM (or `duration`).
pub fn run(opts: &Options) -> anyhow::Result<BridgeReport> {
    if !(opts.rate.is_finite() && opts.rate > 0.0) {
        return Err(anyhow!(
            "--rate: must be a positive number of Hz, got {}",
            opts.rate
        ));
    }
    // Before any thread (the server's, liblcm's): they inherit the blocked mask.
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
        .listener(std::sync::Arc::new(Subscriptions(subscribed_tx)))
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
    let (queue_tx, queue_rx) = crossbeam_channel::bounded(QUEUE);
    let dropped = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(1);
    let listener = {
        let (url, stack, dropped) = (opts.lcm_url.clone(), opts.stack_id, dropped.clone());
        std::thread::Builder::new()
            .name("foxglove-lcm".into())
            .spawn(move || listen(url, stack, queue_tx, dropped, ready_tx, stop_rx))?
    };
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| anyhow!("the LCM listener did not start within 10 s"))??;
    let period = Duration::from_secs_f64(1.0 / opts.rate);
    let started = Instant::now();
    let mut next = started + period;
    let mut report = BridgeReport::default();
    let mut shown: Option<Shown> = opts.stack_id.map(|stack_id| Shown {
        stack_id,
        builder: None,
    });
    // The newest message of every channel since the last send, and of the stack's run.
    let mut newest: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    let mut latest: HashMap<String, Vec<u8>> = HashMap::new();
    let mut latest_stack = None;
    while signals.read().is_none() && duration.is_none_or(|d| started.elapsed() < d) {
        match queue_rx.recv_timeout(next.saturating_duration_since(Instant::now())) {
            Ok(m) => {
                report.received += 1;
                if let Some(channel) =
                    handle(m, &mut shown, &mut newest, &mut report, opts.stack_id)
                    && let Ok(t) = types.type_of(&newest[&channel])
                {
                    // Advertised now, sent at the next tick: a viewer has time to subscribe.
                    topics.advertise(&channel, t)?;
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if Instant::now() >= next {
            next += period;
            if Instant::now() > next {
                next = Instant::now() + period;
            }
            for (topic, sink) in subscribed_rx.try_iter() {
                if let Some(d) = latest.get(&topic).and_then(|data| types.decode(data).ok()) {
                    topics.log_stack_to(&topic, &d, None, sink)?;
                }
            }
            if shown
                .as_ref()
                .is_none_or(|s| latest_stack != Some(s.stack_id))
            {
                latest.clear();
                latest_stack = shown.as_ref().map(|s| s.stack_id);
            }
            for (channel, data) in std::mem::take(&mut newest) {
                match types.decode(&data) {
                    Ok(d) => {
                        topics.log_stack(&channel, &d, None)?;
                        report.published += 1;
                    }
                    Err(_) => report.undecodable += 1,
                }
                latest.insert(channel, data);
            }
            if let Some(scene) = shown
                .as_ref()
                .and_then(|s| s.builder.as_ref())
                .and_then(SceneBuilder::scene)
            {
                topics.log_scene(&scene, None)?;
                report.scenes += 1;
            }
        }
    }
    drop(stop_tx);
    let _ = listener.join();
    server.stop().wait_blocking();
    report.dropped = dropped.load(std::sync::atomic::Ordering::Relaxed);
    Ok(report)
}

/// One message from the bus: a LAUNCH_CONFIG may start showing a new stack; the shown
/// stack's messages are kept (newest per channel) and feed the scene. Returns the channel of
/// a kept message.
fn handle(
    m: Received,
    shown: &mut Option<Shown>,
    newest: &mut BTreeMap<String, Vec<u8>>,
    report: &mut BridgeReport,
    fixed_stack: Option<i64>,
) -> Option<String> {
    let Some(stack) = header::stack_id(&m.data) else {
        report.undecodable += 1;
        return None;
    };
    if m.channel == channels::LAUNCH_CONFIG
        && fixed_stack.is_none_or(|s| s == stack)
        && let Ok(config) = LaunchConfig::decode(&m.data)
    {
        let new_stack = shown.as_ref().is_none_or(|s| s.stack_id != stack);
        let needs_scene = shown.as_ref().is_none_or(|s| s.builder.is_none());
        if new_stack || needs_scene {
            let builder = run_scenario(&config).map(|s| SceneBuilder::new(SceneModel::new(&s)));
            let builder = match builder {
                Ok(b) => Some(b),
                Err(e) => {
                    eprintln!("foxglove: warning: stack {stack}: no scene: {e:#}");
                    None
                }
            };
            if new_stack {
                newest.clear();
            }
            *shown = Some(Shown {
                stack_id: stack,
                builder,
            });
        }
    }
    let Some(s) = shown.as_mut().filter(|s| s.stack_id == stack) else {
        report.other_stacks += 1;
        return None;
    };
    if let Some(b) = &mut s.builder {
        observe(b, &m.data);
    }
    newest.insert(m.channel.clone(), m.data);
    Some(m.channel)
}
