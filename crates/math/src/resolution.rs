//! Joint resolution: turn the planner's end-effector velocities into joint velocities.
//!
//! Per arm this is damped least squares over the selected task rows and the actuated joints, with
//! the damping switched on only near a singularity, joint position limits handled by clamping and
//! re-solving, an optional null-space posture term, and joint velocity limits handled by one
//! uniform scale that is **common to all the arms one planner drives** (scaling arms differently
//! would change ṗ1 − ṗ2 and break the formation guarantee of the planner).
//!
//! # Layout
//! - [`ArmParams`] (plain data, one per arm) is checked once by [`ArmResolver::new`], which names
//!   the offending parameter in its [`Error`]. [`Posture`] is the optional null-space term.
//! - [`ArmInput`] is one arm's per-call data: the 6×N world-frame geometric Jacobian (linear rows
//!   first, as the kinematics module publishes it), the joint positions, the requested twist.
//! - [`resolve_group`] resolves all the arms of one planner together into a caller-provided
//!   slice of [`ArmResult`] (joint velocities + what happened) and returns a [`GroupReport`]
//!   (the common scale and the OR of the arms' flags). [`ArmResolver::resolve`] is the group of one.
//! - The `FLAG_*` constants are the bit values of `dualarm.resolution_status_t`.
//!
//! # Algorithm (per call)
//! 1. Rows: the task rows are always the first `m` rows of the Jacobian (x,y / x,y,z / all six),
//!    so the solve is monomorphised for `m` = 2, 3 or 6. Braked joints' columns are zeroed: their
//!    output is exactly `0.0`.
//! 2. Position limits give each joint a velocity box `[lo, hi]` containing 0: no motion further
//!    past a limit, speed toward a limit at most `q̇_max · d / margin` inside the margin `d <
//!    margin`, and never more than `d / dt` (one control period cannot cross the limit).
//! 3. Damped least squares on the free joints S: `A = J_S J_Sᵀ + λ² I` (m×m), LDLᵀ,
//!    `q̇_S = q̇₀ + J_Sᵀ A⁻¹ (u − J_F q̇_F − J_S q̇₀)` where `q̇₀ = k (q_target − q)` is the posture
//!    term (zero without posture) and `F` the clamped joints. Without damping this is the
//!    minimum-norm solution plus the posture term projected into the null space of `J_S`.
//!    σ_min² is the smallest eigenvalue of `J_S J_Sᵀ` (closed form for m = 2, Newton on the
//!    characteristic cubic for 3, Jacobi sweeps for 6 and as a fallback); the damping is
//!    Nakamura/Chiaverini's `λ² = λ_max² (1 − (σ_min/σ_threshold)²)` below the threshold, 0
//!    above.
//! 4. The arm's speed-limit scale `s_a = min(1, q̇_max,i / |q̇_i|)` is computed; if a free joint's
//!    scaled velocity `s_a q̇_i` leaves its box, the most restrictive one (smallest
//!    `bound / (s_a q̇_i)`) is fixed at its bound and the task is re-solved over the others (at
//!    most N + 1 solves). Checking the scaled velocity means a fast request that the speed limits
//!    slow anyway does not clamp a joint that is far from its limit.
//! 5. The group applies the smallest `s_a` of its arms to every arm. A scale ≤ s_a keeps each
//!    position box, since every box contains 0 (a clamped joint ends at or below its bound).
//!
//! Everything is fixed-size on the stack: no heap allocation per call.

use nalgebra::{Matrix2, Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

use crate::finite;

/// The common scale is below 1 (some joint would have exceeded its velocity limit).
pub const FLAG_SCALED: u32 = 1;
/// A joint was slowed or stopped by its position margin (the task was re-solved without it).
pub const FLAG_POSITION_LIMITED: u32 = 2;
/// Damping was active (σ_min below the threshold).
pub const FLAG_DAMPED: u32 = 4;
/// A non-finite input or result: every arm of the group got zero joint velocity.
pub const FLAG_NON_FINITE: u32 = 32;
/// A clearance constraint (link distance or tool box) changed this arm's joint velocities
/// ([`crate::clearance`]).
pub const FLAG_CLEARANCE_ACTIVE: u32 = 128;
/// The clearance constraints slowed the whole group by a common factor below 1: every arm's
/// end-effector velocity is that factor times what it would have been
/// ([`crate::clearance::ClearanceReport::constraint_scale`]).
pub const FLAG_CLEARANCE_SCALED: u32 = 256;
/// A clearance constraint could not be met as its damper asks (a pair inside the safety
/// distance that cannot be separated at the damper's rate is only kept from closing), or the
/// constrained solve failed and the group was stopped.
pub const FLAG_CLEARANCE_VIOLATED: u32 = 512;

/// Largest number of joints per arm (the joint bitmasks are `u32`).
pub const MAX_JOINTS: usize = 32;

/// Errors of the joint-resolution module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter given to [`ArmResolver::new`] is invalid; `parameter` names it (e.g. `q_max[3]`).
    #[error("invalid joint-resolution parameter `{parameter}`: {reason}")]
    InvalidParameter { parameter: String, reason: String },
    /// [`resolve_group`] was given slices of different lengths (every output was zeroed).
    #[error("resolve_group: {arms} arms, {inputs} inputs and {outputs} outputs (must be equal)")]
    LengthMismatch {
        arms: usize,
        inputs: usize,
        outputs: usize,
    },
    /// More constraints than the clearance solver was made for (every output zeroed).
    #[error("{got} constraints for a clearance solver made for {capacity}")]
    ConstraintCapacity { got: usize, capacity: usize },
    /// A constraint names an arm the group does not have (every output zeroed).
    #[error("constraint {constraint} names arm {arm} of a group of {arms}")]
    ConstraintArm {
        constraint: usize,
        arm: usize,
        arms: usize,
    },
}

