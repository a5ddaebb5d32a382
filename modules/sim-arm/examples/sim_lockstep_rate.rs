//! Lockstep cost of sim-arm itself: a thesis-sim run (50 000 steps at 5 kHz, 10 s simulated)
//! in-process on the memq harness, both arms answered at once after every status.
//!
//! `cargo run --release -p dualarm-sim-arm --example sim_lockstep_rate [-- STEPS]`

use std::path::Path;
use std::time::Instant;

use dualarm_sim_arm::SimArm;
use lcmtypes::dualarm::{ArmCommand, ArmStatus};
use module_kit::{Harness, NoArgs, load_setup};

fn main() -> anyhow::Result<()> {
    let steps: i64 = match std::env::args().nth(1) {
        Some(s) => s.parse()?,
        None => 50_000,
    };
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sim-arm/thesis-sim.ron");
    let (setup, _) = load_setup::<SimArm>(&config, &NoArgs {})?;
    let mut h = Harness::<SimArm>::new(setup)?;
    let statuses = [
        h.collect::<ArmStatus>("LEFT_ARM_STATUS"),
        h.collect::<ArmStatus>("RIGHT_ARM_STATUS"),
    ];
    let mut commands: Vec<(&str, ArmCommand)> = ["left_arm", "right_arm"]
        .into_iter()
        .map(|arm| {
            let channel = if arm == "left_arm" {
                "LEFT_ARM_COMMAND"
            } else {
                "RIGHT_ARM_COMMAND"
            };
            let command = ArmCommand {
                arm_name: arm.into(),
                num_joints: 7,
                velocity: vec![0.01; 7],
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
            anyhow::bail!("sim-arm stopped at seq {k}");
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
    println!(
        "{steps} lockstep steps (2 arms) in {elapsed:.3} s: {:.0} steps/s, {:.2} µs per step \
         (2 commands decoded, 2 statuses encoded, memq both ways)",
        steps as f64 / elapsed,
        elapsed / steps as f64 * 1e6
    );
    Ok(())
}
