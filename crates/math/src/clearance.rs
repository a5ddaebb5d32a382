//! Joint resolution kept clear: each link pair within its influence distance (and each tool-box
//! face near the tool point) adds a velocity damper `ḋ ≥ −ξ (d − d_s)/(d_i − d_s)` on the joint
//! velocities, solved together with the task, the joint speed and position limits, the braked
//! joints and the common scale across arms.
//!
//! # Layout
//! - [`ClearanceParams`]: d_s, d_i, ξ, checked against the control period; [`ClearanceParams::damper`]
//!   is the damper's bound.
//! - [`Constraint`]: one inequality `Σ rows[k]·q̇(arms[k]) ≥ bound`; [`pair_constraints`] makes
//!   them from [`Distances`] (link–link and link–obstacle pairs alike;
//!   [`pair_constraints_by_kind`] with a damper of each kind), [`tool_box_constraints`] from a
//!   [`ToolBox`] and the tool point.
//! - [`ClearanceSolver`] owns the buffers (sized once); [`ClearanceSolver::resolve`] runs
//!   [`resolve_group`] (today's resolution, unchanged) and only when a constraint is violated by
//!   its result solves the constrained problem below, returning a [`ClearanceReport`].
//!
//! # The constrained problem and the formation guarantee
//! Let q̇*ₐ be arm a's result of [`resolve_group`] (damped least squares, limits, common speed
//! scale). The planner's bound holds when every arm moves its end-effector as commanded, so the
//! constrained result keeps each arm's task velocity *direction* and changes only what the
//! formation can afford:
//!
//! q̇ₐ = σ q̇*ₐ + Nₐ zₐ,
//!
//! where Nₐ is an orthonormal basis of the null space of arm a's task Jacobian over its actuated
//! joints (so Jₐ q̇ₐ = σ Jₐ q̇*ₐ exactly) and σ ∈ [0, 1] is **one factor for every arm**. First the
//! redundancy is used (zₐ moves the elbows without moving the tool points); only what it cannot
//! do slows the whole formation, never one arm alone: ṗᵢ − ṗⱼ keeps its direction, only its
//! speed drops. The problem is the strictly convex QP
//!
//! min ½ Σ‖zₐ‖² + ½ W (1 − σ)²   (W = 10⁶ (rad/s)²: 0.1 % of speed costs as much as 1 rad/s of
//! null-space motion, so slowing is the last resort)
//!
//! subject to every constraint, every actuated joint's speed limit and position box (as in
//! [`resolve_group`]), and 0 ≤ σ ≤ 1; braked joints are not in Nₐ and stay exactly 0. Outside
//! every influence distance (no constraint given) and whenever q̇* already satisfies every
//! constraint, the result is [`resolve_group`]'s, bit for bit.
//!
//! With d ≥ d_s every bound is ≤ 0, so q̇ = 0 (σ = 0, z = 0) is feasible: the problem always has a
//! solution, and σ → 0 as a pair approaches d_s while the task drives it closer. σ < 1 is
//! reported ([`FLAG_CLEARANCE_SCALED`], [`ClearanceReport::constraint_scale`]): the formation is
//! then slower than commanded, and since the planner's performance bound ρ(t) shrinks with
//! time, a caller that sees σ stay low must stop the run before the bound is left (the planner's
//! PLANNER_STATUS margin says how much time is left); nothing here ever bends one arm's path to
//! keep the speed. A pair already inside d_s asks to separate (bound > 0); if the problem is
//! then infeasible, every such bound is relaxed to 0 (no closer) and every arm gets
//! [`FLAG_CLEARANCE_VIOLATED`]; if the solve still fails (only through rounding: zero is then
//! feasible), every arm gets zero velocity with that flag.
//!
//! One-step guarantee: with ξ·dt ≤ d_i − d_s ([`ClearanceParams::new`] checks it), the linear
//! prediction d + ḋ dt of each constrained pair at or beyond d_s stays ≥ d_s. The true distance
//! after the step differs from the prediction by second-order terms (the tests saw 1.1e-5 m
//! below d_s at ξ = 0.5 m/s, dt = 0.01 s, from random states with d just above d_s): d_s is the
//! margin that absorbs them.

use nalgebra::{SMatrix, SVector, Vector3};

use crate::distance::Distances;
use crate::qp::DualActiveSet;
use crate::resolution::{
    ArmInput, ArmResolver, ArmResult, Error, FLAG_CLEARANCE_ACTIVE, FLAG_CLEARANCE_SCALED,
    FLAG_CLEARANCE_VIOLATED, FLAG_NON_FINITE, GroupReport, TaskRows, all_finite, resolve_group,
    task_error,
};

