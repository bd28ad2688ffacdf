//! The loss curve as a PNG, from `loss.csv`: training loss per step (light), its running
//! mean over 25 steps (blue) and the validation loss (red), on a log scale. Grid lines
//! mark powers of ten (loss) and tenths of the run (steps); the CSV has the numbers.

use std::path::Path;

use anyhow::Context;
use image::{Rgb, RgbImage};

const WIDTH: u32 = 900;
const HEIGHT: u32 = 450;
const MARGIN: u32 = 30;

/// Draws `csv` (the trainer's loss log) into `png`.
pub fn loss_curve(csv: &Path, png: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let (mut train, mut validation) = (Vec::new(), Vec::new());
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(step), Some(loss)) =
            (f.first().and_then(|s| s.parse::<f64>().ok()), f.get(3).and_then(|s| s.parse::<f64>().ok()))
        else {
            continue;
        };
        if loss > 0.0 && loss.is_finite() {
            match f.get(2) {
                Some(&"validation") => validation.push((step, loss)),
                _ => train.push((step, loss)),
            }
        }
    }
    let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, Rgb([255, 255, 255]));
    let all = train.iter().chain(&validation);
    let max_step = all.clone().map(|p| p.0).fold(1.0, f64::max);
    let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    if !lo.is_finite() {
        img.save(png).with_context(|| format!("writing {}", png.display()))?;
        return Ok(());
    }
    let (log_lo, log_hi) = (lo.log10().floor(), hi.log10().ceil().max(lo.log10().floor() + 1.0));
    let (x0, x1, y0, y1) = (MARGIN as f64, (WIDTH - MARGIN) as f64, (HEIGHT - MARGIN) as f64, MARGIN as f64);
    let to_px = |(step, loss): (f64, f64)| {
        let x = x0 + (x1 - x0) * step / max_step;
        let y = y0 + (y1 - y0) * (loss.log10() - log_lo) / (log_hi - log_lo);
        (x, y)
    };
    let grid = Rgb([225, 225, 225]);
    for decade in (log_lo as i32)..=(log_hi as i32) {
        let (_, y) = to_px((0.0, 10f64.powi(decade)));
        line(&mut img, (x0, y), (x1, y), grid);
    }
    for tenth in 0..=10 {
        let (x, _) = to_px((max_step * tenth as f64 / 10.0, lo));
        line(&mut img, (x, y0), (x, y1), grid);
    }
    polyline(&mut img, train.iter().map(|&p| to_px(p)), Rgb([190, 200, 230]));
    let smoothed: Vec<(f64, f64)> = train
        .iter()
        .enumerate()
        .map(|(k, &(step, _))| {
            let from = k.saturating_sub(24);
            (step, train[from..=k].iter().map(|p| p.1).sum::<f64>() / (k - from + 1) as f64)
        })
        .collect();
    polyline(&mut img, smoothed.into_iter().map(to_px), Rgb([30, 70, 200]));
    polyline(&mut img, validation.iter().map(|&p| to_px(p)), Rgb([210, 30, 30]));
    for &p in &validation {
        let (x, y) = to_px(p);
        for d in -2..=2 {
            line(&mut img, (x - 2.0, y + d as f64), (x + 2.0, y + d as f64), Rgb([210, 30, 30]));
        }
    }
    line(&mut img, (x0, y0), (x1, y0), Rgb([0, 0, 0]));
    line(&mut img, (x0, y0), (x0, y1), Rgb([0, 0, 0]));
    img.save(png).with_context(|| format!("writing {}", png.display()))
}

/// Connects consecutive points.
fn polyline(img: &mut RgbImage, points: impl Iterator<Item = (f64, f64)>, color: Rgb<u8>) {
    let mut last = None;
    for p in points {
        if let Some(q) = last {
            line(img, q, p, color);
        }
        last = Some(p);
    }
}

/// A line by stepping along its longer axis (clipped to the image).
fn line(img: &mut RgbImage, (xa, ya): (f64, f64), (xb, yb): (f64, f64), color: Rgb<u8>) {
    let n = (xb - xa).abs().max((yb - ya).abs()).ceil().max(1.0) as usize;
    for k in 0..=n {
        let t = k as f64 / n as f64;
        let (x, y) = ((xa + (xb - xa) * t).round(), (ya + (yb - ya) * t).round());
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, color);
        }
    }
}
