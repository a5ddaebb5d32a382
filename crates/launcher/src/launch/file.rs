//! The launch file (RON) as written, and its validation into a [`Launch`]: resolved paths,
//! effective per-process settings, start order.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use dualarm_config::{ConfigError, LoadedFile, SecondsRange, Validator};
use module_kit::RunMode;
use module_kit::bus::Routes;
use serde::Deserialize;

use crate::paths::{absolute, normalize};

/// A launch file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    pub name: String,
    /// `--lcm-url` overrides it; children get it as `--lcm-url` and `LCM_DEFAULT_URL`.
    #[serde(default)]
    pub lcm_url: Option<String>,
    /// `--mode` overrides it; children get `--mode` and `DUALARM_MODE`.
    #[serde(default)]
    pub mode: Option<Mode>,
    /// Channel → LCM URL: these channels travel on their own URL (module_kit::bus); children
    /// get `DUALARM_LCM_ROUTES`. Empty: `$DUALARM_LCM_ROUTES`, else everything on `lcm_url`.
    #[serde(default)]
    pub lcm_routes: BTreeMap<String, String>,
    #[serde(default)]
    pub defaults: Defaults,
    pub processes: Vec<ProcessEntry>,
    #[serde(default)]
    pub exit_when: Vec<ExitCondition>,
    /// A launch across computers: the hosts' names. Every process names its `host`, each host
    /// starts its own with `dualarm launch FILE --host NAME`, and `lcm_url` (a `udpm://` URL
    /// with `ttl` ≥ 1) is the bus they share. Empty: every process on this machine.
    #[serde(default)]
    pub hosts: Vec<String>,
    /// s: a process of another host not heard (MODULE_STATUS, or its launcher's LAUNCH_STATUS
    /// for a plain program) for this long is lost: a required one ends the run (exit 1).
    /// Only with `hosts`; default [`DEFAULT_REMOTE_TIMEOUT`].
    #[serde(default)]
    pub remote_timeout: Option<f64>,
    /// s: how long a launcher waits to hear every other host's processes Running for the first
    /// time (the other side may be started later by hand). Only with `hosts`; default
    /// [`DEFAULT_REMOTE_START_TIMEOUT`].
    #[serde(default)]
    pub remote_start_timeout: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Mode {
    Lockstep,
    Realtime,
}

impl From<Mode> for RunMode {
    fn from(m: Mode) -> RunMode {
        match m {
            Mode::Lockstep => RunMode::Lockstep,
            Mode::Realtime => RunMode::Realtime,
        }
    }
}

/// Settings every process inherits unless it sets its own.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Defaults {
    #[serde(default)]
    pub ready_timeout: Option<f64>,
    #[serde(default)]
    pub stop_signal: Option<StopSignal>,
    #[serde(default)]
    pub stop_timeout: Option<f64>,
    #[serde(default)]
    pub restart: Option<Restart>,
    #[serde(default)]
    pub required: Option<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum StopSignal {
    #[serde(rename = "SIGTERM")]
    Term,
    #[serde(rename = "SIGINT")]
    Int,
}

