//! The MPC problem as a black box (its cost model and warm start), the
//! COBYLA baseline that solves it, and the comparison of the two.

use std::cell::Cell;
use std::time::Instant;

use apprentice_bench::{Breather, Figures, Out, SampleStats, ratio};
use apprentice_daemon::tgp::mpc::{
    GaussianTerm, Mpc, MpcConfig, MpcInput, NormalFrame, ObstacleClass, PredictedObstacles,
};
use nalgebra::Vector3;

use crate::COST_REL_TOL;

/// One MPC problem as the MPC saw it, for re-solving by COBYLA, and the
/// objective / constraints evaluated exactly as `mpc/mod.rs` defines them.
#[derive(Clone)]
pub(crate) struct Problem {
    pub(crate) zeta: Vec<Vector3<f64>>,
    pub(crate) basis: Vec<NormalFrame>,
    pub(crate) prev_dev: Vector3<f64>,
    pub(crate) current: Vector3<f64>,
    pub(crate) obstacles: PredictedObstacles,
    /// The SQP's warm start: the previous plan shifted, clamped.
    pub(crate) u_start: Vec<f64>,
    /// The SQP's result and its reported cost.
    pub(crate) u_sqp: Vec<f64>,
    pub(crate) sqp_cost: f64,
    pub(crate) sqp_ns: u64,
    pub(crate) sides: bool,
    /// Tracker + Kalman time of the same iteration, ns (0 in scaling).
    pub(crate) front_ns: u64,
    /// Timed step of the run.
    pub(crate) step: usize,
    /// Nominal index of the problem.
    pub(crate) index: usize,
}

/// Weights, terms and bounds of the MPC, read through its public API.
pub(crate) struct CostModel {
    pub(crate) wa: f64,
    pub(crate) ws: f64,
    pub(crate) terms: Vec<GaussianTerm>,
    pub(crate) amax: Vector3<f64>,
    pub(crate) lo: Vector3<f64>,
    pub(crate) hi: Vector3<f64>,
    pub(crate) dmax: f64,
    pub(crate) margin: f64,
}

impl CostModel {
    pub(crate) fn new(cfg: &MpcConfig, classes: &[ObstacleClass]) -> Result<Self, String> {
        let terms = classes
            .iter()
            .map(GaussianTerm::new)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())?;
        Ok(Self {
            wa: cfg.attraction_per_m2,
            ws: cfg.smoothness_per_m2,
            terms,
            amax: cfg.max_action_m,
            lo: cfg.workspace_min_m,
            hi: cfg.workspace_max_m,
            dmax: cfg.max_deviation_m,
            margin: cfg.constraint_margin_m,
        })
    }

    /// Captures the problem of the coming `Mpc::step` (nominal window,
    /// frames, `x_{-1}`), the same way `Mpc::prepare` does.
    pub(crate) fn capture(
        mpc: &Mpc,
        index: usize,
        current: Vector3<f64>,
        obstacles: &PredictedObstacles,
        u_start: &[f64],
    ) -> Problem {
        let h = mpc.config().horizon_steps + 1;
        let nom = mpc.nominal();
        let last = nom.len() - 1;
        let zeta = (0..h).map(|t| nom[(index + t).min(last)]).collect();
        let basis = (0..h).map(|t| *mpc.frame(index + t)).collect();
        let prev = if index == 0 { 0 } else { (index - 1).min(last) };
        Problem {
            zeta,
            basis,
            prev_dev: current - nom[prev],
            current,
            obstacles: obstacles.clone(),
            u_start: u_start.to_vec(),
            u_sqp: Vec::new(),
            sqp_cost: f64::NAN,
            sqp_ns: 0,
            sides: false,
            front_ns: 0,
            step: 0,
            index,
        }
    }

    pub(crate) fn point(p: &Problem, u: &[f64], t: usize) -> Vector3<f64> {
        p.zeta[t] + p.basis[t].offset(u[2 * t], u[2 * t + 1])
    }

    /// `Mpc::cost`, term for term and in the same order.
    pub(crate) fn cost(&self, p: &Problem, u: &[f64]) -> f64 {
        let obs = &p.obstacles;
        let mut f = 0.0;
        let mut prev = p.prev_dev;
        for t in 0..p.zeta.len() {
            let dev = p.basis[t].offset(u[2 * t], u[2 * t + 1]);
            f += self.wa * dev.norm_squared() + self.ws * (dev - prev).norm_squared();
            prev = dev;
            let x = p.zeta[t] + dev;
            let mut g = 0.0;
            for j in 0..obs.len() {
                let term = &self.terms[obs.class(j)];
                if t == 0 {
                    g += term.value(&x, obs.filtered(j));
                } else {
                    let s = obs.samples(j, t);
                    let mut acc = 0.0;
                    for y in s {
                        acc += term.value(&x, y);
                    }
                    g += acc / s.len() as f64;
                }
            }
            f += g;
        }
        f
    }

    /// Largest violation of the untightened constraints (action, workspace,
    /// deviation), m; 0 when feasible.
    pub(crate) fn violation(&self, p: &Problem, u: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        let mut prev = p.current;
        for t in 0..p.zeta.len() {
            let x = Self::point(p, u, t);
            let a = x - prev;
            prev = x;
            for i in 0..3 {
                worst = worst
                    .max(a[i].abs() - self.amax[i])
                    .max(x[i] - self.hi[i])
                    .max(self.lo[i] - x[i]);
            }
            for c in 0..2 {
                worst = worst.max(u[2 * t + c].abs() - self.dmax);
            }
        }
        worst.max(0.0)
    }
}

