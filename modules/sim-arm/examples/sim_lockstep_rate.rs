//! Lockstep cost of sim-arm itself: a thesis-sim run (50 000 steps at 5 kHz, 10 s simulated)
//! in-process on the memq harness, both arms answered at once after every status.
//!
//! `cargo run --release -p dualarm-sim-arm --example sim_lockstep_rate [-- STEPS]`

use std::path::Path;

use dualarm_sim_arm::SimArm;
use module_kit::arm_rig::ArmRig;
use module_kit::{Harness, NoArgs, load_setup};

fn main() -> anyhow::Result<()> {
    let steps: i64 = match std::env::args().nth(1) {
        Some(s) => s.parse()?,
        None => 50_000,
    };
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sim-arm/thesis-sim.ron");
    let (setup, _) = load_setup::<SimArm>(&config, &NoArgs {})?;
    let h = Harness::<SimArm>::new(setup)?;
    let channels = [
        "LEFT_ARM_STATUS".to_string(),
        "RIGHT_ARM_STATUS".to_string(),
    ];
    let mut rig = ArmRig::new(h, &["left_arm", "right_arm"], &channels);
    let elapsed = rig
        .run_lockstep(steps, &[0.01; 7])
        .map_err(anyhow::Error::msg)?
        .as_secs_f64();
    anyhow::ensure!(
        rig.h.module().seq() == steps,
        "seq {} after {steps} steps",
        rig.h.module().seq()
    );
    println!(
        "{steps} lockstep steps (2 arms) in {elapsed:.3} s: {:.0} steps/s, {:.2} µs per step \
         (2 commands decoded, 2 statuses encoded, memq both ways)",
        steps as f64 / elapsed,
        elapsed / steps as f64 * 1e6
    );
    Ok(())
}
