//! Lockstep cost of arm-io itself on its simulated bus: dumbo-exp1's two arms (7 modules each,
//! 2 actuated), in-process on the memq harness, both arms answered at once after every status.
//! Each step is a full CAN cycle per arm (7 commands and 7 replies encoded, simulated, decoded),
//! with or without the candump log.
//!
//! `cargo run --release -p dualarm-arm-io --example lockstep_rate [-- STEPS]`

use std::path::Path;

use dualarm_arm_io::ArmIo;
use dualarm_arm_io::config::{Args, BusKind};
use module_kit::arm_rig::ArmRig;
use module_kit::{Harness, load_setup};

fn run(steps: i64, candump: Option<&Path>) -> anyhow::Result<f64> {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/arm-io/dumbo-exp1.ron");
    let args = Args {
        bus: BusKind::Sim,
        candump: candump.map(Path::to_path_buf),
        ..Args::default()
    };
    let (setup, _) = load_setup::<ArmIo>(&config, &args)?;
    let h = Harness::<ArmIo>::new(setup)?;
    let channels = [
        "LEFT_ARM_STATUS".to_string(),
        "RIGHT_ARM_STATUS".to_string(),
    ];
    let mut rig = ArmRig::new(h, &["left_arm", "right_arm"], &channels);
    let mut velocity = vec![0.0; 7];
    velocity[1] = 0.01;
    let elapsed = rig
        .run_lockstep(steps, &velocity)
        .map_err(anyhow::Error::msg)?;
    anyhow::ensure!(
        rig.h.module().seq() == steps,
        "seq {} after {steps} steps",
        rig.h.module().seq()
    );
    rig.h.terminate();
    Ok(elapsed.as_secs_f64())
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
