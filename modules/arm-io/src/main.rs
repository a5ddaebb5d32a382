//! `dualarm-arm-io`: the arm-io module's process (see the library for what it does).

fn main() {
    module_kit::run::<dualarm_arm_io::ArmIo>()
}
