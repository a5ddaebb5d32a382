//! Who a process is on the bus (docs/architecture.md#stack-identity): the stack it belongs to
//! (`stack_id`, chosen by the launcher and shared by every process of a launch), its own
//! `instance` (random, nonzero, new at every process start) and its host; and the rules that
//! follow from them, pure so that the runtime and its tests share them: the stack filter of
//! every subscription, which STACK_CONTROL a module obeys, the operator commands already
//! acted on ([`SeenCommands`]), and the live instances of the own stack ([`LiveInstances`]).

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

use lcmtypes::dualarm::{ModuleStatus, StackControl};
use lcmtypes::header;

/// The environment variable the launcher sets to the stack id for every process (plain
/// programs read it; a module takes `--stack-id`, which falls back to it).
pub const STACK_ID_ENV: &str = "DUALARM_STACK_ID";

/// The runtime's MODULE_STATUS counter of messages of another stack, dropped unread.
pub const FOREIGN_STACK: &str = "foreign_stack";

/// The runtime's MODULE_STATUS counters of operator commands acted on (each command once,
/// however many copies arrive): a hold that held, a resume that resumed, a reset (every reset
/// starts a new run of the module). A log's last status of each process says how many runs
/// and holds it had.
pub const OPERATOR_HOLDS: &str = "operator_holds";
pub const OPERATOR_RESUMES: &str = "operator_resumes";
pub const OPERATOR_RESETS: &str = "operator_resets";

/// STACK_CONTROL command ids remembered per process (copies of one command arrive within
/// ~200 ms; an operator sends a few commands a minute).
pub const REMEMBERED_COMMANDS: usize = 64;

/// A MODULE_STATUS (1 Hz) heard this recently keeps its instance live.
pub const LIVE_WITHIN: Duration = Duration::from_secs(3);

/// A random, nonzero, positive 64-bit id (the kernel's random source): a stack id, an
/// instance, a command id.
pub fn random_id() -> i64 {
    loop {
        let mut bytes = [0u8; 8];
        // SAFETY: `bytes` is a live, writable buffer of `bytes.len()` bytes for the call.
        let n = unsafe { libc::getrandom(bytes.as_mut_ptr().cast(), bytes.len(), 0) };
        let id = if n == bytes.len() as isize {
            i64::from_ne_bytes(bytes) & i64::MAX
        } else {
            fallback_random()
        };
        if id != 0 {
            return id;
        }
    }
}

/// Without getrandom (a very old kernel): the clock, the pid and a counter, mixed.
fn fallback_random() -> i64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut x = nanos
        ^ (u64::from(std::process::id()) << 32)
        ^ COUNTER
            .fetch_add(1, Ordering::Relaxed)
            .wrapping_mul(0x9e37_79b9_7f4a_7c15);
    // splitmix64's finaliser.
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    ((x ^ (x >> 31)) & i64::MAX as u64) as i64
}

/// The host name a launcher gives its processes in a launch across hosts (the launch file's
/// name for the host, which two machines' `gethostname` may not tell apart, or which a
/// network namespace shares with its machine).
pub const HOST_ENV: &str = "DUALARM_HOST";

/// This process's host as MODULE_STATUS and LAUNCH_STATUS carry it: `$DUALARM_HOST` when a
/// launcher across hosts set it, else [`machine_name`].
pub fn host_name() -> String {
    match std::env::var(HOST_ENV) {
        Ok(h) if !h.is_empty() => h,
        _ => machine_name(),
    }
}

/// This machine's name (gethostname), "" if it has none.
pub fn machine_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: `buf` is a live, writable buffer of `buf.len()` bytes for the call.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return String::new();
    }
    let len = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..len]).into_owned()
}

