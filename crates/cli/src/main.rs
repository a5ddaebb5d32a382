use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "dualarm",
    about = "The dualarm stack: launch, operate and inspect dual-arm NF-PPC runs"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Publish one message of every stack type over LCM and decode it back (installation check).
    Demo {
        /// LCM URL [default: $LCM_DEFAULT_URL, else liblcm's default].
        #[arg(long)]
        lcm_url: Option<String>,
    },
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo { lcm_url } => dualarm_cli::demo::run(lcm_url.as_deref()),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
