//! What the launcher learns from the bus during a run: module statuses, operator commands,
//! planner and arm statistics, loop rate. Plain data updated from raw messages, so the
//! summary ([`crate::summary`]) is a pure function of it and tests feed it encoded messages.
//! Only the launch's own stack counts: another stack's messages are counted by stack id
//! ([`BusStats::other_stacks`]) and otherwise ignored, and each operator command is taken
//! once however many copies arrive.

use std::collections::BTreeMap;
use std::time::Instant;

use lcm::Message;
use lcmtypes::dualarm::{
    ArmStatus, ConfigFile, LaunchConfig, LaunchStatus, ModuleStatus, PlannerStatus,
    ResolutionStatus, StackControl,
};
use lcmtypes::header;
use module_kit::channels;
use module_kit::identity::{SeenCommands, control_admitted};

use crate::gaps::{GapTracker, peek_seq};
use crate::stack::OtherStacks;

/// The channels the launcher listens to (one subscription; arm statuses by fingerprint).
pub const MONITOR_CHANNELS: &str =
    "(MODULE_STATUS|PLANNER_STATUS|EE_STATE|STACK_CONTROL|LAUNCH_CONFIG|.*_STATUS)";

/// Whether `channel` is one of [`MONITOR_CHANNELS`] (the launcher listens on a routed URL
/// only if it carries one).
pub fn monitored(channel: &str) -> bool {
    [
        channels::MODULE_STATUS,
        channels::PLANNER_STATUS,
        channels::EE_STATE,
        channels::STACK_CONTROL,
        channels::LAUNCH_CONFIG,
    ]
    .contains(&channel)
        || channel.ends_with("_STATUS")
}

/// The latest status of one module.
#[derive(Debug, Clone)]
pub struct ModuleSeen {
    pub status: ModuleStatus,
    pub received: Instant,
    /// decode_errors of earlier instances (another pid under the same name).
    pub earlier_decode_errors: i64,
}

/// One module instance: its name and pid.
pub type Instance = (String, i32);

impl ModuleSeen {
    pub fn decode_errors(&self) -> i64 {
        self.earlier_decode_errors + self.status.decode_errors
    }
}

/// The latest LAUNCH_STATUS of another launcher of the stack (a launch across hosts).
#[derive(Debug, Clone)]
pub struct LauncherSeen {
    pub status: LaunchStatus,
    pub received: Instant,
}

/// Planner statistics over the run.
#[derive(Debug, Clone, Default)]
pub struct PlannerStats {
    pub messages: u64,
    pub latest: Option<PlannerStatus>,
    /// Planner time `t` of the first status with `goal_reached`.
    pub goal_reached_t: Option<f64>,
    pub goal_reached_at: Option<Instant>,
    pub min_margin: Option<f64>,
    pub min_margin_m: Option<f64>,
    pub min_agent_clearance: Option<f64>,
    pub min_obstacle_clearance: Option<f64>,
    /// The first fault reported (state Faulted).
    pub fault: Option<String>,
}

/// Link distances over the run (RESOLUTION_STATUS).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStats {
    /// m: the smallest `min_distance` reported and its pair (`None`: no pair reported).
    pub closest: Option<(f64, String)>,
    /// Statuses with FLAG_CLEARANCE_ACTIVE.
    pub constrained: u64,
    /// The first status with FLAG_CLEARANCE_STOP was seen.
    pub stopped: bool,
}

impl LinkStats {
    pub fn observe(&mut self, s: &ResolutionStatus) {
        let d = s.min_distance;
        if d.is_finite()
            && d < ResolutionStatus::NO_DISTANCE
            && !s.closest_pair.is_empty()
            && self.closest.as_ref().is_none_or(|(best, _)| d < *best)
        {
            self.closest = Some((d, s.closest_pair.clone()));
        }
        if s.flags & ResolutionStatus::FLAG_CLEARANCE_ACTIVE != 0 {
            self.constrained += 1;
        }
        if s.flags & ResolutionStatus::FLAG_CLEARANCE_STOP != 0 {
            self.stopped = true;
        }
    }
}

fn min_opt(acc: &mut Option<f64>, v: f64) {
    if v.is_finite() {
        *acc = Some(acc.map_or(v, |a| a.min(v)));
    }
}

