//! The dualarm kinematics module: every arm's `<ARM>_STATUS` in, one `EE_STATE` out with
//! each end-effector's position, orientation, joint positions and geometric Jacobian.
//!
//! Layout: [`Kinematics`] is the [`Module`]: it subscribes one status channel per arm of the
//! scenario's robot, checks each status, turns it into that arm's entry of the one reused
//! `EE_STATE` message ([`ArmModel::update`]), and decides when the message is complete:
//! per arm seq in lockstep (`on_lockstep_status`), per fresh status of every arm in real time
//! (`on_realtime_status`). [`config`] is the typed config file and its validation; [`fk`] is the `dualarm-kinematics fk` tool; [`Error`] is this
//! crate's error. The binary (`src/main.rs`) only hands the command line to module-kit. The
//! math lives in `dualarm_math::kinematics`, the robot files in `dualarm_config::robot`.
//!
//! Lockstep: the statuses of one sim-arm seq from all arms form a set; a complete set is
//! published once with the next EE_STATE seq; the same set sent again by every arm (a
//! sim-arm retry) is published again unchanged, so the pipeline answers the retry; a status
//! older than the newest set is refused; the next seq abandons an incomplete set. Each arm's
//! statuses pass its producer's accepted window first (`module_kit::seq_window`, per arm:
//! lockstep the seq in progress or the next, real time newer within a bounded jump, utime
//! consistent with the jump; another instance only when live, a restart that starts the set
//! over). No clock
//! decides anything (only the diagnostic `host_utime` reads one), so a run is deterministic. Real time: the latest status of each arm is combined and
//! published when every arm has sent a new one, unless one of them was received longer ago
//! than `max_status_age` (monotonic clock).
//!
//! Refused, counted (`bad_inputs`, last error) and never forwarded: a wrong joint count, a
//! non-finite position, an arm name other than the channel's arm, a negative seq, a status
//! outside its arm's window (an older, repeated or too-far seq, a utime inconsistent with
//! it, an instance that is not live), a stale set (real time), a retry whose joints moved
//! (lockstep).
//! Undecodable bytes are counted by module-kit (`decode_errors`). An arm's flags (FLAG_FAULT
//! included) are forwarded in `arm_flags`: the planner and joint-resolution decide. Custom
//! counters: [`COUNTER_RETRIES`], [`COUNTER_SUPERSEDED`], [`COUNTER_STALE`]. Hold changes
//! nothing here (nothing moves; the modules downstream answer states with zero motion); reset
//! forgets the sets, seqs and windows so the next status of each arm is its first.

pub mod config;
pub mod fk;

use std::time::{Duration, Instant};

use dualarm_config::{ConfigError, FileSet, LoadedFile};
use dualarm_math::kinematics::{self, DynChain};
use lcmtypes::dualarm::{ArmStatus, EeArmState, EeState};
use module_kit::monotonic_utime;
use module_kit::seq_window::{Admit, Limits, SeqWindow, Stamp};
use module_kit::{Context, Meta, Module, NoArgs, RunMode};
use nalgebra::DMatrix;

pub use config::{KinematicsConfig, Setup};

/// What can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("unknown arm `{name}` in robot `{robot}`; known arms: {}", known.join(", "))]
    UnknownArm {
        name: String,
        robot: String,
        known: Vec<String>,
    },
    #[error("arm `{arm}` has {expected} joints, got {got} joint values")]
    JointCount {
        arm: String,
        expected: usize,
        got: usize,
    },
    #[error(transparent)]
    Kinematics(#[from] kinematics::Error),
    #[error("joint value {index} is not a finite number: {value}")]
    NonFiniteJoint { index: usize, value: f64 },
}

/// Why a status was refused (counted as bad input, never forwarded).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadStatus {
    #[error("negative seq {0}")]
    NegativeSeq(i64),
    #[error("{got} joint values (num_joints {num_joints}) for an arm with {expected} joints")]
    JointCount {
        expected: usize,
        num_joints: i32,
        got: usize,
    },
    #[error("joint {joint} position is not finite ({value})")]
    NonFinitePosition { joint: usize, value: f64 },
    #[error("forward kinematics gave a non-finite result")]
    NonFiniteResult,
}

