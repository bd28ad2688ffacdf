//! Qualitative pictures on real recordings: the slices of the RPG Event Camera Dataset
//! (`../shared/data/real/rpg_ecd/<scene>/events.txt`, DAVIS240C, 240×180). Each slice is
//! only 5–50 ms long, so its first and last windows (a third of the slice each, at most
//! 10 ms) are matched; the picture shows both Tencode frames, keypoints and inlier
//! matches. There is no ground truth here: the figures are counts.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::EvalFrame;
use super::planar::{EvalError, Method};
use crate::draw::pairs;
use crate::encode::{Window, tencode};
use crate::events::SensorSize;
use crate::features::pair::{PairParams, match_pair};
use crate::formats::{ReadError, read_file};

/// The RPG dataset's camera.
pub const DAVIS240: SensorSize = SensorSize::new(240, 180);

/// What one slice gave.
#[derive(Clone, Debug, Serialize)]
pub struct SliceResult {
    /// Scene name (the folder).
    pub scene: String,
    /// Window length used, microseconds.
    pub window_us: i64,
    /// Keypoints in the first and second frame.
    pub keypoints: [usize; 2],
    /// Mutual nearest-neighbour matches.
    pub matches: usize,
    /// RANSAC inliers (0 without a homography).
    pub inliers: usize,
    /// The picture.
    pub png: PathBuf,
}

/// Why the RPG pictures could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RpgError {
    /// A slice could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The method failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A picture could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The PNG.
        path: PathBuf,
        /// Why.
        source: image::ImageError,
    },
    /// The folder has no slices.
    #[error("{0}: no <scene>/events.txt slices found")]
    NoSlices(PathBuf),
}

/// Pictures of `method` on every slice under `root`, written as `<out>/<scene>_<tag>.png`.
pub fn pictures(
    method: &mut Method,
    tag: &str,
    root: &Path,
    out: &Path,
    params: &PairParams,
) -> Result<Vec<SliceResult>, RpgError> {
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| ReadError::Io { path: root.to_path_buf(), source: e })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("events.txt").is_file())
        .collect();
    scenes.sort();
    if scenes.is_empty() {
        return Err(RpgError::NoSlices(root.to_path_buf()));
    }
    let mut results = Vec::new();
    for dir in scenes {
        let (events, _) = read_file(dir.join("events.txt"))?;
        let (Some(&first), Some(&last)) = (events.t_us.first(), events.t_us.last()) else { continue };
        let window_us = ((last - first) / 3).clamp(1, 10_000);
        let windows = [Window::starting_at(first, window_us), Window::starting_at(last + 1 - window_us, window_us)];
        let frames = windows.map(|w| tencode::rgb(&events, events.window(w.t0_us, w.t1_us), w, DAVIS240));
        let [a, b] = [0, 1].map(|k| EvalFrame {
            events: &events,
            window: windows[k],
            sensor: DAVIS240,
            tencode: frames[k].to_gray(),
        });
        let (a, b) = (method.features(&a, params)?, method.features(&b, params)?);
        let pair = match_pair(&a, &b, params);
        let scene = dir.file_name().and_then(|n| n.to_str()).unwrap_or("scene").to_string();
        let png = out.join(format!("{scene}_{tag}.png"));
        pairs::pair_picture(&frames[0], &frames[1], &a, &b, &pair)
            .save_png(&png)
            .map_err(|source| RpgError::Write { path: png.clone(), source })?;
        results.push(SliceResult {
            scene,
            window_us,
            keypoints: [a.keypoints.len(), b.keypoints.len()],
            matches: pair.matches.len(),
            inliers: pair.homography.as_ref().map_or(0, |h| h.inlier_count),
            png,
        });
    }
    Ok(results)
}
