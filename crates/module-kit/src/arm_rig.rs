//! An arm driver (sim-arm, arm-io) under test on a [`Harness`]: commands in on
//! `<ARM>_COMMAND`, a collector on each arm's status channel and on MODULE_STATUS. Both
//! drivers' test suites use it, so they exercise the `<ARM>_COMMAND` contract
//! ([`crate::arm_command`]) the same way.

use std::time::{Duration, Instant};

use lcmtypes::dualarm::{ArmCommand, ArmStatus, ModuleStatus};

use crate::{Collected, Harness, Module, channels};

/// A started driver and what it published since the rig was made (a status published from
/// `start`, before the rig existed, is seen in its first re-publication).
pub struct ArmRig<M: Module> {
    pub h: Harness<M>,
    /// Arm names, robot order; commands go to `<NAME>_COMMAND` (upper case).
    pub arms: Vec<String>,
    command_channels: Vec<String>,
    pub status: Vec<Collected<ArmStatus>>,
    pub module_status: Collected<ModuleStatus>,
}

impl<M: Module> ArmRig<M> {
    /// `status_channels[i]` is arm `arms[i]`'s status channel.
    pub fn new(h: Harness<M>, arms: &[&str], status_channels: &[String]) -> Self {
        assert_eq!(arms.len(), status_channels.len(), "a channel per arm");
        let status = status_channels.iter().map(|c| h.collect(c)).collect();
        let module_status = h.collect(channels::MODULE_STATUS);
        ArmRig {
            h,
            arms: arms.iter().map(|a| a.to_string()).collect(),
            command_channels: arms
                .iter()
                .map(|a| format!("{}_COMMAND", a.to_uppercase()))
                .collect(),
            status,
            module_status,
        }
    }

    /// Publishes a command for arm `arm` (robot order) answering `arm_seq`.
    pub fn send(&self, arm: usize, arm_seq: i64, velocity: &[f64]) {
        self.send_command(arm, &command(&self.arms[arm], arm_seq, velocity));
    }

    /// Publishes `c` on arm `arm`'s command channel, whatever it says.
    pub fn send_command(&self, arm: usize, c: &ArmCommand) {
        self.h.publish(&self.command_channels[arm], c);
    }

    /// Every arm's command for `arm_seq` (`velocities[i]` for arm i), then dispatch.
    pub fn answer_all(&mut self, arm_seq: i64, velocities: &[&[f64]]) {
        for (arm, v) in velocities.iter().enumerate() {
            self.send(arm, arm_seq, v);
        }
        assert!(self.h.step().is_none(), "still running");
    }

    /// Both arms' commands for `arm_seq`, then dispatch.
    pub fn answer(&mut self, arm_seq: i64, left: &[f64], right: &[f64]) {
        self.answer_all(arm_seq, &[left, right]);
    }

    /// Statuses of arm `arm` received since the last `take`.
    pub fn take(&self, arm: usize) -> Vec<ArmStatus> {
        self.status[arm].take()
    }

    /// The latest status of arm `arm`.
    pub fn last(&self, arm: usize) -> ArmStatus {
        self.status[arm].last().expect("a status")
    }

    /// Advances the manual clock; the driver must still be running.
    pub fn advance(&mut self, by: Duration) {
        assert!(self.h.advance(by).is_none(), "still running");
    }

    /// A module-specific MODULE_STATUS counter.
    pub fn counter(&self, name: &str) -> i64 {
        self.h.context().counter(name)
    }

    pub fn bad_inputs(&self) -> i64 {
        self.h.context().counters().bad_inputs
    }

    /// The drivers' lockstep cost: `steps` seqs from 0, every arm answering each status at
    /// once with `velocity` (reused commands: nothing but the driver is measured beyond
    /// memq), one status per arm per step checked. Returns the wall time of the loop.
    pub fn run_lockstep(&mut self, steps: i64, velocity: &[f64]) -> Result<Duration, String> {
        let mut commands: Vec<ArmCommand> =
            self.arms.iter().map(|a| command(a, 0, velocity)).collect();
        let start = Instant::now();
        let mut received = 0;
        for k in 0..steps {
            for (arm, c) in commands.iter_mut().enumerate() {
                c.arm_seq = k;
                c.seq = k;
                self.send_command(arm, c);
            }
            if self.h.step().is_some() {
                return Err(format!("the driver stopped at seq {k}"));
            }
            received += self.status.iter().map(|s| s.take().len()).sum::<usize>();
        }
        let elapsed = start.elapsed();
        let expected = self.arms.len() * steps as usize;
        if received != expected {
            return Err(format!(
                "{received} statuses after {steps} steps, not {expected}"
            ));
        }
        Ok(elapsed)
    }
}

/// A command for arm `arm` answering status `arm_seq` (its own seq the same), no flags.
pub fn command(arm: &str, arm_seq: i64, velocity: &[f64]) -> ArmCommand {
    ArmCommand {
        utime: 0,
        // The harness publishes it as a member of the driver's stack.
        stack_id: 0,
        instance: 0,
        seq: arm_seq,
        arm_seq,
        host_utime: 0,
        arm_name: arm.to_string(),
        num_joints: velocity.len() as i32,
        velocity: velocity.to_vec(),
        flags: 0,
    }
}

pub fn has(status: &ArmStatus, flag: i32) -> bool {
    status.flags & flag != 0
}

/// `a` and `b` equal to `tol` (absolute), joint by joint.
pub fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (j, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol, "{what}: joint {}: {x} vs {y}", j + 1);
    }
}

/// A status with what differs between runs blanked: its diagnostics (host_utime,
/// command_age) and its identity (stack_id, instance: random per harness).
pub fn deterministic(mut s: ArmStatus) -> ArmStatus {
    s.stack_id = 0;
    s.instance = 0;
    s.host_utime = 0;
    s.command_age = 0.0;
    s
}
