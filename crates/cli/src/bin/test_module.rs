//! `dualarm-test-module`: a module with scripted behaviour for the launcher's tests. It
//! follows the module contract (module-kit) and, as its config says, dies with an exit code,
//! latches a fault, hangs in `stop`, or publishes fake PLANNER_STATUS and `<ARM>_STATUS`
//! streams (with gaps and lockstep retries on request) so that exit conditions, the
//! progress line, the summary and gap detection can be exercised without the real stack.

use std::time::Duration;

use dualarm_config::{ConfigError, FileSet, LoadedFile, Robot, RobotDescription};
use lcmtypes::dualarm::{ArmStatus, PlannerStatus};
use module_kit::{Context, Meta, Module, NoArgs, Tick, TickerId, channels};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExitAfter {
    seconds: f64,
    code: i32,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct FakePlanner {
    /// Statuses per wall second.
    rate: f64,
    /// Planner time per status, s.
    dt: f64,
    /// Planner time at which both agents reach their goals; none: never.
    #[serde(default)]
    goal_at: Option<f64>,
    /// Planner time of a fault (state Faulted with `fault: "fake fault"`).
    #[serde(default)]
    fault_at: Option<f64>,
    /// Distance to goal at t = 0, m.
    #[serde(default = "half")]
    start_distance: f64,
}

fn half() -> f64 {
    0.5
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct FakeArms {
    names: Vec<String>,
    rate: f64,
    /// |velocity| per joint, rad/s (the sign alternates).
    speeds: Vec<f64>,
    /// Every n-th tick skips one seq (a gap); 0: never.
    #[serde(default)]
    skip_every: u64,
    /// Every n-th tick re-publishes the previous seq with FLAG_RETRY; 0: never.
    #[serde(default)]
    retry_every: u64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TestConfig {
    /// Exit abruptly (no stop, no final status) with `code` after `seconds`.
    #[serde(default)]
    exit_after: Option<ExitAfter>,
    /// Latch a fault (MODULE_STATUS Faulted, stays alive) after this many seconds.
    #[serde(default)]
    fault_after: Option<f64>,
    /// Never return from `stop`: only SIGKILL ends the process.
    #[serde(default)]
    hang_in_stop: bool,
    #[serde(default)]
    planner: Option<FakePlanner>,
    #[serde(default)]
    arms: Option<FakeArms>,
    /// A robot description to read (so that it is among the files `--print-files` lists).
    #[serde(default)]
    robot: Option<String>,
}

struct TestModule {
    config: TestConfig,
    elapsed: TickerId,
    planner_tick: Option<TickerId>,
    arms_tick: Option<TickerId>,
    ticks: u64,
    planner_t: f64,
    planner_seq: i64,
    arm_seq: i64,
    arm_ticks: u64,
}

/// Resolution of the exit/fault timers.
const TIMER: Duration = Duration::from_millis(10);

impl Module for TestModule {
    type Config = TestConfig;
    type Args = NoArgs;
    type Setup = TestConfig;
    type Msg = ();
    const KIND: &'static str = "test-module";
    const ABOUT: &'static str =
        "Scripted module for the launcher's tests (exit, fault, hang in stop, fake statuses)";

    fn configure(
        c: TestConfig,
        _: &NoArgs,
        file: &LoadedFile,
        files: &mut FileSet,
    ) -> Result<TestConfig, ConfigError> {
        if let Some(robot) = &c.robot {
            let (desc, robot_file) = files.load::<RobotDescription>(file.resolve(robot))?;
            Robot::from_description(&desc, &robot_file)?;
        }
        let mut v = file.validator();
        if let Some(e) = &c.exit_after {
            v.positive("exit_after.seconds", e.seconds);
        }
        if let Some(s) = c.fault_after {
            v.positive("fault_after", s);
        }
        if let Some(p) = &c.planner {
            // Its period becomes a ticker: 1 / rate must be a duration.
            v.in_range("planner.rate", p.rate, 1e-3, 1e5);
            v.positive("planner.dt", p.dt);
        }
        if let Some(a) = &c.arms {
            v.in_range("arms.rate", a.rate, 1e-3, 1e5);
            v.check(!a.names.is_empty(), "arms.names", || {
                "at least one arm".into()
            });
        }
        v.finish()?;
        Ok(c)
    }

    fn new(config: TestConfig, ctx: &mut Context<()>) -> anyhow::Result<Self> {
        let elapsed = ctx.add_ticker(TIMER);
        let planner_tick = config
            .planner
            .as_ref()
            .map(|p| ctx.add_ticker(Duration::from_secs_f64(1.0 / p.rate)));
        let arms_tick = config
            .arms
            .as_ref()
            .map(|a| ctx.add_ticker(Duration::from_secs_f64(1.0 / a.rate)));
        Ok(TestModule {
            config,
            elapsed,
            planner_tick,
            arms_tick,
            ticks: 0,
            planner_t: 0.0,
            planner_seq: 0,
            arm_seq: 0,
            arm_ticks: 0,
        })
    }

    fn on_message(&mut self, _: &mut Context<()>, _: (), _: &Meta) -> anyhow::Result<()> {
        Ok(())
    }

    fn on_tick(&mut self, ctx: &mut Context<()>, tick: &Tick) -> anyhow::Result<()> {
        if tick.id == self.elapsed {
            self.ticks += 1;
            let seconds = self.ticks as f64 * TIMER.as_secs_f64();
            if let Some(e) = &self.config.exit_after
                && seconds >= e.seconds
            {
                eprintln!("test-module: exiting with code {} as configured", e.code);
                std::process::exit(e.code);
            }
            if let Some(f) = self.config.fault_after
                && seconds >= f
            {
                ctx.latch_fault("scripted fault");
            }
        } else if Some(tick.id) == self.planner_tick {
            self.publish_planner(ctx)?;
        } else if Some(tick.id) == self.arms_tick {
            self.publish_arms(ctx)?;
        }
        Ok(())
    }

    fn stop(&mut self, _: &mut Context<()>) -> anyhow::Result<()> {
        if self.config.hang_in_stop {
            eprintln!("test-module: hanging in stop as configured");
            loop {
                std::thread::park();
            }
        }
        Ok(())
    }
}

impl TestModule {
    fn publish_planner(&mut self, ctx: &mut Context<()>) -> anyhow::Result<()> {
        let Some(p) = &self.config.planner else {
            return Ok(());
        };
        let t = self.planner_t;
        let progress = p.goal_at.map_or(0.0, |g| (t / g).min(1.0));
        let distance = p.start_distance * (1.0 - progress);
        let reached = p.goal_at.is_some_and(|g| t >= g);
        let faulted = p.fault_at.is_some_and(|f| t >= f);
        let margin = 0.5 - 0.2 * progress;
        let status = PlannerStatus {
            utime: (t * 1e6) as i64,
            stack_id: ctx.stack_id(),
            instance: ctx.instance(),
            seq: self.planner_seq,
            state: if faulted {
                PlannerStatus::STATE_FAULTED
            } else {
                PlannerStatus::STATE_RUNNING
            },
            t,
            phi: distance,
            num_agents: 2,
            dim: 2,
            goal_distance: vec![distance, distance * 0.5],
            goal_tolerance: 0.01,
            goal_reached: reached,
            num_components: 2,
            e: vec![0.001, -0.002],
            rho: vec![0.1, 0.1],
            eps: vec![0.0, 0.0],
            margin: vec![margin, margin + 0.1],
            margin_m: vec![margin * 0.1, margin * 0.1 + 0.01],
            min_margin: margin,
            min_margin_m: margin * 0.1,
            // 2 agents, 1 obstacle: agent–agent, then each agent–obstacle.
            num_edges: 3,
            clearance: vec![0.3 - 0.1 * progress, 0.2, 0.05 + 0.05 * progress],
            fault: if faulted {
                "fake fault".into()
            } else {
                String::new()
            },
            ..Default::default()
        };
        ctx.publish(channels::PLANNER_STATUS, &status)?;
        self.planner_t += p.dt;
        self.planner_seq += 1;
        Ok(())
    }

    fn publish_arms(&mut self, ctx: &mut Context<()>) -> anyhow::Result<()> {
        let Some(a) = &self.config.arms else {
            return Ok(());
        };
        self.arm_ticks += 1;
        let retry =
            a.retry_every > 0 && self.arm_ticks.is_multiple_of(a.retry_every) && self.arm_seq > 0;
        if !retry {
            self.arm_seq += if a.skip_every > 0 && self.arm_ticks.is_multiple_of(a.skip_every) {
                2
            } else {
                1
            };
        }
        let sign = if self.arm_ticks.is_multiple_of(2) {
            1.0
        } else {
            -1.0
        };
        let n = a.speeds.len();
        for name in &a.names {
            let status = ArmStatus {
                utime: self.arm_seq * 1000,
                stack_id: ctx.stack_id(),
                instance: ctx.instance(),
                seq: self.arm_seq,
                arm_name: name.clone(),
                mode: ArmStatus::MODE_LOCKSTEP,
                num_joints: n as i32,
                position: vec![0.0; n],
                velocity: a.speeds.iter().map(|s| sign * s).collect(),
                commanded_velocity: vec![0.0; n],
                command_seq: -1,
                command_age: -1.0,
                flags: if retry { ArmStatus::FLAG_RETRY } else { 0 },
                retries: i32::from(retry),
                ..Default::default()
            };
            ctx.publish(&channels::arm_status(name), &status)?;
        }
        Ok(())
    }
}

fn main() {
    module_kit::run::<TestModule>()
}
