//! `dualarm-sim-arm`: the sim-arm module's process (see the library for what it does).

fn main() {
    module_kit::run::<dualarm_sim_arm::SimArm>()
}
