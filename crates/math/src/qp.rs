//! A small dense strictly convex QP, `min ½ yᵀy + cᵀy  s.t.  A y ≥ b`, by the dual active-set
//! method of Goldfarb & Idnani (1983) for an identity Hessian (callers scale their variables to
//! make it so).
//!
//! # Layout
//! [`DualActiveSet`] owns every buffer (sized once by [`DualActiveSet::new`], nothing allocated
//! per solve); [`DualActiveSet::solve`] takes the rows of `A` (row-major), `b` and `c` and writes
//! `y`; [`DualActiveSet::active`] lists the constraints active at the solution.
//!
//! # Why this method
//! It starts at the unconstrained minimum `y = −c` and only ever adds a violated constraint (or
//! drops one whose multiplier would turn negative), keeping the factorisation `J`, `R` of the
//! active set up to date with Givens rotations: when no constraint is violated it does nothing
//! at all and returns the unconstrained minimum exactly, and each active constraint costs one
//! O(n²) update. Joint resolution's problems are tiny (n ≤ ~20 variables, a few active rows out
//! of a few dozen), so this is a few hundred nanoseconds to a few microseconds; an
//! interior-point solver (e.g. `clarabel`) needs tens of iterations with a sparse factorisation
//! each, allocates its problem data per call and never returns the unconstrained minimum
//! bit-for-bit. Infeasibility is detected (no step can reduce a violation), not guessed.

/// Why a solve did not produce a solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum QpError {
    /// The constraints admit no point (`y` holds the last iterate).
    #[error("the constraints are infeasible")]
    Infeasible,
    /// More iterations than the bound (never expected: a safeguard against cycling).
    #[error("iteration limit reached")]
    IterationLimit,
    /// More variables or rows than the buffers were made for, or slices of the wrong length.
    #[error("problem larger than the solver's buffers or mis-sized slices")]
    Capacity,
}

/// Buffers and state of the dual active-set method (see the module docs).
#[derive(Debug, Clone)]
pub struct DualActiveSet {
    max_vars: usize,
    max_rows: usize,
    /// n×n, row-major: J = Q of the active rows' QR (orthogonal).
    j: Vec<f64>,
    /// n×n, row-major, upper triangular in its first `q` columns.
    r: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rr: Vec<f64>,
    /// Multipliers of the active constraints, then the one being added.
    u: Vec<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
}

/// Relative size below which a step or a pivot counts as zero.
const EPS: f64 = 1e-13;

impl DualActiveSet {
    /// Buffers for up to `max_vars` variables and `max_rows` constraints.
    pub fn new(max_vars: usize, max_rows: usize) -> Self {
        Self {
            max_vars,
            max_rows,
            j: vec![0.0; max_vars * max_vars],
            r: vec![0.0; max_vars * max_vars],
            d: vec![0.0; max_vars],
            z: vec![0.0; max_vars],
            rr: vec![0.0; max_vars],
            u: vec![0.0; max_vars + 1],
            active: Vec::with_capacity(max_vars),
            is_active: vec![false; max_rows],
        }
    }

    /// Indices of the constraints active at the last solution.
    pub fn active(&self) -> &[usize] {
        &self.active
    }

