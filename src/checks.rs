//! The thesis's properties, checked from the recorded messages themselves: positions from
//! EE_STATE, the bound ρ(t) computed here from the scenario's parameters (not taken from
//! the planner's status), joint values from the arm messages and the robot description.

use dualarm_config::Scenario;
use dualarm_math::nfppc::{Rho0, Shape};

use crate::log::RunLog;

/// What the formation check found.
#[derive(Debug, Clone)]
pub struct Formation {
    /// States checked.
    pub samples: usize,
    /// Smallest distance of ê to its bound, over every component and state (> 0: inside).
    pub min_margin: f64,
    /// Where the smallest margin was (t, component index).
    pub min_margin_at: (f64, usize),
    /// First time max |e| fell below 1 mm and stayed there.
    pub below_1mm_from: Option<f64>,
    /// The first state outside the bounds, described.
    pub violation: Option<String>,
}

/// Task-space positions of a state, agent-major.
fn task_positions(state: &lcmtypes::dualarm::EeState, dim: usize) -> Vec<f64> {
    state
        .arms
        .iter()
        .flat_map(|a| a.position[..dim].to_vec())
        .collect()
}

/// Planner time of each state: from the planner's status of the same seq when there is one
/// (it excludes held time), else from utime.
fn times(run: &RunLog) -> Vec<(f64, &lcmtypes::dualarm::EeState)> {
    let planner = run.planner_by_seq();
    let states = run.unique_states();
    let Some(first) = states.first() else {
        return Vec::new();
    };
    let u0 = first.utime;
    states
        .into_iter()
        .map(|s| {
            (
                planner
                    .get(&s.seq)
                    .map_or((s.utime - u0) as f64 * 1e-6, |p| p.t),
                s,
            )
        })
        .collect()
}

/// e(p) for every neighbour pair and component, in the planner's order.
fn formation_error(scenario: &Scenario, p: &[f64], pd: &[f64]) -> Vec<f64> {
    let d = scenario.dim();
    let mut e = Vec::new();
    for &(i, j) in &scenario.problem.neighbours {
        for c in 0..d {
            e.push(p[i * d + c] - p[j * d + c] - (pd[i * d + c] - pd[j * d + c]));
        }
    }
    e
}

/// Checks that the formation error stayed inside its prescribed bounds at every recorded
/// state (docs/nfppc.md#prescribed-performance, (3.13)–(3.18)).
pub fn formation(run: &RunLog, scenario: &Scenario) -> Formation {
    let perf = &scenario.spec.planner.performance;
    let d = scenario.dim();
    let pd = scenario.goal_task_positions();
    let samples = times(run);
    let mut report = Formation {
        samples: samples.len(),
        min_margin: f64::INFINITY,
        min_margin_at: (0.0, 0),
        below_1mm_from: None,
        violation: None,
    };
    let Some((_, first)) = samples.first() else {
        return report;
    };
    let e0 = formation_error(scenario, &task_positions(first, d), &pd);
    let max_e0 = e0.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let rho0: Vec<f64> = e0
        .iter()
        .map(|x| match perf.rho0 {
            Rho0::PerComponent => x.abs() + perf.rho_offset,
            Rho0::ScalarMax => max_e0 + perf.rho_offset,
        })
        .collect();
    let branch: Vec<f64> = e0
        .iter()
        .map(|x| {
            if *x >= -perf.zero_tolerance {
                1.0
            } else {
                -1.0
            }
        })
        .collect();
    let m = perf.overshoot_m;
    for (t, state) in &samples {
        let e = formation_error(scenario, &task_positions(state, d), &pd);
        let a = match perf.shape {
            Shape::Exponential => 1.0,
            Shape::LinearDecay { a_min, t_a } => (1.0 - t / t_a).max(a_min),
        };
        let max_abs = e.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
        if max_abs < 1e-3 {
            report.below_1mm_from.get_or_insert(*t);
        } else {
            report.below_1mm_from = None;
        }
        for (k, ek) in e.iter().enumerate() {
            let rho = a * (rho0[k] - perf.rho_inf) * (-perf.decay_l * t).exp() + perf.rho_inf;
            let e_hat = ek / rho;
            let (lower, upper) = if branch[k] > 0.0 {
                (-m, 1.0)
            } else {
                (-1.0, m)
            };
            let margin = (e_hat - lower).min(upper - e_hat);
            if margin < report.min_margin {
                report.min_margin = margin;
                report.min_margin_at = (*t, k);
            }
            if margin <= 0.0 && report.violation.is_none() {
                report.violation = Some(format!(
                    "t = {t:.4} s (seq {}): component {k}: e = {ek:.6} m, rho = {rho:.6} m, e/rho = {e_hat:.4} outside ({lower}, {upper})",
                    state.seq
                ));
            }
        }
    }
    report
}

