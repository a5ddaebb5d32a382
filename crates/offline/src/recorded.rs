//! A log written by `dualarm launch --record` and the configuration it carries: LAUNCH_CONFIG
//! holds the launch file's text and the text of every config file the modules read, keyed by
//! its path relative to the launch file's folder. [`RunConfig`] serves those texts back
//! ([`FileSet::from_texts`]), so plot and replay use exactly what the run used, not what is
//! on the disk now. A log recorded with the previous message set (before stack ids) is named
//! as such ([`lcmtypes::legacy`]), never read as if it were of today's types.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, anyhow};
use dualarm_config::{FileSet, Scenario, ScenarioFile};
use dualarm_launcher::launch::file::LaunchFile;
use dualarm_planner::Planner;
use lcm::LogReader;
use lcmtypes::dualarm::{ArmStatus, LaunchConfig};
use lcmtypes::{Message, legacy};
use module_kit::{NoArgs, RunMode, channels, load_setup_from};

/// Every readable event of a log, in file order: damage (bad lengths, garbage, a cut-off
/// end) is skipped and kept as warnings by the reader, for [`warn_damage`].
pub fn events(path: &Path) -> anyhow::Result<LogReader> {
    LogReader::open(path).with_context(|| format!("opening {}", path.display()))
}

/// Warnings printed per log; the rest are counted.
const PRINTED_WARNINGS: usize = 10;

/// Prints on stderr what `reader` skipped so far, as `TOOL: warning: LOG: byte N: problem`:
/// the result is then partial.
pub fn warn_damage(tool: &str, reader: &LogReader) {
    let log = reader.path().display();
    for w in reader.warnings().iter().take(PRINTED_WARNINGS) {
        eprintln!("{tool}: warning: {log}: {w}");
    }
    let more = reader
        .warning_count()
        .saturating_sub(PRINTED_WARNINGS as u64);
    if more > 0 {
        eprintln!("{tool}: warning: {log}: {more} more damaged places skipped");
    }
}

/// What [`scan`] found.
#[derive(Debug, Clone, Default)]
pub struct Scan {
    /// The first LAUNCH_CONFIG that decodes.
    pub config: Option<LaunchConfig>,
    /// The run mode seen in the arm statuses (the launch file's mode can be overridden on
    /// the command line, so the arms' word counts).
    pub mode: Option<RunMode>,
    /// Messages of the previous message set (before stack ids) read before the scan ended.
    pub older_format: u64,
}

/// The first LAUNCH_CONFIG that decodes and the run mode (reading until both are known).
pub fn scan(path: &Path) -> anyhow::Result<Scan> {
    let mut found = Scan::default();
    let Scan {
        config,
        mode,
        older_format,
    } = &mut found;
    for ev in events(path)? {
        if legacy::older_format(&ev.data).is_some() {
            *older_format += 1;
        } else if config.is_none() && ev.channel == channels::LAUNCH_CONFIG {
            *config = LaunchConfig::decode(&ev.data).ok();
        } else if mode.is_none()
            && lcm_codec::peek_fingerprint(&ev.data) == Some(ArmStatus::FINGERPRINT)
        {
            *mode = ArmStatus::decode(&ev.data).ok().map(|s| {
                if s.mode == ArmStatus::MODE_LOCKSTEP {
                    RunMode::Lockstep
                } else {
                    RunMode::Realtime
                }
            });
        }
        if config.is_some() && mode.is_some() {
            break;
        }
    }
    Ok(found)
}

/// The error for a log of the previous message set, if `older` of its messages are.
pub fn older_format_error(path: &Path, older: u64) -> anyhow::Error {
    anyhow!(
        "{}: {older} messages {} (their fingerprints are the old types'): this version of \
         dualarm does not decode them; read the log with the dualarm version that recorded it",
        path.display(),
        legacy::NOTE
    )
}

/// One process of the recorded launch file.
#[derive(Debug, Clone)]
pub struct RecordedProcess {
    /// Its launch name (`--name`, the STACK_CONTROL target).
    pub name: String,
    pub binary: String,
    /// Its config path as a LAUNCH_CONFIG key (relative to the launch file's folder).
    pub config: Option<PathBuf>,
}

/// The configuration of a recorded run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    pub launch_name: String,
    pub launch_path: String,
    /// The stack the run was (a replay's modules adopt it, so they take its messages).
    pub stack_id: i64,
    pub processes: Vec<RecordedProcess>,
    pub mode: RunMode,
    texts: Vec<(PathBuf, String)>,
}

impl RunConfig {
    /// Reads the configuration recorded in the log at `path`.
    pub fn from_log(path: &Path) -> anyhow::Result<RunConfig> {
        let found = scan(path)?;
        let config = match found.config {
            Some(c) => c,
            None if found.older_format > 0 => {
                return Err(older_format_error(path, found.older_format));
            }
            None => {
                return Err(anyhow!(
                    "{}: no LAUNCH_CONFIG in the log (record with `dualarm launch --record`)",
                    path.display()
                ));
            }
        };
        RunConfig::from_message(&config, found.mode)
    }

    pub fn from_message(config: &LaunchConfig, mode: Option<RunMode>) -> anyhow::Result<Self> {
        let launch: LaunchFile = dualarm_config::load_str(&config.launch_path, &config.launch_text)
            .context("the recorded launch file")?;
        let processes = launch
            .processes
            .iter()
            .map(|p| RecordedProcess {
                name: p.name.clone(),
                binary: p.binary.clone(),
                config: p.config.as_ref().map(PathBuf::from),
            })
            .collect();
        let file_mode = launch.mode.map(RunMode::from);
        Ok(RunConfig {
            launch_name: config.launch_name.clone(),
            launch_path: config.launch_path.clone(),
            stack_id: config.stack_id,
            processes,
            mode: mode.or(file_mode).unwrap_or(RunMode::Lockstep),
            texts: config
                .files
                .iter()
                .map(|f| (PathBuf::from(&f.path), f.text.clone()))
                .collect(),
        })
    }

    /// The recorded texts as a file set: loading through it never reads the disk.
    pub fn files(&self) -> FileSet {
        FileSet::from_texts(self.texts.clone())
    }

    /// The process running `binary` (by file name: `dualarm-planner` also matches
    /// `../target/release/dualarm-planner`).
    pub fn process(&self, binary: &str) -> Option<&RecordedProcess> {
        self.processes.iter().find(|p| {
            Path::new(&p.binary)
                .file_name()
                .is_some_and(|f| f == binary)
        })
    }

    /// The run's scenario: the one the planner's config names when there is a planner (its
    /// config loaded as the planner loads it: an error there is an error here), else the
    /// first recorded file that is a scenario.
    pub fn scenario(&self) -> anyhow::Result<Scenario> {
        let mut files = self.files();
        if let Some(config) = self
            .process("dualarm-planner")
            .and_then(|p| p.config.as_ref())
        {
            let setup = load_setup_from::<Planner>(&mut files, config, &NoArgs {})
                .map_err(|e| anyhow!("the recorded planner config: {e}"))?;
            return Ok(setup.scenario);
        }
        let path = self
            .texts
            .iter()
            .find(|(p, text)| dualarm_config::load_str::<ScenarioFile>(p, text).is_ok())
            .map(|(p, _)| p.clone())
            .ok_or_else(|| anyhow!("no scenario among the recorded config files"))?;
        Scenario::load(&mut files, &path).map_err(|e| anyhow!("the recorded scenario: {e}"))
    }
}

/// Seconds from microseconds.
pub fn seconds(us: i64) -> f64 {
    us as f64 * 1e-6
}
