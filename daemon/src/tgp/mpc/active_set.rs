//! The dual active-set QP solver (Goldfarb and Idnani 1983) that solves
//! the MPC's QPs first; clarabel is its fallback.

/// One constraint row `a^T x <= b` with at most four non-zeros.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SparseRow {
    pub(super) index: [usize; 4],
    pub(super) value: [f64; 4],
    pub(super) len: usize,
    pub(super) b: f64,
}

impl SparseRow {
    pub(super) fn push(&mut self, index: usize, value: f64) {
        if value != 0.0 {
            self.index[self.len] = index;
            self.value[self.len] = value;
            self.len += 1;
        }
    }

    pub(super) fn dot(&self, x: &[f64]) -> f64 {
        let mut s = 0.0;
        for k in 0..self.len {
            s += self.value[k] * x[self.index[k]];
        }
        s
    }
}

/// Why the dual active-set method gave up (the caller falls back to the
/// interior-point solver).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum DualQpFailure {
    /// The Hessian is not numerically positive definite.
    NotPositiveDefinite,
    /// No step can satisfy the chosen violated row: the QP is infeasible
    /// (or degenerate beyond what this method resolves).
    Infeasible,
    /// The iteration limit.
    IterationLimit,
}

/// Dense dual active-set QP solver (Goldfarb and Idnani 1983, the method
/// of quadprog) for `min 0.5 x^T G x + g^T x  s.t.  a_i^T x <= b_i`, with G
/// positive definite.
///
/// It starts at the unconstrained minimiser and adds the most violated row
/// at a time (dropping rows whose multiplier would turn negative), so its
/// work grows with the number of active rows only: the MPC's QPs have a
/// few (action bounds while swerving, the trust region near an obstacle's
/// core) out of hundreds. The result is the exact optimum up to rounding.
/// State: `J = L^-T Q` (G = L L^T) with `J^T N = [R; 0]` for the active
/// normals N; both updated by Givens rotations.
///
/// # Real-time
/// All buffers are sized in `new`; `solve` does not allocate.
#[derive(Debug)]
pub(super) struct DualActiveSet {
    pub(super) n: usize,
    /// Column-major n x n scratch: the Cholesky factor, then J.
    pub(super) l: Vec<f64>,
    pub(super) j: Vec<f64>,
    /// Column-major n x n, upper triangular in its leading q x q block.
    pub(super) r: Vec<f64>,
    /// Active rows (indices into the row list) and their multipliers.
    pub(super) active: Vec<usize>,
    pub(super) u: Vec<f64>,
    pub(super) is_active: Vec<bool>,
    pub(super) d: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) rv: Vec<f64>,
    /// Iterations (rows added or dropped) of the last solve.
    pub(super) iterations: u32,
}

impl DualActiveSet {
    pub(super) fn new(n: usize, max_rows: usize) -> Self {
        Self {
            n,
            l: vec![0.0; n * n],
            j: vec![0.0; n * n],
            r: vec![0.0; n * n],
            active: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            is_active: vec![false; max_rows],
            d: vec![0.0; n],
            z: vec![0.0; n],
            rv: vec![0.0; n],
            iterations: 0,
        }
    }

    /// Factorises `g_dense` (column-major n x n, symmetric, zero outside
    /// `band` sub-diagonals, which the Cholesky factor keeps) and sets
    /// `J = L^-T`.
    pub(super) fn factor(&mut self, g_dense: &[f64], band: usize) -> Result<(), DualQpFailure> {
        let n = self.n;
        let l = &mut self.l;
        l.copy_from_slice(g_dense);
        // Banded Cholesky, lower triangle (column-major: l[c * n + r]).
        for c in 0..n {
            let k0 = c.saturating_sub(band);
            let mut diag = l[c * n + c];
            for k in k0..c {
                diag -= l[k * n + c] * l[k * n + c];
            }
            if !(diag > 0.0 && diag.is_finite()) {
                return Err(DualQpFailure::NotPositiveDefinite);
            }
            let diag = diag.sqrt();
            l[c * n + c] = diag;
            for r in c + 1..n.min(c + band + 1) {
                let mut v = l[c * n + r];
                for k in r.saturating_sub(band).max(k0)..c {
                    v -= l[k * n + r] * l[k * n + c];
                }
                l[c * n + r] = v / diag;
            }
        }
        // J = L^-T, i.e. (L^-1)[i][k] = J[k][i], stored at j[i * n + k].
        // Column k of L^-1 by forward substitution of L y = e_k.
        let j = &mut self.j;
        j.fill(0.0);
        for k in 0..n {
            for i in k..n {
                let mut v = if i == k { 1.0 } else { 0.0 };
                for m in k.max(i.saturating_sub(band))..i {
                    v -= l[m * n + i] * j[m * n + k];
                }
                j[i * n + k] = v / l[i * n + i];
            }
        }
        Ok(())
    }

