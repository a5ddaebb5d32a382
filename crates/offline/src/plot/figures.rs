//! The figures of a run, as data ([`Figure`]): what each shows and where its numbers come from.
//!
//! - `paths`: end-effector paths in the task plane (thesis figs. 4.2, 5.10): obstacles as
//!   discs at their radius, the workspace boundary, starts (dots, with the agent's radius) and
//!   goals (crosses); the closest approach to an obstacle is marked. Left the whole workspace,
//!   right a zoom on the paths; equal scales.
//! - `formation`: every formation-error component e_m(t) inside its prescribed bound
//!   (figs. 4.3, 5.11): the effective bounds lower_m·ρ_m(t) and upper_m·ρ_m(t), with ρ(t)
//!   recomputed from the scenario (not taken from the planner's status) and the branches from
//!   e0 of the run's first state (docs/nfppc.md#margins: (−Mρ, ρ) for s = +1, (−ρ, Mρ) for s = −1,
//!   intersected with the reverse component's). Where a component's own branch bound is wider
//!   than the effective one it is drawn dashed.
//! - `joints`: commanded joint velocities and measured joint positions of every actuated
//!   joint with the robot description's limits (fig. 5.12); braked joints are left out.
//! - `planner`: φ, the clearances of every edge, and the guard flags as bars over time.
//! - `timing`: the EE_STATE period (receive times in the log) and the latencies from the
//!   `host_utime` stamps (one host's monotonic clock): arm status → arm command end to end,
//!   and per stage (kinematics, planner, joint-resolution). Stamps from different hosts are
//!   not comparable and are left out.

use std::collections::BTreeMap;

use anyhow::Context as _;
use dualarm_planner::names;
use lcmtypes::dualarm::PlannerStatus;
use plotters::prelude::SeriesLabelPosition;
use plotters::style::RGBColor;

use super::chart::{
    BOUND, DARK, Extent, Figure, GREY, Line, MarkerKind, PALETTE, Panel, Shape, circle,
};
use super::data::RunData;
use crate::recorded::seconds;

/// Every figure of the run, in a fixed order.
pub fn all(d: &RunData) -> anyhow::Result<Vec<Figure>> {
    let mut out = vec![paths(d)];
    if let Some(f) = formation(d)? {
        out.push(f);
    }
    out.push(joints(d));
    if let Some(f) = planner(d)? {
        out.push(f);
    }
    if let Some(f) = links(d) {
        out.push(f);
    }
    out.push(timing(d));
    Ok(out)
}

fn agent_label(d: &RunData, i: usize) -> String {
    match d.scenario.robot.arms().get(i) {
        Some(a) => format!("agent {} ({})", i + 1, a.name()),
        None => format!("agent {}", i + 1),
    }
}

/// Task coordinates (x, y) of agent `i` in a state.
fn xy(p: &[f64; 3]) -> (f64, f64) {
    (p[0], p[1])
}

