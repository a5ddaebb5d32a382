//! `evaluate` allocates nothing: every buffer is sized at construction. Counted with a wrapping
//! global allocator (this test binary only).

mod nfppc_support;

use dualarm_math::nfppc::*;
use dualarm_test_support::alloc::{CountingAllocator, allocations};
use nfppc_support::*;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn evaluate_and_start_run_do_not_allocate() {
    let mut problem = thesis_problem();
    problem.obstacles.push(Obstacle {
        centre: vec![-0.4, 0.0],
        radius: 0.05,
    });
    let mut planner = Planner::new(problem, thesis_params()).unwrap();
    let states: [[f64; 4]; 5] = [
        THESIS_START,
        [0.3, 0.3, 0.3, -0.3],
        [0.3, 0.05, 0.3, -0.04],    // collision
        [0.0, 0.97, 0.0, -0.96],    // outside
        [0.3, 0.3, f64::NAN, -0.3], // bad input
    ];
    let before = allocations();
    let mut flags_seen = 0;
    for (k, p) in states.iter().enumerate() {
        if planner.start_run(&THESIS_START).is_ok() {
            for t in [0.0, 0.1, 1.0] {
                if let Ok(ev) = planner.evaluate(t, p) {
                    flags_seen |= ev.flags;
                }
            }
        }
        assert_eq!(allocations(), before, "state {k} allocated");
    }
    assert_ne!(flags_seen & flags::COLLISION, 0);
    assert_ne!(flags_seen & flags::OUTSIDE_WORKSPACE, 0);
    assert_ne!(flags_seen & flags::BOUND_LEFT, 0);
    // The counter does count.
    let boxed = std::hint::black_box(Box::new(1u64));
    assert!(allocations() > before);
    drop(boxed);
}
