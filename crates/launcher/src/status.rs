//! `dualarm status`: what the bus says about a run, procman-style: each launched process
//! (LAUNCH_STATUS) joined with its latest MODULE_STATUS; modules running without a launcher
//! are listed too. Per stack: every stack heard on the bus is shown apart under its stack id
//! (`--stack-id` shows one), a launch's processes joined only with its own stack's modules,
//! with the planner's latest PLANNER_STATUS (planner time, goal distance, formation error,
//! bound margin). Exit 0 when a shown stack runs (a launcher not finished or a live module),
//! else 1 ([`NOTHING_RUNS`], as `dualarm hold` exits when no module answers).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use lcm::Lcm;
use lcmtypes::dualarm::{LaunchStatus, ModuleStatus, PlannerStatus, ProcessStatus};
use module_kit::channels;

use crate::stack::{launcher_live, module_live};

/// `dualarm status`'s exit code when no stack it shows runs.
pub const NOTHING_RUNS: i32 = 1;

/// How long a one-shot `dualarm status` listens (every status is published at 1 Hz)...
pub const LISTEN: Duration = Duration::from_millis(1500);
/// ...and at most, while a launched process that runs has no MODULE_STATUS yet.
pub const LISTEN_MAX: Duration = Duration::from_secs(3);

/// A launched process is running but its module was not heard yet.
fn missing_module(heard: &Heard) -> bool {
    heard.launch.as_ref().is_some_and(|l| {
        l.processes.iter().any(|p| {
            p.state == ProcessStatus::STATE_RUNNING && !heard.modules.contains_key(&p.name)
        })
    })
}

pub fn process_state_name(code: i8) -> &'static str {
    match code {
        ProcessStatus::STATE_PENDING => "Pending",
        ProcessStatus::STATE_STARTING => "Starting",
        ProcessStatus::STATE_RUNNING => "Running",
        ProcessStatus::STATE_STOPPING => "Stopping",
        ProcessStatus::STATE_EXITED => "Exited",
        ProcessStatus::STATE_FAILED => "Failed",
        ProcessStatus::STATE_RESTARTING => "Restarting",
        _ => "?",
    }
}

pub fn launch_state_name(code: i8) -> &'static str {
    match code {
        LaunchStatus::STATE_STARTING => "Starting",
        LaunchStatus::STATE_RUNNING => "Running",
        LaunchStatus::STATE_STOPPING => "Stopping",
        LaunchStatus::STATE_FINISHED => "Finished",
        _ => "?",
    }
}

pub fn module_state_name(code: i8) -> &'static str {
    module_kit::State::from_code(code).map_or("?", |s| s.name())
}

/// What was heard on the bus (of one stack, for [`listen_stacks`]).
#[derive(Debug, Default, Clone)]
pub struct Heard {
    /// The stack heard ([`listen_stacks`]; `None` from [`listen`], which mixes them).
    pub stack_id: Option<i64>,
    pub launch: Option<LaunchStatus>,
    /// The same stack's launchers of other hosts (a launch across hosts), by host; each lists
    /// its own host's processes.
    pub other_hosts: BTreeMap<String, LaunchStatus>,
    pub modules: BTreeMap<String, ModuleStatus>,
    /// The latest PLANNER_STATUS ([`listen_stacks`] only).
    pub planner: Option<PlannerStatus>,
}

impl Heard {
    /// A LAUNCH_STATUS heard: the first launcher's host is the one shown first; a launcher of
    /// the same stack on another host is kept beside it (its claim while it listens, Starting
    /// with no processes, only until its run's status comes).
    pub fn add_launch(&mut self, l: LaunchStatus) {
        match &self.launch {
            Some(first) if first.host != l.host && first.stack_id == l.stack_id => {
                if !crate::stack::is_claim(&l) || !self.other_hosts.contains_key(&l.host) {
                    self.other_hosts.insert(l.host.clone(), l);
                }
            }
            _ => self.launch = Some(l),
        }
    }

    /// A launcher that has not finished, or a module starting, running, stopping or faulted.
    pub fn runs(&self) -> bool {
        self.launch.as_ref().is_some_and(launcher_live) || self.modules.values().any(module_live)
    }
}

/// Every stack heard, by stack id.
pub type Stacks = BTreeMap<i64, Heard>;