    /// Solves the QP for the factorised G: gradient `g`, rows `rows`;
    /// the minimiser goes to `x`.
    pub(super) fn solve(
        &mut self,
        g: &[f64],
        rows: &[SparseRow],
        x: &mut [f64],
        max_iterations: u32,
    ) -> Result<(), DualQpFailure> {
        let n = self.n;
        self.iterations = 0;
        self.active.clear();
        self.u.clear();
        for a in &mut self.is_active[..rows.len()] {
            *a = false;
        }
        // Unconstrained minimiser x = -J J^T g.
        for c in 0..n {
            let col = &self.j[c * n..(c + 1) * n];
            self.d[c] = col.iter().zip(g).map(|(a, b)| a * b).sum();
        }
        x.fill(0.0);
        for c in 0..n {
            let dc = self.d[c];
            let col = &self.j[c * n..(c + 1) * n];
            for (xi, jc) in x.iter_mut().zip(col) {
                *xi -= jc * dc;
            }
        }
        let tol = 1e-12;
        loop {
            // Step 1: the most violated inactive row.
            let mut worst = -tol;
            let mut p = usize::MAX;
            for (i, row) in rows.iter().enumerate() {
                if self.is_active[i] {
                    continue;
                }
                let slack = row.b - row.dot(x);
                if slack < worst {
                    worst = slack;
                    p = i;
                }
            }
            if p == usize::MAX {
                return Ok(());
            }
            let row = rows[p];
            let mut slack = worst;
            // Multiplier of the row being added.
            let mut u_p = 0.0;
            loop {
                self.iterations += 1;
                if self.iterations > max_iterations {
                    return Err(DualQpFailure::IterationLimit);
                }
                let q = self.active.len();
                // d = J^T n_p with the GI normal n_p = -a_p.
                for c in 0..n {
                    let col = &self.j[c * n..(c + 1) * n];
                    let mut v = 0.0;
                    for k in 0..row.len {
                        v -= row.value[k] * col[row.index[k]];
                    }
                    self.d[c] = v;
                }
                // Primal direction z = J2 d2, dual direction r = R^-1 d1.
                self.z.fill(0.0);
                let mut d2 = 0.0;
                let mut dd = 0.0;
                for c in 0..n {
                    let dc = self.d[c];
                    dd += dc * dc;
                    if c >= q {
                        d2 += dc * dc;
                        let col = &self.j[c * n..(c + 1) * n];
                        for (zi, jc) in self.z.iter_mut().zip(col) {
                            *zi += jc * dc;
                        }
                    }
                }
                for i in (0..q).rev() {
                    let mut v = self.d[i];
                    for k in i + 1..q {
                        v -= self.r[k * n + i] * self.rv[k];
                    }
                    self.rv[i] = v / self.r[i * n + i];
                }
                // Partial (dual) step length: the first active multiplier
                // to reach zero.
                let mut t1 = f64::INFINITY;
                let mut drop = usize::MAX;
                for i in 0..q {
                    if self.rv[i] > 0.0 {
                        let t = self.u[i] / self.rv[i];
                        if t < t1 {
                            t1 = t;
                            drop = i;
                        }
                    }
                }
                // Full step length: the row becomes satisfied (z^T n_p = |d2|^2).
                let primal = d2 > 1e-14 * dd;
                let t2 = if primal { -slack / d2 } else { f64::INFINITY };
                let t = t1.min(t2);
                if !t.is_finite() {
                    return Err(DualQpFailure::Infeasible);
                }
                for i in 0..q {
                    self.u[i] -= t * self.rv[i];
                }
                u_p += t;
                if primal {
                    for (xi, zi) in x.iter_mut().zip(&self.z) {
                        *xi += t * zi;
                    }
                }
                if primal && t2 <= t1 {
                    self.add(p, u_p);
                    break;
                }
                self.drop(drop);
                slack = row.b - row.dot(x);
                if slack >= -tol {
                    // Satisfied by the partial steps alone (rounding when
                    // t1 ~ t2): add it if it is independent of the active
                    // rows and carries a multiplier, else leave it.
                    self.d_for(&row);
                    let q = self.active.len();
                    let d2: f64 = self.d[q..].iter().map(|v| v * v).sum();
                    let dd: f64 = self.d.iter().map(|v| v * v).sum();
                    if u_p > 0.0 && d2 > 1e-14 * dd {
                        self.add(p, u_p);
                    }
                    break;
                }
            }
        }
    }

