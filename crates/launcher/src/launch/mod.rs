//! `dualarm launch`: validate the launch file, check every module's config, then run the
//! processes under the [`supervisor`] and print the summary.
//!
//! Layout: [`file`] (the RON format and its validation), [`check`] (`--check-config` of
//! every module, the config files for LAUNCH_CONFIG), [`supervisor`] (every decision of a
//! run, pure: start order, readiness, restarts, exit conditions, the stop sequence),
//! [`runner`] (the shell around it: the ppoll loop, spawning, signalling, reaping, the bus,
//! LAUNCH_STATUS and LAUNCH_CONFIG, the progress line), [`spawn`] (one child: command line,
//! process group, parent-death signal, output reader), [`signals`] (the launcher's
//! signalfd), [`survey`] (the bus heard before anything starts: one bus, one stack).

pub mod check;
pub mod file;
pub mod remote;
pub mod runner;
pub mod signals;
pub mod spawn;
pub mod supervisor;
pub mod survey;

use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use dualarm_config::FileSet;
use dualarm_config::overrides::{self, Override};
use module_kit::RunMode;
use module_kit::bus::Routes;

use crate::console::Console;
use crate::exit_codes;
use crate::launch::check::{CheckFailure, check_modules, config_files, speed_limits};
use crate::launch::file::{BinarySearch, Launch};
use crate::launch::runner::{RunSetup, Runner};
use crate::launch::signals::SignalFd;
use crate::launch::spawn::RunEnv;
use crate::paths::relative_to;
use crate::stack::StackChoice;
use crate::summary::render;

/// `dualarm launch` as parsed from the command line.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    pub file: PathBuf,
    /// Validate and check the module configs only.
    pub check: bool,
    pub lcm_url: Option<String>,
    pub mode: Option<RunMode>,
    pub record: Option<PathBuf>,
    /// `--record --channels REGEX`: only these channels (and the stack's own) recorded.
    pub record_channels: Option<crate::record::ChannelFilter>,
    pub quiet: bool,
    /// Parent of the per-run log folders.
    pub log_dir: PathBuf,
    /// The stack id of the launch (`--stack-id`, `--stack-id-from LOG`; else random).
    pub stack: StackChoice,
    /// `--set PROCESS.KEY.PATH=VALUE`, in the order given.
    pub sets: Vec<String>,
    /// `--host NAME`: the host of a launch across hosts this launcher runs.
    pub host: Option<String>,
}

/// Each `--set` as the override of one file ([`dualarm_config::overrides`]): the process
/// named, its config walked (into the files its keys name), the value checked to be one RON
/// value. Whether the value suits its key is the processes' own config check. Every bad
/// `--set` is reported, each naming itself.
fn resolve_sets(launch: &Launch, sets: &[String]) -> Result<Vec<Override>, Vec<String>> {
    let mut resolved: Vec<Override> = Vec::new();
    let mut errors = Vec::new();
    for spec in sets {
        let origin = format!("--set {spec}");
        let one = (|| {
            let (name, key, value) = overrides::split_set(spec)?;
            let process = launch
                .processes
                .iter()
                .find(|p| p.name == name)
                .ok_or_else(|| {
                    let names: Vec<&str> =
                        launch.processes.iter().map(|p| p.name.as_str()).collect();
                    format!(
                        "no process `{name}` in the launch file ({})",
                        names.join(", ")
                    )
                })?;
            let config = process
                .config
                .as_ref()
                .filter(|_| process.module)
                .ok_or_else(|| format!("process `{name}` is not a module with a config file"))?;
            // Earlier sets applied: a set that names another scenario is followed by later ones.
            let mut files = FileSet::with_overrides(resolved.clone());
            overrides::resolve(&mut files, config, key, value, &origin)
        })();
        match one {
            Ok(o) => resolved.push(o),
            Err(e) => errors.push(format!("{origin}: {e}")),
        }
    }
    if errors.is_empty() {
        Ok(resolved)
    } else {
        Err(errors)
    }
}

