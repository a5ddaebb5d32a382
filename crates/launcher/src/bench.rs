//! `dualarm bench`: the pipeline benchmarks. Each measurement is a real `dualarm launch` of a
//! launch file in `launch/bench/`; the full stack and a bare relay graph with the same
//! processes, channels and message sizes (`dualarm-relay`, no computation) alternate in the
//! same invocation, and medians are taken over the runs.
//!
//! - Lockstep throughput: ticks per second of sim-arm (or its relay stand-in), from two of its
//!   MODULE_STATUS (counter `seq` and `uptime`, the module's own monotonic clock) `--warmup`
//!   apart from the start and `--seconds` apart from each other.
//! - Real-time latency: sim-arm's round-trip figures (status published → each arm's command
//!   answering it received, module_kit::latency) from its final MODULE_STATUS, over the
//!   whole run of `--latency-seconds`.
//!
//! - Soak (`--soak`, instead of the two): one launch of the real-time stack for that long, in
//!   windows of `--soak-window`: sim-arm keeps its round trips per window too
//!   (`DUALARM_RT_WINDOW`, counters `rt_win_*`), the bench hears each window's figures at
//!   its end and reads every process's VmRSS then; [`crate::soak`] prints the lines and
//!   judges (exit 1 on a lost round trip or more than 1 MiB of RSS growth after the first
//!   window).
//!
//! The bench itself listens only to MODULE_STATUS and LAUNCH_STATUS, and not at all during a
//! measured window (on one URL its socket would be woken by every message of the pipeline;
//! a soak listens only from just before each window's end until its figures arrive); it ends
//! each run with STACK_CONTROL stop (the launcher then exits 4). SIGINT, SIGTERM and SIGHUP
//! (Ctrl-C reaches only the bench: the launcher has a process group of its own) stop the run
//! in progress through the launcher's own SIGTERM, then the bench exits 128 + the signal; if
//! the bench dies, its parent-death signal stops the launcher.
//!
//! - Foxglove (`--with-foxglove`, instead of the relay): lockstep throughput of the stack
//!   alone against beside `dualarm foxglove` (and, `--foxglove-viewer`, beside it with a
//!   viewer: [`Viewer`], a minimal client of the Foxglove WebSocket protocol in a thread of the
//!   bench, subscribed to every channel), in turn on the same transport with the order
//!   rotated per run; medians compared, and the bridge's CPU time over each window (from
//!   /proc). The machine's load average is printed at the start and the end.
//!
//! Transports (`--transport`): everything on `--lcm-url`, or each link of the pipeline on a
//! port of its own ([`per_link_routes`], passed as `DUALARM_LCM_ROUTES`), or both in turn.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use dualarm_config::SecondsRange;
use lcm::{Lcm, Subscription};
use lcmtypes::dualarm::{LaunchStatus, ModuleStatus, ProcessStatus, StackControl};
use module_kit::bus::{ROUTES_ENV, Routes};
use module_kit::latency::{WINDOW_ENV, WindowFigures};
use module_kit::wall_utime;
use module_kit::{channels, signals::signal_name};

use crate::launch::signals::SignalFd;
use crate::soak::{self, Verdict};
use crate::status::{self, Heard};

/// `--seconds`: a throughput window fits the time limit of launch/bench/*-lockstep.ron
/// (`Duration(600.0)`) with the warm-up and the start.
pub const SECONDS_RANGE: SecondsRange = SecondsRange::positive(500.0);
/// `--warmup`.
pub const WARMUP_RANGE: SecondsRange = SecondsRange::non_negative(60.0);
/// `--latency-seconds`: within the time limit of launch/bench/*-realtime.ron
/// (`Duration(3600.0)`).
pub const LATENCY_SECONDS_RANGE: SecondsRange = SecondsRange::positive(3500.0);

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub runs: usize,
    /// s of the throughput window per run.
    pub seconds: f64,
    /// s per real-time latency run.
    pub latency_seconds: f64,
    /// s from every process Running to the start of a throughput window.
    pub warmup: f64,
    pub throughput: bool,
    pub latency: bool,
    pub launch_dir: PathBuf,
    pub lcm_url: String,
    /// Transports to measure each graph on: `false` one URL for everything, `true` the
    /// per-link routes of [`per_link_routes`].
    pub transports: Vec<bool>,
    /// Per-run logs of the launcher and the processes.
    pub log_dir: PathBuf,
    /// A soak instead of the benchmarks (on the first of `transports`).
    pub soak: Option<SoakOptions>,
    /// Throughput of the stack alone against the stack beside `dualarm foxglove`, alternating
    /// (instead of stack against relay).
    pub with_foxglove: bool,
    /// `with_foxglove`, and also beside the bridge with a viewer subscribed to every channel.
    pub foxglove_viewer: bool,
    /// `with_foxglove` in one stack run per transport, the cases taking turns in its windows
    /// (neighbouring windows share the machine's state: steadier on a shared VM).
    pub foxglove_interleave: bool,
}

/// `--soak`, `--soak-window`.
#[derive(Debug, Clone, Copy)]
pub struct SoakOptions {
    pub length: Duration,
    pub window: Duration,
}

/// The process whose statuses are measured (sim-arm, or its stand-in of the same name).
const DRIVER: &str = "sim-arm";

/// What one run measured.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Measured {
    pub ticks_per_s: f64,
    pub samples: i64,
    pub p50_us: i64,
    pub p99_us: i64,
    pub p999_us: i64,
    pub max_us: i64,
    pub lost: i64,
    /// Per process of the graph: its busy time per wake-up (MODULE_STATUS `busy_p50_ns`,
    /// `busy_p99_ns`), from its last status.
    pub busy: Vec<Busy>,
    /// s of the throughput window (sim-arm's uptime between the two statuses).
    pub window_s: f64,
    /// CPU time (user + system, every thread) of a process beside the run over about the
    /// throughput window, s (`--with-foxglove`: the bridge's).
    pub beside_cpu_s: Option<f64>,
    /// CPU time of the pipeline's processes over the same window, s (`--with-foxglove`):
    /// with the ticks of the window, the stack's CPU per tick, which a VM's stolen time
    /// hardly moves (ticks/s it does).
    pub stack_cpu_s: Option<f64>,
}

/// One process's own time per wake-up (module_kit measures it).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Busy {
    pub name: String,
    pub p50_ns: i64,
    pub p99_ns: i64,
}

/// The pipeline's processes in the order a status travels.
const PIPELINE: [&str; 4] = ["kinematics", "planner", "joint-resolution", DRIVER];

fn busy_of(modules: &BTreeMap<String, ModuleStatus>) -> Vec<Busy> {
    PIPELINE
        .iter()
        .filter_map(|name| {
            let s = modules.get(*name)?;
            Some(Busy {
                name: name.to_string(),
                p50_ns: counter(s, "busy_p50_ns")?,
                p99_ns: counter(s, "busy_p99_ns")?,
            })
        })
        .collect()
}