/// The SQP's warm start for the coming step, as `Mpc::step` builds it: the
/// previous solution shifted by the index advance (cold zeros when the last
/// step failed or the index jumped), clamped to the deviation box.
pub(crate) fn warm_start(mpc: &Mpc, last_ok: Option<usize>, index: usize, out: &mut [f64]) {
    let n = out.len();
    let h = n / 2;
    let warm = match last_ok {
        Some(last) if index >= last && index - last <= h => index - last,
        _ => h,
    };
    let u = mpc.deviations();
    let dmax = mpc.config().max_deviation_m;
    for (i, v) in out.iter_mut().enumerate() {
        let src = i + 2 * warm;
        *v = if warm == h {
            0.0
        } else if src < n {
            u[src]
        } else {
            u[n - 2 + (i % 2)]
        };
        *v = v.clamp(-dmax, dmax);
    }
}

// --------------------------------------------------------------- COBYLA ----

pub(crate) struct CobylaSettings {
    pub(crate) rhobeg_m: f64,
    pub(crate) xtol_m: f64,
    pub(crate) maxeval: usize,
}

pub(crate) struct CobylaResult {
    pub(crate) ns: u64,
    /// Time inside the objective, ns.
    pub(crate) objective_ns: u64,
    pub(crate) cost: f64,
    pub(crate) evals: usize,
    pub(crate) violation_m: f64,
    pub(crate) failed: bool,
}

pub(crate) type Constraint<'a> = Box<dyn Fn(&[f64], &mut ()) -> f64 + 'a>;

