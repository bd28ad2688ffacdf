//! Feature age: how long the daemon's tracks stay on their points, the measure of the
//! Event Camera / EDS feature-tracking benchmark, on simulated scenes whose truth carries
//! every point exactly.
//!
//! Tracks are seeded at the first published frame's keypoints. A seed's true position in
//! each later frame is its first position carried by the scene's homography between the
//! two frames' feature times; the seed is in view while that lies on the sensor. Its
//! track is the keypoint with the same `track_id` in each frame, or the point the tracker
//! carried it to where no keypoint showed it. The track's age is the time from the first
//! frame to its last frame within the threshold before it ends or its error passes the
//! threshold; its feature age that age over the time the true point stays in
//! view (1 for a track that holds as long as the point is seen), averaged over the tracks
//! that reached a later frame within the threshold; the expected feature age weighs it
//! by their share of the seeds. A jump is a frame whose error exceeds [`JUMP_PX`] right after a frame
//! within the threshold: a new detection taking over the id.

use std::collections::HashMap;

use serde::Serialize;

use super::track::SequenceRecord;
use crate::encode::{FEATURES_EVENT_SHARE, t_at_event_share};
use crate::events::EventBatch;
use crate::sim::Scene;
use crate::stage::chain::FrameResult;

/// An error past this right after a correct frame is a jump, pixels.
pub const JUMP_PX: f64 = 10.0;

/// The feature-age figures of one sequence (or a group of them) at one threshold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FeatureAge {
    /// Error threshold, pixels.
    pub threshold_px: f64,
    /// Seeds whose point stays in view past the first frame.
    pub seeds: usize,
    /// Mean over the tracks that reached a later frame within the threshold of their
    /// age over their point's time in view.
    pub feature_age: f64,
    /// The feature age times the share of seeds whose track reached a later frame
    /// within the threshold (the mean over every seed, lost ones at 0).
    pub expected_feature_age: f64,
    /// Mean frames a track held (the first frame counted).
    pub mean_track_frames: f64,
    /// Share of tracks that jumped (an error over [`JUMP_PX`] right after a correct frame).
    pub jump_share: f64,
}

impl FeatureAge {
    /// The mean of `ages` weighted by their seeds.
    pub fn mean(ages: &[FeatureAge]) -> FeatureAge {
        let seeds: usize = ages.iter().map(|a| a.seeds).sum();
        let weighted =
            |f: fn(&FeatureAge) -> f64| ages.iter().map(|a| f(a) * a.seeds as f64).sum::<f64>() / seeds.max(1) as f64;
        FeatureAge {
            threshold_px: ages.first().map_or(0.0, |a| a.threshold_px),
            seeds,
            feature_age: weighted(|a| a.feature_age),
            expected_feature_age: weighted(|a| a.expected_feature_age),
            mean_track_frames: weighted(|a| a.mean_track_frames),
            jump_share: weighted(|a| a.jump_share),
        }
    }
}

/// How long a sequence's tracks held, at 5 and at 3 px, and how well its given points
/// were followed.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrackAges {
    /// [`feature_age`] at 5 px and at 3 px.
    pub at: [FeatureAge; 2],
    /// [`given_score`], where the sequence followed given points.
    pub given: Option<GivenScore>,
    /// The given points scored at the time each of [`CALIBRATION_SHARES`] of their
    /// windows' events had come by, instead of at the features' time: the calibration of
    /// [`FEATURES_EVENT_SHARE`] (empty without given points or the events).
    pub given_by_time: Vec<GivenScore>,
}

impl TrackAges {
    /// The ages and the given points' score of `results` (one sequence of `scene`), and
    /// with the sequence's `events`, the given points' calibration.
    pub fn of(scene: &Scene, results: &[FrameResult], events: Option<&EventBatch>) -> Self {
        let at_share = |share: f64| {
            let events = events?;
            given_score_at(scene, results, |r: &FrameResult| {
                let range = events.window(r.window.t0_us, r.window.t1_us);
                t_at_event_share(r.window, &events.t_us[range], share)
            })
        };
        Self {
            at: [5.0, 3.0].map(|px| feature_age(scene, results, px)),
            given: given_score(scene, results),
            given_by_time: CALIBRATION_SHARES.iter().filter_map(|&share| at_share(share)).collect(),
        }
    }
}

