//! `dualarm stop|hold|resume|reset`: STACK_CONTROL to every module (or one `--target`), sent
//! a few times over ~200 ms because UDP may drop one (each command is idempotent), then
//! what the stack did about it: for stop, the launcher's end (if a launcher is running);
//! for hold and resume, which modules report `held` accordingly.

use std::time::{Duration, Instant};

use anyhow::Context as _;
use lcm::Lcm;
use lcmtypes::dualarm::{LaunchStatus, ModuleStatus, ProcessStatus, StackControl};
use module_kit::channels;
use module_kit::identity::random_id;
use module_kit::wall_utime;

use lcmtypes::header::EVERY_STACK;

use crate::status::{
    Heard, listen_stack, listen_stacks, module_state_name, process_state_name, pump,
};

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
    /// How long `stop` waits for the launcher to finish.
    pub timeout: Duration,
    /// The stack commanded; 0: every stack on the bus (modules obey only a stop from it).
    pub stack_id: i64,
}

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

/// How long hold/resume/reset without `--stack-id` listen for the stacks on the bus: longer
/// than the 1 Hz period of LAUNCH_STATUS and MODULE_STATUS.
const STACK_LISTEN: Duration = Duration::from_millis(1500);

/// Sends the command; returns the exit code (0 done, 1 not confirmed in time, 2 a command
/// other than stop that finds no single stack to address).
pub fn run(opts: &ControlOptions) -> anyhow::Result<i32> {
    let lcm = Lcm::new(opts.lcm_url.as_deref()).context("creating the LCM instance")?;
    // Modules obey only a stop from "every stack"; anything else goes to one stack: the
    // one given, else the only one on the bus.
    let stack_id = if opts.command != Command::Stop && opts.stack_id == EVERY_STACK {
        match the_one_stack(&lcm, opts.command)? {
            Ok(id) => id,
            Err(problem) => {
                eprintln!("error: {problem}");
                return Ok(2);
            }
        }
    } else {
        opts.stack_id
    };
    let (heard, _subs) = listen_stack(&lcm, (stack_id != EVERY_STACK).then_some(stack_id))?;
    // The launcher's status times, to tell "finished" from "gone quiet".
    let last_launch = std::rc::Rc::new(std::cell::Cell::new(None::<Instant>));
    let l = last_launch.clone();
    let _launch_seen = lcm
        .subscribe(channels::LAUNCH_STATUS, move |_: &str, _: LaunchStatus| {
            l.set(Some(Instant::now()))
        })?;
    let started = Instant::now();
    let msg = StackControl {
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
    };
    for k in 0..REPEATS {
        lcm.publish(channels::STACK_CONTROL, &msg)
            .context("publishing STACK_CONTROL")?;
        if k + 1 < REPEATS {
            pump(&lcm, Instant::now() + SPACING)?;
        }
    }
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
    match opts.command {
        Command::Stop => wait_stopped(&lcm, opts, &heard, &last_launch, started),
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

/// The stack id of the one stack heard on the bus within [`STACK_LISTEN`], or what to tell
/// the operator: no stack, or several (each named by its launch and host, or its modules).
fn the_one_stack(lcm: &Lcm, command: Command) -> anyhow::Result<Result<i64, String>> {
    let (stacks, _subs) = listen_stacks(lcm)?;
    pump(lcm, Instant::now() + STACK_LISTEN)?;
    let stacks = stacks.borrow();
    let ids: Vec<i64> = stacks
        .keys()
        .copied()
        .filter(|&id| id != EVERY_STACK)
        .collect();
    Ok(match ids.as_slice() {
        [id] => Ok(*id),
        [] => Err(format!(
            "{}: no stack heard on the bus within {:.1} s (nothing to address; --stack-id ID \
             names one)",
            command.name(),
            STACK_LISTEN.as_secs_f64()
        )),
        _ => {
            let named: Vec<String> = ids
                .iter()
                .map(|id| {
                    let h = &stacks[id];
                    let what = match &h.launch {
                        Some(l) => {
                            format!("launch {} on {} (pid {})", l.launch_name, l.host, l.pid)
                        }
                        None => format!(
                            "modules {}",
                            h.modules.keys().cloned().collect::<Vec<_>>().join(", ")
                        ),
                    };
                    format!("stack {id}: {what}")
                })
                .collect();
            Err(format!(
                "{}: {} stacks on the bus, choose one with --stack-id ID:\n  {}",
                command.name(),
                ids.len(),
                named.join("\n  ")
            ))
        }
    })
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
    heard: &std::rc::Rc<std::cell::RefCell<Heard>>,
    last_launch: &std::rc::Rc<std::cell::Cell<Option<Instant>>>,
    started: Instant,
) -> anyhow::Result<i32> {
    let deadline = started + opts.timeout;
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
                opts.timeout.as_secs_f64()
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