/// √W of the module docs: the scale of the σ variable in the QP.
const SQRT_W: f64 = 1e3;

/// The velocity damper's distances and gain (SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClearanceParams {
    /// m, d_s ≥ 0: the distance that is never crossed.
    pub safety: f64,
    /// m, d_i > d_s: pairs closer than this are constrained.
    pub influence: f64,
    /// m/s, ξ > 0: the largest approach speed allowed at d_i.
    pub gain: f64,
}

impl ClearanceParams {
    /// Checks the values and that one control period `dt` cannot carry a pair from d_i past d_s
    /// at the damper's rate (ξ·dt ≤ d_i − d_s).
    pub fn new(safety: f64, influence: f64, gain: f64, dt: f64) -> Result<Self, Error> {
        let invalid = |parameter: &str, reason: String| Error::InvalidParameter {
            parameter: parameter.into(),
            reason,
        };
        if !(safety.is_finite() && safety >= 0.0) {
            return Err(invalid(
                "safety",
                format!("must be finite and >= 0 m, got {safety}"),
            ));
        }
        if !(influence.is_finite() && influence > safety) {
            return Err(invalid(
                "influence",
                format!("must be finite and above safety = {safety} m, got {influence}"),
            ));
        }
        if !(gain.is_finite() && gain > 0.0) {
            return Err(invalid(
                "gain",
                format!("must be finite and > 0 m/s, got {gain}"),
            ));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(invalid("dt", format!("must be finite and > 0 s, got {dt}")));
        }
        if gain * dt > influence - safety {
            return Err(invalid(
                "gain",
                format!(
                    "{gain} m/s for {dt} s is more than influence - safety = {} m: one step \
                     could cross the safety distance",
                    influence - safety
                ),
            ));
        }
        Ok(Self {
            safety,
            influence,
            gain,
        })
    }

    /// The damper's lower bound on ḋ at distance `d`: −ξ (d − d_s)/(d_i − d_s) (> 0 inside d_s).
    pub fn damper(&self, d: f64) -> f64 {
        -self.gain * (d - self.safety) / (self.influence - self.safety)
    }
}

/// Where a constraint comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConstraintSource {
    /// `Distances::pairs()[i]`.
    Pair(usize),
    /// A face of arm `arm`'s tool box: `axis` 0..3 (x, y, z), `upper` the max face.
    ToolBox {
        arm: usize,
        axis: usize,
        upper: bool,
    },
}

/// One inequality on the group's joint velocities:
/// `rows[0]·q̇(arms[0]) + rows[1]·q̇(arms[1]) ≥ bound` (a `None` arm contributes nothing; the
/// two arms may be the same).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constraint<const N: usize> {
    pub arms: [Option<usize>; 2],
    pub rows: [SVector<f64, N>; 2],
    /// m/s.
    pub bound: f64,
    pub source: ConstraintSource,
}

impl<const N: usize> Constraint<N> {
    /// The constrained rate Σ rows·q̇ for the group's joint velocities.
    fn rate(&self, qdot: impl Fn(usize) -> SVector<f64, N>) -> f64 {
        let mut rate = 0.0;
        for (arm, row) in self.arms.iter().zip(&self.rows) {
            if let Some(a) = arm {
                rate += row.dot(&qdot(*a));
            }
        }
        rate
    }

    fn is_finite(&self) -> bool {
        self.bound.is_finite() && self.rows.iter().all(|r| all_finite(r.as_slice()))
    }
}

/// Appends one constraint per pair within the influence distance of `distances`' last update
/// (which must have used `params.influence`).
pub fn pair_constraints<const N: usize>(
    distances: &Distances<N>,
    params: &ClearanceParams,
    out: &mut Vec<Constraint<N>>,
) {
    pair_constraints_by_kind(distances, params, params, out);
}

/// [`pair_constraints`] with one damper for the link–link pairs (`links`) and another for the
/// link–obstacle pairs (`obstacles`): a pair is constrained within its own kind's influence
/// distance. `distances`' last update must have used the larger of the two.
pub fn pair_constraints_by_kind<const N: usize>(
    distances: &Distances<N>,
    links: &ClearanceParams,
    obstacles: &ClearanceParams,
    out: &mut Vec<Constraint<N>>,
) {
    for &i in distances.within() {
        let p = &distances.pairs()[i];
        // Side b of a link–obstacle pair has no arm.
        let params = if p.arms[1].is_none() {
            obstacles
        } else {
            links
        };
        if p.distance < params.influence {
            out.push(Constraint {
                arms: p.arms,
                rows: p.jacobian,
                bound: params.damper(p.distance),
                source: ConstraintSource::Pair(i),
            });
        }
    }
}

