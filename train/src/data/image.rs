//! Frames: JPEG decode resized to the network's size (kept in a bounded in-memory cache),
//! training augmentation (color jitter and a small random shift), and the conversion to the
//! network's input: CHW, RGB/255, ImageNet mean/std (the normalization the model crate's
//! networks expect, see `zm_model::resnet::imagenet_normalize`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use image::RgbImage;
use image::imageops::FilterType;
use rand::Rng;
use zm_model::resnet::{IMAGENET_MEAN, IMAGENET_STD};

use crate::config::AugmentConfig;

/// Decoded frames at the network's size, cached while under a byte budget.
pub struct FrameStore {
    size: (u32, u32),
    budget: usize,
    used: AtomicUsize,
    cache: Mutex<HashMap<PathBuf, Arc<RgbImage>>>,
}

impl FrameStore {
    /// `size` is `(width, height)`; `budget_bytes` bounds the cache.
    pub fn new(size: (u32, u32), budget_bytes: usize) -> Self {
        Self {
            size,
            budget: budget_bytes,
            used: AtomicUsize::new(0),
            cache: Mutex::new(HashMap::new()),
        }
    }

    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// Whether one more frame still fits the cache.
    pub fn has_room(&self) -> bool {
        self.used.load(Ordering::Relaxed) + self.frame_bytes() <= self.budget
    }

    fn frame_bytes(&self) -> usize {
        self.size.0 as usize * self.size.1 as usize * 3
    }

    /// The frame at `path`, decoded and resized (from the cache when it is there).
    pub fn load(&self, path: &Path) -> Result<Arc<RgbImage>, String> {
        if let Some(hit) = self.lock().get(path) {
            return Ok(hit.clone());
        }
        let image = Arc::new(decode(path, self.size)?);
        if self.has_room() {
            let mut cache = self.lock();
            if cache.insert(path.to_path_buf(), image.clone()).is_none() {
                self.used.fetch_add(self.frame_bytes(), Ordering::Relaxed);
            }
        }
        Ok(image)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<PathBuf, Arc<RgbImage>>> {
        self.cache.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Decodes `path` (any format `image` reads) and resizes it to `size` when needed.
pub fn decode(path: &Path, size: (u32, u32)) -> Result<RgbImage, String> {
    let image = image::ImageReader::open(path)
        .map_err(|e| e.to_string())?
        .with_guessed_format()
        .map_err(|e| e.to_string())?
        .decode()
        .map_err(|e| e.to_string())?
        .to_rgb8();
    if image.dimensions() == size {
        Ok(image)
    } else {
        Ok(image::imageops::resize(
            &image,
            size.0,
            size.1,
            FilterType::Triangle,
        ))
    }
}

/// Reads only the header: cheap evidence that the file is an image at all.
pub fn check_header(path: &Path) -> Result<(), String> {
    image::ImageReader::open(path)
        .map_err(|e| e.to_string())?
        .with_guessed_format()
        .map_err(|e| e.to_string())?
        .into_dimensions()
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// One draw of the augmentation for one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jitter {
    pub dx: i32,
    pub dy: i32,
    pub brightness: f32,
    pub contrast: f32,
    pub saturation: f32,
    /// Hue rotation, radians.
    pub hue: f32,
}

impl Jitter {
    pub const NONE: Jitter = Jitter {
        dx: 0,
        dy: 0,
        brightness: 1.0,
        contrast: 1.0,
        saturation: 1.0,
        hue: 0.0,
    };

    pub fn draw<R: Rng + ?Sized>(rng: &mut R, cfg: &AugmentConfig, (w, h): (u32, u32)) -> Jitter {
        let mut factor = |amount: f32| {
            if amount > 0.0 {
                rng.random_range(1.0 - amount..=1.0 + amount)
            } else {
                1.0
            }
        };
        let brightness = factor(cfg.brightness);
        let contrast = factor(cfg.contrast);
        let saturation = factor(cfg.saturation);
        let hue = if cfg.hue > 0.0 {
            rng.random_range(-cfg.hue..=cfg.hue) * std::f32::consts::TAU
        } else {
            0.0
        };
        let mut shift = |side: u32| {
            let max = (cfg.max_shift * side as f32).floor() as i32;
            if max > 0 {
                rng.random_range(-max..=max)
            } else {
                0
            }
        };
        let dx = shift(w);
        let dy = shift(h);
        Jitter {
            dx,
            dy,
            brightness,
            contrast,
            saturation,
            hue,
        }
    }
}

/// Writes `image` (after `jitter`) into `out` as `[3, H, W]`, ImageNet-normalized.
pub fn write_chw(image: &RgbImage, jitter: &Jitter, out: &mut [f32]) {
    let (w, h) = image.dimensions();
    let plane = (w * h) as usize;
    debug_assert_eq!(out.len(), 3 * plane);
    let gray_mean = if jitter.contrast != 1.0 {
        mean_gray(image)
    } else {
        0.0
    };
    let (hue_cos, hue_sin) = (jitter.hue.cos(), jitter.hue.sin());
    for y in 0..h as i32 {
        let sy = (y + jitter.dy).clamp(0, h as i32 - 1) as u32;
        for x in 0..w as i32 {
            let sx = (x + jitter.dx).clamp(0, w as i32 - 1) as u32;
            let p = image.get_pixel(sx, sy).0;
            let mut rgb = [
                p[0] as f32 / 255.0,
                p[1] as f32 / 255.0,
                p[2] as f32 / 255.0,
            ];
            if *jitter != Jitter::NONE {
                rgb = color_jitter(rgb, jitter, gray_mean, hue_cos, hue_sin);
            }
            let i = y as usize * w as usize + x as usize;
            for c in 0..3 {
                out[c * plane + i] = (rgb[c] - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            }
        }
    }
}

fn gray([r, g, b]: [f32; 3]) -> f32 {
    0.299 * r + 0.587 * g + 0.114 * b
}

fn mean_gray(image: &RgbImage) -> f32 {
    let sum: f64 = image
        .pixels()
        .map(|p| f64::from(gray(p.0.map(|v| v as f32 / 255.0))))
        .sum();
    (sum / f64::from(image.width() * image.height()).max(1.0)) as f32
}

/// Brightness, contrast, saturation, then a hue rotation in YIQ space; clamped to `[0, 1]`.
fn color_jitter(rgb: [f32; 3], j: &Jitter, gray_mean: f32, hue_cos: f32, hue_sin: f32) -> [f32; 3] {
    let mut v = rgb.map(|c| c * j.brightness);
    v = v.map(|c| (c - gray_mean) * j.contrast + gray_mean);
    let g = gray(v);
    v = v.map(|c| g + (c - g) * j.saturation);
    if j.hue != 0.0 {
        let [r, gr, b] = v;
        let yy = 0.299 * r + 0.587 * gr + 0.114 * b;
        let i = 0.596 * r - 0.274 * gr - 0.322 * b;
        let q = 0.211 * r - 0.523 * gr + 0.312 * b;
        let (i, q) = (i * hue_cos - q * hue_sin, i * hue_sin + q * hue_cos);
        v = [
            yy + 0.956 * i + 0.621 * q,
            yy - 0.272 * i - 0.647 * q,
            yy - 1.106 * i + 1.703 * q,
        ];
    }
    v.map(|c| c.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn gradient(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 20) as u8, (y * 30) as u8, 128])
        })
    }