impl StopSignal {
    pub fn number(self) -> i32 {
        match self {
            StopSignal::Term => libc::SIGTERM,
            StopSignal::Int => libc::SIGINT,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Restart {
    Never,
    /// Restart after a non-zero exit, at most `max` times over the run.
    OnFailure {
        max: u32,
    },
}

/// When a run ends by itself (any listed condition ends it).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub enum ExitCondition {
    /// PLANNER_STATUS `goal_reached`: success.
    GoalReached,
    /// Wall seconds since every process was Running. With `GoalReached` also listed, the
    /// goal not reached by then is a failure (exit 3); otherwise success.
    Duration(f64),
    /// A module Faulted (MODULE_STATUS) or PLANNER_STATUS state Faulted: failure.
    Fault,
    /// Planner time `t` (PLANNER_STATUS) reached: like `Duration`, in simulated seconds.
    SimTime(f64),
}

/// One process entry as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessEntry {
    pub name: String,
    pub binary: String,
    /// Relative to the launch file's folder; passed as `--config`.
    #[serde(default)]
    pub config: Option<String>,
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    #[serde(default)]
    pub after: Vec<String>,
    #[serde(default)]
    pub hardware: bool,
    /// `false`: a plain program (a logger, a script) that does not follow the module
    /// contract: no contract flags, no `--check-config`, ready once spawned.
    #[serde(default = "yes")]
    pub module: bool,
    #[serde(default)]
    pub ready_timeout: Option<f64>,
    #[serde(default)]
    pub stop_signal: Option<StopSignal>,
    #[serde(default)]
    pub stop_timeout: Option<f64>,
    #[serde(default)]
    pub restart: Option<Restart>,
    #[serde(default)]
    pub required: Option<bool>,
    /// SCHED_FIFO priority (1..=99) for the process and its threads, for a control loop
    /// that must not wait behind other work; unset: the normal scheduler.
    #[serde(default)]
    pub rt_priority: Option<i32>,
    /// The host that runs it (one of the file's `hosts`; required when the file names hosts).
    #[serde(default)]
    pub host: Option<String>,
}

fn yes() -> bool {
    true
}

pub const DEFAULT_READY_TIMEOUT: Duration = Duration::from_secs(10);
pub const DEFAULT_STOP_TIMEOUT: Duration = Duration::from_secs(5);
/// `ready_timeout` and `stop_timeout`: (0, 1 h] (a start-up with a homing or an approach
/// move takes minutes, not hours).
pub const TIMEOUT_RANGE: SecondsRange = SecondsRange::positive(3600.0);
/// `exit_when: [Duration(s), SimTime(s)]`: (0, 10^6 s] (11.6 days).
pub const TIME_LIMIT_RANGE: SecondsRange = SecondsRange::positive(1e6);
/// Every module publishes MODULE_STATUS at 1 Hz: a remote process not heard for
/// [`MISSING_AFTER`] is reported missing, and lost after `remote_timeout`.
pub const DEFAULT_REMOTE_TIMEOUT: Duration = Duration::from_secs(5);
/// Longer than [`MISSING_AFTER`] (two status periods and a margin), at most an hour.
pub const REMOTE_TIMEOUT_RANGE: SecondsRange = SecondsRange::positive(3600.0);
/// A remote process silent this long is reported missing (a partition, or its host down):
/// two missed 1 Hz statuses and half a period of jitter.
pub const MISSING_AFTER: Duration = Duration::from_millis(2500);
pub const DEFAULT_REMOTE_START_TIMEOUT: Duration = Duration::from_secs(120);

/// A process with every setting resolved.
#[derive(Debug, Clone)]
pub struct Process {
    pub name: String,
    /// As written in the launch file (shown in LAUNCH_STATUS).
    pub binary_name: String,
    pub binary: PathBuf,
    /// Absolute, lexically normalised.
    pub config: Option<PathBuf>,
    pub args: Vec<String>,
    pub env: BTreeMap<String, String>,
    /// Indices into [`Launch::processes`].
    pub after: Vec<usize>,
    pub hardware: bool,
    pub module: bool,
    pub ready_timeout: Duration,
    pub stop_signal: StopSignal,
    pub stop_timeout: Duration,
    pub restart: Restart,
    pub required: bool,
    pub rt_priority: Option<i32>,
    /// Its host in a launch across hosts (`None`: one host).
    pub host: Option<String>,
}

/// A validated launch file.
#[derive(Debug, Clone)]
pub struct Launch {
    /// The path as given on the command line.
    pub path: PathBuf,
    /// Absolute folder of the launch file: config paths and LAUNCH_CONFIG keys are relative to it.
    pub dir: PathBuf,
    pub text: String,
    pub name: String,
    /// From the file, if it sets one (the command line and the environment come after).
    pub lcm_url: Option<String>,
    /// From the file, if it routes channels (else the environment's).
    pub lcm_routes: Option<Routes>,
    pub mode: Option<RunMode>,
    pub processes: Vec<Process>,
    /// Topological order, stable with respect to the file order.
    pub start_order: Vec<usize>,
    pub exit_when: Vec<ExitCondition>,
    /// The hosts of a launch across computers (empty: one host).
    pub hosts: Vec<String>,
    pub remote_timeout: Duration,
    pub remote_start_timeout: Duration,
    /// The host this launcher runs ([`Launch::select_host`]); `None`: every process is local.
    pub here: Option<String>,
}

impl Launch {
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.processes.iter().position(|p| p.name == name)
    }

    /// Whether this launcher starts process `i` (the others are another host's: watched on
    /// the bus, never spawned).
    pub fn is_local(&self, i: usize) -> bool {
        self.here.is_none() || self.processes[i].host == self.here
    }

    /// Indices of the processes of other hosts.
    pub fn remote_processes(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.processes.len()).filter(|&i| !self.is_local(i))
    }

    /// The host this launcher runs in a launch across hosts: `--host NAME`, else this
    /// machine's name if the file names it. A one-host file takes no `--host`.
    pub fn select_host(&mut self, flag: Option<&str>, machine: &str) -> Result<(), String> {
        let listed = || self.hosts.join(", ");
        match flag {
            None if self.hosts.is_empty() => Ok(()),
            Some(h) if self.hosts.is_empty() => Err(format!(
                "--host {h}: {} names no hosts (its processes all run on this machine)",
                self.path.display()
            )),
            Some(h) if !self.hosts.iter().any(|x| x == h) => Err(format!(
                "--host {h}: not a host of {} ({})",
                self.path.display(),
                listed()
            )),
            None if !self.hosts.iter().any(|x| x == machine) => Err(format!(
                "{} runs on hosts {}: give --host NAME (this machine is `{machine}`)",
                self.path.display(),
                listed()
            )),
            Some(h) => {
                self.here = Some(h.to_string());
                Ok(())
            }
            None => {
                self.here = Some(machine.to_string());
                Ok(())
            }
        }
    }

    pub fn has_condition(&self, pred: impl Fn(&ExitCondition) -> bool) -> bool {
        self.exit_when.iter().any(pred)
    }
}

