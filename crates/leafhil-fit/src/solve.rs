//! The search: Levenberg–Marquardt (the `levenberg-marquardt` crate, MINPACK's algorithm) over
//! bounded parameters, from several starts, with a Jacobian by forward differences whose
//! columns run on several threads.
//!
//! Bounds are kept by MINUIT's transformation (as lmfit does): the optimizer moves an
//! unbounded u, the model sees x = lo + (hi − lo)(1 + sin u)/2. Owns the search only; the
//! statistics at the optimum are [`crate::stats`]'s.

use std::cell::RefCell;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra34::{DMatrix, DVector, Dyn, Owned};

use crate::objective::{EvalError, Objective};
use crate::{Control, Observer, Progress};

/// A residual every failed evaluation takes: far above any a model that steps reaches
/// (targets are scaled by their range), so the optimizer steps back from such a point.
const PENALTY: f64 = 1e3;

/// Forward-difference step, as a share of each parameter's bound range.
pub(crate) const FD_STEP: f64 = 1e-4;

/// What the search shares across its evaluations.
pub(crate) struct Search<'a> {
    pub obj: &'a Objective<'a>,
    pub bounds: &'a [(f64, f64)],
    pub threads: usize,
    pub state: RefCell<State<'a>>,
}

/// Counts, the best point so far, the first failure, whether to stop.
pub(crate) struct State<'a> {
    pub evaluations: usize,
    pub failures: usize,
    pub first_failure: Option<(Vec<f64>, EvalError)>,
    pub best: Option<(f64, Vec<f64>)>,
    pub stop: bool,
    pub start: usize,
    pub starts: usize,
    pub observer: &'a mut dyn Observer,
}

pub(crate) fn cost(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

impl Search<'_> {
    /// Residuals at `x`, counted; a failure is the penalty vector (and remembered).
    pub fn eval(&self, x: &[f64]) -> (Vec<f64>, bool) {
        let mut r = Vec::new();
        let ok = self.obj.residuals(x, &mut r);
        self.count(x, ok.as_ref().err(), &r);
        match ok {
            Ok(()) => (r, true),
            Err(_) => (vec![PENALTY; self.obj.len()], false),
        }
    }

    fn count(&self, x: &[f64], err: Option<&EvalError>, r: &[f64]) {
        let mut s = self.state.borrow_mut();
        s.evaluations += 1;
        if let Some(e) = err {
            s.failures += 1;
            if s.first_failure.is_none() {
                s.first_failure = Some((x.to_vec(), e.clone()));
            }
        }
        let c = if err.is_none() { cost(r) } else { f64::NAN };
        if err.is_none() && s.best.as_ref().is_none_or(|(b, _)| c < *b) {
            s.best = Some((c, x.to_vec()));
        }
        let p = Progress {
            start: s.start,
            starts: s.starts,
            evaluations: s.evaluations,
            cost: c,
            best: s.best.as_ref().map_or(f64::NAN, |b| b.0),
        };
        if s.observer.progress(&p) == Control::Stop {
            s.stop = true;
        }
    }

    /// The Jacobian at `x` (residuals `r0`) in x, for the parameters `active`: forward
    /// differences of `FD_STEP` of each bound range (backward at the upper bound, or where
    /// the forward point fails), columns on `threads` threads. A column neither side of
    /// which evaluates is zero.
    pub fn jacobian(&self, x: &[f64], r0: &[f64], active: &[usize]) -> DMatrix<f64> {
        let m = r0.len();
        let cols: Vec<Column> = {
            let work = |i: usize| {
                let (lo, hi) = self.bounds[i];
                let h = FD_STEP * (hi - lo);
                let mut tries = Vec::new();
                let h = if x[i] + h > hi { -h } else { h };
                for h in [h, -h] {
                    let mut xp = x.to_vec();
                    xp[i] += h;
                    let mut r = Vec::new();
                    let res = self.obj.residuals(&xp, &mut r);
                    let ok = res.is_ok();
                    tries.push((i, res.map(|()| r), xp, h));
                    if ok {
                        break;
                    }
                }
                tries
            };
            let threads = self.threads.clamp(1, active.len().max(1));
            std::thread::scope(|sc| {
                let handles: Vec<_> = (0..threads)
                    .map(|w| {
                        let work = &work;
                        sc.spawn(move || {
                            active
                                .iter()
                                .skip(w)
                                .step_by(threads)
                                .flat_map(|&i| work(i))
                                .collect::<Vec<_>>()
                        })
                    })
                    .collect();
                let mut all: Vec<_> = handles
                    .into_iter()
                    .flat_map(|h| h.join().unwrap_or_default())
                    .collect();
                all.sort_by_key(|c| c.0);
                all
            })
        };
        let mut j = DMatrix::zeros(m, active.len());
        for (i, res, xp, h) in cols {
            self.count(&xp, res.as_ref().err(), res.as_deref().unwrap_or(&[]));
            let Ok(r) = res else { continue };
            let c = active.iter().position(|&a| a == i).unwrap_or(0);
            for (k, (a, b)) in r.iter().zip(r0).enumerate() {
                j[(k, c)] = (a - b) / h;
            }
        }
        j
    }
}

