//! The processes of other hosts in a launch across hosts (docs/architecture.md#across-hosts),
//! as this launcher hears them: a module by its MODULE_STATUS with its name and its host
//! (pids of two machines can collide), a plain program by its launcher's LAUNCH_STATUS, and
//! how each ended by that LAUNCH_STATUS. Pure: [`RemoteWatch::observe`] takes the time and
//! what the bus said ([`BusStats`]) and returns what changed ([`Finding`]s); the supervisor
//! decides what they mean for the run.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use lcmtypes::dualarm::{LaunchStatus, ModuleStatus, ProcessStatus};

use crate::launch::file::{Launch, MISSING_AFTER};
use crate::monitor::BusStats;

/// How a remote process ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemoteEnd {
    /// 128 + n after signal n; 0 when only its MODULE_STATUS Stopped was heard.
    pub exit_code: i32,
    /// Its launcher says Failed (died while its run went on, or did not stop cleanly).
    pub failed: bool,
    pub error: String,
}

/// One process of another host.
#[derive(Debug, Clone, Default)]
struct RemoteProc {
    /// When a status of it (or, for a plain program, of its launcher) last arrived.
    heard: Option<Instant>,
    /// Heard Running at least once.
    running: bool,
    /// Reported missing and not heard since.
    missing: bool,
    ended: Option<RemoteEnd>,
    /// Every pid its MODULE_STATUS came with (on its host): a Faulted status of any counts.
    pids: Vec<i32>,
}

/// Another host's launcher.
#[derive(Debug, Clone, Default)]
struct RemoteHost {
    missing: bool,
    /// Its LAUNCH_STATUS said Stopping or Finished, with this reason.
    stopping: Option<String>,
}

/// What changed since the last [`RemoteWatch::observe`].
#[derive(Debug, Clone, PartialEq)]
pub enum Finding {
    /// Process `i` was heard Running for the first time.
    Running(usize),
    /// These processes of `host` (and its launcher, if `launcher`) went silent.
    Missing {
        host: String,
        names: Vec<String>,
        launcher: bool,
        silent: f64,
    },
    /// Heard again after `silent` seconds.
    Back {
        host: String,
        names: Vec<String>,
        silent: f64,
    },
    /// Process `i` ended.
    Ended(usize, RemoteEnd),
    /// The launcher of `host` is stopping its part of the run.
    Stopping { host: String, reason: String },
}

pub struct RemoteWatch {
    procs: BTreeMap<usize, RemoteProc>,
    hosts: BTreeMap<String, RemoteHost>,
}

fn host_of(launch: &Launch, i: usize) -> &str {
    launch.processes[i].host.as_deref().unwrap_or("")
}

impl RemoteWatch {
    pub fn new(launch: &Launch) -> RemoteWatch {
        let procs = launch
            .remote_processes()
            .map(|i| (i, RemoteProc::default()))
            .collect();
        let hosts = launch
            .hosts
            .iter()
            .filter(|h| launch.here.as_ref() != Some(h))
            .map(|h| (h.clone(), RemoteHost::default()))
            .collect();
        RemoteWatch { procs, hosts }
    }

    /// Whether process `i` (another host's) was heard Running.
    pub fn running(&self, i: usize) -> bool {
        self.procs.get(&i).is_some_and(|p| p.running)
    }

    pub fn ended(&self, i: usize) -> bool {
        self.procs.get(&i).is_some_and(|p| p.ended.is_some())
    }

    pub fn pids(&self, i: usize) -> &[i32] {
        self.procs.get(&i).map_or(&[], |p| p.pids.as_slice())
    }

    /// Every remote process heard Running (or ended after it).
    pub fn all_heard(&self) -> bool {
        self.procs.values().all(|p| p.running)
    }

    /// How long process `i` has been silent (`None`: never heard).
    pub fn silent(&self, i: usize, now: Instant) -> Option<Duration> {
        let p = self.procs.get(&i)?;
        p.heard.map(|t| now.saturating_duration_since(t))
    }

