//! `dualarm`: parses the command line and dispatches to the crate of each command:
//! `dualarm_launcher` (launch and the operator commands, no module code), `dualarm_bus_tools`
//! (spy, demo, list, echo, hz) and `dualarm_offline` (replay, plot, export on recorded runs).

use std::path::PathBuf;

use clap::{Args, CommandFactory, Parser, Subcommand, ValueEnum};
use dualarm_bus_tools::{demo, spy, topic};
use dualarm_launcher::control::{self, Command as ControlCommand, ControlOptions};
use dualarm_launcher::launch::{self, LaunchOptions};
use dualarm_launcher::stack::StackChoice;
use dualarm_launcher::{bench, console, status};
use dualarm_offline::{config_diff, export, plot, replay};
use module_kit::RunMode;

#[derive(Parser)]
#[command(
    name = "dualarm",
    version,
    about = "The dualarm stack: launch, operate and inspect dual-arm NF-PPC runs"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    Lockstep,
    Realtime,
}

const LAUNCH_HELP: &str = "\
Starts the processes of a launch file in dependency order, supervises them, ends the run
on its exit_when conditions, stops in reverse start order and prints a summary.

Launch file (RON):
  (
    name: \"thesis-sim\",
    lcm_url: \"udpm://239.255.76.67:7667?ttl=0\",   // optional; --lcm-url overrides
    mode: Lockstep,                                // optional: Lockstep | Realtime; --mode overrides
    defaults: (ready_timeout: 10.0, stop_signal: SIGTERM, stop_timeout: 5.0,
               restart: Never /* or OnFailure(max: 3) */, required: true),
    processes: [
      (name: \"kinematics\", binary: \"dualarm-kinematics\",   // beside dualarm, then PATH;
                                                            // a path with / is relative to the file
       config: \"../config/kinematics/thesis-sim.ron\",       // relative to the launch file
       args: [], env: {}, after: [], hardware: false,
       module: true,   // false: a plain program (no contract flags, ready once spawned)
       /* ready_timeout, stop_signal, stop_timeout, restart, required */),
    ],
    exit_when: [GoalReached, Duration(30.0), Fault],   // also SimTime(seconds)
  )
