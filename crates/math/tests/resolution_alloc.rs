//! The resolution allocates nothing per call: a counting global allocator watches this thread
//! while groups are resolved on every path (2, 3 and 6 rows, clamping, posture, damping, speed
//! scaling, non-finite input).

mod resolution_common;

use dualarm_math::resolution::*;
use dualarm_test_support::alloc::{CountingAllocator, measure};
use nalgebra::SVector;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use resolution_common::*;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

type V = SVector<f64, 7>;

#[test]
fn resolving_allocates_nothing() {
    let mut rng = StdRng::seed_from_u64(5);
    let mut flags_seen = 0;
    for case in 0..3000 {
        let task = [TaskRows::PlanarXy, TaskRows::Xyz, TaskRows::Full][case % 3];
        let make = |rng: &mut StdRng| {
            let actuated = random_mask(rng, 7, task.count());
            let posture = rng.random_bool(0.5).then(|| Posture {
                gain: 1.0,
                target: V::zeros(),
            });
            let params = ArmParams {
                task,
                actuated,
                q_min: V::repeat(-1.0),
                q_max: V::repeat(1.0),
                qd_max: V::repeat(rng.random_range(0.1..5.0)),
                position_margin: 0.1,
                dt: 0.01,
                sigma_threshold: 0.05,
                lambda_max: 0.05,
                posture,
            };
            let m = task.count();
            let sigmas: Vec<f64> = (0..m)
                .map(|i| {
                    if i == 0 {
                        rng.random_range(0.0..0.2)
                    } else {
                        1.0
                    }
                })
                .collect();
            let jac = jacobian_with_singular_values::<7>(rng, m, actuated, &sigmas);
            let q = V::from_fn(|_, _| rng.random_range(-1.05..1.05));
            let mut input = ArmInput::new(jac, q, random_request(rng, 0.0..2.0));
            if rng.random_bool(0.05) {
                input.q[0] = f64::NAN;
            }
            (ArmResolver::new(params).expect("valid"), input)
        };
        let (a0, i0) = make(&mut rng);
        let (a1, i1) = make(&mut rng);
        let arms = [a0, a1];
        let inputs = [i0, i1];
        let mut out = [ArmResult::default(), ArmResult::default()];
        let ((report, single), allocated) = measure(|| {
            let report = resolve_group(&arms, &inputs, &mut out);
            (report, arms[0].resolve(&inputs[0]))
        });
        assert_eq!(
            allocated.count, 0,
            "case {case}: allocations during resolution"
        );
        flags_seen |= report.expect("lengths match").flags | single.flags;
    }
    // Every path was taken.
    let all = FLAG_SCALED | FLAG_POSITION_LIMITED | FLAG_DAMPED | FLAG_NON_FINITE;
    assert_eq!(flags_seen & all, all);
}

#[test]
fn the_counter_sees_allocations() {
    let (v, allocated) = measure(|| std::hint::black_box(vec![1u8; 16]));
    drop(v);
    assert_eq!(allocated.count, 1);
}