/// First planner time at which every agent was within `tolerance` of its goal.
pub fn goal_time(run: &RunLog, scenario: &Scenario, tolerance: f64) -> Option<f64> {
    let d = scenario.dim();
    let pd = scenario.goal_task_positions();
    times(run).into_iter().find_map(|(t, s)| {
        let p = task_positions(s, d);
        let all = (0..scenario.arm_count()).all(|i| {
            let dist: f64 = (0..d)
                .map(|c| (p[i * d + c] - pd[i * d + c]).powi(2))
                .sum::<f64>()
                .sqrt();
            dist <= tolerance
        });
        all.then_some(t)
    })
}

/// Smallest surface distances over the run: (agent–agent, agent–obstacle), metres.
pub fn clearances(run: &RunLog, scenario: &Scenario) -> (f64, f64) {
    let d = scenario.dim();
    let radii = &scenario.spec.agent_radius;
    let (mut aa, mut ao) = (f64::INFINITY, f64::INFINITY);
    for s in run.unique_states() {
        let p = task_positions(s, d);
        let n = scenario.arm_count();
        let dist = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        for i in 0..n {
            let pi = &p[i * d..(i + 1) * d];
            for j in i + 1..n {
                aa = aa.min(dist(pi, &p[j * d..(j + 1) * d]) - radii[i] - radii[j]);
            }
            for o in &scenario.spec.obstacles {
                ao = ao.min(dist(pi, &o.centre) - radii[i] - o.radius);
            }
        }
    }
    (aa, ao)
}

/// What the joint-limit check found.
#[derive(Debug, Clone)]
pub struct JointLimits {
    pub commands: usize,
    pub statuses: usize,
    /// Largest |commanded joint speed| / its limit.
    pub max_speed_ratio: f64,
    /// Smallest distance of a joint position to its nearest limit, rad.
    pub min_position_margin: f64,
    pub violations: Vec<String>,
}

/// Every joint command within the velocity limits and every joint position within the
/// position limits of the robot description.
pub fn joint_limits(run: &RunLog, scenario: &Scenario) -> JointLimits {
    let mut r = JointLimits {
        commands: 0,
        statuses: 0,
        max_speed_ratio: 0.0,
        min_position_margin: f64::INFINITY,
        violations: Vec::new(),
    };
    for arm in scenario.robot.arms() {
        let lim = arm.limits();
        let key = arm.name().to_lowercase();
        for c in run.arm_command.get(&key).into_iter().flatten() {
            r.commands += 1;
            for (j, v) in c.velocity.iter().enumerate() {
                let ratio = v.abs() / lim.velocity_max()[j];
                r.max_speed_ratio = r.max_speed_ratio.max(ratio);
                if ratio > 1.0 + 1e-9 && r.violations.len() < 10 {
                    r.violations.push(format!(
                        "{} command seq {} joint {}: {v} rad/s over {}",
                        arm.name(),
                        c.seq,
                        j + 1,
                        lim.velocity_max()[j]
                    ));
                }
            }
        }
        for s in run.arm_status.get(&key).into_iter().flatten() {
            r.statuses += 1;
            for (j, q) in s.position.iter().enumerate() {
                let margin = (q - lim.position_min()[j]).min(lim.position_max()[j] - q);
                r.min_position_margin = r.min_position_margin.min(margin);
                if margin < -1e-9 && r.violations.len() < 10 {
                    r.violations.push(format!(
                        "{} status seq {} joint {}: {q} rad outside the limits",
                        arm.name(),
                        s.seq,
                        j + 1
                    ));
                }
            }
        }
    }
    r
}