Modules get --config FILE --lcm-url URL --name NAME --mode MODE --stack-id ID, then args;
environment LCM_DEFAULT_URL, DUALARM_MODE, DUALARM_STACK_ID, plus env. The stack id is
random per launch (--stack-id forces one, --stack-id-from LOG takes a recorded run's): every
process drops the messages of other stacks. Logs: <log-dir>/<YYYYmmdd-HHMMSS>-<name>/.

Exit codes:
  0    success: goal reached, a time limit without GoalReached, every process exited 0
  1    a process died, was not ready in time, could not start, faulted, or did not stop cleanly
  2    invalid launch file or module config (nothing was started)
  3    time limit reached without reaching the goal (GoalReached listed)
  4    stopped by an operator (dualarm stop)
  5    another stack is live on the bus (its URL or a routed one): nothing was started
  130  Ctrl-C (SIGINT); 143 SIGTERM; 129 SIGHUP";

#[derive(Subcommand)]
enum Command {
    /// Run a launch file (or only check it with --check).
    #[command(long_about = LAUNCH_HELP)]
    Launch {
        /// The launch file (RON).
        file: PathBuf,
        /// Validate the launch file and run every module's --check-config; start nothing.
        #[arg(long)]
        check: bool,
        /// LCM URL [default: the file's lcm_url, else $LCM_DEFAULT_URL, else liblcm's].
        #[arg(long, value_name = "URL")]
        lcm_url: Option<String>,
        /// How time runs [default: the file's mode, else $DUALARM_MODE, else lockstep].
        #[arg(long, value_enum)]
        mode: Option<Mode>,
        /// Record every channel to this LCM log (readable by lcm-logplayer).
        #[arg(long, value_name = "FILE.lcmlog")]
        record: Option<PathBuf>,
        /// With --record: only the channels whose whole name this regex matches, plus
        /// LAUNCH_CONFIG, LAUNCH_STATUS, MODULE_STATUS and STACK_CONTROL (always recorded:
        /// replay, summary and export need them).
        #[arg(long, value_name = "REGEX", requires = "record",
              value_parser = dualarm_launcher::record::ChannelFilter::parse)]
        channels: Option<dualarm_launcher::record::ChannelFilter>,
        /// No progress line and no child output on the terminal (still in the run's logs).
        #[arg(long, short)]
        quiet: bool,
        /// Folder of the per-run log folders.
        #[arg(long, value_name = "DIR", default_value = "runs")]
        log_dir: PathBuf,
        /// The launch's stack id (a nonzero 64-bit integer) [default: a random one].
        #[arg(long, value_name = "ID", value_parser = module_kit::identity::parse_stack_id, allow_negative_numbers = true)]
        stack_id: Option<i64>,
        /// The stack id of the run recorded in this log (a replay of it through the bus).
        #[arg(long, value_name = "LOG", conflicts_with = "stack_id")]
        stack_id_from: Option<PathBuf>,
        /// Change one config value for this run (repeatable): the path walks PROCESS's config
        /// and follows keys that name another file (`planner.scenario.planner.gains.gain_k=0.1`
        /// changes the scenario's gain for every process reading it). VALUE is RON. Recorded
        /// in LAUNCH_CONFIG; invalid keys or values exit 2 naming the --set.
        #[arg(long = "set", value_name = "PROCESS.KEY.PATH=VALUE")]
        set: Vec<String>,
        /// A launch across hosts (a file with `hosts`): start this host's processes only and
        /// join the other hosts' launchers as one stack. Default: this machine's name, if the
        /// file lists it.
        #[arg(long, value_name = "NAME")]
        host: Option<String>,
    },
    /// Stop the stack (STACK_CONTROL stop) and wait for the launcher to finish.
    Stop(ControlArgs),
    /// Hold every module (zero motion, keep state).
    Hold(ControlArgs),
    /// Resume after a hold.
    Resume(ControlArgs),
    /// Reset (a new run; clears latched faults where the module agrees).
    Reset(ControlArgs),
    /// Show the launched processes and every module's status.
    Status {
        /// Refresh every second until interrupted.
        #[arg(long)]
        watch: bool,
        /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
        #[arg(long, value_name = "URL")]
        lcm_url: Option<String>,
        /// Only this stack [default: every stack heard, each apart].
        #[arg(long, value_name = "ID", allow_negative_numbers = true)]
        stack_id: Option<i64>,
    },
    /// Pipeline benchmarks: lockstep throughput and real-time latency of the stack next to a
    /// bare relay graph (launch/bench/), medians over the runs; or a soak (--soak).
    #[command(long_about = BENCH_HELP)]
    Bench(BenchArgs),
    /// Publish one message of every stack type over LCM and decode it back (installation check).
    Demo {
        /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
        #[arg(long)]
        lcm_url: Option<String>,
    },
    /// lcm-spy with the stack's types on its classpath (or --check: headless decode report).
    #[command(long_about = spy_help())]
    Spy {
        /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
        #[arg(long, value_name = "URL")]
        lcm_url: Option<String>,
        /// No window: listen for --seconds, then report every channel with its type and how
        /// many messages failed to decode; exit 1 if any did or a type was not found.
        #[arg(long)]
        check: bool,
        /// How long --check listens.
        #[arg(long, value_name = "N", default_value_t = 3.0, requires = "check")]
        seconds: f64,
        /// Print the classpath (lcm.jar, the stack's types, jchart2d) and exit.
        #[arg(long, conflicts_with = "check")]
        classpath: bool,
    },
    /// Channels heard on the bus: type, message count and rate, publishers, stack, undecodable
    /// messages (like `ros2 topic list -v`).
    List {
        /// How long to listen, seconds, in (0, 3600].
        #[arg(long, value_name = "SECONDS", default_value = "2", allow_hyphen_values = true,
              value_parser = seconds_in(LISTEN_RANGE))]
        seconds: std::time::Duration,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// Prints the messages of a channel as text (a field per line) or JSON (like `ros2 topic
    /// echo`); undecodable messages are counted on stderr.
    Echo {
        /// The channel (exact name).
        channel: String,
        /// Only this part of each message: `arms[0].position`, `arms.0.position`, `seq`.
        #[arg(long, value_name = "PATH")]
        field: Option<String>,
        /// Stop after this many messages [default: never].
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        count: Option<u64>,
        /// One JSON object per line instead of text (non-finite numbers as null).
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// The rate of a channel with the min/max/std dev of its period, once a second (like
    /// `ros2 topic hz`), per stack.
    Hz {
        /// The channel (exact name).
        channel: String,
        /// Messages the statistics are taken over (the latest).
        #[arg(long, value_name = "N", default_value_t = 1000, value_parser = clap::value_parser!(u64).range(2..=1_000_000))]
        window: u64,
        /// Stop after this many messages [default: never].
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        count: Option<u64>,
        /// Stop after this long, seconds, in (0, 3600] [default: never].
        #[arg(long, value_name = "SECONDS", allow_hyphen_values = true,
              value_parser = seconds_in(LISTEN_RANGE))]
        seconds: Option<std::time::Duration>,
        #[command(flatten)]
        bus: BusArgs,
    },
    /// Figures of a recorded run as PNG and SVG: paths, formation error in its bounds,
    /// joints with limits, planner, loop timing.
    Plot {
        /// A log written by `dualarm launch --record`.
        #[arg(value_name = "FILE.lcmlog")]
        log: PathBuf,
        /// Output folder [default: <log stem>-plots beside the log].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// The planner run to plot (PLANNER_STATUS run: 0 for the first, +1 at every reset)
        /// [default: the last].
        #[arg(long, value_name = "N", value_parser = plot::parse_run, allow_hyphen_values = true)]
        run: Option<i32>,
        /// Only these figures, comma-separated: paths, formation, joints, planner, links,
        /// timing [default: every one the run has].
        #[arg(long, value_name = "LIST", value_parser = plot::parse_figures)]
        figures: Option<plot::FigureList>,
        /// Every figure's size in pixels, e.g. 1600x1200 [default: each figure's own].
        #[arg(long, value_name = "WxH", value_parser = plot::parse_size, allow_hyphen_values = true)]
        size: Option<(u32, u32)>,
    },
    /// Feed a log's EE_STATEs through the planner and joint-resolution with the recorded
    /// configuration and compare with the recorded commands (exit 1 on a mismatch).
    #[command(long_about = REPLAY_HELP)]
    Replay {
        /// A log written by `dualarm launch --record`.
        #[arg(value_name = "FILE.lcmlog")]
        log: PathBuf,
        /// Largest |difference| of a floating-point field that still matches (0:
        /// bit-identical, for lockstep logs); integers, flags and texts must be equal.
        #[arg(long, value_name = "X", default_value_t = 0.0)]
        tolerance: f64,
        /// Compare with the answers recorded in this log (e.g. launch/replay.ron fed by
        /// lcm-logplayer) instead of running the modules in process.
        #[arg(long, value_name = "OTHER.lcmlog")]
        against: Option<PathBuf>,
    },
    /// The configurations two recorded runs read, compared key by key (exit 0 the same, 1
    /// different).
    ConfigDiff {
        /// Run A's log.
        #[arg(value_name = "LOG_A")]
        log_a: PathBuf,
        /// Run B's log.
        #[arg(value_name = "LOG_B")]
        log_b: PathBuf,
    },
    /// One CSV file per channel and its units (one column naming rule: docs/formats.md),
    /// and/or an MCAP file for Foxglove (every channel of the run's stack as JSON, and the 3-D
    /// scene).
    #[command(group(clap::ArgGroup::new("output").required(true).multiple(true).args(["csv", "mcap"])))]
    Export {
        /// An LCM log.
        #[arg(value_name = "FILE.lcmlog")]
        log: PathBuf,
        /// CSV output folder (created).
        #[arg(long, value_name = "DIR")]
        csv: Option<PathBuf>,
        /// Only the channels whose whole name this regex matches.
        #[arg(long, value_name = "REGEX", value_parser = export::parse_regex)]
        channels: Option<export::Regex>,
        /// Only the columns whose name this regex matches anywhere (log_utime stays).
        #[arg(long, value_name = "REGEX", value_parser = export::parse_regex)]
        fields: Option<export::Regex>,
        /// MCAP output file (replaced).
        #[arg(long, value_name = "FILE.mcap")]
        mcap: Option<PathBuf>,
        /// Scenes per second of log time in the MCAP file.
        #[arg(long, value_name = "HZ", default_value_t = 30.0, requires = "mcap")]
        rate: f64,
    },
    /// A live Foxglove bridge: every stack channel as JSON with its schema, and the 3-D scene
    /// of both arms, on a Foxglove WebSocket server (open ws://HOST:PORT in Foxglove). It
    /// runs at nice +10 (the stack goes first) and decodes only what a viewer subscribed to.
    Foxglove {
        /// The WebSocket port.
        #[arg(long, default_value_t = 8765)]
        port: u16,
        /// The address the server listens on.
        #[arg(long, default_value = "0.0.0.0")]
        host: String,
        /// The launch's LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default]; the
        /// launch's lcm_routes URLs are learnt from its LAUNCH_CONFIG.
        #[arg(long, value_name = "URL")]
        lcm_url: Option<String>,
        /// Channel updates and scenes sent per second (the newest of each).
        #[arg(long, value_name = "HZ", default_value_t = 30.0)]
        rate: f64,
        /// Only this stack [default: the stack of the newest LAUNCH_CONFIG heard].
        #[arg(long, value_name = "ID", value_parser = module_kit::identity::parse_stack_id, allow_negative_numbers = true)]
        stack_id: Option<i64>,
        /// Stop after this many seconds [default: at Ctrl-C].
        #[arg(long, value_name = "S")]
        seconds: Option<f64>,
    },
    /// Shell completions for dualarm on stdout, e.g. `dualarm completions bash >
    /// ~/.local/share/bash-completion/completions/dualarm`, `dualarm completions zsh >
    /// ~/.zfunc/_dualarm`, `dualarm completions fish > ~/.config/fish/completions/dualarm.fish`.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: CompletionShell,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum CompletionShell {
    Bash,
    Zsh,
    Fish,
}