/// "kinematics 12.3/40.1, planner …" (µs, p50/p99).
fn busy_line(busy: &[Busy]) -> String {
    busy.iter()
        .map(|b| {
            format!(
                "{} {:.1}/{:.1}",
                b.name,
                b.p50_ns as f64 / 1e3,
                b.p99_ns as f64 / 1e3
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Per process, the median over runs of its busy p50 and p99.
fn median_busy(runs: &[Measured]) -> Vec<Busy> {
    PIPELINE
        .iter()
        .filter_map(|name| {
            let of = |f: fn(&Busy) -> i64| {
                let mut v: Vec<f64> = runs
                    .iter()
                    .filter_map(|m| m.busy.iter().find(|b| b.name == *name).map(|b| f(b) as f64))
                    .collect();
                (!v.is_empty()).then(|| median(&mut v) as i64)
            };
            Some(Busy {
                name: name.to_string(),
                p50_ns: of(|b| b.p50_ns)?,
                p99_ns: of(|b| b.p99_ns)?,
            })
        })
        .collect()
}

/// Sum of the processes' busy p50, µs: their own share of a round trip's median.
fn busy_sum_us(busy: &[Busy]) -> f64 {
    busy.iter().map(|b| b.p50_ns as f64 / 1e3).sum()
}

fn counter(s: &ModuleStatus, name: &str) -> Option<i64> {
    s.counter_name
        .iter()
        .position(|n| n == name)
        .map(|i| s.counter_value[i])
}

/// Ticks per second between two statuses of the driver (its `seq` counter over its uptime).
pub fn ticks_per_second(a: &ModuleStatus, b: &ModuleStatus) -> Option<f64> {
    let (sa, sb) = (counter(a, "seq")?, counter(b, "seq")?);
    let dt = b.uptime - a.uptime;
    (dt > 0.0 && sb >= sa).then(|| (sb - sa) as f64 / dt)
}

fn round_trips(s: &ModuleStatus, m: &mut Measured) -> anyhow::Result<()> {
    let get = |name: &str| {
        counter(s, name).with_context(|| format!("{DRIVER}'s MODULE_STATUS has no counter {name}"))
    };
    m.samples = get("rt_samples")?;
    m.p50_us = get("rt_p50_us")?;
    m.p99_us = get("rt_p99_us")?;
    m.p999_us = get("rt_p999_us")?;
    m.max_us = get("rt_max_us")?;
    m.lost = get("rt_lost")?;
    Ok(())
}

/// The bench got SIGINT, SIGTERM or SIGHUP.
#[derive(Debug)]
struct Interrupted(i32);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by {}", signal_name(self.0))
    }
}

impl std::error::Error for Interrupted {}

/// How long a launcher told to stop (SIGTERM) gets before its process group is killed: the
/// four processes' `stop_timeout` (5 s) one after the other, and some.
const LAUNCHER_STOP: Duration = Duration::from_secs(30);

/// The launcher child. Dropped while it runs (an error, an interruption), it is stopped
/// like an operator's Ctrl-C would stop it (SIGTERM: it stops its processes in order), then
/// killed with its process group if it has not exited within [`LAUNCHER_STOP`].
struct Launcher<'a> {
    child: Child,
    signals: &'a SignalFd,
}

impl Launcher<'_> {
    /// Fails if the bench got a stop signal ([`Interrupted`]) or the launcher exited.
    fn check(&mut self, what: &str) -> anyhow::Result<()> {
        if let Some(sig) = self.signals.stop_signal() {
            return Err(Interrupted(sig).into());
        }
        if let Some(status) = self.child.try_wait()? {
            bail!("the launcher exited ({status}) {what}");
        }
        Ok(())
    }
}

impl Drop for Launcher<'_> {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_some() {
            return;
        }
        let pid = self.child.id() as i32;
        // SAFETY: signalling the launcher this bench started (not yet reaped: same pid).
        unsafe { libc::kill(pid, libc::SIGTERM) };
        let end = Instant::now() + LAUNCHER_STOP;
        while Instant::now() < end {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // SAFETY: signalling the process group this bench created.
        unsafe { libc::kill(-pid, libc::SIGKILL) };
        let _ = self.child.wait();
    }
}

/// sim-arm's statuses with the time the bench received them.
type DriverStatuses = Vec<(Instant, ModuleStatus)>;

struct Bus {
    lcm: Lcm,
    /// LAUNCH_STATUS and every process's latest MODULE_STATUS (as `dualarm status` hears them).
    heard: Rc<RefCell<Heard>>,
    driver: Rc<RefCell<DriverStatuses>>,
    _subs: Vec<Subscription>,
}

impl Bus {
    fn new(url: &str) -> anyhow::Result<Bus> {
        let lcm = Lcm::new(Some(url)).with_context(|| format!("LCM on {url}"))?;
        let (heard, mut subs) = status::listen(&lcm)?;
        let driver = Rc::new(RefCell::new(Vec::new()));
        let d = driver.clone();
        subs.push(
            lcm.subscribe(channels::MODULE_STATUS, move |_: &str, s: ModuleStatus| {
                if s.name == DRIVER {
                    d.borrow_mut().push((Instant::now(), s))
                }
            })?,
        );
        Ok(Bus {
            lcm,
            heard,
            driver,
            _subs: subs,
        })
    }

    /// Dispatches until `done` or `deadline`; fails if the launcher exits first or the
    /// bench is interrupted.
    fn until(
        &self,
        launcher: &mut Launcher,
        deadline: Instant,
        what: &str,
        done: impl Fn(&Heard, &[(Instant, ModuleStatus)]) -> bool,
    ) -> anyhow::Result<()> {
        while !self.done(&done) {
            if Instant::now() >= deadline {
                bail!("timed out waiting for {what}");
            }
            launcher.check(&format!("while waiting for {what}"))?;
            self.lcm.handle_timeout(Duration::from_millis(20))?;
        }
        Ok(())
    }

    fn done(&self, done: impl Fn(&Heard, &[(Instant, ModuleStatus)]) -> bool) -> bool {
        done(&self.heard.borrow(), &self.driver.borrow())
    }
}

/// Waits `d` without listening; fails if the launcher exits or the bench is interrupted
/// meanwhile.
fn pause(launcher: &mut Launcher, d: Duration) -> anyhow::Result<()> {
    pause_until(launcher, Instant::now() + d)
}

fn pause_until(launcher: &mut Launcher, end: Instant) -> anyhow::Result<()> {
    loop {
        launcher.check("during the measurement")?;
        let now = Instant::now();
        if now >= end {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(100).min(end - now));
    }
}

fn all_running(h: &Heard) -> bool {
    h.launch.as_ref().is_some_and(|l| {
        l.state == LaunchStatus::STATE_RUNNING
            && l.processes
                .iter()
                .all(|p| p.state == ProcessStatus::STATE_RUNNING)
    })
}

/// Each link of the pipeline on a port of its own next to `url`'s: the arm statuses
/// (sim-arm → kinematics), EE_STATE and EE_VELOCITY_COMMAND (→ planner, joint-resolution: one
/// URL, because joint-resolution pairs them by seq and two URLs do not keep their order), the
/// arm commands (→ sim-arm), and the planner's and resolution's statuses (→ the launcher).
/// MODULE_STATUS and STACK_CONTROL stay on `url`.
pub fn per_link_routes(url: &str) -> anyhow::Result<Routes> {
    let rest = url
        .strip_prefix("udpm://")
        .with_context(|| format!("per-link routes need a udpm:// URL, not {url}"))?;
    let (address, query) = rest.split_once('?').unwrap_or((rest, ""));
    let (group, port) = address
        .rsplit_once(':')
        .with_context(|| format!("{url}: no port"))?;
    let port: u16 = port.parse().with_context(|| format!("{url}: port"))?;
    let link = |k: u16| -> anyhow::Result<String> {
        let p = port
            .checked_add(k)
            .with_context(|| format!("{url}: port {port} + {k}"))?;
        Ok(if query.is_empty() {
            format!("udpm://{group}:{p}")
        } else {
            format!("udpm://{group}:{p}?{query}")
        })
    };
    let mut pairs = Vec::new();
    for (k, chans) in [
        (1, ["LEFT_ARM_STATUS", "RIGHT_ARM_STATUS"].as_slice()),
        (2, &["EE_STATE", "EE_VELOCITY_COMMAND"]),
        (3, &["LEFT_ARM_COMMAND", "RIGHT_ARM_COMMAND"]),
        (4, &["PLANNER_STATUS", "RESOLUTION_STATUS"]),
    ] {
        for c in chans {
            pairs.push((c.to_string(), link(k)?));
        }
    }
    Routes::new(pairs).map_err(|e| anyhow::anyhow!(e))
}

/// The per-link routes for `command` when `routed`, else none (not even inherited ones).
fn set_routes(command: &mut Command, url: &str, routed: bool) -> anyhow::Result<()> {
    if routed {
        command.env(ROUTES_ENV, per_link_routes(url)?.to_env());
    } else {
        command.env_remove(ROUTES_ENV);
    }
    Ok(())
}

fn transport_name(routed: bool) -> &'static str {
    if routed { "per-link" } else { "one URL" }
}