/// One difference column: (parameter, residuals there, the point, its step).
type Column = (usize, Result<Vec<f64>, EvalError>, Vec<f64>, f64);

/// x of u, and dx/du, for one bounded parameter.
fn to_x(u: f64, (lo, hi): (f64, f64)) -> (f64, f64) {
    let half = 0.5 * (hi - lo);
    ((lo + half * (1.0 + u.sin())).clamp(lo, hi), half * u.cos())
}

/// u of x (kept a thousandth of the range inside the bounds, where dx/du is not zero).
fn to_u(x: f64, (lo, hi): (f64, f64)) -> f64 {
    let s = (2.0 * (x - lo) / (hi - lo) - 1.0).clamp(-0.998, 0.998);
    s.asin()
}

/// The least-squares problem the optimizer sees: the active parameters in u.
struct Problem<'s, 'a> {
    search: &'s Search<'a>,
    /// The full point; the active entries follow u.
    x: Vec<f64>,
    active: Vec<usize>,
    u: DVector<f64>,
    r: DVector<f64>,
}

impl Problem<'_, '_> {
    fn set_u(&mut self, u: &DVector<f64>) {
        self.u = u.clone();
        for (k, &i) in self.active.iter().enumerate() {
            self.x[i] = to_x(u[k], self.search.bounds[i]).0;
        }
        self.r = DVector::from_vec(self.search.eval(&self.x).0);
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, '_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, u: &DVector<f64>) {
        self.set_u(u);
    }

    fn params(&self) -> DVector<f64> {
        self.u.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        (!self.search.state.borrow().stop).then(|| self.r.clone())
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        if self.search.state.borrow().stop {
            return None;
        }
        let mut j = self
            .search
            .jacobian(&self.x, self.r.as_slice(), &self.active);
        for (k, &i) in self.active.iter().enumerate() {
            let d = to_x(self.u[k], self.search.bounds[i]).1;
            j.column_mut(k).scale_mut(d);
        }
        Some(j)
    }
}

/// One local search from `x0` over `active`; returns the point it ended at and why.
pub(crate) fn local(
    search: &Search<'_>,
    x0: &[f64],
    active: &[usize],
    patience: usize,
) -> (Vec<f64>, TerminationReason) {
    let u: DVector<f64> = DVector::from_iterator(
        active.len(),
        active.iter().map(|&i| to_u(x0[i], search.bounds[i])),
    );
    let mut p = Problem {
        search,
        x: x0.to_vec(),
        active: active.to_vec(),
        u: u.clone(),
        r: DVector::zeros(0),
    };
    p.set_u(&u);
    let lm = LevenbergMarquardt::new()
        .with_ftol(1e-10)
        .with_xtol(1e-8)
        .with_gtol(1e-10)
        .with_patience(patience);
    let (p, report) = lm.minimize(p);
    (p.x, report.termination)
}

/// The `n`-th point of the Halton sequence in `dim` dimensions, in (0, 1).
pub(crate) fn halton(n: usize, dim: usize) -> Vec<f64> {
    const PRIMES: [usize; 16] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53];
    (0..dim)
        .map(|d| {
            let b = PRIMES[d % PRIMES.len()];
            let (mut f, mut r, mut i) = (1.0, 0.0, n);
            while i > 0 {
                #[allow(clippy::cast_precision_loss)]
                let bf = b as f64;
                f /= bf;
                #[allow(clippy::cast_precision_loss)]
                let digit = (i % b) as f64;
                r += f * digit;
                i /= b;
            }
            r
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_transform_round_trips_inside_and_never_leaves_the_bounds() {
        let b = (2.0, 7.0);
        for x in [2.1, 3.0, 4.5, 6.9] {
            let (back, d) = to_x(to_u(x, b), b);
            assert!((back - x).abs() < 1e-12 && d > 0.0, "{x} {back}");
        }
        for u in [-100.0, -1.6, 0.0, 1.6, 1e6] {
            let x = to_x(u, b).0;
            assert!((2.0..=7.0).contains(&x), "{u} {x}");
        }
    }

    #[test]
    fn halton_points_fill_the_box() {
        assert_eq!(halton(1, 2), vec![0.5, 1.0 / 3.0]);
        assert_eq!(halton(2, 2), vec![0.25, 2.0 / 3.0]);
        let pts: Vec<_> = (1..100).map(|n| halton(n, 3)).collect();
        assert!(pts.iter().flatten().all(|v| *v > 0.0 && *v < 1.0));
    }
}
