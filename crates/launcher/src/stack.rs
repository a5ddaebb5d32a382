//! The launch's stack identity (docs/architecture.md#stack-identity): the stack id a launch
//! runs with (random, `--stack-id`, or `--stack-id-from LOG` for a replay of that log), the
//! launch file's digest, what the launcher hears of other stacks on its bus, and the survey
//! of the bus before a launch ([`BusSurvey`], docs/architecture.md#one-bus-one-stack): which
//! other stacks are live there, named for the refusal.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, anyhow};
use lcm::LogReader;
use lcmtypes::dualarm::{ConfigFile, LaunchConfig, LaunchStatus, ModuleStatus};
use lcmtypes::{Message, header, legacy};
use module_kit::identity::random_id;
use sha2::{Digest, Sha256};

/// Where a launch's stack id comes from.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum StackChoice {
    /// A random one (every launch its own stack).
    #[default]
    Random,
    /// `--stack-id ID`.
    Given(i64),
    /// `--stack-id-from LOG`: the stack the log was recorded from.
    FromLog(std::path::PathBuf),
}

impl StackChoice {
    /// The stack id; reading the log for [`StackChoice::FromLog`].
    pub fn resolve(&self) -> anyhow::Result<i64> {
        match self {
            StackChoice::Random => Ok(random_id()),
            StackChoice::Given(id) => Ok(*id),
            StackChoice::FromLog(path) => stack_id_of_log(path),
        }
    }
}

/// The stack a log was recorded from: its LAUNCH_CONFIG's or LAUNCH_STATUS's, else that of
/// its first stack message. A log of several stacks gives the launcher's (the recorder
/// records its own launch's), and without a launcher the first one heard.
pub fn stack_id_of_log(path: &Path) -> anyhow::Result<i64> {
    let reader =
        LogReader::open(path).with_context(|| format!("--stack-id-from {}", path.display()))?;
    let mut first = None;
    let mut older = 0u64;
    for ev in reader {
        let fingerprint = header::fingerprint(&ev.data);
        let launcher = fingerprint == Some(LaunchConfig::FINGERPRINT)
            || fingerprint == Some(LaunchStatus::FINGERPRINT);
        let stack = fingerprint
            .filter(|f| header::STACK_TYPES.contains(f))
            .and_then(|_| header::stack_id(&ev.data))
            .filter(|&id| id != header::EVERY_STACK);
        match stack {
            Some(id) if launcher => return Ok(id),
            Some(id) => {
                first.get_or_insert(id);
            }
            None if legacy::older_format(&ev.data).is_some() => older += 1,
            None => {}
        }
    }
    match first {
        Some(id) => Ok(id),
        None if older > 0 => Err(anyhow!(
            "--stack-id-from {}: the log was {}: it has no stack id ({older} messages of the \
             old types); give the replay a stack with --stack-id ID",
            path.display(),
            legacy::NOTE
        )),
        None => Err(anyhow!(
            "--stack-id-from {}: no message of a stack in the log",
            path.display()
        )),
    }
}