    #[test]
    fn no_jitter_is_plain_imagenet_normalization() {
        let img = gradient(4, 3);
        let mut out = vec![0.0; 36];
        write_chw(&img, &Jitter::NONE, &mut out);
        let p = img.get_pixel(2, 1).0;
        let i = 4 + 2;
        for c in 0..3 {
            let want = (p[c] as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            assert!((out[c * 12 + i] - want).abs() < 1e-6);
        }
    }

    #[test]
    fn a_shift_moves_content_and_replicates_edges() {
        let img = gradient(4, 3);
        let mut plain = vec![0.0; 36];
        let mut shifted = vec![0.0; 36];
        write_chw(&img, &Jitter::NONE, &mut plain);
        write_chw(
            &img,
            &Jitter {
                dx: 1,
                ..Jitter::NONE
            },
            &mut shifted,
        );
        assert_eq!(shifted[0], plain[1]);
        assert_eq!(shifted[3], plain[3], "the right edge is replicated");
    }

    #[test]
    fn jitter_stays_in_range_and_is_seeded() {
        let cfg = AugmentConfig {
            brightness: 0.9,
            contrast: 0.9,
            saturation: 0.9,
            hue: 0.5,
            ..AugmentConfig::default()
        };
        let draw = |s| {
            Jitter::draw(
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(s),
                &cfg,
                (100, 50),
            )
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
        let j = draw(3);
        assert!(j.dx.abs() <= 4 && j.dy.abs() <= 2);
        let img = gradient(8, 8);
        let mut out = vec![0.0; 3 * 64];
        write_chw(&img, &j, &mut out);
        for c in 0..3 {
            let lo = (0.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c] - 1e-5;
            let hi = (1.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c] + 1e-5;
            assert!(
                out[c * 64..(c + 1) * 64]
                    .iter()
                    .all(|v| (lo..=hi).contains(v))
            );
        }
    }

    #[test]
    fn the_store_decodes_resizes_and_reports_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("a.jpg");
        gradient(16, 8).save(&good).unwrap();
        let bad = dir.path().join("b.jpg");
        std::fs::write(&bad, b"not a jpeg").unwrap();
        let store = FrameStore::new((8, 4), 1 << 20);
        assert_eq!(store.load(&good).unwrap().dimensions(), (8, 4));
        assert!(store.load(&bad).is_err());
        assert!(check_header(&bad).is_err() && check_header(&good).is_ok());
    }
}