/// Where to look for binaries without a `/`: beside the running executable, then `PATH`.
#[derive(Debug, Clone)]
pub struct BinarySearch {
    pub beside: Option<PathBuf>,
    pub path: Vec<PathBuf>,
}

impl BinarySearch {
    /// From the running executable and `$PATH`.
    pub fn from_env() -> Self {
        BinarySearch {
            beside: std::env::current_exe()
                .ok()
                .and_then(|e| e.parent().map(Path::to_path_buf)),
            path: std::env::var_os("PATH")
                .map(|p| std::env::split_paths(&p).collect())
                .unwrap_or_default(),
        }
    }

    /// A name with a `/` is a path relative to `dir`; otherwise the first executable of
    /// that name beside the launcher, then on `PATH`.
    pub fn resolve(&self, dir: &Path, binary: &str) -> Option<PathBuf> {
        if binary.contains('/') {
            let p = normalize(&dir.join(binary));
            return is_executable(&p).then_some(p);
        }
        self.beside
            .iter()
            .chain(self.path.iter())
            .map(|d| d.join(binary))
            .find(|p| is_executable(p))
    }
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Reads, parses and validates a launch file. Every error names the file, line and key.
pub fn load(path: &Path, search: &BinarySearch) -> Result<Launch, Vec<ConfigError>> {
    let (file, loaded): (LaunchFile, LoadedFile) =
        dualarm_config::load(path).map_err(|e| vec![e])?;
    validate(file, &loaded, path, search)
}

/// A timeout as written (checked at `key`), else `default`; an invalid one is reported and
/// replaced by the default so that validation goes on.
fn timeout(v: &mut Validator<'_>, key: &str, value: Option<f64>, default: Duration) -> Duration {
    value
        .and_then(|s| v.seconds(key, s, TIMEOUT_RANGE))
        .unwrap_or(default)
}

fn validate(
    file: LaunchFile,
    loaded: &LoadedFile,
    path: &Path,
    search: &BinarySearch,
) -> Result<Launch, Vec<ConfigError>> {
    let mut v = loaded.validator();
    let dir = normalize(&absolute(path))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("/"));

    v.check(valid_name(&file.name), "name", || {
        format!("`{}` must be non-empty [A-Za-z0-9_-]+", file.name)
    });
    if let Some(url) = &file.lcm_url
        && let Err(e) = lcm::check_url(url)
    {
        v.error("lcm_url", e.to_string());
    }
    for (channel, url) in &file.lcm_routes {
        if let Err(e) = lcm::check_url(url.trim()) {
            v.error(format!("lcm_routes.{channel}"), e.to_string());
        }
    }
    let lcm_routes = match Routes::new(file.lcm_routes.clone()) {
        Ok(r) if r.is_empty() => None,
        Ok(r) => Some(r),
        Err(e) => {
            v.error(format!("lcm_routes.{}", e.channel), e.message);
            None
        }
    };
    let d = &file.defaults;
    let default_ready = timeout(
        &mut v,
        "defaults.ready_timeout",
        d.ready_timeout,
        DEFAULT_READY_TIMEOUT,
    );
    let default_stop = timeout(
        &mut v,
        "defaults.stop_timeout",
        d.stop_timeout,
        DEFAULT_STOP_TIMEOUT,
    );
    v.check(!file.processes.is_empty(), "processes", || {
        "a launch needs at least one process".into()
    });
    let (remote_timeout, remote_start_timeout) = validate_hosts(&file, &mut v);