/// The launch file's digest as LAUNCH_STATUS and LAUNCH_CONFIG carry it: hex SHA-256 of its
/// bytes (what `sha256sum FILE` prints).
pub fn launch_digest(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Messages of other stacks the launcher heard (and ignored), by stack id.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OtherStacks {
    pub by_stack: BTreeMap<i64, u64>,
}

impl OtherStacks {
    /// Counts one; true the first time this stack is heard.
    pub fn heard(&mut self, stack_id: i64) -> bool {
        let n = self.by_stack.entry(stack_id).or_insert(0);
        *n += 1;
        *n == 1
    }

    pub fn total(&self) -> u64 {
        self.by_stack.values().sum()
    }
}

/// A launcher that has not finished.
pub fn launcher_live(l: &LaunchStatus) -> bool {
    l.state != LaunchStatus::STATE_FINISHED
}

/// A module starting, running, stopping or faulted (the runtime's notion of a live instance).
pub fn module_live(m: &ModuleStatus) -> bool {
    matches!(
        m.state,
        ModuleStatus::STATE_STARTING
            | ModuleStatus::STATE_RUNNING
            | ModuleStatus::STATE_STOPPING
            | ModuleStatus::STATE_FAULTED
    )
}

/// What one stack said on the bus during a survey: each launcher's and each module's latest
/// status (by instance), and the URLs it was heard on.
#[derive(Debug, Clone, Default)]
pub struct HeardStack {
    pub stack_id: i64,
    pub launchers: BTreeMap<i64, LaunchStatus>,
    pub modules: BTreeMap<i64, ModuleStatus>,
    pub urls: Vec<String>,
}

impl HeardStack {
    fn heard_on(&mut self, url: &str) {
        if !self.urls.iter().any(|u| u == url) {
            self.urls.push(url.to_string());
        }
    }

    /// A launcher that has not finished, or a live module ([`launcher_live`], [`module_live`]).
    pub fn is_live(&self) -> bool {
        self.launchers.values().any(launcher_live) || self.modules.values().any(module_live)
    }

    /// Names the stack: its launch (name, file, host, launcher pid) from LAUNCH_STATUS, else
    /// its modules (name, pid, host) from MODULE_STATUS; and where it was heard.
    pub fn describe(&self) -> String {
        let on = |host: &str| {
            if host.is_empty() {
                "an unnamed host".to_string()
            } else {
                format!("host {host}")
            }
        };
        let who = match self
            .launchers
            .values()
            .find(|l| l.state != LaunchStatus::STATE_FINISHED)
            .or_else(|| self.launchers.values().next())
        {
            Some(l) => format!(
                "launch {} ({}) on {}, launcher pid {}",
                l.launch_name,
                if l.launch_path.is_empty() {
                    "launch file not given"
                } else {
                    &l.launch_path
                },
                on(&l.host),
                l.pid
            ),
            None => {
                let modules: Vec<String> = self
                    .modules
                    .values()
                    .map(|m| format!("{} (pid {} on {})", m.name, m.pid, on(&m.host)))
                    .collect();
                format!("no launcher heard; modules {}", modules.join(", "))
            }
        };
        format!(
            "stack {}: {who}; heard on {}",
            self.stack_id,
            self.urls.join(", ")
        )
    }
}

/// The bus as heard before a launch: every stack's LAUNCH_STATUS and MODULE_STATUS.
#[derive(Debug, Clone, Default)]
pub struct BusSurvey {
    pub stacks: BTreeMap<i64, HeardStack>,
}

impl BusSurvey {
    fn stack(&mut self, stack_id: i64, url: &str) -> &mut HeardStack {
        let s = self.stacks.entry(stack_id).or_insert_with(|| HeardStack {
            stack_id,
            ..Default::default()
        });
        s.heard_on(url);
        s
    }

    /// A LAUNCH_STATUS heard on `url` (stack id 0 names no stack: ignored).
    pub fn launch_status(&mut self, url: &str, l: LaunchStatus) {
        if l.stack_id != header::EVERY_STACK {
            self.stack(l.stack_id, url).launchers.insert(l.instance, l);
        }
    }

    /// A MODULE_STATUS heard on `url` (stack id 0 names no stack: ignored).
    pub fn module_status(&mut self, url: &str, m: ModuleStatus) {
        if m.stack_id != header::EVERY_STACK {
            self.stack(m.stack_id, url).modules.insert(m.instance, m);
        }
    }

    /// The live stacks other than `own`: a launch with this stack id refuses to start while
    /// there is one. `own` itself may be live (a replay of its log, another host's part).
    pub fn live_others(&self, own: i64) -> Vec<&HeardStack> {
        self.stacks
            .values()
            .filter(|s| s.stack_id != own && s.is_live())
            .collect()
    }
}

/// Who this launcher is in a launch across hosts, for [`join_across_hosts`].
#[derive(Debug, Clone)]
pub struct HostLaunch<'a> {
    pub launch_name: &'a str,
    pub launch_digest: &'a str,
    /// This launcher's host (the launch file's name for it).
    pub host: &'a str,
    /// The stack id it claimed while it listened (its own, unless it adopts another).
    pub candidate: i64,
    /// `--stack-id` or `--stack-id-from` chose it: it is never traded for another.
    pub given: bool,
}

/// What a launcher across hosts does after listening to the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Join {
    /// Run with its own candidate stack id (the first launcher of the launch).
    Own,
    /// Another host's launcher of the same launch runs this stack: join it.
    Adopt { stack_id: i64, hosts: Vec<String> },
    /// Nothing starts (exit 5): each reason names what was heard.
    Refuse(Vec<String>),
}

/// A launcher still listening before it starts anything publishes LAUNCH_STATUS Starting with
/// no processes: its claim of a stack id (see [`join_across_hosts`]).
pub fn is_claim(l: &LaunchStatus) -> bool {
    l.state == LaunchStatus::STATE_STARTING && l.processes.is_empty()
}