    /// Per host, the processes never heard Running.
    pub fn not_heard(&self, launch: &Launch) -> BTreeMap<String, Vec<String>> {
        let mut by_host: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (&i, p) in &self.procs {
            if !p.running && p.ended.is_none() {
                by_host
                    .entry(host_of(launch, i).to_string())
                    .or_default()
                    .push(launch.processes[i].name.clone());
            }
        }
        by_host
    }

    /// The first host with a required process silent for longer than `remote_timeout`: its
    /// processes silent then (every one missing, so a partition names them all, not only the
    /// first to time out), and the longest silence.
    pub fn lost(&self, launch: &Launch, now: Instant) -> Option<(String, Vec<String>, f64)> {
        let silent_over = |i: usize, limit: Duration| {
            self.procs[&i].ended.is_none() && self.silent(i, now).is_some_and(|s| s > limit)
        };
        let host = self
            .procs
            .keys()
            .copied()
            .find(|&i| launch.processes[i].required && silent_over(i, launch.remote_timeout))
            .map(|i| host_of(launch, i))?;
        let mut names = Vec::new();
        let mut longest: f64 = 0.0;
        for &i in self.procs.keys() {
            if host_of(launch, i) == host && silent_over(i, MISSING_AFTER) {
                names.push(launch.processes[i].name.clone());
                longest = longest.max(self.silent(i, now).map_or(0.0, |s| s.as_secs_f64()));
            }
        }
        Some((host.to_string(), names, longest))
    }

    /// The summary's state column for process `i`.
    pub fn label(&self, launch: &Launch, i: usize, now: Instant) -> String {
        let host = host_of(launch, i);
        let Some(p) = self.procs.get(&i) else {
            return String::new();
        };
        let state = match (&p.ended, p.running, self.silent(i, now)) {
            (Some(e), _, _) if e.failed => "Failed",
            (Some(_), _, _) => "Exited",
            (None, _, Some(s)) if s > launch.remote_timeout => "lost",
            (None, _, Some(s)) if s > MISSING_AFTER => "missing",
            (None, true, _) => "Running",
            (None, false, Some(_)) => "Starting",
            (None, false, None) => "not heard",
        };
        format!("{state} @{host}")
    }

    /// The progress line's part: per host, "station 2/2" or the silent processes.
    pub fn progress(&self, launch: &Launch, now: Instant) -> String {
        let mut parts = Vec::new();
        for host in self.hosts.keys() {
            let mine: Vec<usize> = self
                .procs
                .keys()
                .copied()
                .filter(|&i| host_of(launch, i) == host)
                .collect();
            let silent: Vec<&str> = mine
                .iter()
                .filter(|&&i| {
                    self.procs[&i].ended.is_none()
                        && self.silent(i, now).is_none_or(|s| s > MISSING_AFTER)
                })
                .map(|&i| launch.processes[i].name.as_str())
                .collect();
            let up = mine.iter().filter(|&&i| self.procs[&i].running).count();
            if silent.is_empty() {
                parts.push(format!("{host} {up}/{}", mine.len()));
            } else {
                parts.push(format!("{host}: {} not heard", silent.join(", ")));
            }
        }
        parts.join(" | ")
    }

