//! Lockstep cost of arm-io itself on its simulated bus: dumbo-exp1's two arms (7 modules each,
//! 2 actuated), in-process on the memq harness, both arms answered at once after every status.
//! Each step is a full CAN cycle per arm (7 commands and 7 replies encoded, simulated, decoded),
//! with or without the candump log.
//!
//! `cargo run --release -p dualarm-arm-io --example lockstep_rate [-- STEPS]`

use std::path::Path;
use std::time::Instant;

use dualarm_arm_io::ArmIo;
use dualarm_arm_io::config::{Args, BusKind};
use lcmtypes::dualarm::{ArmCommand, ArmStatus};
use module_kit::{Harness, load_setup};

fn run(steps: i64, candump: Option<&Path>) -> anyhow::Result<f64> {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/arm-io/dumbo-exp1.ron");
    let args = Args {
        bus: BusKind::Sim,
        candump: candump.map(Path::to_path_buf),
        ..Args::default()
    };
    let (setup, _) = load_setup::<ArmIo>(&config, &args)?;
    let mut h = Harness::<ArmIo>::new(setup)?;
    let statuses = [
        h.collect::<ArmStatus>("LEFT_ARM_STATUS"),
        h.collect::<ArmStatus>("RIGHT_ARM_STATUS"),
    ];
    let mut velocity = vec![0.0; 7];
    velocity[1] = 0.01;
    let mut commands: Vec<(&str, ArmCommand)> = [
        ("left_arm", "LEFT_ARM_COMMAND"),
        ("right_arm", "RIGHT_ARM_COMMAND"),
    ]
    .into_iter()
    .map(|(arm, channel)| {
        let command = ArmCommand {
            arm_name: arm.into(),
            num_joints: 7,
            velocity: velocity.clone(),
            ..Default::default()
        };
        (channel, command)
    })
    .collect();
    let start = Instant::now();
    let mut received = 0;
    for k in 0..steps {
        for (channel, command) in &mut commands {
            command.arm_seq = k;
            command.seq = k;
            h.publish(channel, command);
        }
        if h.step().is_some() {
            anyhow::bail!("arm-io stopped at seq {k}");
        }
        for s in &statuses {
            received += s.take().len();
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    anyhow::ensure!(
        h.module().seq() == steps,
        "seq {} after {steps} steps",
        h.module().seq()
    );
    anyhow::ensure!(received == 2 * steps as usize, "{received} statuses");
    h.terminate();
    Ok(elapsed)
}

fn main() -> anyhow::Result<()> {
    let steps: i64 = match std::env::args().nth(1) {
        Some(s) => s.parse()?,
        None => 12_000,
    };
    let dir = tempfile::tempdir()?;
    let log = dir.path().join("bus.candump");
    for (what, candump) in [
        ("without --candump", None),
        ("with --candump", Some(log.as_path())),
    ] {
        let elapsed = run(steps, candump)?;
        println!(
            "arm-io lockstep, 2 arms x 7 modules, {what}: {steps} steps in {elapsed:.3} s = {:.0} steps/s ({:.1} us per step)",
            steps as f64 / elapsed,
            1e6 * elapsed / steps as f64
        );
    }
    println!("candump log: {} bytes", std::fs::metadata(&log)?.len());
    Ok(())
}