fn invalid(parameter: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::InvalidParameter {
        parameter: parameter.into(),
        reason: reason.into(),
    }
}

/// Which rows of the 6×N geometric Jacobian (rows vx vy vz wx wy wz) form the task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskRows {
    /// World x, y (planar task; the requested z and angular parts are ignored).
    PlanarXy,
    /// World x, y, z (a planar scenario can hold z by requesting z = 0).
    Xyz,
    /// All six rows; the angular part of the request is whatever [`ArmInput::velocity`] holds
    /// (zero with [`ArmInput::new`]). The task error then mixes m/s and rad/s.
    Full,
}

impl TaskRows {
    /// Number of task rows m.
    pub const fn count(self) -> usize {
        match self {
            TaskRows::PlanarXy => 2,
            TaskRows::Xyz => 3,
            TaskRows::Full => 6,
        }
    }
}

/// Optional null-space posture term `q̇₀ = gain · (target − q)` on the actuated joints. It acts
/// even when the request is zero (self-motion of a redundant arm); a held stack publishes zero
/// without resolving.
#[derive(Clone, Debug, PartialEq)]
pub struct Posture<const N: usize> {
    /// 1/s, ≥ 0. It adds joint speed, hence may cause velocity scaling: keep it small.
    pub gain: f64,
    /// rad, inside `[q_min, q_max]` for the actuated joints (ignored for braked ones).
    pub target: SVector<f64, N>,
}

/// One arm's parameters (checked by [`ArmResolver::new`]). SI units.
///
/// Suggested values: `sigma_threshold` below the smallest σ_min a run meets on purpose (dumbo
/// starts at σ_min ≈ 0.04, so ≤ 0.03, e.g. 0.02) and `lambda_max` of the same order;
/// `position_margin` below the closest planned approach to a limit (dumbo's elbow comes within
/// 4°, so e.g. 2° = 0.035 rad).
#[derive(Clone, Debug, PartialEq)]
pub struct ArmParams<const N: usize> {
    /// Task rows of the Jacobian.
    pub task: TaskRows,
    /// Bit j set: joint j (0-based) is actuated. Braked joints always get exactly 0.0. At least
    /// `task.count()` joints must be actuated.
    pub actuated: u32,
    /// rad, lower joint limits (may be −∞ for a continuous joint).
    pub q_min: SVector<f64, N>,
    /// rad, upper joint limits, `> q_min` (may be +∞).
    pub q_max: SVector<f64, N>,
    /// rad/s, joint speed limits, `> 0` (may be +∞).
    pub qd_max: SVector<f64, N>,
    /// rad, ≥ 0: inside this distance of a limit the speed toward it is at most
    /// `qd_max · distance / margin`. Less than half of every actuated joint's range.
    pub position_margin: f64,
    /// s, > 0: control period; no command may cross a limit within one period.
    pub dt: f64,
    /// > 0: damping starts when σ_min of the task Jacobian falls below this.
    pub sigma_threshold: f64,
    /// > 0: damping factor λ at σ_min = 0 (bounds the joint speed at a singularity).
    pub lambda_max: f64,
    /// Optional null-space posture term.
    pub posture: Option<Posture<N>>,
}

/// One arm's per-call input.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmInput<const N: usize> {
    /// Geometric Jacobian in the world frame, rows vx vy vz wx wy wz (m/rad, 1).
    pub jacobian: SMatrix<f64, 6, N>,
    /// rad, joint positions.
    pub q: SVector<f64, N>,
    /// Requested twist (m/s linear first, then rad/s angular); only the task rows are used.
    pub velocity: Vector6<f64>,
}