pub fn paths(d: &RunData) -> Figure {
    let spec = &d.scenario.spec;
    let dim = d.scenario.dim();
    let n = d.scenario.arm_count();
    let goals = d.scenario.goal_task_positions();
    let radii = &spec.agent_radius;
    let mut shapes = Vec::new();
    for (k, o) in spec.obstacles.iter().enumerate() {
        shapes.push(Shape::Polygon {
            label: (k == 0).then(|| format!("obstacle (r = {} m)", o.radius)),
            points: circle((o.centre[0], o.centre[1]), o.radius, 120),
            color: GREY,
            opacity: 0.35,
        });
    }
    let mut lines = Vec::new();
    let ws = &spec.workspace;
    lines.push(
        Line::new(
            format!("workspace boundary (r = {} m)", ws.radius),
            DARK,
            circle((ws.centre[0], ws.centre[1]), ws.radius, 360),
        )
        .dashed()
        .width(1),
    );
    // Closest approach of any agent to any obstacle (surface to surface).
    let mut closest: Option<(f64, usize, (f64, f64))> = None;
    for i in 0..n {
        let color = PALETTE[i % PALETTE.len()];
        let path: Vec<(f64, f64)> = d
            .states
            .iter()
            .filter_map(|s| s.positions.get(i).map(xy))
            .collect();
        for s in &d.states {
            let Some(p) = s.positions.get(i) else {
                continue;
            };
            for o in &spec.obstacles {
                let dist = ((p[0] - o.centre[0]).powi(2) + (p[1] - o.centre[1]).powi(2)).sqrt()
                    - o.radius
                    - radii.get(i).copied().unwrap_or(0.0);
                if closest.is_none_or(|c| dist < c.0) {
                    closest = Some((dist, i, xy(p)));
                }
            }
        }
        if let Some(&start) = path.first() {
            let r = radii.get(i).copied().unwrap_or(0.0);
            lines.push(
                Line::new("", color, circle(start, r, 90))
                    .unlabelled()
                    .width(1),
            );
            shapes.push(Shape::Marker {
                label: (i == 0).then(|| "start".to_string()),
                kind: MarkerKind::Circle,
                at: start,
                color: DARK,
                size: 5,
            });
        }
        let goal = (goals[i * dim], goals[i * dim + 1]);
        let r = radii.get(i).copied().unwrap_or(0.0);
        lines.push(
            Line::new("", color, circle(goal, r, 90))
                .unlabelled()
                .width(1)
                .dashed(),
        );
        shapes.push(Shape::Marker {
            label: (i == 0).then(|| "goal".to_string()),
            kind: MarkerKind::Cross,
            at: goal,
            color: DARK,
            size: 7,
        });
        lines.push(Line::new(agent_label(d, i), color, path).width(2));
    }
    if let Some((dist, i, at)) = closest {
        shapes.push(Shape::Marker {
            label: Some(format!(
                "closest approach: {:.1} mm (agent {})",
                dist * 1000.0,
                i + 1
            )),
            kind: MarkerKind::Triangle,
            at,
            color: BOUND,
            size: 6,
        });
    }
    let axes = if dim == 3 {
        " (projection of x, y, z)"
    } else {
        ""
    };
    let mut whole = Panel::new("the whole workspace", "x (m)", "y (m)");
    whole.shapes = shapes.clone();
    whole.lines = lines.clone();
    whole.fit(0.04);
    whole.equal_aspect = true;
    // The corner outside the workspace circle has room for it.
    whole.legend = Some(SeriesLabelPosition::UpperLeft);
    // The zoom: paths, obstacles near them and the goals, without the boundary.
    let mut zoom = Panel::new("the paths", "x (m)", "y (m)");
    let mut ext_x = Extent::default();
    let mut ext_y = Extent::default();
    for l in lines.iter().skip(1) {
        for &(x, y) in &l.points {
            ext_x.add(x);
            ext_y.add(y);
        }
    }
    for o in &spec.obstacles {
        ext_x.add(o.centre[0] - o.radius);
        ext_x.add(o.centre[0] + o.radius);
        ext_y.add(o.centre[1] - o.radius);
        ext_y.add(o.centre[1] + o.radius);
    }
    zoom.x_range = ext_x.range(0.08);
    zoom.y_range = ext_y.range(0.08);
    zoom.shapes = shapes;
    zoom.lines = lines;
    zoom.equal_aspect = true;
    zoom.legend = None;
    Figure {
        name: "paths".into(),
        title: format!(
            "{}: end-effector paths in the task plane{axes}",
            d.config.launch_name
        ),
        size: (1500, 760),
        rows: vec![vec![whole, zoom]],
    }
}

/// The planner statuses of the run with the most of them (a reset starts a new run).
fn main_run(d: &RunData) -> Vec<&PlannerStatus> {
    let mut by_run: BTreeMap<i32, Vec<&PlannerStatus>> = BTreeMap::new();
    for p in &d.planner {
        by_run.entry(p.run).or_default().push(p);
    }
    by_run
        .into_values()
        .max_by_key(|v| v.len())
        .unwrap_or_default()
}

fn run_note(d: &RunData, statuses: &[&PlannerStatus]) -> String {
    let runs: std::collections::BTreeSet<i32> = d.planner.iter().map(|p| p.run).collect();
    match (runs.len(), statuses.first()) {
        (n, Some(s)) if n > 1 => format!(" (run {} of {n})", s.run),
        _ => String::new(),
    }
}

/// A (t, value) series.
pub type Series = Vec<(f64, f64)>;

