//! Given points placed by several earlier frames at once. While a user's points are
//! followed ([`super::carry::GivenPoints`]), the tracker keeps its last few frames and
//! carries each given point into a new frame from each of them — the previous frame, the
//! keyframe, and the frames [`ROUTE_OFFSETS`] before — every one by its own pair with
//! the new frame; the point goes where the median of those positions puts it.
//!
//! Why: now and then a pair's homography is off by a few pixels over the whole frame,
//! though its matches agree with it — across a motion's turning point, where a window
//! holds few events and its edges fire the other way round, both the previous-frame and
//! the keyframe pair are off alike — and a point carried by one pair keeps that error for
//! good: whole sequences of given points ended 2–3 px off that way. The pairs to older
//! frames span the turn from frames with plenty of structure; one pair's error is
//! outvoted instead of inherited. On the 48 scenes of `eval tracks` this took the given
//! points within 3 px at the end from 89.5 to 96.3 % at 480×360 and from 91.8 to 98.6 %
//! at 640×480 (docs/evaluation.md), for up to three pairs more a frame (about 3.4 ms each
//! at 480×360), matched on threads of their own.

use std::collections::{HashMap, VecDeque};

use crate::features::pair::Features;
use crate::geometry::Homography;

/// How many frames before a new one, besides the previous frame (1) and the keyframe,
/// given points are carried from. Spread out rather than consecutive: neighbouring frames
/// share a turning point's error; 8 frames (400 ms at 20 frames/s) is about as far as a
/// pair still holds at 700 px/s.
pub const ROUTE_OFFSETS: [usize; 3] = [2, 4, 8];

/// Frames kept: the oldest route's.
const KEPT_FRAMES: usize = ROUTE_OFFSETS[ROUTE_OFFSETS.len() - 1];

/// A frame given points are carried from.
#[derive(Clone, Debug)]
struct RecentFrame {
    t_us: i64,
    features: Features,
    /// Homography from this frame's pixels to the newest kept frame's, along the chain of
    /// previous-frame pairs (`None` where a pair on the way failed): where a pair to a
    /// later frame is matched.
    to_newest: Option<Homography>,
    /// The given points' positions in this frame, by track id.
    given: HashMap<u64, [f32; 2]>,
}

/// The newest frames (newest last), kept while any given point is followed.
#[derive(Clone, Debug, Default)]
pub(super) struct RecentFrames {
    frames: VecDeque<RecentFrame>,
}

/// Per given track, its positions in a new frame carried from the frames at
/// [`ROUTE_OFFSETS`] (those whose pair held and that saw the point).
pub(super) type GivenRoutes = HashMap<u64, Vec<[f32; 2]>>;

impl RecentFrames {
    /// Adds the newest frame, of time `t_us`, with `to_previous` (the previous kept
    /// frame's pixels → these) and the given points' positions in it.
    pub(super) fn push(
        &mut self,
        t_us: i64,
        features: &Features,
        to_previous: Option<Homography>,
        given: impl Iterator<Item = (u64, [f32; 2])>,
    ) {
        for frame in &mut self.frames {
            frame.to_newest = frame.to_newest.zip(to_previous).map(|(older, h)| h.compose(&older));
        }
        let to_newest = Some(Homography::IDENTITY);
        self.frames.push_back(RecentFrame { t_us, features: features.clone(), to_newest, given: given.collect() });
        if self.frames.len() > KEPT_FRAMES {
            self.frames.pop_front();
        }
    }

    /// Forgets every frame (no given point is followed any more).
    pub(super) fn clear(&mut self) {
        self.frames.clear();
    }

    /// Adds given points started in the newest frame, of time `t_us` (kept anew when the
    /// newest kept frame is another): `features` and their positions.
    pub(super) fn add_given(&mut self, t_us: i64, features: &Features, given: impl Iterator<Item = (u64, [f32; 2])>) {
        match self.frames.back_mut() {
            Some(newest) if newest.t_us == t_us => newest.given.extend(given),
            _ => {
                self.clear();
                self.push(t_us, features, None, given);
            }
        }
    }

    /// Carries the given points into a new frame from each frame at [`ROUTE_OFFSETS`]
    /// before it (the newest kept frame is 1 before): `pair` matches a kept frame's
    /// features to the new frame where the prediction says, returning the homography if
    /// the pair held; `predicted_from_newest` is where the newest kept frame's pixels
    /// should be now. The pairs run on threads of their own. Returns the positions and
    /// how many pairs were matched.
    pub(super) fn carry<F>(&self, predicted_from_newest: Option<Homography>, pair: F) -> (GivenRoutes, usize)
    where
        F: Fn(&Features, Option<Homography>) -> Option<Homography> + Sync,
    {
        let routes: Vec<&RecentFrame> =
            ROUTE_OFFSETS.iter().filter_map(|&o| self.frames.len().checked_sub(o).map(|i| &self.frames[i])).collect();
        let pair = &pair;
        let held: Vec<Option<Homography>> = std::thread::scope(|scope| {
            let running: Vec<_> = routes
                .iter()
                .map(|frame| {
                    let prediction = predicted_from_newest.zip(frame.to_newest).map(|(p, older)| p.compose(&older));
                    scope.spawn(move || pair(&frame.features, prediction))
                })
                .collect();
            running.into_iter().map(|r| r.join().expect("given-point route thread")).collect()
        });
        let mut carried = GivenRoutes::new();
        for (frame, h) in routes.iter().zip(&held) {
            let Some(h) = h else { continue };
            for (&id, p) in &frame.given {
                if let Some((x, y)) = h.apply(p[0] as f64, p[1] as f64) {
                    carried.entry(id).or_default().push([x as f32, y as f32]);
                }
            }
        }
        (carried, routes.len())
    }
}

