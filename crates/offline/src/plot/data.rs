//! What the figures need from a recorded run, read once from the log: the scenario (from
//! LAUNCH_CONFIG), the end-effector states, the planner's statuses, the arms' statuses and
//! commands, and the diagnostics-only `host_utime` stamps for the latency histograms.
//!
//! A lockstep retry repeats a seq: states, statuses and commands are kept once per seq (the
//! first), receive times of every EE_STATE are kept for the period histogram.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, anyhow};
use dualarm_config::Scenario;
use lcmtypes::Message;
use lcmtypes::dualarm::{
    ArmCommand, ArmStatus, EeState, EeVelocityCommand, PlannerStatus, ResolutionStatus,
};
use module_kit::{RunMode, channels};

use crate::recorded::{self, RunConfig};

/// One EE_STATE.
#[derive(Debug, Clone)]
pub struct StateSample {
    pub seq: i64,
    pub utime: i64,
    pub host_utime: i64,
    /// World positions per agent (robot arm order).
    pub positions: Vec<[f64; 3]>,
    /// Per agent: the arm status seq it was computed from.
    pub arm_seqs: Vec<i64>,
}

/// One arm's statuses and commands.
#[derive(Debug, Clone, Default)]
pub struct ArmData {
    pub name: String,
    /// (utime, seq, host_utime, joint positions)
    pub statuses: Vec<(i64, i64, i64, Vec<f64>)>,
    /// (utime, seq, arm_seq, host_utime, joint velocities)
    pub commands: Vec<(i64, i64, i64, i64, Vec<f64>)>,
}

/// A recorded run, decoded for plotting.
pub struct RunData {
    pub config: RunConfig,
    pub scenario: Scenario,
    pub states: Vec<StateSample>,
    /// Receive timestamp (µs, the recorder's clock) of every EE_STATE, retries included.
    pub state_receipts: Vec<i64>,
    /// PLANNER_STATUS of a state (seq ≥ 0), once per (run, seq).
    pub planner: Vec<PlannerStatus>,
    /// EE_VELOCITY_COMMAND host_utime by seq.
    pub ee_command_host: BTreeMap<i64, i64>,
    /// In robot arm order.
    pub arms: Vec<ArmData>,
    /// Messages on the stack's channels that did not decode.
    pub decode_errors: usize,
    /// RESOLUTION_STATUS link distances, one per seq with a pair (`min_distance` <
    /// NO_DISTANCE): (utime, m, flags).
    pub links: Vec<(i64, f64, i32)>,
    /// The recorded joint-resolution config's d_s and d_i (m), if it has link clearance.
    pub clearance: Option<(f64, f64)>,
    /// Messages of the previous message set (before stack ids), skipped.
    pub older_format: usize,
}