/// The completion script of `shell` for every subcommand and flag of `dualarm`.
fn completions(shell: CompletionShell, out: &mut dyn std::io::Write) {
    let shell = match shell {
        CompletionShell::Bash => clap_complete::Shell::Bash,
        CompletionShell::Zsh => clap_complete::Shell::Zsh,
        CompletionShell::Fish => clap_complete::Shell::Fish,
    };
    clap_complete::generate(shell, &mut Cli::command(), "dualarm", out);
}

/// `dualarm spy --help`: the cache's location from the code that chooses it.
fn spy_help() -> String {
    format!(
        "\
Generates the Java classes of lcmtypes/*.lcm with lcm-gen, compiles them against
/usr/share/java/lcm.jar and starts lcm.spy.Spy with them on the classpath (plus
/usr/share/java/jchart2d.jar when installed, for the field viewer's charts); {}

--check does the same headless: it decodes every message heard for --seconds with the class
lcm-spy's LCMTypeDatabase finds for its fingerprint and prints, per channel, the type, the
message count and the undecodable count. Exit 0 when every message decoded, 1 otherwise or
when nothing was heard.",
        spy::CACHE_LOCATION
    )
}

const REPLAY_HELP: &str = "\
Runs the planner's and joint-resolution's module code (in process, memq://, manual clock)
with the configuration recorded in the log's LAUNCH_CONFIG, feeds them the recorded EE_STATE
messages in order (and STACK_CONTROL at its place, so holds and resets replay too), and
compares their EE_VELOCITY_COMMAND, PLANNER_STATUS, <ARM>_COMMAND and RESOLUTION_STATUS with
the recorded ones: the first answer of every seq (later answers, i.e. retries and the safe
zero of a module's stop, and states first seen while the run was being stopped are counted,
not compared). host_utime (a wall clock) is ignored. Prints per channel the number compared,
missing, extra and differing, the largest difference of a floating-point field with its seq
and field, and the first integer, flag or text field that differs.

Exit codes: 0 every answer reproduced within --tolerance (0 by default: a lockstep log must
replay bit-identically), 1 a mismatch, 2 the log cannot be replayed (no LAUNCH_CONFIG, no
planner, a recorded config that does not load).";

/// How long `list` and `hz` listen.
const LISTEN_RANGE: dualarm_config::SecondsRange = dualarm_config::SecondsRange::positive(3600.0);

/// The bus of `list`, `echo` and `hz`.
#[derive(Args)]
struct BusArgs {
    /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
    #[arg(long, value_name = "URL")]
    lcm_url: Option<String>,
    /// Only this stack [default: every stack heard, each shown with its id].
    #[arg(long, value_name = "ID", allow_negative_numbers = true)]
    stack_id: Option<i64>,
}

#[derive(Args)]
struct ControlArgs {
    /// Why (shown in every module's log and in the launcher's summary).
    #[arg(long, default_value = "")]
    reason: String,
    /// Only this module (its launch name) [default: every module].
    #[arg(long, value_name = "NAME")]
    target: Option<String>,
    /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
    #[arg(long, value_name = "URL")]
    lcm_url: Option<String>,
    /// stop: how long to wait for the launcher to finish, in seconds, (0, 3600] [default:
    /// 30]. Read after the stop went out: a wrong value is reported then (exit 2).
    #[arg(long, value_name = "SECONDS", allow_hyphen_values = true)]
    timeout: Option<String>,
    /// The stack commanded (`dualarm status` shows it). Without it (or 0) a stop goes to
    /// every stack on the bus, and hold, resume and reset to the one live stack heard on it
    /// within 1.5 s (none or several: exit 2, naming them, nothing sent).
    #[arg(long, value_name = "ID", allow_negative_numbers = true)]
    stack_id: Option<i64>,
}

const BENCH_HELP: &str = "\
Pipeline benchmarks: lockstep throughput and real-time latency of the stack next to a bare
relay graph (launch/bench/), medians over the runs.

Soak (--soak SECONDS, instead of the benchmarks): launch/bench/stack-realtime.ron in real
time at 1 kHz for SECONDS, in windows of --soak-window (60 s by default; SECONDS must be a
whole number of at least two windows). One line per window, as it ends:
  window  round trips   lost   p50 µs   p99 µs   max µs  kinematics        planner ...
       1       119998      0      312      548     2210  7.902 (+0.000)    9.113 (+0.000) ...
sim-arm's round trips of the window (status x arm pairs answered; MODULE_STATUS rt_win_*),
those lost (not answered within 1 s), their p50/p99/max in µs, and each process's RSS in MiB
(VmRSS, /proc) with its change since window 1; the launcher is a column too. Then the whole
run's figures, the RSS drift per process (largest growth after window 1 / at the end) and
the verdict line.

Exit codes: 0 done (a soak: no round trip lost, no RSS growth above 1 MiB after window 1);
1 a soak that lost a round trip or grew, or a run that failed; 2 invalid options;
130 (128 + the signal) interrupted by Ctrl-C, SIGTERM or SIGHUP: the run in progress is
stopped first.";

/// A number of seconds in `range` (the flag's name is in clap's error).
fn seconds_in(
    range: dualarm_config::SecondsRange,
) -> impl Fn(&str) -> Result<std::time::Duration, String> + Clone + Send + Sync + 'static {
    move |text| range.parse(text)
}