/// `--lcm-url`, else the file's, else `$LCM_DEFAULT_URL`, else liblcm's default; checked
/// (provider, form, options) without opening it. The error names where the URL came from.
fn lcm_url(opts: &LaunchOptions, launch: &Launch) -> Result<String, String> {
    match (&opts.lcm_url, &launch.lcm_url) {
        // The file's own is checked with the file (located at its key).
        (None, Some(u)) => Ok(u.clone()),
        // Across hosts the bus must leave the machine (the file's URL is checked so too).
        (Some(u), _) if !launch.hosts.is_empty() => file::across_hosts_url(u)
            .map(|()| u.clone())
            .map_err(|why| format!("--lcm-url {u}: {why}")),
        (flag, _) => crate::control::resolve_url(flag.as_deref()),
    }
}

/// The file's routes, else `$DUALARM_LCM_ROUTES` with every URL checked.
fn routes(launch: &Launch) -> Result<Routes, String> {
    if let Some(r) = &launch.lcm_routes {
        return Ok(r.clone());
    }
    let routes = Routes::from_env()?;
    for (channel, url) in routes.pairs() {
        lcm::check_url(url)
            .map_err(|e| format!("{}: route of `{channel}`: {e}", module_kit::bus::ROUTES_ENV))?;
    }
    Ok(routes)
}

/// `--mode`, else the file's, else `$DUALARM_MODE`, else lockstep.
fn mode(opts: &LaunchOptions, launch: &Launch) -> RunMode {
    opts.mode.or(launch.mode).unwrap_or_else(|| {
        match std::env::var("DUALARM_MODE").ok().as_deref() {
            Some("realtime") => RunMode::Realtime,
            _ => RunMode::Lockstep,
        }
    })
}

fn print_check_failures(failures: &[CheckFailure]) {
    for f in failures {
        eprintln!("error: {f}");
    }
    eprintln!(
        "error: {} module config(s) invalid: nothing was started",
        failures.len()
    );
}

/// Runs `dualarm launch` (or `--check`); returns the exit code.
pub fn main(opts: &LaunchOptions) -> anyhow::Result<i32> {
    // The flag is reported with the file's errors, not instead of them.
    let flag_error = opts
        .lcm_url
        .as_deref()
        .and_then(|u| lcm::check_url(u).err())
        .map(|e| format!("--lcm-url: {e}"));
    if let Some(e) = &flag_error {
        eprintln!("error: {e}");
    }
    let mut launch = match file::load(&opts.file, &BinarySearch::from_env()) {
        Ok(l) => l,
        Err(errors) => {
            for e in &errors {
                eprintln!("error: {e}");
            }
            return Ok(exit_codes::INVALID);
        }
    };
    if flag_error.is_some() {
        return Ok(exit_codes::INVALID);
    }
    // `--check` validates the whole file on any host; `--host` there only marks its part.
    let check_anywhere = opts.check && opts.host.is_none();
    if !check_anywhere
        && let Err(e) =
            launch.select_host(opts.host.as_deref(), &module_kit::identity::machine_name())
    {
        eprintln!("error: {e}");
        return Ok(exit_codes::INVALID);
    }
    let (lcm_url, routes) = match (lcm_url(opts, &launch), routes(&launch)) {
        (Ok(u), Ok(r)) => (u, r),
        (u, r) => {
            for e in [u.err(), r.err()].into_iter().flatten() {
                eprintln!("error: {e}");
            }
            return Ok(exit_codes::INVALID);
        }
    };
    let stack_id = match opts.stack.resolve() {
        Ok(id) => id,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok(exit_codes::INVALID);
        }
    };
    let overrides = match resolve_sets(&launch, &opts.sets) {
        Ok(o) => o,
        Err(errors) => {
            for e in &errors {
                eprintln!("error: {e}");
            }
            return Ok(exit_codes::INVALID);
        }
    };
    let mut env = RunEnv {
        lcm_url,
        mode: mode(opts, &launch),
        routes,
        stack_id,
        overrides,
        host: launch.here.clone(),
    };
    if opts.check {
        return check_only(&launch, &env);
    }
    // Before any thread exists (check threads, liblcm's, readers, the recorder).
    let signals = SignalFd::install()?;
    let files = match check_modules(&launch, &env) {
        Ok(f) => f,
        Err(failures) => {
            print_check_failures(&failures);
            return Ok(exit_codes::INVALID);
        }
    };
    if let Some(sig) = signals.stop_signal() {
        eprintln!(
            "interrupted by {} during the config checks: nothing was started",
            crate::summary::signal_name(sig)
        );
        return Ok(128 + sig);
    }
    let given = !matches!(opts.stack, StackChoice::Random);
    if let Some(code) = refuse_another_stack(&launch, &mut env, given)? {
        return Ok(code);
    }
    if let Some(sig) = signals.stop_signal() {
        eprintln!(
            "interrupted by {} while listening to the bus: nothing was started",
            crate::summary::signal_name(sig)
        );
        return Ok(128 + sig);
    }
    let files =
        config_files(&launch, &files, &env.overrides).context("reading the config files")?;
    let run_dir = create_run_dir(&opts.log_dir, &launch.name)?;
    let console = Console::global();
    let width = launch
        .processes
        .iter()
        .map(|p| p.name.len())
        .max()
        .unwrap_or(0);
    console.configure(opts.quiet, width);
    console.set_log(File::create(run_dir.join("launcher.log")).ok());
    console.line(&format!(
        "[dualarm] {}: {} processes on {} ({}), stack {}, logs in {}",
        launch.name,
        launch.processes.len(),
        env.lcm_url,
        env.mode.as_str(),
        env.stack_id,
        run_dir.display()
    ));
    for o in &env.overrides {
        console.line(&format!(
            "[dualarm] {}: {} `{}` = {}",
            o.origin,
            relative_to(&o.file, &launch.dir).display(),
            o.key,
            o.value
        ));
    }
    if !env.routes.is_empty() {
        console.line(&format!(
            "[dualarm] lcm_routes: {} channels on {} URLs of their own",
            env.routes.pairs().len(),
            env.routes.urls().len()
        ));
    }
    let speed_limits = speed_limits(&files);
    if speed_limits.is_none() {
        tracing::debug!("no robot description among the config files: joint speeds without limits");
    }
    let setup = RunSetup {
        env,
        run_dir: run_dir.clone(),
        record: opts.record.clone(),
        record_channels: opts.record_channels.clone(),
        quiet: opts.quiet,
        files,
        speed_limits,
    };
    let summary = Runner::new(&launch, setup, &signals)?.run()?;
    let text = render(&summary);
    console.line(text.trim_end());
    let _ = std::fs::write(run_dir.join("summary.txt"), &text);
    console.set_log(None);
    Ok(summary.exit_code)
}