/// A given point is followed when its track lies this close to the truth at the end, px.
pub const GIVEN_PX: f64 = 3.0;

/// The shares of their windows' events by whose time [`TrackAges::given_by_time`] scores
/// the given points.
pub const CALIBRATION_SHARES: [f64; 10] = [0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.75, 1.0];

/// How well the points given to the tracker ([`crate::stage::carry::GivenPoints`]) were
/// followed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct GivenScore {
    /// Given points whose truth stays on the sensor from their first frame to the last.
    pub in_view: usize,
    /// Of those, the points whose track the last frame shows within [`GIVEN_PX`] of it.
    pub followed: usize,
    /// Of those in view, the points whose track the last frame shows.
    pub tracked: usize,
    /// The sum over the tracked points of their end error, each clipped at [`JUMP_PX`]
    /// (a track on another point weighs as a jump, however far off), pixels.
    pub clipped_error_sum_px: f64,
}

impl GivenScore {
    /// The sum of `scores`.
    pub fn sum(scores: impl Iterator<Item = GivenScore>) -> Option<GivenScore> {
        scores.reduce(|a, b| GivenScore {
            in_view: a.in_view + b.in_view,
            followed: a.followed + b.followed,
            tracked: a.tracked + b.tracked,
            clipped_error_sum_px: a.clipped_error_sum_px + b.clipped_error_sum_px,
        })
    }

    /// The tracked points' mean end error, each clipped at [`JUMP_PX`], pixels.
    pub fn mean_clipped_error_px(&self) -> f64 {
        self.clipped_error_sum_px / self.tracked.max(1) as f64
    }
}

/// The given points of `results` (one sequence of `scene`, in order), scored at the
/// features' times ([`FrameResult::features_t_us`]): each starts where it was given in the
/// first frame that shows given tracks, and its truth is that position carried by the
/// scene's homography. `None` without given points.
pub fn given_score(scene: &Scene, results: &[FrameResult]) -> Option<GivenScore> {
    given_score_at(scene, results, |r| r.features_t_us)
}

/// [`given_score`] with the positions of each frame taken to hold at `time_of(frame)`.
fn given_score_at(scene: &Scene, results: &[FrameResult], time_of: impl Fn(&FrameResult) -> i64) -> Option<GivenScore> {
    let start = results.iter().position(|r| r.tracks.iter().any(|p| p.given.is_some()))?;
    let (first, last) = (&results[start], results.last()?);
    let sensor = scene.config.sensor;
    let in_view = |(x, y): (f64, f64)| x >= 0.0 && y >= 0.0 && x < sensor.width as f64 && y < sensor.height as f64;
    let t0_us = time_of(first);
    let mut score = GivenScore::default();
    for p in first.tracks.iter().filter(|p| p.given.is_some()) {
        let (x0, y0) = (p.x as f64, p.y as f64);
        let truth = |r: &FrameResult| scene.sensor_homography(t0_us, time_of(r))?.apply(x0, y0);
        if !results[start..].iter().all(|r| truth(r).is_some_and(in_view)) {
            continue;
        }
        score.in_view += 1;
        let (tx, ty) = truth(last).expect("in view");
        if let Some(end) = last.tracks.iter().find(|q| q.track_id == p.track_id) {
            let error_px = (end.x as f64 - tx).hypot(end.y as f64 - ty);
            score.tracked += 1;
            score.followed += (error_px <= GIVEN_PX) as usize;
            score.clipped_error_sum_px += error_px.min(JUMP_PX);
        }
    }
    Some(score)
}