/// The formation figure's bound curves of one component: (effective lower, effective upper,
/// own branch bounds when wider), as (t, m) series.
pub struct Bounds {
    pub lower: Series,
    pub upper: Series,
    /// (lower, upper) of the component's own branch, when wider than the effective bound.
    pub own: Option<(Series, Series)>,
    /// ρ_m(t) at the same times.
    pub rho: Vec<f64>,
    /// The effective bounds on e/ρ.
    pub normalised: (f64, f64),
}

/// Bounds of every component at the statuses' times, from the scenario and the run's e0.
pub fn bounds(d: &RunData, statuses: &[&PlannerStatus]) -> anyhow::Result<Option<Vec<Bounds>>> {
    let Some(first) = statuses.first() else {
        return Ok(None);
    };
    let Some(state) = d.state(first.seq) else {
        return Ok(None);
    };
    let dim = d.scenario.dim();
    let p0: Vec<f64> = state
        .positions
        .iter()
        .flat_map(|p| p[..dim].to_vec())
        .collect();
    let mut planner = d
        .scenario
        .planner()
        .context("the recorded scenario's planner")?;
    planner.start_run(&p0).context("the run's first state")?;
    let perf = planner.params().performance.clone();
    let m = perf.overshoot_m;
    let (lower, upper) = planner.effective_bounds();
    let mut out = Vec::new();
    for k in 0..planner.num_components() {
        let rho0 = planner.rho0()[k];
        let s = planner.branch()[k];
        let (own_lo, own_hi) = if s > 0.0 { (-m, 1.0) } else { (-1.0, m) };
        let curve = |factor: f64| -> Vec<(f64, f64)> {
            statuses
                .iter()
                .map(|st| (st.t, factor * perf.rho(rho0, st.t).0))
                .collect()
        };
        let wider = own_lo < lower[k] - 1e-12 || own_hi > upper[k] + 1e-12;
        out.push(Bounds {
            lower: curve(lower[k]),
            upper: curve(upper[k]),
            own: wider.then(|| (curve(own_lo), curve(own_hi))),
            rho: curve(1.0).into_iter().map(|(_, r)| r).collect(),
            normalised: (lower[k], upper[k]),
        });
    }
    Ok(Some(out))
}

pub fn formation(d: &RunData) -> anyhow::Result<Option<Figure>> {
    let statuses = main_run(d);
    let Some(bounds) = bounds(d, &statuses)? else {
        return Ok(None);
    };
    let planner = d
        .scenario
        .planner()
        .context("the recorded scenario's planner")?;
    let component_names = names::component_names(&planner);
    let cols = if bounds.len() >= 2 { 2 } else { 1 };
    let mut rows: Vec<Vec<Panel>> = Vec::new();
    let mut normalised = Panel::new(
        "normalised error e/ρ(t) of every component, inside (lower, upper)",
        "t (s)",
        "e / ρ",
    );
    let mut bound_values: Vec<f64> = Vec::new();
    for (k, b) in bounds.into_iter().enumerate() {
        let name = component_names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("e{k}"));
        let mut p = Panel::new(name.clone(), "t (s)", &format!("{name} (m)"));
        let e: Vec<(f64, f64)> = statuses
            .iter()
            .filter_map(|s| s.e.get(k).map(|&v| (s.t, v)))
            .collect();
        let e_hat: Vec<(f64, f64)> = e
            .iter()
            .zip(&b.rho)
            .map(|(&(t, v), &rho)| (t, v / rho))
            .collect();
        let (lo, hi) = b.normalised;
        normalised.lines.push(
            Line::new(
                format!("{name} in ({}, {})", format_bound(lo), format_bound(hi)),
                PALETTE[k % PALETTE.len()],
                e_hat,
            )
            .width(1),
        );
        bound_values.extend([lo, hi]);
        p.lines.push(Line::new("prescribed bounds", BOUND, b.upper));
        p.lines.push(Line::new("", BOUND, b.lower).unlabelled());
        if let Some((lo, hi)) = b.own {
            p.lines
                .push(Line::new("own branch bound", GREY, hi).dashed().width(1));
            p.lines
                .push(Line::new("", GREY, lo).dashed().width(1).unlabelled());
        }
        p.lines.push(Line::new(name, PALETTE[0], e));
        p.fit(0.05);
        if k % cols == 0 {
            rows.push(Vec::new());
        }
        if let Some(row) = rows.last_mut() {
            row.push(p);
        }
    }
    let t_end = statuses.last().map_or(1.0, |s| s.t);
    for (k, v) in distinct(bound_values).into_iter().enumerate() {
        let line = Line::new("bounds", BOUND, vec![(0.0, v), (t_end, v)])
            .dashed()
            .width(1);
        normalised
            .lines
            .push(if k == 0 { line } else { line.unlabelled() });
    }
    normalised.fit(0.05);
    rows.push(vec![normalised]);
    let perf = &d.scenario.spec.planner.performance;
    Ok(Some(Figure {
        name: "formation".into(),
        title: format!(
            "{}: formation error inside its prescribed bounds (M = {}, ρ∞ = {} m, l = {} 1/s){}",
            d.config.launch_name,
            perf.overshoot_m,
            perf.rho_inf,
            perf.decay_l,
            run_note(d, &statuses)
        ),
        size: (1400, 360 * rows.len() as u32 + 60),
        rows,
    }))
}

