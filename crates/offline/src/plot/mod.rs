//! `dualarm plot FILE.lcmlog [--out DIR] [--run N] [--figures LIST] [--size WxH]`: the
//! thesis's figures of one run of a recorded log, each as a PNG and an SVG file.
//!
//! Layout: [`data`] reads the log once into what the figures need (the scenario from
//! LAUNCH_CONFIG, states, planner statuses, arm messages, host stamps, holds) and keeps one
//! run of it; [`figures`] turns that into [`chart::Figure`]s (what each figure shows is
//! documented there); [`chart`] renders a figure with plotters (PNG through the bitmap backend,
//! SVG) and holds the drawing helpers (clipping, thinning, the font). Files:
//! `DIR/{paths,formation,joints,planner,links,timing}.{png,svg}`; `DIR` defaults to
//! `<log stem>-plots/` beside the log. The option parsers here are clap's value parsers, so
//! a bad value is an error naming its flag before the log is read.

pub mod chart;
pub mod data;
pub mod figures;

use std::path::{Path, PathBuf};

use anyhow::Context as _;

/// Smallest and largest `--size` (pixels per side): below, no figure has room for its axes;
/// above, a PNG's pixel buffer runs to hundreds of MB.
pub const SIZE_RANGE: (u32, u32) = (200, 6000);

/// What to plot.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Planner run (PLANNER_STATUS `run`); `None`: the last.
    pub run: Option<i32>,
    /// Figures by name ([`figures::NAMES`]), in that order; `None`: every one the run has.
    pub figures: Option<FigureList>,
    /// Every figure's size in pixels; `None`: each figure's own.
    pub size: Option<(u32, u32)>,
}

/// The figures of `--figures LIST`, each once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FigureList(pub Vec<String>);

/// `--figures LIST`: comma-separated names of [`figures::NAMES`], each once.
pub fn parse_figures(text: &str) -> Result<FigureList, String> {
    let mut out: Vec<String> = Vec::new();
    for name in text.split(',').map(str::trim) {
        if name.is_empty() {
            return Err(format!(
                "an empty figure name in `{text}`: give names separated by commas, from {}",
                figures::NAMES.join(", ")
            ));
        }
        if !figures::NAMES.contains(&name) {
            return Err(format!(
                "no figure named `{name}`: the figures are {}",
                figures::NAMES.join(", ")
            ));
        }
        if !out.iter().any(|n| n == name) {
            out.push(name.to_string());
        }
    }
    Ok(FigureList(out))
}