/// Starts `dualarm launch file` (its output into the log folder, `env` added to its
/// environment) and waits until every process runs. Returns the bus still listening.
fn start<'a>(
    opts: &BenchOptions,
    signals: &'a SignalFd,
    file: &Path,
    routed: bool,
    env: &[(&str, String)],
) -> anyhow::Result<(Bus, Launcher<'a>, PathBuf)> {
    // A signal that came between two runs: start no other.
    if let Some(sig) = signals.stop_signal() {
        return Err(Interrupted(sig).into());
    }
    let bus = Bus::new(&opts.lcm_url)?;
    let exe = std::env::current_exe().context("locating the dualarm binary")?;
    std::fs::create_dir_all(&opts.log_dir)
        .with_context(|| format!("creating {}", opts.log_dir.display()))?;
    let output = opts.log_dir.join(format!(
        "bench-{}.out",
        file.file_stem().unwrap_or_default().to_string_lossy()
    ));
    let out =
        std::fs::File::create(&output).with_context(|| format!("creating {}", output.display()))?;
    let mut command = Command::new(exe);
    command
        .arg("launch")
        .arg(file)
        .args(["--lcm-url", &opts.lcm_url, "--quiet", "--log-dir"])
        .arg(&opts.log_dir)
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out);
    set_routes(&mut command, &opts.lcm_url, routed)?;
    command.env_remove(WINDOW_ENV);
    for (k, v) in env {
        command.env(k, v);
    }
    // SAFETY: getpid() has no preconditions; taken before the fork.
    let bench = unsafe { libc::getpid() };
    // SAFETY: the closure runs between fork and exec and makes only async-signal-safe calls
    // (prctl, getppid).
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut command, move || {
            // The bench dies (even by SIGKILL): the launcher stops the stack.
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != bench {
                return Err(std::io::Error::other("the bench exited during spawn"));
            }
            Ok(())
        });
    }
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    let mut launcher = Launcher {
        child: command
            .spawn()
            .with_context(|| format!("starting dualarm launch {}", file.display()))?,
        signals,
    };
    let start_deadline = Instant::now() + Duration::from_secs(60);
    bus.until(
        &mut launcher,
        start_deadline,
        "every process Running",
        |h, _| all_running(h),
    )?;
    Ok((bus, launcher, output))
}

/// What a run's end heard: sim-arm's final status and every process's busy times.
struct Finished {
    driver: ModuleStatus,
    busy: Vec<Busy>,
}

/// Ends a run with STACK_CONTROL stop and waits for sim-arm's final status and the
/// launcher's exit 4 (the operator stop).
fn finish(
    bus: Bus,
    launcher: &mut Launcher,
    file: &Path,
    output: &Path,
) -> anyhow::Result<Finished> {
    let stop = StackControl {
        utime: wall_utime(),
        stack_id: lcmtypes::header::EVERY_STACK,
        command_id: module_kit::identity::random_id(),
        command: StackControl::COMMAND_STOP,
        target: String::new(),
        reason: "bench run done".into(),
        sender: format!("dualarm bench (pid {})", std::process::id()),
    };
    for _ in 0..3 {
        bus.lcm.publish(channels::STACK_CONTROL, &stop)?;
        bus.lcm.handle_timeout(Duration::from_millis(50))?;
    }
    let stop_deadline = Instant::now() + Duration::from_secs(30);
    let stopped = |_: &Heard, d: &[(Instant, ModuleStatus)]| {
        d.last()
            .is_some_and(|(_, s)| s.state == ModuleStatus::STATE_STOPPED)
    };
    bus.until(launcher, stop_deadline, "sim-arm's final status", stopped)
        .or_else(|e| {
            // It may have been heard just before the launcher exited.
            if bus.done(stopped) { Ok(()) } else { Err(e) }
        })?;
    let driver = bus
        .driver
        .borrow()
        .last()
        .map(|(_, s)| s.clone())
        .context("no status of sim-arm")?;
    while Instant::now() < stop_deadline {
        if let Some(status) = launcher.child.try_wait()? {
            // The processes' last statuses (Stopped) came before the launcher's exit.
            bus.lcm.handle_timeout(Duration::from_millis(20))?;
            if status.code() != Some(crate::exit_codes::OPERATOR_STOP) {
                bail!(
                    "dualarm launch {} ended with {status}, not the operator stop (see {})",
                    file.display(),
                    output.display()
                );
            }
            return Ok(Finished {
                driver,
                busy: busy_of(&bus.heard.borrow().modules),
            });
        }
        bus.lcm.handle_timeout(Duration::from_millis(20))?;
    }
    bail!("dualarm launch {} did not stop", file.display())
}

/// `value` s as a duration (the command line checked its range; this keeps a wrong value
/// of a library caller from panicking).
fn seconds(flag: &str, value: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(value).with_context(|| format!("{flag} {value}"))
}

/// One launch of `file`: throughput over a window, or the round trips of the whole run.
fn measure(
    opts: &BenchOptions,
    signals: &SignalFd,
    file: &Path,
    latency: bool,
    routed: bool,
) -> anyhow::Result<Measured> {
    measure_beside(opts, signals, file, latency, routed, None)
}

/// [`measure`], and the CPU time the process `beside` (not the run's) spent in the
/// throughput window ([`Measured::beside_cpu_s`]).
fn measure_beside(
    opts: &BenchOptions,
    signals: &SignalFd,
    file: &Path,
    latency: bool,
    routed: bool,
    beside: Option<u32>,
) -> anyhow::Result<Measured> {
    let (bus, mut launcher, output) = start(opts, signals, file, routed, &[])?;
    let mut m = Measured::default();
    // The bench does not listen while it measures: on one URL its socket would wake it for
    // every message of the pipeline, one more process than the run has.
    let bus = if latency {
        drop(bus);
        pause(
            &mut launcher,
            seconds("--latency-seconds", opts.latency_seconds)?,
        )?;
        Bus::new(&opts.lcm_url)?
    } else {
        let (window, bus) = throughput_window(opts, &mut launcher, bus, beside)?;
        m = window;
        bus
    };
    let end = finish(bus, &mut launcher, file, &output)?;
    if latency {
        round_trips(&end.driver, &mut m)?;
        // Statuses per second of the whole run (seq over uptime).
        m.ticks_per_s =
            counter(&end.driver, "seq").map_or(0.0, |seq| seq as f64 / end.driver.uptime.max(1e-9));
    }
    m.busy = end.busy;
    Ok(m)
}

/// The throughput window of a running stack: from sim-arm's first status after the warm-up
/// to its first after `--seconds` more (the bench not listening between), with the CPU time
/// of the pipeline's processes and of `beside` over it. Returns the bus listening again.
fn throughput_window(
    opts: &BenchOptions,
    launcher: &mut Launcher,
    bus: Bus,
    beside: Option<u32>,
) -> anyhow::Result<(Measured, Bus)> {
    let mut m = Measured::default();
    let from = Instant::now() + seconds("--warmup", opts.warmup)?;
    bus.until(
        launcher,
        from + Duration::from_secs(30),
        "a status after the warm-up",
        |_, d| d.last().is_some_and(|(at, _)| *at >= from),
    )?;
    let first = bus.driver.borrow().last().map(|d| d.1.clone());
    let cpu_before = beside.map(process_cpu_s);
    let pipeline: Option<Vec<u32>> = {
        let heard = bus.heard.borrow();
        PIPELINE
            .iter()
            .map(|n| heard.modules.get(*n).map(|s| s.pid as u32))
            .collect()
    };
    let cpu_of = |pids: &[u32]| -> Option<f64> { pids.iter().map(|&p| process_cpu_s(p)).sum() };
    let stack_before = pipeline.as_deref().and_then(cpu_of);
    drop(bus);
    pause(launcher, seconds("--seconds", opts.seconds)?)?;
    let bus = Bus::new(&opts.lcm_url)?;
    bus.until(
        launcher,
        Instant::now() + Duration::from_secs(30),
        "a status after the window",
        |_, d| !d.is_empty(),
    )?;
    let last = bus.driver.borrow().last().map(|d| d.1.clone());
    if let (Some(pid), Some(Some(before))) = (beside, cpu_before) {
        m.beside_cpu_s = process_cpu_s(pid).map(|after| after - before);
    }
    if let (Some(pids), Some(before)) = (&pipeline, stack_before) {
        m.stack_cpu_s = cpu_of(pids).map(|after| after - before);
    }
    m.window_s = first
        .as_ref()
        .zip(last.as_ref())
        .map_or(0.0, |(a, b)| b.uptime - a.uptime);
    m.ticks_per_s = first
        .zip(last)
        .and_then(|(a, b)| ticks_per_second(&a, &b))
        .with_context(|| format!("{DRIVER}'s MODULE_STATUS has no counter seq"))?;
    Ok((m, bus))
}

pub fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

fn launch_file(opts: &BenchOptions, name: &str) -> anyhow::Result<PathBuf> {
    let path = opts.launch_dir.join(name);
    if !path.is_file() {
        bail!(
            "{} not found (run from the repository root or pass --launch-dir)",
            path.display()
        );
    }
    Ok(path)
}

