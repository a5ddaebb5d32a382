//! `dualarm-arm-io`: the arm-io module's process (see the library for what it does), and its
//! bring-up probe (`dualarm-arm-io probe --config FILE`, which only reads).

use dualarm_arm_io::ArmIo;
use dualarm_arm_io::probe::{self, ProbeArgs};

/// Tool subcommands: run instead of the module.
#[derive(Debug, Clone, clap::Subcommand)]
enum Tool {
    /// Read (never write, never move) every module of every arm: serial, firmware, type, state
    /// and config words, position, limits; print a table and warnings. Exit 0 when every
    /// module answered and nothing warns, 1 when something warns, 2 when a module does not
    /// answer or the config is invalid
    Probe(ProbeArgs),
}

/// Runs a tool; its exit code.
fn run_tool(tool: Tool) -> i32 {
    let Tool::Probe(args) = tool;
    let setup = match module_kit::load_setup::<ArmIo>(&args.config, &args.process_args()) {
        Ok((setup, _)) => setup,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    match probe::run(&setup) {
        Ok(report) => {
            print!("{}", report.text());
            report.exit_code()
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    }
}

fn main() {
    module_kit::run_with_tools::<ArmIo, Tool>(run_tool)
}
