//! The paper's stereo protocol on DSEC (Sec. 4.2, Table 3): at each ground-truth
//! disparity time, a frame of each event camera from the `window_ms` before it (events
//! rectified by the camera's `rectify_map`), keypoints matched left ↔ right, and a match
//! (x, y) ↔ (x′, y′) counted correct when |x − d(x, y) − x′| < σ for σ = 3, 6, 9 px, over
//! the matches whose left keypoint has a known disparity. A frame's precision is its
//! correct share of those; a sequence's is the mean over frames (the paper's equation).
//!
//! Matching is rectified by default: a keypoint's candidates lie within
//! [`DEFAULT_ROW_BAND_PX`] of its row at a non-negative disparity, as a stereo matcher
//! searches them (`row_band_px = None` matches over the whole frame instead).
//!
//! The paper's rule looks at columns only; a match to the right column but another row
//! passes it. Beside it we report the share that also lies within σ of the row
//! (|y − y′| < σ), which rectified stereo demands.

use serde::Serialize;

use super::EvalFrame;
use super::planar::{EvalError, Method};
use crate::encode::Window;
use crate::features::matching::{Descriptors, FloatDescriptors, RowBand, match_rectified};
use crate::features::pair::Features;
use crate::features::pair::{PairParams, match_pair, pair_from_matches};
use crate::formats::dsec_stereo::{StereoError, StereoSequence};

/// The correct-match thresholds of the paper, pixels.
pub const SIGMAS_PX: [f64; 3] = [3.0, 6.0, 9.0];

/// How frames are made and which are used.
#[derive(Clone, Debug, Serialize)]
pub struct DsecProtocol {
    /// Length of each frame's window, ending at the disparity time, ms (the paper: 50).
    pub window_ms: f64,
    /// At most this many disparity times, spread evenly over the sequence (0: all).
    pub max_frames: usize,
    /// Rectified matching: each keypoint's candidates within this many pixels of its row
    /// (and at a disparity from 0 to half the width), as a stereo matcher searches;
    /// `None`: over the whole frame.
    pub row_band_px: Option<f32>,
    /// Keypoints nearer the frame's edge than this are not used, pixels (every method's).
    pub border_px: usize,
}

impl Default for DsecProtocol {
    fn default() -> Self {
        Self { window_ms: 50.0, max_frames: 0, row_band_px: Some(DEFAULT_ROW_BAND_PX), border_px: DEFAULT_BORDER_PX }
    }
}

pub use crate::features::keypoints::STEREO_BORDER_PX as DEFAULT_BORDER_PX;

/// Rows searched either side in rectified matching, pixels: rectification leaves a
/// point within a pixel or two of its row.
pub const DEFAULT_ROW_BAND_PX: f32 = 2.0;

/// One frame pair's counts.
#[derive(Clone, Debug, Serialize)]
pub struct FramePairScore {
    /// The disparity map's number.
    pub index: u32,
    /// Its time, µs.
    pub t_us: i64,
    /// Keypoints left and right.
    pub keypoints: [usize; 2],
    /// Matches.
    pub matches: usize,
    /// Matches whose left keypoint has a known disparity.
    pub valid: usize,
    /// Of those, correct by the paper's rule at each σ.
    pub correct: [usize; 3],
    /// Of those, also within σ of the row.
    pub correct_in_row: [usize; 3],
}

/// A method's figures on one sequence.
#[derive(Clone, Debug, Serialize)]
pub struct DsecSummary {
    /// The sequence folder's name.
    pub sequence: String,
    /// Frame pairs scored (those with at least one valid match).
    pub frames: usize,
    /// Frame pairs without a valid match (left out of the means).
    pub frames_without_valid_matches: usize,
    /// Mean precision over frames at σ = 3, 6, 9 px (the paper's).
    pub precision: [f64; 3],
    /// The same with the row checked too.
    pub precision_in_row: [f64; 3],
    /// Mean matches per frame pair.
    pub matches: f64,
    /// Mean valid matches per frame pair.
    pub valid_matches: f64,
    /// Events the rectification maps put outside the rectified frame, left and right.
    pub rectified_outside: [u64; 2],
}