/// The smallest link distance of a run, recomputed from the recorded joint positions.
#[derive(Debug, Clone)]
pub struct LinkDistance {
    /// States checked.
    pub samples: usize,
    /// m: the smallest surface distance (< 0: overlap), to within [`LINK_DISTANCE_TOLERANCE`].
    pub distance: f64,
    /// `arm.link–arm.link`.
    pub pair: String,
    /// The EE_STATE seq where it was.
    pub seq: i64,
}

/// m: how far [`link_distance`]'s value can be above the true one (its finest sample spacing).
pub const LINK_DISTANCE_TOLERANCE: f64 = 1e-4;

/// A capsule in the world: its segment's ends (m) and its radius (m).
type PlacedLink = (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>, f64);

/// Every capsule's world segment (a, b) and radius, per arm, at joint positions `q` (rad),
/// from the robot description's DH rows taken one by one (not the distance code).
fn placed_links(robot: &dualarm_config::Robot, q: &[Vec<f64>]) -> Vec<Vec<PlacedLink>> {
    use dualarm_math::distance::LinkFrame;
    use dualarm_math::kinematics::dh_transform;
    robot
        .arms()
        .iter()
        .zip(q)
        .map(|(arm, q)| {
            let chain = arm.chain();
            let mut frames = Vec::with_capacity(q.len());
            let mut t = *chain.base();
            for (joint, &qj) in chain.joints().iter().zip(q) {
                t *= dh_transform(&joint.row(qj));
                frames.push(t);
            }
            let tool = t * chain.tool();
            arm.links()
                .iter()
                .map(|l| {
                    let f = match l.capsule.frame {
                        LinkFrame::Base => *chain.base(),
                        LinkFrame::Joint(k) => frames[k - 1],
                        LinkFrame::Tool => tool,
                    };
                    let a = f.transform_point(&l.capsule.a.into()).coords;
                    let b = f.transform_point(&l.capsule.b.into()).coords;
                    (a, b, l.capsule.radius)
                })
                .collect()
        })
        .collect()
}

/// Brute-force segment distance: the two segments sampled at `n + 1` points each in the
/// parameter windows `[s0, s1]`, `[t0, t1]`; the smallest sampled distance and its parameters.
fn sampled(
    (p1, q1): (&nalgebra::Vector3<f64>, &nalgebra::Vector3<f64>),
    (p2, q2): (&nalgebra::Vector3<f64>, &nalgebra::Vector3<f64>),
    (s0, s1): (f64, f64),
    (t0, t1): (f64, f64),
    n: usize,
) -> (f64, f64, f64) {
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for i in 0..=n {
        let s = s0 + (s1 - s0) * i as f64 / n as f64;
        let a = p1 + (q1 - p1) * s;
        for j in 0..=n {
            let t = t0 + (t1 - t0) * j as f64 / n as f64;
            let d = (a - (p2 + (q2 - p2) * t)).norm();
            if d < best.0 {
                best = (d, s, t);
            }
        }
    }
    best
}