/// A normalised bound: −0.2, 1.
fn format_bound(v: f64) -> String {
    super::chart::format_tick(v)
}

/// Distinct values, for limit lines shared by several joints.
fn distinct(values: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for v in values {
        if !out
            .iter()
            .any(|o| (o - v).abs() <= 1e-12 * v.abs().max(1.0))
        {
            out.push(v);
        }
    }
    out
}

pub fn joints(d: &RunData) -> Figure {
    let t0 = d
        .arms
        .iter()
        .filter_map(|a| a.statuses.first().map(|s| s.0))
        .min()
        .unwrap_or(d.states[0].utime);
    let t_end = d
        .arms
        .iter()
        .filter_map(|a| a.statuses.last().map(|s| seconds(s.0 - t0)))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let mut velocity_row = Vec::new();
    let mut position_row = Vec::new();
    for (i, arm) in d.arms.iter().enumerate() {
        let Some(robot_arm) = d.scenario.robot.arms().get(i) else {
            continue;
        };
        let lim = robot_arm.limits();
        let actuated: Vec<usize> = (0..robot_arm.joint_count())
            .filter(|&j| {
                d.scenario
                    .actuated
                    .get(i)
                    .and_then(|a| a.get(j))
                    .copied()
                    .unwrap_or(true)
            })
            .collect();
        let braked = robot_arm.joint_count() - actuated.len();
        let note = if braked > 0 {
            format!(", {braked} braked joints left out")
        } else {
            String::new()
        };
        let mut vel = Panel::new(
            format!("{}: commanded joint velocities{note}", arm.name),
            "t (s)",
            "joint velocity (rad/s)",
        );
        let mut pos = Panel::new(
            format!("{}: joint positions{note}", arm.name),
            "t (s)",
            "joint position (rad)",
        );
        for (c, &j) in actuated.iter().enumerate() {
            let color = PALETTE[c % PALETTE.len()];
            let v: Vec<(f64, f64)> = arm
                .commands
                .iter()
                .filter_map(|cmd| cmd.4.get(j).map(|&x| (seconds(cmd.0 - t0), x)))
                .collect();
            let q: Vec<(f64, f64)> = arm
                .statuses
                .iter()
                .filter_map(|s| s.3.get(j).map(|&x| (seconds(s.0 - t0), x)))
                .collect();
            vel.lines
                .push(Line::new(format!("joint {}", j + 1), color, v));
            pos.lines
                .push(Line::new(format!("joint {}", j + 1), color, q));
        }
        let limit_line = |value: f64, label: bool| {
            let l = Line::new("limit", BOUND, vec![(0.0, value), (t_end, value)])
                .dashed()
                .width(1);
            if label { l } else { l.unlabelled() }
        };
        let vmax = distinct(actuated.iter().map(|&j| lim.velocity_max()[j]));
        for (k, v) in vmax.iter().enumerate() {
            vel.lines.push(limit_line(*v, k == 0));
            vel.lines.push(limit_line(-*v, false));
        }
        let qs = distinct(
            actuated
                .iter()
                .flat_map(|&j| [lim.position_min()[j], lim.position_max()[j]]),
        );
        for (k, q) in qs.iter().enumerate() {
            pos.lines.push(limit_line(*q, k == 0));
        }
        vel.fit(0.04);
        pos.fit(0.04);
        vel.x_range = (0.0, t_end);
        pos.x_range = (0.0, t_end);
        if i > 0 {
            vel.legend = None;
            pos.legend = None;
        }
        velocity_row.push(vel);
        position_row.push(pos);
    }
    Figure {
        name: "joints".into(),
        title: format!(
            "{}: joint velocities and positions with the robot's limits ({})",
            d.config.launch_name,
            d.scenario.robot.name()
        ),
        size: (1500, 900),
        rows: vec![velocity_row, position_row],
    }
}