/// An axis-aligned world-frame box for an arm's tool point (m), `min < max` on every axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolBox {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

/// Appends one constraint per face of `tool_box` that arm `arm`'s tool point at `position`
/// (world, m) is closer to than `params.influence` (a point outside the box has a negative
/// distance to that face): the tool point slows to a stop at the face (d_s from it) instead of
/// being cut off. `jacobian` is the arm's 6×N world-frame Jacobian (linear rows first).
pub fn tool_box_constraints<const N: usize>(
    arm: usize,
    tool_box: &ToolBox,
    position: &Vector3<f64>,
    jacobian: &SMatrix<f64, 6, N>,
    params: &ClearanceParams,
    out: &mut Vec<Constraint<N>>,
) {
    for axis in 0..3 {
        for upper in [false, true] {
            let (d, sign) = if upper {
                (tool_box.max[axis] - position[axis], -1.0)
            } else {
                (position[axis] - tool_box.min[axis], 1.0)
            };
            if d < params.influence {
                out.push(Constraint {
                    arms: [Some(arm), None],
                    rows: [jacobian.row(axis).transpose() * sign, SVector::zeros()],
                    bound: params.damper(d),
                    source: ConstraintSource::ToolBox { arm, axis, upper },
                });
            }
        }
    }
}

/// What the constrained resolution did, beyond [`GroupReport`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClearanceReport {
    /// The speed scale of [`resolve_group`] and the OR of the arms' flags (now including the
    /// `FLAG_CLEARANCE_*` bits).
    pub group: GroupReport,
    /// σ ∈ [0, 1]: the common factor the constraints applied to every arm's end-effector
    /// velocity on top of `group.scale` (1: none).
    pub constraint_scale: f64,
    /// Whether the constrained problem was solved this call (false: [`resolve_group`]'s result
    /// stands).
    pub solved: bool,
    /// Iterations of the QP (0 when not solved).
    pub iterations: usize,
}

/// One QP row's origin: a joint bound, σ's bounds, or constraints[i].
#[derive(Clone, Copy, Debug, PartialEq)]
enum Row {
    Joint,
    Scale,
    Constraint(usize),
}

/// Buffers of the constrained resolution (see the module docs); one per group.
#[derive(Clone, Debug)]
pub struct ClearanceSolver<const N: usize> {
    qp: DualActiveSet,
    max_constraints: usize,
    /// Per arm: null-space basis (first `dims[a]` columns) and its dimension.
    bases: Vec<SMatrix<f64, N, N>>,
    dims: Vec<usize>,
    /// Per arm: the first z variable.
    offsets: Vec<usize>,
    bounds_lo: Vec<SVector<f64, N>>,
    bounds_hi: Vec<SVector<f64, N>>,
    c: Vec<f64>,
    rows: Vec<f64>,
    b: Vec<f64>,
    origin: Vec<Row>,
    y: Vec<f64>,
    active: Vec<usize>,
}

impl<const N: usize> ClearanceSolver<N> {
    /// Buffers for a group of `arms` arms and up to `max_constraints` constraints per call.
    pub fn new(arms: usize, max_constraints: usize) -> Self {
        let vars = arms * N + 1;
        let rows = 2 * arms * N + 2 + max_constraints;
        Self {
            qp: DualActiveSet::new(vars, rows),
            max_constraints,
            bases: vec![SMatrix::zeros(); arms],
            dims: vec![0; arms],
            offsets: vec![0; arms],
            bounds_lo: vec![SVector::zeros(); arms],
            bounds_hi: vec![SVector::zeros(); arms],
            c: Vec::with_capacity(vars),
            rows: Vec::with_capacity(vars * rows),
            b: Vec::with_capacity(rows),
            origin: Vec::with_capacity(rows),
            y: Vec::with_capacity(vars),
            active: Vec::with_capacity(max_constraints),
        }
    }

    /// Indices into the last call's `constraints` of those active (binding) at its solution.
    pub fn active_constraints(&self) -> &[usize] {
        &self.active
    }

