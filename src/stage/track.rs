//! Frame-to-frame tracking, the daemon's geometry stage: each frame's features are
//! matched to the previous frame and to a keyframe, homographies are estimated, and
//! keypoints keep a track id while they are matched from frame to frame.
//!
//! A keypoint inherits the id of the previous-frame keypoint it matches as an inlier of
//! the previous-frame homography; others start new tracks (without a homography, every
//! keypoint does: an unconfirmed match would as likely hand an old id to a new point).
//! The keyframe is replaced by the current frame when its homography fails or keeps
//! fewer than `min_keyframe_inliers` inliers, or fewer than `min_keyframe_inlier_share`
//! of the previous-frame pair's.
//!
//! With `guided_radius_px`, both pairs are matched where the motion so far predicts
//! ([`match_pair_guided`]): the previous frame by the last measured motion, carried over
//! the time since (a homography over its own time span, composed with itself for each
//! such span: rotation and zoom as well as translation), the keyframe by that after the
//! keyframe's last homography. A guided pair that keeps fewer than `min_keyframe_inliers`
//! inliers (the prediction was wrong: a jolt) is matched again over the whole frame.
//!
//! Between published frames the tracker may see *steps* ([`Tracker::step`]: frames the
//! slicer cuts a long period into, [`crate::stage::slicer::FrameKind::Step`]). Each is
//! matched to the one before, guided the same way, and the homographies and inlier
//! matches chain. A frame 100 ms after the previous one is then paired with it twice: by
//! matching the two directly where the chain through the steps puts the previous
//! frame's points (guided by a measured motion, not a guess), and by carrying the chain's
//! matches on through the newest step's pair to this frame, refined and estimated as
//! one pair. The one with more inliers is published: the direct pair keeps more points
//! where descriptors survive the whole gap, the chained one holds where they do not (a
//! fast zoom changes the scale by a fifth in 100 ms). Steps move no track ids and
//! publish nothing.
//!
//! A tracker that falls behind real time ([`Pace::Behind`]: frames wait for it, or for
//! the model) defers the keyframe pair of a frame whose previous-frame pair held: that
//! frame is published without a keyframe homography, the keyframe stays, and its
//! motion to the previous frame is carried on by the previous-frame homography. Half the
//! tracking work is shed, counted (`keyframe_pairs_deferred`), instead of whole frames
//! dropped at the inference queue. Further behind ([`Pace::FarBehind`]) the previous-frame
//! pair is not refined either (`refinements_skipped`): its matches stay at the keypoints.

use serde::Serialize;

use super::carry::{Carriers, LiveTrack, TrackEnds, TrackPoint, anchor, births, follow, keep_within_capacity};
use super::given::{GivenRoutes, RecentFrames};
use crate::features::Match;
use crate::features::matching::Descriptors;
use crate::features::pair::{
    Features, PairParams, PairResult, match_pair, match_pair_guided, pair_from_predicted_matches,
};
use crate::geometry::Homography;

/// Tracker settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerParams {
    /// Matching and estimation.
    pub pair: PairParams,
    /// Fewest keyframe inliers before the keyframe is replaced (and fewest inliers of a
    /// guided pair before it is matched again over the whole frame).
    pub min_keyframe_inliers: usize,
    /// How far from its predicted position a match may lie, pixels (0: no guided
    /// matching, every pair over the whole frame).
    pub guided_radius_px: f32,
    /// The keyframe is also replaced when its pair keeps fewer inliers than this share
    /// of the previous-frame pair's: a keyframe seen that much worse than the last frame
    /// gives a homography too loose to publish.
    pub min_keyframe_inlier_share: f32,
}

/// [`TrackerParams::min_keyframe_inlier_share`] by default.
pub const MIN_KEYFRAME_INLIER_SHARE: f32 = 0.5;

/// [`TrackerParams::guided_radius_px`] by default: at 700 px/s a constant-velocity
/// prediction 50 ms ahead is off by up to about 10 px where the motion turns.
pub const GUIDED_RADIUS_PX: f32 = 24.0;