    /// Takes in what the bus said since the last call.
    pub fn observe(&mut self, launch: &Launch, now: Instant, bus: &BusStats) -> Vec<Finding> {
        let mut findings = Vec::new();
        let mut back: BTreeMap<String, (Vec<String>, f64)> = BTreeMap::new();
        for (&i, p) in self.procs.iter_mut() {
            let spec = &launch.processes[i];
            let host = host_of(launch, i);
            let launcher = bus.launchers.get(host);
            let entry: Option<&ProcessStatus> =
                launcher.and_then(|l| l.status.processes.iter().find(|ps| ps.name == spec.name));
            let (heard, running) = if spec.module {
                match bus
                    .modules
                    .get(&spec.name)
                    .filter(|m| m.status.host == host)
                {
                    Some(m) => {
                        if !p.pids.contains(&m.status.pid) {
                            p.pids.push(m.status.pid);
                        }
                        (
                            Some(m.received),
                            m.status.state == ModuleStatus::STATE_RUNNING,
                        )
                    }
                    None => (None, false),
                }
            } else {
                (
                    entry.and(launcher.map(|l| l.received)),
                    entry.is_some_and(|e| e.state == ProcessStatus::STATE_RUNNING),
                )
            };
            if let Some(t) = heard
                && p.heard.is_none_or(|old| t > old)
            {
                if p.missing {
                    let silent = p.heard.map_or(0.0, |old| (t - old).as_secs_f64());
                    let e = back.entry(host.to_string()).or_default();
                    e.0.push(spec.name.clone());
                    e.1 = e.1.max(silent);
                    p.missing = false;
                }
                p.heard = Some(t);
            }
            if running && !p.running {
                p.running = true;
                findings.push(Finding::Running(i));
            }
            if p.ended.is_none() {
                let end = match entry {
                    Some(e)
                        if e.state == ProcessStatus::STATE_EXITED
                            || e.state == ProcessStatus::STATE_FAILED =>
                    {
                        Some(RemoteEnd {
                            exit_code: e.exit_code,
                            // Its launcher's judgement: ended by the stop signal it was
                            // sent (143) is Exited there, not Failed.
                            failed: e.state == ProcessStatus::STATE_FAILED,
                            error: e.last_error.clone(),
                        })
                    }
                    _ if spec.module
                        && p.running
                        && bus.modules.get(&spec.name).is_some_and(|m| {
                            m.status.host == host && m.status.state == ModuleStatus::STATE_STOPPED
                        }) =>
                    {
                        Some(RemoteEnd {
                            exit_code: 0,
                            failed: false,
                            error: "MODULE_STATUS Stopped".into(),
                        })
                    }
                    _ => None,
                };
                if let Some(end) = end {
                    p.ended = Some(end.clone());
                    findings.push(Finding::Ended(i, end));
                }
            }
        }
        for (host, (names, silent)) in back {
            findings.push(Finding::Back {
                host,
                names,
                silent,
            });
        }
        // Silence, per host: its processes and its launcher.
        for (host, h) in self.hosts.iter_mut() {
            let mut names = Vec::new();
            let mut silent_for: f64 = 0.0;
            for (&i, p) in self.procs.iter_mut() {
                if host_of(launch, i) != host || p.ended.is_some() || p.missing {
                    continue;
                }
                if let Some(t) = p.heard
                    && now.saturating_duration_since(t) > MISSING_AFTER
                {
                    p.missing = true;
                    names.push(launch.processes[i].name.clone());
                    silent_for = silent_for.max(now.saturating_duration_since(t).as_secs_f64());
                }
            }
            let launcher = bus.launchers.get(host);
            let launcher_silent =
                launcher.is_some_and(|l| now.saturating_duration_since(l.received) > MISSING_AFTER);
            let launcher_missing = launcher_silent && !h.missing;
            if launcher.is_some() && !launcher_silent {
                h.missing = false;
            }
            if launcher_missing {
                h.missing = true;
                silent_for = silent_for.max(
                    launcher
                        .map(|l| now.saturating_duration_since(l.received).as_secs_f64())
                        .unwrap_or(0.0),
                );
            }
            if !names.is_empty() || launcher_missing {
                findings.push(Finding::Missing {
                    host: host.clone(),
                    names,
                    launcher: launcher_missing,
                    silent: silent_for,
                });
            }
            if h.stopping.is_none()
                && let Some(l) = launcher
                && matches!(
                    l.status.state,
                    LaunchStatus::STATE_STOPPING | LaunchStatus::STATE_FINISHED
                )
            {
                let reason = if l.status.stop_reason.is_empty() {
                    "no reason given".to_string()
                } else {
                    l.status.stop_reason.clone()
                };
                h.stopping = Some(reason.clone());
                findings.push(Finding::Stopping {
                    host: host.clone(),
                    reason,
                });
            }
        }
        findings
    }
}