fn med(runs: &[Measured], f: impl Fn(&Measured) -> f64) -> f64 {
    let mut v: Vec<f64> = runs.iter().map(f).collect();
    median(&mut v)
}

fn throughput(opts: &BenchOptions, signals: &SignalFd) -> anyhow::Result<()> {
    let stack_file = launch_file(opts, "stack-lockstep.ron")?;
    let relay_file = launch_file(opts, "relay-lockstep.ron")?;
    println!(
        "lockstep throughput: sim-arm -> kinematics -> planner -> joint-resolution -> sim-arm, \
         thesis-sim (2 x 7 joints); {} runs of {} s after {} s of warm-up",
        opts.runs, opts.seconds, opts.warmup
    );
    if opts.with_foxglove {
        return throughput_with_foxglove(opts, signals, &stack_file);
    }
    println!("  run  transport   stack ticks/s   relay ticks/s   stack/relay");
    let n = opts.transports.len();
    let (mut stack, mut relay) = (vec![Vec::new(); n], vec![Vec::new(); n]);
    for run in 1..=opts.runs {
        for (k, &routed) in opts.transports.iter().enumerate() {
            let s = measure(opts, signals, &stack_file, false, routed)?;
            let r = measure(opts, signals, &relay_file, false, routed)?;
            println!(
                "  {run:>3}  {:<9}   {:>13.0}   {:>13.0}   {:>11.3}",
                transport_name(routed),
                s.ticks_per_s,
                r.ticks_per_s,
                s.ticks_per_s / r.ticks_per_s
            );
            for (graph, m) in [("stack", &s), ("relay", &r)] {
                if !m.busy.is_empty() {
                    println!(
                        "       {graph} busy per wake-up p50/p99 µs: {}",
                        busy_line(&m.busy)
                    );
                }
            }
            stack[k].push(s);
            relay[k].push(r);
        }
    }
    let mut stack_medians = Vec::new();
    for (k, &routed) in opts.transports.iter().enumerate() {
        let (ms, mr) = (
            med(&stack[k], |m| m.ticks_per_s),
            med(&relay[k], |m| m.ticks_per_s),
        );
        let mut ratios: Vec<f64> = stack[k]
            .iter()
            .zip(&relay[k])
            .map(|(s, r)| s.ticks_per_s / r.ticks_per_s)
            .collect();
        println!(
            "  med  {:<9}   {ms:>13.0}   {mr:>13.0}   {:>11.3}   (median of the per-run ratios {:.3}; goal >= 0.8)",
            transport_name(routed),
            ms / mr,
            median(&mut ratios)
        );
        stack_medians.push(ms);
    }
    if n == 2 {
        println!(
            "  stack {} / {}: {:.3}",
            transport_name(opts.transports[1]),
            transport_name(opts.transports[0]),
            stack_medians[1] / stack_medians[0]
        );
    }
    Ok(())
}

/// CPU time (user + system) of process `pid` so far, every thread, s (`None`: gone).
fn process_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the command name (in parentheses, may hold spaces): state is field 3, utime 14,
    // stime 15.
    let fields: Vec<&str> = stat
        .get(stat.rfind(')')? + 1..)?
        .split_whitespace()
        .collect();
    let ticks = |k: usize| fields.get(k - 3)?.parse::<f64>().ok();
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some((ticks(14)? + ticks(15)?) / hz)
}

/// `dualarm foxglove` beside a run: stopped (SIGTERM, then waited for) when dropped.
struct Bridge {
    child: Child,
    port: u16,
    output: PathBuf,
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_some() {
            return;
        }
        // SAFETY: signalling the child this bench started (and has not reaped yet).
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let _ = self.child.wait();
    }
}

impl Bridge {
    /// Stops the bridge and returns its last line (its counts), if it printed one.
    fn stop(mut self) -> Option<String> {
        // SAFETY: signalling the child this bench started (and has not reaped yet).
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let _ = self.child.wait();
        let text = std::fs::read_to_string(&self.output).ok()?;
        text.lines()
            .rev()
            .find(|l| l.starts_with("foxglove: ") && l.contains("messages heard"))
            .map(str::to_string)
    }
}

/// The port in the bridge's "serving ws://HOST:PORT" line.
fn served_port(output: &str) -> Option<u16> {
    let rest = &output[output.find("serving ws://")? + "serving ws://".len()..];
    let address = rest.split_whitespace().next()?;
    address.rsplit_once(':')?.1.parse().ok()
}

fn start_bridge(opts: &BenchOptions, routed: bool) -> anyhow::Result<Bridge> {
    let exe = std::env::current_exe().context("locating the dualarm binary")?;
    let output = opts.log_dir.join("bench-foxglove.out");
    let out =
        std::fs::File::create(&output).with_context(|| format!("creating {}", output.display()))?;
    let mut command = Command::new(exe);
    command
        .args([
            "foxglove",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--lcm-url",
        ])
        .arg(&opts.lcm_url)
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out);
    set_routes(&mut command, &opts.lcm_url, routed)?;
    let mut bridge = Bridge {
        child: command.spawn().context("starting dualarm foxglove")?,
        port: 0,
        output,
    };
    // Serving (and listening) before the launch publishes its LAUNCH_CONFIG.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let text = std::fs::read_to_string(&bridge.output).unwrap_or_default();
        if let Some(port) = served_port(&text) {
            bridge.port = port;
            return Ok(bridge);
        }
        if let Some(status) = bridge.child.try_wait()? {
            bail!(
                "dualarm foxglove exited ({status}) before serving (see {})",
                bridge.output.display()
            );
        }
        if Instant::now() >= deadline {
            bail!(
                "dualarm foxglove did not serve within 20 s (see {})",
                bridge.output.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A WebSocket frame of the server (RFC 6455: server frames are not masked).
#[derive(Debug, PartialEq)]
struct Frame<'a> {
    fin: bool,
    opcode: u8,
    payload: &'a [u8],
}

/// The first complete frame in `buf` and the bytes it takes (`None`: incomplete).
fn parse_frame(buf: &[u8]) -> Option<(Frame<'_>, usize)> {
    let (&b0, &b1) = (buf.first()?, buf.get(1)?);
    let masked = b1 & 0x80 != 0;
    let (len, mut at) = match b1 & 0x7f {
        126 => (
            u16::from_be_bytes(buf.get(2..4)?.try_into().ok()?) as u64,
            4,
        ),
        127 => (u64::from_be_bytes(buf.get(2..10)?.try_into().ok()?), 10),
        n => (n as u64, 2),
    };
    let mask: Option<[u8; 4]> = if masked {
        let m = buf.get(at..at + 4)?.try_into().ok()?;
        at += 4;
        Some(m)
    } else {
        None
    };
    // A masked server frame is a protocol error; its payload is not needed here (counted
    // only), so it is taken as it is.
    let _ = mask;
    let end = at.checked_add(usize::try_from(len).ok()?)?;
    let payload = buf.get(at..end)?;
    Some((
        Frame {
            fin: b0 & 0x80 != 0,
            opcode: b0 & 0x0f,
            payload,
        },
        end,
    ))
}

/// A client frame (RFC 6455: masked), final.
fn client_frame(opcode: u8, payload: &[u8], mask: [u8; 4]) -> Vec<u8> {
    let mut f = vec![0x80 | opcode];
    match payload.len() {
        n if n < 126 => f.push(0x80 | n as u8),
        n if n <= u16::MAX as usize => {
            f.push(0x80 | 126);
            f.extend_from_slice(&(n as u16).to_be_bytes());
        }
        n => {
            f.push(0x80 | 127);
            f.extend_from_slice(&(n as u64).to_be_bytes());
        }
    }
    f.extend_from_slice(&mask);
    f.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
    f
}

/// The channel ids of a Foxglove `advertise` message (each channel object's `"id":N`; a
/// schema's own text is a JSON string, its quotes escaped, so it holds no `"id":`).
fn advertised_ids(text: &str) -> Vec<u64> {
    if !text.contains("\"op\":\"advertise\"") {
        return Vec::new();
    }
    text.match_indices("\"id\":")
        .filter_map(|(at, key)| {
            let digits: String = text[at + key.len()..]
                .chars()
                .skip_while(|c| c.is_whitespace())
                .take_while(char::is_ascii_digit)
                .collect();
            digits.parse().ok()
        })
        .collect()
}

/// What the viewer received.
#[derive(Debug, Clone, Default)]
struct ViewerStats {
    channels: usize,
    messages: u64,
    bytes: u64,
    /// CPU time of the viewer's thread, s, and how long it was connected.
    cpu_s: f64,
    connected_s: f64,
}

/// A minimal Foxglove WebSocket viewer (`foxglove.websocket.v1`, as the Foxglove app speaks
/// it): subscribes to every channel advertised and reads every message until stopped, in a
/// thread of the bench.
struct Viewer {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<anyhow::Result<ViewerStats>>,
}

/// Subscriptions wait this long after an advertisement: the SDK's server drops a subscription
/// that comes back faster than it records the channel as advertised (see
/// tests/foxglove-client/check.mjs).
const SUBSCRIBE_DELAY: Duration = Duration::from_millis(100);

fn thread_cpu_s() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 / 1e9
}