/// The median of `positions` along each axis (of the middle two where their count is
/// even); `None` for none.
pub(super) fn median(positions: &[[f32; 2]]) -> Option<[f32; 2]> {
    let axis = |a: usize| {
        let mut v: Vec<f32> = positions.iter().map(|p| p[a]).collect();
        v.sort_unstable_by(f32::total_cmp);
        let n = v.len();
        match n % 2 {
            1 => v[n / 2],
            _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    };
    (!positions.is_empty()).then(|| [axis(0), axis(1)])
}

#[cfg(test)]
mod tests {
    use ndarray::Array2;

    use super::*;
    use crate::features::matching::Descriptors;
    use crate::features::{FloatDescriptors, Keypoint};

    fn empty() -> Features {
        let descriptors = Descriptors::Float(FloatDescriptors::new(Array2::zeros((0, 32))));
        Features { keypoints: Vec::<Keypoint>::new(), descriptors, patches: None }
    }

    /// The median of an odd count is the middle value per axis, of an even count the mean
    /// of the middle two: one far-off position does not move it.
    #[test]
    fn the_median_outvotes_one_far_off_position() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[[1.0, 5.0], [2.0, 4.0], [30.0, -20.0]]), Some([2.0, 4.0]));
        assert_eq!(median(&[[1.0, 5.0], [2.0, 4.0], [3.0, 6.0], [30.0, -20.0]]), Some([2.5, 4.5]));
    }

    /// Each route starts from the frame at its offset, predicted along the chain of
    /// previous-frame pairs, and carries the points that frame saw; a route whose pair
    /// failed carries nothing; at most [`KEPT_FRAMES`] frames are kept.
    #[test]
    fn points_are_carried_from_the_frames_at_the_route_offsets() {
        let mut recent = RecentFrames::default();
        // Ten frames 1 px apart along x; frame i saw given track 7 at (10 + i, 20).
        for i in 0..10 {
            let to_previous = (i > 0).then(|| Homography::translation(1.0, 0.0));
            recent.push(i * 50_000, &empty(), to_previous, [(7, [10.0 + i as f32, 20.0])].into_iter());
        }
        assert_eq!(recent.frames.len(), KEPT_FRAMES);
        let predicted = Some(Homography::translation(1.0, 0.0));
        let asked = std::sync::Mutex::new(Vec::new());
        let (routes, pairs) = recent.carry(predicted, |_, prediction| {
            let shift = prediction?.apply(0.0, 0.0)?.0;
            asked.lock().unwrap().push(shift);
            // The pair from 8 frames back fails.
            (shift < 7.5).then(|| Homography::translation(shift, 0.0))
        });
        let mut shifts = asked.into_inner().unwrap();
        shifts.sort_by(f64::total_cmp);
        assert_eq!((pairs, shifts), (3, vec![2.0, 4.0, 8.0]), "predicted 2, 4 and 8 px: the chain's");
        // Frames 8 and 6 (2 and 4 before the new frame 10) put it at 20 px.
        assert_eq!(routes[&7], vec![[20.0, 20.0], [20.0, 20.0]]);
    }

    /// 30 keypoints with distinct descriptors, moved by `dx`.
    fn frame(dx: f32) -> Features {
        let keypoints = (0..30)
            .map(|i| Keypoint { x: (i * 37 % 200) as f32 + 10.0 + dx, y: (i * 53 % 150) as f32 + 10.0, score: 1.0 })
            .collect();
        let d = Array2::from_shape_fn((30, 32), |(r, c)| (r == c) as u8 as f32);
        Features { keypoints, descriptors: Descriptors::Float(FloatDescriptors::new(d)), patches: None }
    }

    /// The tracker places a given point from the frames 2, 4 and 8 before each new one as
    /// soon as it has them (pairs counted), and only while it keeps up: the point follows
    /// the motion exactly.
    #[test]
    fn the_tracker_places_given_points_from_older_frames_while_it_keeps_up() {
        use crate::stage::track::{Pace, Tracker, TrackerParams};
        let mut tracker = Tracker::new(TrackerParams::default());
        tracker.update(0, frame(0.0), Pace::OnTime);
        let given = tracker.follow_given(&[[100.0, 80.0]]);
        let id = given[0].track_id;
        let mut at = [0.0; 2];
        for k in 1..10 {
            let update = tracker.update(k * 50_000, frame(2.0 * k as f32), Pace::OnTime);
            let p = update.tracks.iter().find(|p| p.track_id == id).expect("followed");
            at = [p.x, p.y];
        }
        assert!((at[0] - 118.0).abs() < 1e-3 && (at[1] - 80.0).abs() < 1e-3, "{at:?}");
        // Frames 1..9 have 0, 1, 1, 2, 2, 2, 2, 3, 3 routes.
        assert_eq!(tracker.stats().given_route_pairs, 16);
        tracker.update(500_000, frame(20.0), Pace::Behind);
        assert_eq!(tracker.stats().given_route_pairs, 16, "none while behind");
    }
}
