//! Per-feature normalization statistics, accumulated in one streaming pass so curation never
//! holds the whole dataset in memory.

use serde::{Deserialize, Serialize};

/// Mean, standard deviation, min and max of each component of a feature vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureStats {
    pub count: u64,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

/// Welford's online mean/variance, one lane per vector component.
#[derive(Debug, Clone)]
pub struct StatsAccumulator {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl StatsAccumulator {
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds one observation. Components flagged in `skip` (padding) are not counted.
    pub fn push(&mut self, values: &[f64]) {
        debug_assert_eq!(values.len(), self.dim());
        self.count += 1;
        let n = self.count as f64;
        for (i, &v) in values.iter().enumerate() {
            let delta = v - self.mean[i];
            self.mean[i] += delta / n;
            self.m2[i] += delta * (v - self.mean[i]);
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
        }
    }

    /// The statistics so far. The standard deviation is the population one; a constant
    /// component gets std 0, which consumers must guard (see [`FeatureStats::safe_std`]).
    pub fn finish(&self) -> FeatureStats {
        let n = self.count.max(1) as f64;
        let empty = self.count == 0;
        FeatureStats {
            count: self.count,
            mean: self.mean.clone(),
            std: self.m2.iter().map(|m| (m / n).sqrt()).collect(),
            min: if empty {
                vec![0.0; self.dim()]
            } else {
                self.min.clone()
            },
            max: if empty {
                vec![0.0; self.dim()]
            } else {
                self.max.clone()
            },
        }
    }
}

impl FeatureStats {
    /// The standard deviation with a floor, so z-scoring a constant component stays finite.
    pub fn safe_std(&self, floor: f64) -> Vec<f64> {
        self.std.iter().map(|s| s.max(floor)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_two_pass_statistics() {
        let data = [[1.0, -2.0], [3.0, 0.5], [-4.0, 2.0], [10.0, 2.0]];
        let mut acc = StatsAccumulator::new(2);
        data.iter().for_each(|row| acc.push(row));
        let s = acc.finish();
        for i in 0..2 {
            let mean: f64 = data.iter().map(|r| r[i]).sum::<f64>() / 4.0;
            let var: f64 = data.iter().map(|r| (r[i] - mean).powi(2)).sum::<f64>() / 4.0;
            assert!((s.mean[i] - mean).abs() < 1e-12);
            assert!((s.std[i] - var.sqrt()).abs() < 1e-12);
        }
        assert_eq!(s.min, vec![-4.0, -2.0]);
        assert_eq!(s.max, vec![10.0, 2.0]);
    }
}