impl Default for TrackerParams {
    /// The daemon's defaults: match refinement on (about 4 ms a pair of 1000 matches
    /// with AVX2), which with the shipped strided-stem model fits 20 frames/s at 640×480
    /// on a 2-core machine (docs/performance.md), and guided matching.
    fn default() -> Self {
        Self {
            pair: PairParams::default(),
            min_keyframe_inliers: 20,
            guided_radius_px: GUIDED_RADIUS_PX,
            min_keyframe_inlier_share: MIN_KEYFRAME_INLIER_SHARE,
        }
    }
}

/// A frame as the tracker keeps it.
#[derive(Clone, Debug)]
struct TrackedFrame {
    t_us: i64,
    features: Features,
    track_ids: Vec<u64>,
}

/// The newest step since the previous published frame.
#[derive(Clone, Debug)]
struct StepFrame {
    t_us: i64,
    features: Features,
    /// Homography from the previous published frame's pixels to this step's.
    from_previous: Homography,
    /// Per keypoint of this step, the previous published frame's keypoint it was matched
    /// to through every step between (inliers all the way), if any.
    origin: Vec<Option<usize>>,
}

/// Most times a measured motion is composed with itself to predict across a longer gap
/// (windows skipped as sparse, frames dropped): farther out a constant-velocity guess
/// constrains little, and the unguided match takes over.
const MAX_MOTION_SPANS: i64 = 4;

/// The camera's motion last measured: a homography over the time it spanned.
#[derive(Clone, Copy, Debug)]
struct Motion {
    homography: Homography,
    span_us: i64,
}

impl Motion {
    /// The motion over `span_us` at the same rate: the homography composed with itself
    /// once for each of its own spans in `span_us` (rounded, 1 to [`MAX_MOTION_SPANS`]).
    fn over(&self, span_us: i64) -> Homography {
        let times = (span_us as f64 / self.span_us.max(1) as f64).round() as i64;
        let mut h = self.homography;
        for _ in 1..times.clamp(1, MAX_MOTION_SPANS) {
            h = self.homography.compose(&h);
        }
        h
    }
}

/// What one frame gave.
#[derive(Clone, Debug)]
pub struct TrackUpdate {
    /// The frame's time (its window's end), microseconds.
    pub t_us: i64,
    /// Track id of each keypoint, in keypoint order.
    pub track_ids: Vec<u64>,
    /// Every live track's point in this frame (`super::carry`), oldest first.
    pub tracks: Vec<TrackPoint>,
    /// Matches and homography to the previous frame (`None` for the first frame).
    pub to_previous: Option<PairResult>,
    /// Matches and homography to the keyframe (`None` when this frame is the first).
    pub to_keyframe: Option<PairResult>,
    /// Time of the keyframe used.
    pub keyframe_t_us: i64,
    /// Whether this frame became the new keyframe.
    pub new_keyframe: bool,
}

/// Whether the stages keep up with the frames: what the tracker may shed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Pace {
    /// Nothing waits: every pair is matched.
    #[default]
    OnTime,
    /// Frames wait for the tracker or the model: the keyframe pair is deferred where the
    /// previous-frame pair held.
    Behind,
    /// More than one frame waits: as [`Pace::Behind`], and the previous-frame pair is not
    /// refined.
    FarBehind,
}

/// Counters of a tracker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct TrackerStats {
    /// Frames seen.
    pub frames: u64,
    /// Tracks started.
    pub tracks_started: u64,
    /// Keyframe replacements.
    pub keyframes: u64,
    /// Steps between published frames followed.
    #[serde(default)]
    pub steps: u64,
    /// Steps whose pair to the frame before kept too few inliers: the motion goes on
    /// from the last step that held.
    #[serde(default)]
    pub steps_lost: u64,
    /// Published pairs to the previous frame that came from the matches chained through
    /// the steps (they kept more inliers than the direct pair).
    #[serde(default)]
    pub chained_pairs: u64,
    /// Frames published without a keyframe pair because the tracker was behind
    /// ([`Pace::Behind`]).
    #[serde(default)]
    pub keyframe_pairs_deferred: u64,
    /// Frames whose pair to the previous frame was not refined because the tracker was
    /// far behind ([`Pace::FarBehind`]).
    #[serde(default)]
    pub refinements_skipped: u64,
    /// Pairs matched to frames before the previous one to place given points
    /// ([`super::given`]; not while the tracker is behind).
    #[serde(default)]
    pub given_route_pairs: u64,
    /// Tracks ended, by reason.
    #[serde(default)]
    pub ended: TrackEnds,
}