#[derive(Args)]
struct BenchArgs {
    /// Runs of each graph (alternating stack and relay); medians over them.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Throughput window per run, seconds, in (0, 500].
    #[arg(long, value_name = "SECONDS", default_value = "5", allow_hyphen_values = true,
          value_parser = seconds_in(bench::SECONDS_RANGE))]
    seconds: std::time::Duration,
    /// Length of each real-time latency run, seconds, in (0, 3500].
    #[arg(long, value_name = "SECONDS", default_value = "60", allow_hyphen_values = true,
          value_parser = seconds_in(bench::LATENCY_SECONDS_RANGE))]
    latency_seconds: std::time::Duration,
    /// Seconds from every process Running to the throughput window, in [0, 60].
    #[arg(long, value_name = "SECONDS", default_value = "1", allow_hyphen_values = true,
          value_parser = seconds_in(bench::WARMUP_RANGE))]
    warmup: std::time::Duration,
    /// Only one of the two benchmarks.
    #[arg(long, value_enum)]
    only: Option<BenchKind>,
    /// Soak instead of the benchmarks: the real-time stack at 1 kHz for this long, in (0,
    /// 3500] s; a line per --soak-window; exit 1 on a lost round trip or more than 1 MiB of
    /// RSS growth of a process after the first window (see --help).
    #[arg(long, value_name = "SECONDS", allow_hyphen_values = true,
          value_parser = seconds_in(dualarm_launcher::soak::SOAK_RANGE),
          conflicts_with_all = ["only", "runs", "seconds", "latency_seconds", "warmup"])]
    soak: Option<std::time::Duration>,
    /// The soak's window, seconds, in [2, 1750]: its lines, and the RSS baseline (the end of
    /// the first window).
    #[arg(long, value_name = "SECONDS", default_value = "60", allow_hyphen_values = true,
          value_parser = seconds_in(dualarm_launcher::soak::WINDOW_RANGE), requires = "soak")]
    soak_window: std::time::Duration,
    /// Folder of the bench launch files.
    #[arg(long, value_name = "DIR", default_value = "launch/bench")]
    launch_dir: PathBuf,
    /// Transports: everything on --lcm-url, each pipeline link on a port of its own
    /// (lcm_routes, ports URL+1..URL+4), or both [default: both; a soak: one-url].
    #[arg(long, value_enum)]
    transport: Option<BenchTransport>,
    /// LCM URL of the runs (a port of their own by default).
    #[arg(
        long,
        value_name = "URL",
        default_value = "udpm://239.255.76.67:7690?ttl=0"
    )]
    lcm_url: String,
    /// Folder of the runs' log folders.
    #[arg(long, value_name = "DIR", default_value = "runs/bench")]
    log_dir: PathBuf,
    /// Throughput of the lockstep stack alone against beside `dualarm foxglove` (alternating
    /// runs, medians compared) instead of stack against relay; the latency benchmark is not run.
    #[arg(long, conflicts_with_all = ["soak", "only"])]
    with_foxglove: bool,
    /// With --with-foxglove: also beside the bridge with a viewer connected (the bench's own
    /// WebSocket client, subscribed to every channel): the bridge then decodes and sends.
    #[arg(long, requires = "with_foxglove")]
    foxglove_viewer: bool,
    /// With --with-foxglove: one stack run per transport, the cases taking turns in its
    /// windows (the bridge started and stopped for each of its windows) instead of a stack
    /// per window: neighbouring windows share the machine's state, steadier on a shared VM.
    /// Every window must fit in the bench stack's 600 s.
    #[arg(long, requires = "with_foxglove")]
    interleave: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum BenchTransport {
    OneUrl,
    PerLink,
    Both,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum BenchKind {
    Throughput,
    Latency,
}

fn bench_command(a: BenchArgs) -> anyhow::Result<i32> {
    let transports = match (a.transport, a.soak.is_some()) {
        (Some(BenchTransport::Both), true) => {
            eprintln!("error: a soak runs on one transport: --transport one-url or per-link");
            return Ok(2);
        }
        (None | Some(BenchTransport::Both), false) => vec![false, true],
        (None | Some(BenchTransport::OneUrl), _) => vec![false],
        (Some(BenchTransport::PerLink), _) => vec![true],
    };
    let opts = bench::BenchOptions {
        runs: a.runs,
        seconds: a.seconds.as_secs_f64(),
        latency_seconds: a.latency_seconds.as_secs_f64(),
        warmup: a.warmup.as_secs_f64(),
        throughput: a.only != Some(BenchKind::Latency),
        latency: a.only != Some(BenchKind::Throughput) && !a.with_foxglove,
        launch_dir: a.launch_dir,
        lcm_url: a.lcm_url,
        transports,
        log_dir: a.log_dir,
        soak: a.soak.map(|length| bench::SoakOptions {
            length,
            window: a.soak_window,
        }),
        with_foxglove: a.with_foxglove,
        foxglove_viewer: a.foxglove_viewer,
        foxglove_interleave: a.interleave,
    };
    if let Err(e) = bench::check_interleave(&opts) {
        eprintln!("error: {e}");
        return Ok(2);
    }
    bench::run(&opts)
}

fn control(command: ControlCommand, a: ControlArgs) -> anyhow::Result<i32> {
    control::run(&ControlOptions {
        command,
        reason: a.reason,
        target: a.target,
        lcm_url: a.lcm_url,
        timeout: a.timeout,
        stack_id: a.stack_id,
    })
}

/// The value of `--NAME VALUE` or `--NAME=VALUE` among `args`, read without a parser (for a
/// command line the parser refused).
fn raw_flag<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    let long = format!("--{name}");
    let with_value = format!("--{name}=");
    args.iter().enumerate().find_map(|(i, a)| {
        if *a == long {
            args.get(i + 1).map(String::as_str)
        } else {
            a.strip_prefix(&with_value)
        }
    })
}