/// A stack id as given to `--stack-id` or `DUALARM_STACK_ID`: a nonzero 64-bit integer
/// (0 means "every stack" and is no stack of its own).
pub fn parse_stack_id(text: &str) -> Result<i64, String> {
    let id: i64 = text.trim().parse().map_err(|_| {
        format!(
            "`{text}` is not a stack id (a nonzero 64-bit integer, as `dualarm status` shows it)"
        )
    })?;
    if id == 0 {
        return Err("0 is not a stack id (it means every stack on the bus)".into());
    }
    Ok(id)
}

/// A process's identity on the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub stack_id: i64,
    pub instance: i64,
    pub host: String,
}

impl Identity {
    /// A new process of stack `stack_id` (`None`: a stack of its own): a fresh instance.
    pub fn new(stack_id: Option<i64>) -> Identity {
        Identity {
            stack_id: stack_id.unwrap_or_else(random_id),
            instance: random_id(),
            host: host_name(),
        }
    }
}

/// What the stack filter makes of a raw message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// The own stack: decode and deliver.
    Own,
    /// Another stack's (or stack id 0): counted as `foreign_stack`, dropped unread.
    Foreign,
    /// Too short to carry a stack id: a decode error.
    Short,
}

/// The stack filter of a data message: its stack id (bytes 16..24) against the own one.
pub fn admit(data: &[u8], own_stack: i64) -> Admission {
    match header::stack_id(data) {
        None => Admission::Short,
        Some(id) if id == own_stack => Admission::Own,
        Some(_) => Admission::Foreign,
    }
}

/// Whether a module of `own_stack` obeys this STACK_CONTROL: its own stack's, or a stop to
/// every stack (stack id 0; a stop is always safe to obey).
pub fn control_admitted(c: &StackControl, own_stack: i64) -> bool {
    c.stack_id == own_stack
        || (c.stack_id == header::EVERY_STACK && c.command == StackControl::COMMAND_STOP)
}

/// The operator commands acted on, by `command_id`: each command once, however many copies
/// arrive (the last [`REMEMBERED_COMMANDS`] ids).
#[derive(Debug, Clone, Default)]
pub struct SeenCommands {
    ids: VecDeque<i64>,
}

impl SeenCommands {
    /// True the first time an id is seen (and then remembers it). Id 0 (a sender that sets
    /// none) is never remembered: every copy acts.
    pub fn first_time(&mut self, command_id: i64) -> bool {
        if command_id == 0 {
            return true;
        }
        if self.ids.contains(&command_id) {
            return false;
        }
        if self.ids.len() == REMEMBERED_COMMANDS {
            self.ids.pop_front();
        }
        self.ids.push_back(command_id);
        true
    }
}

/// The instances of the own stack heard alive: a MODULE_STATUS within [`LIVE_WITHIN`] whose
/// state is Starting, Running, Stopping or Faulted (an instance that said Stopped is not).
#[derive(Debug, Clone, Default)]
pub struct LiveInstances {
    /// instance → (last heard, its state then).
    heard: HashMap<i64, (Instant, i8)>,
}

impl LiveInstances {
    /// Notes a MODULE_STATUS of the own stack (the caller filtered the stack).
    pub fn observe(&mut self, status: &ModuleStatus, now: Instant) {
        if status.instance == 0 {
            return;
        }
        // Bounded: instances silent for long are forgotten as new ones come.
        if self.heard.len() >= 1024 {
            self.heard
                .retain(|_, (at, _)| now.saturating_duration_since(*at) <= LIVE_WITHIN);
        }
        self.heard.insert(status.instance, (now, status.state));
    }

    pub fn is_live(&self, instance: i64, now: Instant) -> bool {
        self.heard.get(&instance).is_some_and(|(at, state)| {
            now.saturating_duration_since(*at) <= LIVE_WITHIN
                && *state != ModuleStatus::STATE_STOPPED
        })
    }