    let mut processes = Vec::with_capacity(file.processes.len());
    for (i, p) in file.processes.iter().enumerate() {
        let key = format!("processes[{i}]");
        if !valid_name(&p.name) {
            v.error(
                format!("{key}.name"),
                format!("`{}` must be non-empty [A-Za-z0-9_-]+", p.name),
            );
        }
        if let Some(j) = file.processes[..i].iter().position(|o| o.name == p.name) {
            v.error(
                format!("{key}.name"),
                format!("`{}` repeats processes[{j}]: names must be unique", p.name),
            );
        }
        let binary = if p.binary.trim().is_empty() {
            v.error(format!("{key}.binary"), "must not be empty");
            PathBuf::new()
        } else {
            match search.resolve(&dir, &p.binary) {
                Some(b) => b,
                None => {
                    let where_ = if p.binary.contains('/') {
                        format!("no executable file {}", dir.join(&p.binary).display())
                    } else {
                        let beside = search
                            .beside
                            .as_ref()
                            .map_or_else(String::new, |b| format!("{} nor ", b.display()));
                        format!("not found in {beside}PATH")
                    };
                    v.error(format!("{key}.binary"), format!("`{}`: {where_}", p.binary));
                    PathBuf::new()
                }
            }
        };
        let config = match &p.config {
            Some(c) => {
                let resolved = normalize(&dir.join(c));
                match std::fs::metadata(&resolved) {
                    Ok(m) if m.is_file() => {}
                    Ok(m) => v.error(
                        format!("{key}.config"),
                        format!(
                            "`{c}`: not a regular file ({}, {})",
                            dualarm_config::load::file_kind(m.file_type()),
                            resolved.display()
                        ),
                    ),
                    Err(_) => v.error(
                        format!("{key}.config"),
                        format!("`{c}`: no such file ({})", resolved.display()),
                    ),
                }
                Some(resolved)
            }
            None => {
                if p.module {
                    v.error(
                        key.clone(),
                        format!(
                            "process `{}` needs `config` (a module takes --config; set \
                             `module: false` for a plain program)",
                            p.name
                        ),
                    );
                }
                None
            }
        };
        for k in p.env.keys() {
            v.check(
                !k.is_empty() && !k.contains('='),
                format!("{key}.env"),
                || format!("`{k}` is not a valid environment variable name"),
            );
        }
        let ready_timeout = timeout(
            &mut v,
            &format!("{key}.ready_timeout"),
            p.ready_timeout,
            default_ready,
        );
        let stop_timeout = timeout(
            &mut v,
            &format!("{key}.stop_timeout"),
            p.stop_timeout,
            default_stop,
        );
        let restart = p.restart.or(d.restart).unwrap_or(Restart::Never);
        if p.hardware && restart != Restart::Never {
            // A driver must never be restarted into motion without an operator.
            let (k, why) = if p.restart.is_some() {
                (format!("{key}.restart"), "")
            } else {
                (
                    format!("{key}.hardware"),
                    " (inherited from defaults.restart)",
                )
            };
            v.error(
                k,
                format!(
                    "process `{}` is hardware: restart must be Never, not {restart:?}{why}",
                    p.name
                ),
            );
        }
        if let Some(prio) = p.rt_priority
            && !(1..=99).contains(&prio)
        {
            v.error(
                format!("{key}.rt_priority"),
                format!("a SCHED_FIFO priority is 1..=99, not {prio}"),
            );
        }
        processes.push(Process {
            name: p.name.clone(),
            binary_name: p.binary.clone(),
            binary,
            config,
            args: p.args.clone(),
            env: p.env.clone(),
            after: Vec::new(),
            hardware: p.hardware,
            module: p.module,
            ready_timeout,
            stop_signal: p.stop_signal.or(d.stop_signal).unwrap_or(StopSignal::Term),
            stop_timeout,
            restart,
            required: p.required.or(d.required).unwrap_or(true),
            rt_priority: p.rt_priority,
            host: p.host.clone(),
        });
    }

    // `after` references, then cycles (only when every reference resolved).
    let mut references_ok = true;
    for (i, p) in file.processes.iter().enumerate() {
        for (k, dep) in p.after.iter().enumerate() {
            match file.processes.iter().position(|o| &o.name == dep) {
                Some(j) => {
                    if !processes[i].after.contains(&j) {
                        processes[i].after.push(j);
                    }
                }
                None => {
                    references_ok = false;
                    v.error(
                        format!("processes[{i}].after[{k}]"),
                        format!("unknown process `{dep}`"),
                    );
                }
            }
        }
    }
    let mut start_order = Vec::new();
    if references_ok {
        match topological_order(&processes) {
            Ok(order) => start_order = order,
            Err(cycle) => {
                let names: Vec<&str> = cycle.iter().map(|&i| processes[i].name.as_str()).collect();
                v.error(
                    format!("processes[{}].after", cycle[0]),
                    format!("dependency cycle: {}", names.join(" → ")),
                );
            }
        }
    }

    for (i, c) in file.exit_when.iter().enumerate() {
        if let ExitCondition::Duration(s) | ExitCondition::SimTime(s) = c
            && let Err(why) = TIME_LIMIT_RANGE.check(*s)
        {
            v.error(
                format!("exit_when[{i}]"),
                format!("{c:?}: the time limit {why}"),
            );
        }
    }

    let errors = v.into_errors();
    if !errors.is_empty() {
        return Err(errors);
    }
    Ok(Launch {
        path: path.to_path_buf(),
        dir,
        text: loaded.text.clone(),
        name: file.name,
        lcm_url: file.lcm_url,
        lcm_routes,
        mode: file.mode.map(RunMode::from),
        processes,
        start_order,
        exit_when: file.exit_when,
        hosts: file.hosts,
        remote_timeout,
        remote_start_timeout,
        here: None,
    })
}

/// A URL a launch across hosts can share: `udpm://` with `ttl` ≥ 1 (the file's `lcm_url` and
/// `--lcm-url` alike); `Err` says why not.
pub fn across_hosts_url(url: &str) -> Result<(), &'static str> {
    match lcm::url::multicast_ttl(url) {
        None => Err("a launch across hosts shares a udpm:// (multicast) URL"),
        Some(0) => {
            Err("ttl 0 never leaves this machine; a launch across hosts needs ttl=1 or more")
        }
        Some(_) => Ok(()),
    }
}