impl<const N: usize> ArmInput<N> {
    /// Input with a 3-D linear velocity request (m/s) and zero angular velocity.
    pub fn new(jacobian: SMatrix<f64, 6, N>, q: SVector<f64, N>, velocity: Vector3<f64>) -> Self {
        let mut twist = Vector6::zeros();
        twist.fixed_rows_mut::<3>(0).copy_from(&velocity);
        Self {
            jacobian,
            q,
            velocity: twist,
        }
    }

    fn is_finite(&self) -> bool {
        all_finite(self.jacobian.as_slice())
            && all_finite(self.q.as_slice())
            && all_finite(self.velocity.as_slice())
    }
}

/// One arm's output: joint velocities and what happened.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmResult<const N: usize> {
    /// rad/s, joint velocities to command (exactly 0.0 for braked joints).
    pub qdot: SVector<f64, N>,
    /// Smallest singular value of the task Jacobian that was solved last (selected rows,
    /// actuated and unclamped columns: the actuated Jacobian when no joint was clamped). When
    /// clamping leaves fewer free joints than task rows (e.g. dumbo with its elbow at a limit)
    /// that Jacobian is rank-deficient: σ_min = 0 and the damping is λ_max.
    pub sigma_min: f64,
    /// Damping factor λ used in that solve (0 far from singularities).
    pub damping: f64,
    /// ‖J q̇ − u‖ over the selected rows (m/s): requested but not achieved, scaling included.
    /// Computed without overflow for any finite request; saturated at f64::MAX beyond it.
    pub task_error: f64,
    /// Bit j: joint j is at its velocity limit after scaling.
    pub saturated_joints: u32,
    /// Bit j: joint j was slowed or stopped by its position margin (clamped, task re-solved).
    pub position_limited_joints: u32,
    /// `FLAG_*` bits for this arm.
    pub flags: u32,
}

impl<const N: usize> Default for ArmResult<N> {
    /// Zero velocity, nothing happened.
    fn default() -> Self {
        Self {
            qdot: SVector::zeros(),
            sigma_min: 0.0,
            damping: 0.0,
            task_error: 0.0,
            saturated_joints: 0,
            position_limited_joints: 0,
            flags: 0,
        }
    }
}

/// What happened to the group as a whole.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupReport {
    /// Common velocity scale applied to every arm, in (0, 1] (1 = none; also 1 when the outputs
    /// were zeroed for a non-finite input).
    pub scale: f64,
    /// OR of the arms' `FLAG_*` bits. With `FLAG_NON_FINITE` every arm's result is
    /// [`ArmResult::default`] (zero velocity, all fields 0) except that the arms whose input or
    /// result was non-finite carry the flag.
    pub flags: u32,
}

/// One arm's validated parameters and the constants derived from them.
#[derive(Clone, Debug)]
pub struct ArmResolver<const N: usize> {
    params: ArmParams<N>,
    inv_dt: f64,
    /// rad/s per rad: slope of the allowed speed inside the margin (qd_max / margin).
    margin_slope: SVector<f64, N>,
}

impl<const N: usize> ArmResolver<N> {
    /// Checks the parameters; the error names the first invalid one.
    pub fn new(params: ArmParams<N>) -> Result<Self, Error> {
        const { assert!(N >= 1 && N <= MAX_JOINTS, "an arm has 1 to 32 joints") };
        let p = &params;
        if p.actuated & !all_joints::<N>() != 0 {
            return Err(invalid(
                "actuated",
                format!(
                    "bitmask {:#b} names a joint beyond the arm's {N}",
                    p.actuated
                ),
            ));
        }
        let n_actuated = p.actuated.count_ones() as usize;
        if n_actuated < p.task.count() {
            return Err(invalid(
                "actuated",
                format!(
                    "{n_actuated} actuated joints cannot serve {} task rows ({:?})",
                    p.task.count(),
                    p.task
                ),
            ));
        }
        positive_finite("dt", p.dt)?;
        positive_finite("sigma_threshold", p.sigma_threshold)?;
        positive_finite("lambda_max", p.lambda_max)?;
        if !(p.position_margin >= 0.0 && p.position_margin.is_finite()) {
            return Err(invalid(
                "position_margin",
                format!("must be finite and >= 0 rad, got {}", p.position_margin),
            ));
        }
        for j in 0..N {
            let (lo, hi, vmax) = (p.q_min[j], p.q_max[j], p.qd_max[j]);
            if lo.is_nan() || lo == f64::INFINITY {
                return Err(invalid(format!("q_min[{j}]"), format!("got {lo}")));
            }
            if hi.is_nan() || hi <= lo {
                return Err(invalid(
                    format!("q_max[{j}]"),
                    format!("must be greater than q_min[{j}] = {lo}, got {hi}"),
                ));
            }
            if vmax.is_nan() || vmax <= 0.0 {
                return Err(invalid(
                    format!("qd_max[{j}]"),
                    format!("must be > 0 rad/s, got {vmax}"),
                ));
            }
            if p.actuated & (1 << j) != 0 && 2.0 * p.position_margin >= hi - lo {
                return Err(invalid(
                    "position_margin",
                    format!(
                        "{} rad is not less than half of joint {j}'s range [{lo}, {hi}]",
                        p.position_margin
                    ),
                ));
            }
        }
        if let Some(posture) = &p.posture {
            if !(posture.gain >= 0.0 && posture.gain.is_finite()) {
                return Err(invalid(
                    "posture.gain",
                    format!("must be finite and >= 0 1/s, got {}", posture.gain),
                ));
            }
            for j in 0..N {
                let t = posture.target[j];
                let actuated = p.actuated & (1 << j) != 0;
                if !t.is_finite() || (actuated && !(p.q_min[j] <= t && t <= p.q_max[j])) {
                    return Err(invalid(
                        format!("posture.target[{j}]"),
                        format!(
                            "{t} is not inside [q_min, q_max] = [{}, {}]",
                            p.q_min[j], p.q_max[j]
                        ),
                    ));
                }
            }
        }
        let margin_slope = if p.position_margin > 0.0 {
            p.qd_max / p.position_margin
        } else {
            SVector::repeat(f64::INFINITY)
        };
        Ok(Self {
            inv_dt: 1.0 / p.dt,
            margin_slope,
            params,
        })
    }

