//! Starting one child: its command line and environment (the module contract), its own
//! process group, a parent-death signal, and a reader thread that prefixes and tees its
//! output.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, ChildStderr, ChildStdout, Command, Stdio};
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::Sender;
use dualarm_config::overrides::{self, OVERRIDES_ENV, Override};
use module_kit::RunMode;
use module_kit::bus::{ROUTES_ENV, Routes};

use crate::console::Console;
use crate::launch::file::Process;

/// What every child gets from the launcher.
#[derive(Debug, Clone)]
pub struct RunEnv {
    pub lcm_url: String,
    pub mode: RunMode,
    /// Channels on URLs of their own (`DUALARM_LCM_ROUTES`); empty: none.
    pub routes: Routes,
    /// The launch's stack: every process's (`--stack-id`, `DUALARM_STACK_ID`).
    pub stack_id: i64,
    /// `--set` overrides of config values (`DUALARM_CONFIG_SET`); empty: none.
    pub overrides: Vec<Override>,
    /// The launch host this launcher runs in a launch across hosts (`DUALARM_HOST`: the
    /// children's MODULE_STATUS `host`); `None`: one host, the machine's name.
    pub host: Option<String>,
}

/// The command for `p`: `--config <path> --lcm-url <url> --name <name> --mode <mode>
/// --stack-id <id>`, then its `args` (a plain program gets only its `args`).
/// `LCM_DEFAULT_URL`, `DUALARM_MODE`, `DUALARM_STACK_ID` (and `DUALARM_CONFIG_SET` with
/// `--set` overrides, `DUALARM_HOST` in a launch across hosts) are set, the rest of the
/// environment (`RUST_LOG`, ...) is inherited, then `env`.
pub fn command(p: &Process, run: &RunEnv, check_config: bool) -> Command {
    let mut cmd = Command::new(&p.binary);
    if p.module {
        if let Some(config) = &p.config {
            cmd.arg("--config").arg(config);
        }
        cmd.args(["--lcm-url", &run.lcm_url, "--name", &p.name])
            .args(["--mode", run.mode.as_str()])
            .args(["--stack-id", &run.stack_id.to_string()]);
        if check_config {
            cmd.args(["--check-config", "--print-files"]);
        }
    }
    cmd.args(&p.args)
        .env("LCM_DEFAULT_URL", &run.lcm_url)
        .env("DUALARM_MODE", run.mode.as_str())
        .env(module_kit::identity::STACK_ID_ENV, run.stack_id.to_string());
    if run.overrides.is_empty() {
        cmd.env_remove(OVERRIDES_ENV);
    } else {
        cmd.env(OVERRIDES_ENV, overrides::encode(&run.overrides));
    }
    match &run.host {
        Some(h) => cmd.env(module_kit::identity::HOST_ENV, h),
        None => cmd.env_remove(module_kit::identity::HOST_ENV),
    };
    if run.routes.is_empty() {
        cmd.env_remove(ROUTES_ENV);
    } else {
        cmd.env(ROUTES_ENV, run.routes.to_env());
    }
    cmd.envs(&p.env).stdin(Stdio::null());
    cmd
}

/// A started child.
pub struct Started {
    pub child: Child,
    pub pid: i32,
    pub spawned: Instant,
    pub reader: JoinHandle<()>,
}