impl Viewer {
    fn connect(port: u16) -> anyhow::Result<Viewer> {
        use std::io::{Read, Write};
        let mut stream = std::net::TcpStream::connect(("127.0.0.1", port))
            .with_context(|| format!("connecting the viewer to ws://127.0.0.1:{port}"))?;
        stream.set_read_timeout(Some(Duration::from_secs(10)))?;
        write!(
            stream,
            "GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n\
             Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\
             Sec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1\r\n\r\n"
        )?;
        let mut head = Vec::new();
        let mut byte = [0u8];
        while !head.ends_with(b"\r\n\r\n") {
            stream
                .read_exact(&mut byte)
                .context("the bridge's WebSocket handshake")?;
            head.push(byte[0]);
        }
        let head = String::from_utf8_lossy(&head);
        if !head.starts_with("HTTP/1.1 101") {
            bail!("the bridge refused the viewer: {}", head.trim());
        }
        stream.set_read_timeout(Some(Duration::from_millis(20)))?;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::Builder::new()
            .name("bench-viewer".into())
            .spawn(move || -> anyhow::Result<ViewerStats> {
                let started = Instant::now();
                let mask = module_kit::identity::random_id().to_be_bytes()[..4]
                    .try_into()
                    .unwrap_or([1, 2, 3, 4]);
                let mut stats = ViewerStats::default();
                let mut buf: Vec<u8> = Vec::new();
                let mut chunk = vec![0u8; 1 << 16];
                let mut pending: Vec<(Instant, u64)> = Vec::new();
                while !stopped.load(std::sync::atomic::Ordering::Relaxed) {
                    match stream.read(&mut chunk) {
                        Ok(0) => break,
                        Ok(n) => buf.extend_from_slice(&chunk[..n]),
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) => {}
                        Err(e) => return Err(e.into()),
                    }
                    let mut used = 0;
                    while let Some((frame, n)) = parse_frame(&buf[used..]) {
                        used += n;
                        match frame.opcode {
                            // Text: the protocol's JSON (advertisements).
                            0x1 => {
                                let text = String::from_utf8_lossy(frame.payload);
                                let due = Instant::now() + SUBSCRIBE_DELAY;
                                pending
                                    .extend(advertised_ids(&text).into_iter().map(|id| (due, id)));
                            }
                            // Binary: a message (opcode 1 of the protocol) and the rest.
                            0x2 | 0x0 => {
                                stats.messages += u64::from(frame.payload.first() == Some(&1));
                                stats.bytes += frame.payload.len() as u64;
                            }
                            0x8 => return Ok(stats),
                            0x9 => stream.write_all(&client_frame(0xA, frame.payload, mask))?,
                            _ => {}
                        }
                    }
                    buf.drain(..used);
                    let now = Instant::now();
                    let due: Vec<u64> = pending
                        .iter()
                        .filter(|(at, _)| *at <= now)
                        .map(|(_, id)| *id)
                        .collect();
                    if !due.is_empty() {
                        pending.retain(|(at, _)| *at > now);
                        let subscriptions: Vec<String> = due
                            .iter()
                            .map(|id| format!("{{\"id\":{id},\"channelId\":{id}}}"))
                            .collect();
                        let text = format!(
                            "{{\"op\":\"subscribe\",\"subscriptions\":[{}]}}",
                            subscriptions.join(",")
                        );
                        stream.write_all(&client_frame(0x1, text.as_bytes(), mask))?;
                        stats.channels += due.len();
                    }
                }
                stats.cpu_s = thread_cpu_s();
                stats.connected_s = started.elapsed().as_secs_f64();
                Ok(stats)
            })?;
        Ok(Viewer { stop, thread })
    }

    fn stop(self) -> anyhow::Result<ViewerStats> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread
            .join()
            .map_err(|_| anyhow::anyhow!("the viewer thread panicked"))?
    }
}

/// What runs beside the stack in a `--with-foxglove` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Beside {
    Nothing,
    Bridge,
    /// The bridge with [`Viewer`] connected.
    Viewed,
}

impl Beside {
    fn name(self) -> &'static str {
        match self {
            Beside::Nothing => "alone",
            Beside::Bridge => "bridge",
            Beside::Viewed => "bridge+viewer",
        }
    }
}

/// The variants of run `run` (from 1): each in turn, the order rotated by one per run so
/// that none always runs first (a drift of the machine's load falls on each alike).
fn rotation<T: Copy>(variants: &[T], run: usize) -> Vec<T> {
    let k = (run.saturating_sub(1)) % variants.len().max(1);
    variants[k..]
        .iter()
        .chain(&variants[..k])
        .copied()
        .collect()
}

/// The machine's load averages (1, 5, 15 min) and CPU count, for the report.
fn machine_line() -> String {
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load: Vec<&str> = load.split_whitespace().take(3).collect();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpus} CPUs, load average {}", load.join(" "))
}

/// What one stack run of `--interleave` may take, s: the bench stack ends itself at 600 s
/// (launch/bench/stack-lockstep.ron), less a margin for its start and stop.
pub const INTERLEAVED_RUN_S: f64 = 540.0;

/// `--interleave`: every window of a transport must fit in one run of the bench stack
/// (the command line exits 2 with this text).
pub fn check_interleave(opts: &BenchOptions) -> Result<(), String> {
    if !(opts.with_foxglove && opts.foxglove_interleave) {
        return Ok(());
    }
    let cases = if opts.foxglove_viewer { 3 } else { 2 };
    let needed = opts.runs as f64 * f64::from(cases) * (opts.seconds + opts.warmup + 3.0);
    if needed > INTERLEAVED_RUN_S {
        return Err(format!(
            "--interleave: {} runs x {cases} cases x (--seconds {} + --warmup {} + about 3 s to \
             start and stop the bridge) = {needed:.0} s, more than the {INTERLEAVED_RUN_S:.0} s \
             one stack run may take: fewer --runs or a shorter --seconds",
            opts.runs, opts.seconds, opts.warmup
        ));
    }
    Ok(())
}

/// One window of `--with-foxglove --interleave` inside a running stack: the bridge (and its
/// viewer) started for it, or none, and stopped after it.
fn measure_in_run(
    opts: &BenchOptions,
    launcher: &mut Launcher,
    routed: bool,
    beside: Beside,
) -> anyhow::Result<(Measured, Option<String>, Option<ViewerStats>)> {
    let bridge = match beside {
        Beside::Nothing => None,
        _ => Some(start_bridge(opts, routed)?),
    };
    let viewer = match (&bridge, beside) {
        (Some(b), Beside::Viewed) => Some(Viewer::connect(b.port)?),
        _ => None,
    };
    let bus = Bus::new(&opts.lcm_url)?;
    let (m, _bus) = throughput_window(opts, launcher, bus, bridge.as_ref().map(|b| b.child.id()))?;
    let viewed = viewer.map(Viewer::stop).transpose()?;
    Ok((m, bridge.and_then(Bridge::stop), viewed))
}

/// One `--with-foxglove` run: the stack with `beside`.
fn measure_with(
    opts: &BenchOptions,
    signals: &SignalFd,
    stack_file: &Path,
    routed: bool,
    beside: Beside,
) -> anyhow::Result<(Measured, Option<String>, Option<ViewerStats>)> {
    if beside == Beside::Nothing {
        return Ok((
            measure(opts, signals, stack_file, false, routed)?,
            None,
            None,
        ));
    }
    let bridge = start_bridge(opts, routed)?;
    let viewer = match beside {
        Beside::Viewed => Some(Viewer::connect(bridge.port)?),
        _ => None,
    };
    let m = measure_beside(
        opts,
        signals,
        stack_file,
        false,
        routed,
        Some(bridge.child.id()),
    )?;
    let viewed = viewer.map(Viewer::stop).transpose()?;
    Ok((m, bridge.stop(), viewed))
}