/// The feature age of the tracks in `results` (one sequence of `scene`, in order) at
/// `threshold_px`.
pub fn feature_age(scene: &Scene, results: &[FrameResult], threshold_px: f64) -> FeatureAge {
    let Some(first) = results.first() else {
        return FeatureAge { threshold_px, ..FeatureAge::default() };
    };
    let sensor = scene.config.sensor;
    let in_view = |(x, y): (f64, f64)| x >= 0.0 && y >= 0.0 && x < sensor.width as f64 && y < sensor.height as f64;
    let t0_us = first.features_t_us;
    // Each later frame: its time, the truth from the first frame, its keypoints by track.
    let frames: Vec<_> = results[1..]
        .iter()
        .filter_map(|r| {
            let t_us = r.features_t_us;
            let truth = scene.sensor_homography(t0_us, t_us)?;
            // A track is where the tracker carried its point, shown by a keypoint or not.
            let by_id: HashMap<u64, (f32, f32)> = r.tracks.iter().map(|p| (p.track_id, (p.x, p.y))).collect();
            Some((t_us, truth, by_id))
        })
        .collect();
    let (mut seeds, mut started, mut jumped) = (0usize, 0usize, 0usize);
    let (mut age_sum, mut frames_sum) = (0.0, 0.0);
    for (k, &id) in first.keypoints.iter().zip(&first.track_ids) {
        let (x0, y0) = (k.x as f64, k.y as f64);
        // The point's time in view: up to the last frame it is on the sensor, in a row.
        let truths: Vec<(f64, f64)> =
            frames.iter().map_while(|(_, truth, _)| truth.apply(x0, y0).filter(|&p| in_view(p))).collect();
        if truths.is_empty() {
            continue;
        }
        seeds += 1;
        let seen_us = (frames[truths.len() - 1].0 - t0_us) as f64;
        // Frames the track held to (index + 1 of the last correct one), and those it held.
        let (mut last_correct, mut held, mut was_correct, mut jumps) = (0usize, 0usize, true, false);
        for (f, ((_, _, by_id), &(tx, ty))) in frames.iter().zip(&truths).enumerate() {
            // A live track is in every frame, detected or carried: one missing has ended.
            let Some(&(x, y)) = by_id.get(&id) else { break };
            let error = ((x as f64 - tx).powi(2) + (y as f64 - ty).powi(2)).sqrt();
            jumps |= was_correct && error > JUMP_PX;
            was_correct = error <= threshold_px;
            if !was_correct {
                break;
            }
            (last_correct, held) = (f + 1, held + 1);
        }
        let age_us = if last_correct == 0 { 0.0 } else { (frames[last_correct - 1].0 - t0_us) as f64 };
        age_sum += (age_us / seen_us).min(1.0);
        frames_sum += (held + 1) as f64;
        started += (held > 0) as usize;
        jumped += jumps as usize;
    }
    let n = seeds.max(1) as f64;
    FeatureAge {
        threshold_px,
        seeds,
        feature_age: age_sum / started.max(1) as f64,
        expected_feature_age: age_sum / n,
        mean_track_frames: frames_sum / n,
        jump_share: jumped as f64 / n,
    }
}

/// How the seeds' tracks stood in one later frame of a sequence.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TrackErrorAt {
    /// Time since the first frame (the features' times), ms.
    pub t_ms: f64,
    /// Seeds whose point is on the sensor in this frame.
    pub in_view: usize,
    /// Of those, the seeds whose track is live here and within 5 px of the truth.
    pub within_5px: usize,
    /// Median error of the live tracks of those seeds, pixels (`None`: none live).
    pub median_error_px: Option<f64>,
}

/// The seeds' tracks frame by frame (the same seeds and truth as [`feature_age`]), for
/// the error-over-time chart ([`super::plot::tracks_svg`]).
pub fn error_over_time(scene: &Scene, results: &[FrameResult]) -> Vec<TrackErrorAt> {
    let Some(first) = results.first() else { return Vec::new() };
    let sensor = scene.config.sensor;
    let in_view = |(x, y): (f64, f64)| x >= 0.0 && y >= 0.0 && x < sensor.width as f64 && y < sensor.height as f64;
    let t0_us = first.features_t_us;
    results[1..]
        .iter()
        .filter_map(|r| {
            let t_us = r.features_t_us;
            let truth = scene.sensor_homography(t0_us, t_us)?;
            let by_id: HashMap<u64, (f32, f32)> = r.tracks.iter().map(|p| (p.track_id, (p.x, p.y))).collect();
            let mut errors = Vec::new();
            let mut seen = 0;
            for (k, id) in first.keypoints.iter().zip(&first.track_ids) {
                let Some((tx, ty)) = truth.apply(k.x as f64, k.y as f64).filter(|&p| in_view(p)) else { continue };
                seen += 1;
                if let Some(&(x, y)) = by_id.get(id) {
                    errors.push((x as f64 - tx).hypot(y as f64 - ty));
                }
            }
            errors.sort_by(f64::total_cmp);
            Some(TrackErrorAt {
                t_ms: (t_us - t0_us) as f64 / 1e3,
                in_view: seen,
                within_5px: errors.iter().filter(|&&e| e <= 5.0).count(),
                median_error_px: errors.get(errors.len() / 2).copied(),
            })
        })
        .collect()
}

