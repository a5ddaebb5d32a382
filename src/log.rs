//! A recorded run, decoded by channel.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dualarm_config::{FileSet, Scenario, ScenarioFile};
use lcm::EventLog;
use lcmtypes::Message;
use lcmtypes::dualarm::*;

/// Every message of a run log that the stack publishes, decoded.
#[derive(Debug, Default)]
pub struct RunLog {
    pub arm_status: BTreeMap<String, Vec<ArmStatus>>,
    pub arm_command: BTreeMap<String, Vec<ArmCommand>>,
    pub ee_state: Vec<EeState>,
    pub ee_command: Vec<EeVelocityCommand>,
    pub planner: Vec<PlannerStatus>,
    pub resolution: Vec<ResolutionStatus>,
    pub module_status: Vec<ModuleStatus>,
    pub launch_status: Vec<LaunchStatus>,
    pub launch_config: Option<LaunchConfig>,
    /// Messages on known channels that did not decode.
    pub decode_errors: usize,
    pub events: usize,
}

fn push<T: Message>(list: &mut Vec<T>, data: &[u8], errors: &mut usize) {
    match T::decode(data) {
        Ok(m) => list.push(m),
        Err(_) => *errors += 1,
    }
}

impl RunLog {
    pub fn read(path: impl AsRef<Path>) -> Result<RunLog, String> {
        let log = EventLog::open(path.as_ref()).map_err(|e| e.to_string())?;
        let mut run = RunLog::default();
        for ev in log {
            run.events += 1;
            let errors = &mut run.decode_errors;
            let data = &ev.data[..];
            match ev.channel.as_str() {
                "EE_STATE" => push(&mut run.ee_state, data, errors),
                "EE_VELOCITY_COMMAND" => push(&mut run.ee_command, data, errors),
                "PLANNER_STATUS" => push(&mut run.planner, data, errors),
                "RESOLUTION_STATUS" => push(&mut run.resolution, data, errors),
                "MODULE_STATUS" => push(&mut run.module_status, data, errors),
                "LAUNCH_STATUS" => push(&mut run.launch_status, data, errors),
                "STACK_CONTROL" => {}
                "LAUNCH_CONFIG" => match LaunchConfig::decode(data) {
                    Ok(c) => run.launch_config = Some(c),
                    Err(_) => *errors += 1,
                },
                ch if ch.ends_with("_STATUS") => {
                    let arm = ch.trim_end_matches("_STATUS").to_lowercase();
                    push(run.arm_status.entry(arm).or_default(), data, errors)
                }
                ch if ch.ends_with("_COMMAND") => {
                    let arm = ch.trim_end_matches("_COMMAND").to_lowercase();
                    push(run.arm_command.entry(arm).or_default(), data, errors)
                }
                _ => {}
            }
        }
        Ok(run)
    }

    /// The run's scenario, loaded from the texts recorded in LAUNCH_CONFIG (not from disk).
    pub fn scenario(&self) -> Result<Scenario, String> {
        let config = self
            .launch_config
            .as_ref()
            .ok_or("no LAUNCH_CONFIG in the log")?;
        let texts: Vec<(PathBuf, String)> = config
            .files
            .iter()
            .map(|f| (PathBuf::from(&f.path), f.text.clone()))
            .collect();
        let path = texts
            .iter()
            .find(|(p, text)| dualarm_config::load_str::<ScenarioFile>(p, text).is_ok())
            .map(|(p, _)| p.clone())
            .ok_or("no scenario among the recorded config files")?;
        let mut files = FileSet::from_texts(texts);
        Scenario::load(&mut files, &path).map_err(|e| e.to_string())
    }

    /// EE_STATEs in seq order, each seq once (a lockstep retry repeats a seq identically).
    pub fn unique_states(&self) -> Vec<&EeState> {
        let mut by_seq: BTreeMap<i64, &EeState> = BTreeMap::new();
        for s in &self.ee_state {
            by_seq.entry(s.seq).or_insert(s);
        }
        by_seq.into_values().collect()
    }

    /// PLANNER_STATUS by seq (the first of each seq).
    pub fn planner_by_seq(&self) -> BTreeMap<i64, &PlannerStatus> {
        let mut by_seq = BTreeMap::new();
        for s in &self.planner {
            by_seq.entry(s.seq).or_insert(s);
        }
        by_seq
    }
}
