//! `meta/stats.json`: per feature `min, max, mean, std, count` and the quantiles LeRobot 0.4's
//! normalization modes read (`q01, q10, q50, q90, q99`). Vectors are exact over every value;
//! images are per channel in [0, 1], shape (3, 1, 1), from exact 256-bin histograms.

use image::RgbImage;
use serde_json::{Value, json};

const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// The statistics of a vector feature, one list of values per component.
pub fn vector(mut components: Vec<Vec<f64>>) -> Value {
    let count = components.first().map_or(0, Vec::len);
    let mut out = serde_json::Map::new();
    let mut put = |key: &str, f: &dyn Fn(&[f64]) -> f64, comps: &[Vec<f64>]| {
        out.insert(
            key.into(),
            json!(comps.iter().map(|c| f(c)).collect::<Vec<_>>()),
        );
    };
    for c in &mut components {
        c.sort_by(f64::total_cmp);
    }
    let mean = |c: &[f64]| c.iter().sum::<f64>() / c.len().max(1) as f64;
    put("min", &|c| c.first().copied().unwrap_or(0.0), &components);
    put("max", &|c| c.last().copied().unwrap_or(0.0), &components);
    put("mean", &mean, &components);
    put(
        "std",
        &|c| {
            let m = mean(c);
            (c.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / c.len().max(1) as f64).sqrt()
        },
        &components,
    );
    for (key, q) in QUANTILES {
        put(key, &|c| quantile(c, q), &components);
    }
    out.insert("count".into(), json!([count]));
    Value::Object(out)
}

/// Linear interpolation between the order statistics around `q · (n − 1)`.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let at = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (at - lo as f64)
}

/// Per-channel pixel histograms over a set of images.
#[derive(Debug, Clone)]
pub struct ImageStats {
    histogram: Vec<[u64; 256]>,
    images: u64,
}

impl Default for ImageStats {
    fn default() -> Self {
        Self {
            histogram: vec![[0; 256]; 3],
            images: 0,
        }
    }
}

impl ImageStats {
    /// Counts `image`'s pixels `weight` times (a goal image stands for every frame it is paired with).
    pub fn push(&mut self, image: &RgbImage, weight: u64) {
        let mut local = vec![[0u64; 256]; 3];
        for p in image.pixels() {
            for (c, h) in local.iter_mut().enumerate() {
                h[p.0[c] as usize] += 1;
            }
        }
        for (h, l) in self.histogram.iter_mut().zip(&local) {
            for (a, b) in h.iter_mut().zip(l) {
                *a += b * weight;
            }
        }
        self.images += weight;
    }

    pub fn merge(mut self, other: Self) -> Self {
        for (h, o) in self.histogram.iter_mut().zip(&other.histogram) {
            for (a, b) in h.iter_mut().zip(o) {
                *a += b;
            }
        }
        self.images += other.images;
        self
    }

    pub fn to_json(&self) -> Value {
        let per_channel = |f: &dyn Fn(&[u64; 256]) -> f64| {
            json!(
                self.histogram
                    .iter()
                    .map(|h| json!([[f(h)]]))
                    .collect::<Vec<_>>()
            )
        };
        let total = |h: &[u64; 256]| h.iter().sum::<u64>().max(1) as f64;
        let mean = |h: &[u64; 256]| {
            h.iter()
                .enumerate()
                .map(|(v, &n)| v as f64 * n as f64)
                .sum::<f64>()
                / total(h)
                / 255.0
        };
        let mut out = serde_json::Map::new();
        out.insert(
            "min".into(),
            per_channel(&|h| h.iter().position(|&n| n > 0).unwrap_or(0) as f64 / 255.0),
        );
        out.insert(
            "max".into(),
            per_channel(&|h| h.iter().rposition(|&n| n > 0).unwrap_or(0) as f64 / 255.0),
        );
        out.insert("mean".into(), per_channel(&mean));
        out.insert(
            "std".into(),
            per_channel(&|h| {
                let m = mean(h);
                let var = h
                    .iter()
                    .enumerate()
                    .map(|(v, &n)| (v as f64 / 255.0 - m).powi(2) * n as f64)
                    .sum::<f64>()
                    / total(h);
                var.sqrt()
            }),
        );
        for (key, q) in QUANTILES {
            out.insert(key.into(), per_channel(&|h| histogram_quantile(h, q)));
        }
        out.insert("count".into(), json!([self.images]));
        Value::Object(out)
    }
}

/// The smallest pixel value whose cumulative share reaches `q`, in [0, 1].
fn histogram_quantile(h: &[u64; 256], q: f64) -> f64 {
    let total: u64 = h.iter().sum();
    let target = (q * total as f64).ceil().max(1.0) as u64;
    let mut seen = 0;
    for (v, &n) in h.iter().enumerate() {
        seen += n;
        if seen >= target {
            return v as f64 / 255.0;
        }
    }
    1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_statistics_are_exact() {
        let s = vector(vec![vec![3.0, 1.0, 2.0, 4.0, 0.0]]);
        assert_eq!(s["min"], json!([0.0]));
        assert_eq!(s["max"], json!([4.0]));
        assert_eq!(s["mean"], json!([2.0]));
        assert_eq!(s["q50"], json!([2.0]));
        assert_eq!(s["count"], json!([5]));
        assert!((s["std"][0].as_f64().unwrap() - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn image_statistics_are_per_channel_in_unit_range() {
        let mut img = RgbImage::new(2, 1);
        img.put_pixel(0, 0, image::Rgb([0, 255, 51]));
        img.put_pixel(1, 0, image::Rgb([255, 255, 51]));
        let mut s = ImageStats::default();
        s.push(&img, 2);
        let j = s.to_json();
        assert_eq!(j["mean"], json!([[[0.5]], [[1.0]], [[0.2]]]));
        assert_eq!(j["min"][0], json!([[0.0]]));
        assert_eq!(j["max"][0], json!([[1.0]]));
        assert_eq!(j["count"], json!([2]));
    }
}
