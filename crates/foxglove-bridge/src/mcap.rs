//! `dualarm export LOG --mcap FILE`: every message of the run's stack in the log on its own
//! JSON channel (log time stamps: the recorder's receive times, kept non-decreasing), and the scene at `rate` Hz
//! of log time, into an MCAP file for Foxglove.

use std::path::Path;

use anyhow::{Context as _, anyhow};
use dualarm_bus_tools::dynamic::Types;
use dualarm_offline::recorded::{self, RunConfig};
use foxglove::{Context, McapWriter};
use lcmtypes::header;

use crate::scene::{SceneBuilder, SceneModel, run_scenario};
use crate::topics::Topics;

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportReport {
    pub messages: u64,
    pub scenes: u64,
    /// Messages of another stack (other tools' or launches' traffic): left out.
    pub other_stacks: u64,
    /// Messages of no stack type, or that failed to decode: counted, skipped.
    pub undecodable: u64,
}

/// `dualarm export LOG --mcap FILE`: writes the file, prints what it holds (exit 0).
pub fn command(log: &Path, out: &Path, rate: f64) -> anyhow::Result<i32> {
    let r = export(log, out, rate)?;
    eprintln!(
        "export: {}: {} messages, {} scenes ({} of other stacks and {} undecodable left out)",
        out.display(),
        r.messages,
        r.scenes,
        r.other_stacks,
        r.undecodable
    );
    Ok(0)
}

/// Writes `out` from the log at `log`; the scene every `1 / rate` s of log time.
pub fn export(log: &Path, out: &Path, rate: f64) -> anyhow::Result<ExportReport> {
    if !(rate.is_finite() && rate > 0.0) {
        return Err(anyhow!(
            "--rate: must be a positive number of Hz, got {rate}"
        ));
    }
    let config = RunConfig::from_log(log)?;
    let launch_config = recorded::scan(log)?
        .config
        .ok_or_else(|| anyhow!("{}: no LAUNCH_CONFIG", log.display()))?;
    let period_us = (1e6 / rate).max(1.0) as i64;
    let mut builder = match run_scenario(&launch_config) {
        Ok(s) => Some(SceneBuilder::new(SceneModel::new(&s))),
        Err(e) => {
            eprintln!("export: warning: {}: no scene: {e:#}", log.display());
            None
        }
    };
    let types = Types::stack().map_err(|e| anyhow!(e))?;
    let ctx = Context::new();
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let writer = McapWriter::new()
        .context(&ctx)
        .create(std::io::BufWriter::new(file))
        .with_context(|| format!("writing {}", out.display()))?;
    let mut topics = Topics::new(&ctx, types)?;
    let mut report = ExportReport::default();
    let mut next_scene = i64::MIN;
    let mut last_time = 0u64;
    let mut reader = recorded::events(log)?;
    for ev in &mut reader {
        if header::stack_id(&ev.data) != Some(config.stack_id) {
            report.other_stacks += 1;
            continue;
        }
        let Ok(decoded) = types.decode(&ev.data) else {
            report.undecodable += 1;
            continue;
        };
        // The recorder's receive times can step back by microseconds (its instances' threads):
        // kept non-decreasing, as MCAP readers expect of a file written in log-time order.
        last_time = last_time.max(ev.timestamp.max(0) as u64 * 1000);
        let log_time = Some(last_time);
        topics.log_stack(&ev.channel, &decoded, log_time)?;
        report.messages += 1;
        if let Some(b) = &mut builder {
            crate::bridge::observe(b, &ev.data);
            if ev.timestamp >= next_scene
                && let Some(scene) = b.scene()
            {
                topics.log_scene(&scene, log_time)?;
                report.scenes += 1;
                next_scene = ev.timestamp + period_us;
            }
        }
    }
    recorded::warn_damage("export", &reader);
    writer
        .close()
        .with_context(|| format!("closing {}", out.display()))?;
    Ok(report)
}