    /// The validated parameters.
    pub fn params(&self) -> &ArmParams<N> {
        &self.params
    }

    /// Resolves this arm alone (a group of one; its scale is its own).
    pub fn resolve(&self, input: &ArmInput<N>) -> ArmResult<N> {
        let mut out = [ArmResult::default()];
        // A group of one cannot have mismatched lengths.
        let _ = resolve_group(
            std::slice::from_ref(self),
            std::slice::from_ref(input),
            &mut out,
        );
        let [result] = out;
        result
    }

    /// Velocity box `[lo, hi]` per joint from the position limits (both contain 0).
    pub(crate) fn position_box(&self, q: &SVector<f64, N>) -> (SVector<f64, N>, SVector<f64, N>) {
        let p = &self.params;
        let mut lo = SVector::zeros();
        let mut hi = SVector::zeros();
        for j in 0..N {
            hi[j] = self.toward_limit(j, p.q_max[j] - q[j]);
            lo[j] = -self.toward_limit(j, q[j] - p.q_min[j]);
        }
        (lo, hi)
    }

    /// Largest allowed speed (≥ 0) toward a limit at distance `d` (≤ 0: at or past it): `d/dt`
    /// and `qd_max d / margin`. The latter only binds inside the margin (outside it is ≥ qd_max,
    /// which the scaled velocity never exceeds), so no branch on the margin is needed. The
    /// comparisons (plain minsd/maxsd) also map the NaN of ∞ · 0 (no margin, d = 0) to 0.
    #[inline]
    fn toward_limit(&self, j: usize, d: f64) -> f64 {
        let step = d * self.inv_dt;
        let slope = self.margin_slope[j] * d;
        let v = if step < slope { step } else { slope };
        if v > 0.0 { v } else { 0.0 }
    }

