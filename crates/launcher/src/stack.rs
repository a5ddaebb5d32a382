//! The launch's stack identity (docs/architecture.md#stack-identity): the stack id a launch
//! runs with (random, `--stack-id`, or `--stack-id-from LOG` for a replay of that log), the
//! launch file's digest, and what the launcher hears of other stacks on its bus.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context as _, anyhow};
use lcm::LogReader;
use lcmtypes::dualarm::{LaunchConfig, LaunchStatus};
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

#[cfg(test)]
mod tests {
    use super::*;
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
}