/// Spawns `p` in its own process group with `PR_SET_PDEATHSIG = SIGTERM` and its output
/// going to the console and to `log` (appended), `DUALARM_RUN_DIR` the log's folder. Must be called from the launcher's main
/// thread: the parent-death signal fires when the *thread* that forked exits.
pub fn spawn(
    p: &Process,
    run: &RunEnv,
    log: &Path,
    attempt: u32,
    reader_done: Sender<i32>,
) -> std::io::Result<Started> {
    let mut cmd = command(p, run, false);
    // The run folder is the log's: a process writes its own run's files there (arm-io's candump).
    if let Some(dir) = log.parent().and_then(|d| std::path::absolute(d).ok()) {
        cmd.env(module_kit::process::RUN_DIR_ENV, dir);
    }
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0);
    // SAFETY: getpid() has no preconditions; taken before the fork.
    let launcher = unsafe { libc::getpid() };
    let rt_priority = p.rt_priority;
    // SAFETY: the closure runs between fork and exec and only makes async-signal-safe
    // calls (prctl, getppid, sigprocmask, sched_setscheduler).
    unsafe {
        cmd.pre_exec(move || {
            // Before exec, so every thread the program starts inherits it. Not allowed
            // (no CAP_SYS_NICE, a container's limit): the parent checks and warns.
            if let Some(prio) = rt_priority {
                let param = libc::sched_param {
                    sched_priority: prio,
                };
                libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
            }
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher died between fork and prctl: the signal would never come.
            if libc::getppid() != launcher {
                return Err(std::io::Error::other("the launcher exited during spawn"));
            }
            // The launcher blocks SIGINT/SIGTERM/SIGCHLD into its signalfd; a child must
            // start with the default mask.
            let mut empty: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut empty);
            libc::sigprocmask(libc::SIG_SETMASK, &empty, std::ptr::null_mut());
            Ok(())
        });
    }
    let mut file = OpenOptions::new().create(true).append(true).open(log)?;
    let mut child = cmd.spawn()?;
    let pid = child.id() as i32;
    // SAFETY: querying the scheduling policy of our own child.
    let policy = unsafe { libc::sched_getscheduler(pid) };
    if p.rt_priority.is_some() && policy >= 0 && policy != libc::SCHED_FIFO {
        tracing::warn!(
            "{}: rt_priority {} not applied (needs CAP_SYS_NICE or an RLIMIT_RTPRIO): it runs at the normal priority",
            p.name,
            p.rt_priority.unwrap_or(0)
        );
    }
    let _ = writeln!(
        file,
        "--- dualarm: {} start {} (pid {pid}): {:?}",
        p.name,
        attempt + 1,
        cmd
    );
    let (Some(stdout), Some(stderr)) = (child.stdout.take(), child.stderr.take()) else {
        return Err(std::io::Error::other("child pipes missing"));
    };
    let name = p.name.clone();
    let reader = std::thread::Builder::new()
        .name(format!("out-{name}"))
        .spawn(move || {
            read_output(&name, stdout, stderr, file);
            let _ = reader_done.send(pid);
        })?;
    Ok(Started {
        child,
        pid,
        spawned: Instant::now(),
        reader,
    })
}

/// Splits a stream into lines, keeping a partial last line until more comes.
struct Lines {
    pending: Vec<u8>,
    from_stderr: bool,
    open: bool,
}

impl Lines {
    fn emit(&mut self, name: &str, log: &mut File, eof: bool) {
        while let Some(nl) = self.pending.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = self.pending.drain(..=nl).collect();
            Self::one(name, log, self.from_stderr, &line[..line.len() - 1]);
        }
        if eof && !self.pending.is_empty() {
            let line = std::mem::take(&mut self.pending);
            Self::one(name, log, self.from_stderr, &line);
        }
    }

    fn one(name: &str, log: &mut File, from_stderr: bool, line: &[u8]) {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        let _ = log.write_all(line);
        let _ = log.write_all(b"\n");
        Console::global().child_line(name, from_stderr, &String::from_utf8_lossy(line));
    }
}

/// Reads both pipes until both reach end of file (the child and anything it forked closed them).
fn read_output(name: &str, mut stdout: ChildStdout, mut stderr: ChildStderr, mut log: File) {
    let mut streams = [
        Lines {
            pending: Vec::new(),
            from_stderr: false,
            open: true,
        },
        Lines {
            pending: Vec::new(),
            from_stderr: true,
            open: true,
        },
    ];
    let fds: [RawFd; 2] = [stdout.as_raw_fd(), stderr.as_raw_fd()];
    let mut buf = [0u8; 8192];
    while streams.iter().any(|s| s.open) {
        let mut pollfds: Vec<libc::pollfd> = fds
            .iter()
            .zip(&streams)
            .map(|(&fd, s)| libc::pollfd {
                fd: if s.open { fd } else { -1 },
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        // SAFETY: a valid array of two pollfds; negative fds are ignored by poll.
        let rc = unsafe { libc::poll(pollfds.as_mut_ptr(), 2, -1) };
        if rc < 0 {
            if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            break;
        }
        for (i, pfd) in pollfds.iter().enumerate() {
            if !streams[i].open || pfd.revents == 0 {
                continue;
            }
            let n = if i == 0 {
                stdout.read(&mut buf)
            } else {
                stderr.read(&mut buf)
            };
            match n {
                Ok(0) | Err(_) => {
                    streams[i].open = false;
                    streams[i].emit(name, &mut log, true);
                }
                Ok(n) => {
                    streams[i].pending.extend_from_slice(&buf[..n]);
                    streams[i].emit(name, &mut log, false);
                }
            }
        }
    }
    let _ = log.flush();
}

/// Sends `signal` to the process group `pgid` (= the child's pid). `false` if it is gone.
pub fn signal_group(pgid: i32, signal: i32) -> bool {
    // SAFETY: plain kill(2) on a negative pid (a process group).
    unsafe { libc::kill(-pgid, signal) == 0 }
}