    /// Steps 1–4 of the module docs for `M` task rows: the unscaled joint velocities.
    fn solve<const M: usize>(&self, input: &ArmInput<N>) -> Solved<N>
    where
        SMatrix<f64, M, M>: MinEigenvalue,
    {
        let p = &self.params;
        // Jᵀ of the task rows (N×M): its column dot products give J Jᵀ cheaply.
        // Braked and clamped joints are not free: their rows of `js` are zeroed below.
        let mut js: SMatrix<f64, N, M> = input.jacobian.fixed_rows::<M>(0).transpose();
        // The request less what the clamped joints contribute.
        let mut u: SVector<f64, M> = input.velocity.fixed_rows::<M>(0).into_owned();
        let (lo, hi) = self.position_box(&input.q);
        let q0_all = match &p.posture {
            Some(posture) => (posture.target - input.q) * posture.gain,
            None => SVector::zeros(),
        };

        let mut free = p.actuated;
        let mut fixed = SVector::<f64, N>::zeros();
        let mut limited = 0u32;
        let mut q0 = q0_all;
        let mut sigma_min = 0.0;
        let mut lambda = 0.0;
        let mut qdot = SVector::<f64, N>::zeros();
        let mut scale = 1.0;
        let mut removed = 0u32; // joints whose rows of `js` are already zero
        for _ in 0..=N {
            let mut newly = !free & !removed & all_joints::<N>();
            removed |= newly;
            while newly != 0 {
                let j = newly.trailing_zeros() as usize;
                newly &= newly - 1;
                js.row_mut(j).fill(0.0);
                q0[j] = 0.0;
            }
            let mut a: SMatrix<f64, M, M> = js.tr_mul(&js);
            if !all_finite(a.as_slice()) {
                // J Jᵀ overflowed (Jacobian entries beyond ~1e154): nothing to trust; the
                // caller zeroes the group with FLAG_NON_FINITE.
                qdot = SVector::repeat(f64::NAN);
                break;
            }
            let sigma2 = a.min_eigenvalue().max(0.0);
            sigma_min = sigma2.sqrt();
            let lambda2 = damping_squared(sigma_min, p.sigma_threshold, p.lambda_max);
            lambda = lambda2.sqrt();
            for i in 0..M {
                a[(i, i)] += lambda2;
            }
            let mut r = u;
            if p.posture.is_some() {
                r -= js.tr_mul(&q0);
            }
            qdot = match ldlt_solve(a, r) {
                Some(y) => q0 + js * y + fixed,
                // Only reachable through rounding on an ill-scaled J; the caller zeroes the group.
                None => SVector::repeat(f64::NAN),
            };

            // The boxes apply to the velocity after this arm's speed-limit scale (the group's
            // is no larger, and a smaller scale stays inside a box containing 0): a fast request
            // that scaling slows anyway must not clamp a joint far from its limit.
            scale = self.velocity_scale(&qdot);
            // Most restrictive free joint outside its box: smallest bound / q̇ (in [0, 1)).
            let mut worst: Option<(usize, f64, f64)> = None;
            for j in 0..N {
                if free & (1 << j) == 0 {
                    continue;
                }
                let v = scale * qdot[j];
                let bound = if v > hi[j] {
                    hi[j]
                } else if v < lo[j] {
                    lo[j]
                } else {
                    continue;
                };
                let ratio = bound / v;
                if worst.is_none_or(|(_, r, _)| ratio < r) {
                    worst = Some((j, ratio, bound));
                }
            }
            match worst {
                None => break,
                Some((j, _, bound)) => {
                    // Row j is still the joint's Jacobian column (it was free until now).
                    u -= js.row(j).transpose() * bound;
                    free &= !(1 << j);
                    fixed[j] = bound;
                    limited |= 1 << j;
                }
            }
        }
        // Here every free joint's scaled velocity passed the box test above, and a clamped
        // joint's velocity is exactly its bound (its row of `js` and its q̇₀ are zero).
        Solved {
            qdot,
            scale,
            sigma_min,
            lambda,
            limited,
        }
    }

    fn solve_rows(&self, input: &ArmInput<N>) -> Solved<N> {
        match self.params.task {
            TaskRows::PlanarXy => self.solve::<2>(input),
            TaskRows::Xyz => self.solve::<3>(input),
            TaskRows::Full => self.solve::<6>(input),
        }
    }

    /// Largest scale in (0, 1] keeping every joint within its speed limit.
    fn velocity_scale(&self, qdot: &SVector<f64, N>) -> f64 {
        let mut scale = 1.0f64;
        for j in 0..N {
            let v = qdot[j].abs();
            if v > self.params.qd_max[j] {
                scale = scale.min(self.params.qd_max[j] / v);
            }
        }
        scale
    }

    /// Applies the common scale to the unscaled solve held in `out` and completes the report.
    fn finish(&self, input: &ArmInput<N>, scale: f64, out: &mut ArmResult<N>) {
        let p = &self.params;
        out.qdot *= scale;
        out.saturated_joints = 0;
        for j in 0..N {
            let vmax = p.qd_max[j];
            // The clamp only removes the last ulp of rounding of the limiting joint.
            out.qdot[j] = out.qdot[j].clamp(-vmax, vmax);
            if out.qdot[j].abs() >= vmax * (1.0 - 1e-9) {
                out.saturated_joints |= 1 << j;
            }
        }
        out.task_error = task_error(p.task, &input.jacobian, &out.qdot, &input.velocity);
        out.flags = 0;
        if scale < 1.0 {
            out.flags |= FLAG_SCALED;
        }
        if out.position_limited_joints != 0 {
            out.flags |= FLAG_POSITION_LIMITED;
        }
        if out.damping > 0.0 {
            out.flags |= FLAG_DAMPED;
        }
    }
}

/// Unscaled result of one arm's solve.
struct Solved<const N: usize> {
    qdot: SVector<f64, N>,
    /// This arm's speed-limit scale for `qdot`, in (0, 1].
    scale: f64,
    sigma_min: f64,
    lambda: f64,
    limited: u32,
}

