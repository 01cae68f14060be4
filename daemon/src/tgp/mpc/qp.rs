//! The clarabel QP of one SQP iteration: its constraint layouts, the fixed
//! sparsity patterns of `P` and `A` (clarabel updates data in place only
//! within a fixed pattern) and the per-cycle values of `A`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT};
use nalgebra::Vector3;

use super::{ACTION_ROWS, BOX_ROWS, FULL_ROWS_PER_STEP, MpcError, NormalFrame, WORKSPACE_ROWS};

/// Which constraint rows a QP instance carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Layout {
    /// Action, workspace and box rows.
    Full,
    /// Action and box rows (the workspace rows cannot bind).
    Reduced,
}

impl Layout {
    pub(super) fn has_workspace(self) -> bool {
        self == Layout::Full
    }

    pub(super) fn rows_per_step(self) -> usize {
        if self.has_workspace() {
            FULL_ROWS_PER_STEP
        } else {
            ACTION_ROWS + BOX_ROWS
        }
    }

    /// Offset of the box rows within a step.
    pub(super) fn box_offset(self) -> usize {
        self.rows_per_step() - BOX_ROWS
    }
}

/// One clarabel instance and its constraint data.
pub(super) struct Qp {
    pub(super) layout: Layout,
    pub(super) solver: DefaultSolver<f64>,
    pub(super) a_vals: Vec<f64>,
    pub(super) b: Vec<f64>,
    /// The cycle whose `A` values the solver holds.
    pub(super) a_cycle: u64,
}

impl Qp {
    pub(super) fn new(
        h: usize,
        layout: Layout,
        p: &CscMatrix<f64>,
        settings: &DefaultSettings<f64>,
    ) -> Result<Self, MpcError> {
        let a = a_pattern(h, layout);
        let m = a.m;
        let q = vec![0.0; 2 * h];
        let b = vec![1.0; m];
        let cones = [NonnegativeConeT(m)];
        let a_vals = a.nzval.clone();
        let mut solver = DefaultSolver::new(p, &q, &a, &b, &cones, settings.clone())
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(MpcError::Solver(
                "in-place data updates are not allowed".into(),
            ));
        }
        // One solve of a trivial feasible QP (P = I, D = 0 feasible) at
        // set-up: clarabel builds its timer maps on the first solve; later
        // solves re-create only one small map each (see `rt::alloc_counter`).
        // Every cycle overwrites P, q, A and b before solving.
        let mut p_warm = vec![0.0; p.nzval.len()];
        for col in 0..p.n {
            // The diagonal is the last entry of each column (see `p_pattern`).
            p_warm[p.colptr[col + 1] - 1] = 1.0;
        }
        let frames = vec![
            NormalFrame {
                tangent: Vector3::x(),
                n1: Vector3::y(),
                n2: Vector3::z(),
            };
            h
        ];
        let mut a_warm = a.nzval.clone();
        fill_a(&frames, layout, &mut a_warm);
        solver
            .update_P(&p_warm)
            .and_then(|_| solver.update_A(&a_warm))
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        solver.solve();
        Ok(Self {
            layout,
            solver,
            a_vals,
            b,
            a_cycle: 0,
        })
    }
}

/// Upper-triangular pattern of P: block tridiagonal in 2x2 blocks. Column
/// `(t, c)` holds rows `(t-1, 0), (t-1, 1)` (t > 0) then `(t, 0..=c)`.
pub(super) fn p_pattern(h: usize) -> CscMatrix<f64> {
    let n = 2 * h;
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    colptr.push(0);
    for t in 0..h {
        for c in 0..2 {
            if t > 0 {
                rowval.push(2 * t - 2);
                rowval.push(2 * t - 1);
            }
            for r in 0..=c {
                rowval.push(2 * t + r);
            }
            colptr.push(rowval.len());
        }
    }
    let nz = rowval.len();
    CscMatrix::new(n, n, colptr, rowval, vec![1.0; nz])
}

/// Pattern of A. Rows of step t start at `rows_per_step t`: action `<=`
/// (0..3), action `>=` (3..6), for the full layout workspace `<=` (6..9)
/// and `>=` (9..12), then box `<=` (`box_offset + c`) and `>=`
/// (`box_offset + 2 + c`). Column `(t, c)` touches the rows of step t and
/// the action rows of step t+1.
pub(super) fn a_pattern(h: usize, layout: Layout) -> CscMatrix<f64> {
    let n = 2 * h;
    let rps = layout.rows_per_step();
    let bo = layout.box_offset();
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    colptr.push(0);
    for t in 0..h {
        for c in 0..2 {
            let base = rps * t;
            rowval.extend(base..base + ACTION_ROWS);
            if layout.has_workspace() {
                rowval.extend(base + ACTION_ROWS..base + ACTION_ROWS + WORKSPACE_ROWS);
            }
            rowval.push(base + bo + c);
            rowval.push(base + bo + 2 + c);
            if t + 1 < h {
                let next = rps * (t + 1);
                rowval.extend(next..next + ACTION_ROWS);
            }
            colptr.push(rowval.len());
        }
    }
    let nz = rowval.len();
    CscMatrix::new(rps * h, n, colptr, rowval, vec![1.0; nz])
}

/// A values of `layout` for the bases of one cycle, in pattern order (see
/// [`a_pattern`]).
pub(super) fn fill_a(basis: &[NormalFrame], layout: Layout, a_vals: &mut [f64]) {
    let h = basis.len();
    let signs: &[f64] = if layout.has_workspace() {
        &[1.0, -1.0, 1.0, -1.0]
    } else {
        &[1.0, -1.0]
    };
    let mut k = 0;
    for (t, frame) in basis.iter().enumerate() {
        for c in 0..2 {
            let v = *frame.axis(c);
            for s in signs {
                for i in 0..3 {
                    a_vals[k] = s * v[i];
                    k += 1;
                }
            }
            a_vals[k] = 1.0;
            a_vals[k + 1] = -1.0;
            k += 2;
            if t + 1 < h {
                for s in [-1.0, 1.0] {
                    for i in 0..3 {
                        a_vals[k] = s * v[i];
                        k += 1;
                    }
                }
            }
        }
    }
    debug_assert_eq!(k, a_vals.len());
}