/// Flag colours: red for a broken guarantee or a non-finite law, amber for input and speed
/// warnings, green for the goal, blue for a hold.
fn flag_color(bit: i32) -> RGBColor {
    match bit {
        PlannerStatus::FLAG_GOAL_REACHED => PALETTE[2],
        PlannerStatus::FLAG_HELD => PALETTE[0],
        PlannerStatus::FLAG_BAD_INPUT | PlannerStatus::FLAG_NEGLIGIBLE_SPEED => PALETTE[3],
        _ => BOUND,
    }
}

pub fn planner(d: &RunData) -> anyhow::Result<Option<Figure>> {
    let statuses = main_run(d);
    if statuses.is_empty() {
        return Ok(None);
    }
    let planner = d
        .scenario
        .planner()
        .context("the recorded scenario's planner")?;
    // A little past the last status, so a flag set only at the end shows.
    let t_end = statuses.last().map_or(1.0, |s| s.t).max(1e-3) * 1.01;
    let mut phi = Panel::new("navigation function φ", "t (s)", "φ");
    phi.lines.push(Line::new(
        "φ",
        PALETTE[0],
        statuses.iter().map(|s| (s.t, s.phi)).collect(),
    ));
    phi.fit(0.05);
    phi.x_range = (0.0, t_end);

    let mut clear = Panel::new("clearances (surface to surface)", "t (s)", "clearance (m)");
    for (k, name) in names::edge_names(&planner).iter().enumerate() {
        clear.lines.push(Line::new(
            name.clone(),
            PALETTE[(k + 1) % PALETTE.len()],
            statuses
                .iter()
                .filter_map(|s| s.clearance.get(k).map(|&c| (s.t, c)))
                .collect(),
        ));
    }
    clear.lines.push(
        Line::new("contact", BOUND, vec![(0.0, 0.0), (t_end, 0.0)])
            .dashed()
            .width(1),
    );
    clear.fit(0.05);
    clear.x_range = (0.0, t_end);

    let mut flags = Panel::new("guard flags (bars where set)", "t (s)", "");
    let categories: Vec<String> = names::FLAG_NAMES
        .iter()
        .map(|(_, n)| n.to_string())
        .collect();
    let period = d.scenario.period;
    for (row, (bit, _)) in names::FLAG_NAMES.iter().enumerate() {
        let mut start: Option<f64> = None;
        let y = row as f64;
        for (i, s) in statuses.iter().enumerate() {
            let set = s.flags & bit != 0;
            let next_t = statuses.get(i + 1).map_or(s.t + period, |n| n.t);
            match (set, start) {
                (true, None) => start = Some(s.t),
                (false, Some(t0)) => {
                    flags.shapes.push(Shape::Rect {
                        from: (t0, y - 0.35),
                        to: (s.t, y + 0.35),
                        color: flag_color(*bit),
                    });
                    start = None;
                }
                _ => {}
            }
            if i + 1 == statuses.len()
                && let Some(t0) = start
            {
                // Wide enough to be seen even when set only in the last status.
                let t1 = next_t.max(t0 + t_end * 0.004);
                flags.shapes.push(Shape::Rect {
                    from: (t0, y - 0.35),
                    to: (t1, y + 0.35),
                    color: flag_color(*bit),
                });
            }
        }
    }
    flags.y_label_area = 170;
    phi.y_label_area = 170;
    clear.y_label_area = 170;
    flags.y_categories = Some(categories.clone());
    flags.x_range = (0.0, t_end);
    flags.y_range = (-0.6, categories.len() as f64 - 0.4);
    flags.legend = None;
    Ok(Some(Figure {
        name: "planner".into(),
        title: format!(
            "{}: the planner over time{}",
            d.config.launch_name,
            run_note(d, &statuses)
        ),
        size: (1400, 1100),
        rows: vec![vec![phi], vec![clear], vec![flags]],
    }))
}