    /// [`resolve_group`], then, if its result violates a constraint, the constrained problem of
    /// the module docs. `out` as for [`resolve_group`]. A constraint naming an arm beyond the
    /// group or more constraints than the solver was made for is an error (every output zeroed);
    /// a non-finite constraint zeroes the group with [`FLAG_NON_FINITE`].
    pub fn resolve(
        &mut self,
        arms: &[ArmResolver<N>],
        inputs: &[ArmInput<N>],
        constraints: &[Constraint<N>],
        out: &mut [ArmResult<N>],
    ) -> Result<ClearanceReport, Error> {
        self.active.clear();
        let group = resolve_group(arms, inputs, out)?;
        let mut report = ClearanceReport {
            group,
            constraint_scale: 1.0,
            solved: false,
            iterations: 0,
        };
        if constraints.is_empty() || group.flags & FLAG_NON_FINITE != 0 {
            return Ok(report);
        }
        let fail = |out: &mut [ArmResult<N>], e: Error| {
            out.fill(ArmResult::default());
            Err(e)
        };
        if constraints.len() > self.max_constraints {
            return fail(
                out,
                Error::ConstraintCapacity {
                    got: constraints.len(),
                    capacity: self.max_constraints,
                },
            );
        }
        for (k, c) in constraints.iter().enumerate() {
            if let Some(&arm) = c.arms.iter().flatten().find(|&&a| a >= arms.len()) {
                return fail(
                    out,
                    Error::ConstraintArm {
                        constraint: k,
                        arm,
                        arms: arms.len(),
                    },
                );
            }
        }
        if constraints.iter().any(|c| !c.is_finite()) {
            out.fill(ArmResult::default());
            for o in out.iter_mut() {
                o.flags = FLAG_NON_FINITE;
            }
            report.group = GroupReport {
                scale: 1.0,
                flags: FLAG_NON_FINITE,
            };
            return Ok(report);
        }
        if constraints
            .iter()
            .all(|c| c.rate(|a| out[a].qdot) >= c.bound)
        {
            return Ok(report);
        }
        report.solved = true;
        self.setup(arms, inputs, out);
        self.build(arms, constraints, out, false);
        let mut relaxed = false;
        let mut solved = self.solve();
        if solved.is_err() && constraints.iter().any(|c| c.bound > 0.0) {
            relaxed = true;
            self.build(arms, constraints, out, true);
            solved = self.solve();
        }
        let sigma = match solved {
            Ok(iterations) => {
                report.iterations = iterations;
                (self.y[self.y.len() - 1] / SQRT_W).clamp(0.0, 1.0)
            }
            Err(_) => {
                // Only reachable through rounding (zero is feasible once relaxed): stop.
                for o in out.iter_mut() {
                    o.qdot = SVector::zeros();
                }
                self.y.fill(0.0);
                relaxed = true;
                0.0
            }
        };
        report.constraint_scale = sigma;
        self.finish(arms, inputs, out, sigma, relaxed, &mut report);
        Ok(report)
    }

    /// Null-space bases and joint bounds of every arm.
    fn setup(&mut self, arms: &[ArmResolver<N>], inputs: &[ArmInput<N>], out: &[ArmResult<N>]) {
        let mut offset = 0;
        for (a, (arm, input)) in arms.iter().zip(inputs).enumerate() {
            let p = arm.params();
            let (lo, hi) = arm.position_box(&input.q);
            for j in 0..N {
                self.bounds_lo[a][j] = lo[j].max(-p.qd_max[j]);
                self.bounds_hi[a][j] = hi[j].min(p.qd_max[j]);
            }
            let dim = null_basis(&input.jacobian, p.task, p.actuated, &mut self.bases[a]);
            self.dims[a] = dim;
            self.offsets[a] = offset;
            offset += dim;
            // q̇* sits inside its bounds up to rounding; widen them to hold it so that σ = 1,
            // z = 0 stays feasible for the joint rows.
            for j in 0..N {
                self.bounds_lo[a][j] = self.bounds_lo[a][j].min(out[a].qdot[j]);
                self.bounds_hi[a][j] = self.bounds_hi[a][j].max(out[a].qdot[j]);
            }
        }
    }

