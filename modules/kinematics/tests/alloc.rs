//! The per-status work (checks, FK, Jacobian, writing the EE_STATE entry) allocates nothing:
//! a counting global allocator around `ArmModel::update`.

use std::path::PathBuf;

use dualarm_config::load_robot;
use dualarm_kinematics::ArmModel;
use dualarm_test_support::alloc::{CountingAllocator, allocations};
use lcmtypes::dualarm::ArmStatus;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn update_allocates_nothing() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/robots/dumbo.ron");
    let (robot, _) = load_robot(&path).expect("robot loads");
    for arm in robot.arms() {
        let mut model = ArmModel::new(arm.name(), arm.chain().clone());
        let mut entry = model.empty_entry();
        let n = model.joint_count();
        let mut status = ArmStatus {
            arm_name: arm.name().to_string(),
            num_joints: n as i32,
            position: vec![0.0; n],
            ..Default::default()
        };
        let mut nan = status.clone();
        nan.position[0] = f64::NAN;
        let before = allocations();
        for k in 0..1000 {
            status.seq = k;
            for (j, q) in status.position.iter_mut().enumerate() {
                *q = 0.001 * (k as f64) * (j as f64 + 1.0);
            }
            model.update(&status, &mut entry).expect("a valid status");
        }
        assert_eq!(allocations() - before, 0, "{}", arm.name());
        assert_eq!(entry.arm_seq, 999);
        assert_eq!(entry.joint_position, status.position);
        // The same holds for a refused status, and it leaves the entry as it was.
        let kept = entry.clone();
        let before = allocations();
        assert!(model.update(&nan, &mut entry).is_err());
        assert_eq!(allocations() - before, 0);
        assert_eq!(entry, kept);
    }
}