/// `links`: the smallest link distance over time (RESOLUTION_STATUS `min_distance`, every
/// checked capsule pair of the robot description) with the safety distance d_s, the influence
/// distance d_i and contact; the steps with a clearance constraint active as bars. `None`
/// when the run reported no link distance.
pub fn links(d: &RunData) -> Option<Figure> {
    let t0 = d.links.first()?.0;
    let t = |utime: i64| (utime - t0) as f64 * 1e-6;
    let t_end = t(d.links.last()?.0).max(1e-3) * 1.01;
    let mut p = Panel::new("smallest link distance", "t (s)", "distance (m)");
    p.lines.push(Line::new(
        "smallest link distance",
        PALETTE[0],
        d.links.iter().map(|&(u, dist, _)| (t(u), dist)).collect(),
    ));
    if let Some((safety, influence)) = d.clearance {
        p.lines.push(
            Line::new(
                format!("d_s = {safety} m"),
                BOUND,
                vec![(0.0, safety), (t_end, safety)],
            )
            .dashed()
            .width(1),
        );
        p.lines.push(
            Line::new(
                format!("d_i = {influence} m"),
                GREY,
                vec![(0.0, influence), (t_end, influence)],
            )
            .dashed()
            .width(1),
        );
    }
    p.lines.push(
        Line::new("contact", DARK, vec![(0.0, 0.0), (t_end, 0.0)])
            .dashed()
            .width(1),
    );
    p.fit(0.05);
    p.x_range = (0.0, t_end);
    let active = lcmtypes::dualarm::ResolutionStatus::FLAG_CLEARANCE_ACTIVE;
    let (lo, hi) = p.y_range;
    let bar = (lo, lo + (hi - lo) * 0.03);
    let mut start: Option<f64> = None;
    for (i, &(u, _, flags)) in d.links.iter().enumerate() {
        let set = flags & active != 0;
        let last = i + 1 == d.links.len();
        match (set, start) {
            (true, None) => start = Some(t(u)),
            (false, Some(from)) => {
                p.shapes.push(Shape::Rect {
                    from: (from, bar.0),
                    to: (t(u), bar.1),
                    color: PALETTE[2],
                });
                start = None;
            }
            _ => {}
        }
        if last && let Some(from) = start {
            p.shapes.push(Shape::Rect {
                from: (from, bar.0),
                to: (t(u).max(from + t_end * 0.004), bar.1),
                color: PALETTE[2],
            });
        }
    }
    p.y_label_area = 120;
    Some(Figure {
        name: "links".into(),
        title: format!(
            "{}: link clearance (bars: a constraint active)",
            d.config.launch_name
        ),
        size: (1400, 600),
        rows: vec![vec![p]],
    })
}

/// Median, 99th percentile and largest value.
fn stats(values: &[f64]) -> Option<(f64, f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Some((at(0.5), at(0.99), v[v.len() - 1]))
}

/// µs with a unit that reads well.
fn duration_text(us: f64) -> String {
    if us >= 1e6 {
        format!("{:.2} s", us * 1e-6)
    } else if us >= 1e3 {
        format!("{:.2} ms", us * 1e-3)
    } else {
        format!("{us:.0} µs")
    }
}

/// Counts of log10(value) in `n` equal bins over [lo, hi) (log10 of µs): a latency or a
/// period spans decades on a loaded machine, and log bins show the peak and the tail at once.
fn log_bins(values: &[f64], (lo, hi): (f64, f64), n: usize) -> Vec<f64> {
    let mut counts = vec![0.0; n];
    for &v in values {
        let x = v.max(1.0).log10();
        let k = ((x - lo) / (hi - lo) * n as f64).floor();
        let k = if k.is_nan() || k < 0.0 {
            0
        } else {
            (k as usize).min(n - 1)
        };
        counts[k] += 1.0;
    }
    counts
}

