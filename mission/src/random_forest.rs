//! Random-forest training (Breiman 2001) for the leg detector's classifier: CART trees on
//! bootstrap samples, Gini impurity, a random subset of the features tried at every split.
//!
//! The trees are written in the core's flat layout ([`ForestNode`]: a node's children always
//! come after it), so what is trained here is what `contextslam_core::leg_detector::Forest`
//! evaluates on the robot, without alloc. Deterministic from the seed.

use contextslam_core::leg_detector::{FEATURES, ForestNode, LEAF};
use contextslam_core::rng::SlamRng;
use thiserror::Error;

/// One labelled example.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Features, in the order of `leg_detector::FEATURE_NAMES`.
    pub x: [f32; FEATURES],
    /// True for a leg.
    pub leg: bool,
}

/// Training parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestParams {
    /// Number of trees.
    pub trees: usize,
    /// Deepest a leaf may be (the root is depth 0).
    pub max_depth: usize,
    /// Fewest samples in a leaf.
    pub min_leaf: usize,
    /// Features tried at each split.
    pub features_per_split: usize,
    /// Seed of the bootstrap and feature draws.
    pub seed: u64,
}

impl Default for ForestParams {
    fn default() -> Self {
        ForestParams {
            trees: 20,
            max_depth: 10,
            min_leaf: 5,
            // ⌈√13⌉, the usual choice for classification.
            features_per_split: 4,
            seed: 1,
        }
    }
}

/// Why a forest could not be trained.
#[derive(Debug, Error, PartialEq)]
pub enum TrainError {
    /// No samples, or only one class.
    #[error("training needs samples of both classes (legs: {legs}, others: {others})")]
    OneClass {
        /// Leg samples.
        legs: usize,
        /// Other samples.
        others: usize,
    },
    /// A parameter out of range.
    #[error("bad forest parameter {0}")]
    BadParameter(&'static str),
    /// More nodes than the core's `u16` indices hold.
    #[error("the forest has more than 65 535 nodes; lower trees or max_depth")]
    TooManyNodes,
}

/// A trained forest in the core's layout.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainedForest {
    /// Every tree's nodes, one slice.
    pub nodes: Vec<ForestNode>,
    /// Index of each tree's root.
    pub roots: Vec<u16>,
}

/// Trains a forest.
///
/// # Errors
/// [`TrainError`].
pub fn train(samples: &[Sample], params: &ForestParams) -> Result<TrainedForest, TrainError> {
    let legs = samples.iter().filter(|s| s.leg).count();
    if legs == 0 || legs == samples.len() {
        return Err(TrainError::OneClass {
            legs,
            others: samples.len() - legs,
        });
    }
    if params.trees == 0 {
        return Err(TrainError::BadParameter("trees"));
    }
    if params.min_leaf == 0 {
        return Err(TrainError::BadParameter("min_leaf"));
    }
    if params.features_per_split == 0 || params.features_per_split > FEATURES {
        return Err(TrainError::BadParameter("features_per_split"));
    }
    let mut rng = SlamRng::from_seed(params.seed);
    let mut out = TrainedForest {
        nodes: Vec::new(),
        roots: Vec::new(),
    };
    for _ in 0..params.trees {
        let n = samples.len();
        let bootstrap: Vec<usize> = (0..n).map(|_| draw_index(&mut rng, n)).collect();
        let root = u16::try_from(out.nodes.len()).map_err(|_| TrainError::TooManyNodes)?;
        out.roots.push(root);
        grow_tree(samples, bootstrap, params, &mut rng, &mut out.nodes)?;
    }
    Ok(out)
}

fn draw_index(rng: &mut SlamRng, n: usize) -> usize {
    ((rng.uniform() * n as f32) as usize).min(n - 1)
}

/// Grows one tree breadth-first, so a node's children are appended after it.
fn grow_tree(
    samples: &[Sample],
    root_items: Vec<usize>,
    params: &ForestParams,
    rng: &mut SlamRng,
    nodes: &mut Vec<ForestNode>,
) -> Result<(), TrainError> {
    // (node index, items, depth)
    let mut queue = std::collections::VecDeque::new();
    nodes.push(leaf(samples, &root_items));
    queue.push_back((nodes.len() - 1, root_items, 0usize));
    while let Some((at, items, depth)) = queue.pop_front() {
        let legs = items.iter().filter(|&&i| samples[i].leg).count();
        let pure = legs == 0 || legs == items.len();
        if pure || depth >= params.max_depth || items.len() < 2 * params.min_leaf {
            continue;
        }
        let Some((feature, threshold)) = best_split(samples, &items, params, rng) else {
            continue;
        };
        let (left, right): (Vec<usize>, Vec<usize>) = items
            .iter()
            .partition(|&&i| samples[i].x[feature] <= threshold);
        let li = nodes.len();
        let ri = li + 1;
        if ri > usize::from(u16::MAX) {
            return Err(TrainError::TooManyNodes);
        }
        nodes.push(leaf(samples, &left));
        nodes.push(leaf(samples, &right));
        nodes[at] = ForestNode {
            feature: feature as u8,
            threshold,
            left: li as u16,
            right: ri as u16,
            value: nodes[at].value,
        };
        queue.push_back((li, left, depth + 1));
        queue.push_back((ri, right, depth + 1));
    }
    Ok(())
}

