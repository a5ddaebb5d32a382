//! `dualarm plot FILE.lcmlog [--out DIR]`: the thesis's figures of a recorded run, each as a
//! PNG and an SVG file.
//!
//! Layout: [`data`] reads the log once into what the figures need (the scenario from
//! LAUNCH_CONFIG, states, planner statuses, arm messages, host stamps); [`figures`] turns that
//! into [`chart::Figure`]s (what each figure shows is documented there); [`chart`] renders a
//! figure with plotters (PNG through the bitmap backend, SVG) and holds the drawing helpers
//! (clipping, thinning, the font). Files: `DIR/{paths,formation,joints,planner,links,timing}.{png,svg}`;
//! `DIR` defaults to `<log stem>-plots/` beside the log.

pub mod chart;
pub mod data;
pub mod figures;

use std::path::{Path, PathBuf};

use anyhow::Context as _;

/// The default output folder of a log: `run.lcmlog` → `run-plots/` beside it.
pub fn default_out(log: &Path) -> PathBuf {
    let stem = log
        .file_stem()
        .map_or_else(|| "run".to_string(), |s| s.to_string_lossy().into_owned());
    log.with_file_name(format!("{stem}-plots"))
}

/// Writes every figure of the run; returns the files written.
pub fn plot(log: &Path, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let data = data::RunData::read(log)?;
    if data.older_format > 0 {
        eprintln!(
            "plot: {} messages {} were skipped",
            data.older_format,
            lcmtypes::legacy::NOTE
        );
    }
    if data.decode_errors > 0 {
        eprintln!(
            "plot: {} messages on stack channels did not decode and were skipped",
            data.decode_errors
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut written = Vec::new();
    for fig in figures::all(&data)? {
        written.extend(chart::render(&fig, out)?);
    }
    Ok(written)
}

/// `dualarm plot`: prints every file written.
pub fn run(log: &Path, out: Option<&Path>) -> anyhow::Result<i32> {
    let out = out.map_or_else(|| default_out(log), Path::to_path_buf);
    let files = plot(log, &out)?;
    for f in &files {
        println!("{}", f.display());
    }
    Ok(0)
}