/// Tracks features across frames.
#[derive(Default)]
pub struct Tracker {
    params: TrackerParams,
    previous: Option<TrackedFrame>,
    keyframe: Option<TrackedFrame>,
    /// The newest step since `previous`.
    latest_step: Option<StepFrame>,
    /// The motion last measured (between the two newest frames followed): the
    /// constant-velocity prediction.
    motion: Option<Motion>,
    /// The keyframe's homography to the previous frame.
    keyframe_to_previous: Option<Homography>,
    next_id: u64,
    /// The live tracks, at their points in the previous frame.
    tracks: Vec<LiveTrack>,
    /// The newest frames, while given points are followed: they are placed from each.
    recent: RecentFrames,
    stats: TrackerStats,
}

impl Tracker {
    /// A tracker with `params`.
    pub fn new(params: TrackerParams) -> Self {
        Self { params, ..Self::default() }
    }

    /// Counters so far.
    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Forgets the previous frame, the keyframe and the motion, keeping the counters and
    /// track ids counting: the next frame is of a new event clock, unrelated to them.
    pub fn restart(&mut self) {
        *self = Self { params: self.params, next_id: self.next_id, stats: self.stats, ..Self::default() };
    }

    /// Starts tracks at `points` (pixels) of the newest frame, given by a user rather than
    /// detected: followed as every track is, never replaced by another, each with its
    /// index in `points` ([`TrackPoint::given`]). Nothing before the first frame.
    pub fn follow_given(&mut self, points: &[[f32; 2]]) -> Vec<TrackPoint> {
        let Some(previous) = &self.previous else { return Vec::new() };
        let dim = match &previous.features.descriptors {
            Descriptors::Float(d) => d.values().ncols(),
            _ => 0,
        };
        let first_id = self.next_id;
        let mut given: Vec<LiveTrack> =
            points.iter().enumerate().map(|(i, &p)| LiveTrack::given(first_id + i as u64, i as u32, p, dim)).collect();
        self.next_id += points.len() as u64;
        self.stats.tracks_started += points.len() as u64;
        if let Some((key_t_us, to_keyframe)) = self.newest_to_keyframe(previous.t_us) {
            anchor(&mut given, key_t_us, to_keyframe.as_ref());
        }
        self.recent.add_given(
            previous.t_us,
            &previous.features,
            given.iter().map(|t| (t.point.track_id, [t.point.x, t.point.y])),
        );
        let started = given.iter().map(|t| t.point).collect();
        self.tracks.extend(given);
        started
    }

    /// The keyframe's time and the homography from the newest frame (of time
    /// `newest_t_us`, the keyframe itself or the one `keyframe_to_previous` leads to) to it.
    fn newest_to_keyframe(&self, newest_t_us: i64) -> Option<(i64, Option<Homography>)> {
        let key = self.keyframe.as_ref()?;
        let to_keyframe = match key.t_us == newest_t_us {
            true => Some(Homography::IDENTITY),
            false => self.keyframe_to_previous.and_then(|h| h.inverse()),
        };
        Some((key.t_us, to_keyframe))
    }

    /// Matches `earlier` to `current` where `prediction` says (when guided matching is on
    /// and there is one), over the whole frame when that keeps too few inliers.
    fn pair(&self, earlier: &Features, current: &Features, prediction: Option<Homography>) -> PairResult {
        self.pair_with(&self.params.pair, earlier, current, prediction)
    }

    /// [`Tracker::pair`] with the matching and estimation settings `p`.
    fn pair_with(
        &self,
        p: &PairParams,
        earlier: &Features,
        current: &Features,
        prediction: Option<Homography>,
    ) -> PairResult {
        let radius = self.params.guided_radius_px;
        match prediction.filter(|_| radius > 0.0) {
            Some(predicted) => {
                let guided = match_pair_guided(earlier, current, p, &predicted, radius);
                if guided.homography.as_ref().is_ok_and(|h| h.inlier_count >= self.params.min_keyframe_inliers) {
                    guided
                } else {
                    match_pair(earlier, current, p)
                }
            }
            None => match_pair(earlier, current, p),
        }
    }

