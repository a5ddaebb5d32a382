//! Joint resolution on the LWA3 arms of kinematics.md (thesis-sim and dumbo descriptions).

mod resolution_common;

use resolution_common::*;

#[test]
fn dh_model_reproduces_kinematics_md_checks() {
    let sim = thesis_sim();
    let cases = [
        (
            [90.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0],
            (0.094569, 0.572825),
        ),
        (
            [-90.0, 90.0, -90.0, -20.0, 0.0, 0.0, 0.0],
            (0.094569, -0.572825),
        ),
        (
            [20.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0],
            (0.570624, 0.107052),
        ),
        (
            [-20.0, 90.0, -90.0, -20.0, 0.0, 0.0, 0.0],
            (0.570624, -0.107052),
        ),
    ];
    for (q, (x, y)) in cases {
        let (p, _) = sim.fk_jacobian(&degrees(q));
        assert!(
            (p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6 && p.z.abs() < 1e-9,
            "{q:?} -> {p}"
        );
    }
    let (pl, _) = dumbo(false).fk_jacobian(&degrees([90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0]));
    let (pr, _) = dumbo(true).fk_jacobian(&degrees([-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0]));
    for (p, x) in [(pl, -1.2133), (pr, 1.2133)] {
        assert!(
            (p.x - x).abs() < 5e-5 && (p.y - 0.3230).abs() < 5e-5 && p.z.abs() < 5e-5,
            "{p}"
        );
    }
}