/// MODULE_STATUS counter: sets completed again by a retry of every arm and re-published.
pub const COUNTER_RETRIES: &str = "retries_answered";
/// MODULE_STATUS counter: incomplete lockstep sets abandoned for a newer seq.
pub const COUNTER_SUPERSEDED: &str = "sets_superseded";
/// MODULE_STATUS counter: real-time sets refused because a status was too old.
pub const COUNTER_STALE: &str = "stale_sets";

/// One arm's kinematics and the buffers its per-status work reuses.
#[derive(Debug, Clone)]
pub struct ArmModel {
    name: String,
    chain: DynChain,
    jacobian: DMatrix<f64>,
}

impl ArmModel {
    pub fn new(name: &str, chain: DynChain) -> Self {
        let n = chain.joint_count();
        ArmModel {
            name: name.to_string(),
            chain,
            jacobian: DMatrix::zeros(6, n),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn joint_count(&self) -> usize {
        self.chain.joint_count()
    }

    /// An `EE_STATE` entry for this arm with every buffer at its final size.
    pub fn empty_entry(&self) -> EeArmState {
        let n = self.joint_count();
        EeArmState {
            arm_name: self.name.clone(),
            num_joints: n as i32,
            joint_position: vec![0.0; n],
            jacobian: std::array::from_fn(|_| vec![0.0; n]),
            orientation: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    /// Checks `status` (all but its arm name, which the caller matches to the channel) and
    /// writes its kinematics and lineage into `entry` (made by [`ArmModel::empty_entry`]).
    /// Allocates nothing; `entry` is untouched when the status is refused.
    pub fn update(&mut self, status: &ArmStatus, entry: &mut EeArmState) -> Result<(), BadStatus> {
        self.check(status)?;
        let q = &status.position;
        let n = q.len();
        // `check` made the count right, so this cannot fail; stay total anyway.
        let pose = self
            .chain
            .fk_jacobian_into(q, &mut self.jacobian)
            .map_err(|_| BadStatus::JointCount {
                expected: self.joint_count(),
                num_joints: status.num_joints,
                got: n,
            })?;
        let p = pose.translation.vector;
        let r = pose.rotation.quaternion();
        let position = [p.x, p.y, p.z];
        let orientation = [r.w, r.i, r.j, r.k];
        let finite = position
            .iter()
            .chain(&orientation)
            .chain(self.jacobian.iter())
            .all(|v| v.is_finite());
        if !finite {
            return Err(BadStatus::NonFiniteResult);
        }
        entry.arm_seq = status.seq;
        entry.arm_utime = status.utime;
        entry.arm_instance = status.instance;
        entry.arm_flags = status.flags;
        entry.position = position;
        entry.orientation = orientation;
        entry.joint_position.copy_from_slice(q);
        for (row, out) in entry.jacobian.iter_mut().enumerate() {
            for (col, value) in out.iter_mut().enumerate() {
                *value = self.jacobian[(row, col)];
            }
        }
        Ok(())
    }

    /// The checks of [`ArmModel::update`] without the kinematics: seq, joint count, finite
    /// positions.
    pub fn check(&self, status: &ArmStatus) -> Result<(), BadStatus> {
        if status.seq < 0 {
            return Err(BadStatus::NegativeSeq(status.seq));
        }
        let n = self.joint_count();
        let q = &status.position;
        if q.len() != n || status.num_joints != n as i32 {
            return Err(BadStatus::JointCount {
                expected: n,
                num_joints: status.num_joints,
                got: q.len(),
            });
        }
        if let Some((joint, &value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(BadStatus::NonFinitePosition {
                joint: joint + 1,
                value,
            });
        }
        Ok(())
    }
}

/// The status's place in its producer's stream.
fn stamp(status: &ArmStatus) -> Stamp {
    Stamp {
        instance: status.instance,
        seq: status.seq,
        utime: status.utime,
    }
}

/// One input: a status from arm `arm`'s channel (robot order).
#[derive(Debug, Clone)]
pub struct Msg {
    pub arm: usize,
    pub status: ArmStatus,
}

/// Per-arm bookkeeping of which status `out.arms[i]` holds.
#[derive(Debug, Clone)]
struct ArmTrack {
    /// The arm's producer (its driver's instance) and the last accepted status's seq and
    /// utime: the accepted window (docs/architecture.md#accepted-windows).
    window: SeqWindow,
    /// Seq of the status in the arm's entry (real time: the newest accepted).
    seq: Option<i64>,
    /// When that status was dispatched (real time only).
    received: Option<Instant>,
    /// Lockstep: the arm has reported the current set's seq in this round. Real time: the
    /// arm has a status newer than the last publication.
    ready: bool,
}

impl ArmTrack {
    fn new(limits: Limits) -> Self {
        ArmTrack {
            window: SeqWindow::new(limits),
            seq: None,
            received: None,
            ready: false,
        }
    }

    /// A new run: nothing held, the next status is the first.
    fn reset(&mut self) {
        self.window.reset();
        self.seq = None;
        self.received = None;
        self.ready = false;
    }
}

/// The lockstep set being assembled (or last published).
#[derive(Debug, Clone, Copy, Default)]
struct LockstepSet {
    /// Arm seq of the newest set.
    seq: Option<i64>,
    /// Published at least once (later complete rounds of the same seq are retries).
    published: bool,
}

/// The kinematics module.
pub struct Kinematics {
    mode: RunMode,
    max_status_age: Duration,
    arms: Vec<ArmModel>,
    channels: Vec<String>,
    track: Vec<ArmTrack>,
    ee_state_channel: String,
    /// The one EE_STATE message, rebuilt in place: `arms[i]` is arm i's latest accepted status.
    out: EeState,
    next_seq: i64,
    set: LockstepSet,
}

impl Kinematics {
    /// The arm models, robot order.
    pub fn arms(&self) -> &[ArmModel] {
        &self.arms
    }

    /// The status channel of each arm, robot order.
    pub fn status_channels(&self) -> &[String] {
        &self.channels
    }

    /// The channel's arm is `arm`; `name` is what the status says.
    fn check_arm_name(&self, arm: usize, name: &str) -> Result<(), String> {
        let expected = self.arms[arm].name();
        if name == expected {
            return Ok(());
        }
        let channel = &self.channels[arm];
        if self.arms.iter().any(|a| a.name() == name) {
            Err(format!(
                "a status of arm `{name}` on {channel}, which carries arm `{expected}`"
            ))
        } else {
            Err(format!(
                "a status of unknown arm `{name}` on {channel} (arm `{expected}`)"
            ))
        }
    }

    fn publish(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        self.out.host_utime = monotonic_utime();
        ctx.publish(&self.ee_state_channel, &self.out)?;
        Ok(())
    }

    /// Gives the assembled arms the next EE seq and the newest arm utime, and publishes.
    fn publish_new(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        self.out.seq = self.next_seq;
        self.next_seq += 1;
        self.out.utime = self.out.arms.iter().map(|a| a.arm_utime).max().unwrap_or(0);
        self.publish(ctx)
    }

    fn refuse(&self, ctx: &mut Context<Msg>, arm: usize, why: impl std::fmt::Display) {
        ctx.bad_input(format_args!(
            "{}: {why}",
            self.channels.get(arm).map_or("?", String::as_str)
        ));
    }

    /// Where `status` is in its arm's stream, or `None` (counted as bad input) when it is
    /// outside the window.
    fn admit(
        &self,
        ctx: &mut Context<Msg>,
        arm: usize,
        status: &ArmStatus,
        meta: &Meta,
    ) -> Option<Admit> {
        let window = &self.track[arm].window;
        match window.check(stamp(status), meta.received, |i| ctx.is_live_instance(i)) {
            Ok(admit) => {
                if let Admit::Rebase(why) = admit {
                    tracing::info!(
                        channel = %self.channels[arm],
                        instance = status.instance,
                        seq = status.seq,
                        ?why,
                        "a new baseline of the arm's statuses"
                    );
                }
                Some(admit)
            }
            Err(e) => {
                self.refuse(ctx, arm, e);
                None
            }
        }
    }

    /// Updates arm `arm`'s entry from `status`; false (counted) when refused.
    fn accept(&mut self, ctx: &mut Context<Msg>, arm: usize, status: &ArmStatus) -> bool {
        match self.arms[arm].update(status, &mut self.out.arms[arm]) {
            Ok(()) => true,
            Err(e) => {
                self.refuse(ctx, arm, format_args!("seq {}: {e}", status.seq));
                false
            }
        }
    }

    /// Lockstep: sets of one arm seq; retries answered with the same message.
    fn on_lockstep_status(
        &mut self,
        ctx: &mut Context<Msg>,
        arm: usize,
        status: &ArmStatus,
        meta: &Meta,
    ) -> anyhow::Result<()> {
        if status.seq < 0 {
            self.refuse(ctx, arm, BadStatus::NegativeSeq(status.seq));
            return Ok(());
        }
        // (A status of another instance may be its producer's restart: the window decides.)
        let same_producer = self.track[arm]
            .window
            .current()
            .is_none_or(|c| c.instance == status.instance);
        if let Some(current) = self.set.seq
            && status.seq < current
            && same_producer
        {
            self.refuse(
                ctx,
                arm,
                format_args!("seq {} is older than the current set {current}", status.seq),
            );
            return Ok(());
        }
        let Some(admit) = self.admit(ctx, arm, status, meta) else {
            return Ok(());
        };
        let set_begun = self.set.seq == Some(status.seq) && !self.set.published;
        if matches!(admit, Admit::Rebase(_)) && !set_begun {
            // The arm's producer restarted (or a provisional baseline gave way): its seqs
            // start over, so does the set (unless another arm of the same restart began it).
            self.set = LockstepSet::default();
            for t in &mut self.track {
                t.ready = false;
            }
        }
        match self.set.seq {
            Some(current) if status.seq == current => {}
            _ => {
                if !self.set.published && self.track.iter().any(|t| t.ready) {
                    ctx.add_counter(COUNTER_SUPERSEDED, 1);
                    tracing::debug!(
                        abandoned = ?self.set.seq,
                        seq = status.seq,
                        "incomplete set superseded"
                    );
                }
                self.set = LockstepSet {
                    seq: Some(status.seq),
                    published: false,
                };
                for t in &mut self.track {
                    t.ready = false;
                }
            }
        }
        if self.set.published || self.track[arm].ready {
            // A retry round (the same set again), or this arm's status of the set in progress
            // sent again. The entry already holds this seq's result, which is re-published
            // unchanged; a retry must not move the arm.
            if let Err(e) = self.arms[arm].check(status) {
                self.refuse(ctx, arm, format_args!("seq {}: {e}", status.seq));
                return Ok(());
            }
            let entry = &self.out.arms[arm];
            if status.position != entry.joint_position {
                self.refuse(
                    ctx,
                    arm,
                    format_args!(
                        "seq {} sent again with other joint positions than the first time",
                        status.seq
                    ),
                );
                return Ok(());
            }
            self.track[arm]
                .window
                .commit(stamp(status), admit, meta.received);
            if self.track[arm].ready {
                return Ok(());
            }
        } else if self.accept(ctx, arm, status) {
            self.track[arm]
                .window
                .commit(stamp(status), admit, meta.received);
        } else {
            return Ok(());
        }
        self.track[arm].ready = true;
        self.track[arm].seq = Some(status.seq);
        if self.track.iter().all(|t| t.ready) {
            if self.set.published {
                ctx.add_counter(COUNTER_RETRIES, 1);
                self.publish(ctx)?;
            } else {
                self.set.published = true;
                self.publish_new(ctx)?;
            }
            for t in &mut self.track {
                t.ready = false;
            }
        }
        Ok(())
    }

    /// Real time: latest status of each arm, published when all are new and none is stale.
    fn on_realtime_status(
        &mut self,
        ctx: &mut Context<Msg>,
        arm: usize,
        status: &ArmStatus,
        meta: &Meta,
    ) -> anyhow::Result<()> {
        let Some(admit) = self.admit(ctx, arm, status, meta) else {
            return Ok(());
        };
        if !self.accept(ctx, arm, status) {
            return Ok(());
        }
        let track = &mut self.track[arm];
        track.window.commit(stamp(status), admit, meta.received);
        track.seq = Some(status.seq);
        track.received = Some(meta.received);
        track.ready = true;
        if !self.track.iter().all(|t| t.ready) {
            return Ok(());
        }
        let now = ctx.now();
        let mut stale = false;
        for i in 0..self.track.len() {
            let age = self.track[i]
                .received
                .map_or(Duration::MAX, |r| now.saturating_duration_since(r));
            if age > self.max_status_age {
                stale = true;
                // Unusable until that arm sends a new status.
                self.track[i].ready = false;
                let why = format!(
                    "status seq {} received {:.3} s ago, more than max_status_age {} s",
                    self.out.arms[i].arm_seq,
                    age.as_secs_f64(),
                    self.max_status_age.as_secs_f64()
                );
                self.refuse(ctx, i, why);
            }
        }
        if stale {
            ctx.add_counter(COUNTER_STALE, 1);
            return Ok(());
        }
        self.publish_new(ctx)?;
        for t in &mut self.track {
            t.ready = false;
        }
        Ok(())
    }
}

impl Module for Kinematics {
    type Config = KinematicsConfig;
    type Args = NoArgs;
    type Setup = Setup;
    type Msg = Msg;
    const KIND: &'static str = "kinematics";
    const ABOUT: &'static str = "dualarm kinematics module: every arm's status in, EE_STATE \
                                 (positions, orientations, Jacobians) out; `fk` tool";

    fn configure(
        config: KinematicsConfig,
        _: &NoArgs,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<Setup, ConfigError> {
        config.resolve(file, files)
    }

    fn new(setup: Setup, ctx: &mut Context<Msg>) -> anyhow::Result<Self> {
        let arms: Vec<ArmModel> = setup
            .scenario
            .robot
            .arms()
            .iter()
            .map(|a| ArmModel::new(a.name(), a.chain().clone()))
            .collect();
        for (i, channel) in setup.status_channels.iter().enumerate() {
            ctx.subscribe(channel, move |status: ArmStatus| Msg { arm: i, status })?;
        }
        for counter in [COUNTER_RETRIES, COUNTER_SUPERSEDED, COUNTER_STALE] {
            ctx.set_counter(counter, 0);
        }
        let out = EeState {
            stack_id: ctx.stack_id(),
            instance: ctx.instance(),
            num_arms: arms.len() as i32,
            arms: arms.iter().map(ArmModel::empty_entry).collect(),
            ..Default::default()
        };
        let limits = Limits::new(ctx.mode(), Duration::from_secs_f64(setup.scenario.period));
        Ok(Kinematics {
            mode: ctx.mode(),
            max_status_age: setup.max_status_age,
            track: vec![ArmTrack::new(limits); arms.len()],
            arms,
            channels: setup.status_channels,
            ee_state_channel: setup.ee_state_channel,
            out,
            next_seq: 0,
            set: LockstepSet::default(),
        })
    }

    fn start(&mut self, ctx: &mut Context<Msg>) -> anyhow::Result<()> {
        tracing::info!(
            mode = ctx.mode().as_str(),
            arms = ?self.channels,
            output = %self.ee_state_channel,
            "ready"
        );
        Ok(())
    }

    fn on_message(&mut self, ctx: &mut Context<Msg>, msg: Msg, meta: &Meta) -> anyhow::Result<()> {
        let Msg { arm, status } = msg;
        if arm >= self.arms.len() {
            anyhow::bail!(
                "internal: status for arm index {arm} of {}",
                self.arms.len()
            );
        }
        if let Err(why) = self.check_arm_name(arm, &status.arm_name) {
            self.refuse(ctx, arm, why);
            return Ok(());
        }
        match self.mode {
            RunMode::Lockstep => self.on_lockstep_status(ctx, arm, &status, meta),
            RunMode::Realtime => self.on_realtime_status(ctx, arm, &status, meta),
        }
    }

    /// A new run may restart the driver's seq: forget every set and seq (the EE seq goes on).
    fn on_reset(&mut self, ctx: &mut Context<Msg>, _reason: &str) -> anyhow::Result<()> {
        self.set = LockstepSet::default();
        for t in &mut self.track {
            t.reset();
        }
        ctx.clear_fault();
        Ok(())
    }

    /// Nothing moves here; hold changes nothing either (the planner and joint-resolution
    /// zero the motion and still need states to answer).
    fn stop(&mut self, _: &mut Context<Msg>) -> anyhow::Result<()> {
        Ok(())
    }
}
