//! `dualarm stop|hold|resume|reset`: STACK_CONTROL to every module (or one `--target`), sent
//! a few times over ~200 ms because UDP may drop one (each command is idempotent), then
//! what the stack did about it: for stop, the launcher's end (if a launcher is running);
//! for hold and resume, which modules report `held` accordingly.
//!
//! The stack commanded: `--stack-id`, else for a stop every stack on the bus (stack id 0,
//! which modules obey for a stop only), else the one live stack heard on the bus within
//! 1.5 s ([`crate::launch::survey`]); none or several: exit 2, naming them, nothing sent.
//!
//! A stop goes out before anything else can fail: its other arguments (`--timeout`, and
//! whatever the command line could not parse, [`emergency_stop`]) are judged after the stop
//! was published, then reported with exit 2. Only an unusable LCM URL prevents it, and the
//! command then says that no stop was sent.

use std::time::{Duration, Instant};

use dualarm_config::SecondsRange;
use lcm::Lcm;
use lcmtypes::dualarm::{LaunchStatus, ModuleStatus, ProcessStatus, StackControl};
use module_kit::channels;
use module_kit::identity::random_id;
use module_kit::wall_utime;

use crate::launch::survey::survey;
use crate::status::{Heard, listen_stack, module_state_name, process_state_name, pump};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Stop,
    Hold,
    Resume,
    Reset,
}

impl Command {
    pub fn code(self) -> i8 {
        match self {
            Command::Stop => StackControl::COMMAND_STOP,
            Command::Hold => StackControl::COMMAND_HOLD,
            Command::Resume => StackControl::COMMAND_RESUME,
            Command::Reset => StackControl::COMMAND_RESET,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Command::Stop => "stop",
            Command::Hold => "hold",
            Command::Resume => "resume",
            Command::Reset => "reset",
        }
    }
}

#[derive(Debug, Clone)]
pub struct ControlOptions {
    pub command: Command,
    pub reason: String,
    pub target: Option<String>,
    pub lcm_url: Option<String>,
    /// `--timeout` as typed: how long `stop` waits for the launcher to finish. Parsed only
    /// once the stop went out.
    pub timeout: Option<String>,
    /// `--stack-id`: the stack commanded; 0: every stack on the bus (modules obey only a
    /// stop from it). `None` (or 0 for another command than stop): a stop to every stack,
    /// another command to the one stack heard.
    pub stack_id: Option<i64>,
}

/// `--timeout`: (0, 1 h], 30 s by default.
pub const TIMEOUT_RANGE: SecondsRange = SecondsRange::positive(3600.0);
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);

/// The exit code of an argument problem (as clap's own).
pub const USAGE: i32 = 2;

/// Copies sent, and the spacing between them (~200 ms in all).
const REPEATS: u32 = 4;
const SPACING: Duration = Duration::from_millis(66);
/// A launcher publishes LAUNCH_STATUS at 1 Hz: listen this long before concluding there is none.
const LAUNCHER_SEEN_WITHIN: Duration = Duration::from_millis(1500);
/// A launcher silent this long has gone (its FINISHED status may have been lost).
const LAUNCHER_SILENT: Duration = Duration::from_secs(3);
/// How long hold/resume wait for the modules to report it (they do at once; a loaded
/// machine may delay them), and how long reset listens for the modules on the bus.
const ACK_WAIT: Duration = Duration::from_secs(3);
const RESET_LISTEN: Duration = Duration::from_millis(1200);

/// `--lcm-url`, else `$LCM_DEFAULT_URL`, else liblcm's default, checked without opening it;
/// the error names where the URL came from.
pub fn resolve_url(flag: Option<&str>) -> Result<String, String> {
    let (url, from) = match flag {
        Some(u) => (u.to_string(), "--lcm-url"),
        None => match std::env::var("LCM_DEFAULT_URL")
            .ok()
            .filter(|u| !u.is_empty())
        {
            Some(u) => (u, "$LCM_DEFAULT_URL"),
            None => return Ok(lcm::DEFAULT_URL.to_string()),
        },
    };
    lcm::check_url(&url).map_err(|e| format!("{from}: {e}"))?;
    Ok(url)
}

/// `--timeout` as typed, or the default.
pub fn parse_timeout(text: Option<&str>) -> Result<Duration, String> {
    match text {
        None => Ok(DEFAULT_TIMEOUT),
        Some(t) => TIMEOUT_RANGE
            .parse(t)
            .map_err(|e| format!("--timeout: {e}")),
    }
}