fn stack_entry(stacks: &mut Stacks, id: i64) -> &mut Heard {
    stacks.entry(id).or_insert_with(|| Heard {
        stack_id: Some(id),
        ..Default::default()
    })
}

/// Subscribes to LAUNCH_STATUS, MODULE_STATUS and PLANNER_STATUS, each filed under its stack id.
pub fn listen_stacks(lcm: &Lcm) -> anyhow::Result<(Rc<RefCell<Stacks>>, Vec<lcm::Subscription>)> {
    let stacks = Rc::new(RefCell::new(Stacks::new()));
    let s = stacks.clone();
    let launch = lcm.subscribe(channels::LAUNCH_STATUS, move |_: &str, l: LaunchStatus| {
        let id = l.stack_id;
        stack_entry(&mut s.borrow_mut(), id).add_launch(l);
    })?;
    let s = stacks.clone();
    let modules = lcm.subscribe(channels::MODULE_STATUS, move |_: &str, m: ModuleStatus| {
        stack_entry(&mut s.borrow_mut(), m.stack_id)
            .modules
            .insert(m.name.clone(), m);
    })?;
    let s = stacks.clone();
    let planner = lcm.subscribe(
        channels::PLANNER_STATUS,
        move |_: &str, p: PlannerStatus| {
            let id = p.stack_id;
            stack_entry(&mut s.borrow_mut(), id).planner = Some(p);
        },
    )?;
    Ok((stacks, vec![launch, modules, planner]))
}

/// Subscribes to LAUNCH_STATUS and MODULE_STATUS; the returned subscriptions keep it alive.
pub fn listen(lcm: &Lcm) -> anyhow::Result<(Rc<RefCell<Heard>>, Vec<lcm::Subscription>)> {
    listen_stack(lcm, None)
}

/// [`listen`] to one stack's statuses only (`None`: every stack's, mixed).
pub fn listen_stack(
    lcm: &Lcm,
    stack: Option<i64>,
) -> anyhow::Result<(Rc<RefCell<Heard>>, Vec<lcm::Subscription>)> {
    let heard = Rc::new(RefCell::new(Heard {
        stack_id: stack,
        ..Default::default()
    }));
    let ours = move |id: i64| stack.is_none_or(|s| s == id);
    let h = heard.clone();
    let launch = lcm.subscribe(channels::LAUNCH_STATUS, move |_: &str, s: LaunchStatus| {
        if ours(s.stack_id) {
            h.borrow_mut().add_launch(s)
        }
    })?;
    let h = heard.clone();
    let modules = lcm.subscribe(channels::MODULE_STATUS, move |_: &str, s: ModuleStatus| {
        if ours(s.stack_id) {
            h.borrow_mut().modules.insert(s.name.clone(), s);
        }
    })?;
    Ok((heard, vec![launch, modules]))
}

/// Handles messages until `deadline`.
pub fn pump(lcm: &Lcm, deadline: Instant) -> anyhow::Result<()> {
    loop {
        let now = Instant::now();
        if now >= deadline {
            return Ok(());
        }
        lcm.handle_timeout(deadline - now)?;
    }
}

fn module_columns(m: &ModuleStatus) -> String {
    format!(
        "{:<9} {:<4} {:>8.1} {:>9} {:>9} {:>4} {:>4} {:>4} {:>4}",
        module_state_name(m.state),
        if m.held { "yes" } else { "no" },
        m.uptime,
        m.messages_in,
        m.messages_out,
        m.decode_errors,
        m.bad_inputs,
        m.overruns,
        m.watchdog_trips
    )
}

fn module_details(out: &mut String, m: &ModuleStatus) {
    if m.num_counters > 0 {
        let counters: Vec<String> = m
            .counter_name
            .iter()
            .zip(&m.counter_value)
            .map(|(n, v)| format!("{n}={v}"))
            .collect();
        let _ = writeln!(out, "    counters: {}", counters.join(" "));
    }
    if !m.last_error.is_empty() {
        let _ = writeln!(out, "    last error: {}", m.last_error);
    }
}

fn planner_state_name(code: i8) -> &'static str {
    match code {
        PlannerStatus::STATE_WAITING => "Waiting",
        PlannerStatus::STATE_RUNNING => "Running",
        PlannerStatus::STATE_HELD => "Held",
        PlannerStatus::STATE_FAULTED => "Faulted",
        _ => "?",
    }
}