/// `hosts`, each process's `host`, the shared URL and the remote timeouts of a launch across
/// hosts (docs/architecture.md#across-hosts).
fn validate_hosts(file: &LaunchFile, v: &mut Validator<'_>) -> (Duration, Duration) {
    let seconds = |v: &mut Validator<'_>, key: &str, value: Option<f64>, default: Duration| {
        if value.is_some() && file.hosts.is_empty() {
            v.error(
                key,
                "only in a launch across hosts (one that names `hosts`)",
            );
        }
        value
            .and_then(|s| v.seconds(key, s, REMOTE_TIMEOUT_RANGE))
            .unwrap_or(default)
    };
    let remote_timeout = seconds(
        v,
        "remote_timeout",
        file.remote_timeout,
        DEFAULT_REMOTE_TIMEOUT,
    );
    if remote_timeout <= MISSING_AFTER {
        v.error(
            "remote_timeout",
            format!(
                "{} s: must be longer than {} s (a process is missing after two 1 Hz \
                 statuses not heard, and lost only later)",
                remote_timeout.as_secs_f64(),
                MISSING_AFTER.as_secs_f64()
            ),
        );
    }
    let remote_start_timeout = seconds(
        v,
        "remote_start_timeout",
        file.remote_start_timeout,
        DEFAULT_REMOTE_START_TIMEOUT,
    );
    for (i, h) in file.hosts.iter().enumerate() {
        if !valid_name(h) {
            v.error(
                format!("hosts[{i}]"),
                format!("`{h}` must be non-empty [A-Za-z0-9_-]+"),
            );
        }
        if let Some(j) = file.hosts[..i].iter().position(|o| o == h) {
            v.error(format!("hosts[{i}]"), format!("`{h}` repeats hosts[{j}]"));
        }
        if !file.processes.iter().any(|p| p.host.as_ref() == Some(h)) {
            v.error(format!("hosts[{i}]"), format!("no process runs on `{h}`"));
        }
    }
    for (i, p) in file.processes.iter().enumerate() {
        let key = format!("processes[{i}].host");
        match (&p.host, file.hosts.is_empty()) {
            (Some(h), true) => v.error(
                key,
                format!("`{h}`: a process names a host only in a file that lists its `hosts`"),
            ),
            (Some(h), false) if !file.hosts.contains(h) => v.error(
                key,
                format!("unknown host `{h}` (hosts: {})", file.hosts.join(", ")),
            ),
            (None, false) => v.error(
                format!("processes[{i}]"),
                format!(
                    "process `{}` needs `host` (one of {}): the file runs across hosts",
                    p.name,
                    file.hosts.join(", ")
                ),
            ),
            _ => {}
        }
    }
    if !file.hosts.is_empty() {
        match file.lcm_url.as_deref() {
            None => v.error(
                "hosts",
                "a launch across hosts names the bus they share: `lcm_url` (udpm://GROUP:PORT?ttl=1)",
            ),
            Some(url) if lcm::check_url(url).is_ok() => {
                if let Err(why) = across_hosts_url(url) {
                    v.error("lcm_url", format!("`{url}`: {why}"));
                }
            }
            Some(_) => {}
        }
        for (channel, url) in &file.lcm_routes {
            if lcm::url::multicast_ttl(url.trim()) == Some(0) {
                v.error(
                    format!("lcm_routes.{channel}"),
                    format!(
                        "`{url}`: ttl 0 never leaves this machine (the file runs across hosts)"
                    ),
                );
            }
        }
    }
    (remote_timeout, remote_start_timeout)
}

/// Kahn's algorithm taking the lowest file index among the ready processes each step, so
/// independent processes keep their file order. `Err` holds one cycle (first node repeated
/// at the end).
pub(crate) fn topological_order(processes: &[Process]) -> Result<Vec<usize>, Vec<usize>> {
    let n = processes.len();
    let mut placed = vec![false; n];
    let mut order = Vec::with_capacity(n);
    while order.len() < n {
        let next = (0..n).find(|&i| !placed[i] && processes[i].after.iter().all(|&d| placed[d]));
        match next {
            Some(i) => {
                placed[i] = true;
                order.push(i);
            }
            None => return Err(find_cycle(processes, &placed)),
        }
    }
    Ok(order)
}

