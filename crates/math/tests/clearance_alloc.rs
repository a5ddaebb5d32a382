//! A tick of link clearance allocates nothing: a counting global allocator watches this thread
//! while dumbo's distances, the pair constraints and the constrained solve run, on near-contact
//! states (constraints active, slowed, separated) and free ones.

mod links_common;

use dualarm_math::clearance::{ClearanceParams, ClearanceSolver, pair_constraints};
use dualarm_math::distance::Distances;
use dualarm_math::resolution::*;
use dualarm_test_support::alloc::{CountingAllocator, measure};
use links_common::*;
use nalgebra::{SVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

type V = SVector<f64, 7>;

#[test]
fn a_clearance_tick_allocates_nothing() {
    let mut rng = StdRng::seed_from_u64(15);
    let geometry = dumbo_geometry(&[]);
    let params = ClearanceParams::new(0.02, 0.1, 0.5, 0.01).expect("valid");
    let arm_params = dumbo_arm_params(TaskRows::Xyz, 0b111_1111, 0.01);
    let arms = [
        ArmResolver::new(arm_params.clone()).expect("valid"),
        ArmResolver::new(arm_params.clone()).expect("valid"),
    ];
    let mut distances = Distances::new(&geometry);
    let mut solver = ClearanceSolver::<7>::new(2, geometry.pairs().len());
    let mut constraints = Vec::with_capacity(geometry.pairs().len());
    let mut out = [ArmResult::default(), ArmResult::default()];
    let mut flags_seen = 0;
    let mut solved = 0;
    for case in 0..400 {
        let target = rng.random_range(0.0..0.1);
        let mut state = || -> Vec<V> {
            (0..2)
                .map(|_| {
                    V::from_fn(|j, _| rng.random_range(arm_params.q_min[j]..arm_params.q_max[j]))
                })
                .collect()
        };
        let q = if case % 4 == 0 {
            state()
        } else {
            near_state(&geometry, 0.02, 0.1, target, &mut state)
        };
        let inputs = resolver_inputs(&geometry, &q, || {
            Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3))
        });
        let (report, allocated) = measure(|| {
            distances
                .update(&geometry, &q, params.influence)
                .expect("finite");
            constraints.clear();
            pair_constraints(&distances, &params, &mut constraints);
            solver.resolve(&arms, &inputs, &constraints, &mut out)
        });
        assert_eq!(allocated.count, 0, "case {case}: allocations in a tick");
        let report = report.expect("sizes match");
        solved += usize::from(report.solved);
        flags_seen |= report.group.flags;
    }
    let all = FLAG_CLEARANCE_ACTIVE | FLAG_CLEARANCE_SCALED | FLAG_CLEARANCE_VIOLATED;
    assert_eq!(flags_seen & all, all, "every clearance path taken");
    assert!(solved > 50, "{solved}");
}