    /// Solves `min ½‖y‖² + cᵀy` subject to `rows[i]·y ≥ b[i]` for the `b.len()` rows (row i is
    /// `rows[i n .. (i + 1) n]`, `n = c.len()`). A row is violated when its slack is below
    /// `−tolerance`. Returns the number of iterations.
    pub fn solve(
        &mut self,
        c: &[f64],
        rows: &[f64],
        b: &[f64],
        y: &mut [f64],
        tolerance: f64,
    ) -> Result<usize, QpError> {
        let n = c.len();
        let m = b.len();
        if n > self.max_vars || m > self.max_rows || rows.len() != n * m || y.len() != n {
            return Err(QpError::Capacity);
        }
        // Unconstrained minimum, J = I, nothing active.
        for (yi, ci) in y.iter_mut().zip(c) {
            *yi = -ci;
        }
        self.j[..n * n].fill(0.0);
        for i in 0..n {
            self.j[i * n + i] = 1.0;
        }
        self.r[..n * n].fill(0.0);
        self.active.clear();
        self.is_active[..m].fill(false);
        let mut r_norm = 1.0f64;
        let row = |i: usize| &rows[i * n..(i + 1) * n];
        let slack = |y: &[f64], i: usize| dot(row(i), y) - b[i];
        let max_iterations = 4 * (m + n) + 10;
        let mut iterations = 0;
        loop {
            // Step 1: the most violated inactive constraint.
            let mut p = None;
            let mut worst = -tolerance;
            for i in 0..m {
                if !self.is_active[i] {
                    let s = slack(y, i);
                    if s < worst {
                        worst = s;
                        p = Some(i);
                    }
                }
            }
            let Some(p) = p else {
                return Ok(iterations);
            };
            let np = row(p);
            let mut u_new = 0.0;
            // Step 2: move towards satisfying p, dropping constraints that block it.
            loop {
                iterations += 1;
                if iterations > max_iterations {
                    return Err(QpError::IterationLimit);
                }
                let q = self.active.len();
                // d = Jᵀ n⁺, z = J₂ d₂ (primal direction), r = R⁻¹ d₁ (dual direction).
                for k in 0..n {
                    let mut s = 0.0;
                    for (i, npi) in np.iter().enumerate() {
                        s += self.j[i * n + k] * npi;
                    }
                    self.d[k] = s;
                }
                for i in 0..n {
                    let mut s = 0.0;
                    for k in q..n {
                        s += self.j[i * n + k] * self.d[k];
                    }
                    self.z[i] = s;
                }
                for i in (0..q).rev() {
                    let mut s = self.d[i];
                    for k in i + 1..q {
                        s -= self.r[i * n + k] * self.rr[k];
                    }
                    self.rr[i] = s / self.r[i * n + i];
                }
                // Partial (dual) step: the first multiplier to reach zero.
                let mut t1 = f64::INFINITY;
                let mut drop = None;
                for k in 0..q {
                    if self.rr[k] > 0.0 {
                        let t = self.u[k] / self.rr[k];
                        if t < t1 {
                            t1 = t;
                            drop = Some(k);
                        }
                    }
                }
                // Full (primal) step: satisfy p exactly.
                let zz = dot(&self.z[..n], &self.z[..n]);
                let t2 = if zz > EPS * EPS * dot(np, np) {
                    -slack(y, p) / dot(&self.z[..n], np)
                } else {
                    f64::INFINITY
                };
                let t = t1.min(t2);
                if !t.is_finite() {
                    return Err(QpError::Infeasible);
                }
                for k in 0..q {
                    self.u[k] -= t * self.rr[k];
                }
                u_new += t;
                if t2.is_finite() {
                    for (yi, zi) in y.iter_mut().zip(&self.z[..n]) {
                        *yi += t * zi;
                    }
                }
                if t == t2 {
                    // Add p: rotate d so that only its first q + 1 entries remain.
                    if !self.add_column(n, q, &mut r_norm) {
                        // p is (numerically) dependent on the active rows: no progress possible.
                        return Err(QpError::Infeasible);
                    }
                    self.u[q] = u_new;
                    self.active.push(p);
                    self.is_active[p] = true;
                    break;
                }
                // Drop the blocking constraint and try p again from the new point.
                let k = drop.expect("a finite partial step names its constraint");
                self.is_active[self.active[k]] = false;
                self.drop_column(n, k);
            }
        }
    }