/// One launch across hosts is one stack (docs/architecture.md#across-hosts): the first
/// launcher chooses the stack id, the others adopt it. A live stack of the same launch (name
/// and digest) whose launchers run on other hosts is joined; when two launchers listen at the
/// same time (both only claims) the smaller stack id is the one both keep. A launcher of
/// this host already running, several stacks of the launch, a given stack id that differs, or
/// any other live stack refuse the start.
pub fn join_across_hosts(survey: &BusSurvey, me: &HostLaunch<'_>) -> Join {
    let mut refuse = Vec::new();
    let mut joinable: Vec<(&HeardStack, Vec<String>)> = Vec::new();
    for stack in survey.stacks.values() {
        let live: Vec<&LaunchStatus> = stack
            .launchers
            .values()
            .filter(|l| l.state != LaunchStatus::STATE_FINISHED)
            .collect();
        let same_launch = |l: &&LaunchStatus| {
            l.launch_name == me.launch_name && l.launch_digest == me.launch_digest
        };
        if let Some(mine) = live.iter().find(|l| same_launch(l) && l.host == me.host)
            && stack.stack_id != me.candidate
        {
            refuse.push(format!(
                "a launcher of host `{}` already runs this launch (stack {}, pid {}): one \
                 launcher per host",
                me.host, stack.stack_id, mine.pid
            ));
            continue;
        }
        if stack.stack_id == me.candidate || !stack.is_live() {
            continue;
        }
        let ours = !live.is_empty() && live.iter().all(same_launch);
        if !ours {
            refuse.push(format!(
                "another stack is live on the bus: {}",
                stack.describe()
            ));
            continue;
        }
        let only_claims = live.iter().all(|l| is_claim(l)) && stack.modules.is_empty();
        if only_claims && stack.stack_id > me.candidate {
            // Listening at the same time with a larger id: that launcher adopts ours.
            continue;
        }
        let mut hosts: Vec<String> = live.iter().map(|l| l.host.clone()).collect();
        hosts.sort();
        hosts.dedup();
        joinable.push((stack, hosts));
    }
    if !refuse.is_empty() {
        return Join::Refuse(refuse);
    }
    match joinable.as_slice() {
        [] => Join::Own,
        [(stack, hosts)] if !me.given => Join::Adopt {
            stack_id: stack.stack_id,
            hosts: hosts.clone(),
        },
        [(stack, _)] => Join::Refuse(vec![format!(
            "this launch already runs as {} and --stack-id gives {}: leave it out to join it",
            stack.describe(),
            me.candidate
        )]),
        several => Join::Refuse(
            several
                .iter()
                .map(|(s, _)| format!("this launch runs as several stacks: {}", s.describe()))
                .collect(),
        ),
    }
}