/// The largest of `values` (NaN ignored), `None` for none.
fn largest(values: impl Iterator<Item = f64>) -> Option<f64> {
    values.filter(|v| !v.is_nan()).reduce(f64::max)
}

/// The planner's line: planner time, the largest goal distance, the largest |e| of the
/// formation error and the smallest bound margin of one PLANNER_STATUS.
pub fn planner_line(p: &PlannerStatus) -> String {
    let mut line = format!(
        "planner: {} run {}, t {:.3} s",
        planner_state_name(p.state),
        p.run,
        p.t
    );
    match largest(p.goal_distance.iter().copied()) {
        Some(d) => {
            let _ = write!(line, " | goal distance {d:.4} m");
            if p.goal_reached {
                let _ = write!(line, " (reached, tolerance {:.4} m)", p.goal_tolerance);
            }
        }
        None => line.push_str(" | goal distance -"),
    }
    match largest(p.e.iter().map(|e| e.abs())) {
        Some(e) => {
            let _ = write!(
                line,
                " | formation error {e:.3e} m | margin {:.4} ({:.3e} m)",
                p.min_margin, p.min_margin_m
            );
        }
        None => line.push_str(" | formation error - | margin -"),
    }
    if !p.fault.is_empty() {
        let _ = write!(line, " | fault: {}", p.fault);
    }
    line
}

/// One launcher's header line and its processes (with their modules) into `out`.
fn render_launcher<'a>(
    out: &mut String,
    l: &'a LaunchStatus,
    heard: &Heard,
    header_module: &str,
    listed: &mut Vec<&'a str>,
) {
    let host = if l.host.is_empty() {
        String::new()
    } else {
        format!(" on {}", l.host)
    };
    let _ = write!(
        out,
        "launch {} (stack {}, launcher pid {}{host}): {}",
        l.launch_name,
        l.stack_id,
        l.pid,
        launch_state_name(l.state)
    );
    if !l.stop_reason.is_empty() {
        let _ = write!(out, ": {}", l.stop_reason);
    }
    let _ = writeln!(out, "\n  logs: {}", l.run_dir);
    let _ = writeln!(
        out,
        "{:<18} {:<10} {:>7} {:>4} {:>4}  | {header_module}",
        "NAME", "PROCESS", "PID", "RST", "EXIT"
    );
    for p in &l.processes {
        listed.push(&p.name);
        let exit = if p.exit_code < 0 {
            "-".to_string()
        } else {
            p.exit_code.to_string()
        };
        let module = heard
            .modules
            .get(&p.name)
            .map_or_else(|| "(no MODULE_STATUS)".to_string(), module_columns);
        let _ = writeln!(
            out,
            "{:<18} {:<10} {:>7} {:>4} {:>4}  | {module}",
            p.name,
            process_state_name(p.state),
            p.pid,
            p.restarts,
            exit
        );
        if !p.last_error.is_empty() {
            let _ = writeln!(out, "    process: {}", p.last_error);
        }
        if let Some(m) = heard.modules.get(&p.name) {
            module_details(out, m);
        }
    }
}

/// The table `dualarm status` prints.
pub fn render(heard: &Heard) -> String {
    let mut out = String::new();
    let header_module = format!(
        "{:<9} {:<4} {:>8} {:>9} {:>9} {:>4} {:>4} {:>4} {:>4}",
        "MODULE", "HELD", "UPTIME_S", "MSGS_IN", "MSGS_OUT", "DEC", "BAD", "OVR", "WDOG"
    );
    let mut listed: Vec<&str> = Vec::new();
    match &heard.launch {
        Some(l) => {
            for l in std::iter::once(l).chain(heard.other_hosts.values()) {
                render_launcher(&mut out, l, heard, &header_module, &mut listed);
            }
        }
        None => {
            let _ = writeln!(out, "no launcher seen (LAUNCH_STATUS)");
        }
    }
    let others: Vec<&ModuleStatus> = heard
        .modules
        .values()
        .filter(|m| !listed.contains(&m.name.as_str()))
        .collect();
    if !others.is_empty() {
        let _ = writeln!(
            out,
            "{}",
            match (&heard.launch, heard.stack_id) {
                (Some(_), _) => "modules not in the launch:".to_string(),
                (None, Some(id)) => format!("modules of stack {id} (no launcher seen):"),
                (None, None) => "modules:".to_string(),
            }
        );
        let _ = writeln!(out, "{:<18} {:>7}  | {header_module}", "NAME", "PID");
        for m in others {
            let _ = writeln!(out, "{:<18} {:>7}  | {}", m.name, m.pid, module_columns(m));
            module_details(&mut out, m);
        }
    } else if heard.launch.is_none() {
        let _ = writeln!(out, "no module seen (MODULE_STATUS)");
    }
    if let Some(p) = &heard.planner {
        let _ = writeln!(out, "{}", planner_line(p));
    }
    out
}