impl PlannerStats {
    pub fn observe(&mut self, s: PlannerStatus, now: Instant) {
        self.messages += 1;
        if s.goal_reached && self.goal_reached_t.is_none() {
            self.goal_reached_t = Some(s.t);
            self.goal_reached_at = Some(now);
        }
        if s.num_components > 0 {
            min_opt(&mut self.min_margin, s.min_margin);
            min_opt(&mut self.min_margin_m, s.min_margin_m);
        }
        // Agent–agent edges first: n(n−1)/2 of them for n agents, then agent–obstacle.
        let n = s.num_agents.max(0) as usize;
        let pairs = (n * n.saturating_sub(1) / 2).min(s.clearance.len());
        for &c in &s.clearance[..pairs] {
            min_opt(&mut self.min_agent_clearance, c);
        }
        for &c in &s.clearance[pairs..] {
            min_opt(&mut self.min_obstacle_clearance, c);
        }
        if s.state == PlannerStatus::STATE_FAULTED && self.fault.is_none() {
            self.fault = Some(if s.fault.is_empty() {
                "PLANNER_STATUS state Faulted".to_string()
            } else {
                s.fault.clone()
            });
        }
        self.latest = Some(s);
    }

    /// Largest distance to goal in the latest status.
    pub fn goal_distance(&self) -> Option<f64> {
        let s = self.latest.as_ref()?;
        s.goal_distance.iter().copied().reduce(f64::max)
    }

    /// Largest |e| in the latest status.
    pub fn max_abs_error(&self) -> Option<f64> {
        let s = self.latest.as_ref()?;
        s.e.iter().map(|e| e.abs()).reduce(f64::max)
    }
}

/// One arm's statistics over the run.
#[derive(Debug, Clone, Default)]
pub struct ArmStats {
    pub arm_name: String,
    pub messages: u64,
    /// Largest |velocity| per joint, rad/s.
    pub max_speed: Vec<f64>,
    /// Statuses flagged as lockstep retries.
    pub retries: u64,
}

impl ArmStats {
    pub fn observe(&mut self, s: &ArmStatus) {
        self.messages += 1;
        if self.arm_name.is_empty() {
            self.arm_name = s.arm_name.clone();
        }
        if s.flags & ArmStatus::FLAG_RETRY != 0 {
            self.retries += 1;
        }
        if self.max_speed.len() < s.velocity.len() {
            self.max_speed.resize(s.velocity.len(), 0.0);
        }
        for (m, v) in self.max_speed.iter_mut().zip(&s.velocity) {
            if v.is_finite() {
                *m = m.max(v.abs());
            }
        }
    }
}

/// Everything the launcher collected from the bus.
#[derive(Debug, Default)]
pub struct BusStats {
    /// The launch's stack: only its messages count. (`Default`: 0, for tests whose
    /// messages leave the stack id unset.)
    pub stack_id: i64,
    /// Messages of other stacks, ignored, by stack id.
    pub other_stacks: OtherStacks,
    /// Stacks heard for the first time since the launcher last took them (to warn once).
    pub new_other_stacks: Vec<i64>,
    /// Operator commands taken already (their copies are not).
    seen_commands: SeenCommands,
    pub modules: BTreeMap<String, ModuleSeen>,
    /// When each instance's first Running status arrived (one drain may hold several
    /// statuses of a module: a short Running must not be missed). By pid, so that another
    /// process of the same name on the bus is not taken for the launched one.
    pub running_since: BTreeMap<Instance, Instant>,
    /// Each instance's first Faulted status: when, and its last_error.
    pub faulted: BTreeMap<Instance, (Instant, String)>,
    /// STACK_CONTROL messages not yet handled by the supervisor.
    pub controls: Vec<StackControl>,
    pub planner: PlannerStats,
    pub links: LinkStats,
    /// By channel.
    pub arms: BTreeMap<String, ArmStats>,
    pub ee_state_messages: u64,
    /// Seqs on the channels the launcher listens to (the recorder sees every channel).
    pub gaps: GapTracker,
    /// Messages on these channels that failed to decode.
    pub decode_errors: u64,
    /// The other launchers of the stack (a launch across hosts), by host: their own host's
    /// processes and how their run goes.
    pub launchers: BTreeMap<String, LauncherSeen>,
    /// This launcher's own instance: its LAUNCH_STATUS is not another's.
    pub own_launcher: i64,
    /// This launcher's host and the configuration files it read (LAUNCH_CONFIG's), to
    /// compare with another host's launcher of the stack.
    pub own_host: String,
    pub own_files: Vec<ConfigFile>,
    /// Hosts whose LAUNCH_CONFIG was compared with this launcher's (once each).
    configs_compared: std::collections::BTreeSet<String>,
    /// Hosts whose configuration files differ from this launcher's, with what differs, since
    /// the launcher last took them (to warn once).
    pub new_config_differences: Vec<(String, Vec<String>)>,
}

