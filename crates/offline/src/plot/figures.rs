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
    BOUND, DARK, Extent, Figure, GREY, HOLD, HOLD_OPACITY, Line, MarkerKind, PALETTE, Panel, Shape,
    TRACES, circle,
};
use super::data::{Hold, RunData};

/// The figures, in the order they are written.
pub const NAMES: [&str; 6] = ["paths", "formation", "joints", "planner", "links", "timing"];

/// One figure by name (one of [`NAMES`]); `None` when the run has nothing for it (no planner
/// status: no formation or planner figure; no link distance: no links figure).
pub fn build(d: &RunData, name: &str) -> anyhow::Result<Option<Figure>> {
    Ok(match name {
        "paths" => Some(paths(d)),
        "formation" => formation(d)?,
        "joints" => Some(joints(d)),
        "planner" => planner(d)?,
        "links" => links(d),
        "timing" => Some(timing(d)),
        other => anyhow::bail!("no figure named `{other}`"),
    })
}

/// Why a figure the run has nothing for is missing.
pub fn missing_reason(name: &str) -> &'static str {
    match name {
        "formation" | "planner" => "the run has no PLANNER_STATUS of a state",
        "links" => "the run reported no link distance (RESOLUTION_STATUS min_distance)",
        _ => "the run has no data for it",
    }
}

/// Every figure of the run, in a fixed order.
pub fn all(d: &RunData) -> anyhow::Result<Vec<Figure>> {
    let mut out = Vec::new();
    for name in NAMES {
        out.extend(build(d, name)?);
    }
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
            "{}: end-effector paths in the task plane{axes}{}",
            d.config.launch_name,
            source_note(d)
        ),
        size: (1500, 760),
        rows: vec![vec![whole, zoom]],
        notes: Vec::new(),
    }
}

/// The planner statuses of the run shown (the data keeps one run: [`RunData::keep_run`]).
fn run_statuses(d: &RunData) -> Vec<&PlannerStatus> {
    d.planner.iter().collect()
}

/// What every title ends with: the log, the run when the log has several, and the planner
/// time it spans: `[run.lcmlog, run 0 of runs 0–1, planner t 0–52.31 s]`.
pub fn source_note(d: &RunData) -> String {
    let run = match &d.run {
        Some(run) if run.all.len() > 1 => format!(
            ", run {} of {}",
            run.number,
            super::data::runs_text(&run.all)
        ),
        _ => String::new(),
    };
    let span = match (d.planner.first(), d.planner.last()) {
        (Some(a), Some(b)) => format!(", planner t {}–{:.2} s", format_bound(a.t), b.t),
        _ => String::new(),
    };
    format!("  [{}{run}{span}]", d.log_name)
}

/// The time axis of the run's figures: the run's clock, which is the planner's t unless a
/// hold let the arms' clock run on while the planner's stood still.
fn time_desc(holds: &[Hold]) -> &'static str {
    if holds.iter().any(|h| h.to > h.from) {
        "run time (s): planner t plus the time held"
    } else {
        "t (s)"
    }
}

/// The narrowest hold band, as a fraction of the time axis: a lockstep hold of the arms
/// stops the simulated clock, and a band of zero width would not show.
pub const HOLD_MIN_WIDTH: f64 = 0.006;

/// The hold spans of the run as shaded bands (at least [`HOLD_MIN_WIDTH`] of an axis to
/// `t_end` wide), each labelled with how long it lasted.
fn hold_bands(d: &RunData, holds: &[Hold], t_end: f64) -> Vec<Shape> {
    let min_width = t_end * HOLD_MIN_WIDTH;
    let lockstep = d.mode() == module_kit::RunMode::Lockstep;
    holds
        .iter()
        .enumerate()
        .map(|(k, h)| {
            let stood = lockstep && h.to - h.from < min_width;
            let end = if h.open { " to the end of the log" } else { "" };
            let label = if stood {
                format!("held {:.2} s (wall) at t = {:.2} s{end}", h.wall, h.from)
            } else {
                format!("held {:.2} s, t = {:.2}–{:.2} s{end}", h.wall, h.from, h.to)
            };
            Shape::Band {
                label: (k < 3).then_some(label),
                from: h.from,
                to: h.to.max(h.from + min_width),
                color: HOLD,
                opacity: HOLD_OPACITY,
            }
        })
        .collect()
}