    /// d = J^T n_p for `row` (after J changed).
    pub(super) fn d_for(&mut self, row: &SparseRow) {
        let n = self.n;
        for c in 0..n {
            let col = &self.j[c * n..(c + 1) * n];
            let mut v = 0.0;
            for k in 0..row.len {
                v -= row.value[k] * col[row.index[k]];
            }
            self.d[c] = v;
        }
    }

    /// Adds row `p` (its `d = J^T n_p` in `self.d`) with multiplier `u_p`.
    pub(super) fn add(&mut self, p: usize, u_p: f64) {
        let n = self.n;
        let q = self.active.len();
        // Rotate columns q.. of J so that d[q+1..] = 0.
        for c in (q + 1..n).rev() {
            let (a, b) = (self.d[c - 1], self.d[c]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (cs, sn) = (a / h, b / h);
            self.d[c - 1] = h;
            self.d[c] = 0.0;
            let (left, right) = self.j.split_at_mut(c * n);
            let jl = &mut left[(c - 1) * n..];
            let jr = &mut right[..n];
            for (x, y) in jl.iter_mut().zip(jr.iter_mut()) {
                let (va, vb) = (*x, *y);
                *x = cs * va + sn * vb;
                *y = -sn * va + cs * vb;
            }
        }
        // The new column of R.
        for i in 0..=q {
            self.r[q * n + i] = self.d[i];
        }
        self.active.push(p);
        self.u.push(u_p);
        self.is_active[p] = true;
    }

    /// Drops the active row at position `l`, restoring R's triangularity
    /// by rotations of its rows and the matching columns of J.
    pub(super) fn drop(&mut self, l: usize) {
        let n = self.n;
        let q = self.active.len();
        self.is_active[self.active[l]] = false;
        self.active.remove(l);
        self.u.remove(l);
        // Shift R's columns l+1.. left: upper Hessenberg from column l.
        for c in l..q - 1 {
            for i in 0..=c + 1 {
                self.r[c * n + i] = self.r[(c + 1) * n + i];
            }
        }
        for c in l..q - 1 {
            let (a, b) = (self.r[c * n + c], self.r[c * n + c + 1]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (cs, sn) = (a / h, b / h);
            for k in c..q - 1 {
                let (va, vb) = (self.r[k * n + c], self.r[k * n + c + 1]);
                self.r[k * n + c] = cs * va + sn * vb;
                self.r[k * n + c + 1] = -sn * va + cs * vb;
            }
            let (left, right) = self.j.split_at_mut((c + 1) * n);
            let jl = &mut left[c * n..];
            let jr = &mut right[..n];
            for (x, y) in jl.iter_mut().zip(jr.iter_mut()) {
                let (va, vb) = (*x, *y);
                *x = cs * va + sn * vb;
                *y = -sn * va + cs * vb;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// QPs solved by quadprog (scripts/goldens/active_set_goldens.py).
    const GOLDEN: &str = include_str!("../../../tests/data/active_set_qps.json");

    fn floats(v: &serde_json::Value) -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    }

    #[test]
    fn the_dual_active_set_solver_matches_quadprog_on_the_mpcs_qp_shapes() {
        let golden: serde_json::Value = serde_json::from_str(GOLDEN).unwrap();
        let band = golden["band"].as_u64().unwrap() as usize;
        let cases = golden["cases"].as_array().unwrap();
        assert_eq!(cases.len(), 32);
        let mut worst_x = 0.0f64;
        let mut active_rows = 0;
        for (k, c) in cases.iter().enumerate() {
            let n = c["n"].as_u64().unwrap() as usize;
            let mut g = vec![0.0; n * n];
            for (col, entries) in c["g_lower_band"].as_array().unwrap().iter().enumerate() {
                for (d, v) in floats(entries).into_iter().enumerate() {
                    g[col * n + col + d] = v;
                    g[(col + d) * n + col] = v;
                }
            }
            let grad = floats(&c["gradient"]);
            let rows: Vec<SparseRow> = c["rows"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| {
                    let mut row = SparseRow::default();
                    let index = r["index"].as_array().unwrap();
                    for (i, v) in index.iter().zip(floats(&r["value"])) {
                        row.push(i.as_u64().unwrap() as usize, v);
                    }
                    row.b = r["b"].as_f64().unwrap();
                    row
                })
                .collect();
            let mut qp = DualActiveSet::new(n, rows.len());
            qp.factor(&g, band).unwrap();
            let mut x = vec![0.0; n];
            qp.solve(&grad, &rows, &mut x, 500)
                .unwrap_or_else(|e| panic!("case {k}: {e:?}"));
            let want = floats(&c["x"]);
            let dx = x
                .iter()
                .zip(&want)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(dx < 1e-9, "case {k}: |x - x_quadprog| = {dx}");
            worst_x = worst_x.max(dx);
            // The same active set, with the same multipliers.
            let mut active: Vec<(usize, f64)> = qp
                .active
                .iter()
                .copied()
                .zip(qp.u.iter().copied())
                .collect();
            active.sort_by_key(|a| a.0);
            let want_active: Vec<usize> = c["active"]
                .as_array()
                .unwrap()
                .iter()
                .map(|i| i.as_u64().unwrap() as usize)
                .collect();
            let got: Vec<usize> = active.iter().map(|a| a.0).collect();
            assert_eq!(got, want_active, "case {k}: active rows");
            for ((_, u), w) in active.iter().zip(floats(&c["multipliers"])) {
                assert!(
                    (u - w).abs() < 1e-8 * (1.0 + w.abs()),
                    "case {k}: multiplier {u} vs {w}"
                );
            }
            active_rows += got.len();
        }
        assert!(active_rows > 100, "{active_rows} active rows in all");
        println!("32 QPs: max |x - x_quadprog| {worst_x:.2e}, {active_rows} active rows");
    }

    /// Random banded positive-definite QPs with sparse rows: the dual
    /// active-set solution satisfies the KKT conditions.
    #[test]
    fn dual_active_set_solutions_satisfy_the_kkt_conditions() {
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let (n, band) = (12, 3);
        let mut qp = DualActiveSet::new(n, 60);
        let mut solved = 0;
        for _ in 0..200 {
            // G = B B^T + I with B banded lower: banded, positive definite.
            let mut bm = vec![0.0; n * n];
            for c in 0..n {
                for r in c..n.min(c + 2) {
                    bm[c * n + r] = rnd();
                }
            }
            let mut g = vec![0.0; n * n];
            for c in 0..n {
                for r in 0..n {
                    let mut v = if r == c { 1.0 } else { 0.0 };
                    for k in 0..n {
                        v += bm[k * n + r] * bm[k * n + c];
                    }
                    g[c * n + r] = v;
                }
            }
            let grad: Vec<f64> = (0..n).map(|_| 3.0 * rnd()).collect();
            // Rows through a point near 0, so the QP is feasible.
            let rows: Vec<SparseRow> = (0..40)
                .map(|_| {
                    let mut row = SparseRow::default();
                    let i = ((rnd() + 1.0) * 0.5 * (n - 2) as f64) as usize;
                    row.push(i, rnd());
                    row.push(i + 1, rnd());
                    row.b = 0.2 * (rnd() + 1.0);
                    row
                })
                .collect();
            qp.factor(&g, band).unwrap();
            let mut x = vec![0.0; n];
            if qp.solve(&grad, &rows, &mut x, 200).is_err() {
                continue;
            }
            solved += 1;
            // Primal feasibility.
            for row in &rows {
                assert!(row.dot(&x) <= row.b + 1e-9);
            }
            // Stationarity G x + g + sum u_i a_i = 0 with u >= 0 on active
            // rows, which hold with equality.
            let mut res: Vec<f64> = (0..n)
                .map(|r| (0..n).map(|c| g[c * n + r] * x[c]).sum::<f64>() + grad[r])
                .collect();
            for (k, &i) in qp.active.iter().enumerate() {
                let u = qp.u[k];
                assert!(u >= -1e-9, "negative multiplier {u}");
                assert!((rows[i].dot(&x) - rows[i].b).abs() < 1e-9);
                for m in 0..rows[i].len {
                    res[rows[i].index[m]] += u * rows[i].value[m];
                }
            }
            let worst = res.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(worst < 1e-8, "stationarity residual {worst}");
        }
        assert!(solved > 150, "only {solved} solved");
    }
}