    /// Follows the motion through a step of time `t_us` between published frames: it is
    /// matched to the step before (or the previous published frame) and, when that holds,
    /// becomes the newest step. Before the first published frame there is nothing to
    /// follow from, and the step is passed over.
    pub fn step(&mut self, t_us: i64, features: Features) {
        self.stats.steps += 1;
        let Some(previous) = &self.previous else { return };
        let step = self.latest_step.as_ref();
        let (from_t_us, from) = step.map_or((previous.t_us, &previous.features), |s| (s.t_us, &s.features));
        let prediction = self.motion.map(|m| m.over(t_us - from_t_us));
        let pair = self.pair(from, &features, prediction);
        match pair.homography.as_ref().ok().filter(|h| h.inlier_count >= self.params.min_keyframe_inliers) {
            Some(estimate) => {
                let h = estimate.homography;
                let from_previous = step.map_or(h, |s| h.compose(&s.from_previous));
                let mut origin = vec![None; features.keypoints.len()];
                for (m, _) in pair.matches.iter().zip(&estimate.inliers).filter(|(_, inlier)| **inlier) {
                    origin[m.j] = step.map_or(Some(m.i), |s| s.origin[m.i]);
                }
                self.motion = Some(Motion { homography: h, span_us: t_us - from_t_us });
                self.latest_step = Some(StepFrame { t_us, features, from_previous, origin });
            }
            None => self.stats.steps_lost += 1,
        }
    }