/// The command line as clap parses it; a `dualarm stop` it refuses still stops the stack
/// first (on the `--lcm-url`, to the `--target` and the `--stack-id` it can read), then the
/// error exits 2.
fn parse_command_line() -> Cli {
    let error = match Cli::try_parse() {
        Ok(cli) => return cli,
        Err(e) => e,
    };
    use clap::error::ErrorKind;
    let args: Vec<String> = std::env::args().collect();
    let informational = matches!(
        error.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    );
    if !informational && args.get(1).map(String::as_str) == Some("stop") {
        // A stack id that does not read stops every stack: a stop is always safe to obey.
        let stack_id = raw_flag(&args, "stack-id")
            .and_then(|t| t.trim().parse().ok())
            .unwrap_or(lcmtypes::header::EVERY_STACK);
        let sent = control::emergency_stop(
            raw_flag(&args, "lcm-url"),
            raw_flag(&args, "target"),
            stack_id,
        );
        let _ = error.print();
        if sent {
            eprintln!("(the stop was sent before this error was reported)");
        }
        std::process::exit(control::USAGE);
    }
    error.exit()
}

fn export_command(
    log: &std::path::Path,
    csv: Option<&std::path::Path>,
    selection: &export::Selection,
    mcap: Option<&std::path::Path>,
    rate: f64,
) -> anyhow::Result<i32> {
    let mut code = 0;
    if let Some(dir) = csv {
        code = export::run(log, dir, selection)?;
    }
    if let Some(file) = mcap {
        code = code.max(dualarm_foxglove::mcap::command(log, file, rate)?);
    }
    Ok(code)
}

