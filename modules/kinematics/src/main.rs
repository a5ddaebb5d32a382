//! `dualarm-kinematics`: the kinematics module (`--config FILE --lcm-url URL`) and its tool
//! subcommands (`fk`).

use anyhow::Context;
use dualarm_kinematics::{Kinematics, fk};

/// Tool subcommands: run instead of the module.
#[derive(Debug, Clone, clap::Subcommand)]
enum Tool {
    /// Print the tool position `x y z` (m, world frame) of one arm at given joint angles
    Fk(fk::FkArgs),
}

/// Runs a tool; its exit code.
fn run_tool(tool: Tool) -> i32 {
    let result = match &tool {
        Tool::Fk(args) => fk::run(args)
            .with_context(|| format!("fk of arm `{}` in {}", args.arm, args.robot.display())),
    };
    match result {
        Ok(line) => {
            println!("{line}");
            0
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            // Usage and input errors exit 2, as clap's own do.
            2
        }
    }
}

fn main() {
    module_kit::run_with_tools::<Kinematics, Tool>(run_tool)
}