/// The log10 range of a sample (µs, at least 1 µs), a little wider than its extremes.
fn log_range(values: &[f64]) -> (f64, f64) {
    let mut e = Extent::default();
    for &v in values {
        e.add(v.max(1.0).log10());
    }
    if e.lo > e.hi {
        return (0.0, 1.0);
    }
    (e.lo - 0.05, (e.hi + 0.05).max(e.lo + 0.5))
}

/// Tick label of a log10(µs) axis position, two significant digits (320 µs, 32 ms).
fn log_duration_tick(v: f64) -> String {
    let us = 10f64.powf(v);
    let (value, unit) = if us >= 1e6 {
        (us * 1e-6, "s")
    } else if us >= 1e3 {
        (us * 1e-3, "ms")
    } else {
        (us, "µs")
    };
    let digits = if value >= 10.0 { 0 } else { 1 };
    let magnitude = 10f64.powi(value.log10().floor() as i32 - 1);
    let rounded = (value / magnitude).round() * magnitude;
    format!("{rounded:.digits$} {unit}")
}

/// A histogram panel of one sample (µs) on a log time axis.
fn histogram_panel(caption: &str, values: &[f64], color: RGBColor) -> Panel {
    let mut p = Panel::new(
        match stats(values) {
            Some((med, p99, max)) => format!(
                "{caption}: median {}, p99 {}, max {} (n = {})",
                duration_text(med),
                duration_text(p99),
                duration_text(max),
                values.len()
            ),
            None => format!("{caption}: no samples"),
        },
        &format!("{caption} (log scale)"),
        "count",
    );
    p.x_format = Some(log_duration_tick);
    p.legend = None;
    if values.is_empty() {
        return p;
    }
    let range = log_range(values);
    let n = 60;
    let counts = log_bins(values, range, n);
    let w = (range.1 - range.0) / n as f64;
    for (k, c) in counts.iter().enumerate() {
        if *c > 0.0 {
            p.shapes.push(Shape::Rect {
                from: (range.0 + k as f64 * w, 0.0),
                to: (range.0 + (k as f64 + 0.9) * w, *c),
                color,
            });
        }
    }
    let top = counts.iter().copied().fold(0.0, f64::max);
    p.x_range = range;
    p.y_range = (0.0, top * 1.08 + 1.0);
    p
}

/// Latencies (µs) by stage, from the host_utime stamps; only plausible ones (one host's
/// monotonic clock: ≥ 0 and under 10 s).
pub struct Latencies {
    pub end_to_end: Vec<f64>,
    pub kinematics: Vec<f64>,
    pub planner: Vec<f64>,
    pub resolution: Vec<f64>,
}

pub fn latencies(d: &RunData) -> Latencies {
    let ok = |v: i64| (0..10_000_000).contains(&v).then_some(v as f64);
    let status_host: Vec<BTreeMap<i64, i64>> = d
        .arms
        .iter()
        .map(|a| {
            let mut m = BTreeMap::new();
            for s in &a.statuses {
                m.entry(s.1).or_insert(s.2);
            }
            m
        })
        .collect();
    let mut l = Latencies {
        end_to_end: Vec::new(),
        kinematics: Vec::new(),
        planner: Vec::new(),
        resolution: Vec::new(),
    };
    for s in &d.states {
        let newest_status = s
            .arm_seqs
            .iter()
            .enumerate()
            .filter_map(|(i, seq)| status_host.get(i)?.get(seq).copied())
            .max();
        if let Some(h) = newest_status
            && let Some(v) = ok(s.host_utime - h)
        {
            l.kinematics.push(v);
        }
        if let Some(&c) = d.ee_command_host.get(&s.seq)
            && let Some(v) = ok(c - s.host_utime)
        {
            l.planner.push(v);
        }
    }
    for (i, a) in d.arms.iter().enumerate() {
        for c in &a.commands {
            if i == 0
                && let Some(&e) = d.ee_command_host.get(&c.1)
                && let Some(v) = ok(c.3 - e)
            {
                l.resolution.push(v);
            }
            if let Some(&h) = status_host.get(i).and_then(|m| m.get(&c.2))
                && let Some(v) = ok(c.3 - h)
            {
                l.end_to_end.push(v);
            }
        }
    }
    l
}

