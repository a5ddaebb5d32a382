//! The tool subcommands of `dualarm-planner` (`eval`, `simulate`): argument types, dispatch and
//! exit codes. Usage and input errors exit 2 (as clap's own do); `simulate` exits 1 when the
//! run stopped on a guard.

use std::path::PathBuf;

use dualarm_config::ConfigError;
use dualarm_math::nfppc;

use crate::eval::{self, EvalArgs};
use crate::names::AXES;
use crate::simulate::{self, SimulateArgs};

/// Tool subcommands of the planner binary.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum Tool {
    /// Evaluate the planner once at time T and positions p; print one JSON object
    /// (phi, grad, u, rho, e, eps, margins, clearances, flags, ...)
    Eval(EvalArgs),
    /// Integrate p' = u in task space with RK4; write CSV and print a summary
    Simulate(SimulateArgs),
}

/// What can go wrong in a tool.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Planner(#[from] nfppc::Error),
    #[error("{0}")]
    Usage(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Checks that `values` holds n·d finite coordinates, naming the expected layout otherwise.
pub fn check_count(flag: &str, values: &[f64], n: usize, d: usize) -> Result<(), ToolError> {
    if values.len() == n * d {
        return match values.iter().position(|x| !x.is_finite()) {
            Some(k) => Err(ToolError::Usage(format!(
                "{flag}: coordinate {} ({}{}) is {}, not a finite number",
                k + 1,
                AXES[k % d],
                k / d + 1,
                values[k]
            ))),
            None => Ok(()),
        };
    }
    let layout: Vec<String> = (1..=n.min(3))
        .flat_map(|i| AXES[..d].iter().map(move |a| format!("{a}{i}")))
        .collect();
    let more = if n > 3 { " ..." } else { "" };
    Err(ToolError::Usage(format!(
        "{flag} takes {} coordinates ({n} agents x {d} axes: {}{more}), got {}",
        n * d,
        layout.join(" "),
        values.len()
    )))
}

/// Runs a tool; the return value is the process's exit code.
pub fn run(tool: Tool) -> i32 {
    let result = match &tool {
        Tool::Eval(args) => eval::run(args).and_then(|out| {
            let text = if args.pretty {
                serde_json::to_string_pretty(&out)?
            } else {
                serde_json::to_string(&out)?
            };
            println!("{text}");
            Ok(0)
        }),
        Tool::Simulate(args) => simulate::run(args).and_then(|report| {
            if args.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print!("{}", report.text());
            }
            Ok(report.exit_code())
        }),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            2
        }
    }
}