    /// Adds the published frame of time `t_us`, shedding what `pace` allows.
    pub fn update(&mut self, t_us: i64, features: Features, pace: Pace) -> TrackUpdate {
        self.stats.frames += 1;
        let current = &features;
        // The newest step's pair to this frame, and where it held, the previous frame's
        // matches carried through the steps to this one, with the chained homography.
        let step = self.latest_step.take();
        let through_step = step.as_ref().and_then(|s| {
            let pair = self.pair(&s.features, current, self.motion.map(|m| m.over(t_us - s.t_us)));
            let held = pair.homography.as_ref().ok().filter(|h| h.inlier_count >= self.params.min_keyframe_inliers)?;
            let matches: Vec<Match> = pair
                .matches
                .iter()
                .zip(&held.inliers)
                .filter(|(_, inlier)| **inlier)
                .filter_map(|(m, _)| s.origin[m.i].map(|i| Match { i, ..*m }))
                .collect();
            Some((held.homography, held.homography.compose(&s.from_previous), matches))
        });
        // Where the previous frame's pixels should be now: the chain through the steps
        // where it held, else the last motion over the time since.
        let predicted_from_previous = match (&through_step, &self.previous) {
            (Some((_, chained, _)), _) => Some(*chained),
            (None, Some(prev)) => {
                let from_t_us = step.as_ref().map_or(prev.t_us, |s| s.t_us);
                let over = self.motion.map(|m| m.over(t_us - from_t_us));
                match &step {
                    Some(s) => over.map(|h| h.compose(&s.from_previous)),
                    None => over,
                }
            }
            (None, None) => None,
        };
        let keyed_prediction = predicted_from_previous.zip(self.keyframe_to_previous).map(|(s, k)| s.compose(&k));
        let this = &*self;
        let held = |pair: &PairResult| {
            pair.homography.as_ref().is_ok_and(|h| h.inlier_count >= this.params.min_keyframe_inliers)
        };
        let (to_previous, to_keyframe) = match (&self.previous, &self.keyframe) {
            (None, _) => (None, None),
            // Right after a keyframe change the keyframe is the previous frame: match once.
            (Some(prev), Some(key)) if key.t_us == prev.t_us => {
                let pair = this.pair(&prev.features, current, predicted_from_previous);
                (Some(pair.clone()), Some(pair))
            }
            // Behind: the previous frame first (unrefined when far behind), and the keyframe
            // only if that failed.
            (Some(prev), key) if pace != Pace::OnTime => {
                let unrefined = PairParams { refine: None, ..this.params.pair };
                let to_previous = match pace {
                    Pace::FarBehind => this.pair_with(&unrefined, &prev.features, current, predicted_from_previous),
                    _ => this.pair(&prev.features, current, predicted_from_previous),
                };
                let to_keyframe = match held(&to_previous) {
                    true => None,
                    false => key.as_ref().map(|key| this.pair(&key.features, current, keyed_prediction)),
                };
                (Some(to_previous), to_keyframe)
            }
            // Two independent pairs: the keyframe's on a second thread, so the frame's
            // latency is the slower of the two rather than their sum.
            (Some(prev), key) => std::thread::scope(|scope| {
                let keyed =
                    key.as_ref().map(|key| scope.spawn(move || this.pair(&key.features, current, keyed_prediction)));
                let to_previous = this.pair(&prev.features, current, predicted_from_previous);
                (Some(to_previous), keyed.map(|h| h.join().expect("keyframe matching thread")))
            }),
        };
        let inliers = |pair: &Option<PairResult>| {
            pair.as_ref().and_then(|p| p.homography.as_ref().ok()).map_or(0, |h| h.inlier_count)
        };
        // The chained pair where it keeps more inliers than the direct one.
        let to_previous = match (&self.previous, &through_step) {
            (Some(prev), Some((_, chained, matches))) => {
                let carried = Some(pair_from_predicted_matches(
                    &prev.features,
                    current,
                    &self.params.pair,
                    matches.clone(),
                    chained,
                ));
                if inliers(&carried) > inliers(&to_previous) {
                    self.stats.chained_pairs += 1;
                    carried
                } else {
                    to_previous
                }
            }
            _ => to_previous,
        };
        let estimate =
            |pair: &Option<PairResult>| pair.as_ref().and_then(|p| p.homography.as_ref().ok()).map(|h| h.homography);
        // The motion from here on: over the last step to this frame where there was one.
        self.motion = match (&through_step, &step, estimate(&to_previous)) {
            (Some((last, _, _)), Some(s), _) => Some(Motion { homography: *last, span_us: t_us - s.t_us }),
            (None, Some(s), Some(h)) => s
                .from_previous
                .inverse()
                .map(|back| Motion { homography: h.compose(&back).normalized(), span_us: t_us - s.t_us }),
            (None, None, Some(h)) => {
                self.previous.as_ref().map(|prev| Motion { homography: h, span_us: t_us - prev.t_us })
            }
            _ => None,
        };
        // Ids pass along the inliers of the previous frame's homography only: a match no
        // geometry confirms is as likely a new point taking over an old id.
        let mut track_ids = vec![u64::MAX; features.keypoints.len()];
        if let (Some(prev), Some(pair)) = (&self.previous, &to_previous)
            && let Ok(estimate) = &pair.homography
        {
            for (m, _) in pair.matches.iter().zip(&estimate.inliers).filter(|(_, inlier)| **inlier) {
                track_ids[m.j] = prev.track_ids[m.i];
            }
        }
        let needed = self
            .params
            .min_keyframe_inliers
            .max((self.params.min_keyframe_inlier_share * inliers(&to_previous) as f32).ceil() as usize);
        // The keyframe's homography to this frame where its pair held: points anchored in
        // the keyframe are carried by it.
        let held_keyframe = match (&self.keyframe, estimate(&to_keyframe)) {
            (Some(key), Some(hk)) if inliers(&to_keyframe) >= needed => Some((key.t_us, hk)),
            _ => None,
        };
        // Given points are placed from older frames as well, while the tracker keeps up:
        // each matched where the previous frame's pair (else the motion) puts it.
        let from_previous = estimate(&to_previous).or(predicted_from_previous);
        let given_routes = match pace == Pace::OnTime && self.tracks.iter().any(|t| t.point.given.is_some()) {
            true => {
                let tracker = &*self;
                let (routes, pairs) = tracker.recent.carry(from_previous, |from, prediction| {
                    let pair = tracker.pair(from, current, prediction);
                    let min_inliers = tracker.params.min_keyframe_inliers;
                    pair.homography.ok().filter(|h| h.inlier_count >= min_inliers).map(|h| h.homography)
                });
                self.stats.given_route_pairs += pairs as u64;
                routes
            }
            false => GivenRoutes::new(),
        };
        let live = std::mem::take(&mut self.tracks);
        if let (Some(prev), Some(pair)) = (&self.previous, &to_previous) {
            // Far behind, track points are not refined either. Without a homography the
            // motion so far carries the points a few frames, unrefined; with no motion
            // known either (the first pair), nothing says where they went: they end, and
            // only given points stay where they were, to be carried on from there.
            let refine = self.params.pair.refine.as_ref().filter(|_| pace != Pace::FarBehind);
            let (h, refine, live) = match (&pair.homography, predicted_from_previous) {
                (Ok(estimate), _) => (estimate.homography, refine, live),
                (Err(_), Some(predicted)) => (predicted, None, live),
                (Err(_), None) => {
                    let (given, ended): (Vec<_>, Vec<_>) = live.into_iter().partition(|t| t.point.given.is_some());
                    self.stats.ended.lost += ended.len() as u64;
                    (Homography::IDENTITY, None, given)
                }
            };
            let by = Carriers {
                previous: &h,
                measured: pair.homography.is_ok(),
                keyframe: held_keyframe.as_ref().map(|(t, hk)| (*t, hk)),
                given_routes: &given_routes,
            };
            self.tracks = follow(live, &prev.features, &features, &by, refine, &mut track_ids, &mut self.stats.ended);
        } else {
            self.stats.ended.lost += live.len() as u64;
        }
        let born = births(&features, &mut track_ids, &mut self.next_id);
        self.stats.tracks_started += born.len() as u64;
        self.tracks.extend(born);
        keep_within_capacity(&mut self.tracks, &mut self.stats.ended);
        // A deferred keyframe pair keeps the keyframe; its motion to this frame is the
        // previous one's carried on by this frame's pair.
        let deferred =
            pace != Pace::OnTime && self.previous.is_some() && self.keyframe.is_some() && to_keyframe.is_none();
        let keyframe_is_previous =
            self.keyframe.as_ref().zip(self.previous.as_ref()).is_some_and(|(k, p)| k.t_us == p.t_us);
        if pace == Pace::FarBehind && self.previous.is_some() && !keyframe_is_previous {
            self.stats.refinements_skipped += 1;
        }
        let keyframe_ok = deferred || (to_keyframe.is_some() && inliers(&to_keyframe) >= needed);
        let frame = TrackedFrame { t_us, features, track_ids: track_ids.clone() };
        let new_keyframe = !keyframe_ok;
        let keyframe_t_us = if new_keyframe { t_us } else { self.keyframe.as_ref().map_or(t_us, |k| k.t_us) };
        if new_keyframe {
            self.keyframe = Some(frame.clone());
            self.stats.keyframes += 1;
        }
        // A new keyframe is this frame, the previous one of the next: matched once then.
        self.keyframe_to_previous = match (new_keyframe, deferred) {
            (true, _) => None,
            (false, true) => {
                self.stats.keyframe_pairs_deferred += 1;
                estimate(&to_previous).zip(self.keyframe_to_previous).map(|(h, k)| h.compose(&k))
            }
            (false, false) => estimate(&to_keyframe),
        };
        // Tracks placed in this frame anchor in the keyframe (this frame, when it is new).
        if let Some((key_t_us, to_keyframe)) = self.newest_to_keyframe(t_us) {
            anchor(&mut self.tracks, key_t_us, to_keyframe.as_ref());
        }
        let mut given = self.tracks.iter().filter(|t| t.point.given.is_some()).peekable();
        match given.peek() {
            Some(_) => {
                let at = given.map(|t| (t.point.track_id, [t.point.x, t.point.y]));
                self.recent.push(t_us, &frame.features, from_previous, at)
            }
            None => self.recent.clear(),
        }
        self.previous = Some(frame);
        let tracks = self.tracks.iter().map(|t| t.point).collect();
        TrackUpdate { t_us, track_ids, tracks, to_previous, to_keyframe, keyframe_t_us, new_keyframe }
    }
}

