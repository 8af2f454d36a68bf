//! `loss.png`: the training and validation loss per epoch (log scale), and the validation L1 of
//! the policy against the zero-motion baseline. Drawn directly into an image with an embedded
//! 8×8 bitmap font, so it needs no system fonts.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::metrics::EpochMetrics;

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 420;
const BLUE: Rgb<u8> = Rgb([31, 119, 180]);
const ORANGE: Rgb<u8> = Rgb([255, 127, 14]);
const GREEN: Rgb<u8> = Rgb([44, 160, 44]);
const GRAY: Rgb<u8> = Rgb([120, 120, 120]);
const LIGHT: Rgb<u8> = Rgb([225, 225, 225]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

/// One curve: its points (x = epoch) and colour.
struct Series<'a> {
    name: &'a str,
    color: Rgb<u8>,
    points: Vec<(f64, f64)>,
}

/// Renders the curves of `history` and saves them atomically as PNG at `path`.
pub fn write_loss_png(path: &Path, history: &[EpochMetrics], title: &str) -> Result<(), String> {
    let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, Rgb([255, 255, 255]));
    text(&mut img, 10, 6, title, BLACK, 1);
    let epoch = |m: &EpochMetrics| m.epoch as f64;
    let losses = [
        Series {
            name: "train loss",
            color: BLUE,
            points: history.iter().map(|m| (epoch(m), m.train_loss)).collect(),
        },
        Series {
            name: "val loss",
            color: ORANGE,
            points: history
                .iter()
                .filter_map(|m| m.val_loss.map(|v| (epoch(m), v)))
                .collect(),
        },
    ];
    let l1 = [
        Series {
            name: "val L1 policy",
            color: GREEN,
            points: history
                .iter()
                .filter_map(|m| m.val.map(|v| (epoch(m), v.l1)))
                .collect(),
        },
        Series {
            name: "zero-motion",
            color: GRAY,
            points: history
                .iter()
                .filter_map(|m| m.val.map(|v| (epoch(m), v.baseline_l1)))
                .collect(),
        },
    ];
    panel(&mut img, (0, 20), "loss (log10)", &losses, true);
    panel(&mut img, (WIDTH / 2, 20), "val L1, m+rad", &l1, false);
    zm_core::atomic::write_atomically(path, |w| {
        img.write_to(w, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
    .map_err(|e| format!("{}: {e}", path.display()))
}

fn panel(img: &mut RgbImage, (x0, y0): (u32, u32), label: &str, series: &[Series], log: bool) {
    let (left, right, top, bottom) = (x0 + 70, x0 + WIDTH / 2 - 20, y0 + 30, HEIGHT - 40);
    text(img, left, y0 + 8, label, BLACK, 1);
    let tf = |v: f64| if log { v.max(1e-12).log10() } else { v };
    let ys: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| tf(p.1)))
        .filter(|v| v.is_finite())
        .collect();
    let xs: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .collect();
    let (ymin, ymax) = padded_range(&ys, !log);
    let (xmin, xmax) = padded_range(&xs, false);
    let px = |x: f64| left as f64 + (x - xmin) / (xmax - xmin) * (right - left) as f64;
    let py = |y: f64| bottom as f64 - (y - ymin) / (ymax - ymin) * (bottom - top) as f64;
    for i in 0..=4 {
        let y = ymin + (ymax - ymin) * i as f64 / 4.0;
        let yy = py(y).round() as u32;
        line(
            img,
            (left as f64, yy as f64),
            (right as f64, yy as f64),
            LIGHT,
        );
        let value = if log { 10f64.powf(y) } else { y };
        text(
            img,
            x0 + 4,
            yy.saturating_sub(4),
            &format!("{value:.2e}"),
            BLACK,
            1,
        );
    }
    for i in 0..=4 {
        let x = xmin + (xmax - xmin) * i as f64 / 4.0;
        let xx = px(x);
        line(img, (xx, top as f64), (xx, bottom as f64), LIGHT);
        text(
            img,
            (xx as u32).saturating_sub(8),
            bottom + 6,
            &format!("{x:.0}"),
            BLACK,
            1,
        );
    }
    text(img, (left + right) / 2 - 20, bottom + 20, "epoch", BLACK, 1);
    rect(img, left, top, right, bottom, BLACK);
    for (k, s) in series.iter().enumerate() {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|&(x, y)| (px(x), py(tf(y))))
            .filter(|p| p.1.is_finite())
            .collect();
        for w in pts.windows(2) {
            thick_line(img, w[0], w[1], s.color);
        }
        if let [only] = pts.as_slice() {
            thick_line(img, *only, *only, s.color);
        }
        // Losses fall toward the bottom, the L1 panel's baseline sits high: keep the legend clear.
        let ly = if log {
            top + 8
        } else {
            bottom - 12 - 14 * series.len() as u32
        } + 14 * k as u32;
        for dx in 0..16 {
            for dy in 0..3 {
                put(img, right as i64 - 150 + dx, ly as i64 + 2 + dy, s.color);
            }
        }
        text(img, right - 128, ly, s.name, BLACK, 1);
    }
}

fn padded_range(values: &[f64], from_zero: bool) -> (f64, f64) {
    let mut lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let mut hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if from_zero {
        lo = lo.min(0.0);
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    let pad = (hi - lo) * 0.05;
    (if from_zero && lo >= 0.0 { lo } else { lo - pad }, hi + pad)
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

pub fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb<u8>) {
    let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        put(
            img,
            (x0 + (x1 - x0) * t).round() as i64,
            (y0 + (y1 - y0) * t).round() as i64,
            c,
        );
    }
}

fn thick_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)] {
        line(img, (a.0 + dx, a.1 + dy), (b.0 + dx, b.1 + dy), c);
    }
}

pub fn rect(img: &mut RgbImage, l: u32, t: u32, r: u32, b: u32, c: Rgb<u8>) {
    let (l, t, r, b) = (l as f64, t as f64, r as f64, b as f64);
    line(img, (l, t), (r, t), c);
    line(img, (l, b), (r, b), c);
    line(img, (l, t), (l, b), c);
    line(img, (r, t), (r, b), c);
}

/// Draws ASCII `s` with the 8×8 font at `scale` (shared with the ablation chart).
pub fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, c: Rgb<u8>, scale: u32) {
    for (i, ch) in s.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(ch as usize)
            .copied()
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    for sy in 0..scale {
                        for sx in 0..scale {
                            let px = x + (i as u32 * 8 + col) * scale + sx;
                            put(img, px as i64, (y + row as u32 * scale + sy) as i64, c);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::L1Report;

    #[test]
    fn writes_a_png_with_curves() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("loss.png");
        let val = L1Report {
            samples: 3,
            l1: 0.1,
            translation_m: 0.1,
            rotation_rad: 0.1,
            baseline_l1: 0.2,
            baseline_translation_m: 0.2,
            baseline_rotation_rad: 0.2,
        };
        let history: Vec<EpochMetrics> = (1..=5)
            .map(|e| EpochMetrics {
                epoch: e,
                step: e as u64 * 10,
                train_loss: 1.0 / e as f64,
                train_l1: None,
                train_kld: None,
                val_loss: Some(1.2 / e as f64),
                val: Some(val),
                lr: 1e-4,
                samples_per_s: 1.0,
                elapsed_s: e as f64,
            })
            .collect();
        write_loss_png(&path, &history, "test").unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
        assert!(img.pixels().any(|p| *p == BLUE) && img.pixels().any(|p| *p == GREEN));
    }
}
