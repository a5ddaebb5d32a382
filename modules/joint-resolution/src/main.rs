//! `dualarm-joint-resolution`: the joint-resolution module (`--config FILE --lcm-url URL`).

fn main() {
    module_kit::run::<dualarm_joint_resolution::JointResolution>()
}