/// COBYLA on `p` from `p.u_start`. Constraints in the crate's convention
/// `c(u) >= 0` (its docs say "negative", its example and its behaviour say
/// non-negative; checked by [`check_cobyla_convention`]); the deviation box
/// is the variable bounds. Only the `minimize` call is timed.
pub(crate) fn solve_cobyla(model: &CostModel, p: &Problem, s: &CobylaSettings) -> CobylaResult {
    let h = p.zeta.len();
    let n = 2 * h;
    let mg = model.margin;
    let mut cons: Vec<Constraint<'_>> = Vec::with_capacity(12 * h);
    for t in 0..h {
        for i in 0..3 {
            let amax = model.amax[i] - mg;
            let action = move |u: &[f64]| {
                let prev = if t == 0 {
                    p.current
                } else {
                    CostModel::point(p, u, t - 1)
                };
                CostModel::point(p, u, t)[i] - prev[i]
            };
            cons.push(Box::new(move |u: &[f64], _: &mut ()| amax - action(u)));
            cons.push(Box::new(move |u: &[f64], _: &mut ()| amax + action(u)));
            let (lo, hi) = (model.lo[i] + mg, model.hi[i] - mg);
            cons.push(Box::new(move |u: &[f64], _: &mut ()| {
                hi - CostModel::point(p, u, t)[i]
            }));
            cons.push(Box::new(move |u: &[f64], _: &mut ()| {
                CostModel::point(p, u, t)[i] - lo
            }));
        }
    }
    let evals = Cell::new(0usize);
    let objective_ns = Cell::new(0u64);
    let objective = |u: &[f64], _: &mut ()| {
        evals.set(evals.get() + 1);
        let t0 = Instant::now();
        let f = model.cost(p, u);
        objective_ns.set(objective_ns.get() + t0.elapsed().as_nanos() as u64);
        f
    };
    let bounds = vec![(-model.dmax, model.dmax); n];
    let tols = cobyla::StopTols {
        xtol_abs: vec![s.xtol_m; n],
        ..cobyla::StopTols::default()
    };
    let t0 = Instant::now();
    let result = cobyla::minimize(
        objective,
        &p.u_start,
        &bounds,
        &cons,
        (),
        s.maxeval,
        cobyla::RhoBeg::All(s.rhobeg_m),
        Some(tols),
    );
    let ns = t0.elapsed().as_nanos() as u64;
    let (x, failed) = match result {
        Ok((_, x, _)) => (x, false),
        Err((_, x, _)) => (x, true),
    };
    CobylaResult {
        ns,
        objective_ns: objective_ns.get(),
        cost: model.cost(p, &x),
        evals: evals.get(),
        violation_m: model.violation(p, &x),
        failed,
    }
}

/// min x^2 s.t. x - 1 >= 0 must end at x = 1: fails loudly if the crate's
/// constraint sign convention is not `c(x) >= 0`.
pub(crate) fn check_cobyla_convention() -> Result<(), String> {
    let cons: Vec<Constraint<'_>> = vec![Box::new(|x: &[f64], _: &mut ()| x[0] - 1.0)];
    let r = cobyla::minimize(
        |x: &[f64], _: &mut ()| x[0] * x[0],
        &[3.0],
        &[(-10.0, 10.0)],
        &cons,
        (),
        1000,
        cobyla::RhoBeg::All(0.5),
        Some(cobyla::StopTols {
            xtol_abs: vec![1e-8],
            ..cobyla::StopTols::default()
        }),
    );
    let x = match r {
        Ok((_, x, _)) | Err((_, x, _)) => x[0],
    };
    if (x - 1.0).abs() > 1e-4 {
        return Err(format!(
            "cobyla constraint convention check: min x^2 s.t. x - 1 >= 0 gave x = {x} (expected 1)"
        ));
    }
    Ok(())
}

#[derive(Default)]
pub(crate) struct Comparison {
    pub(crate) instances: usize,
    pub(crate) sqp_ns: Vec<u64>,
    pub(crate) cobyla_ns: Vec<u64>,
    /// Tracker + Kalman + COBYLA, ns: the paper's TGP with COBYLA.
    pub(crate) total_cobyla_ns: Vec<u64>,
    /// The SQP's costs (real-time iteration, as in the loop).
    pub(crate) sqp: CostTally,
    pub(crate) cobyla_cost_sum: f64,
    pub(crate) with_sides: usize,
    pub(crate) cobyla_evals_sum: usize,
    pub(crate) cobyla_objective_ns: u64,
    pub(crate) cobyla_failed: usize,
    pub(crate) cobyla_max_violation_m: f64,
    pub(crate) cobyla_infeasible: usize,
    pub(crate) sqp_max_violation_m: f64,
    /// Timed step and COBYLA's cost per instance.
    pub(crate) cobyla_costs: Vec<(usize, f64)>,
    /// The same SQP run to convergence (`converged_config`) from the same
    /// start: times, costs, instances no worse than COBYLA.
    pub(crate) conv_ns: Vec<u64>,
    pub(crate) conv: CostTally,
    pub(crate) conv_failed: usize,
}