impl RunData {
    pub fn read(path: &Path) -> anyhow::Result<RunData> {
        let config = RunConfig::from_log(path)?;
        let scenario = config.scenario()?;
        let arm_index: BTreeMap<String, usize> = scenario
            .robot
            .arms()
            .iter()
            .enumerate()
            .map(|(i, a)| (a.name().to_string(), i))
            .collect();
        let mut arms: Vec<ArmData> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| ArmData {
                name: a.name().to_string(),
                ..Default::default()
            })
            .collect();
        let status_channels: Vec<String> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| a.status_channel())
            .collect();
        let command_channels: Vec<String> = scenario
            .robot
            .arms()
            .iter()
            .map(|a| a.command_channel())
            .collect();
        let mut data = RunData {
            config,
            scenario,
            states: Vec::new(),
            state_receipts: Vec::new(),
            planner: Vec::new(),
            ee_command_host: BTreeMap::new(),
            arms: Vec::new(),
            links: Vec::new(),
            clearance: None,
            decode_errors: 0,
            older_format: 0,
        };
        // The distances' reference lines; a config that does not load only loses them.
        data.clearance = data
            .config
            .process("dualarm-joint-resolution")
            .and_then(|p| {
                crate::replay::setup::<dualarm_joint_resolution::JointResolution>(&data.config, p)
                    .ok()
            })
            .and_then(|s| s.clearance)
            .map(|c| (c.params.safety, c.params.influence));
        let mut last_resolution_seq = i64::MIN;
        let mut last_state_seq = i64::MIN;
        let mut seen_planner: BTreeMap<(i32, i64), ()> = BTreeMap::new();
        let mut last_status_seq = vec![i64::MIN; arms.len()];
        let mut last_command_seq = vec![i64::MIN; arms.len()];
        let mut errors = 0usize;
        let mut count = |r: bool| {
            if !r {
                errors += 1;
            }
        };
        let mut events = recorded::events(path)?;
        for ev in &mut events {
            let ch = ev.channel.as_str();
            if lcmtypes::legacy::older_format(&ev.data).is_some() {
                data.older_format += 1;
                continue;
            }
            match ch {
                channels::EE_STATE => {
                    data.state_receipts.push(ev.timestamp);
                    match EeState::decode(&ev.data) {
                        Ok(s) => {
                            if s.seq != last_state_seq {
                                last_state_seq = s.seq;
                                data.states.push(StateSample {
                                    seq: s.seq,
                                    utime: s.utime,
                                    host_utime: s.host_utime,
                                    positions: s.arms.iter().map(|a| a.position).collect(),
                                    arm_seqs: s.arms.iter().map(|a| a.arm_seq).collect(),
                                });
                            }
                        }
                        Err(_) => count(false),
                    }
                }
                channels::PLANNER_STATUS => match PlannerStatus::decode(&ev.data) {
                    Ok(p) => {
                        if p.seq >= 0 && seen_planner.insert((p.run, p.seq), ()).is_none() {
                            data.planner.push(p);
                        }
                    }
                    Err(_) => count(false),
                },
                channels::EE_VELOCITY_COMMAND => match EeVelocityCommand::decode(&ev.data) {
                    Ok(c) => {
                        data.ee_command_host.entry(c.seq).or_insert(c.host_utime);
                    }
                    Err(_) => count(false),
                },
                channels::RESOLUTION_STATUS => match ResolutionStatus::decode(&ev.data) {
                    Ok(r) => {
                        if r.seq != last_resolution_seq
                            && r.min_distance < ResolutionStatus::NO_DISTANCE
                        {
                            last_resolution_seq = r.seq;
                            data.links.push((r.utime, r.min_distance, r.flags));
                        }
                    }
                    Err(_) => count(false),
                },
                _ => {
                    if let Some(i) = status_channels.iter().position(|c| c == ch) {
                        match ArmStatus::decode(&ev.data) {
                            Ok(s) if s.seq != last_status_seq[i] => {
                                last_status_seq[i] = s.seq;
                                let k = arm_index.get(&s.arm_name).copied().unwrap_or(i);
                                arms[k]
                                    .statuses
                                    .push((s.utime, s.seq, s.host_utime, s.position));
                            }
                            Ok(_) => {}
                            Err(_) => count(false),
                        }
                    } else if let Some(i) = command_channels.iter().position(|c| c == ch) {
                        match ArmCommand::decode(&ev.data) {
                            Ok(c) if c.seq != last_command_seq[i] => {
                                last_command_seq[i] = c.seq;
                                arms[i].commands.push((
                                    c.utime,
                                    c.seq,
                                    c.arm_seq,
                                    c.host_utime,
                                    c.velocity,
                                ));
                            }
                            Ok(_) => {}
                            Err(_) => count(false),
                        }
                    }
                }
            }
        }
        recorded::warn_damage("plot", &events);
        data.decode_errors = errors;
        data.arms = arms;
        if data.states.is_empty() {
            return Err(anyhow!("{}: no EE_STATE in the log", path.display()))
                .context("nothing to plot");
        }
        Ok(data)
    }

    pub fn mode(&self) -> RunMode {
        self.config.mode
    }

    /// The state of a seq (states are in seq order within a run).
    pub fn state(&self, seq: i64) -> Option<&StateSample> {
        self.states.iter().find(|s| s.seq == seq)
    }
}
