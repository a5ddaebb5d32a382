//! Answering a command (finding its state, resolving every arm, writing the outgoing messages)
//! allocates nothing: a counting global allocator around `Engine::answer`, on the resolved
//! path, the scaled path, a retry, and every zero path.

mod common;

use std::time::{Duration, Instant};

use common::*;
use dualarm_joint_resolution::{Engine, JointResolution};
use dualarm_test_support::alloc::{CountingAllocator, allocations};
use lcmtypes::dualarm::EeVelocityCommand;
use module_kit::{NoArgs, load_setup};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn engine(scenario: &str, realtime: bool) -> Engine {
    let (setup, _) =
        load_setup::<JointResolution>(&config_path(scenario), &NoArgs {}).expect("config loads");
    Engine::new(setup, realtime)
}

/// `fast`: m/s, a request the robot's speed limits scale down.
fn check(name: &str, realtime: bool, fast: f64) {
    let s = scenario(name);
    let mut e = engine(name, realtime);
    let t0 = Instant::now();
    let states: Vec<_> = (0..32)
        .map(|seq| {
            let mut q = s.initial_q.clone();
            q[0][1] += 0.001 * seq as f64;
            ee_state(&s, seq, &q)
        })
        .collect();
    let mut commands: Vec<EeVelocityCommand> = states
        .iter()
        .map(|st| {
            let k = st.seq as f64;
            command(st, &[[0.01 * k, -0.002, 0.0], [fast - 0.1 * k, 0.5, 0.0]])
        })
        .collect();
    let mut nan = commands[31].clone();
    nan.velocity[1][0] = f64::NAN;
    let mut wrong_count = commands[31].clone();
    wrong_count.velocity.pop();
    wrong_count.num_arms = 1;
    let mut unknown = commands[31].clone();
    unknown.seq = 40;
    for st in &states {
        e.store_state(st.clone(), t0).expect("stored");
    }
    commands.push(commands[31].clone()); // a retry

    let before = allocations();
    let mut moved = 0usize;
    let mut scaled = 0usize;
    for c in &commands {
        let answer = e.answer(c, t0, false).expect("in order");
        assert!(answer.zero.is_none(), "{answer:?}");
        moved += e
            .commands()
            .iter()
            .filter(|c| c.velocity.iter().any(|v| *v != 0.0))
            .count();
        scaled += usize::from(e.status().scale < 1.0);
    }
    let stale_at = t0 + Duration::from_secs(1);
    let zeros = [
        e.answer(&nan, t0, false),
        e.answer(&wrong_count, t0, false),
        e.answer(&commands[31], t0, true),
        e.answer(&commands[31], stale_at, false),
        e.answer(&unknown, t0, false),
    ];
    let after = allocations();
    assert_eq!(after - before, 0, "{name}: allocations while answering");
    assert_eq!(moved, 2 * commands.len(), "every answer moved both arms");
    assert!(scaled > 0, "the scaled path was taken");
    for (i, z) in zeros.iter().enumerate() {
        let z = z.expect("in order");
        let stale_expected = i == 3 && realtime;
        assert!(z.zero.is_some() || (i == 3 && !realtime), "{i}: {z:?}");
        if stale_expected {
            assert!(matches!(
                z.zero,
                Some(dualarm_joint_resolution::ZeroCause::Stale { .. })
            ));
        }
    }
}

#[test]
fn answering_allocates_nothing_dumbo() {
    check("dumbo-exp1", true, 3.0);
}

#[test]
fn answering_allocates_nothing_thesis_sim() {
    check("thesis-sim", false, 300.0);
}
