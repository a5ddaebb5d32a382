//! The process side: command line, config loading, signals, and the `ppoll()` loop.

use std::os::fd::{AsRawFd, RawFd};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use clap::{CommandFactory, FromArgMatches, Parser};
use dualarm_config::overrides::{self, OVERRIDES_ENV, Override};
use dualarm_config::{ConfigError, FileSet};
use lcm::Lcm;

use crate::bus::{Bus, Routes};
use crate::identity::Identity;
use crate::runtime::{Outcome, Runtime, fault_before_start};
use crate::signals::{self, SignalFd, signal_name};
use crate::{Module, MonotonicClock, NoTools};

/// The run folder `dualarm launch` gives every process it starts (an absolute path): where a
/// process writes the files of its run beside its log (arm-io's candump log).
pub const RUN_DIR_ENV: &str = "DUALARM_RUN_DIR";

/// [`RUN_DIR_ENV`]: `None` when the process was not started by `dualarm launch`.
pub fn run_dir() -> Option<PathBuf> {
    std::env::var_os(RUN_DIR_ENV)
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
}

/// The flags every module takes (docs/architecture.md#module-contract).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// The module's config file (RON).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// LCM URL [default: $LCM_DEFAULT_URL, else udpm://239.255.76.67:7667?ttl=0].
    #[arg(long, value_name = "URL")]
    pub lcm_url: Option<String>,
    /// Load and validate the config only: errors on stderr, exit 0 if valid, 2 if not.
    #[arg(long)]
    pub check_config: bool,
    /// With --check-config: print every file the config read (itself, the scenario, the
    /// robot description, ...), one path per line on stdout.
    #[arg(long, requires = "check_config")]
    pub print_files: bool,
    /// Instance name for MODULE_STATUS and STACK_CONTROL targets [default: the module kind].
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// How time runs: lockstep (simulated time, driven by sim-arm's ticks) or realtime.
    #[arg(long, value_enum, env = "DUALARM_MODE", default_value = "lockstep")]
    pub mode: RunMode,
    /// The stack this module belongs to (a nonzero 64-bit integer; `dualarm launch` passes
    /// its own): messages of every other stack are dropped [default: $DUALARM_STACK_ID, else
    /// a random one: a stack of its own].
    #[arg(long, value_name = "ID", env = crate::identity::STACK_ID_ENV, value_parser = crate::identity::parse_stack_id)]
    pub stack_id: Option<i64>,
}

/// How time runs in the stack (docs/architecture.md#seq-and-time).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RunMode {
    /// Simulated time: status k, then the commands of seq k, then status k + 1.
    #[default]
    Lockstep,
    /// A fixed-rate timer on the monotonic clock; latest command wins.
    Realtime,
}

impl RunMode {
    pub fn as_str(self) -> &'static str {
        match self {
            RunMode::Lockstep => "lockstep",
            RunMode::Realtime => "realtime",
        }
    }
}

#[derive(Parser)]
#[command(
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli<A: clap::Args, T: clap::Subcommand> {
    #[command(flatten)]
    common: CommonArgs,
    #[command(flatten)]
    module: A,
    #[command(subcommand)]
    tool: Option<T>,
}

/// Initialises tracing once (`RUST_LOG`, default `info`, to stderr).
pub fn init_tracing() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_target(false)
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .try_init();
    });
}

/// Runs module `M` as this process and exits with its code.
pub fn run<M: Module>() -> ! {
    run_with_tools::<M, NoTools>(|tool| match tool {})
}

/// Like [`run`], for a binary that also has tool subcommands (`dualarm-kinematics fk ...`):
/// a subcommand runs `tools` instead of the module; its return value is the exit code.
pub fn run_with_tools<M: Module, T: clap::Subcommand>(tools: impl FnOnce(T) -> i32) -> ! {
    let bin = std::env::args()
        .next()
        .and_then(|a| {
            Path::new(&a)
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
        })
        .unwrap_or_else(|| M::KIND.to_string());
    // clap wants a static name; this runs once per process.
    let command = Cli::<M::Args, T>::command()
        .name(&*bin.leak())
        .about(M::ABOUT);
    let matches = command.get_matches();
    let cli = match Cli::<M::Args, T>::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    if let Some(tool) = cli.tool {
        init_tracing();
        std::process::exit(tools(tool));
    }
    std::process::exit(run_module::<M>(cli.common, cli.module))
}

/// Loads the module's config and everything it names, and validates it (`--check-config`).
pub fn load_setup<M: Module>(
    config: &Path,
    args: &M::Args,
) -> Result<(M::Setup, FileSet), ConfigError> {
    load_setup_with::<M>(config, args, Vec::new())
}

/// [`load_setup`] with `--set` overrides applied to the files as they are read (the
/// launcher's, from [`OVERRIDES_ENV`]); an error in a value they changed names the `--set`.
pub fn load_setup_with<M: Module>(
    config: &Path,
    args: &M::Args,
    overrides: Vec<Override>,
) -> Result<(M::Setup, FileSet), ConfigError> {
    let mut files = FileSet::with_overrides(overrides);
    let setup = load_setup_from::<M>(&mut files, config, args).map_err(|e| files.attribute(e))?;
    Ok((setup, files))
}