/// `dualarm status`'s exit code: 0 when a stack it shows (`only`: that one) runs, else
/// [`NOTHING_RUNS`].
pub fn exit_code(stacks: &Stacks, only: Option<i64>) -> i32 {
    let runs = stacks
        .iter()
        .any(|(id, h)| only.is_none_or(|o| o == *id) && h.runs());
    if runs { 0 } else { NOTHING_RUNS }
}

/// Every stack heard, each as [`render`] shows it (`only`: that stack alone).
pub fn render_stacks(stacks: &Stacks, only: Option<i64>) -> String {
    let shown: Vec<&Heard> = stacks
        .iter()
        .filter(|(id, _)| only.is_none_or(|o| o == **id))
        .map(|(_, h)| h)
        .collect();
    match (shown.as_slice(), only) {
        ([], Some(id)) => {
            format!("stack {id}: nothing heard (no LAUNCH_STATUS, no MODULE_STATUS)\n")
        }
        ([], None) => render(&Heard::default()),
        ([one], _) => render(one),
        (many, _) => {
            let ids: Vec<String> = many
                .iter()
                .filter_map(|h| h.stack_id)
                .map(|id| id.to_string())
                .collect();
            let mut out = format!("{} stacks on the bus: {}\n", many.len(), ids.join(", "));
            for h in many {
                out.push('\n');
                out.push_str(&render(h));
            }
            out
        }
    }
}