/// A method's result on one sequence.
#[derive(Clone, Debug, Serialize)]
pub struct DsecResult {
    /// The summary.
    pub summary: DsecSummary,
    /// Every frame pair.
    pub pairs: Vec<FramePairScore>,
}

/// Why the protocol could not run.
#[derive(Debug, thiserror::Error)]
pub enum DsecError {
    /// The sequence's files.
    #[error(transparent)]
    Sequence(#[from] StereoError),
    /// A method failed.
    #[error(transparent)]
    Method(#[from] EvalError),
    /// Its events could not be read.
    #[error(transparent)]
    Read(#[from] crate::formats::ReadError),
    /// No disparity time has events before it.
    #[error("{0}: no disparity map has a full window of events before it")]
    NoFrames(String),
}

/// The disparity times the protocol uses: those with a whole window after the first
/// events of both cameras, thinned evenly to `max_frames`.
fn frame_times(sequence: &StereoSequence, protocol: &DsecProtocol) -> Vec<usize> {
    let window_us = (protocol.window_ms * 1e3).round() as i64;
    let start = sequence.left.events.t_offset_us().max(sequence.right.events.t_offset_us());
    let usable: Vec<usize> =
        (0..sequence.disparities.len()).filter(|&k| sequence.disparities[k].t_us - window_us >= start).collect();
    if protocol.max_frames == 0 || usable.len() <= protocol.max_frames {
        return usable;
    }
    (0..protocol.max_frames).map(|i| usable[i * usable.len() / protocol.max_frames]).collect()
}

/// Runs the protocol with `method` over `sequence`.
pub fn evaluate(
    method: &mut Method,
    sequence: &StereoSequence,
    protocol: &DsecProtocol,
    params: &PairParams,
    mut progress: impl FnMut(usize, usize),
) -> Result<DsecResult, DsecError> {
    let name =
        sequence.dir.file_name().map_or_else(|| sequence.dir.display().to_string(), |n| n.to_string_lossy().into());
    let sensor = sequence.calibration.sensor;
    let window_us = (protocol.window_ms * 1e3).round() as i64;
    let times = frame_times(sequence, protocol);
    if times.is_empty() {
        return Err(DsecError::NoFrames(sequence.dir.display().to_string()));
    }
    let mut pairs = Vec::new();
    let mut outside = [0u64; 2];
    for (n, &k) in times.iter().enumerate() {
        progress(n, times.len());
        let file = &sequence.disparities[k];
        let disparity = sequence.disparity(file)?;
        // Events from a window before the frame's too: the event-corner baselines build
        // their surfaces from them.
        let read_from = file.t_us - 2 * window_us;
        let window = Window { t0_us: file.t_us - window_us, t1_us: file.t_us };
        let mut features = Vec::with_capacity(2);
        for (side, camera) in [&sequence.left, &sequence.right].into_iter().enumerate() {
            let raw = camera.events.window(read_from, file.t_us)?;
            let (events, off) = camera.rectify.rectify(&raw, sensor);
            outside[side] += off;
            let mut f = method.features(&EvalFrame::new(&events, window, sensor), params)?;
            drop_near_border(&mut f, sensor, protocol.border_px);
            features.push(f);
        }
        let pair = match protocol.row_band_px {
            Some(row_px) => {
                let band = RowBand { row_px, max_disparity_px: sensor.width as f32 / 2.0 };
                let (l, r) = (&features[0], &features[1]);
                let matches =
                    match_rectified(&l.keypoints, &l.descriptors, &r.keypoints, &r.descriptors, band, &params.matching);
                pair_from_matches(l, r, params, matches)
            }
            None => match_pair(&features[0], &features[1], params),
        };
        let mut score = FramePairScore {
            index: file.index,
            t_us: file.t_us,
            keypoints: [features[0].keypoints.len(), features[1].keypoints.len()],
            matches: pair.matches.len(),
            valid: 0,
            correct: [0; 3],
            correct_in_row: [0; 3],
        };
        for (m, q) in pair.matches.iter().zip(&pair.points_b) {
            let p = features[0].keypoints[m.i];
            let Some(d) = disparity.at(p.x.round() as i64, p.y.round() as i64) else { continue };
            score.valid += 1;
            let (dx, dy) = ((p.x as f64 - d - q[0]).abs(), (p.y as f64 - q[1]).abs());
            for (s, sigma) in SIGMAS_PX.iter().enumerate() {
                score.correct[s] += (dx < *sigma) as usize;
                score.correct_in_row[s] += (dx < *sigma && dy < *sigma) as usize;
            }
        }
        pairs.push(score);
    }
    progress(times.len(), times.len());
    let scored: Vec<&FramePairScore> = pairs.iter().filter(|p| p.valid > 0).collect();
    let mean_share = |count: &dyn Fn(&FramePairScore) -> usize| {
        scored.iter().map(|p| count(p) as f64 / p.valid as f64).sum::<f64>() / scored.len().max(1) as f64
    };
    let per_frame = |v: &dyn Fn(&FramePairScore) -> usize| {
        pairs.iter().map(|p| v(p) as f64).sum::<f64>() / pairs.len().max(1) as f64
    };
    let summary = DsecSummary {
        sequence: name,
        frames: scored.len(),
        frames_without_valid_matches: pairs.len() - scored.len(),
        precision: std::array::from_fn(|s| mean_share(&|p| p.correct[s])),
        precision_in_row: std::array::from_fn(|s| mean_share(&|p| p.correct_in_row[s])),
        matches: per_frame(&|p| p.matches),
        valid_matches: per_frame(&|p| p.valid),
        rectified_outside: outside,
    };
    Ok(DsecResult { summary, pairs })
}

/// Leaves out the keypoints (and their descriptors) within `border_px` of the edge.
fn drop_near_border(features: &mut Features, sensor: crate::events::SensorSize, border_px: usize) {
    let (w, h, b) = (sensor.width as f32, sensor.height as f32, border_px as f32);
    let keep: Vec<usize> = (0..features.keypoints.len())
        .filter(|&i| {
            let k = features.keypoints[i];
            k.x >= b && k.y >= b && k.x < w - b && k.y < h - b
        })
        .collect();
    if keep.len() == features.keypoints.len() {
        return;
    }
    features.keypoints = keep.iter().map(|&i| features.keypoints[i]).collect();
    features.descriptors = match &features.descriptors {
        Descriptors::Float(d) => Descriptors::Float(FloatDescriptors::new(d.values().select(ndarray::Axis(0), &keep))),
        Descriptors::Binary(d) => Descriptors::Binary(keep.iter().map(|&i| d[i]).collect()),
    };
}

/// The summaries as a markdown table, one row per method and sequence.
pub fn markdown_table(rows: &[(String, DsecSummary)]) -> String {
    let mut s = String::from(
        "| method | sequence | frames | precision σ < 3 / 6 / 9 px (paper's rule) | and within σ of the row | matches | with disparity |\n|---|---|---|---|---|---|---|\n",
    );
    let pct = |v: [f64; 3]| format!("{:.1} / {:.1} / {:.1} %", 100.0 * v[0], 100.0 * v[1], 100.0 * v[2]);
    for (method, r) in rows {
        s += &format!(
            "| {method} | {} | {} | {} | {} | {:.0} | {:.0} |\n",
            r.sequence,
            r.frames,
            pct(r.precision),
            pct(r.precision_in_row),
            r.matches,
            r.valid_matches
        );
    }
    s
}