/// `--with-foxglove`: the stack alone, beside the bridge, and (`--foxglove-viewer`) beside
/// the bridge with a viewer, in turn on the same transport; medians compared.
fn throughput_with_foxglove(
    opts: &BenchOptions,
    signals: &SignalFd,
    stack_file: &Path,
) -> anyhow::Result<()> {
    let variants: Vec<Beside> = if opts.foxglove_viewer {
        vec![Beside::Nothing, Beside::Bridge, Beside::Viewed]
    } else {
        vec![Beside::Nothing, Beside::Bridge]
    };
    let names: Vec<&str> = variants.iter().map(|v| v.name()).collect();
    println!(
        "  beside the stack, in turn on the same transport (order rotated per run): {}; \
         alone = the stack only, bridge = `dualarm foxglove` listening (no viewer), \
         bridge+viewer = the bridge with a viewer subscribed to every channel (the bench's \
         WebSocket client)",
        names.join(", ")
    );
    println!("  machine at the start: {}", machine_line());
    println!(
        "  run  transport   beside          ticks/s   bridge CPU in the window (share of one CPU)"
    );
    let n = opts.transports.len();
    let mut ticks = vec![vec![Vec::new(); variants.len()]; n];
    let mut cpu = vec![vec![Vec::new(); variants.len()]; n];
    // Per run, each case's ticks/s over the same run's alone: the machine's slow drift (other
    // tenants of a VM's host) cancels in the ratio of neighbouring windows.
    let mut ratios = vec![vec![Vec::new(); variants.len()]; n];
    // The stack's own work per tick (sum of the pipeline's busy p50s, µs): what a listener
    // more on the group costs the senders (the kernel's copy to one more socket), a median
    // that the machine's stalls hardly move.
    let mut busy = vec![vec![Vec::new(); variants.len()]; n];
    // CPU per tick, µs: the stack's processes, and theirs with the bridge's (user + system
    // time, which a VM's stolen time is not: the steadiest figure on a shared host).
    let mut cpu_per_tick = vec![vec![Vec::<(f64, f64)>::new(); variants.len()]; n];
    check_interleave(opts).map_err(|e| anyhow::anyhow!(e))?;
    for (k, &routed) in opts.transports.iter().enumerate() {
        // --interleave: one stack run for every window of this transport.
        let mut shared = if opts.foxglove_interleave {
            let (bus, launcher, output) = start(opts, signals, stack_file, routed, &[])?;
            drop(bus);
            Some((launcher, output))
        } else {
            None
        };
        for run in 1..=opts.runs {
            let mut this_run = vec![f64::NAN; variants.len()];
            for beside in rotation(&variants, run) {
                let v = variants.iter().position(|x| *x == beside).unwrap_or(0);
                let (m, bridge_line, viewed) = match shared.as_mut() {
                    Some((launcher, _)) => measure_in_run(opts, launcher, routed, beside)?,
                    None => measure_with(opts, signals, stack_file, routed, beside)?,
                };
                let cpu_text = match m.beside_cpu_s {
                    Some(c) if m.window_s > 0.0 => {
                        cpu[k][v].push(c / m.window_s);
                        format!(
                            "{c:.2} s of {:.1} s ({:.1} %)",
                            m.window_s,
                            100.0 * c / m.window_s
                        )
                    }
                    _ => String::new(),
                };
                println!(
                    "  {run:>3}  {:<9}   {:<13}   {:>7.0}   {cpu_text}",
                    transport_name(routed),
                    beside.name(),
                    m.ticks_per_s,
                );
                if let Some(s) = viewed {
                    println!(
                        "                                          viewer: {} channels, {} \
                         messages ({:.0}/s), {:.1} MB, its CPU {:.1} %",
                        s.channels,
                        s.messages,
                        s.messages as f64 / s.connected_s.max(1e-9),
                        s.bytes as f64 / 1e6,
                        100.0 * s.cpu_s / s.connected_s.max(1e-9)
                    );
                }
                if let Some(line) = bridge_line {
                    println!("                                          {line}");
                }
                ticks[k][v].push(m.ticks_per_s);
                this_run[v] = m.ticks_per_s;
                if m.busy.len() == PIPELINE.len() {
                    busy[k][v].push(busy_sum_us(&m.busy));
                }
                let window_ticks = m.ticks_per_s * m.window_s;
                if let Some(stack) = m.stack_cpu_s.filter(|_| window_ticks > 0.0) {
                    let with = stack + m.beside_cpu_s.unwrap_or(0.0);
                    cpu_per_tick[k][v]
                        .push((1e6 * stack / window_ticks, 1e6 * with / window_ticks));
                }
            }
            for v in 1..variants.len() {
                if this_run[0] > 0.0 && this_run[v].is_finite() {
                    ratios[k][v].push(this_run[v] / this_run[0]);
                }
            }
        }
        if let Some((mut launcher, output)) = shared {
            finish(Bus::new(&opts.lcm_url)?, &mut launcher, stack_file, &output)?;
        }
    }
    println!("  machine at the end: {}", machine_line());
    for (k, &routed) in opts.transports.iter().enumerate() {
        let alone = median(&mut ticks[k][0]);
        let busy_alone = median(&mut busy[k][0]);
        let cpu_median = |runs: &[(f64, f64)], total: bool| {
            let mut v: Vec<f64> = runs
                .iter()
                .map(|&(s, t)| if total { t } else { s })
                .collect();
            median(&mut v)
        };
        let cpu_alone = cpu_median(&cpu_per_tick[k][0], false);
        // Busy times come with a run's end: none per window of --interleave.
        let busy_text = if busy_alone.is_finite() {
            format!("the stack's busy time per tick (sum of p50s) {busy_alone:.1} µs; ")
        } else {
            String::new()
        };
        println!(
            "  med  {:<9}   {:<13}   {alone:>7.0}   {busy_text}CPU per tick {cpu_alone:.1} µs",
            transport_name(routed),
            Beside::Nothing.name()
        );
        for (v, beside) in variants.iter().enumerate().skip(1) {
            let with = median(&mut ticks[k][v]);
            println!(
                "  med  {:<9}   {:<13}   {with:>7.0}   bridge CPU {:.1} % of one CPU; cost of \
                 the bridge {:.1} % of the ticks/s alone (goal <= 5 %); paired (median of \
                 each run's ratio to its own alone): {:.1} %",
                transport_name(routed),
                beside.name(),
                100.0 * median(&mut cpu[k][v]),
                100.0 * (1.0 - with / alone),
                100.0 * (1.0 - median(&mut ratios[k][v]))
            );
            let busy_with = median(&mut busy[k][v]);
            let (stack, total) = (
                cpu_median(&cpu_per_tick[k][v], false),
                cpu_median(&cpu_per_tick[k][v], true),
            );
            let busy_text = if busy_with.is_finite() && busy_alone.is_finite() {
                format!(
                    "the stack's busy time per tick {busy_with:.1} µs ({:+.1} %); ",
                    100.0 * (busy_with / busy_alone - 1.0)
                )
            } else {
                String::new()
            };
            println!(
                "                                          {busy_text}CPU per tick: the stack's \
                 {stack:.1} µs ({:+.1} %), with the bridge's {total:.1} µs ({:+.1} %)",
                100.0 * (stack / cpu_alone - 1.0),
                100.0 * (total / cpu_alone - 1.0)
            );
        }
    }
    Ok(())
}