fn control_message(opts: &ControlOptions, stack_id: i64) -> StackControl {
    StackControl {
        utime: wall_utime(),
        stack_id,
        // One id for every copy: each module acts on the command once.
        command_id: random_id(),
        command: opts.command.code(),
        target: opts.target.clone().unwrap_or_default(),
        reason: opts.reason.clone(),
        sender: format!(
            "dualarm {} (pid {})",
            opts.command.name(),
            std::process::id()
        ),
    }
}

/// Publishes copies `copies` of `msg` (of [`REPEATS`], each after [`SPACING`] but the
/// first, handling what arrives in between); the number sent and the first error.
fn publish_copies(
    lcm: &Lcm,
    msg: &StackControl,
    copies: std::ops::Range<u32>,
) -> (u32, Option<String>) {
    let (mut sent, mut error) = (0, None);
    for k in copies {
        if k > 0
            && let Err(e) = pump(lcm, Instant::now() + SPACING)
        {
            error.get_or_insert_with(|| e.to_string());
        }
        match lcm.publish(channels::STACK_CONTROL, msg) {
            Ok(()) => sent += 1,
            Err(e) => {
                error.get_or_insert_with(|| e.to_string());
            }
        }
    }
    (sent, error)
}

fn print_sent(opts: &ControlOptions) {
    let whom = opts.target.as_deref().unwrap_or("every module");
    println!(
        "sent STACK_CONTROL {} to {whom}{}",
        opts.command.name(),
        if opts.reason.is_empty() {
            String::new()
        } else {
            format!(" (reason: {})", opts.reason)
        }
    );
}

/// What the stack says: LAUNCH_STATUS and MODULE_STATUS, and when the launcher last spoke
/// (to tell "finished" from "gone quiet"); the subscriptions keep it alive.
type Answers = (
    std::rc::Rc<std::cell::RefCell<Heard>>,
    std::rc::Rc<std::cell::Cell<Option<Instant>>>,
    Vec<lcm::Subscription>,
);

fn listen_for_answers(lcm: &Lcm, stack_id: i64) -> anyhow::Result<Answers> {
    let every = stack_id == lcmtypes::header::EVERY_STACK;
    let (heard, mut subs) = listen_stack(lcm, (!every).then_some(stack_id))?;
    let last_launch = std::rc::Rc::new(std::cell::Cell::new(None::<Instant>));
    let l = last_launch.clone();
    subs.push(
        lcm.subscribe(channels::LAUNCH_STATUS, move |_: &str, _: LaunchStatus| {
            l.set(Some(Instant::now()))
        })?,
    );
    Ok((heard, last_launch, subs))
}

/// Sends the command; returns the exit code (0 done, 1 not confirmed in time or the bus
/// failed, 2 an argument was wrong: for stop, only after the stop went out; for the others,
/// also no single live stack to address).
pub fn run(opts: &ControlOptions) -> anyhow::Result<i32> {
    let stop = opts.command == Command::Stop;
    let not_sent = if stop { ": no stop was sent" } else { "" };
    let url = match resolve_url(opts.lcm_url.as_deref()) {
        Ok(u) => u,
        Err(e) => {
            eprintln!("error: {e}{not_sent}");
            return Ok(USAGE);
        }
    };
    let timeout = parse_timeout(opts.timeout.as_deref());
    if !stop && let Err(e) = &timeout {
        eprintln!("error: {e}");
        return Ok(USAGE);
    }
    // Modules obey only a stop from "every stack" (0); anything else goes to one stack.
    let stack_id = match opts
        .stack_id
        .filter(|&id| stop || id != lcmtypes::header::EVERY_STACK)
    {
        Some(id) => id,
        None if stop => lcmtypes::header::EVERY_STACK,
        None => match the_one_stack(opts.command, &url)? {
            Ok(id) => id,
            Err(code) => return Ok(code),
        },
    };
    let lcm = match Lcm::new(Some(&url)) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: creating the LCM instance: {e}{not_sent}");
            return Ok(1);
        }
    };
    let started = Instant::now();
    let msg = control_message(opts, stack_id);
    // Listening first, so that no answer is missed (a module stops within milliseconds of
    // the first copy); its failure is only reported once the command went out: it cannot
    // prevent a stop.
    let listening = listen_for_answers(&lcm, stack_id);
    let (sent, error) = publish_copies(&lcm, &msg, 0..REPEATS);
    if sent == 0 {
        eprintln!(
            "error: publishing STACK_CONTROL: {}{not_sent}",
            error.unwrap_or_default()
        );
        return Ok(1);
    }
    print_sent(opts);
    if let Err(e) = &timeout {
        // Only a stop gets here with a bad argument: it went out, the argument is reported.
        eprintln!("error: {e} (the stop was sent; not waiting for the launcher)");
        return Ok(USAGE);
    }
    let timeout = timeout.unwrap_or(DEFAULT_TIMEOUT);
    let (heard, last_launch, _subs) = match listening {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: listening for the stack's answer: {e:#}");
            return Ok(1);
        }
    };
    match opts.command {
        Command::Stop => wait_stopped(&lcm, opts, timeout, &heard, &last_launch, started),
        Command::Hold | Command::Resume => {
            let want_held = opts.command == Command::Hold;
            wait_held(&lcm, opts, &heard, want_held)
        }
        Command::Reset => {
            pump(&lcm, Instant::now() + RESET_LISTEN)?;
            let names: Vec<String> = heard.borrow().modules.keys().cloned().collect();
            println!("modules on the bus: {}", list_or_none(&names));
            Ok(0)
        }
    }
}

