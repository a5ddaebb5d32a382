//! `dualarm-kinematics`: the kinematics module's binary. Subcommands; `fk` is one.

use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use dualarm_kinematics::fk;

#[derive(Debug, Parser)]
#[command(
    name = "dualarm-kinematics",
    version,
    about = "dualarm kinematics module"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the tool position `x y z` (m, world frame) of one arm at given joint angles
    Fk(fk::FkArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Fk(args) => fk::run(args)
            .with_context(|| format!("fk of arm `{}` in {}", args.arm, args.robot.display())),
    };
    match result {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            // Usage and input errors exit 2, as clap's own do.
            ExitCode::from(2)
        }
    }
}