/// Pairs `first` with `last` as the daemon pairs two published frames with `steps`
/// (time and features, oldest first) between them: a new tracker follows the steps, then
/// takes `last`. What `eventpoint match` runs; no motion from before `first` guides it.
pub fn pair_through_steps(
    params: TrackerParams,
    first: (i64, Features),
    steps: Vec<(i64, Features)>,
    last: (i64, Features),
) -> PairResult {
    let mut tracker = Tracker::new(params);
    tracker.update(first.0, first.1, Pace::OnTime);
    for (t_us, features) in steps {
        tracker.step(t_us, features);
    }
    tracker.update(last.0, last.1, Pace::OnTime).to_previous.expect("a second frame has one before it")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Keypoint;
    use crate::features::matching::{Descriptors, FloatDescriptors};
    use ndarray::Array2;

    /// Features of 30 points with distinct descriptors, moved by `(dx, dy)`, of which
    /// the first `drop` are missing.
    fn frame(dx: f32, dy: f32, drop: usize) -> Features {
        let pts: Vec<(f32, f32)> =
            (0..30).map(|i| ((i * 37 % 200) as f32 + 10.0, (i * 53 % 150) as f32 + 10.0)).collect();
        let keep: Vec<usize> = (drop..30).collect();
        let keypoints = keep.iter().map(|&i| Keypoint { x: pts[i].0 + dx, y: pts[i].1 + dy, score: 1.0 }).collect();
        let mut d = Array2::<f32>::zeros((keep.len(), 32));
        for (r, &i) in keep.iter().enumerate() {
            d[[r, i]] = 1.0;
        }
        Features { keypoints, descriptors: Descriptors::Float(FloatDescriptors::new(d)), patches: None }
    }

    #[test]
    fn ids_follow_keypoints_and_keyframes_change_when_support_is_lost() {
        let mut t = Tracker::new(TrackerParams::default());
        let first = t.update(0, frame(0.0, 0.0, 0), Pace::OnTime);
        assert!(first.new_keyframe && first.to_previous.is_none());
        let second = t.update(10_000, frame(3.0, 1.0, 5), Pace::OnTime);
        // The 25 remaining points keep the ids they had (ids 5..30).
        assert_eq!(second.track_ids, (5..30).collect::<Vec<u64>>());
        assert!(!second.new_keyframe, "25 inliers to the keyframe");
        let h = second.to_previous.unwrap().homography.unwrap();
        assert!((h.homography.0[0][2] - 3.0).abs() < 1e-6);
        // Most points gone: the keyframe is replaced.
        let third = t.update(20_000, frame(6.0, 2.0, 20), Pace::OnTime);
        assert!(third.new_keyframe);
        assert_eq!(third.keyframe_t_us, 20_000);
        assert_eq!(t.stats(), TrackerStats { frames: 3, tracks_started: 30, keyframes: 2, ..TrackerStats::default() });
    }

    #[test]
    fn a_pair_without_a_homography_hands_no_ids_on() {
        // Two frames whose points match one to one but move every which way: the
        // descriptors pair them, no homography holds them, and every keypoint of the
        // second starts a track; with no motion known either, the first frame's end.
        let mut t = Tracker::new(TrackerParams::default());
        t.update(0, frame(0.0, 0.0, 0), Pace::OnTime);
        let mut scattered = frame(0.0, 0.0, 0);
        let mut rng = crate::rng::Rng::new(5);
        for k in &mut scattered.keypoints {
            (k.x, k.y) = (rng.range(10.0, 210.0) as f32, rng.range(10.0, 160.0) as f32);
        }
        let second = t.update(10_000, scattered, Pace::OnTime);
        let pair = second.to_previous.as_ref().unwrap();
        assert!(pair.matches.len() >= 25 && pair.homography.is_err(), "{} matches", pair.matches.len());
        assert_eq!(second.track_ids, (30..60).collect::<Vec<u64>>(), "new tracks only");
        assert!(second.tracks.iter().all(|p| p.track_id >= 30));
        assert_eq!(t.stats().ended.lost, 30);
    }

    #[test]
    fn behind_the_keyframe_pair_is_deferred_and_the_keyframe_kept() {
        let mut t = Tracker::new(TrackerParams::default());
        t.update(0, frame(0.0, 0.0, 0), Pace::OnTime);
        t.update(10_000, frame(2.0, 1.0, 0), Pace::OnTime);
        let behind = t.update(20_000, frame(4.0, 2.0, 0), Pace::Behind);
        assert!(behind.to_previous.is_some() && behind.to_keyframe.is_none(), "only the previous frame is matched");
        assert!(!behind.new_keyframe && behind.keyframe_t_us == 0, "the keyframe stays");
        assert_eq!(behind.track_ids, (0..30).collect::<Vec<u64>>());
        // On time again: matched to the keyframe, 6 px and 3 px from it.
        let next = t.update(30_000, frame(6.0, 3.0, 0), Pace::OnTime);
        let h = next.to_keyframe.unwrap().homography.unwrap().homography;
        let (x, y) = h.apply(0.0, 0.0).unwrap();
        assert!((x - 6.0).abs() < 1e-6 && (y - 3.0).abs() < 1e-6, "({x}, {y})");
        assert_eq!(t.stats().keyframe_pairs_deferred, 1);
        // Behind, but the previous-frame pair fails (its points are gone): the keyframe is
        // matched after all.
        let lost = t.update(40_000, frame(8.0, 4.0, 25), Pace::Behind);
        assert!(lost.to_keyframe.is_some());
        assert_eq!(t.stats().keyframe_pairs_deferred, 1);
    }

    #[test]
    fn a_motion_carries_over_several_of_its_spans() {
        let motion = Motion { homography: Homography::translation(3.0, -1.0), span_us: 50_000 };
        let (x, y) = motion.over(100_000).apply(0.0, 0.0).unwrap();
        assert!((x - 6.0).abs() < 1e-9 && (y + 2.0).abs() < 1e-9, "two spans: ({x}, {y})");
        let (x, _) = motion.over(20_000).apply(0.0, 0.0).unwrap();
        assert!((x - 3.0).abs() < 1e-9, "at least one span");
        let (x, _) = motion.over(10_000_000).apply(0.0, 0.0).unwrap();
        assert!((x - 3.0 * MAX_MOTION_SPANS as f64).abs() < 1e-9, "at most {MAX_MOTION_SPANS}");
        let turn = Motion { homography: Homography::rotation_scale(0.1, 1.02), span_us: 25_000 };
        let twice = turn.over(50_000);
        let expected = Homography::rotation_scale(0.2, 1.02 * 1.02);
        let (p, q) = (twice.apply(100.0, 50.0).unwrap(), expected.apply(100.0, 50.0).unwrap());
        assert!((p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9, "rotation and zoom compose: {p:?} {q:?}");
    }

    #[test]
    fn steps_chain_into_the_published_pair_and_leave_track_ids_alone() {
        let mut t = Tracker::new(TrackerParams::default());
        t.step(0, frame(0.0, 0.0, 0));
        assert_eq!(t.stats().steps, 1, "a step before any published frame is passed over");
        t.update(10_000, frame(0.0, 0.0, 0), Pace::OnTime);
        // 4 px a step, then a step whose points are gone (lost: the chain keeps the first).
        t.step(60_000, frame(4.0, 2.0, 0));
        t.step(85_000, frame(6.0, 3.0, 25));
        let published = t.update(110_000, frame(8.0, 4.0, 0), Pace::OnTime);
        assert_eq!(published.track_ids, (0..30).collect::<Vec<u64>>(), "ids from the published frame before");
        let h = published.to_previous.unwrap().homography.unwrap().homography;
        let (x, y) = h.apply(0.0, 0.0).unwrap();
        assert!((x - 8.0).abs() < 1e-6 && (y - 4.0).abs() < 1e-6, "the whole gap: ({x}, {y})");
        // The motion from here on is the last step's (4 px, 2 px over 50 ms).
        let m = t.motion.unwrap();
        assert_eq!(m.span_us, 50_000);
        let (x, y) = m.homography.apply(0.0, 0.0).unwrap();
        assert!((x - 4.0).abs() < 1e-6 && (y - 2.0).abs() < 1e-6, "({x}, {y})");
        assert!(t.latest_step.is_none(), "steps start again from the published frame");
        let s = t.stats();
        assert_eq!((s.frames, s.steps, s.steps_lost, s.tracks_started), (2, 3, 1, 30));
    }
}
