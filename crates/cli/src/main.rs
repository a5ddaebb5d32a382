use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use dualarm_cli::control::{self, Command as ControlCommand, ControlOptions};
use dualarm_cli::launch::{self, LaunchOptions};
use module_kit::RunMode;

#[derive(Parser)]
#[command(
    name = "dualarm",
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
Modules get --config FILE --lcm-url URL --name NAME --mode MODE, then args; environment
LCM_DEFAULT_URL, DUALARM_MODE, plus env. Logs: <log-dir>/<YYYYmmdd-HHMMSS>-<name>/.

Exit codes:
  0    success: goal reached, a time limit without GoalReached, every process exited 0
  1    a process died, was not ready in time, could not start, faulted, or did not stop cleanly
  2    invalid launch file or module config (nothing was started)
  3    time limit reached without reaching the goal (GoalReached listed)
  4    stopped by an operator (dualarm stop)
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
        /// No progress line and no child output on the terminal (still in the run's logs).
        #[arg(long, short)]
        quiet: bool,
        /// Folder of the per-run log folders.
        #[arg(long, value_name = "DIR", default_value = "runs")]
        log_dir: PathBuf,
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
    },
    /// Pipeline benchmarks: lockstep throughput and real-time latency of the stack next to a
    /// bare relay graph (launch/bench/), medians over the runs.
    Bench(BenchArgs),
    /// Publish one message of every stack type over LCM and decode it back (installation check).
    Demo {
        /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
        #[arg(long)]
        lcm_url: Option<String>,
    },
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
    /// stop: how long to wait for the launcher to finish, in seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 30.0)]
    timeout: f64,
}

#[derive(Args)]
struct BenchArgs {
    /// Runs of each graph (alternating stack and relay); medians over them.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Throughput window per run, seconds.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Length of each real-time latency run, seconds.
    #[arg(long, default_value_t = 60.0)]
    latency_seconds: f64,
    /// Seconds from every process Running to the throughput window.
    #[arg(long, default_value_t = 1.0)]
    warmup: f64,
    /// Only one of the two benchmarks.
    #[arg(long, value_enum)]
    only: Option<BenchKind>,
    /// Folder of the bench launch files.
    #[arg(long, value_name = "DIR", default_value = "launch/bench")]
    launch_dir: PathBuf,
    /// Transports: everything on --lcm-url, each pipeline link on a port of its own
    /// (lcm_routes, ports URL+1..URL+4), or both.
    #[arg(long, value_enum, default_value = "both")]
    transport: BenchTransport,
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

fn control(command: ControlCommand, a: ControlArgs) -> anyhow::Result<i32> {
    control::run(&ControlOptions {
        command,
        reason: a.reason,
        target: a.target,
        lcm_url: a.lcm_url,
        timeout: Duration::from_secs_f64(a.timeout.max(0.0)),
    })
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    dualarm_cli::console::init_tracing();
    let result = match cli.command {
        Command::Launch {
            file,
            check,
            lcm_url,
            mode,
            record,
            quiet,
            log_dir,
        } => launch::main(&LaunchOptions {
            file,
            check,
            lcm_url,
            mode: mode.map(|m| match m {
                Mode::Lockstep => RunMode::Lockstep,
                Mode::Realtime => RunMode::Realtime,
            }),
            record,
            quiet,
            log_dir,
        }),
        Command::Stop(a) => control(ControlCommand::Stop, a),
        Command::Hold(a) => control(ControlCommand::Hold, a),
        Command::Resume(a) => control(ControlCommand::Resume, a),
        Command::Reset(a) => control(ControlCommand::Reset, a),
        Command::Status { watch, lcm_url } => dualarm_cli::status::run(lcm_url.as_deref(), watch),
        Command::Bench(a) => dualarm_cli::bench::run(&dualarm_cli::bench::BenchOptions {
            runs: a.runs,
            seconds: a.seconds,
            latency_seconds: a.latency_seconds,
            warmup: a.warmup,
            throughput: a.only != Some(BenchKind::Latency),
            latency: a.only != Some(BenchKind::Throughput),
            launch_dir: a.launch_dir,
            lcm_url: a.lcm_url,
            transports: match a.transport {
                BenchTransport::OneUrl => vec![false],
                BenchTransport::PerLink => vec![true],
                BenchTransport::Both => vec![false, true],
            },
            log_dir: a.log_dir,
        }),
        Command::Demo { lcm_url } => dualarm_cli::demo::run(lcm_url.as_deref()).map(|()| 0),
    };
    match result {
        Ok(code) => std::process::ExitCode::from(code.clamp(0, 255) as u8),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