/// The overrides the launcher passed in [`OVERRIDES_ENV`] (none when it is unset).
fn overrides_from_env(config: &Path) -> Result<Vec<Override>, ConfigError> {
    match std::env::var(OVERRIDES_ENV) {
        Ok(text) => overrides::decode(&text).map_err(|e| ConfigError::file(config, e)),
        Err(_) => Ok(Vec::new()),
    }
}

/// [`load_setup`] through a given file set: with [`FileSet::from_texts`] a module is set up
/// from the texts a run recorded (LAUNCH_CONFIG) instead of the disk (`dualarm replay`).
pub fn load_setup_from<M: Module>(
    files: &mut FileSet,
    config: &Path,
    args: &M::Args,
) -> Result<M::Setup, ConfigError> {
    let (parsed, file) = files.load::<M::Config>(config)?;
    M::configure(parsed, args, &file, files)
}

fn run_module<M: Module>(common: CommonArgs, args: M::Args) -> i32 {
    init_tracing();
    let Some(config) = common.config else {
        eprintln!("error: --config FILE is required (see --help)");
        return 2;
    };
    let setup = match overrides_from_env(&config)
        .and_then(|overrides| load_setup_with::<M>(&config, &args, overrides))
    {
        Ok((setup, files)) => {
            if common.print_files {
                for f in files.files() {
                    println!("{}", f.path.display());
                }
            }
            setup
        }
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    if common.check_config {
        return 0;
    }
    // Before liblcm starts its receive thread, so that thread inherits the blocked mask
    // and the signals reach only our signalfd.
    // SIGPIPE ignored: a dead launcher pipe must not kill a driver before its safe state.
    // SAFETY: setting a signal disposition to SIG_IGN.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_IGN) };
    let signals = match SignalFd::install(&[libc::SIGINT, libc::SIGTERM, libc::SIGHUP]) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return 1;
        }
    };
    let name = common.name.unwrap_or_else(|| M::KIND.to_string());
    let _span = tracing::info_span!("module", name = %name).entered();
    let lcm = match Lcm::new(common.lcm_url.as_deref()) {
        Ok(l) => Rc::new(l),
        Err(e) => {
            tracing::error!("{e}");
            return 1;
        }
    };
    let routes = match Routes::from_env() {
        Ok(r) => r,
        Err(e) => {
            tracing::error!("{e}");
            return 2;
        }
    };
    let bus = Bus::new(lcm.clone(), &routes);
    let identity = Identity::new(common.stack_id);
    let mut rt = match Runtime::<M>::create(
        setup,
        name.clone(),
        identity.clone(),
        common.mode,
        bus,
        Rc::new(MonotonicClock),
    ) {
        Ok(rt) => rt,
        Err(Outcome::Fault(e)) => return fault_before_start(&lcm, &name, &identity, &e).code,
        Err(Outcome::Stop(_)) => return 0,
    };
    let own = if common.stack_id.is_some() {
        ""
    } else {
        " (a stack of its own: no --stack-id)"
    };
    if routes.is_empty() {
        tracing::info!(
            lcm_url = lcm.url(),
            mode = common.mode.as_str(),
            stack_id = identity.stack_id,
            instance = identity.instance,
            "started{own}"
        );
    } else {
        tracing::info!(
            lcm_url = lcm.url(),
            routes = %routes.to_env(),
            mode = common.mode.as_str(),
            stack_id = identity.stack_id,
            instance = identity.instance,
            "started{own}"
        );
    }
    rt.measure_busy();
    if let Err(outcome) = rt.start() {
        return rt.shutdown(outcome).code;
    }
    let outcome = event_loop(&mut rt, &signals);
    rt.shutdown(outcome).code
}

fn event_loop<M: Module>(rt: &mut Runtime<M>, signals: &SignalFd) -> Outcome {
    let sig_fd = signals.as_raw_fd();
    let mut lcm_fds: Vec<RawFd> = Vec::with_capacity(8);
    let mut pollfds: Vec<libc::pollfd> = Vec::with_capacity(8);
    let mut extra: Vec<RawFd> = Vec::with_capacity(8);
    loop {
        if let (Some(outcome), _) = rt.service() {
            return outcome;
        }
        extra.clear();
        extra.extend_from_slice(&rt.ctx.fds);
        // A subscription may open an instance of the routes at any time.
        lcm_fds.clear();
        rt.ctx.bus.extend_fds(&mut lcm_fds);
        // pollfds: the signal fd, the LCM fds, then the module's own.
        let first_extra = 1 + lcm_fds.len();
        signals::readable(
            std::iter::once(sig_fd)
                .chain(lcm_fds.iter().copied())
                .chain(extra.iter().copied()),
            &mut pollfds,
        );
        let wait = rt.next_deadline().saturating_duration_since(Instant::now());
        if let Err(err) = signals::ppoll(&mut pollfds, wait) {
            return Outcome::Fault(anyhow::anyhow!("ppoll: {err}"));
        }
        if pollfds[0].revents & libc::POLLIN != 0
            && let Some(sig) = signals.read()
        {
            return Outcome::Stop(signal_name(sig));
        }
        for (i, fd) in extra.iter().enumerate() {
            if pollfds[first_extra + i].revents & (libc::POLLIN | libc::POLLERR | libc::POLLHUP)
                != 0
                && let Err(e) = rt.module.on_fd(&mut rt.ctx, *fd)
            {
                return Outcome::Fault(e);
            }
        }
    }
}