/// Follows unplaced dependencies from the first unplaced process until one repeats.
fn find_cycle(processes: &[Process], placed: &[bool]) -> Vec<usize> {
    let start = placed.iter().position(|p| !p).unwrap_or(0);
    let mut path = vec![start];
    let mut current = start;
    loop {
        let Some(&next) = processes[current].after.iter().find(|&&d| !placed[d]) else {
            return path;
        };
        if let Some(pos) = path.iter().position(|&p| p == next) {
            let mut cycle = path[pos..].to_vec();
            cycle.push(next);
            return cycle;
        }
        path.push(next);
        current = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn search_in(dir: &Path) -> BinarySearch {
        BinarySearch {
            beside: Some(dir.to_path_buf()),
            path: Vec::new(),
        }
    }

    fn setup(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let bin = dir.path().join("mod");
        std::fs::write(&bin, "#!/bin/sh\nexit 0\n").unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
        std::fs::write(dir.path().join("c.ron"), "()").unwrap();
        let launch = dir.path().join("l.ron");
        std::fs::write(&launch, text).unwrap();
        (dir, launch)
    }

    fn entry(name: &str, after: &str) -> String {
        format!("(name: \"{name}\", binary: \"mod\", config: \"c.ron\", after: [{after}]),\n")
    }

    #[test]
    fn lcm_routes_are_read_and_the_control_plane_is_never_routed() {
        let text = format!(
            "(name: \"t\", lcm_routes: {{\"EE_STATE\": \"udpm://239.255.76.67:7701?ttl=0\"}}, \
             processes: [\n{}])",
            entry("a", "")
        );
        let (dir, path) = setup(&text);
        let l = load(&path, &search_in(dir.path())).unwrap();
        let routes = l.lcm_routes.expect("routes");
        assert_eq!(
            routes.url_for("EE_STATE"),
            Some("udpm://239.255.76.67:7701?ttl=0")
        );
        let text = format!(
            "(name: \"t\", lcm_routes: {{\"MODULE_STATUS\": \"udpm://239.255.76.67:7701\"}}, \
             processes: [\n{}])",
            entry("a", "")
        );
        let (dir, path) = setup(&text);
        let errors = load(&path, &search_in(dir.path())).unwrap_err();
        assert!(
            errors[0].to_string().contains("lcm_routes.MODULE_STATUS"),
            "{}",
            errors[0]
        );
        let text = format!(
            "(name: \"t\", lcm_routes: {{\".*\": \"udpm://239.255.76.67:7701\"}}, processes: [\n{}])",
            entry("a", "")
        );
        let (dir, path) = setup(&text);
        let errors = load(&path, &search_in(dir.path())).unwrap_err();
        assert!(
            errors[0].to_string().contains("one channel name"),
            "{}",
            errors[0]
        );
        let (dir, path) = setup(&format!("(name: \"t\", processes: [\n{}])", entry("a", "")));
        assert!(
            load(&path, &search_in(dir.path()))
                .unwrap()
                .lcm_routes
                .is_none()
        );
    }

    #[test]
    fn order_is_topological_and_stable() {
        let text = format!(
            "(name: \"t\", processes: [\n{}{}{}{}])",
            entry("c", "\"b\""),
            entry("a", ""),
            entry("b", "\"a\""),
            entry("d", "")
        );
        let (dir, path) = setup(&text);
        let l = load(&path, &search_in(dir.path())).unwrap();
        let names: Vec<&str> = l
            .start_order
            .iter()
            .map(|&i| l.processes[i].name.as_str())
            .collect();
        assert_eq!(names, ["a", "b", "c", "d"]);
        assert_eq!(
            l.processes[0].config.as_deref(),
            Some(&*dir.path().join("c.ron"))
        );
        assert_eq!(l.processes[0].restart, Restart::Never);
        assert!(l.processes[0].required);
        assert_eq!(l.processes[0].ready_timeout, Duration::from_secs(10));
    }

    #[test]
    fn a_cycle_is_named_with_its_members() {
        let text = format!(
            "(name: \"t\", processes: [\n{}{}{}])",
            entry("a", "\"c\""),
            entry("b", "\"a\""),
            entry("c", "\"b\"")
        );
        let (dir, path) = setup(&text);
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        assert_eq!(errs.len(), 1, "{errs:?}");
        let e = errs[0].to_string();
        assert!(e.contains("dependency cycle: a → c → b → a"), "{e}");
        assert_eq!(errs[0].line, Some(2), "{e}");
    }

    #[test]
    fn rt_priority_is_a_fifo_priority_or_an_error_at_its_key() {
        let text = "(name: \"t\", processes: [\n\
                    (name: \"a\", binary: \"mod\", config: \"c.ron\", rt_priority: 50),\n\
                    (name: \"b\", binary: \"mod\", config: \"c.ron\"),\n])";
        let (dir, path) = setup(text);
        let l = load(&path, &search_in(dir.path())).unwrap();
        assert_eq!(l.processes[0].rt_priority, Some(50));
        assert_eq!(l.processes[1].rt_priority, None);
        let (dir, path) = setup(&text.replace("50", "120"));
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        let e = errs[0].to_string();
        assert!(
            e.contains("processes[0].rt_priority") && e.contains("1..=99"),
            "{e}"
        );
    }

    #[test]
    fn defaults_apply_and_overrides_win() {
        let text = "(name: \"t\", defaults: (ready_timeout: 2.5, restart: OnFailure(max: 3), \
                    required: false, stop_signal: SIGINT),\n processes: [\n\
                    (name: \"a\", binary: \"mod\", config: \"c.ron\"),\n\
                    (name: \"b\", binary: \"mod\", config: \"c.ron\", restart: Never, required: true, \
                    stop_timeout: 0.5),\n])";
        let (dir, path) = setup(text);
        let l = load(&path, &search_in(dir.path())).unwrap();
        let (a, b) = (&l.processes[0], &l.processes[1]);
        assert_eq!(a.ready_timeout, Duration::from_secs_f64(2.5));
        assert_eq!(a.restart, Restart::OnFailure { max: 3 });
        assert!(!a.required);
        assert_eq!(a.stop_signal, StopSignal::Int);
        assert_eq!(b.restart, Restart::Never);
        assert!(b.required);
        assert_eq!(b.stop_timeout, Duration::from_millis(500));
    }

    #[test]
    fn hardware_inheriting_a_restart_is_located_at_hardware() {
        let text = "(name: \"t\", defaults: (restart: OnFailure(max: 1)),\n processes: [\n\
                    (name: \"arm\", binary: \"mod\", config: \"c.ron\",\n hardware: true),\n])";
        let (dir, path) = setup(text);
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        assert_eq!(errs[0].key, "processes[0].hardware");
        assert_eq!(errs[0].line, Some(4));
        assert!(errs[0].message.contains("inherited"), "{}", errs[0]);
    }

    #[test]
    fn several_errors_are_all_reported() {
        let text = "(name: \"bad name\", processes: [\n\
                    (name: \"a\", binary: \"nope\", config: \"missing.ron\", ready_timeout: 0),\n\
                    (name: \"a\", binary: \"mod\", module: false),\n],\n exit_when: [Duration(-1)])";
        let (dir, path) = setup(text);
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        let keys: Vec<&str> = errs.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "name",
                "processes[0].binary",
                "processes[0].config",
                "processes[0].ready_timeout",
                "processes[1].name",
                "exit_when[0]"
            ],
            "{errs:#?}"
        );
    }

    #[test]
    fn every_duration_out_of_range_is_a_located_error() {
        // Each duration field of the format, with each value it must refuse.
        let fields = [
            (
                "defaults: (ready_timeout: V), ",
                "",
                "",
                "defaults.ready_timeout",
            ),
            (
                "defaults: (stop_timeout: V), ",
                "",
                "",
                "defaults.stop_timeout",
            ),
            ("", ", ready_timeout: V", "", "processes[0].ready_timeout"),
            ("", ", stop_timeout: V", "", "processes[0].stop_timeout"),
            ("", "", "Duration(V)", "exit_when[0]"),
            ("", "", "SimTime(V)", "exit_when[0]"),
        ];
        for (defaults, process, exit, key) in fields {
            let max = if exit.is_empty() { "3600" } else { "1000000" };
            for value in [
                "1e300",
                "inf",
                "NaN",
                "-1",
                "0",
                "1e20",
                &format!("{max}.5"),
            ] {
                let text = format!(
                    "(name: \"t\", {}\nprocesses: [(name: \"a\", binary: \"mod\", config: \"c.ron\"{})],\n\
                     exit_when: [{}])",
                    defaults.replace('V', value),
                    process.replace('V', value),
                    exit.replace('V', value)
                );
                let (dir, path) = setup(&text);
                let errs = load(&path, &search_in(dir.path())).unwrap_err();
                assert_eq!(errs.len(), 1, "{key} = {value}: {errs:?}");
                let e = &errs[0];
                assert_eq!(e.key, key, "{value}: {e}");
                assert!(
                    e.line.is_some() && e.column.is_some(),
                    "{key} = {value}: {e}"
                );
                assert!(
                    e.message.contains(&format!("must be in (0, {max}] s")),
                    "{key} = {value}: {e}"
                );
            }
            // The largest value allowed loads.
            let text = format!(
                "(name: \"t\", {}processes: [(name: \"a\", binary: \"mod\", config: \"c.ron\"{})], \
                 exit_when: [{}])",
                defaults.replace('V', max),
                process.replace('V', max),
                exit.replace('V', max)
            );
            let (dir, path) = setup(&text);
            assert!(load(&path, &search_in(dir.path())).is_ok(), "{key} = {max}");
        }
    }

    #[test]
    fn lcm_urls_are_checked_at_their_keys() {
        let text = format!(
            "(name: \"t\", lcm_url: \"garbage://%%%\",\n lcm_routes: {{\n\"EE_STATE\": \"udpm://10.0.0.1:7701\"}},\n\
             processes: [\n{}])",
            entry("a", "")
        );
        let (dir, path) = setup(&text);
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        assert_eq!(errs.len(), 2, "{errs:?}");
        assert_eq!((errs[0].key.as_str(), errs[0].line), ("lcm_url", Some(1)));
        assert!(
            errs[0].message.contains("unknown provider `garbage`"),
            "{}",
            errs[0]
        );
        assert_eq!(
            (errs[1].key.as_str(), errs[1].line),
            ("lcm_routes.EE_STATE", Some(3))
        );
        assert!(
            errs[1].message.contains("not a multicast group"),
            "{}",
            errs[1]
        );
    }

    #[test]
    fn a_fifo_as_launch_file_or_config_is_an_error_not_a_hang() {
        let (dir, path) = setup(&format!("(name: \"t\", processes: [\n{}])", entry("a", "")));
        let mkfifo = |p: &Path| {
            let _ = std::fs::remove_file(p);
            let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
            // SAFETY: mkfifo on a NUL-terminated path.
            assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
        };
        mkfifo(&dir.path().join("c.ron"));
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        assert_eq!(errs[0].key, "processes[0].config");
        assert!(errs[0].message.contains("a FIFO"), "{}", errs[0]);
        mkfifo(&path);
        let errs = load(&path, &search_in(dir.path())).unwrap_err();
        assert!(
            errs[0].message.contains("not a regular file (a FIFO)"),
            "{}",
            errs[0]
        );
    }

    #[test]
    fn a_binary_with_a_slash_is_relative_to_the_launch_file() {
        let text = "(name: \"t\", processes: [(name: \"s\", binary: \"./mod\", module: false)])";
        let (dir, path) = setup(text);
        let l = load(
            &path,
            &BinarySearch {
                beside: None,
                path: Vec::new(),
            },
        )
        .unwrap();
        assert_eq!(l.processes[0].binary, dir.path().join("mod"));
        assert!(l.processes[0].config.is_none());
    }

    fn across(hosts: &str, url: &str, extra: &str, a_host: &str) -> String {
        format!(
            "(name: \"t\", {url} {hosts} {extra} processes: [\n\
             (name: \"a\", binary: \"mod\", config: \"c.ron\"{a_host}),\n\
             (name: \"b\", binary: \"mod\", config: \"c.ron\", host: \"station\"),\n])"
        )
    }

    fn errors_of(text: &str) -> Vec<String> {
        let (dir, path) = setup(text);
        load(&path, &search_in(dir.path()))
            .map(|_| Vec::new())
            .unwrap_or_else(|errs| errs.iter().map(|e| e.to_string()).collect())
    }

    #[test]
    fn a_launch_across_hosts_names_a_host_for_every_process_and_a_bus_that_leaves_the_machine() {
        let url = "lcm_url: \"udpm://239.255.76.67:7667?ttl=1\",";
        let hosts = "hosts: [\"robot\", \"station\"],";
        let good = across(hosts, url, "remote_timeout: 4.0,", ", host: \"robot\"");
        let (dir, path) = setup(&good);
        let mut l = load(&path, &search_in(dir.path())).unwrap();
        assert_eq!(l.hosts, ["robot", "station"]);
        assert_eq!(l.remote_timeout, Duration::from_secs(4));
        assert_eq!(l.remote_start_timeout, DEFAULT_REMOTE_START_TIMEOUT);
        // --host picks this launcher's part; the machine's name when it is listed.
        l.select_host(Some("station"), "vm").unwrap();
        assert!(!l.is_local(0) && l.is_local(1));
        assert_eq!(l.remote_processes().collect::<Vec<_>>(), vec![0]);
        l.select_host(None, "robot").unwrap();
        assert!(l.is_local(0) && !l.is_local(1));
        for (flag, machine, want) in [
            (Some("lab"), "vm", "not a host of"),
            (None, "vm", "give --host NAME (this machine is `vm`)"),
        ] {
            let e = l.select_host(flag, machine).unwrap_err();
            assert!(e.contains(want), "{e}");
        }
        for (text, want) in [
            (across(hosts, url, "", ""), "process `a` needs `host`"),
            (
                across(hosts, url, "", ", host: \"lab\""),
                "unknown host `lab`",
            ),
            (
                across(hosts, "", "", ", host: \"robot\""),
                "names the bus they share: `lcm_url`",
            ),
            (
                across(
                    hosts,
                    "lcm_url: \"udpm://239.255.76.67:7667?ttl=0\",",
                    "",
                    ", host: \"robot\"",
                ),
                "ttl 0 never leaves this machine",
            ),
            (
                across(
                    hosts,
                    "lcm_url: \"udpm://239.255.76.67:7667\",",
                    "",
                    ", host: \"robot\"",
                ),
                "ttl 0 never leaves this machine",
            ),
            (
                across(hosts, "lcm_url: \"memq://\",", "", ", host: \"robot\""),
                "shares a udpm:// (multicast) URL",
            ),
            (
                across(hosts, url, "remote_timeout: 2.0,", ", host: \"robot\""),
                "key `remote_timeout`: 2 s: must be longer than 2.5 s",
            ),
            (
                across(hosts, url, "remote_timeout: inf,", ", host: \"robot\""),
                "key `remote_timeout`",
            ),
            (
                across(
                    "hosts: [\"robot\", \"station\", \"spare\"],",
                    url,
                    "",
                    ", host: \"robot\"",
                ),
                "no process runs on `spare`",
            ),
            (
                across("", url, "", ", host: \"robot\""),
                "a process names a host only in a file that lists its `hosts`",
            ),
            (
                across("", url, "remote_timeout: 5.0,", "").replace(", host: \"station\"", ""),
                "key `remote_timeout`: only in a launch across hosts",
            ),
        ] {
            let errs = errors_of(&text);
            assert!(
                errs.iter().any(|e| e.contains(want)),
                "want {want:?}: {errs:?}\n{text}"
            );
        }
        // A one-host file takes no --host.
        let (dir, path) = setup(&format!("(name: \"t\", processes: [\n{}])", entry("a", "")));
        let mut l = load(&path, &search_in(dir.path())).unwrap();
        l.select_host(None, "vm").unwrap();
        assert!(l.is_local(0));
        assert!(
            l.select_host(Some("robot"), "vm")
                .unwrap_err()
                .contains("names no hosts")
        );
    }
}
