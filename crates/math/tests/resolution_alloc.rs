//! The resolution allocates nothing per call: a counting global allocator watches this thread
//! while groups are resolved on every path (2, 3 and 6 rows, clamping, posture, damping, speed
//! scaling, non-finite input).

mod resolution_common;

use dualarm_math::resolution::*;
use nalgebra::SVector;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use resolution_common::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static WATCHING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the allocator also runs while thread-locals are being torn down.
    let _ = WATCHING.try_with(|w| {
        if w.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator; the counting touches only const thread-locals.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
        WATCHING.with(|w| w.set(true));
        let report = resolve_group(&arms, &inputs, &mut out);
        let single = arms[0].resolve(&inputs[0]);
        WATCHING.with(|w| w.set(false));
        flags_seen |= report.expect("lengths match").flags | single.flags;
    }
    assert_eq!(
        ALLOCATIONS.with(|a| a.get()),
        0,
        "allocations during resolution"
    );
    // Every path was taken.
    let all = FLAG_SCALED | FLAG_POSITION_LIMITED | FLAG_DAMPED | FLAG_NON_FINITE;
    assert_eq!(flags_seen & all, all);
}

#[test]
fn the_counter_sees_allocations() {
    WATCHING.with(|w| w.set(true));
    let v = std::hint::black_box(vec![1u8; 16]);
    WATCHING.with(|w| w.set(false));
    drop(v);
    // Thread-local: this test's thread only.
    assert!(ALLOCATIONS.with(|a| a.get()) >= 1);
}
