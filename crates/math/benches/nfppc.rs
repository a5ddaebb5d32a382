//! Cost of one NF-PPC step (φ, ∇φ, u): the thesis case (2 agents, 1 obstacle) and a table over
//! 1..=6 obstacles (3..=13 edges, 7..=8191 relations).

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dualarm_math::nfppc::*;

fn params() -> Params {
    Params {
        gains: Gains {
            gain_k: 2.0,
            exponent_k: 13.0,
            lambda: 150.0,
            h: 2.0,
            k_eps: 0.01,
        },
        performance: Performance {
            overshoot_m: 0.2,
            rho_inf: 0.01,
            decay_l: 2.0,
            rho_offset: 0.9,
            rho0: Rho0::PerComponent,
            shape: Shape::Exponential,
            zero_tolerance: 1e-9,
        },
        options: Options::default(),
    }
}

fn agents(goals: [[f64; 2]; 2]) -> Vec<Agent> {
    goals
        .iter()
        .map(|g| Agent {
            radius: 0.05,
            goal: g.to_vec(),
        })
        .collect()
}

/// A benchmark of a faulted state would time the guard's early return, not the law.
fn assert_no_guard(planner: &mut Planner, t: f64, p: &[f64]) {
    let ev = planner.evaluate(t, p).expect("valid input");
    assert_eq!(
        ev.flags & flags::GUARDS,
        0,
        "benchmark state trips a guard: {:?}",
        ev.trip
    );
}

/// The thesis-sim step at t = 0.3 s, mid-way from the start to the goals.
fn thesis_step(c: &mut Criterion) {
    let problem = Problem {
        dim: 2,
        agents: agents([[0.570624, 0.107052], [0.570624, -0.107052]]),
        obstacles: vec![Obstacle {
            centre: vec![0.2, -0.15],
            radius: 0.05,
        }],
        workspace: Workspace {
            centre: vec![0.0, 0.0],
            radius: 1.0,
        },
        neighbours: vec![(0, 1), (1, 0)],
    };
    let mut planner = Planner::new(problem, params()).expect("valid thesis problem");
    planner
        .start_run(&[0.094569, 0.572825, 0.094569, -0.572825])
        .expect("valid start");
    let p = [0.2, 0.35, 0.25, -0.3];
    assert_no_guard(&mut planner, 0.3, &p);
    c.bench_function("nfppc_step/2_agents_1_obstacle", |b| {
        b.iter(|| {
            let ev = planner
                .evaluate(black_box(0.3), black_box(&p))
                .expect("valid input");
            black_box(ev.u[0])
        })
    });
}

/// 2 agents in the plane with 1..=6 obstacles on a circle of radius 0.7 m.
fn obstacle_table(c: &mut Criterion) {
    let mut group = c.benchmark_group("nfppc_step_obstacles");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for n_obs in 1..=6usize {
        let obstacles = (0..n_obs)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_3;
                Obstacle {
                    centre: vec![0.7 * a.cos(), 0.7 * a.sin()],
                    radius: 0.05,
                }
            })
            .collect();
        let problem = Problem {
            dim: 2,
            agents: agents([[0.4, 0.1], [0.4, -0.1]]),
            obstacles,
            workspace: Workspace {
                centre: vec![0.0, 0.0],
                radius: 1.0,
            },
            neighbours: vec![(0, 1), (1, 0)],
        };
        let mut planner = Planner::new(problem, params()).expect("valid problem");
        let relations = planner.num_relations();
        planner
            .start_run(&[0.0, 0.3, 0.0, -0.3])
            .expect("valid start");
        let p = [0.05, 0.25, 0.05, -0.25];
        assert_no_guard(&mut planner, 0.1, &p);
        group.throughput(Throughput::Elements(relations as u64));
        group.bench_with_input(
            BenchmarkId::new(format!("{n_obs}_obstacles"), relations),
            &p,
            |b, p| {
                b.iter(|| {
                    let ev = planner
                        .evaluate(black_box(0.1), black_box(p))
                        .expect("valid input");
                    black_box(ev.u[0])
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, thesis_step, obstacle_table);
criterion_main!(benches);