/// `--size WxH`: width and height in pixels, each within [`SIZE_RANGE`].
pub fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{text}` is not WIDTHxHEIGHT in pixels (e.g. 1600x1200)"))?;
    let side = |what: &str, v: &str| -> Result<u32, String> {
        let n: u32 = v
            .trim()
            .parse()
            .map_err(|_| format!("the {what} `{v}` is not a whole number of pixels"))?;
        if !(SIZE_RANGE.0..=SIZE_RANGE.1).contains(&n) {
            return Err(format!(
                "the {what} {n} is outside [{}, {}] pixels",
                SIZE_RANGE.0, SIZE_RANGE.1
            ));
        }
        Ok(n)
    };
    Ok((side("width", w)?, side("height", h)?))
}

/// `--run N`: a planner run number (0 for the first).
pub fn parse_run(text: &str) -> Result<i32, String> {
    text.trim()
        .parse::<i32>()
        .ok()
        .filter(|n| *n >= 0)
        .ok_or_else(|| {
            format!(
                "`{text}` is not a run number (0 for the first run, 1 after the first reset, …)"
            )
        })
}

/// An error in what was asked for (a `--run` the log does not have, a `--size` too small for
/// a figure): the command line's fault, exit 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// What [`plot`] did.
#[derive(Debug, Default)]
pub struct Plotted {
    pub files: Vec<PathBuf>,
    /// Figures asked for by `--figures` that the run has nothing for: (name, why).
    pub missing: Vec<(String, &'static str)>,
}

/// Writes the figures of one run; returns the files written.
pub fn plot(log: &Path, out: &Path, options: &Options) -> anyhow::Result<Plotted> {
    let mut data = data::RunData::read(log)?;
    data.keep_run(options.run)
        .map_err(|e| anyhow::Error::new(UsageError(e.to_string())))?;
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
    let mut done = Plotted::default();
    let mut selected = Vec::new();
    match &options.figures {
        None => selected = figures::all(&data)?,
        Some(FigureList(names)) => {
            // In the order of the figures, whatever the order asked.
            for name in figures::NAMES
                .iter()
                .filter(|n| names.iter().any(|a| a == *n))
            {
                match figures::build(&data, name)? {
                    Some(fig) => selected.push(fig),
                    None => done
                        .missing
                        .push((name.to_string(), figures::missing_reason(name))),
                }
            }
        }
    }
    if let Some((w, h)) = options.size {
        for fig in &mut selected {
            let (min_w, min_h) = fig.min_size();
            if w < min_w || h < min_h {
                return Err(anyhow::Error::new(UsageError(format!(
                    "--size {w}x{h}: the `{}` figure ({} rows of panels, up to {} a row) needs at least {min_w}x{min_h}",
                    fig.name,
                    fig.rows.len(),
                    fig.rows.iter().map(Vec::len).max().unwrap_or(1)
                ))));
            }
            fig.size = (w, h);
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for fig in &selected {
        done.files.extend(chart::render(fig, out)?);
    }
    Ok(done)
}

/// The default output folder of a log: `run.lcmlog` → `run-plots/` beside it.
pub fn default_out(log: &Path) -> PathBuf {
    let stem = log
        .file_stem()
        .map_or_else(|| "run".to_string(), |s| s.to_string_lossy().into_owned());
    log.with_file_name(format!("{stem}-plots"))
}

/// `dualarm plot`: prints every file written; exit 2 for a `--run` or `--size` the log's
/// figures cannot take, 1 when a figure asked for by `--figures` is not in the run.
pub fn run(log: &Path, out: Option<&Path>, options: &Options) -> anyhow::Result<i32> {
    let out = out.map_or_else(|| default_out(log), Path::to_path_buf);
    let done = match plot(log, &out, options) {
        Ok(done) => done,
        Err(e) if e.downcast_ref::<UsageError>().is_some() => {
            eprintln!("error: {e}");
            return Ok(2);
        }
        Err(e) => return Err(e),
    };
    for f in &done.files {
        println!("{}", f.display());
    }
    for (name, why) in &done.missing {
        eprintln!("plot: --figures {name}: no such figure for this run: {why}");
    }
    Ok(if done.missing.is_empty() { 0 } else { 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_width_x_height_in_range() {
        assert_eq!(parse_size("1600x1200"), Ok((1600, 1200)));
        assert_eq!(parse_size("800X600"), Ok((800, 600)));
        for (bad, says) in [
            ("1600", "WIDTHxHEIGHT"),
            ("axb", "width `a`"),
            ("1600x-5", "height `-5`"),
            ("100x800", "width 100 is outside [200, 6000]"),
            ("800x7000", "height 7000 is outside [200, 6000]"),
        ] {
            let e = parse_size(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn figure_lists_name_known_figures_once() {
        assert_eq!(
            parse_figures("joints, formation,joints"),
            Ok(FigureList(vec!["joints".into(), "formation".into()]))
        );
        let e = parse_figures("formation,bogus").unwrap_err();
        assert!(
            e.contains("`bogus`") && e.contains(&figures::NAMES.join(", ")),
            "{e}"
        );
        assert!(
            parse_figures("formation,,joints")
                .unwrap_err()
                .contains("empty")
        );
    }

    #[test]
    fn runs_are_non_negative_numbers() {
        assert_eq!(parse_run("2"), Ok(2));
        assert!(parse_run("-1").is_err());
        assert!(parse_run("last").is_err());
    }
}