/// The feature-age table of `sequences` (`eventpoint eval tracks`) for the tracks `ages`
/// picks (the daemon's, or a baseline's): every sequence, per motion kind and per speed,
/// and over all.
pub fn markdown(sequences: &[SequenceRecord], ages: impl Fn(&SequenceRecord) -> TrackAges) -> String {
    let header = "| seeds | feature age 5 px | expected 5 px | feature age 3 px | expected 3 px | mean track frames | tracks that jump |\n";
    let row = |group: String, records: Vec<&SequenceRecord>| {
        let at = |i: usize| FeatureAge::mean(&records.iter().map(|r| ages(r).at[i]).collect::<Vec<_>>());
        let (five, three) = (at(0), at(1));
        format!(
            "| {group} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.1} | {:.1} % |\n",
            five.seeds,
            five.feature_age,
            five.expected_feature_age,
            three.feature_age,
            three.expected_feature_age,
            five.mean_track_frames,
            100.0 * five.jump_share
        )
    };
    let mut md = format!("| sequence {header}|---|---|---|---|---|---|---|---|\n");
    for r in sequences {
        md += &row(format!("{} {} {} px/s", r.texture.name(), r.motion.name(), r.speed_px_s), vec![r]);
    }
    md += &format!("\n| group {header}|---|---|---|---|---|---|---|---|\n");
    let mut motions: Vec<_> = sequences.iter().map(|r| r.motion).collect();
    motions.dedup();
    motions.sort_by_key(|m| m.name());
    motions.dedup();
    for &motion in &motions {
        md += &row(motion.name().to_string(), sequences.iter().filter(|r| r.motion == motion).collect());
    }
    let mut speeds: Vec<f64> = sequences.iter().map(|r| r.speed_px_s).collect();
    speeds.sort_by(f64::total_cmp);
    speeds.dedup();
    for speed in speeds {
        md += &row(format!("{speed} px/s"), sequences.iter().filter(|r| r.speed_px_s == speed).collect());
    }
    md += &row("**all**".to_string(), sequences.iter().collect());
    if sequences.iter().any(|r| ages(r).given.is_some()) {
        md += &format!("\n| given points | in view throughout | within {GIVEN_PX} px at the end |\n|---|---|---|\n");
        let given_row = |group: String, records: Vec<&SequenceRecord>| {
            let s = GivenScore::sum(records.iter().filter_map(|r| ages(r).given)).unwrap_or_default();
            let share = 100.0 * s.followed as f64 / s.in_view.max(1) as f64;
            format!("| {group} | {} | {} ({share:.1} %) |\n", s.in_view, s.followed)
        };
        for motion in &motions {
            md += &given_row(motion.name().to_string(), sequences.iter().filter(|r| r.motion == *motion).collect());
        }
        md += &given_row("**all**".to_string(), sequences.iter().collect());
        md += &format!(
            "\n| given points scored when this share of each window's events had come | within {GIVEN_PX} px at the end | mean end error (each at most {JUMP_PX} px) |\n|---|---|---|\n"
        );
        for (i, share) in CALIBRATION_SHARES.iter().enumerate() {
            let s = GivenScore::sum(sequences.iter().filter_map(|r| ages(r).given_by_time.get(i).copied()))
                .unwrap_or_default();
            let features = if *share == FEATURES_EVENT_SHARE { " (the features' time)" } else { "" };
            let followed = 100.0 * s.followed as f64 / s.in_view.max(1) as f64;
            md += &format!(
                "| {:.1} %{features} | {followed:.1} % | {:.2} px |\n",
                100.0 * share,
                s.mean_clipped_error_px()
            );
        }
    }
    md
}