fn positive_finite(parameter: &str, value: f64) -> Result<(), Error> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(invalid(
            parameter,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// Nakamura/Chiaverini damping λ²: 0 at and above the threshold, rising continuously to λ_max²
/// at σ_min = 0.
pub fn damping_squared(sigma_min: f64, sigma_threshold: f64, lambda_max: f64) -> f64 {
    if sigma_min >= sigma_threshold {
        0.0
    } else {
        let r = sigma_min / sigma_threshold;
        lambda_max * lambda_max * (1.0 - r * r)
    }
}

/// Bitmask of all N joints.
const fn all_joints<const N: usize>() -> u32 {
    if N >= 32 { u32::MAX } else { (1 << N) - 1 }
}

/// ‖J q̇ − u‖ over the task rows. Braked joints' q̇ is 0, so the full columns can be used.
pub(crate) fn task_error<const N: usize>(
    task: TaskRows,
    jacobian: &SMatrix<f64, 6, N>,
    qdot: &SVector<f64, N>,
    velocity: &Vector6<f64>,
) -> f64 {
    fn norm<const M: usize>(residual: SVector<f64, M>) -> f64 {
        let plain = residual.norm();
        if plain.is_finite() {
            return plain;
        }
        // ‖u‖² overflows from |u| ≈ 1.3e154 on. A NaN means J q̇ itself overflowed both
        // ways: the error is beyond any number too.
        let n = finite::norm(residual.as_slice());
        if n.is_nan() {
            f64::MAX
        } else {
            finite::saturate(n)
        }
    }
    match task {
        TaskRows::PlanarXy => {
            norm(jacobian.fixed_rows::<2>(0) * qdot - velocity.fixed_rows::<2>(0))
        }
        TaskRows::Xyz => norm(jacobian.fixed_rows::<3>(0) * qdot - velocity.fixed_rows::<3>(0)),
        TaskRows::Full => norm(jacobian * qdot - velocity),
    }
}

/// Resolves all the arms one planner drives: `inputs[i]` for `arms[i]` into `out[i]`, with one
/// common velocity scale for the whole group.
///
/// A non-finite input (or result, or a J Jᵀ that overflows) of any arm zeroes every output of
/// the group and sets [`FLAG_NON_FINITE`] (in the report and on that arm): stopping only one
/// arm of a formation would break it. Slices of different lengths are an error (every output zeroed).
///
/// Example: the dumbo experiment, both arms with only joints 2 and 4 (bits 1 and 3) actuated
/// and the planar x, y task.
/// ```
/// use dualarm_math::resolution::*;
/// use nalgebra::{SMatrix, SVector, Vector3};
///
/// let deg = std::f64::consts::PI / 180.0;
/// let params = ArmParams::<7> {
///     task: TaskRows::PlanarXy,
///     actuated: (1 << 1) | (1 << 3),
///     q_min: SVector::repeat(-120.0 * deg),
///     q_max: SVector::repeat(120.0 * deg),
///     qd_max: SVector::repeat(20.0 * deg),
///     position_margin: 2.0 * deg,
///     dt: 0.01,
///     sigma_threshold: 0.02,
///     lambda_max: 0.02,
///     posture: None,
/// };
/// let arms = [ArmResolver::new(params.clone())?, ArmResolver::new(params)?];
/// // Jacobians and joints come from EE_STATE; these are placeholders.
/// let mut jac = SMatrix::<f64, 6, 7>::zeros();
/// jac[(0, 1)] = 0.7;
/// jac[(1, 3)] = 0.4;
/// let q = SVector::<f64, 7>::zeros();
/// let inputs = [
///     ArmInput::new(jac, q, Vector3::new(0.01, 0.02, 0.0)),
///     ArmInput::new(jac, q, Vector3::new(-0.01, 0.02, 0.0)),
/// ];
/// let mut out = [ArmResult::default(), ArmResult::default()];
/// let report = resolve_group(&arms, &inputs, &mut out)?;
/// assert_eq!(report.scale, 1.0);
/// assert_eq!(out[0].qdot[0], 0.0); // braked
/// assert!(out[1].task_error < 1e-12);
/// # Ok::<(), Error>(())
/// ```
pub fn resolve_group<const N: usize>(
    arms: &[ArmResolver<N>],
    inputs: &[ArmInput<N>],
    out: &mut [ArmResult<N>],
) -> Result<GroupReport, Error> {
    out.fill(ArmResult::default());
    if arms.len() != inputs.len() || arms.len() != out.len() {
        return Err(Error::LengthMismatch {
            arms: arms.len(),
            inputs: inputs.len(),
            outputs: out.len(),
        });
    }
    if inputs.iter().any(|i| !i.is_finite()) {
        for (o, input) in out.iter_mut().zip(inputs) {
            if !input.is_finite() {
                o.flags = FLAG_NON_FINITE;
            }
        }
        return Ok(GroupReport {
            scale: 1.0,
            flags: FLAG_NON_FINITE,
        });
    }

    // Solve every arm unscaled into `out`, then apply the common scale.
    let mut scale = 1.0f64;
    for ((arm, input), o) in arms.iter().zip(inputs).zip(out.iter_mut()) {
        let s = arm.solve_rows(input);
        scale = scale.min(s.scale);
        o.qdot = s.qdot;
        o.sigma_min = s.sigma_min;
        o.damping = s.lambda;
        o.position_limited_joints = s.limited;
    }
    let bad_result = |o: &ArmResult<N>| {
        !(all_finite(o.qdot.as_slice()) && o.sigma_min.is_finite() && o.damping.is_finite())
    };
    if out.iter().any(bad_result) {
        for o in out.iter_mut() {
            let bad = bad_result(o);
            *o = ArmResult::default();
            if bad {
                o.flags = FLAG_NON_FINITE;
            }
        }
        return Ok(GroupReport {
            scale: 1.0,
            flags: FLAG_NON_FINITE,
        });
    }
    let mut flags = 0;
    for ((arm, input), o) in arms.iter().zip(inputs).zip(out.iter_mut()) {
        arm.finish(input, scale, o);
        flags |= o.flags;
    }
    Ok(GroupReport { scale, flags })
}

/// No NaN or infinity. Bitwise and branch-free so that it vectorises: the exponent field is all
/// ones exactly for a non-finite value, and then adding one to it carries into the sign bit.
#[inline(always)]
pub(crate) fn all_finite(xs: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    const EXPONENT_ONE: u64 = 0x0010_0000_0000_0000;
    let carry = xs.iter().fold(0u64, |acc, x| {
        acc | ((x.to_bits() & EXPONENT) + EXPONENT_ONE)
    });
    carry >> 63 == 0
}

/// Solves `a x = b` for a symmetric positive definite `a` (LDLᵀ: one division per row, no
/// square root); `None` if `a` is not numerically positive definite.
fn ldlt_solve<const M: usize>(
    mut a: SMatrix<f64, M, M>,
    mut b: SVector<f64, M>,
) -> Option<SVector<f64, M>> {
    // Strict lower triangle of `a` becomes L (unit diagonal), `inv_d` the inverse of D.
    let mut inv_d = SVector::<f64, M>::zeros();
    for j in 0..M {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)] * a[(k, k)];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        a[(j, j)] = d;
        inv_d[j] = 1.0 / d;
        for i in j + 1..M {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)] * a[(k, k)];
            }
            a[(i, j)] = s * inv_d[j];
        }
    }
    for i in 0..M {
        for k in 0..i {
            b[i] -= a[(i, k)] * b[k];
        }
    }
    for i in (0..M).rev() {
        b[i] *= inv_d[i];
        for k in i + 1..M {
            b[i] -= a[(k, i)] * b[k];
        }
    }
    Some(b)
}