/// A `dualarm stop` whose command line did not parse: the stop goes out anyway (to
/// `target` when one could be read, else every module) on `lcm_url` when one could be read,
/// else the default URL, to `stack_id` (the caller's reading of `--stack-id`, else 0: every
/// stack); the caller then reports the command line's problem (exit 2).
/// Returns whether the stop was sent.
pub fn emergency_stop(lcm_url: Option<&str>, target: Option<&str>, stack_id: i64) -> bool {
    let opts = ControlOptions {
        command: Command::Stop,
        reason: "dualarm stop with arguments it could not parse".into(),
        target: target.map(str::to_string),
        lcm_url: lcm_url.map(str::to_string),
        timeout: None,
        stack_id: Some(stack_id),
    };
    let url = match resolve_url(lcm_url) {
        Ok(u) => u,
        Err(e) => {
            eprintln!("error: {e}: no stop was sent");
            return false;
        }
    };
    let lcm = match Lcm::new(Some(&url)) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: creating the LCM instance: {e}: no stop was sent");
            return false;
        }
    };
    let (sent, error) = publish_copies(&lcm, &control_message(&opts, stack_id), 0..REPEATS);
    if sent == 0 {
        eprintln!(
            "error: publishing STACK_CONTROL: {}: no stop was sent",
            error.unwrap_or_default()
        );
        return false;
    }
    print_sent(&opts);
    true
}

/// The stack a command without `--stack-id` goes to: the one live stack heard on `url`
/// within [`LAUNCHER_SEEN_WITHIN`]; else (none or several) the error is printed and the
/// exit code returned.
fn the_one_stack(command: Command, url: &str) -> anyhow::Result<Result<i64, i32>> {
    let heard = survey(&[url], LAUNCHER_SEEN_WITHIN, None)?;
    let live = heard.live_others(lcmtypes::header::EVERY_STACK);
    let name = command.name();
    match live.as_slice() {
        [one] => {
            println!("{name}: the one stack on the bus: {}", one.describe());
            Ok(Ok(one.stack_id))
        }
        [] => {
            eprintln!(
                "error: {name}: no stack heard on {url} within {} s (no live LAUNCH_STATUS or \
                 MODULE_STATUS): nothing was sent; give it one with --stack-id ID",
                LAUNCHER_SEEN_WITHIN.as_secs_f64()
            );
            Ok(Err(USAGE))
        }
        several => {
            for s in several {
                eprintln!("error: {name}: a stack on the bus: {}", s.describe());
            }
            eprintln!(
                "error: {name}: {} stacks on {url}: nothing was sent; choose one with \
                 --stack-id ID",
                several.len()
            );
            Ok(Err(USAGE))
        }
    }
}