/// The figure note on holds, when the run has any.
fn hold_note(d: &RunData, holds: &[Hold]) -> Option<String> {
    let first = holds.first()?;
    let every = d
        .config
        .processes
        .iter()
        .all(|p| holds.iter().any(|h| h.modules.contains(&p.name)));
    let who = if every {
        "the whole stack".to_string()
    } else {
        first.modules.join(", ")
    };
    let clock = match d.mode() {
        module_kit::RunMode::Lockstep => {
            "; in lockstep a hold of the arms stops the simulated clock, so it is a sliver at its time"
        }
        module_kit::RunMode::Realtime => "; the planner's t and ρ stand still inside it",
    };
    Some(format!(
        "Shaded blue: held ({who}; MODULE_STATUS `held`){clock}."
    ))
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

/// Bounds of every component at the statuses' times (x on the run's clock, ρ at the planner's
/// t), from the scenario and the run's e0.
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
                .map(|st| (d.run_time(st.utime), factor * perf.rho(rho0, st.t).0))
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

/// Decades shown below the smallest bound on a log panel: the error converges far inside
/// its bound, and below this it is only noise.
const LOG_DECADES_BELOW_BOUND: f64 = 4.0;

/// The log-scale panel of one component: log10 |e| against log10 of the bound on e's side
/// (upper·ρ for e ≥ 0, |lower|·ρ for e < 0) and log10 ρ. Values below the panel's floor are
/// drawn on it (|e| passes through 0 at a sign change).
pub fn log_panel(name: &str, color: RGBColor, e: &[(f64, f64)], b: &Bounds, x_desc: &str) -> Panel {
    let (lo, hi) = b.normalised;
    let side: Series = e
        .iter()
        .zip(&b.rho)
        .map(|(&(t, v), &rho)| (t, if v >= 0.0 { hi * rho } else { -lo * rho }))
        .collect();
    let rho: Series = e.iter().zip(&b.rho).map(|(&(t, _), &r)| (t, r)).collect();
    let mut top = Extent::default();
    let mut bottom = Extent::default();
    for &(_, v) in side.iter().chain(&rho) {
        if v > 0.0 {
            top.add(v.log10());
            bottom.add(v.log10());
        }
    }
    for &(_, v) in e {
        if v != 0.0 {
            top.add(v.abs().log10());
            bottom.add(v.abs().log10());
        }
    }
    let floor = if bottom.lo <= bottom.hi {
        let smallest_bound = side
            .iter()
            .chain(&rho)
            .filter(|p| p.1 > 0.0)
            .map(|p| p.1.log10())
            .fold(f64::INFINITY, f64::min);
        bottom.lo.max(smallest_bound - LOG_DECADES_BELOW_BOUND) - 0.1
    } else {
        -6.0
    };
    let ceiling = if top.lo <= top.hi { top.hi + 0.1 } else { 0.0 };
    let log = |points: &[(f64, f64)]| -> Series {
        points
            .iter()
            .map(|&(t, v)| {
                let v = v.abs();
                (t, if v > 0.0 { v.log10().max(floor) } else { floor })
            })
            .collect()
    };
    let mut p = Panel::new(
        format!("|{name}| on a log scale: the tail reads like the start"),
        x_desc,
        &format!("|{name}| (log scale)"),
    );
    p.lines
        .push(Line::new("bound on e's side", BOUND, log(&side)));
    p.lines.push(Line::new("ρ(t)", GREY, log(&rho)).width(1));
    p.lines.push(Line::new(format!("|{name}|"), color, log(e)));
    p.fit(0.03);
    p.y_range = (floor, ceiling.max(floor + 1.0));
    p.y_format = Some(log_length_tick);
    p.legend = Some(SeriesLabelPosition::UpperRight);
    p
}

/// Tick label of a log10(m) axis position, two significant digits (3.2 mm, 10 µm).
pub fn log_length_tick(v: f64) -> String {
    let m = 10f64.powf(v);
    let (value, unit) = if m >= 1.0 {
        (m, "m")
    } else if m >= 1e-3 {
        (m * 1e3, "mm")
    } else if m >= 1e-6 {
        (m * 1e6, "µm")
    } else {
        (m * 1e9, "nm")
    };
    format!("{} {unit}", two_digits(value))
}

/// A positive value with two significant digits (1.0, 3.2, 32, 320).
fn two_digits(value: f64) -> String {
    let digits = if value >= 10.0 { 0 } else { 1 };
    let magnitude = 10f64.powi(value.log10().floor() as i32 - 1);
    let rounded = (value / magnitude).round() * magnitude;
    format!("{rounded:.digits$}")
}

pub fn formation(d: &RunData) -> anyhow::Result<Option<Figure>> {
    let statuses = run_statuses(d);
    let Some(bounds) = bounds(d, &statuses)? else {
        return Ok(None);
    };
    let planner = d
        .scenario
        .planner()
        .context("the recorded scenario's planner")?;
    let component_names = names::component_names(&planner);
    let holds = d.holds();
    let x_desc = time_desc(&holds);
    let t_end = statuses
        .last()
        .map_or(1.0, |s| d.run_time(s.utime))
        .max(1e-3);
    let bands = hold_bands(d, &holds, t_end);
    let mut rows: Vec<Vec<Panel>> = Vec::new();
    let mut normalised = Panel::new(
        "normalised error e/ρ(t) of every component, inside (lower, upper)",
        x_desc,
        "e / ρ",
    );
    let mut bound_values: Vec<f64> = Vec::new();
    let mut any_own = false;
    for (k, b) in bounds.into_iter().enumerate() {
        let name = component_names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("e{k}"));
        let color = TRACES[k % TRACES.len()];
        let mut p = Panel::new(
            format!("{name}: e in its prescribed bounds"),
            x_desc,
            &format!("{name} (m)"),
        );
        let e: Vec<(f64, f64)> = statuses
            .iter()
            .filter_map(|s| s.e.get(k).map(|&v| (d.run_time(s.utime), v)))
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
                color,
                e_hat,
            )
            .width(1),
        );
        bound_values.extend([lo, hi]);
        let log = log_panel(&name, color, &e, &b, x_desc);
        p.lines.push(Line::new("prescribed bounds", BOUND, b.upper));
        p.lines.push(Line::new("", BOUND, b.lower).unlabelled());
        if let Some((lo, hi)) = b.own {
            any_own = true;
            p.lines.push(
                Line::new("own branch bound (see below)", GREY, hi)
                    .dashed()
                    .width(1),
            );
            p.lines
                .push(Line::new("", GREY, lo).dashed().width(1).unlabelled());
        }
        p.lines.push(Line::new(name, color, e));
        p.fit(0.05);
        let mut log = log;
        p.shapes.extend(bands.iter().cloned());
        log.shapes.extend(bands.iter().cloned());
        rows.push(vec![p, log]);
    }
    for (k, v) in distinct(bound_values).into_iter().enumerate() {
        let line = Line::new("bounds", BOUND, vec![(0.0, v), (t_end, v)])
            .dashed()
            .width(1);
        normalised
            .lines
            .push(if k == 0 { line } else { line.unlabelled() });
    }
    normalised.fit(0.05);
    normalised.shapes.extend(bands.iter().cloned());
    rows.push(vec![normalised]);
    let perf = &d.scenario.spec.planner.performance;
    let mut notes = vec![
        "Left: e (m) inside its prescribed bounds lower·ρ(t), upper·ρ(t) (red). Right: |e| on a log scale against the bound on e's side (upper·ρ for e ≥ 0,".to_string(),
        format!(
            "|lower|·ρ for e < 0) and ρ(t) (grey): ρ shrinks from ρ0 to ρ∞ = {} m, and on the log scale the last second reads as well as the first",
            perf.rho_inf
        ),
        format!(
            "(an |e| more than {LOG_DECADES_BELOW_BOUND} decades under the smallest bound is drawn on the panel's floor)."
        ),
    ];
    if any_own {
        notes.push("Own branch bound (grey dashed): the component's own Tb domain, (−Mρ, ρ) on branch s = +1 or (−ρ, Mρ) on s = −1, s from e(0); the prescribed".into());
        notes.push("bound is its intersection with the reverse component's negated domain (e21 = −e12 shares ρ), docs/nfppc.md#margins.".into());
    }
    notes.extend(hold_note(d, &holds));
    Ok(Some(Figure {
        name: "formation".into(),
        title: format!(
            "{}: formation error inside its prescribed bounds (M = {}, ρ∞ = {} m, l = {} 1/s){}",
            d.config.launch_name,
            perf.overshoot_m,
            perf.rho_inf,
            perf.decay_l,
            source_note(d)
        ),
        size: (1500, 280 * rows.len() as u32 + 60 + 18 * notes.len() as u32),
        rows,
        notes,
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

/// How far past the data's range a limit may lie and still be drawn (fraction of the span):
/// within it the data keeps at least half of the panel's height (a symmetric limit is drawn
/// from half of it up); further out it would flatten the data, and the caption names it.
pub const LIMIT_REACH: f64 = 0.5;

/// The limits near a range `(lo, hi)` (within [`LIMIT_REACH`] of its span past either end),
/// and the others.
pub fn limits_in_view(range: (f64, f64), limits: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let reach = (range.1 - range.0) * LIMIT_REACH;
    limits
        .iter()
        .partition(|&&v| v >= range.0 - reach && v <= range.1 + reach)
}

/// Adds the limit lines near the panel's data (widening its range to them) and returns the
/// text naming those left out (`±100 rad/s`), empty when none is.
fn add_limits(p: &mut Panel, limits: &[f64], t_end: f64, unit: &str) -> String {
    let (shown, off) = limits_in_view(p.y_range, limits);
    for (k, v) in shown.iter().enumerate() {
        let l = Line::new("limit", BOUND, vec![(0.0, *v), (t_end, *v)])
            .dashed()
            .width(1);
        p.lines.push(if k == 0 { l } else { l.unlabelled() });
        p.y_range.0 = p.y_range.0.min(*v);
        p.y_range.1 = p.y_range.1.max(*v);
    }
    if !shown.is_empty() {
        let pad = (p.y_range.1 - p.y_range.0) * 0.03;
        p.y_range = (p.y_range.0 - pad, p.y_range.1 + pad);
    }
    if off.is_empty() {
        return String::new();
    }
    let magnitudes = distinct(off.iter().map(|v| v.abs()));
    let symmetric = magnitudes.iter().all(|m| {
        off.iter().any(|v| (*v + m).abs() < 1e-12) && off.iter().any(|v| (*v - m).abs() < 1e-12)
    });
    let text: Vec<String> = if symmetric {
        magnitudes
            .iter()
            .map(|m| format!("±{}", three_digits(*m)))
            .collect()
    } else {
        off.iter().map(|v| three_digits(*v)).collect()
    };
    format!("{} {unit}", text.join(", "))
}

/// A value with three significant digits, without float noise (6.28, 100, 0.349).
fn three_digits(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format_bound(v);
    }
    let magnitude = 10f64.powi(v.abs().log10().floor() as i32 - 2);
    format_bound((v / magnitude).round() * magnitude)
}

/// The largest |value| of a joint's series, with the joint.
fn peak(series: &[(usize, Vec<(f64, f64)>)]) -> Option<(usize, f64)> {
    series
        .iter()
        .flat_map(|(j, s)| s.iter().map(move |p| (*j, p.1.abs())))
        .filter(|p| p.1.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

pub fn joints(d: &RunData) -> Figure {
    let holds = d.holds();
    let x_desc = time_desc(&holds);
    let t_end = d
        .arms
        .iter()
        .filter_map(|a| a.statuses.last().map(|s| d.run_time(s.utime)))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let bands = hold_bands(d, &holds, t_end);
    let mut commanded_row = Vec::new();
    let mut measured_row = Vec::new();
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
            format!(", {braked} braked left out")
        } else {
            String::new()
        };
        let commanded: Vec<(usize, Series)> = actuated
            .iter()
            .map(|&j| {
                let v = arm
                    .commands
                    .iter()
                    .filter_map(|c| c.velocity.get(j).map(|&x| (d.run_time(c.utime), x)))
                    .collect();
                (j, v)
            })
            .collect();
        let measured: Vec<(usize, Series)> = actuated
            .iter()
            .map(|&j| {
                let v = arm
                    .statuses
                    .iter()
                    .filter_map(|s| s.velocity.get(j).map(|&x| (d.run_time(s.utime), x)))
                    .collect();
                (j, v)
            })
            .collect();
        let positions: Vec<(usize, Series)> = actuated
            .iter()
            .map(|&j| {
                let q = arm
                    .statuses
                    .iter()
                    .filter_map(|s| s.position.get(j).map(|&x| (d.run_time(s.utime), x)))
                    .collect();
                (j, q)
            })
            .collect();
        let panel = |what: &str, y: &str, series: &[(usize, Series)]| {
            let mut p = Panel::new(format!("{}: {what}", arm.name), x_desc, y);
            for (c, (j, s)) in series.iter().enumerate() {
                p.lines.push(Line::new(
                    format!("joint {}", j + 1),
                    TRACES[c % TRACES.len()],
                    s.clone(),
                ));
            }
            p.fit(0.04);
            p.x_range = (0.0, t_end);
            p
        };
        let mut cmd = panel("commanded joint velocities", "rad/s", &commanded);
        let mut meas = panel("measured joint velocities", "rad/s", &measured);
        // One scale for both, so commanded and measured compare by eye.
        let both = (
            cmd.y_range.0.min(meas.y_range.0),
            cmd.y_range.1.max(meas.y_range.1),
        );
        cmd.y_range = both;
        meas.y_range = both;
        let vmax = distinct(actuated.iter().map(|&j| lim.velocity_max()[j]));
        let v_limits: Vec<f64> = vmax.iter().flat_map(|v| [*v, -*v]).collect();
        // "peak 40.4 rad/s (joint 4), 40 % of its limit ±100 rad/s (off scale)"
        let caption = |what: &str, series: &[(usize, Series)], off: &str| -> String {
            let off = if off.is_empty() {
                String::new()
            } else {
                format!(" {off} (off scale)")
            };
            match peak(series) {
                Some((j, v)) if lim.velocity_max()[j] > 0.0 => format!(
                    "{} {what}: peak {} rad/s (joint {}), {:.0} % of its limit{off}{note}",
                    arm.name,
                    three_digits(v),
                    j + 1,
                    100.0 * v / lim.velocity_max()[j]
                ),
                _ => format!("{} {what}{note}", arm.name),
            }
        };
        let cmd_off = add_limits(&mut cmd, &v_limits, t_end, "rad/s");
        let meas_off = add_limits(&mut meas, &v_limits, t_end, "rad/s");
        cmd.caption = caption("commanded", &commanded, &cmd_off);
        meas.caption = caption("measured", &measured, &meas_off);
        cmd.y_desc = "commanded joint velocity (rad/s)".into();
        meas.y_desc = "measured joint velocity (rad/s)".into();
        let mut pos = panel("joint positions", "joint position (rad)", &positions);
        let q_limits = distinct(
            actuated
                .iter()
                .flat_map(|&j| [lim.position_min()[j], lim.position_max()[j]]),
        );
        let pos_off = add_limits(&mut pos, &q_limits, t_end, "rad");
        pos.caption = if pos_off.is_empty() {
            format!("{} joint positions{note}", arm.name)
        } else {
            format!(
                "{} joint positions; limits {pos_off} (off scale){note}",
                arm.name
            )
        };
        for p in [&mut cmd, &mut meas, &mut pos] {
            p.shapes.extend(bands.iter().cloned());
            if i > 0 {
                p.legend = None;
            }
        }
        commanded_row.push(cmd);
        measured_row.push(meas);
        position_row.push(pos);
    }
    let mut notes = vec![
        "Joint velocities as commanded (<ARM>_COMMAND, joint-resolution) and as measured (<ARM>_STATUS velocity, applied by the driver), on one scale per arm.".to_string(),
        "Limits (red dashed) are drawn where they are near the data, else named in the panel's caption, so they never flatten the speeds.".to_string(),
    ];
    notes.extend(hold_note(d, &holds));
    Figure {
        name: "joints".into(),
        title: format!(
            "{}: joint velocities and positions with the robot's limits ({}){}",
            d.config.launch_name,
            d.scenario.robot.name(),
            source_note(d)
        ),
        size: (1500, 1200 + 18 * notes.len() as u32),
        rows: vec![commanded_row, measured_row, position_row],
        notes,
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
    let statuses = run_statuses(d);
    if statuses.is_empty() {
        return Ok(None);
    }
    let planner = d
        .scenario
        .planner()
        .context("the recorded scenario's planner")?;
    let holds = d.holds();
    let x_desc = time_desc(&holds);
    let x = |s: &PlannerStatus| d.run_time(s.utime);
    // A little past the last status, so a flag set only at the end shows.
    let t_end = statuses.last().map_or(1.0, |s| x(s)).max(1e-3) * 1.01;
    let bands = hold_bands(d, &holds, t_end);
    let mut phi = Panel::new("navigation function φ", x_desc, "φ");
    phi.lines.push(Line::new(
        "φ",
        TRACES[0],
        statuses.iter().map(|s| (x(s), s.phi)).collect(),
    ));
    phi.fit(0.05);
    phi.x_range = (0.0, t_end);

    let mut clear = Panel::new("clearances (surface to surface)", x_desc, "clearance (m)");
    for (k, name) in names::edge_names(&planner).iter().enumerate() {
        clear.lines.push(Line::new(
            name.clone(),
            TRACES[(k + 1) % TRACES.len()],
            statuses
                .iter()
                .filter_map(|s| s.clearance.get(k).map(|&c| (x(s), c)))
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

    let mut flags = Panel::new("guard flags (bars where set)", x_desc, "");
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
            let next_t = statuses.get(i + 1).map_or(x(s) + period, |n| x(n));
            match (set, start) {
                (true, None) => start = Some(x(s)),
                (false, Some(t0)) => {
                    flags.shapes.push(Shape::Rect {
                        from: (t0, y - 0.35),
                        to: (x(s), y + 0.35),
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
    for p in [&mut phi, &mut clear, &mut flags] {
        p.shapes.extend(bands.iter().cloned());
    }
    let notes: Vec<String> = hold_note(d, &holds).into_iter().collect();
    Ok(Some(Figure {
        name: "planner".into(),
        title: format!(
            "{}: the planner over time{}",
            d.config.launch_name,
            source_note(d)
        ),
        size: (1400, 1100 + 18 * notes.len() as u32),
        rows: vec![vec![phi], vec![clear], vec![flags]],
        notes,
    }))
}

/// `links`: the smallest link distance over time (RESOLUTION_STATUS `min_distance`, every
/// checked capsule pair of the robot description) with the safety distance d_s, the influence
/// distance d_i and contact; the steps with a clearance constraint active as bars. `None`
/// when the run reported no link distance.
pub fn links(d: &RunData) -> Option<Figure> {
    let t = |utime: i64| d.run_time(utime);
    let t_end = t(d.links.last()?.0).max(1e-3) * 1.01;
    let holds = d.holds();
    let mut p = Panel::new("smallest link distance", time_desc(&holds), "distance (m)");
    p.lines.push(Line::new(
        "smallest link distance",
        TRACES[0],
        d.links
            .iter()
            .map(|&(u, dist, _, _)| (t(u), dist))
            .collect(),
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
    for (i, &(u, _, flags, _)) in d.links.iter().enumerate() {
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
    p.shapes.extend(hold_bands(d, &holds, t_end));
    let notes: Vec<String> = hold_note(d, &holds).into_iter().collect();
    Some(Figure {
        name: "links".into(),
        title: format!(
            "{}: link clearance (bars: a constraint active){}",
            d.config.launch_name,
            source_note(d)
        ),
        size: (1400, 600 + 18 * notes.len() as u32),
        rows: vec![vec![p]],
        notes,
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
    format!("{} {unit}", two_digits(value))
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
                m.entry(s.seq).or_insert(s.host_utime);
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
                && let Some(&e) = d.ee_command_host.get(&c.seq)
                && let Some(v) = ok(c.host_utime - e)
            {
                l.resolution.push(v);
            }
            if let Some(&h) = status_host.get(i).and_then(|m| m.get(&c.arm_seq))
                && let Some(v) = ok(c.host_utime - h)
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
        .map(|w| (w[1].1 - w[0].1) as f64)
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
        title: format!(
            "{}: loop timing ({mode}){}",
            d.config.launch_name,
            source_note(d)
        ),
        size: (1500, 900),
        rows: vec![vec![period, total], vec![per_stage]],
        notes: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_trace_is_drawn_in_the_bounds_colour_or_near_it() {
        let distance = |a: RGBColor, b: RGBColor| {
            let d = |x: u8, y: u8| (f64::from(x) - f64::from(y)).powi(2);
            (d(a.0, b.0) + d(a.1, b.1) + d(a.2, b.2)).sqrt()
        };
        for c in TRACES {
            assert!(
                distance(c, BOUND) > 100.0,
                "{c:?} is too close to the bounds' red"
            );
            assert!(
                distance(c, GREY) > 60.0,
                "{c:?} is too close to the own-branch grey"
            );
        }
    }

    #[test]
    fn limits_far_from_the_data_are_left_out() {
        // Speeds up to ±40 with limits ±100 (thesis-sim): drawn, they would flatten them.
        assert_eq!(
            limits_in_view((-40.0, 40.0), &[100.0, -100.0]),
            (vec![], vec![100.0, -100.0])
        );
        // Up to ±60 of ±100: drawn, the data keeps more than half the height.
        assert_eq!(
            limits_in_view((-60.0, 60.0), &[100.0, -100.0]),
            (vec![100.0, -100.0], vec![])
        );
        // One side near, one far (positions between 0 and 2.5 rad, limits −0.5 and 6.3).
        assert_eq!(
            limits_in_view((0.0, 2.5), &[-0.5, 6.3]),
            (vec![-0.5], vec![6.3])
        );
        let mut p = Panel::new("", "", "");
        p.y_range = (-40.0, 40.0);
        assert_eq!(
            add_limits(&mut p, &[100.0, -100.0], 1.0, "rad/s"),
            "±100 rad/s"
        );
        assert!(p.lines.is_empty() && p.y_range == (-40.0, 40.0));
        p.y_range = (-60.0, 60.0);
        assert_eq!(add_limits(&mut p, &[100.0, -100.0], 1.0, "rad/s"), "");
        assert_eq!(p.lines.len(), 2);
        assert!(
            p.y_range.0 < -100.0 && p.y_range.1 > 100.0,
            "{:?}",
            p.y_range
        );
        assert_eq!(three_digits(std::f64::consts::TAU), "6.28");
        assert_eq!(three_digits(0.3490658503988659), "0.349");
    }

    #[test]
    fn the_log_panel_bounds_e_on_its_own_side_and_floors_zero() {
        // e crosses zero: the bound on its side is upper·ρ for e ≥ 0, |lower|·ρ for e < 0.
        let b = Bounds {
            lower: vec![],
            upper: vec![],
            own: None,
            rho: vec![1.0, 0.5, 0.1, 0.1],
            normalised: (-0.2, 1.0),
        };
        let e = [(0.0, 0.5), (1.0, -0.01), (2.0, 0.0), (3.0, 1e-12)];
        let p = log_panel("e12_x", TRACES[0], &e, &b, "t (s)");
        let side = &p.lines[0].points;
        let expect = [1.0f64, 0.1, 0.1, 0.1].map(f64::log10);
        for (got, want) in side.iter().zip(expect) {
            assert!((got.1 - want).abs() < 1e-12, "{side:?}");
        }
        let floor = p.y_range.0;
        assert!(
            (floor - (-1.0 - LOG_DECADES_BELOW_BOUND - 0.1)).abs() < 1e-12,
            "{LOG_DECADES_BELOW_BOUND} decades under the smallest bound: {floor}"
        );
        let abs_e = &p.lines[2].points;
        assert!((abs_e[0].1 - 0.5f64.log10()).abs() < 1e-12);
        assert!((abs_e[1].1 + 2.0).abs() < 1e-12);
        assert_eq!(
            (abs_e[2].1, abs_e[3].1),
            (floor, floor),
            "0 and noise on the floor"
        );
        assert!(p.y_range.1 >= 0.0, "the largest bound shows");
    }

    #[test]
    fn log_length_ticks_read_in_their_unit() {
        assert_eq!(log_length_tick(0.0), "1.0 m");
        assert_eq!(log_length_tick(-2.5), "3.2 mm");
        assert_eq!(log_length_tick(-1.0), "100 mm");
        assert_eq!(log_length_tick(-6.0), "1.0 µm");
    }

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