/// One bus, one stack: another live stack on the launch's URL or a routed one refuses the
/// launch (exit 5), naming it. No override: two stacks on one bus command each other's arms.
/// A launcher across hosts joins the stack of its launch's other hosts instead
/// ([`crate::stack::join_across_hosts`]): `env.stack_id` becomes that stack's.
fn refuse_another_stack(
    launch: &Launch,
    env: &mut RunEnv,
    given: bool,
) -> anyhow::Result<Option<i32>> {
    let mut urls = vec![env.lcm_url.as_str()];
    for url in env.routes.urls() {
        if !urls.contains(&url) {
            urls.push(url);
        }
    }
    let Some(here) = launch.here.as_deref() else {
        let heard = survey::survey(&urls, survey::SURVEY_WINDOW, None)?;
        let others = heard.live_others(env.stack_id);
        if others.is_empty() {
            return Ok(None);
        }
        for other in &others {
            eprintln!(
                "error: another stack is live on the bus: {}",
                other.describe()
            );
        }
        let ids: Vec<String> = others.iter().map(|o| o.stack_id.to_string()).collect();
        eprintln!(
            "error: one bus, one stack: nothing was started; stop {} first (`dualarm stop \
             --stack-id {}`) or launch on another --lcm-url",
            if others.len() == 1 { "it" } else { "them" },
            ids.join("`, `dualarm stop --stack-id ")
        );
        return Ok(Some(exit_codes::ANOTHER_STACK));
    };
    let digest = crate::stack::launch_digest(launch.text.as_bytes());
    let identity = module_kit::identity::Identity::new(Some(env.stack_id));
    let claim = lcmtypes::dualarm::LaunchStatus {
        stack_id: env.stack_id,
        launch_name: launch.name.clone(),
        launch_path: launch.path.display().to_string(),
        launch_digest: digest.clone(),
        host: here.to_string(),
        pid: std::process::id() as i32,
        instance: identity.instance,
        state: lcmtypes::dualarm::LaunchStatus::STATE_STARTING,
        ..Default::default()
    };
    let heard = survey::survey(&urls, survey::SURVEY_WINDOW, Some(&claim))?;
    let me = crate::stack::HostLaunch {
        launch_name: &launch.name,
        launch_digest: &digest,
        host: here,
        candidate: env.stack_id,
        given,
    };
    match crate::stack::join_across_hosts(&heard, &me) {
        crate::stack::Join::Own => Ok(None),
        crate::stack::Join::Adopt { stack_id, hosts } => {
            eprintln!(
                "[dualarm] joining stack {stack_id} of {} (running on {})",
                launch.name,
                hosts.join(", ")
            );
            env.stack_id = stack_id;
            Ok(None)
        }
        crate::stack::Join::Refuse(reasons) => {
            for r in &reasons {
                eprintln!("error: {r}");
            }
            eprintln!("error: nothing was started on host {here}");
            Ok(Some(exit_codes::ANOTHER_STACK))
        }
    }
}