/// Smallest eigenvalue of a symmetric positive semi-definite m×m matrix (J Jᵀ): a closed form for
/// m = 2, Newton on the characteristic cubic with a Jacobi fallback for m = 3, Jacobi for m = 6.
/// The error is within tens of ulps of ‖J Jᵀ‖ or 1e-12 relative (σ_min of an exactly singular J
/// comes out ≲ 1e-7).
trait MinEigenvalue {
    fn min_eigenvalue(&self) -> f64;
}

impl MinEigenvalue for Matrix2<f64> {
    fn min_eigenvalue(&self) -> f64 {
        let (a, b, c) = (self[(0, 0)], self[(0, 1)], self[(1, 1)]);
        let mean = 0.5 * (a + c);
        let max = mean + (0.25 * (a - c) * (a - c) + b * b).sqrt();
        // det / λ_max avoids the cancellation of mean − radius for a small λ_min.
        if max > 0.0 {
            (a * c - b * b) / max
        } else {
            0.0
        }
    }
}

impl MinEigenvalue for Matrix3<f64> {
    fn min_eigenvalue(&self) -> f64 {
        let m = self;
        let (a, b, c) = (m[(0, 0)], m[(1, 1)], m[(2, 2)]);
        let (d, e, f) = (m[(0, 1)], m[(0, 2)], m[(1, 2)]);
        // Characteristic polynomial p(x) = x³ − c2 x² + c1 x − c0 (invariants of the matrix).
        let c2 = a + b + c;
        let c1 = a * b - d * d + a * c - e * e + b * c - f * f;
        let c0 = a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e);
        if c2 <= 0.0 {
            return 0.0;
        }
        // Newton from 0: on [0, λ_min] p is increasing and concave (λ_min ≤ c2/3), so the
        // iterates rise monotonically to λ_min without overshooting.
        let mut x = 0.0f64;
        for _ in 0..NEWTON_ITERATIONS {
            let p = ((x - c2) * x + c1) * x - c0;
            let slope = (3.0 * x - 2.0 * c2) * x + c1;
            if slope.is_nan() || slope <= 0.0 {
                break;
            }
            let step = -p / slope;
            // Quadratic convergence: after a step below 1e-9 x the error is far below an ulp,
            // so take it and stop (a step ≤ 0 means p ≥ 0: λ_min is 0 within rounding).
            if step <= 1e-9 * x {
                // The root's rounding error is about ε c2³ / p'(λ_min). Accept it when that is
                // within 64 ulps of ‖A‖ or 1e-12 relative; otherwise the two smallest
                // eigenvalues cluster near 0 (a double singularity) and Jacobi does better.
                let error = f64::EPSILON * c2 * c2 * c2 / slope;
                if error <= 64.0 * f64::EPSILON * c2 || error <= 1e-12 * x {
                    return (x + step).max(0.0);
                }
                break;
            }
            x += step;
            // λ_min ≤ c2/3: beyond it rounding has misled the iteration (tiny c1, c0).
            if x > c2 / 3.0 {
                break;
            }
        }
        jacobi_min_eigenvalue(*m)
    }
}