    /// Givens rotations zeroing d[q+1..n] (applied to J's columns), then R's column q = d[..=q].
    fn add_column(&mut self, n: usize, q: usize, r_norm: &mut f64) -> bool {
        for jcol in (q + 1..n).rev() {
            let (mut cc, mut ss) = (self.d[jcol - 1], self.d[jcol]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            self.d[jcol] = 0.0;
            cc /= h;
            ss /= h;
            if cc < 0.0 {
                cc = -cc;
                ss = -ss;
                self.d[jcol - 1] = -h;
            } else {
                self.d[jcol - 1] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in 0..n {
                let t1 = self.j[k * n + jcol - 1];
                let t2 = self.j[k * n + jcol];
                let a = t1 * cc + t2 * ss;
                self.j[k * n + jcol - 1] = a;
                self.j[k * n + jcol] = xny * (t1 + a) - t2;
            }
        }
        for i in 0..=q {
            self.r[i * n + q] = self.d[i];
        }
        let pivot = self.d[q].abs();
        *r_norm = r_norm.max(pivot);
        pivot > EPS * *r_norm
    }

    /// Removes active constraint k: R's column k goes, Givens rotations restore R's triangle
    /// (applied to J's columns too).
    fn drop_column(&mut self, n: usize, k: usize) {
        let q = self.active.len();
        for i in k..q - 1 {
            self.u[i] = self.u[i + 1];
            self.active[i] = self.active[i + 1];
            for row in 0..n {
                self.r[row * n + i] = self.r[row * n + i + 1];
            }
        }
        self.active.pop();
        self.u[q - 1] = self.u[q];
        for row in 0..n {
            self.r[row * n + q - 1] = 0.0;
        }
        let q = q - 1;
        for jj in k..q {
            let (mut cc, mut ss) = (self.r[jj * n + jj], self.r[(jj + 1) * n + jj]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            cc /= h;
            ss /= h;
            self.r[(jj + 1) * n + jj] = 0.0;
            if cc < 0.0 {
                self.r[jj * n + jj] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                self.r[jj * n + jj] = h;
            }
            let xny = ss / (1.0 + cc);
            for col in jj + 1..q {
                let t1 = self.r[jj * n + col];
                let t2 = self.r[(jj + 1) * n + col];
                let a = t1 * cc + t2 * ss;
                self.r[jj * n + col] = a;
                self.r[(jj + 1) * n + col] = xny * (t1 + a) - t2;
            }
            for row in 0..n {
                let t1 = self.j[row * n + jj];
                let t2 = self.j[row * n + jj + 1];
                let a = t1 * cc + t2 * ss;
                self.j[row * n + jj] = a;
                self.j[row * n + jj + 1] = xny * (a + t1) - t2;
            }
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// The optimum by enumerating every active set: the point of the smallest objective among
    /// the KKT points of equality subsets that are primal feasible.
    fn brute_force(c: &[f64], rows: &[f64], b: &[f64]) -> Option<(DVector<f64>, f64)> {
        let n = c.len();
        let m = b.len();
        let a = DMatrix::from_row_slice(m, n, rows);
        let mut best: Option<(DVector<f64>, f64)> = None;
        for mask in 0u32..(1 << m) {
            let set: Vec<usize> = (0..m).filter(|i| mask & (1 << i) != 0).collect();
            if set.len() > n {
                continue;
            }
            // min ½|y|² + cᵀy s.t. A_S y = b_S: y = −c + A_Sᵀ λ, A_S A_Sᵀ λ = b_S + A_S c.
            let a_s = DMatrix::from_fn(set.len(), n, |i, k| a[(set[i], k)]);
            let cv = DVector::from_column_slice(c);
            let y = if set.is_empty() {
                -cv.clone()
            } else {
                let gram = &a_s * a_s.transpose();
                let rhs = DVector::from_fn(set.len(), |i, _| b[set[i]]) + &a_s * &cv;
                let Some(lambda) = gram.clone().lu().solve(&rhs) else {
                    continue;
                };
                if (&gram * &lambda - &rhs).norm() > 1e-9 {
                    continue;
                }
                -cv.clone() + a_s.transpose() * lambda
            };
            if (0..m).all(|i| a.row(i).dot(&y.transpose()) >= b[i] - 1e-9) {
                let f = 0.5 * y.dot(&y) + cv.dot(&y);
                if best.as_ref().is_none_or(|(_, bf)| f < *bf) {
                    best = Some((y, f));
                }
            }
        }
        best
    }

    #[test]
    fn matches_enumeration_of_active_sets() {
        let mut rng = StdRng::seed_from_u64(7);
        let mut qp = DualActiveSet::new(6, 10);
        let (mut solved, mut infeasible) = (0, 0);
        for case in 0..3000 {
            let n = rng.random_range(1..=5);
            let m = rng.random_range(0..=8);
            let c: Vec<f64> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
            let mut rows: Vec<f64> = (0..n * m).map(|_| rng.random_range(-1.0..1.0)).collect();
            // Some duplicated and some parallel rows: degenerate active sets.
            if m >= 2 && rng.random_bool(0.3) {
                let (first, rest) = rows.split_at_mut(n);
                rest[..n].copy_from_slice(first);
            }
            let b: Vec<f64> = (0..m).map(|_| rng.random_range(-1.5..1.0)).collect();
            let mut y = vec![0.0; n];
            let got = qp.solve(&c, &rows, &b, &mut y, 1e-12);
            match (got, brute_force(&c, &rows, &b)) {
                (Ok(_), Some((want, _))) => {
                    solved += 1;
                    let err = (DVector::from_column_slice(&y) - &want).norm();
                    assert!(err < 1e-8, "case {case}: {y:?} vs {want}");
                    for &i in qp.active() {
                        let s: f64 = rows[i * n..(i + 1) * n]
                            .iter()
                            .zip(&y)
                            .map(|(a, y)| a * y)
                            .sum();
                        assert!(
                            (s - b[i]).abs() < 1e-9,
                            "case {case}: active row {i} not tight"
                        );
                    }
                }
                (Err(QpError::Infeasible), None) => infeasible += 1,
                (got, want) => panic!("case {case}: solver {got:?}, enumeration {want:?}"),
            }
        }
        assert!(
            solved > 2000 && infeasible > 20,
            "{solved} solved, {infeasible} infeasible"
        );
    }

    #[test]
    fn unconstrained_minimum_is_exact_when_nothing_is_violated() {
        let mut qp = DualActiveSet::new(3, 2);
        let c = [0.1, -0.2, 1.0 / 3.0];
        let rows = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let b = [-1.0, -1.0];
        let mut y = [9.0; 3];
        assert_eq!(qp.solve(&c, &rows, &b, &mut y, 0.0), Ok(0));
        assert_eq!(y, [-0.1, 0.2, -1.0 / 3.0]);
        assert!(qp.active().is_empty());
        assert_eq!(
            qp.solve(&c, &rows, &b, &mut [0.0; 2], 0.0),
            Err(QpError::Capacity)
        );
    }
}
