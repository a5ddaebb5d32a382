//! Task-space simulation of thesis-sim (nfppc.md "Reference numbers", scenarios.md thesis-sim).

mod nfppc_support;

use dualarm_math::nfppc::*;
use nfppc_support::*;

/// RK4 at 0.2 ms (5 kHz, the scenario's rate) for 10 s: the formation error stays inside its
/// bounds at every step, drops below 1 mm before 2 s, both agents reach their goals within 1 cm
/// before 10 s, and nothing collides (agent 2 passes the obstacle at about 1 cm).
#[test]
fn thesis_sim_task_space() {
    let mut planner = Planner::new(thesis_problem(), thesis_params()).unwrap();
    let cfg = SimConfig::new(2e-4, 10.0);
    let mut records = 0usize;
    let mut obstacle_pass_t = 0.0;
    let mut obstacle_min = f64::INFINITY;
    let mut last_t = -1.0;
    let summary = simulate(&mut planner, &THESIS_START, &cfg, |r| {
        records += 1;
        assert!(r.t > last_t, "records in time order");
        last_t = r.t;
        assert!(r.eval.u.iter().all(|u| u.is_finite()));
        // Edge 2 is agent 2 (index 1) – obstacle.
        if r.eval.clearance[2] < obstacle_min {
            obstacle_min = r.eval.clearance[2];
            obstacle_pass_t = r.t;
        }
    })
    .unwrap();

    println!("thesis-sim, task space, RK4 dt = {} s:", cfg.dt);
    println!("  steps                     {}", summary.steps);
    println!("  time to goals (1 cm)      {:?} s", summary.time_to_goals);
    println!(
        "  time to max|e| < 1 mm     {:?} s",
        summary.formation_settle_time
    );
    println!(
        "  min margin                {:.6} (normalised), {:.6e} m",
        summary.min_margin, summary.min_margin_m
    );
    println!(
        "  min clearance agent-agent {:?} m",
        summary.min_clearance_agent_agent
    );
    println!(
        "  min clearance agent-obst. {:?} m (agent 2 at t = {obstacle_pass_t:.4} s)",
        summary.min_clearance_agent_obstacle
    );
    println!("  min clearance per edge    {:?} m", summary.min_clearance);
    println!("  peak |u|                  {:.4} m/s", summary.peak_speed);
    println!(
        "  start navigation speed    {:.4} m/s",
        summary.start_nav_speed
    );
    println!("  final p                   {:?}", summary.final_p);

    assert_eq!(summary.stopped, None, "no guard met");
    assert_eq!(summary.steps, 50_000);
    assert_eq!(
        records, 50_001,
        "one record per accepted state, the start included"
    );
    assert!(summary.inside_bounds);
    assert!(summary.min_margin > 0.0 && summary.min_margin_m > 0.0);
    let settle = summary
        .formation_settle_time
        .expect("formation settles below 1 mm");
    assert!(settle < 2.0, "max|e| < 1 mm from {settle} s");
    let goal = summary.time_to_goals.expect("goals reached");
    assert!(goal < 10.0, "goals within 1 cm at {goal} s");
    let aa = summary.min_clearance_agent_agent.unwrap();
    let ao = summary.min_clearance_agent_obstacle.unwrap();
    assert!(aa > 0.0 && ao > 0.0, "no collision");
    // "passes the obstacle with about 1 cm of clearance" — agent 2's edge is the closest.
    assert!((0.003..0.03).contains(&ao), "obstacle clearance {ao} m");
    assert_eq!(summary.min_clearance[2], ao);
    assert!(!summary.negligible_start_speed);
}