/// Newton iterations allowed before falling back to Jacobi (5–7 are typical from 0).
const NEWTON_ITERATIONS: usize = 40;

impl MinEigenvalue for Matrix6<f64> {
    fn min_eigenvalue(&self) -> f64 {
        jacobi_min_eigenvalue(*self)
    }
}

/// Cyclic Jacobi sweeps (eigenvalues only, bounded: 6×6 converges in well under 10 sweeps).
fn jacobi_min_eigenvalue<const M: usize>(mut a: SMatrix<f64, M, M>) -> f64 {
    const MAX_SWEEPS: usize = 30;
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..M {
            for q in p + 1..M {
                let apq = a[(p, q)];
                // Negligible against the diagonal: the usual relative-accuracy criterion.
                if apq == 0.0 || apq.abs() <= f64::EPSILON * (a[(p, p)] * a[(q, q)]).abs().sqrt() {
                    continue;
                }
                rotated = true;
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                a[(p, p)] -= t * apq;
                a[(q, q)] += t * apq;
                a[(p, q)] = 0.0;
                a[(q, p)] = 0.0;
                for r in 0..M {
                    if r != p && r != q {
                        let (arp, arq) = (a[(r, p)], a[(r, q)]);
                        a[(r, p)] = c * arp - s * arq;
                        a[(p, r)] = a[(r, p)];
                        a[(r, q)] = s * arp + c * arq;
                        a[(q, r)] = a[(r, q)];
                    }
                }
            }
        }
        if !rotated {
            break;
        }
    }
    a.diagonal().min()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// J Jᵀ for a random M×7 J with singular values drawn to cover well conditioned, clustered,
    /// near-singular and exactly singular cases.
    fn random_gram<const M: usize>(rng: &mut StdRng) -> SMatrix<f64, M, M> {
        let q = DMatrix::<f64>::from_fn(M, M, |_, _| rng.random_range(-1.0..1.0))
            .qr()
            .q();
        let w = DMatrix::<f64>::from_fn(7, M, |_, _| rng.random_range(-1.0..1.0))
            .qr()
            .q();
        let base = rng.random_range(0.0..2.0);
        let s = DMatrix::<f64>::from_fn(M, 1, |_, _| match rng.random_range(0..5) {
            0 => 0.0,
            1 => base,
            2 => base * (1.0 + rng.random_range(-1e-6..1e-6)),
            3 => rng.random_range(0.0..0.05),
            _ => rng.random_range(0.0..2.0),
        });
        let j = q * DMatrix::from_diagonal(&s.column(0)) * w.transpose();
        let a = &j * j.transpose();
        SMatrix::from_fn(|r, c| a[(r, c)])
    }

    fn check<const M: usize>()
    where
        SMatrix<f64, M, M>: MinEigenvalue,
    {
        let mut rng = StdRng::seed_from_u64(M as u64);
        // Fewer 6×6 cases: the debug-build reference eigen-solve is slow.
        let cases = if M == 6 { 2_000 } else { 20_000 };
        for case in 0..cases {
            let a = random_gram::<M>(&mut rng);
            let want = DMatrix::from_fn(M, M, |r, c| a[(r, c)])
                .symmetric_eigenvalues()
                .min();
            let got = a.min_eigenvalue();
            let tol = 64.0 * f64::EPSILON * a.norm() + 4e-12 * want.abs();
            assert!(
                (got - want).abs() <= tol,
                "case {case}: {got} vs {want} for {a:?}"
            );
        }
    }

    #[test]
    fn min_eigenvalue_2() {
        check::<2>();
    }

    #[test]
    fn min_eigenvalue_3() {
        check::<3>();
    }

    #[test]
    fn min_eigenvalue_6() {
        check::<6>();
    }
}