fn main() -> std::process::ExitCode {
    let cli = parse_command_line();
    console::init_tracing();
    let result = match cli.command {
        Command::Launch {
            file,
            check,
            lcm_url,
            mode,
            record,
            channels,
            quiet,
            log_dir,
            stack_id,
            stack_id_from,
            set,
            host,
        } => launch::main(&LaunchOptions {
            file,
            check,
            lcm_url,
            mode: mode.map(|m| match m {
                Mode::Lockstep => RunMode::Lockstep,
                Mode::Realtime => RunMode::Realtime,
            }),
            record,
            record_channels: channels,
            quiet,
            log_dir,
            stack: match (stack_id, stack_id_from) {
                (Some(id), _) => StackChoice::Given(id),
                (None, Some(log)) => StackChoice::FromLog(log),
                (None, None) => StackChoice::Random,
            },
            sets: set,
            host,
        }),
        Command::Stop(a) => control(ControlCommand::Stop, a),
        Command::Hold(a) => control(ControlCommand::Hold, a),
        Command::Resume(a) => control(ControlCommand::Resume, a),
        Command::Reset(a) => control(ControlCommand::Reset, a),
        Command::Status {
            watch,
            lcm_url,
            stack_id,
        } => status::run(lcm_url.as_deref(), watch, stack_id),
        Command::Bench(a) => bench_command(a),
        Command::Demo { lcm_url } => demo::run(lcm_url.as_deref()).map(|()| 0),
        Command::Spy {
            lcm_url,
            check,
            seconds,
            classpath,
        } => spy::run(&spy::SpyOptions {
            lcm_url,
            check,
            seconds,
            classpath,
        }),
        Command::List { seconds, bus } => {
            topic::run_list(bus.lcm_url.as_deref(), seconds.as_secs_f64(), bus.stack_id)
        }
        Command::Echo {
            channel,
            field,
            count,
            json,
            bus,
        } => topic::run_echo(&topic::EchoOptions {
            lcm_url: bus.lcm_url,
            channel,
            field,
            count,
            json,
            stack_id: bus.stack_id,
        }),
        Command::Hz {
            channel,
            window,
            count,
            seconds,
            bus,
        } => topic::run_hz(&topic::HzOptions {
            lcm_url: bus.lcm_url,
            channel,
            window: window as usize,
            count,
            seconds: seconds.map(|s| s.as_secs_f64()),
            stack_id: bus.stack_id,
        }),
        Command::Plot {
            log,
            out,
            run,
            figures,
            size,
        } => plot::run(&log, out.as_deref(), &plot::Options { run, figures, size }),
        Command::Replay {
            log,
            tolerance,
            against,
        } => {
            let opts = replay::ReplayOptions {
                log,
                tolerance,
                against,
            };
            // A log that cannot be replayed is not a mismatch: exit 2.
            Ok(replay::run(&opts).unwrap_or_else(|e| {
                eprintln!("error: {e:#}");
                2
            }))
        }
        Command::ConfigDiff { log_a, log_b } => config_diff::main(&log_a, &log_b),
        Command::Export {
            log,
            csv,
            channels,
            fields,
            mcap,
            rate,
        } => export_command(
            &log,
            csv.as_deref(),
            &export::Selection { channels, fields },
            mcap.as_deref(),
            rate,
        ),
        Command::Foxglove {
            port,
            host,
            lcm_url,
            rate,
            stack_id,
            seconds,
        } => dualarm_foxglove::bridge::command(&dualarm_foxglove::bridge::Options {
            host,
            port,
            lcm_url,
            rate,
            stack_id,
            seconds,
        }),
        Command::Completions { shell } => {
            completions(shell, &mut std::io::stdout().lock());
            Ok(0)
        }
    };
    match result {
        Ok(code) => std::process::ExitCode::from(code.clamp(0, 255) as u8),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn script(shell: CompletionShell) -> String {
        let mut out = Vec::new();
        completions(shell, &mut out);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn completions_name_every_subcommand_and_flag() {
        let cli = Cli::command();
        let names: Vec<&str> = cli.get_subcommands().map(|c| c.get_name()).collect();
        assert!(
            names.contains(&"launch") && names.contains(&"completions"),
            "{names:?}"
        );
        let bash = script(CompletionShell::Bash);
        assert!(bash.contains("complete -F _dualarm"), "{bash}");
        let fish = script(CompletionShell::Fish);
        let zsh = script(CompletionShell::Zsh);
        assert!(zsh.starts_with("#compdef dualarm"), "{zsh}");
        for name in &names {
            // bash's case arm for the subcommand, fish's and zsh's entries for it.
            assert!(bash.contains(&format!("dualarm,{name})")), "bash: {name}");
            assert!(fish.contains(&format!("-a \"{name}\"")), "fish: {name}");
            assert!(zsh.contains(&format!("'{name}:")), "zsh: {name}");
        }
        for flag in [
            "--record",
            "--channels",
            "--watch",
            "--stack-id",
            "--lcm-url",
        ] {
            assert!(bash.contains(flag), "bash: {flag}");
        }
    }

    #[test]
    fn the_spy_help_says_where_the_jar_is_cached() {
        let mut cli = Cli::command();
        let spy = cli.find_subcommand_mut("spy").unwrap();
        let help = spy.render_long_help().to_string();
        let flat = |t: &str| t.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(flat(&help).contains(&flat(spy::CACHE_LOCATION)), "{help}");
    }
}