/// `dualarm status [--watch] [--stack-id ID]`.
pub fn run(lcm_url: Option<&str>, watch: bool, stack_id: Option<i64>) -> anyhow::Result<i32> {
    let lcm = Lcm::new(lcm_url).context("creating the LCM instance")?;
    let (stacks, _subs) = listen_stacks(&lcm)?;
    let waiting = |stacks: &Stacks| {
        stacks
            .iter()
            .any(|(id, h)| stack_id.is_none_or(|o| o == *id) && missing_module(h))
    };
    if !watch {
        let start = Instant::now();
        pump(&lcm, start + LISTEN)?;
        // A plain program has no MODULE_STATUS: this only waits up to LISTEN_MAX.
        while waiting(&stacks.borrow()) && start.elapsed() < LISTEN_MAX {
            pump(&lcm, Instant::now() + Duration::from_millis(100))?;
        }
        let stacks = stacks.borrow();
        print!("{}", render_stacks(&stacks, stack_id));
        let code = exit_code(&stacks, stack_id);
        if code == NOTHING_RUNS {
            println!("nothing runs (no launcher that has not finished, no live module)");
        }
        return Ok(code);
    }
    let tty = std::io::stdout().is_terminal();
    loop {
        pump(&lcm, Instant::now() + Duration::from_secs(1))?;
        let text = render_stacks(&stacks.borrow(), stack_id);
        if tty {
            // Home and clear: a refreshing screen like `watch`.
            print!("\x1b[H\x1b[2J{text}");
        } else {
            println!("{text}");
        }
        use std::io::Write;
        let _ = std::io::stdout().flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_launch_is_joined_with_its_modules() {
        let mut heard = Heard {
            stack_id: None,
            launch: Some(LaunchStatus {
                launch_name: "sim".into(),
                pid: 100,
                state: LaunchStatus::STATE_RUNNING,
                run_dir: "runs/x".into(),
                num_processes: 2,
                processes: vec![
                    ProcessStatus {
                        name: "kinematics".into(),
                        pid: 101,
                        state: ProcessStatus::STATE_RUNNING,
                        exit_code: -1,
                        ..Default::default()
                    },
                    ProcessStatus {
                        name: "planner".into(),
                        pid: 0,
                        state: ProcessStatus::STATE_FAILED,
                        exit_code: 1,
                        restarts: 2,
                        last_error: "exit code 1".into(),
                        ..Default::default()
                    },
                ],
                ..Default::default()
            }),
            modules: BTreeMap::new(),
            planner: None,
            ..Default::default()
        };
        for (name, held, err) in [("kinematics", true, ""), ("spy", false, "oops")] {
            heard.modules.insert(
                name.into(),
                ModuleStatus {
                    name: name.into(),
                    pid: 7,
                    state: ModuleStatus::STATE_RUNNING,
                    held,
                    messages_in: 42,
                    num_counters: 1,
                    counter_name: vec!["retries".into()],
                    counter_value: vec![3],
                    last_error: err.into(),
                    ..Default::default()
                },
            );
        }
        let text = render(&heard);
        assert!(
            text.starts_with("launch sim (stack 0, launcher pid 100): Running"),
            "{text}"
        );
        let kin = text.lines().find(|l| l.starts_with("kinematics")).unwrap();
        assert!(
            kin.contains("Running") && kin.contains("101") && kin.contains("yes"),
            "{kin}"
        );
        assert!(kin.contains("42"), "{kin}");
        let planner = text.lines().find(|l| l.starts_with("planner")).unwrap();
        assert!(
            planner.contains("Failed") && planner.contains("(no MODULE_STATUS)"),
            "{planner}"
        );
        assert!(text.contains("counters: retries=3"), "{text}");
        assert!(text.contains("modules not in the launch:"), "{text}");
        assert!(text.contains("last error: oops"), "{text}");
    }

    #[test]
    fn every_stack_is_shown_apart_under_its_stack_id() {
        let mut stacks = Stacks::new();
        let module = |stack_id, name: &str| ModuleStatus {
            stack_id,
            name: name.into(),
            state: ModuleStatus::STATE_RUNNING,
            ..Default::default()
        };
        stack_entry(&mut stacks, 7).launch = Some(LaunchStatus {
            stack_id: 7,
            launch_name: "exp1".into(),
            host: "robot-pc".into(),
            pid: 10,
            num_processes: 1,
            processes: vec![ProcessStatus {
                name: "planner".into(),
                pid: 11,
                state: ProcessStatus::STATE_RUNNING,
                ..Default::default()
            }],
            ..Default::default()
        });
        for (id, name) in [(7, "planner"), (9, "planner")] {
            stack_entry(&mut stacks, id)
                .modules
                .insert(name.into(), module(id, name));
        }
        let text = render_stacks(&stacks, None);
        assert!(text.starts_with("2 stacks on the bus: 7, 9"), "{text}");
        assert!(
            text.contains("launch exp1 (stack 7, launcher pid 10 on robot-pc): Starting"),
            "{text}"
        );
        // Stack 9's planner is not taken for the launch's: it is listed under its own stack.
        assert!(
            text.contains("modules of stack 9 (no launcher seen):"),
            "{text}"
        );
        let only = render_stacks(&stacks, Some(9));
        assert!(!only.contains("exp1") && only.contains("stack 9"), "{only}");
        assert!(render_stacks(&stacks, Some(8)).contains("stack 8: nothing heard"));
    }

    #[test]
    fn the_planner_line_has_time_goal_distance_formation_error_and_margin() {
        let p = PlannerStatus {
            state: PlannerStatus::STATE_RUNNING,
            run: 1,
            t: 8.6049,
            num_agents: 2,
            goal_distance: vec![0.0093, 0.012],
            goal_tolerance: 0.01,
            num_components: 4,
            e: vec![0.001, -0.0021, 0.0, f64::NAN],
            min_margin: 0.1193,
            min_margin_m: 0.002,
            ..Default::default()
        };
        assert_eq!(
            planner_line(&p),
            "planner: Running run 1, t 8.605 s | goal distance 0.0120 m | formation error \
             2.100e-3 m | margin 0.1193 (2.000e-3 m)"
        );
        let reached = PlannerStatus {
            goal_reached: true,
            goal_distance: vec![0.009, 0.008],
            ..p.clone()
        };
        assert!(
            planner_line(&reached).contains("goal distance 0.0090 m (reached, tolerance 0.0100 m)"),
            "{}",
            planner_line(&reached)
        );
        let waiting = PlannerStatus {
            fault: "bad input".into(),
            state: PlannerStatus::STATE_FAULTED,
            ..Default::default()
        };
        assert_eq!(
            planner_line(&waiting),
            "planner: Faulted run 0, t 0.000 s | goal distance - | formation error - | \
             margin - | fault: bad input"
        );
        let mut stacks = Stacks::new();
        stack_entry(&mut stacks, 3).planner = Some(p);
        let text = render_stacks(&stacks, None);
        assert!(
            text.contains("\nplanner: Running run 1, t 8.605 s"),
            "{text}"
        );
    }

    #[test]
    fn nothing_running_is_exit_1() {
        let mut stacks = Stacks::new();
        assert_eq!(exit_code(&stacks, None), NOTHING_RUNS);
        let module = |state| ModuleStatus {
            name: "planner".into(),
            state,
            ..Default::default()
        };
        // A finished launch and its stopped modules: nothing runs.
        stack_entry(&mut stacks, 7).launch = Some(LaunchStatus {
            state: LaunchStatus::STATE_FINISHED,
            ..Default::default()
        });
        stack_entry(&mut stacks, 7)
            .modules
            .insert("planner".into(), module(ModuleStatus::STATE_STOPPED));
        assert_eq!(exit_code(&stacks, None), NOTHING_RUNS);
        // A faulted module of another stack runs (it holds the arms).
        stack_entry(&mut stacks, 9)
            .modules
            .insert("planner".into(), module(ModuleStatus::STATE_FAULTED));
        assert_eq!(exit_code(&stacks, None), 0);
        assert_eq!(exit_code(&stacks, Some(9)), 0);
        assert_eq!(exit_code(&stacks, Some(7)), NOTHING_RUNS);
        assert_eq!(exit_code(&stacks, Some(8)), NOTHING_RUNS);
        // A launcher still running runs, whatever its modules say.
        stack_entry(&mut stacks, 7).launch.as_mut().unwrap().state = LaunchStatus::STATE_RUNNING;
        assert_eq!(exit_code(&stacks, Some(7)), 0);
    }

    #[test]
    fn nothing_heard_says_so() {
        let text = render(&Heard::default());
        assert!(text.contains("no launcher seen"));
        assert!(text.contains("no module seen"));
    }

    #[test]
    fn the_launchers_of_every_host_of_a_stack_are_shown_with_their_processes() {
        let launcher = |host: &str, pid: i32, processes: &[&str]| LaunchStatus {
            launch_name: "two".into(),
            stack_id: 9,
            host: host.into(),
            pid,
            state: LaunchStatus::STATE_RUNNING,
            num_processes: processes.len() as i32,
            processes: processes
                .iter()
                .map(|n| ProcessStatus {
                    name: n.to_string(),
                    state: ProcessStatus::STATE_RUNNING,
                    exit_code: -1,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        let mut heard = Heard::default();
        heard.add_launch(launcher("robot", 10, &["sim-arm"]));
        // The station's claim, then its run; then a newer robot status.
        heard.add_launch(LaunchStatus {
            state: LaunchStatus::STATE_STARTING,
            ..launcher("station", 20, &[])
        });
        heard.add_launch(launcher("station", 20, &["planner"]));
        heard.add_launch(launcher("robot", 10, &["sim-arm"]));
        for (name, host) in [("sim-arm", "robot"), ("planner", "station")] {
            heard.modules.insert(
                name.into(),
                ModuleStatus {
                    name: name.into(),
                    host: host.into(),
                    state: ModuleStatus::STATE_RUNNING,
                    ..Default::default()
                },
            );
        }
        let text = render(&heard);
        assert!(
            text.contains("launch two (stack 9, launcher pid 10 on robot): Running")
                && text.contains("launch two (stack 9, launcher pid 20 on station): Running"),
            "{text}"
        );
        assert!(
            text.lines()
                .any(|l| l.starts_with("planner") && l.contains("Running")),
            "{text}"
        );
        assert!(!text.contains("modules not in the launch"), "{text}");
    }
}