/// Costs of one solver against COBYLA's on the same instances.
#[derive(Default)]
pub(crate) struct CostTally {
    pub(crate) count: usize,
    pub(crate) cost_sum: f64,
    pub(crate) no_worse: usize,
    pub(crate) worse_max_rel: f64,
}

impl CostTally {
    pub(crate) fn add(&mut self, cost: f64, cobyla_cost: f64) {
        self.count += 1;
        self.cost_sum += cost;
        if no_worse(cost, cobyla_cost) {
            self.no_worse += 1;
        } else {
            self.worse_max_rel = self
                .worse_max_rel
                .max((cost - cobyla_cost) / cobyla_cost.abs().max(1e-12));
        }
    }

    pub(crate) fn mean(&self) -> f64 {
        self.cost_sum / self.count.max(1) as f64
    }

    /// `{prefix}_cost_mean`, `_cost_le_cobyla_fraction` (of `instances`),
    /// `_cost_worse_max_rel`.
    pub(crate) fn put(&self, f: &mut Figures, prefix: &str, instances: usize) {
        f.set(&format!("{prefix}_cost_mean"), self.mean());
        f.set(
            &format!("{prefix}_cost_le_cobyla_fraction"),
            self.no_worse as f64 / instances.max(1) as f64,
        );
        f.set(&format!("{prefix}_cost_worse_max_rel"), self.worse_max_rel);
    }
}

/// The chosen MPC run to convergence: up to the most SQP iterations a
/// config may ask for (20), no real-time-iteration cut-off (it stops at
/// `step_tolerance_m`). It was 25 until `MpcConfig::validate` bounded the
/// count, which made this bench refuse its own config.
pub(crate) fn converged_config(cfg: &MpcConfig) -> MpcConfig {
    MpcConfig {
        sqp_iterations: apprentice_daemon::tgp::mpc::MAX_SQP_ITERATIONS,
        sqp_continue_step_m: 0.0,
        ..cfg.clone()
    }
}

/// `a` no worse than `b` (relative tolerance `COST_REL_TOL`).
pub(crate) fn no_worse(a: f64, b: f64) -> bool {
    a <= b + COST_REL_TOL * b.abs().max(1e-12)
}

/// COBYLA, and the converged SQP `conv` (built with `converged_config`
/// and the run's nominal), on each problem from its warm start.
pub(crate) fn compare(
    model: &CostModel,
    problems: &[Problem],
    s: &CobylaSettings,
    conv: &mut Mpc,
    out: &Out,
    label: &str,
) -> Comparison {
    let mut c = Comparison::default();
    let mut breather = Breather::new();
    for (i, p) in problems.iter().enumerate() {
        // A COBYLA solve takes 0.1 to 0.9 s: without rests, back-to-back
        // solves reach the kernel's RT budget (PACE_REASON).
        breather.between_steps();
        let r = solve_cobyla(model, p, s);
        let t0 = Instant::now();
        let o = conv.step_from(
            &MpcInput {
                index: p.index,
                current_m: p.current,
                obstacles: &p.obstacles,
            },
            &p.u_start,
        );
        c.conv_ns.push(t0.elapsed().as_nanos() as u64);
        match o {
            Some(o) if o.status.is_ok() => c.conv.add(o.cost, r.cost),
            _ => c.conv_failed += 1,
        }
        c.instances += 1;
        c.sqp_ns.push(p.sqp_ns);
        c.cobyla_ns.push(r.ns);
        c.total_cobyla_ns.push(p.front_ns + r.ns);
        c.sqp.add(p.sqp_cost, r.cost);
        c.cobyla_cost_sum += r.cost;
        c.cobyla_costs.push((p.step, r.cost));
        c.with_sides += usize::from(p.sides);
        c.cobyla_evals_sum += r.evals;
        c.cobyla_objective_ns += r.objective_ns;
        c.cobyla_failed += usize::from(r.failed);
        c.cobyla_max_violation_m = c.cobyla_max_violation_m.max(r.violation_m);
        c.cobyla_infeasible += usize::from(r.violation_m > 1e-6);
        c.sqp_max_violation_m = c.sqp_max_violation_m.max(model.violation(p, &p.u_sqp));
        if (i + 1) % 100 == 0 {
            out.say(format!(
                "  {label}: {} / {} COBYLA solves",
                i + 1,
                problems.len()
            ));
        }
    }
    c
}

