//! A radial-basis-function network: Gaussian bumps at centres spread over the standardised
//! inputs by k-means++ seeding, plus a polynomial tail of degree two (constant, linear and
//! quadratic terms: image motion is close to a product of command and zoom), with output
//! weights fitted by regularised least squares (`nalgebra`'s Cholesky solve). Smooth by
//! construction, as the paper notes.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Input, Output, Standardise};

/// Most centres a network gets; fewer for few samples (one per four).
pub const MAX_CENTRES: usize = 160;
/// Polynomial terms after the centres: 1, four linear, ten quadratic.
pub const TAIL: usize = 15;
/// Ridge regularisation, relative to the number of samples.
const RIDGE: f64 = 1e-6;

/// A fitted network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rbf {
    pub standardise: Standardise,
    pub centres: Vec<Input>,
    /// Gaussian width, in standardised units.
    pub width: f64,
    /// Output weights: one row per centre, then the [`TAIL`] polynomial terms (constant,
    /// linear, then the products `x_i x_j`, i <= j).
    pub weights: Vec<Output>,
}

impl Rbf {
    pub fn fit(inputs: &[Input], outputs: &[Output], seed: u64) -> Self {
        Self::fit_with(inputs, outputs, seed, MAX_CENTRES, RIDGE, 1.0)
    }

    /// [`Rbf::fit`] with its settings: at most `max_centres` centres (one per four samples),
    /// ridge `ridge` per sample, and the Gaussian width `width_factor` times the mean distance
    /// between neighbouring centres.
    pub fn fit_with(
        inputs: &[Input],
        outputs: &[Output],
        seed: u64,
        max_centres: usize,
        ridge: f64,
        width_factor: f64,
    ) -> Self {
        let standardise = Standardise::fit(inputs);
        let points: Vec<Input> = inputs.iter().map(|x| standardise.apply(x)).collect();
        let m = (points.len() / 4).clamp(1, max_centres.max(1));
        let centres = kmeans_pp(&points, m, seed);
        let width = (mean_nearest_distance(&centres) * width_factor).max(0.05);
        let mut net = Self {
            standardise,
            centres,
            width,
            weights: Vec::new(),
        };
        let cols = net.basis_len();
        let mut design = DMatrix::<f64>::zeros(points.len(), cols);
        let mut row = vec![0.0; cols];
        for (i, p) in points.iter().enumerate() {
            net.basis(p, &mut row);
            for (j, v) in row.iter().enumerate() {
                design[(i, j)] = *v;
            }
        }
        let targets = DMatrix::<f64>::from_fn(outputs.len(), 3, |i, j| outputs[i][j]);
        let mut normal = design.transpose() * &design;
        let lambda = ridge * points.len() as f64;
        for j in 0..cols {
            normal[(j, j)] += lambda;
        }
        let rhs = design.transpose() * targets;
        let solution = match normal.clone().cholesky() {
            Some(c) => c.solve(&rhs),
            // Only for degenerate inputs (all samples alike): least squares by SVD instead.
            None => normal
                .svd(true, true)
                .solve(&rhs, 1e-12)
                .unwrap_or_else(|_| DMatrix::zeros(cols, 3)),
        };
        net.weights = (0..cols)
            .map(|j| [solution[(j, 0)], solution[(j, 1)], solution[(j, 2)]])
            .collect();
        net
    }

    fn basis_len(&self) -> usize {
        self.centres.len() + TAIL
    }

    /// The basis functions at standardised point `p`, into `out` (`basis_len()` long).
    fn basis(&self, p: &Input, out: &mut [f64]) {
        let inv = 1.0 / (2.0 * self.width * self.width);
        for (o, c) in out.iter_mut().zip(&self.centres) {
            let d2: f64 = p.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
            *o = (-d2 * inv).exp();
        }
        tail(p, &mut out[self.centres.len()..]);
    }