/// The smallest distance of every link pair of the robot description over every recorded
/// state, by sampling (independent of `dualarm_math::distance`): 40 intervals per segment,
/// then 40 again within ±2 intervals of the best sample, twice (spacing L/40³ ≤ 1e-4 m for a
/// 0.42 m link); the squared distance is convex in the two parameters, so the true minimum lies
/// in the refined window.
pub fn link_distance(run: &RunLog, scenario: &Scenario) -> LinkDistance {
    let robot = &scenario.robot;
    let mut out = LinkDistance {
        samples: 0,
        distance: f64::INFINITY,
        pair: String::new(),
        seq: -1,
    };
    for state in run.unique_states() {
        let q: Vec<Vec<f64>> = state
            .arms
            .iter()
            .map(|a| a.joint_position.clone())
            .collect();
        let placed = placed_links(robot, &q);
        out.samples += 1;
        for &(a, b) in robot.link_pairs() {
            let (pa, qa, ra) = &placed[a.arm][a.link];
            let (pb, qb, rb) = &placed[b.arm][b.link];
            let (mut s_window, mut t_window) = ((0.0, 1.0), (0.0, 1.0));
            let mut best = sampled((pa, qa), (pb, qb), s_window, t_window, 40);
            // The nearest samples are within half a spacing of the true closest points.
            let slack = ((qa - pa).norm() + (qb - pb).norm()) / 80.0;
            if best.0 - ra - rb - slack >= out.distance {
                continue;
            }
            for _ in 0..2 {
                let ds = 2.0 * (s_window.1 - s_window.0) / 40.0;
                let dt = 2.0 * (t_window.1 - t_window.0) / 40.0;
                s_window = ((best.1 - ds).max(0.0), (best.1 + ds).min(1.0));
                t_window = ((best.2 - dt).max(0.0), (best.2 + dt).min(1.0));
                best = sampled((pa, qa), (pb, qb), s_window, t_window, 40);
            }
            let d = best.0 - ra - rb;
            if d < out.distance {
                out.distance = d;
                out.pair = format!("{}–{}", robot.link_name(a), robot.link_name(b));
                out.seq = state.seq;
            }
        }
    }
    out
}

/// What one run showed ([`assert_properties`]).
pub struct Properties {
    pub goal_time: f64,
    pub formation: Formation,
    pub clearances: (f64, f64),
    pub limits: JointLimits,
}

/// Panics unless the recorded run `name` kept every property of a thesis run: every message
/// decodes, the formation error inside its prescribed bound at every state (more than 1,000),
/// the goals reached within the goal tolerance, no collision, the joint limits kept (more than
/// 1,000 commands and statuses). Prints what it found.
pub fn assert_properties(run: &RunLog, name: &str) -> Properties {
    assert_eq!(
        run.decode_errors, 0,
        "{name}: every recorded message decodes"
    );
    let scenario = run.scenario().expect("scenario from LAUNCH_CONFIG");

    let formation = formation(run, &scenario);
    assert!(
        formation.samples > 1000,
        "{name}: {} states",
        formation.samples
    );
    assert!(
        formation.violation.is_none(),
        "{name}: formation error left its prescribed bound: {}",
        formation.violation.as_deref().unwrap_or("")
    );

    let tolerance = scenario.spec.planner.options.goal_tolerance;
    let goal_time = goal_time(run, &scenario, tolerance).unwrap_or_else(|| {
        panic!("{name}: the end-effectors never came within {tolerance} m of their goals")
    });

    let clearances = clearances(run, &scenario);
    assert!(
        clearances.0 > 0.0 && clearances.1 > 0.0,
        "{name}: collision: clearances {clearances:?}"
    );

    let limits = joint_limits(run, &scenario);
    assert!(
        limits.commands > 1000 && limits.statuses > 1000,
        "{name}: {} commands, {} statuses",
        limits.commands,
        limits.statuses
    );
    assert!(
        limits.violations.is_empty(),
        "{name}: joint limits violated: {:#?}",
        limits.violations
    );

    eprintln!(
        "{name}: goals within {tolerance} m at t = {goal_time:.3} s; formation min margin {:.4} at t = {:.3} s, \
         below 1 mm from {:?} s; clearances agent-agent {:.4} m, agent-obstacle {:.4} m; \
         joint speed up to {:.0} % of its limit; closest joint to a limit {:.2} deg",
        formation.min_margin,
        formation.min_margin_at.0,
        formation.below_1mm_from,
        clearances.0,
        clearances.1,
        100.0 * limits.max_speed_ratio,
        limits.min_position_margin.to_degrees(),
    );
    Properties {
        goal_time,
        formation,
        clearances,
        limits,
    }
}