/// What differs between the configuration files this launcher read and another host's
/// (LAUNCH_CONFIG `files`, paths relative to the launch file's folder): a launch across hosts
/// from checkouts that differ runs each host with its own texts, and each records its own.
/// Empty when they are the same.
pub fn config_differences(
    own: &[ConfigFile],
    other: &[ConfigFile],
    other_host: &str,
) -> Vec<String> {
    let texts = |files: &[ConfigFile]| -> BTreeMap<String, String> {
        files
            .iter()
            .map(|f| (f.path.clone(), f.text.clone()))
            .collect()
    };
    let (mine, theirs) = (texts(own), texts(other));
    let mut differences = Vec::new();
    for (path, text) in &mine {
        match theirs.get(path) {
            Some(t) if t == text => {}
            Some(_) => differences.push(format!("{path} differs")),
            None => differences.push(format!("{path} is not read on {other_host}")),
        }
    }
    for path in theirs.keys().filter(|p| !mine.contains_key(*p)) {
        differences.push(format!("{path} is read only on {other_host}"));
    }
    differences
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_files_that_differ_between_hosts_are_named() {
        let file = |path: &str, text: &str| ConfigFile {
            path: path.into(),
            text: text.into(),
        };
        let own = [
            file("../config/planner/exp1.ron", "(a: 1)"),
            file("../config/robots/dumbo.ron", "(r)"),
        ];
        assert!(config_differences(&own, &own, "station").is_empty());
        let other = [
            file("../config/robots/dumbo.ron", "(r)"),
            file("../config/planner/exp1.ron", "(a: 2)"),
            file("../config/scenarios/exp1.ron", "(s)"),
        ];
        assert_eq!(
            config_differences(&own, &other, "station"),
            [
                "../config/planner/exp1.ron differs",
                "../config/scenarios/exp1.ron is read only on station"
            ]
        );
        assert_eq!(
            config_differences(&other, &own, "robot"),
            [
                "../config/planner/exp1.ron differs",
                "../config/scenarios/exp1.ron is not read on robot"
            ]
        );
    }
    use lcmtypes::dualarm::{ArmStatus, ModuleStatus};

    #[test]
    fn the_digest_is_sha256_in_hex() {
        // `printf abc | sha256sum`
        assert_eq!(
            launch_digest(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    fn log(events: &[(&str, Vec<u8>)]) -> tempfile::NamedTempFile {
        let file = tempfile::NamedTempFile::new().unwrap();
        let mut log = lcm::EventLog::create(file.path()).unwrap();
        for (i, (channel, data)) in events.iter().enumerate() {
            log.write(i as i64, channel, data).unwrap();
        }
        log.flush().unwrap();
        file
    }

    #[test]
    fn a_log_gives_its_launchers_stack_else_its_first() {
        let module = |stack_id| {
            ModuleStatus {
                stack_id,
                ..Default::default()
            }
            .encode()
            .unwrap()
        };
        let launch = LaunchStatus {
            stack_id: 7,
            ..Default::default()
        }
        .encode()
        .unwrap();
        let l = log(&[
            ("MODULE_STATUS", module(5)),
            ("LAUNCH_STATUS", launch),
            ("MODULE_STATUS", module(7)),
        ]);
        assert_eq!(stack_id_of_log(l.path()).unwrap(), 7);
        let l = log(&[
            ("X", b"not a stack message at all".to_vec()),
            ("MODULE_STATUS", module(0)),
            ("MODULE_STATUS", module(5)),
        ]);
        assert_eq!(stack_id_of_log(l.path()).unwrap(), 5);
        let l = log(&[("X", b"nothing".to_vec())]);
        assert!(
            stack_id_of_log(l.path())
                .unwrap_err()
                .to_string()
                .contains("no message of a stack")
        );
    }

    fn launch(stack_id: i64, instance: i64, state: i8) -> LaunchStatus {
        LaunchStatus {
            stack_id,
            instance,
            state,
            launch_name: "exp1".into(),
            launch_path: "launch/exp1.ron".into(),
            host: "lab-pc".into(),
            pid: 4242,
            ..Default::default()
        }
    }

    fn module(stack_id: i64, instance: i64, name: &str, state: i8) -> ModuleStatus {
        ModuleStatus {
            stack_id,
            instance,
            state,
            name: name.into(),
            host: "lab-pc".into(),
            pid: 77,
            ..Default::default()
        }
    }

    #[test]
    fn a_survey_names_the_other_live_stacks_only() {
        let mut survey = BusSurvey::default();
        // Our own stack (a replay of its log): never a reason to refuse.
        survey.launch_status("udpm://a", launch(5, 1, LaunchStatus::STATE_RUNNING));
        // A stack whose launcher finished and whose modules stopped: not live.
        survey.launch_status("udpm://a", launch(6, 2, LaunchStatus::STATE_RUNNING));
        survey.launch_status("udpm://a", launch(6, 2, LaunchStatus::STATE_FINISHED));
        survey.module_status(
            "udpm://a",
            module(6, 3, "planner", ModuleStatus::STATE_STOPPED),
        );
        // Stack id 0 is no stack.
        survey.module_status(
            "udpm://a",
            module(0, 4, "planner", ModuleStatus::STATE_RUNNING),
        );
        assert!(survey.live_others(5).is_empty(), "{survey:?}");
        // A live launch, heard on two URLs.
        survey.launch_status("udpm://a", launch(9, 5, LaunchStatus::STATE_STARTING));
        survey.module_status(
            "udpm://b",
            module(9, 6, "sim-arm", ModuleStatus::STATE_RUNNING),
        );
        let others = survey.live_others(5);
        assert_eq!(others.len(), 1, "{survey:?}");
        assert_eq!(
            others[0].describe(),
            "stack 9: launch exp1 (launch/exp1.ron) on host lab-pc, launcher pid 4242; heard on \
             udpm://a, udpm://b"
        );
        // Our stack id makes the stack ours; theirs makes ours the other.
        assert_eq!(survey.live_others(9)[0].stack_id, 5);
    }

    #[test]
    fn a_stack_of_modules_alone_is_named_by_its_modules() {
        let mut survey = BusSurvey::default();
        for state in [
            ModuleStatus::STATE_STARTING,
            ModuleStatus::STATE_RUNNING,
            ModuleStatus::STATE_STOPPING,
            ModuleStatus::STATE_FAULTED,
        ] {
            survey.module_status("udpm://a", module(3, 1, "planner", state));
            assert_eq!(survey.live_others(5).len(), 1, "state {state}");
        }
        survey.module_status(
            "udpm://a",
            module(3, 1, "planner", ModuleStatus::STATE_STOPPED),
        );
        assert!(survey.live_others(5).is_empty());
        survey.module_status(
            "udpm://a",
            module(3, 2, "kinematics", ModuleStatus::STATE_RUNNING),
        );
        assert_eq!(
            survey.live_others(5)[0].describe(),
            "stack 3: no launcher heard; modules planner (pid 77 on host lab-pc), kinematics \
             (pid 77 on host lab-pc); heard on udpm://a"
        );
    }

    #[test]
    fn an_old_format_log_has_no_stack_id_and_says_so() {
        // An arm status as the previous message set encoded it (see lcmtypes/legacy/).
        let (fingerprint, _) = legacy::OLDER_FORMAT
            .iter()
            .find(|(_, name)| *name == "dualarm.arm_status_t")
            .unwrap();
        let mut old = ArmStatus::default().encode().unwrap();
        old[..8].copy_from_slice(&fingerprint.to_be_bytes());
        let l = log(&[("LEFT_ARM_STATUS", old)]);
        let e = stack_id_of_log(l.path()).unwrap_err().to_string();
        assert!(
            e.contains(legacy::NOTE) && e.contains("--stack-id ID"),
            "{e}"
        );
    }

    fn host_launch(stack_id: i64, instance: i64, host: &str, claim: bool) -> LaunchStatus {
        let mut l = launch(stack_id, instance, LaunchStatus::STATE_STARTING);
        l.launch_digest = "d1".into();
        l.host = host.into();
        if !claim {
            l.state = LaunchStatus::STATE_RUNNING;
            l.processes = vec![Default::default()];
        }
        l
    }

    fn me(candidate: i64) -> HostLaunch<'static> {
        HostLaunch {
            launch_name: "exp1",
            launch_digest: "d1",
            host: "station",
            candidate,
            given: false,
        }
    }

    #[test]
    fn the_second_host_adopts_the_running_stack_of_the_same_launch() {
        let mut survey = BusSurvey::default();
        assert_eq!(join_across_hosts(&survey, &me(50)), Join::Own);
        survey.launch_status("udpm://a", host_launch(90, 1, "robot", false));
        assert_eq!(
            join_across_hosts(&survey, &me(50)),
            Join::Adopt {
                stack_id: 90,
                hosts: vec!["robot".into()]
            }
        );
        // A committed launcher keeps its id whatever ours is.
        assert_eq!(
            join_across_hosts(&survey, &me(95)),
            Join::Adopt {
                stack_id: 90,
                hosts: vec!["robot".into()]
            }
        );
        // Another launch file (digest) is another stack: refused.
        let mut other = host_launch(70, 2, "robot", false);
        other.launch_digest = "d2".into();
        survey.launch_status("udpm://a", other);
        assert!(matches!(join_across_hosts(&survey, &me(50)), Join::Refuse(r) if r.len() == 1));
    }

    #[test]
    fn two_launchers_listening_at_once_keep_the_smaller_id() {
        let mut survey = BusSurvey::default();
        survey.launch_status("udpm://a", host_launch(40, 1, "robot", true));
        // Ours is larger: we adopt theirs; theirs is larger: they adopt ours.
        assert!(matches!(
            join_across_hosts(&survey, &me(50)),
            Join::Adopt { stack_id: 40, .. }
        ));
        assert_eq!(join_across_hosts(&survey, &me(30)), Join::Own);
    }

    #[test]
    fn one_launcher_per_host_and_a_given_id_is_never_traded() {
        let mut survey = BusSurvey::default();
        survey.launch_status("udpm://a", host_launch(90, 1, "station", false));
        let Join::Refuse(r) = join_across_hosts(&survey, &me(50)) else {
            panic!("a second launcher of host station was not refused");
        };
        assert!(r[0].contains("already runs this launch"), "{r:?}");
        let mut survey = BusSurvey::default();
        survey.launch_status("udpm://a", host_launch(90, 1, "robot", false));
        let given = HostLaunch {
            given: true,
            ..me(50)
        };
        let Join::Refuse(r) = join_across_hosts(&survey, &given) else {
            panic!("a given stack id was traded");
        };
        assert!(r[0].contains("--stack-id gives 50"), "{r:?}");
        // Given the running stack's own id: joined as its own.
        let given = HostLaunch {
            given: true,
            ..me(90)
        };
        assert_eq!(join_across_hosts(&survey, &given), Join::Own);
    }
}