fn latency(opts: &BenchOptions, signals: &SignalFd) -> anyhow::Result<()> {
    let stack_file = launch_file(opts, "stack-realtime.ron")?;
    let relay_file = launch_file(opts, "relay-realtime.ron")?;
    println!(
        "real-time latency at 1 kHz (sim-arm: command received - status published, per arm): \
         dumbo-exp1 at 1 kHz; {} runs of {} s",
        opts.runs, opts.latency_seconds
    );
    println!("  graph  transport  run   p50 µs   p99 µs  p99.9 µs   max µs   samples  lost (%)");
    let line = |graph: &str, routed: bool, run: &str, m: &Measured| {
        let expected = m.samples + m.lost;
        let pct = if expected > 0 {
            100.0 * m.lost as f64 / expected as f64
        } else {
            0.0
        };
        println!(
            "  {graph:<5}  {:<9}  {run:>3}  {:>7}  {:>7}  {:>8}  {:>7}  {:>8}  {:>5} ({pct:.2} %)",
            transport_name(routed),
            m.p50_us,
            m.p99_us,
            m.p999_us,
            m.max_us,
            m.samples,
            m.lost
        );
        if !m.busy.is_empty() {
            println!(
                "                          busy per wake-up p50/p99 µs: {}",
                busy_line(&m.busy)
            );
        }
    };
    let n = opts.transports.len();
    let (mut stack, mut relay) = (vec![Vec::new(); n], vec![Vec::new(); n]);
    for run in 1..=opts.runs {
        for (k, &routed) in opts.transports.iter().enumerate() {
            let s = measure(opts, signals, &stack_file, true, routed)?;
            line("stack", routed, &run.to_string(), &s);
            let r = measure(opts, signals, &relay_file, true, routed)?;
            line("relay", routed, &run.to_string(), &r);
            stack[k].push(s);
            relay[k].push(r);
        }
    }
    let median_of = |runs: &[Measured]| Measured {
        ticks_per_s: med(runs, |m| m.ticks_per_s),
        samples: med(runs, |m| m.samples as f64) as i64,
        p50_us: med(runs, |m| m.p50_us as f64) as i64,
        p99_us: med(runs, |m| m.p99_us as f64) as i64,
        p999_us: med(runs, |m| m.p999_us as f64) as i64,
        max_us: med(runs, |m| m.max_us as f64) as i64,
        lost: med(runs, |m| m.lost as f64) as i64,
        busy: median_busy(runs),
        ..Measured::default()
    };
    for (k, &routed) in opts.transports.iter().enumerate() {
        let (ms, mr) = (median_of(&stack[k]), median_of(&relay[k]));
        line("stack", routed, "med", &ms);
        line("relay", routed, "med", &mr);
        println!(
            "  {}: median p50 stack/relay {:.3} (goal <= 1.25); p99 stack/relay {:.3}",
            transport_name(routed),
            ms.p50_us as f64 / mr.p50_us.max(1) as f64,
            ms.p99_us as f64 / mr.p99_us.max(1) as f64
        );
        if !ms.busy.is_empty() && !mr.busy.is_empty() {
            let (bs, br) = (busy_sum_us(&ms.busy), busy_sum_us(&mr.busy));
            println!(
                "  {}: the processes' own busy time, sum of p50s: stack {bs:.1} µs, relay {br:.1} µs \
                 (difference {:.1} µs; p50 round-trip difference {} µs)",
                transport_name(routed),
                bs - br,
                ms.p50_us - mr.p50_us
            );
        }
    }
    Ok(())
}

/// sim-arm's figures of its last complete window (`rt_win_*`).
fn window_figures(s: &ModuleStatus) -> Option<WindowFigures> {
    let get = |name: &str| counter(s, name).map(|v| v.max(0) as u64);
    Some(WindowFigures {
        index: get("rt_win_index")?,
        samples: get("rt_win_samples")?,
        p50_us: get("rt_win_p50_us")?,
        p99_us: get("rt_win_p99_us")?,
        max_us: get("rt_win_max_us")?,
        lost: get("rt_win_lost")?,
    })
}

/// A process's resident set size in bytes now (`None`: gone, or not readable).
fn rss_of(pid: i32) -> Option<u64> {
    (pid > 0)
        .then(|| std::fs::read_to_string(format!("/proc/{pid}/status")).ok())
        .flatten()
        .and_then(|text| soak::vm_rss(&text))
}

/// Adds to `rows` the windows up to `figures.index` (at most `windows`): those before it not
/// heard as missed, then it with `rss`; prints each line.
fn record_window(
    rows: &mut Vec<soak::Window>,
    names: &[String],
    windows: u64,
    figures: WindowFigures,
    rss: Vec<Option<u64>>,
) {
    let next = rows.last().map_or(1, |w| w.index + 1);
    for index in next..figures.index.min(windows + 1) {
        rows.push(soak::Window {
            index,
            round_trips: None,
            rss: vec![None; names.len()],
        });
        println!("{}", soak::row(names, &rows[rows.len() - 1], rows.first()));
    }
    if (next..=windows).contains(&figures.index) {
        rows.push(soak::Window {
            index: figures.index,
            round_trips: Some(figures),
            rss,
        });
        println!("{}", soak::row(names, &rows[rows.len() - 1], rows.first()));
    }
}

/// The soak: one launch of the real-time stack for `plan.length`, a line per window of
/// `plan.window`, then the whole run's figures and the verdict (its exit code).
///
/// The windows are sim-arm's (from its first status published); the bench listens from
/// shortly before each window's expected end until a MODULE_STATUS (1 Hz) carries the
/// window's `rt_win_*`, reads every process's RSS then, and stops listening again.
fn soak(
    opts: &BenchOptions,
    signals: &SignalFd,
    plan: &SoakOptions,
    windows: u64,
) -> anyhow::Result<i32> {
    let routed = opts.transports.first().copied().unwrap_or(false);
    let file = launch_file(opts, "stack-realtime.ron")?;
    let window_env = format!("{}", plan.window.as_secs_f64());
    let (bus, mut launcher, output) =
        start(opts, signals, &file, routed, &[(WINDOW_ENV, window_env)])?;
    let mut processes: Vec<(String, i32)> = bus
        .heard
        .borrow()
        .launch
        .as_ref()
        .map(|l| {
            l.processes
                .iter()
                .map(|p| (p.name.clone(), p.pid))
                .collect()
        })
        .unwrap_or_default();
    processes.push(("launcher".into(), launcher.child.id() as i32));
    let names: Vec<String> = processes.iter().map(|(n, _)| n.clone()).collect();
    println!(
        "soak: {} in real time at 1 kHz ({}), {windows} windows of {} s; per window: sim-arm's \
         round trips (status x arm), lost, p50/p99/max µs; each process's RSS in MiB (change \
         since window 1)",
        file.display(),
        transport_name(routed),
        plan.window.as_secs_f64()
    );
    let pids: Vec<String> = processes
        .iter()
        .map(|(n, pid)| format!("{n} {pid}"))
        .collect();
    println!("  pids: {}", pids.join(", "));
    println!("{}", soak::header(&names));
    // Its first statuses may come before its first report of the round trips.
    bus.until(
        &mut launcher,
        Instant::now() + Duration::from_secs(10),
        &format!("{DRIVER}'s counter rt_win_index ({WINDOW_ENV} not passed through?)"),
        |_, d| d.last().and_then(|(_, s)| window_figures(s)).is_some(),
    )?;
    let (heard_at, status) = bus
        .driver
        .borrow()
        .last()
        .cloned()
        .context("no status of sim-arm")?;
    let first = window_figures(&status).with_context(|| {
        format!("{DRIVER}'s MODULE_STATUS has no counter rt_win_index ({WINDOW_ENV} not passed?)")
    })?;
    drop(bus);
    // Listen this long before a window's expected end: its figures come with the next 1 Hz
    // status after it.
    let early = (plan.window / 4).min(Duration::from_millis(250));
    // sim-arm's windows began about when it started (`uptime` before its status was heard).
    let started = heard_at
        .checked_sub(Duration::try_from_secs_f64(status.uptime).unwrap_or_default())
        .unwrap_or(heard_at);
    let ends_after = u32::try_from(first.index + 1).unwrap_or(u32::MAX);
    let mut listen_at = (started + plan.window.saturating_mul(ends_after))
        .checked_sub(early)
        .unwrap_or(started);
    let rss_now = || processes.iter().map(|(_, pid)| rss_of(*pid)).collect();
    let mut rows: Vec<soak::Window> = Vec::new();
    if first.index >= 1 {
        // A slow start: a window ended before the bench heard sim-arm (its figures are as
        // fresh as any later window's).
        record_window(&mut rows, &names, windows, first, rss_now());
    }
    let mut next = first.index + 1;
    while next <= windows {
        pause_until(&mut launcher, listen_at)?;
        let bus = Bus::new(&opts.lcm_url)?;
        let want = next;
        bus.until(
            &mut launcher,
            Instant::now() + plan.window + Duration::from_secs(10),
            &format!("{DRIVER}'s window {want}"),
            |_, d| {
                d.last()
                    .and_then(|(_, s)| window_figures(s))
                    .is_some_and(|f| f.index >= want)
            },
        )?;
        let (at, figures) = bus
            .driver
            .borrow()
            .last()
            .and_then(|(at, s)| Some((*at, window_figures(s)?)))
            .context("no window figures")?;
        let rss = rss_now();
        drop(bus);
        record_window(&mut rows, &names, windows, figures, rss);
        next = figures.index + 1;
        listen_at = (at + plan.window).checked_sub(early).unwrap_or(at);
    }
    let end = finish(Bus::new(&opts.lcm_url)?, &mut launcher, &file, &output)?;
    let mut whole = Measured::default();
    round_trips(&end.driver, &mut whole)?;
    println!(
        "  whole run: {} round trips, {} lost; p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs \
         (sim-arm's rt_* at the stop)",
        whole.samples, whole.lost, whole.p50_us, whole.p99_us, whole.p999_us, whole.max_us
    );
    if !end.busy.is_empty() {
        println!(
            "  busy per wake-up p50/p99 µs (whole run): {}",
            busy_line(&end.busy)
        );
    }
    let verdict = Verdict::judge(&names, &rows, whole.lost.max(0) as u64);
    if !verdict.windows_missed.is_empty() {
        let list: Vec<String> = verdict.windows_missed.iter().map(u64::to_string).collect();
        println!(
            "  windows not heard (the bench was late; their losses are in the whole run's): {}",
            list.join(", ")
        );
    }
    println!("  {}", verdict.drift_line());
    println!("{}", verdict.line());
    Ok(verdict.exit_code())
}

