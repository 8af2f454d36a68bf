//! `results.png`: one bar per row and skill (success rate) with its 95 % interval, grouped as
//! the table is. Drawn with the training crate's bitmap primitives, so no system fonts.

use std::path::Path;

use image::{Rgb, RgbImage};
use zm_train::plot::{line, rect, text};

use super::AblateError;
use super::report::Results;

const BAR: u32 = 14;
const ROW_GAP: u32 = 10;
const LEFT: u32 = 330;
const PLOT_W: u32 = 520;
const TOP: u32 = 44;
const COLORS: [Rgb<u8>; 4] = [
    Rgb([31, 119, 180]),
    Rgb([255, 127, 14]),
    Rgb([44, 160, 44]),
    Rgb([214, 39, 40]),
];
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GRAY: Rgb<u8> = Rgb([150, 150, 150]);
const LIGHT: Rgb<u8> = Rgb([230, 230, 230]);

/// Renders the chart and saves it atomically at `path`.
pub fn write_chart(path: &Path, results: &Results) -> Result<(), AblateError> {
    let skills: Vec<&str> = results.options.skills.iter().map(|s| s.name()).collect();
    let mut rows: Vec<(String, String)> = Vec::new();
    for r in &results.rows {
        let key = (format!("{:?}", r.group), r.row.clone());
        if !rows.contains(&key) {
            rows.push(key);
        }
    }
    rows.sort_by_key(|(g, _)| {
        results
            .rows
            .iter()
            .find(|r| format!("{:?}", r.group) == *g)
            .map(|r| r.group)
    });
    let row_h = BAR * skills.len().max(1) as u32 + ROW_GAP;
    let height = TOP + row_h * rows.len() as u32 + 40;
    let width = LEFT + PLOT_W + 30;
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    text(
        &mut img,
        10,
        10,
        "success rate per cell (95% Wilson interval)",
        BLACK,
        2,
    );
    for (i, s) in skills.iter().enumerate() {
        let x = LEFT + 10 + i as u32 * 200;
        for dy in 0..8 {
            line(
                &mut img,
                (x as f64, (30 + dy) as f64),
                ((x + 16) as f64, (30 + dy) as f64),
                COLORS[i % 4],
            );
        }
        text(&mut img, x + 22, 30, s, BLACK, 1);
    }
    let x_of = |rate: f64| LEFT as f64 + rate.clamp(0.0, 1.0) * PLOT_W as f64;
    for tick in 0..=4 {
        let x = x_of(tick as f64 / 4.0);
        line(&mut img, (x, TOP as f64), (x, (height - 30) as f64), LIGHT);
        text(
            &mut img,
            x as u32 - 8,
            height - 24,
            &format!("{}%", tick * 25),
            GRAY,
            1,
        );
    }
    let mut last_group = String::new();
    for (k, (group, name)) in rows.iter().enumerate() {
        let y0 = TOP + k as u32 * row_h;
        if *group != last_group && k > 0 {
            line(
                &mut img,
                (10.0, y0 as f64 - 4.0),
                ((width - 10) as f64, y0 as f64 - 4.0),
                GRAY,
            );
        }
        last_group.clone_from(group);
        let label: String = name.chars().filter(char::is_ascii).take(40).collect();
        text(&mut img, 10, y0 + row_h / 2 - 8, &label, BLACK, 1);
        for (i, s) in skills.iter().enumerate() {
            let Some(r) = results
                .rows
                .iter()
                .find(|r| format!("{:?}", r.group) == *group && r.row == *name && r.skill == *s)
            else {
                continue;
            };
            let rate = if r.trials == 0 {
                0.0
            } else {
                r.successes as f64 / r.trials as f64
            };
            let top = y0 + i as u32 * BAR;
            let right = x_of(rate) as u32;
            for y in top + 1..top + BAR - 2 {
                line(
                    &mut img,
                    (LEFT as f64, y as f64),
                    (right as f64, y as f64),
                    COLORS[i % 4],
                );
            }
            let mid = (top + BAR / 2) as f64;
            line(
                &mut img,
                (x_of(r.ci95[0]), mid),
                (x_of(r.ci95[1]), mid),
                BLACK,
            );
            for x in [x_of(r.ci95[0]), x_of(r.ci95[1])] {
                line(&mut img, (x, mid - 3.0), (x, mid + 3.0), BLACK);
            }
        }
    }
    rect(&mut img, LEFT, TOP - 2, LEFT + PLOT_W, height - 30, GRAY);
    zm_core::atomic::write_atomically(path, |w| {
        img.write_to(w, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
    .map_err(|e| AblateError::Io {
        path: path.to_path_buf(),
        source: e,
    })
}