    /// The QP's c, rows and bounds; `relax` caps every constraint's bound at 0.
    fn build(
        &mut self,
        arms: &[ArmResolver<N>],
        constraints: &[Constraint<N>],
        out: &[ArmResult<N>],
        relax: bool,
    ) {
        let vars: usize = self.dims.iter().sum::<usize>() + 1;
        let s = vars - 1; // σ̃'s index
        self.c.clear();
        self.c.resize(vars, 0.0);
        self.c[s] = -SQRT_W;
        self.rows.clear();
        self.b.clear();
        self.origin.clear();
        for (a, arm) in arms.iter().enumerate() {
            let (dim, off) = (self.dims[a], self.offsets[a]);
            for j in 0..N {
                if arm.params().actuated & (1 << j) == 0 {
                    continue;
                }
                let xs = out[a].qdot[j];
                let basis_row = self.bases[a].row(j);
                if xs == 0.0 && (0..dim).all(|k| basis_row[k] == 0.0) {
                    continue; // 0 is always within the bounds
                }
                for (sign, bound) in [(1.0, self.bounds_lo[a][j]), (-1.0, -self.bounds_hi[a][j])] {
                    let start = self.rows.len();
                    self.rows.resize(start + vars, 0.0);
                    let row = &mut self.rows[start..];
                    for k in 0..dim {
                        row[off + k] = sign * basis_row[k];
                    }
                    row[s] = sign * xs / SQRT_W;
                    self.b.push(bound);
                    self.origin.push(Row::Joint);
                }
            }
        }
        for (sign, bound) in [(1.0, 0.0), (-1.0, -SQRT_W)] {
            let start = self.rows.len();
            self.rows.resize(start + vars, 0.0);
            self.rows[start + s] = sign;
            self.b.push(bound);
            self.origin.push(Row::Scale);
        }
        for (i, c) in constraints.iter().enumerate() {
            let start = self.rows.len();
            self.rows.resize(start + vars, 0.0);
            let mut on_sigma = 0.0;
            for (arm, g) in c.arms.iter().zip(&c.rows) {
                let Some(a) = *arm else { continue };
                on_sigma += g.dot(&out[a].qdot);
                let (dim, off) = (self.dims[a], self.offsets[a]);
                for k in 0..dim {
                    self.rows[start + off + k] += g.dot(&self.bases[a].column(k));
                }
            }
            self.rows[start + s] = on_sigma / SQRT_W;
            self.b.push(if relax { c.bound.min(0.0) } else { c.bound });
            self.origin.push(Row::Constraint(i));
        }
    }

    fn solve(&mut self) -> Result<usize, crate::qp::QpError> {
        self.y.clear();
        self.y.resize(self.c.len(), 0.0);
        self.qp
            .solve(&self.c, &self.rows, &self.b, &mut self.y, 1e-12)
    }

    /// Writes q̇ = σ q̇* + N z into `out`, clamped to the joint bounds, and the arms' reports.
    fn finish(
        &mut self,
        arms: &[ArmResolver<N>],
        inputs: &[ArmInput<N>],
        out: &mut [ArmResult<N>],
        sigma: f64,
        relaxed: bool,
        report: &mut ClearanceReport,
    ) {
        self.active.clear();
        for &i in self.qp.active() {
            if let Some(Row::Constraint(k)) = self.origin.get(i) {
                self.active.push(*k);
            }
        }
        self.active.sort_unstable();
        let mut flags = 0;
        for (a, (arm, input)) in arms.iter().zip(inputs).enumerate() {
            let p = arm.params();
            let o = &mut out[a];
            let (dim, off) = (self.dims[a], self.offsets[a]);
            let z = &self.y[off..off + dim];
            let mut qdot = o.qdot * sigma;
            for (k, zk) in z.iter().enumerate() {
                qdot += self.bases[a].column(k) * *zk;
            }
            o.saturated_joints = 0;
            for j in 0..N {
                if p.actuated & (1 << j) == 0 {
                    qdot[j] = 0.0;
                    continue;
                }
                qdot[j] = qdot[j].clamp(self.bounds_lo[a][j], self.bounds_hi[a][j]);
                if qdot[j].abs() >= p.qd_max[j] * (1.0 - 1e-9) {
                    o.saturated_joints |= 1 << j;
                }
            }
            let changed = sigma < 1.0 || z.iter().any(|&zk| zk != 0.0);
            o.qdot = qdot;
            o.task_error = task_error(p.task, &input.jacobian, &o.qdot, &input.velocity);
            if changed {
                o.flags |= FLAG_CLEARANCE_ACTIVE;
            }
            if sigma < 1.0 {
                o.flags |= FLAG_CLEARANCE_SCALED;
            }
            if relaxed {
                o.flags |= FLAG_CLEARANCE_VIOLATED;
            }
            flags |= o.flags;
        }
        report.group.flags |= flags;
    }
}