/// Runs the benchmarks (or the soak); prints the tables on stdout. Returns the exit code:
/// 0; a soak's verdict (1: failed); 2 for options that do not go together; 128 + the
/// signal after an interruption (the run in progress stopped first).
pub fn run(opts: &BenchOptions) -> anyhow::Result<i32> {
    if opts.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let windows = match &opts.soak {
        Some(plan) => match soak::windows_of(plan.length, plan.window) {
            Ok(n) => Some(n),
            Err(e) => {
                eprintln!("error: {e}");
                return Ok(2);
            }
        },
        None => None,
    };
    // Before any thread (liblcm's) exists, so that only the signalfd receives them.
    let signals = SignalFd::install()?;
    let result = match (&opts.soak, windows) {
        (Some(plan), Some(n)) => soak(opts, &signals, plan, n),
        _ => (|| {
            if opts.throughput {
                throughput(opts, &signals)?;
            }
            if opts.latency {
                latency(opts, &signals)?;
            }
            Ok(0)
        })(),
    };
    match result {
        Err(e) if e.downcast_ref::<Interrupted>().is_some() => {
            let sig = e
                .downcast_ref::<Interrupted>()
                .map_or(libc::SIGINT, |i| i.0);
            // The launcher was stopped (and waited for) when the error left its scope.
            eprintln!("dualarm bench: {e}; the run in progress was stopped");
            Ok(128 + sig)
        }
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(seq: i64, uptime: f64) -> ModuleStatus {
        ModuleStatus {
            uptime,
            num_counters: 1,
            counter_name: vec!["seq".into()],
            counter_value: vec![seq],
            ..Default::default()
        }
    }

    #[test]
    fn ticks_per_second_from_two_statuses() {
        assert_eq!(
            ticks_per_second(&status(100, 1.0), &status(3100, 2.5)),
            Some(2000.0)
        );
        assert_eq!(ticks_per_second(&status(100, 1.0), &status(200, 1.0)), None);
        assert_eq!(
            ticks_per_second(&ModuleStatus::default(), &status(1, 2.0)),
            None
        );
    }

    #[test]
    fn a_viewer_reads_server_frames_and_masks_its_own() {
        // Unmasked server frames of the three length forms, and an incomplete one.
        let short = [0x81, 0x02, b'h', b'i'];
        let (f, n) = parse_frame(&short).unwrap();
        assert_eq!((f.fin, f.opcode, f.payload, n), (true, 1, &b"hi"[..], 4));
        let mut mid = vec![0x82, 126, 0x01, 0x00];
        mid.extend(std::iter::repeat_n(7u8, 256));
        let (f, n) = parse_frame(&mid).unwrap();
        assert_eq!((f.opcode, f.payload.len(), n), (2, 256, 260));
        assert!(parse_frame(&mid[..200]).is_none());
        let mut long = vec![0x02, 127];
        long.extend_from_slice(&70_000u64.to_be_bytes());
        long.extend(std::iter::repeat_n(1u8, 70_000));
        let (f, n) = parse_frame(&long).unwrap();
        assert_eq!((f.fin, f.payload.len(), n), (false, 70_000, 70_010));
        assert!(parse_frame(&[0x81]).is_none());
        // A client frame: masked, and unmasks to the payload.
        let mask = [0x11, 0x22, 0x33, 0x44];
        let payload: Vec<u8> = (0..300u16).map(|i| i as u8).collect();
        let f = client_frame(0x1, &payload, mask);
        assert_eq!((f[0], f[1]), (0x81, 0x80 | 126));
        assert_eq!(u16::from_be_bytes([f[2], f[3]]), 300);
        assert_eq!(&f[4..8], &mask);
        let unmasked: Vec<u8> = f[8..]
            .iter()
            .enumerate()
            .map(|(i, b)| b ^ mask[i % 4])
            .collect();
        assert_eq!(unmasked, payload);
        assert_eq!(client_frame(0xA, b"", mask)[..2], [0x8A, 0x80]);
    }

    #[test]
    fn interleaved_windows_must_fit_in_one_run_of_the_bench_stack() {
        let opts = |runs: usize, viewer: bool| BenchOptions {
            runs,
            seconds: 10.0,
            latency_seconds: 60.0,
            warmup: 1.0,
            throughput: true,
            latency: false,
            launch_dir: PathBuf::from("launch/bench"),
            lcm_url: "udpm://239.255.76.67:7690?ttl=0".into(),
            transports: vec![false],
            log_dir: PathBuf::from("runs/bench"),
            soak: None,
            with_foxglove: true,
            foxglove_viewer: viewer,
            foxglove_interleave: true,
        };
        // 9 x 3 x 14 s = 378 s; 13 x 3 x 14 s = 546 s; without the viewer 19 x 2 x 14 = 532 s.
        assert_eq!(check_interleave(&opts(9, true)), Ok(()));
        assert_eq!(check_interleave(&opts(19, false)), Ok(()));
        let e = check_interleave(&opts(13, true)).unwrap_err();
        assert!(
            e.starts_with("--interleave: 13 runs x 3 cases") && e.contains("546 s"),
            "{e}"
        );
        let separate = BenchOptions {
            foxglove_interleave: false,
            ..opts(100, true)
        };
        assert_eq!(check_interleave(&separate), Ok(()));
    }

    #[test]
    fn the_viewer_subscribes_to_the_advertised_channels_only() {
        let advertise = r#"{"op":"advertise","channels":[{"id":3,"topic":"EE_STATE","encoding":"json","schemaName":"dualarm.ee_state_t","schema":"{\"id\":99,\"type\":\"object\"}","schemaEncoding":"jsonschema"},{"id":12,"topic":"/tf","encoding":"protobuf","schemaName":"foxglove.FrameTransforms","schema":"CgVmb28=","schemaEncoding":"protobuf"}]}"#;
        assert_eq!(advertised_ids(advertise), vec![3, 12]);
        assert!(advertised_ids(r#"{"op":"unadvertise","channelIds":[3]}"#).is_empty());
        assert!(advertised_ids(r#"{"op":"serverInfo","name":"dualarm"}"#).is_empty());
    }

    #[test]
    fn runs_rotate_the_order_and_the_bridge_port_is_read_from_its_line() {
        let v = [1, 2, 3];
        assert_eq!(rotation(&v, 1), vec![1, 2, 3]);
        assert_eq!(rotation(&v, 2), vec![2, 3, 1]);
        assert_eq!(rotation(&v, 4), vec![1, 2, 3]);
        assert_eq!(rotation(&[1, 2], 2), vec![2, 1]);
        assert_eq!(
            served_port(
                "foxglove: serving ws://127.0.0.1:40123 (connect Foxglove to it); listening on x"
            ),
            Some(40123)
        );
        assert_eq!(served_port("foxglove: starting"), None);
        // This process's own CPU time, as the bench reads the bridge's.
        let me = process_cpu_s(std::process::id()).unwrap();
        assert!(me.is_finite() && me >= 0.0);
        assert_eq!(process_cpu_s(u32::MAX), None);
    }

    #[test]
    fn medians() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }
}