    /// Every live instance, in no particular order.
    pub fn live(&self, now: Instant) -> Vec<i64> {
        let mut out: Vec<i64> = self
            .heard
            .keys()
            .copied()
            .filter(|&i| self.is_live(i, now))
            .collect();
        out.sort_unstable();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::Message;
    use lcmtypes::dualarm::EeState;

    #[test]
    fn random_ids_are_nonzero_positive_and_differ() {
        let ids: Vec<i64> = (0..100).map(|_| random_id()).collect();
        assert!(ids.iter().all(|&i| i > 0));
        let mut unique = ids.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ids.len());
        assert_ne!(fallback_random(), fallback_random());
    }

    #[test]
    fn stack_ids_are_nonzero_integers() {
        assert_eq!(parse_stack_id("42"), Ok(42));
        assert_eq!(parse_stack_id(" -7 "), Ok(-7));
        assert_eq!(parse_stack_id(&i64::MAX.to_string()), Ok(i64::MAX));
        assert!(parse_stack_id("0").unwrap_err().contains("every stack"));
        for bad in ["", "abc", "1.5", "9223372036854775808", "nan", "1e3"] {
            assert!(
                parse_stack_id(bad).unwrap_err().contains("not a stack id"),
                "{bad}"
            );
        }
    }

    #[test]
    fn the_filter_reads_the_stack_id_after_utime() {
        let msg = EeState {
            utime: 1,
            stack_id: 77,
            ..Default::default()
        };
        let bytes = msg.encode().unwrap();
        assert_eq!(admit(&bytes, 77), Admission::Own);
        assert_eq!(admit(&bytes, 78), Admission::Foreign);
        assert_eq!(admit(&bytes[..23], 77), Admission::Short);
    }

    #[test]
    fn only_a_stop_is_obeyed_from_stack_zero() {
        let c = |stack_id, command| StackControl {
            stack_id,
            command,
            ..Default::default()
        };
        for command in [
            StackControl::COMMAND_STOP,
            StackControl::COMMAND_HOLD,
            StackControl::COMMAND_RESUME,
            StackControl::COMMAND_RESET,
        ] {
            assert!(control_admitted(&c(5, command), 5));
            assert!(!control_admitted(&c(6, command), 5));
            assert_eq!(
                control_admitted(&c(0, command), 5),
                command == StackControl::COMMAND_STOP
            );
        }
    }

    #[test]
    fn a_command_acts_once_and_the_last_ids_are_remembered() {
        let mut seen = SeenCommands::default();
        assert!(seen.first_time(10));
        assert!(!seen.first_time(10));
        assert!(
            seen.first_time(0) && seen.first_time(0),
            "id 0 is never deduplicated"
        );
        for id in 11..11 + REMEMBERED_COMMANDS as i64 - 1 {
            assert!(seen.first_time(id));
        }
        assert!(
            !seen.first_time(10),
            "still among the last {REMEMBERED_COMMANDS}"
        );
        assert!(seen.first_time(1000));
        assert!(
            seen.first_time(10),
            "forgotten once {REMEMBERED_COMMANDS} newer came"
        );
    }

    #[test]
    fn an_instance_is_live_while_heard_and_not_stopped() {
        let t0 = Instant::now();
        let status = |instance, state| ModuleStatus {
            instance,
            state,
            ..Default::default()
        };
        let mut live = LiveInstances::default();
        live.observe(&status(3, ModuleStatus::STATE_RUNNING), t0);
        live.observe(&status(4, ModuleStatus::STATE_FAULTED), t0);
        assert!(live.is_live(3, t0) && live.is_live(4, t0));
        assert!(!live.is_live(5, t0));
        assert!(live.is_live(3, t0 + LIVE_WITHIN));
        assert!(!live.is_live(3, t0 + LIVE_WITHIN + Duration::from_millis(1)));
        live.observe(&status(3, ModuleStatus::STATE_STOPPED), t0);
        assert!(!live.is_live(3, t0));
        assert_eq!(live.live(t0), vec![4]);
    }
}