pub(crate) fn put_comparison(f: &mut Figures, prefix: &str, c: &Comparison) {
    let sqp = SampleStats::of(&c.sqp_ns);
    let cob = SampleStats::of(&c.cobyla_ns);
    f.set(&format!("{prefix}instances"), c.instances);
    f.stats(&format!("{prefix}sqp"), &sqp);
    f.stats(&format!("{prefix}cobyla"), &cob);
    let n = c.instances.max(1) as f64;
    f.set(
        &format!("{prefix}ratio_cobyla_to_sqp_mean"),
        ratio(cob.mean_ns.round() as u64, sqp.mean_ns.round() as u64),
    );
    f.set(
        &format!("{prefix}ratio_cobyla_to_sqp_p99"),
        ratio(cob.p99_ns, sqp.p99_ns),
    );
    c.sqp.put(f, &format!("{prefix}sqp"), c.instances);
    f.set(&format!("{prefix}cobyla_cost_mean"), c.cobyla_cost_sum / n);
    f.set(&format!("{prefix}instances_with_sides"), c.with_sides);
    let conv = SampleStats::of(&c.conv_ns);
    f.stats(&format!("{prefix}sqp_converged"), &conv);
    f.set(
        &format!("{prefix}ratio_cobyla_to_sqp_converged_mean"),
        ratio(cob.mean_ns.round() as u64, conv.mean_ns.round() as u64),
    );
    c.conv
        .put(f, &format!("{prefix}sqp_converged"), c.instances);
    f.set(&format!("{prefix}sqp_converged_failed"), c.conv_failed);
    f.set(
        &format!("{prefix}cobyla_evals_mean"),
        c.cobyla_evals_sum as f64 / n,
    );
    f.set(
        &format!("{prefix}cobyla_objective_time_fraction"),
        ratio(c.cobyla_objective_ns, c.cobyla_ns.iter().sum()),
    );
    f.set(&format!("{prefix}cobyla_failed"), c.cobyla_failed);
    f.set(
        &format!("{prefix}cobyla_max_violation_m"),
        c.cobyla_max_violation_m,
    );
    f.set(
        &format!("{prefix}cobyla_infeasible_instances"),
        c.cobyla_infeasible,
    );
    f.set(
        &format!("{prefix}sqp_max_violation_m"),
        c.sqp_max_violation_m,
    );
}

pub(crate) fn say_comparison(out: &Out, label: &str, c: &Comparison) {
    let n = c.instances.max(1) as f64;
    out.say(SampleStats::of(&c.sqp_ns).line(&format!("{label} SQP")));
    out.say(SampleStats::of(&c.cobyla_ns).line(&format!("{label} COBYLA")));
    out.say(format!(
        "  {label}: cost mean SQP {:.6} COBYLA {:.6}; SQP <= COBYLA (rel {COST_REL_TOL:e}) in {}/{} (worst SQP excess {:.3e} rel); {} with sides; COBYLA {:.0} evals mean ({:.1} % of its time in the objective), {} failed, {} infeasible (max violation {:.2e} m)",
        c.sqp.mean(),
        c.cobyla_cost_sum / n,
        c.sqp.no_worse,
        c.instances,
        c.sqp.worse_max_rel,
        c.with_sides,
        c.cobyla_evals_sum as f64 / n,
        100.0 * c.cobyla_objective_ns as f64 / c.cobyla_ns.iter().sum::<u64>().max(1) as f64,
        c.cobyla_failed,
        c.cobyla_infeasible,
        c.cobyla_max_violation_m
    ));
    out.say(SampleStats::of(&c.conv_ns).line(&format!("{label} SQP converged")));
    out.say(format!(
        "  {label}: SQP run to convergence from the same start: cost mean {:.6}, <= COBYLA in {}/{} (worst excess {:.3e} rel), {} failed",
        c.conv.mean(),
        c.conv.no_worse,
        c.instances,
        c.conv.worse_max_rel,
        c.conv_failed
    ));
}