fn list_or_none(names: &[String]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

fn print_launch(l: &LaunchStatus) {
    for p in &l.processes {
        let exit = if p.exit_code < 0 {
            "-".to_string()
        } else {
            p.exit_code.to_string()
        };
        println!(
            "  {:<18} {:<9} exit {exit}{}",
            p.name,
            process_state_name(p.state),
            if p.last_error.is_empty() {
                String::new()
            } else {
                format!("  ({})", p.last_error)
            }
        );
    }
}

fn target_done(p: &ProcessStatus) -> bool {
    matches!(
        p.state,
        ProcessStatus::STATE_EXITED | ProcessStatus::STATE_FAILED
    )
}

fn wait_stopped(
    lcm: &Lcm,
    opts: &ControlOptions,
    timeout: Duration,
    heard: &std::rc::Rc<std::cell::RefCell<Heard>>,
    last_launch: &std::rc::Rc<std::cell::Cell<Option<Instant>>>,
    started: Instant,
) -> anyhow::Result<i32> {
    let deadline = started + timeout;
    let seen_by = started + LAUNCHER_SEEN_WITHIN;
    loop {
        let now = Instant::now();
        let (launch, module) = {
            let h = heard.borrow();
            let module = opts.target.as_ref().and_then(|t| h.modules.get(t).cloned());
            (h.launch.clone(), module)
        };
        match &launch {
            Some(l) if l.state == LaunchStatus::STATE_FINISHED => {
                println!(
                    "launch {} (launcher pid {}) finished: {}",
                    l.launch_name, l.pid, l.stop_reason
                );
                print_launch(l);
                return Ok(0);
            }
            Some(l) => {
                if let Some(t) = &opts.target
                    && let Some(p) = l.processes.iter().find(|p| &p.name == t)
                    && target_done(p)
                {
                    println!(
                        "{t}: {} (exit {}); launch {} goes on",
                        process_state_name(p.state),
                        p.exit_code,
                        l.launch_name
                    );
                    return Ok(0);
                }
                if last_launch
                    .get()
                    .is_some_and(|t| now.duration_since(t) > LAUNCHER_SILENT)
                {
                    println!(
                        "launch {} (launcher pid {}) stopped reporting; last state {}",
                        l.launch_name,
                        l.pid,
                        crate::status::launch_state_name(l.state)
                    );
                    print_launch(l);
                    return Ok(0);
                }
            }
            None if now >= seen_by => {
                let h = heard.borrow();
                let states: Vec<String> = h
                    .modules
                    .values()
                    .filter(|m| opts.target.as_ref().is_none_or(|t| &m.name == t))
                    .map(|m| format!("{} {}", m.name, module_state_name(m.state)))
                    .collect();
                println!("no launcher seen; modules: {}", list_or_none(&states));
                return Ok(0);
            }
            None => {}
        }
        if let Some(m) = module
            && launch.is_none()
            && m.state == ModuleStatus::STATE_STOPPED
        {
            println!("{}: Stopped", m.name);
            return Ok(0);
        }
        if now >= deadline {
            eprintln!(
                "error: the launcher did not report the end within {} s",
                timeout.as_secs_f64()
            );
            if let Some(l) = &launch {
                print_launch(l);
            }
            return Ok(1);
        }
        pump(lcm, (now + Duration::from_millis(100)).min(deadline))?;
    }
}

fn wait_held(
    lcm: &Lcm,
    opts: &ControlOptions,
    heard: &std::rc::Rc<std::cell::RefCell<Heard>>,
    want_held: bool,
) -> anyhow::Result<i32> {
    let deadline = Instant::now() + ACK_WAIT;
    loop {
        let all_done = {
            let h = heard.borrow();
            let relevant: Vec<&ModuleStatus> = h
                .modules
                .values()
                .filter(|m| opts.target.as_ref().is_none_or(|t| &m.name == t))
                .collect();
            !relevant.is_empty() && relevant.iter().all(|m| m.held == want_held)
        };
        if all_done || Instant::now() >= deadline {
            break;
        }
        pump(
            lcm,
            (Instant::now() + Duration::from_millis(50)).min(deadline),
        )?;
    }
    let h = heard.borrow();
    let (done, pending): (Vec<&ModuleStatus>, Vec<&ModuleStatus>) = h
        .modules
        .values()
        .filter(|m| opts.target.as_ref().is_none_or(|t| &m.name == t))
        .partition(|m| m.held == want_held);
    let names = |v: &[&ModuleStatus]| -> Vec<String> { v.iter().map(|m| m.name.clone()).collect() };
    if done.is_empty() && pending.is_empty() {
        println!("no module seen on the bus (MODULE_STATUS)");
        return Ok(1);
    }
    let word = if want_held { "held" } else { "not held" };
    println!("{word}: {}", list_or_none(&names(&done)));
    if !pending.is_empty() {
        println!(
            "still {}: {}",
            if want_held { "not held" } else { "held" },
            names(&pending).join(", ")
        );
        return Ok(1);
    }
    Ok(0)
}