/// Writes an orthonormal basis of the null space of the task rows of `jacobian` restricted to
/// the `actuated` joints (zero on the others) into the first columns of `basis` and returns its
/// dimension (actuated joints less task rows, or 0). Householder QR of J_actᵀ.
fn null_basis<const N: usize>(
    jacobian: &SMatrix<f64, 6, N>,
    task: TaskRows,
    actuated: u32,
    basis: &mut SMatrix<f64, N, N>,
) -> usize {
    let m = task.count();
    let mut index = [0usize; N];
    let mut na = 0;
    for (j, slot) in (0..N)
        .filter(|j| actuated & (1 << j) != 0)
        .zip(index.iter_mut())
    {
        *slot = j;
        na += 1;
    }
    basis.fill(0.0);
    if na <= m {
        return 0;
    }
    // a = J_actᵀ (na × m) in the top-left of an N×6; q accumulates the reflectors (na × na).
    let mut a = SMatrix::<f64, N, 6>::zeros();
    for i in 0..na {
        for r in 0..m {
            a[(i, r)] = jacobian[(r, index[i])];
        }
    }
    let mut q = SMatrix::<f64, N, N>::identity();
    for r in 0..m {
        let norm = (r..na).map(|i| a[(i, r)] * a[(i, r)]).sum::<f64>().sqrt();
        if norm == 0.0 {
            continue;
        }
        let alpha = if a[(r, r)] > 0.0 { -norm } else { norm };
        let mut v = SVector::<f64, N>::zeros();
        for i in r..na {
            v[i] = a[(i, r)];
        }
        v[r] -= alpha;
        let vv = v.dot(&v);
        if vv == 0.0 {
            continue;
        }
        // a ← H a for the remaining columns, q ← q H.
        for col in r..m {
            let s = (r..na).map(|i| v[i] * a[(i, col)]).sum::<f64>() * 2.0 / vv;
            for i in r..na {
                a[(i, col)] -= s * v[i];
            }
        }
        for row in 0..na {
            let s = (r..na).map(|i| q[(row, i)] * v[i]).sum::<f64>() * 2.0 / vv;
            for i in r..na {
                q[(row, i)] -= s * v[i];
            }
        }
    }
    let dim = na - m;
    for k in 0..dim {
        for i in 0..na {
            basis[(index[i], k)] = q[(i, m + k)];
        }
    }
    dim
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    #[test]
    fn null_basis_is_orthonormal_and_annihilated() {
        let mut rng = StdRng::seed_from_u64(3);
        for _ in 0..500 {
            let jac = SMatrix::<f64, 6, 7>::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let task = [TaskRows::PlanarXy, TaskRows::Xyz, TaskRows::Full][rng.random_range(0..3)];
            let actuated = rng.random_range(0..128u32);
            let mut basis = SMatrix::<f64, 7, 7>::zeros();
            let dim = null_basis(&jac, task, actuated, &mut basis);
            let na = actuated.count_ones() as usize;
            assert_eq!(dim, na.saturating_sub(task.count()));
            for k in 0..dim {
                let col = basis.column(k);
                for j in 0..7 {
                    if actuated & (1 << j) == 0 {
                        assert_eq!(col[j], 0.0);
                    }
                }
                for r in 0..task.count() {
                    assert!(jac.row(r).dot(&col.transpose()).abs() < 1e-12);
                }
                for l in 0..dim {
                    let dot = col.dot(&basis.column(l));
                    assert!((dot - if k == l { 1.0 } else { 0.0 }).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn params_are_checked() {
        assert!(ClearanceParams::new(0.02, 0.1, 0.5, 0.01).is_ok());
        for (s, i, g, dt, key) in [
            (-0.01, 0.1, 0.5, 0.01, "safety"),
            (0.1, 0.1, 0.5, 0.01, "influence"),
            (0.02, 0.1, 0.0, 0.01, "gain"),
            (0.02, 0.1, 0.5, 0.0, "dt"),
            (0.02, 0.1, 9.0, 0.01, "gain"),
        ] {
            match ClearanceParams::new(s, i, g, dt) {
                Err(Error::InvalidParameter { parameter, .. }) => assert_eq!(parameter, key),
                other => panic!("{s} {i} {g} {dt}: {other:?}"),
            }
        }
        let p = ClearanceParams::new(0.02, 0.1, 0.5, 0.01).unwrap();
        assert_eq!(p.damper(0.1), -0.5);
        assert_eq!(p.damper(0.02), 0.0);
        assert!(p.damper(0.0) > 0.0);
    }
}