impl BusStats {
    /// Statistics of the stack `stack_id`.
    pub fn new(stack_id: i64) -> BusStats {
        BusStats {
            stack_id,
            ..Default::default()
        }
    }

    /// Observes one raw message from [`MONITOR_CHANNELS`].
    pub fn observe(&mut self, channel: &str, data: &[u8], now: Instant) {
        let fingerprint = data
            .get(..8)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_be_bytes);
        let stack = fingerprint
            .filter(|f| header::STACK_TYPES.contains(f))
            .and_then(|_| header::stack_id(data));
        if let Some(id) = stack
            && id != self.stack_id
        {
            // A stop to every stack (id 0) is the one message of no stack the launch obeys.
            let stop_to_all = fingerprint == Some(StackControl::FINGERPRINT)
                && StackControl::decode(data).is_ok_and(|c| control_admitted(&c, self.stack_id));
            if !stop_to_all {
                if self.other_stacks.heard(id) {
                    self.new_other_stacks.push(id);
                }
                return;
            }
        }
        if let Some(seq) = peek_seq(data) {
            self.gaps.observe(channel, seq);
        }
        match channel {
            channels::MODULE_STATUS => match ModuleStatus::decode(data) {
                Ok(s) => self.on_module_status(s, now),
                Err(_) => self.decode_errors += 1,
            },
            channels::STACK_CONTROL => match StackControl::decode(data) {
                Ok(c) => {
                    if self.seen_commands.first_time(c.command_id) {
                        if c.command == StackControl::COMMAND_RESET {
                            // A new run in every module: its seqs are no gap.
                            self.gaps.new_baseline();
                        }
                        self.controls.push(c);
                    }
                }
                Err(_) => self.decode_errors += 1,
            },
            channels::PLANNER_STATUS => match PlannerStatus::decode(data) {
                Ok(s) => self.planner.observe(s, now),
                Err(_) => self.decode_errors += 1,
            },
            channels::EE_STATE => self.ee_state_messages += 1,
            channels::LAUNCH_CONFIG => match LaunchConfig::decode(data) {
                Ok(c) if c.host != self.own_host && !self.configs_compared.contains(&c.host) => {
                    let differences =
                        crate::stack::config_differences(&self.own_files, &c.files, &c.host);
                    if !differences.is_empty() {
                        self.new_config_differences
                            .push((c.host.clone(), differences));
                    }
                    self.configs_compared.insert(c.host);
                }
                Ok(_) => {}
                Err(_) => self.decode_errors += 1,
            },
            channels::LAUNCH_STATUS => match LaunchStatus::decode(data) {
                Ok(l) if l.instance != self.own_launcher => {
                    self.launchers.insert(
                        l.host.clone(),
                        LauncherSeen {
                            status: l,
                            received: now,
                        },
                    );
                }
                Ok(_) => {}
                Err(_) => self.decode_errors += 1,
            },
            _ if fingerprint == Some(ArmStatus::FINGERPRINT) => match ArmStatus::decode(data) {
                Ok(s) => match self.arms.get_mut(channel) {
                    Some(a) => a.observe(&s),
                    None => {
                        let mut a = ArmStats::default();
                        a.observe(&s);
                        self.arms.insert(channel.to_string(), a);
                    }
                },
                Err(_) => self.decode_errors += 1,
            },
            _ if fingerprint == Some(ResolutionStatus::FINGERPRINT) => {
                match ResolutionStatus::decode(data) {
                    Ok(s) => self.links.observe(&s),
                    Err(_) => self.decode_errors += 1,
                }
            }
            // LAUNCH_STATUS, ...: not the launcher's business here.
            _ => {}
        }
    }

    fn on_module_status(&mut self, s: ModuleStatus, now: Instant) {
        let instance = (s.name.clone(), s.pid);
        if s.state == ModuleStatus::STATE_RUNNING {
            self.running_since.entry(instance.clone()).or_insert(now);
        }
        if s.state == ModuleStatus::STATE_FAULTED {
            self.faulted
                .entry(instance)
                .or_insert_with(|| (now, s.last_error.clone()));
        }
        match self.modules.get_mut(&s.name) {
            Some(seen) => {
                if seen.status.pid != s.pid {
                    seen.earlier_decode_errors += seen.status.decode_errors;
                }
                seen.status = s;
                seen.received = now;
            }
            None => {
                self.modules.insert(
                    s.name.clone(),
                    ModuleSeen {
                        status: s,
                        received: now,
                        earlier_decode_errors: 0,
                    },
                );
            }
        }
    }

    /// Sum of every module's decode_errors (all instances).
    pub fn module_decode_errors(&self) -> i64 {
        self.modules.values().map(ModuleSeen::decode_errors).sum()
    }

    /// Arm-status retries (FLAG_RETRY) over every arm.
    pub fn arm_retries(&self) -> u64 {
        self.arms.values().map(|a| a.retries).sum()
    }

    /// Messages per wall second for the progress line: EE_STATE if any, else PLANNER_STATUS.
    pub fn loop_messages(&self) -> u64 {
        if self.ee_state_messages > 0 {
            self.ee_state_messages
        } else {
            self.planner.messages
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planner(t: f64, goal: bool, clearance: Vec<f64>) -> Vec<u8> {
        PlannerStatus {
            t,
            num_agents: 2,
            dim: 2,
            goal_distance: vec![0.3, 0.5],
            goal_reached: goal,
            num_components: 2,
            e: vec![0.01, -0.02],
            rho: vec![1.0; 2],
            eps: vec![0.0; 2],
            margin: vec![0.4, 0.3],
            margin_m: vec![0.04, 0.03],
            min_margin: 0.3,
            min_margin_m: 0.03,
            num_edges: clearance.len() as i32,
            clearance,
            ..Default::default()
        }
        .encode()
        .unwrap()
    }

    #[test]
    fn planner_statistics_split_clearances_and_keep_the_first_goal_time() {
        let mut b = BusStats::default();
        let now = Instant::now();
        // 2 agents: 1 agent–agent edge, then 2 agent–obstacle edges.
        b.observe(
            "PLANNER_STATUS",
            &planner(0.1, false, vec![0.5, 0.2, 0.3]),
            now,
        );
        b.observe(
            "PLANNER_STATUS",
            &planner(0.2, true, vec![0.4, 0.25, 0.01]),
            now,
        );
        b.observe(
            "PLANNER_STATUS",
            &planner(0.3, true, vec![0.6, 0.2, 0.3]),
            now,
        );
        let p = &b.planner;
        assert_eq!(p.messages, 3);
        assert_eq!(p.goal_reached_t, Some(0.2));
        assert_eq!(p.min_agent_clearance, Some(0.4));
        assert_eq!(p.min_obstacle_clearance, Some(0.01));
        assert_eq!(p.goal_distance(), Some(0.5));
        assert_eq!(p.max_abs_error(), Some(0.02));
        assert_eq!(p.min_margin, Some(0.3));
        assert!(p.fault.is_none());
    }

    #[test]
    fn another_hosts_launcher_with_other_configuration_texts_is_named_once() {
        let file = |text: &str| ConfigFile {
            path: "../config/planner/exp1.ron".into(),
            text: text.into(),
        };
        let mut b = BusStats {
            stack_id: 7,
            own_host: "robot".into(),
            own_files: vec![file("(k: 1.0)")],
            ..Default::default()
        };
        let config = |host: &str, stack_id: i64, text: &str| {
            LaunchConfig {
                stack_id,
                host: host.into(),
                num_files: 1,
                files: vec![file(text)],
                ..Default::default()
            }
            .encode()
            .unwrap()
        };
        let now = Instant::now();
        // Its own (the bus loops it back), a host with the same texts, another stack's.
        b.observe("LAUNCH_CONFIG", &config("robot", 7, "(k: 2.0)"), now);
        b.observe("LAUNCH_CONFIG", &config("station", 7, "(k: 1.0)"), now);
        b.observe("LAUNCH_CONFIG", &config("lab", 8, "(k: 2.0)"), now);
        assert!(b.new_config_differences.is_empty());
        // A host whose texts differ: named once, however often it publishes.
        for _ in 0..3 {
            b.observe("LAUNCH_CONFIG", &config("cart", 7, "(k: 2.0)"), now);
        }
        assert_eq!(
            b.new_config_differences,
            [(
                "cart".to_string(),
                vec!["../config/planner/exp1.ron differs".to_string()]
            )]
        );
        assert_eq!(b.decode_errors, 0);
    }

    #[test]
    fn arm_statuses_are_found_by_fingerprint() {
        let mut b = BusStats::default();
        let now = Instant::now();
        for (seq, v, flags) in [(0, [0.1, -0.5], 0), (0, [0.2, 0.1], ArmStatus::FLAG_RETRY)] {
            let s = ArmStatus {
                seq,
                arm_name: "left_arm".into(),
                num_joints: 2,
                position: vec![0.0; 2],
                velocity: v.to_vec(),
                commanded_velocity: vec![0.0; 2],
                flags,
                ..Default::default()
            };
            b.observe("LEFT_ARM_STATUS", &s.encode().unwrap(), now);
        }
        let a = &b.arms["LEFT_ARM_STATUS"];
        assert_eq!(a.max_speed, vec![0.2, 0.5]);
        assert_eq!(a.retries, 1);
        assert_eq!(b.gaps.channels["LEFT_ARM_STATUS"].repeats, 1);
        // A LAUNCH_STATUS also ends in _STATUS but is no arm.
        b.observe(
            "LAUNCH_STATUS",
            &lcmtypes::dualarm::LaunchStatus::default().encode().unwrap(),
            now,
        );
        assert_eq!(b.arms.len(), 1);
        assert_eq!(b.decode_errors, 0);
    }

    #[test]
    fn module_decode_errors_survive_a_restart() {
        let mut b = BusStats::default();
        let now = Instant::now();
        for (pid, errors) in [(10, 2), (10, 3), (11, 1)] {
            let s = ModuleStatus {
                name: "k".into(),
                pid,
                decode_errors: errors,
                ..Default::default()
            };
            b.observe("MODULE_STATUS", &s.encode().unwrap(), now);
        }
        assert_eq!(b.module_decode_errors(), 4);
        b.observe("MODULE_STATUS", b"garbage", now);
        assert_eq!(b.decode_errors, 1);
    }

    #[test]
    fn a_short_running_state_is_remembered_and_faults_kept() {
        let mut b = BusStats::default();
        let now = Instant::now();
        for (state, err) in [
            (ModuleStatus::STATE_STARTING, ""),
            (ModuleStatus::STATE_RUNNING, ""),
            (ModuleStatus::STATE_FAULTED, "sensor lost"),
            (ModuleStatus::STATE_STOPPED, ""),
        ] {
            let s = ModuleStatus {
                name: "k".into(),
                pid: 5,
                state,
                last_error: err.into(),
                ..Default::default()
            };
            b.observe("MODULE_STATUS", &s.encode().unwrap(), now);
        }
        let k = ("k".to_string(), 5);
        assert_eq!(b.running_since.get(&k), Some(&now));
        assert_eq!(b.faulted[&k].1, "sensor lost");
        // Another instance (pid) has its own record.
        let s = ModuleStatus {
            name: "k".into(),
            pid: 6,
            state: ModuleStatus::STATE_STARTING,
            ..Default::default()
        };
        b.observe("MODULE_STATUS", &s.encode().unwrap(), now);
        assert!(!b.running_since.contains_key(&("k".to_string(), 6)));
        assert_eq!(b.modules["k"].status.pid, 6);
    }
}