fn leaf(samples: &[Sample], items: &[usize]) -> ForestNode {
    let legs = items.iter().filter(|&&i| samples[i].leg).count();
    ForestNode {
        feature: LEAF,
        threshold: 0.0,
        left: 0,
        right: 0,
        value: if items.is_empty() {
            0.5
        } else {
            legs as f32 / items.len() as f32
        },
    }
}

/// The split of least weighted Gini impurity over `features_per_split` random features, each
/// leaf keeping at least `min_leaf` samples; `None` when no split improves on the parent.
fn best_split(
    samples: &[Sample],
    items: &[usize],
    params: &ForestParams,
    rng: &mut SlamRng,
) -> Option<(usize, f32)> {
    let n = items.len();
    let total_legs = items.iter().filter(|&&i| samples[i].leg).count();
    let gini = |legs: usize, count: usize| {
        if count == 0 {
            return 0.0;
        }
        let p = legs as f64 / count as f64;
        2.0 * p * (1.0 - p)
    };
    let parent = gini(total_legs, n) * n as f64;
    // Partial Fisher–Yates for the feature subset.
    let mut features: [usize; FEATURES] = std::array::from_fn(|i| i);
    for k in 0..params.features_per_split {
        let j = k + draw_index(rng, FEATURES - k);
        features.swap(k, j);
    }
    let mut best: Option<(f64, usize, f32)> = None;
    let mut order: Vec<(f32, bool)> = Vec::with_capacity(n);
    for &f in &features[..params.features_per_split] {
        order.clear();
        order.extend(items.iter().map(|&i| (samples[i].x[f], samples[i].leg)));
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut left_legs = 0usize;
        for k in 0..n - 1 {
            left_legs += usize::from(order[k].1);
            let left_n = k + 1;
            if left_n < params.min_leaf || n - left_n < params.min_leaf {
                continue;
            }
            let (a, b) = (order[k].0, order[k + 1].0);
            if a >= b {
                continue;
            }
            let cost = gini(left_legs, left_n) * left_n as f64
                + gini(total_legs - left_legs, n - left_n) * (n - left_n) as f64;
            if cost < parent - 1e-9 && best.is_none_or(|(c, _, _)| cost < c) {
                let mid = a + 0.5 * (b - a);
                // The midpoint of two close floats can round to b; keep a ≤ t < b.
                let t = if mid < b { mid } else { a };
                best = Some((cost, f, t));
            }
        }
    }
    best.map(|(_, f, t)| (f, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use contextslam_core::leg_detector::Forest;

    fn samples(n: usize, seed: u64) -> Vec<Sample> {
        // Legs: feature 4 (radius) small and feature 0 (points) small; others large.
        let mut rng = SlamRng::from_seed(seed);
        (0..n)
            .map(|i| {
                let leg = i % 3 == 0;
                let mut x = [0.0f32; FEATURES];
                for v in &mut x {
                    *v = rng.uniform();
                }
                x[4] = if leg {
                    0.05 + 0.03 * rng.uniform()
                } else {
                    0.1 + rng.uniform()
                };
                Sample { x, leg }
            })
            .collect()
    }

    #[test]
    fn a_separable_problem_is_learnt_and_the_layout_is_valid() {
        let train_set = samples(600, 1);
        let f = train(&train_set, &ForestParams::default()).unwrap();
        let forest = Forest::new(&f.nodes, &f.roots).unwrap();
        let test_set = samples(300, 2);
        let correct = test_set
            .iter()
            .filter(|s| (forest.leg_probability(&s.x) >= 0.5) == s.leg)
            .count();
        assert!(correct as f32 / 300.0 > 0.97, "{correct} of 300");
        for (i, n) in f.nodes.iter().enumerate() {
            if n.feature != LEAF {
                assert!(usize::from(n.left) > i && usize::from(n.right) > i);
            }
        }
    }

    #[test]
    fn training_is_deterministic_from_the_seed() {
        let s = samples(300, 3);
        let p = ForestParams::default();
        assert_eq!(train(&s, &p).unwrap(), train(&s, &p).unwrap());
        let q = ForestParams { seed: 2, ..p };
        assert_ne!(train(&s, &p).unwrap(), train(&s, &q).unwrap());
    }

    #[test]
    fn one_class_and_bad_parameters_are_rejected() {
        let mut s = samples(30, 4);
        for x in &mut s {
            x.leg = false;
        }
        assert!(matches!(
            train(&s, &ForestParams::default()),
            Err(TrainError::OneClass { legs: 0, .. })
        ));
        let s = samples(30, 4);
        let p = ForestParams {
            features_per_split: 0,
            ..ForestParams::default()
        };
        assert_eq!(
            train(&s, &p),
            Err(TrainError::BadParameter("features_per_split"))
        );
    }
}
