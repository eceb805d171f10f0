//! K nearest neighbours with Gaussian distance weighting, the paper's internal model: the
//! samples are stored in a kd-tree (`kiddo`) over their standardised inputs, and a query
//! averages the outputs of its K nearest samples, each weighted by a Gaussian of its distance.
//! The kernel's width follows the neighbourhood: half the distance to the K-th neighbour.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use super::{Input, Output, Standardise};

/// Neighbours averaged per query.
pub const K: usize = 8;

/// A KNN regression.
pub struct Knn {
    standardise: Standardise,
    tree: ImmutableKdTree<f64, 4>,
    outputs: Vec<Output>,
}

impl std::fmt::Debug for Knn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Knn")
            .field("samples", &self.outputs.len())
            .field("standardise", &self.standardise)
            .finish()
    }
}

impl Clone for Knn {
    fn clone(&self) -> Self {
        let points: Vec<Input> = self.tree_points();
        Self::from_standardised(self.standardise.clone(), &points, self.outputs.clone())
    }
}

impl Knn {
    /// Stores the samples. `inputs` and `outputs` pair up; there must be at least one.
    pub fn fit(inputs: &[Input], outputs: &[Output]) -> Self {
        let standardise = Standardise::fit(inputs);
        let points: Vec<Input> = inputs.iter().map(|x| standardise.apply(x)).collect();
        Self::from_standardised(standardise, &points, outputs.to_vec())
    }

    fn from_standardised(standardise: Standardise, points: &[Input], outputs: Vec<Output>) -> Self {
        // Construction fails only for an empty slice or one of more than u32::MAX points;
        // a model file has at least 10 samples (checked on load) and far fewer than that.
        #[allow(clippy::expect_used)]
        let tree = ImmutableKdTree::new_from_slice(points).expect("a kd-tree of the samples");
        Self {
            standardise,
            tree,
            outputs,
        }
    }

    fn tree_points(&self) -> Vec<Input> {
        let mut points = vec![[0.0; 4]; self.outputs.len()];
        for (item, point) in self.tree.iter() {
            points[item as usize] = point;
        }
        points
    }

    pub fn predict(&self, x: &Input) -> Output {
        let q = self.standardise.apply(x);
        let k = K.min(self.outputs.len()).max(1);
        let neighbours = self
            .tree
            .query(&q)
            .nearest_n::<SquaredEuclidean<f64>>(NonZeroUsize::new(k).unwrap_or(NonZeroUsize::MIN))
            .execute();
        let far = neighbours.last().map_or(0.0, |n| n.distance);
        // Gaussian of the distance, width half the K-th neighbour's distance:
        // exp(-d^2 / (2 h^2)) with h^2 = far / 4.
        let h2 = far / 4.0;
        let mut sum = [0.0; 3];
        let mut total = 0.0;
        for n in &neighbours {
            let w = if h2 > 1e-18 {
                (-n.distance / (2.0 * h2)).exp()
            } else {
                1.0
            };
            let y = &self.outputs[n.item as usize];
            for (s, v) in sum.iter_mut().zip(y) {
                *s += w * v;
            }
            total += w;
        }
        if total > 0.0 {
            sum.map(|s| s / total)
        } else {
            sum
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_query_on_a_sample_returns_about_its_output_and_between_samples_blends() {
        let inputs: Vec<Input> = (0..100).map(|i| [i as f64, 0.0, 0.0, 0.0]).collect();
        let outputs: Vec<Output> = (0..100).map(|i| [2.0 * i as f64, 1.0, -1.0]).collect();
        let knn = Knn::fit(&inputs, &outputs);
        let y = knn.predict(&[40.0, 0.0, 0.0, 0.0]);
        // A line of samples: eight neighbours, nearly symmetric about the query.
        assert!((y[0] - 80.0).abs() < 0.5, "{y:?}");
        assert!((y[1] - 1.0).abs() < 1e-12);
        let y = knn.predict(&[40.5, 0.0, 0.0, 0.0]);
        assert!((y[0] - 81.0).abs() < 0.1, "{y:?}");
        // The weights fall with distance: off the end, the nearest sample counts most.
        let y = knn.predict(&[99.0, 0.0, 0.0, 0.0]);
        assert!(y[0] > 2.0 * 96.0 && y[0] < 198.0, "{y:?}");
        let copy = knn.clone();
        assert_eq!(
            copy.predict(&[12.3, 0.0, 0.0, 0.0]),
            knn.predict(&[12.3, 0.0, 0.0, 0.0])
        );
    }
}
