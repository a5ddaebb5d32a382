//! The tools on a recorded run (a log written by `dualarm launch --record`): the only crate
//! besides the `dualarm` binary that links module code, the planner's and joint-resolution's,
//! to replay a run through them and to read the planner's configuration as it does.
//!
//! Layout: [`recorded`] opens a log and serves the configuration its LAUNCH_CONFIG carries
//! (the launch file and every config text, never the disk); [`replay`] is `dualarm replay`
//! (the recorded states through the planner and joint-resolution, compared with the recorded
//! answers field by field); [`plot`] is `dualarm plot` (the thesis's figures as PNG and SVG);
//! [`export`] is `dualarm export` (one CSV file per channel, decoded by fingerprint with
//! `dualarm_bus_tools::dynamic`); [`config_diff`] is `dualarm config-diff` (two runs'
//! recorded configurations compared key by key).

pub mod config_diff;
pub mod export;
pub mod plot;
pub mod recorded;
pub mod replay;
