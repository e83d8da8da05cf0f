//! Levenberg–Marquardt for the calibration problems: the problem builds the normal equations
//! (Jᵀ J, Jᵀ r) itself from per-observation Jacobian blocks, so a bundle of a few hundred
//! parameters and tens of thousands of residuals never forms J; states move on their own
//! manifold (rotations by left-multiplied increments) through [`Problem::plus`].
//!
//! Written here rather than taken from a crate because the available LM crates form the dense
//! Jacobian and work on flat parameter vectors.

use nalgebra::{DMatrix, DVector};

/// A least-squares problem: cost ½‖r(x)‖².
pub trait Problem {
    type State: Clone;
    /// Number of increment parameters.
    fn dim(&self) -> usize;
    /// Sum of squared residuals at `s`.
    fn cost(&self, s: &Self::State) -> f64;
    /// Sum of squared residuals, Jᵀ J and Jᵀ r at `s` (J taken with respect to the increment).
    fn normal_equations(&self, s: &Self::State) -> (f64, DMatrix<f64>, DVector<f64>);
    /// The state moved by `delta`.
    fn plus(&self, s: &Self::State, delta: &DVector<f64>) -> Self::State;
}

/// How a solve went.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LmReport {
    pub iterations: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub converged: bool,
}

/// Minimises the problem from `s0`; stops when the relative cost decrease or the step falls
/// below `tol`, or after `max_iterations`.
pub fn solve<P: Problem>(
    p: &P,
    s0: P::State,
    max_iterations: usize,
    tol: f64,
) -> (P::State, LmReport) {
    let mut s = s0;
    let (mut cost, mut jtj, mut jtr) = p.normal_equations(&s);
    let initial_cost = cost;
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let mut a = jtj.clone();
        for i in 0..a.nrows() {
            a[(i, i)] += lambda * jtj[(i, i)].max(1e-9);
        }
        let Some(chol) = a.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let delta = -chol.solve(&jtr);
        let candidate = p.plus(&s, &delta);
        let new_cost = p.cost(&candidate);
        if new_cost.is_finite() && new_cost < cost {
            let decrease = (cost - new_cost) / cost.max(1e-300);
            s = candidate;
            (cost, jtj, jtr) = p.normal_equations(&s);
            lambda = (lambda / 10.0).max(1e-12);
            if decrease < tol || delta.norm() < tol {
                converged = true;
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                // No decrease possible from here: a minimum to machine precision.
                converged = true;
                break;
            }
        }
    }
    (
        s,
        LmReport {
            iterations,
            initial_cost,
            final_cost: cost,
            converged,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fits y = a·exp(b·x) (the Rosenbrock-like classic) from a poor start.
    struct Exp {
        xs: Vec<f64>,
        ys: Vec<f64>,
    }

    impl Problem for Exp {
        type State = [f64; 2];
        fn dim(&self) -> usize {
            2
        }
        fn cost(&self, s: &[f64; 2]) -> f64 {
            self.xs
                .iter()
                .zip(&self.ys)
                .map(|(x, y)| (s[0] * (s[1] * x).exp() - y).powi(2))
                .sum()
        }
        fn normal_equations(&self, s: &[f64; 2]) -> (f64, DMatrix<f64>, DVector<f64>) {
            let mut jtj = DMatrix::zeros(2, 2);
            let mut jtr = DVector::zeros(2);
            for (x, y) in self.xs.iter().zip(&self.ys) {
                let e = (s[1] * x).exp();
                let j = DVector::from_vec(vec![e, s[0] * x * e]);
                let r = s[0] * e - y;
                jtj += &j * j.transpose();
                jtr += &j * r;
            }
            (self.cost(s), jtj, jtr)
        }
        fn plus(&self, s: &[f64; 2], d: &DVector<f64>) -> [f64; 2] {
            [s[0] + d[0], s[1] + d[1]]
        }
    }

    #[test]
    fn recovers_an_exponential() {
        let xs: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let ys = xs.iter().map(|x| 2.5 * (-1.3 * x).exp()).collect();
        let (s, rep) = solve(&Exp { xs, ys }, [1.0, 0.0], 100, 1e-15);
        assert!(
            (s[0] - 2.5).abs() < 1e-8 && (s[1] + 1.3).abs() < 1e-8,
            "{s:?}"
        );
        assert!(rep.converged && rep.final_cost < 1e-15);
    }
}