/// Step outline of a log-binned histogram (for overlaying several).
fn outline(values: &[f64], range: (f64, f64), n: usize) -> Vec<(f64, f64)> {
    let counts = log_bins(values, range, n);
    let w = (range.1 - range.0) / n as f64;
    let mut pts = vec![(range.0, 0.0)];
    for (k, c) in counts.iter().enumerate() {
        pts.push((range.0 + k as f64 * w, *c));
        pts.push((range.0 + (k + 1) as f64 * w, *c));
    }
    pts.push((range.1, 0.0));
    pts
}

pub fn timing(d: &RunData) -> Figure {
    let periods: Vec<f64> = d
        .state_receipts
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64)
        .filter(|v| *v >= 0.0)
        .collect();
    let l = latencies(d);
    let period = histogram_panel("EE_STATE period", &periods, PALETTE[0]);
    let total = histogram_panel(
        "latency arm status → arm command",
        &l.end_to_end,
        PALETTE[1],
    );
    let stages: [(&str, &Vec<f64>, RGBColor); 3] = [
        (
            "kinematics: arm status → EE_STATE",
            &l.kinematics,
            PALETTE[2],
        ),
        (
            "planner: EE_STATE → EE_VELOCITY_COMMAND",
            &l.planner,
            PALETTE[3],
        ),
        (
            "joint-resolution: EE_VELOCITY_COMMAND → arm command",
            &l.resolution,
            PALETTE[4],
        ),
    ];
    let all: Vec<f64> = stages.iter().flat_map(|s| s.1.iter().copied()).collect();
    let mut per_stage = Panel::new(
        "latency per stage (host_utime stamps, one host's monotonic clock)",
        "latency (log scale)",
        "count",
    );
    per_stage.x_format = Some(log_duration_tick);
    if !all.is_empty() {
        let range = log_range(&all);
        for (name, values, color) in stages {
            if values.is_empty() {
                continue;
            }
            let label = match stats(values) {
                Some((med, p99, _)) => format!(
                    "{name}: median {}, p99 {}",
                    duration_text(med),
                    duration_text(p99)
                ),
                None => name.to_string(),
            };
            per_stage
                .lines
                .push(Line::new(label, color, outline(values, range, 80)));
        }
        per_stage.fit(0.03);
        per_stage.x_range = range;
        per_stage.y_range.0 = 0.0;
    }
    let mode = match d.mode() {
        module_kit::RunMode::Lockstep => "lockstep: as fast as the pipeline goes",
        module_kit::RunMode::Realtime => "real time",
    };
    Figure {
        name: "timing".into(),
        title: format!("{}: loop timing ({mode})", d.config.launch_name),
        size: (1500, 900),
        rows: vec![vec![period, total], vec![per_stage]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_bins_count_everything_once() {
        // 1 µs .. 1 s in six decades, one bin per decade.
        let v = [0.0, 1.0, 5.0, 10.0, 999.0, 1e6, 5e7];
        let c = log_bins(&v, (0.0, 6.0), 6);
        assert_eq!(c.iter().sum::<f64>(), v.len() as f64);
        assert_eq!(c[0], 3.0, "below 1 µs counts as 1 µs");
        assert_eq!(c[1], 1.0);
        assert_eq!(c[2], 1.0);
        assert_eq!(c[5], 2.0, "the last bin takes the overflow");
    }

    #[test]
    fn stats_are_order_statistics() {
        let v: Vec<f64> = (1..=101).map(f64::from).collect();
        assert_eq!(stats(&v), Some((51.0, 100.0, 101.0)));
        assert_eq!(stats(&[]), None);
    }

    #[test]
    fn log_ticks_have_two_significant_digits() {
        assert_eq!(log_duration_tick(2.5), "320 µs");
        assert_eq!(log_duration_tick(4.5), "32 ms");
        assert_eq!(log_duration_tick(5.0), "100 ms");
        assert_eq!(log_duration_tick(0.5), "3.2 µs");
        assert_eq!(log_duration_tick(6.0), "1.0 s");
    }

    #[test]
    fn durations_read_in_their_unit() {
        assert_eq!(duration_text(250.0), "250 µs");
        assert_eq!(duration_text(10_000.0), "10.00 ms");
        assert_eq!(duration_text(2.5e6), "2.50 s");
    }
}