fn check_only(launch: &Launch, env: &RunEnv) -> anyhow::Result<i32> {
    let files = match check_modules(launch, env) {
        Ok(f) => f,
        Err(failures) => {
            print_check_failures(&failures);
            return Ok(exit_codes::INVALID);
        }
    };
    let order: Vec<&str> = launch
        .start_order
        .iter()
        .map(|&i| launch.processes[i].name.as_str())
        .collect();
    println!(
        "{}: valid: {} processes, start order {}; LCM {} ({})",
        launch.path.display(),
        launch.processes.len(),
        order.join(" → "),
        env.lcm_url,
        env.mode.as_str()
    );
    if !launch.hosts.is_empty() {
        let here = match &launch.here {
            Some(h) => format!("; this launcher: host {h}, starts {} of them", {
                (0..launch.processes.len())
                    .filter(|&i| launch.is_local(i))
                    .count()
            }),
            None => String::new(),
        };
        println!(
            "  across hosts {} (remote_timeout {} s){here}",
            launch.hosts.join(", "),
            launch.remote_timeout.as_secs_f64()
        );
    }
    for (i, p) in launch.processes.iter().enumerate() {
        let after: Vec<&str> = p
            .after
            .iter()
            .map(|&d| launch.processes[d].name.as_str())
            .collect();
        println!(
            "  {:<16} {}{}{}{}",
            p.name,
            p.host
                .as_ref()
                .map_or_else(String::new, |h| format!("@{h} ")),
            p.binary.display(),
            if after.is_empty() {
                String::new()
            } else {
                format!(" (after {})", after.join(", "))
            },
            if p.module { "" } else { " [plain program]" }
        );
        for f in &files[i] {
            println!("      reads {}", relative_to(f, &launch.dir).display());
        }
    }
    Ok(exit_codes::SUCCESS)
}

/// `YYYYmmdd-HHMMSS` in local time.
fn local_stamp() -> String {
    // SAFETY: time and localtime_r on stack values.
    unsafe {
        let t = libc::time(std::ptr::null_mut());
        let mut tm: libc::tm = std::mem::zeroed();
        libc::localtime_r(&t, &mut tm);
        format!(
            "{:04}{:02}{:02}-{:02}{:02}{:02}",
            tm.tm_year + 1900,
            tm.tm_mon + 1,
            tm.tm_mday,
            tm.tm_hour,
            tm.tm_min,
            tm.tm_sec
        )
    }
}

/// `<log_dir>/<stamp>-<name>`, with `-2`, `-3`, ... when two runs start in one second.
fn create_run_dir(log_dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(log_dir)
        .with_context(|| format!("creating the log folder {}", log_dir.display()))?;
    let base = format!("{}-{name}", local_stamp());
    for n in 1..1000 {
        let dir = if n == 1 {
            log_dir.join(&base)
        } else {
            log_dir.join(format!("{base}-{n}"))
        };
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(e).with_context(|| format!("creating {}", dir.display()));
            }
        }
    }
    anyhow::bail!(
        "{}: 999 run folders named {base}-* already",
        log_dir.display()
    )
}