    pub fn predict(&self, x: &Input) -> Output {
        let p = self.standardise.apply(x);
        let inv = 1.0 / (2.0 * self.width * self.width);
        let mut y = [0.0; 3];
        let mut add = |w: &Output, v: f64| {
            for (yi, wi) in y.iter_mut().zip(w) {
                *yi += wi * v;
            }
        };
        for (c, w) in self.centres.iter().zip(&self.weights) {
            let d2: f64 = p.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
            add(w, (-d2 * inv).exp());
        }
        let m = self.centres.len();
        if self.weights.len() == m + TAIL {
            let mut t = [0.0; TAIL];
            tail(&p, &mut t);
            for (w, v) in self.weights[m..].iter().zip(t) {
                add(w, v);
            }
        }
        y
    }

    /// A stored network must be whole: one weight row per basis function, all finite.
    pub fn check(&self) -> Result<(), String> {
        if self.centres.is_empty() || self.weights.len() != self.basis_len() {
            return Err(format!(
                "{} centres and {} weight rows (expected {})",
                self.centres.len(),
                self.weights.len(),
                self.basis_len()
            ));
        }
        let finite = self.width.is_finite()
            && self.width > 0.0
            && self.centres.iter().flatten().all(|v| v.is_finite())
            && self.weights.iter().flatten().all(|v| v.is_finite())
            && self.standardise.mean.iter().all(|v| v.is_finite())
            && self
                .standardise
                .scale
                .iter()
                .all(|v| v.is_finite() && *v > 0.0);
        if finite {
            Ok(())
        } else {
            Err("a value is not finite".into())
        }
    }
}

/// The polynomial tail at `p`.
fn tail(p: &Input, out: &mut [f64]) {
    out[0] = 1.0;
    out[1..5].copy_from_slice(p);
    let mut k = 5;
    for i in 0..4 {
        for j in i..4 {
            out[k] = p[i] * p[j];
            k += 1;
        }
    }
}

/// k-means++ seeding: each next centre drawn with probability proportional to its squared
/// distance from the centres so far, so that they spread over the data.
fn kmeans_pp(points: &[Input], m: usize, seed: u64) -> Vec<Input> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centres = Vec::with_capacity(m);
    if points.is_empty() {
        return vec![[0.0; 4]];
    }
    centres.push(points[rng.gen_range(0..points.len())]);
    let d2 =
        |a: &Input, b: &Input| -> f64 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };
    let mut nearest: Vec<f64> = points.iter().map(|p| d2(p, &centres[0])).collect();
    while centres.len() < m {
        let total: f64 = nearest.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut pick = rng.gen_range(0.0..total);
        let mut chosen = points.len() - 1;
        for (i, d) in nearest.iter().enumerate() {
            if pick < *d {
                chosen = i;
                break;
            }
            pick -= d;
        }
        let c = points[chosen];
        centres.push(c);
        for (n, p) in nearest.iter_mut().zip(points) {
            *n = n.min(d2(p, &c));
        }
    }
    centres
}

fn mean_nearest_distance(centres: &[Input]) -> f64 {
    if centres.len() < 2 {
        return 1.0;
    }
    let total: f64 = centres
        .iter()
        .enumerate()
        .map(|(i, a)| {
            centres
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, b)| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum();
    total / centres.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_fits_a_smooth_nonlinear_function_and_generalises() {
        let f =
            |x: &Input| -> Output { [x[1] / x[0].exp(), (x[2] * 0.5).sin() + x[3], x[0] * x[3]] };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut draw = || -> Input {
            [
                rng.gen_range(2.5..3.9),
                rng.gen_range(-30.0..30.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-1.0..1.0),
            ]
        };
        let train: Vec<Input> = (0..1600).map(|_| draw()).collect();
        let test: Vec<Input> = (0..200).map(|_| draw()).collect();
        let y: Vec<Output> = train.iter().map(f).collect();
        let net = Rbf::fit(&train, &y, 1);
        assert!(net.check().is_ok());
        let rmse = (test
            .iter()
            .map(|x| (net.predict(x)[0] - f(x)[0]).powi(2))
            .sum::<f64>()
            / test.len() as f64)
            .sqrt();
        // The first output spans about +-2.5: a 10 % error would be 0.25.
        assert!(rmse < 0.05, "RMSE {rmse}");
        assert_eq!(Rbf::fit(&train, &y, 1), net, "seeded fits are identical");
    }
}
