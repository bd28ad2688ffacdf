//! Tracks carried frame to frame. Every live track has a point of its own, which the
//! frame's homography carries on from the previous frame and the patch refinement moves
//! to where the two Tencode frames correlate best: the track follows the physical point
//! it was born on, not the detections near it. A keypoint takes a track when it matched
//! the track's keypoint of the previous frame, or lies where the track's point went and
//! looks like it; the others start tracks. A track goes on, with or without a keypoint,
//! while the frames agree on its point, and ends with a reason ([`TrackEnds`]): its point
//! left the view, the frames stopped agreeing on it (lost), or an older track holds the
//! same point (replaced).
//!
//! Why: a detector finds the same corner again only in some frames and only to within a
//! few pixels — the events a structure fires depend on how it moves, and a frame is a
//! sparse sample of them — so a track made of detections jitters and breaks off after
//! two or three frames. The homography says where the point went, the patches that it is
//! still there, and where exactly.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::given::{GivenRoutes, median};
use crate::features::RefineParams;
use crate::features::matching::Descriptors;
use crate::features::pair::{Features, refine_carried};
use crate::geometry::Homography;

/// A keypoint without a track takes the track whose point was carried this close to it,
/// pixels ...
const LINK_PX: f32 = 4.0;

/// ... when their descriptors are at least this similar (cosine), or when it lies within
/// [`SAME_POINT_PX`] of the refined point (the patches already say it is the same).
const LINK_MIN_SIMILARITY: f32 = 0.5;

/// Two tracks whose points lie this close are on the same point, pixels: the younger ends
/// (replaced), and a keypoint this close to a refined point takes its track.
const SAME_POINT_PX: f32 = 1.5;

/// Without refinement (no patches, or the tracker far behind) a track without a keypoint
/// is carried by the homographies alone for at most this many frames in a row.
pub const MAX_MISSED_FRAMES: u32 = 4;

/// A track's point is confirmed where the patches around it in the previous frame and
/// this one correlate at least this well (ZNCC at the refined position) ...
pub const MIN_CARRY_ZNCC: f32 = 0.15;

/// ... and a track without a keypoint goes on unconfirmed for at most this many frames in
/// a row: a Tencode frame's look of a structure flips when its motion turns (the edges'
/// polarity and time order reverse), for a frame or two, while the homography still
/// carries its point.
pub const MAX_UNCONFIRMED_FRAMES: u32 = 4;

/// The patch refinement's search radius for a track's point ([`RefineParams`]): none
/// beyond the sub-pixel step, which reaches about ±2 px in the frame from where the
/// homography carried it. The homography is that good wherever the pair holds; the
/// matches' ±6 px finds neighbouring structures on repetitive textures instead (it
/// halved the expected feature age's gain).
const TRACK_SEARCH_RADIUS: usize = 0;

/// Refinement without an answer this close to the border means the point is leaving the
/// view, pixels (the smallest patch and search no longer fit).
const BORDER_PX: f32 = 8.0;

/// A live track's point in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TrackPoint {
    /// The track.
    pub track_id: u64,
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// ZNCC of its patches in the previous frame and this one (`None`: the track's first
    /// frame, or carried by the homography alone).
    pub zncc: Option<f32>,
    /// The frame's keypoint that shows it, if one does.
    pub keypoint: Option<u32>,
    /// Frames in a row without a keypoint of its own, this one included (0: it has one).
    pub missed_frames: u32,
    /// For a track a user asked for ([`GivenPoints`]), the index of its point there.
    pub given: Option<u32>,
}

/// Points a user asks the tracker to follow, from the first frame at or after
/// `start_us`: each becomes a track as a detection does, placed where it is given, never
/// replaced by another track, and lost as any track is.
#[derive(Clone, Debug, PartialEq)]
pub struct GivenPoints {
    /// The sensor time from which they are followed, µs.
    pub start_us: i64,
    /// Their positions in that frame, pixels.
    pub points: Vec<[f32; 2]>,
}

/// How tracks ended, counted by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct TrackEnds {
    /// Their point left the sensor.
    pub left_view: u64,
    /// The frames stopped agreeing on their point (its patches no longer correlate, no
    /// homography carried it, or it went without a keypoint too long unrefined).
    pub lost: u64,
    /// An older track holds the same point.
    pub replaced: u64,
    /// Carried without a keypoint when the frame had more tracks than it follows
    /// ([`MAX_TRACKS`]): the youngest of those end.
    #[serde(default)]
    pub over_capacity: u64,
}

/// Most tracks a frame follows, a bound on the tracker's time: refining a track's point
/// costs about 4 µs. At 480×360 with the daemon's 1 000 keypoints about 2 500 tracks
/// live; ending carried tracks sooner ends the long ones (1 500 halved the expected
/// feature age). Tracks a keypoint shows and given points always stay.
pub const MAX_TRACKS: usize = 4000;

/// Ends the youngest tracks without a keypoint (given points aside) while `tracks` holds
/// more than [`MAX_TRACKS`], counting them in `ends`.
pub(super) fn keep_within_capacity(tracks: &mut Vec<LiveTrack>, ends: &mut TrackEnds) {
    let excess = tracks.len().saturating_sub(MAX_TRACKS);
    if excess == 0 {
        return;
    }
    let mut carried: Vec<u64> = tracks
        .iter()
        .filter(|t| t.point.keypoint.is_none() && t.point.given.is_none())
        .map(|t| t.point.track_id)
        .collect();
    carried.sort_unstable_by(|a, b| b.cmp(a));
    let ending: std::collections::HashSet<u64> = carried.into_iter().take(excess).collect();
    tracks.retain(|t| !ending.contains(&t.point.track_id));
    ends.over_capacity += ending.len() as u64;
}

/// A live track as the tracker keeps it: its point in the newest frame and the
/// descriptor of its newest keypoint.
#[derive(Clone, Debug)]
pub(super) struct LiveTrack {
    pub(super) point: TrackPoint,
    descriptor: Vec<f32>,
    unconfirmed: u32,
    /// Its point in the keyframe's pixels, and the keyframe's time: carried from there by
    /// the keyframe's homography, which is measured directly, drift does not add up frame
    /// after frame. `None`: to be set from where the track is now ([`anchor`]).
    anchor: Option<(i64, [f32; 2])>,
}

impl LiveTrack {
    /// The track `track_id` of given point `index` at `at`: no descriptor to link a
    /// keypoint by (`dim` zeros), only its patches.
    pub(super) fn given(track_id: u64, index: u32, at: [f32; 2], dim: usize) -> Self {
        let point = TrackPoint {
            track_id,
            x: at[0],
            y: at[1],
            zncc: None,
            keypoint: None,
            missed_frames: 0,
            given: Some(index),
        };
        Self { point, descriptor: vec![0.0; dim], unconfirmed: 0, anchor: None }
    }
}

/// Tracks born at the keypoints of `features` whose `track_ids` are `u64::MAX`, numbered
/// from `next_id` on (which moves past them): the ids go into `track_ids`.
pub(super) fn births(features: &Features, track_ids: &mut [u64], next_id: &mut u64) -> Vec<LiveTrack> {
    let Descriptors::Float(d) = &features.descriptors else {
        return Vec::new();
    };
    let mut born = Vec::new();
    for (j, (k, id)) in features.keypoints.iter().zip(track_ids.iter_mut()).enumerate() {
        if *id == u64::MAX {
            *id = *next_id;
            *next_id += 1;
            let point = TrackPoint {
                track_id: *id,
                x: k.x,
                y: k.y,
                zncc: None,
                keypoint: Some(j as u32),
                missed_frames: 0,
                given: None,
            };
            born.push(LiveTrack { point, descriptor: d.values().row(j).to_vec(), unconfirmed: 0, anchor: None });
        }
    }
    born
}

/// What carries the live tracks' points on into a frame.
pub(super) struct Carriers<'a> {
    /// Previous frame → this one: the previous-frame pair's homography, or the motion
    /// predicted where the pair failed.
    pub previous: &'a Homography,
    /// Whether `previous` was measured (its pair held) rather than predicted.
    pub measured: bool,
    /// The keyframe's time and its homography to this frame, where that pair held.
    pub keyframe: Option<(i64, &'a Homography)>,
    /// Given points' positions carried from older frames ([`super::given`]).
    pub given_routes: &'a GivenRoutes,
}

/// Follows the `live` tracks (their points in `previous`'s pixels) into `current`, oldest
/// first: each point carried ([`Carriers`]) from the previous frame, or from its point in
/// the keyframe, and, with `refine`, moved to where the patches correlate best within
/// about 2 px ([`TRACK_SEARCH_RADIUS`]); a given point with routes from older frames goes
/// to the median of those. `track_ids` holds the tracks the matches gave this frame's
/// keypoints (`u64::MAX`: none). A track without a
/// matched keypoint takes the nearest keypoint without a track within [`LINK_PX`] whose
/// descriptor agrees (or within [`SAME_POINT_PX`] of its confirmed point). A track goes
/// on with a keypoint, or without one while the patches confirm it ([`MIN_CARRY_ZNCC`])
/// or have failed to for at most [`MAX_UNCONFIRMED_FRAMES`] in a row (unrefined: at most
/// [`MAX_MISSED_FRAMES`] without a keypoint); it ends on the same point as an older one.
/// Returns the tracks that go on, in `current`'s pixels; counts the ended in `ends`.
pub(super) fn follow(
    mut live: Vec<LiveTrack>,
    previous: &Features,
    current: &Features,
    by: &Carriers,
    refine: Option<&RefineParams>,
    track_ids: &mut [u64],
    ends: &mut TrackEnds,
) -> Vec<LiveTrack> {
    let h = by.previous;
    let Descriptors::Float(descriptors) = &current.descriptors else {
        ends.lost += live.len() as u64;
        return Vec::new();
    };
    // Given points first: no detected track replaces one.
    live.sort_by_key(|t| (t.point.given.is_none(), t.point.track_id));
    // Where each point should be, and whether a measured homography (not only the
    // predicted motion) put it there: from its keyframe point by the keyframe's homography
    // where it has one, else from its previous point by the previous frame's; a given
    // point with routes from older frames ([`super::given`]) at the median of those two
    // and the routes.
    let carry = |t: &LiveTrack| {
        let apply =
            |hh: &Homography, p: [f32; 2]| hh.apply(p[0] as f64, p[1] as f64).map(|(x, y)| [x as f32, y as f32]);
        let from_keyframe = t.anchor.zip(by.keyframe).filter(|((at_us, _), (key_us, _))| at_us == key_us);
        let by_keyframe = || from_keyframe.and_then(|((_, p), (_, hk))| apply(hk, p));
        let by_previous = || apply(h, [t.point.x, t.point.y]);
        match by.given_routes.get(&t.point.track_id).filter(|_| t.point.given.is_some()) {
            Some(routes) => {
                let all: Vec<[f32; 2]> = routes.iter().copied().chain(by_previous()).chain(by_keyframe()).collect();
                (median(&all), true)
            }
            None => match from_keyframe {
                Some(_) => (by_keyframe(), true),
                None => (by_previous(), by.measured),
            },
        }
    };
    let (carried, measured): (Vec<Option<[f32; 2]>>, Vec<bool>) = live.iter().map(carry).unzip();
    let points: Vec<([f32; 2], [f32; 2])> =
        live.iter().zip(&carried).map(|(t, c)| ([t.point.x, t.point.y], c.unwrap_or([t.point.x, t.point.y]))).collect();
    let refine = refine.map(|r| RefineParams { search_radius: TRACK_SEARCH_RADIUS, ..*r });
    let refined = refine.and_then(|r| refine_carried(previous, current, &r, h, &points));
    let size = current.patches.as_ref().map(|p| p.size());
    let in_view =
        |x: f32, y: f32| size.is_none_or(|(w, hh)| x >= -0.5 && y >= -0.5 && x < w as f32 - 0.5 && y < hh as f32 - 0.5);
    let by_border =
        |x: f32, y: f32| size.is_some_and(|(w, hh)| x.min(y).min(w as f32 - x).min(hh as f32 - y) < BORDER_PX);
    let matched: std::collections::HashMap<u64, usize> =
        track_ids.iter().enumerate().filter(|(_, id)| **id != u64::MAX).map(|(j, &id)| (id, j)).collect();
    let mut free = Grid::new(LINK_PX);
    for (j, k) in current.keypoints.iter().enumerate().filter(|&(j, _)| track_ids[j] == u64::MAX) {
        free.insert(k.x, k.y, j);
    }
    let mut kept: Vec<LiveTrack> = Vec::with_capacity(live.len());
    let mut taken = Grid::new(SAME_POINT_PX);
    for (n, mut track) in live.into_iter().enumerate() {
        let id = track.point.track_id;
        let answer = refined.as_ref().map(|r| r[n]);
        let carried = carried[n].map(|c| (c[0], c[1]));
        let confirmed = answer.flatten().filter(|r| r.zncc >= MIN_CARRY_ZNCC);
        // Where the patches confirm it, else where the homography carried it.
        let Some((x, y)) = confirmed.map(|r| (r.x, r.y)).or(carried) else {
            ends.lost += 1;
            continue;
        };
        let similar =
            |j: usize| descriptors.values().row(j).iter().zip(&track.descriptor).map(|(a, b)| a * b).sum::<f32>();
        let linked = || {
            let (d, j) = free.nearest(x, y, LINK_PX, |j| track_ids[j] == u64::MAX)?;
            (similar(j) >= LINK_MIN_SIMILARITY || (confirmed.is_some() && d <= SAME_POINT_PX)).then_some(j)
        };
        let (keypoint, (x, y)) = match matched.get(&id) {
            Some(&j) => (Some(j), (x, y)),
            // A keypoint that looks like it, where the patches did not confirm the point:
            // the point is where that keypoint is.
            None => match linked() {
                Some(j) if confirmed.is_none() => (Some(j), (current.keypoints[j].x, current.keypoints[j].y)),
                j => (j, (x, y)),
            },
        };
        // A given point is where the homography carried it (see the anchoring below).
        let (x, y) = match track.point.given {
            Some(_) => carried.unwrap_or((x, y)),
            None => (x, y),
        };
        if !in_view(x, y) {
            ends.left_view += 1;
            continue;
        }
        track.unconfirmed = if confirmed.is_some() { 0 } else { track.unconfirmed + 1 };
        // A given point goes on wherever a measured homography carries it, refined or not
        // (a flat patch, no structure there, gives the patches nothing to confirm); carried
        // by the predicted motion alone, as any track does.
        let goes_on = keypoint.is_some()
            || (track.point.given.is_some() && measured[n])
            || match answer {
                // A correlation too weak, or a flat patch (its structure fired no events
                // in the previous window).
                Some(_) => track.unconfirmed <= MAX_UNCONFIRMED_FRAMES,
                None => track.point.missed_frames < MAX_MISSED_FRAMES,
            };
        if !goes_on {
            match answer {
                Some(None) if by_border(x, y) => ends.left_view += 1,
                _ => ends.lost += 1,
            }
            continue;
        }
        let shown_by = |track: &mut LiveTrack, j: usize, track_ids: &mut [u64]| {
            track_ids[j] = track.point.track_id;
            track.point.keypoint = Some(j as u32);
            track.point.missed_frames = 0;
            // A given point stays where it was given, never snapped to a keypoint's look.
            if track.point.given.is_none() {
                track.descriptor.iter_mut().zip(descriptors.values().row(j)).for_each(|(d, v)| *d = *v);
            }
        };
        let older = taken.nearest(x, y, SAME_POINT_PX, |_| true).filter(|_| track.point.given.is_none());
        if let Some((_, older)) = older {
            // An older track holds this point: it ends this one, and takes its keypoint
            // where it has none of its own.
            if let Some(j) = keypoint {
                match kept[older].point.keypoint {
                    None => shown_by(&mut kept[older], j, track_ids),
                    Some(_) if track_ids[j] == id => track_ids[j] = u64::MAX,
                    Some(_) => {}
                }
            }
            ends.replaced += 1;
            continue;
        }
        taken.insert(x, y, kept.len());
        // A point the patches or a keypoint placed is anchored again where it is now. A
        // given point stays where the keyframe's homography carries it, the patches only
        // confirming it: moved by them, frame after frame, it drifts (of a grid of given
        // points, 72 % ended within 3 px moved by the patches, 84 % carried).
        if (confirmed.is_some() || keypoint.is_some()) && track.point.given.is_none() {
            track.anchor = None;
        }
        track.point = TrackPoint {
            x,
            y,
            zncc: answer.flatten().map(|r| r.zncc),
            keypoint: None,
            missed_frames: track.point.missed_frames + 1,
            ..track.point
        };
        if let Some(j) = keypoint {
            shown_by(&mut track, j, track_ids);
        }
        kept.push(track);
    }
    // A keypoint matched to a track that ended has none: it starts one.
    let alive: std::collections::HashSet<u64> = kept.iter().map(|t| t.point.track_id).collect();
    track_ids.iter_mut().filter(|id| !alive.contains(id)).for_each(|id| *id = u64::MAX);
    kept
}

/// Sets the keyframe point of every track in `tracks` without one (or with one of an
/// older keyframe): where `to_keyframe` (this frame → the keyframe of time
/// `keyframe_t_us`) carries its point; without it, the track is carried frame to frame.
pub(super) fn anchor(tracks: &mut [LiveTrack], keyframe_t_us: i64, to_keyframe: Option<&Homography>) {
    for t in tracks.iter_mut().filter(|t| t.anchor.is_none_or(|(at_us, _)| at_us != keyframe_t_us)) {
        t.anchor = to_keyframe
            .and_then(|h| h.apply(t.point.x as f64, t.point.y as f64))
            .map(|(x, y)| (keyframe_t_us, [x as f32, y as f32]));
    }
}

/// A point and its index.
type Indexed = (f32, f32, usize);

/// Points (with an index each) by square cell, for the nearest within a radius of at
/// most the cell.
struct Grid {
    cell_px: f32,
    cells: std::collections::HashMap<(i64, i64), Vec<Indexed>>,
}

impl Grid {
    fn new(cell_px: f32) -> Self {
        Self { cell_px, cells: std::collections::HashMap::new() }
    }

    fn cell(&self, x: f32, y: f32) -> (i64, i64) {
        ((x / self.cell_px).floor() as i64, (y / self.cell_px).floor() as i64)
    }

    fn insert(&mut self, x: f32, y: f32, index: usize) {
        self.cells.entry(self.cell(x, y)).or_default().push((x, y, index));
    }

    /// The nearest point to `(x, y)` within `radius_px` whose index `wanted` accepts: its
    /// distance and index.
    fn nearest(&self, x: f32, y: f32, radius_px: f32, wanted: impl Fn(usize) -> bool) -> Option<(f32, usize)> {
        let (cx, cy) = self.cell(x, y);
        let around = (cx - 1..=cx + 1).flat_map(|gx| (cy - 1..=cy + 1).map(move |gy| (gx, gy)));
        around
            .flat_map(|c| self.cells.get(&c).into_iter().flatten().copied())
            .filter(|&(_, _, i)| wanted(i))
            .map(|(px, py, i)| ((px - x).hypot(py - y), i))
            .filter(|&(d, _)| d <= radius_px)
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use ndarray::Array2;

    use super::*;
    use crate::encode::GrayFrame;
    use crate::features::{FloatDescriptors, Keypoint, PatchFrame};

    /// `points` as keypoints with descriptors `dims` (a unit vector along each), over
    /// `patches`.
    fn features(points: &[(f32, f32)], dims: &[usize], patches: Option<Arc<PatchFrame>>) -> Features {
        let keypoints = points.iter().map(|&(x, y)| Keypoint { x, y, score: 1.0 }).collect();
        let mut d = Array2::<f32>::zeros((points.len(), 32));
        dims.iter().enumerate().for_each(|(r, &i)| d[[r, i]] = 1.0);
        Features { keypoints, descriptors: Descriptors::Float(FloatDescriptors::new(d)), patches }
    }

    /// A textured 240×120 frame (smooth blobs) moved by `(dx, dy)`, flat around `flat_at`
    /// when given.
    fn texture(dx: f32, dy: f32, flat_at: Option<(f32, f32)>) -> Arc<PatchFrame> {
        let (w, h) = (240, 120);
        let blobs: Vec<(f32, f32, f32)> = (0..90)
            .map(|i| ((i * 97 % 320) as f32 - 40.0, (i * 61 % 200) as f32 - 40.0, 2.0 + (i % 5) as f32))
            .collect();
        let value = |px: usize, py: usize| {
            let (x, y) = (px as f32 - dx, py as f32 - dy);
            if flat_at.is_some_and(|(fx, fy)| (px as f32 - fx).abs() < 40.0 && (py as f32 - fy).abs() < 40.0) {
                return 0.0;
            }
            let v: f32 =
                blobs.iter().map(|&(bx, by, r)| (-((x - bx).powi(2) + (y - by).powi(2)) / (r * r)).exp()).sum();
            v.min(1.0)
        };
        let data = (0..w * h).map(|i| value(i % w, i / w)).collect();
        Arc::new(PatchFrame::from_gray(&GrayFrame { width: w, height: h, data }))
    }

    /// Carried by `h`, measured, without a keyframe or routes.
    fn carriers(h: &Homography) -> Carriers<'_> {
        static NO_ROUTES: std::sync::LazyLock<GivenRoutes> = std::sync::LazyLock::new(GivenRoutes::new);
        Carriers { previous: h, measured: true, keyframe: None, given_routes: &NO_ROUTES }
    }

    /// Live tracks at `points` of a previous frame, ids from `first_id` on.
    fn live(points: &[(f32, f32)], first_id: u64) -> Vec<LiveTrack> {
        let mut ids = vec![u64::MAX; points.len()];
        let mut next = first_id;
        births(&features(points, &(0..points.len()).map(|i| i % 32).collect::<Vec<_>>(), None), &mut ids, &mut next)
    }

    /// Without patches: a matched track goes on at its keypoint, an unmatched one takes a
    /// keypoint where the homography carries it when their descriptors agree, and the
    /// others are carried by the homography for [`MAX_MISSED_FRAMES`] frames, then lost.
    #[test]
    fn tracks_are_linked_by_the_homography_and_carried_a_few_frames_without_patches() {
        let shift = Homography::translation(5.0, -3.0);
        let points = [(20.0, 20.0), (60.0, 40.0), (100.0, 80.0), (30.0, 90.0)];
        let previous = features(&points, &[0, 1, 2, 3], None);
        // 0 was matched (track 100); 1 is where the motion says with its descriptor; 2 is
        // 10 px off; 3 has another descriptor.
        let current = features(&[(25.0, 17.0), (65.5, 37.0), (115.0, 77.0), (35.0, 87.0)], &[0, 1, 2, 9], None);
        let mut track_ids = vec![100, u64::MAX, u64::MAX, u64::MAX];
        let mut ends = TrackEnds::default();
        let mut tracks =
            follow(live(&points, 100), &previous, &current, &carriers(&shift), None, &mut track_ids, &mut ends);
        assert_eq!(track_ids, [100, 101, u64::MAX, u64::MAX]);
        let at = |t: &LiveTrack| (t.point.track_id, t.point.x, t.point.y, t.point.keypoint, t.point.missed_frames);
        let now: Vec<_> = tracks.iter().map(at).collect();
        assert_eq!(
            now,
            [
                (100, 25.0, 17.0, Some(0), 0),
                (101, 65.5, 37.0, Some(1), 0), // unrefined: at the keypoint that looks like it
                (102, 105.0, 77.0, None, 1),   // carried by the homography
                (103, 35.0, 87.0, None, 1),
            ]
        );
        // Frames without their points: carried, then lost after MAX_MISSED_FRAMES.
        let empty = features(&[], &[], None);
        for frame in 1..=MAX_MISSED_FRAMES + 1 {
            tracks = follow(tracks, &empty, &empty, &carriers(&shift), None, &mut [], &mut ends);
            // 102 and 103 have missed one frame more than 100 and 101.
            let alive: Vec<u64> = tracks.iter().map(|t| t.point.track_id).collect();
            let expected: &[u64] = match frame {
                f if f < MAX_MISSED_FRAMES => &[100, 101, 102, 103],
                f if f == MAX_MISSED_FRAMES => &[100, 101],
                _ => &[],
            };
            assert_eq!(alive, expected, "{frame} frames without them");
        }
        assert_eq!(ends, TrackEnds { lost: 4, ..TrackEnds::default() });
    }

    /// A given point without a keypoint goes on unrefined wherever a measured homography
    /// carries it (the previous frame's, or the keyframe's where the previous pair failed);
    /// carried by the predicted motion alone, it ends after [`MAX_MISSED_FRAMES`] as any
    /// track does.
    #[test]
    fn given_points_go_on_wherever_a_measured_homography_carries_them() {
        let shift = Homography::translation(2.0, 0.0);
        let empty = features(&[], &[], None);
        let mut ends = TrackEnds::default();
        let given = |anchor| {
            let mut t = LiveTrack::given(9, 0, [50.0, 40.0], 32);
            t.point.missed_frames = MAX_MISSED_FRAMES;
            t.anchor = anchor;
            vec![t]
        };
        let no_routes = GivenRoutes::new();
        let predicted = Carriers { previous: &shift, measured: false, keyframe: None, given_routes: &no_routes };
        let after = |by: &Carriers, anchor, ends: &mut TrackEnds| {
            follow(given(anchor), &empty, &empty, by, None, &mut [], ends)
        };
        assert_eq!(after(&carriers(&shift), None, &mut ends)[0].point.x, 52.0, "measured");
        let keyed = Homography::translation(5.0, 1.0);
        let by_keyframe = Carriers { keyframe: Some((7, &keyed)), ..predicted };
        let p = after(&by_keyframe, Some((7, [40.0, 30.0])), &mut ends)[0].point;
        assert_eq!((p.x, p.y), (45.0, 31.0), "from its keyframe point");
        assert!(after(&predicted, None, &mut ends).is_empty() && ends.lost == 1, "predicted only: lost");
    }

    /// Past [`MAX_TRACKS`], the youngest tracks without a keypoint end; tracks a keypoint
    /// shows and given points stay.
    #[test]
    fn the_youngest_carried_tracks_end_past_the_capacity() {
        let mut tracks = live(&vec![(10.0, 10.0); MAX_TRACKS + 3], 0);
        for t in &mut tracks {
            t.point.keypoint = None;
        }
        tracks[MAX_TRACKS + 2].point.keypoint = Some(0);
        tracks[MAX_TRACKS + 1].point.given = Some(0);
        let mut ends = TrackEnds::default();
        keep_within_capacity(&mut tracks, &mut ends);
        assert_eq!((tracks.len(), ends.over_capacity), (MAX_TRACKS, 3));
        let ids: Vec<u64> = tracks.iter().map(|t| t.point.track_id).collect();
        let mut expected: Vec<u64> = (0..MAX_TRACKS as u64 - 2).collect();
        expected.extend([MAX_TRACKS as u64 + 1, MAX_TRACKS as u64 + 2]);
        assert_eq!(ids, expected);
    }

    /// With patches: a point carried by a homography 2 px off lands on the truth; a point
    /// whose patch went flat goes on unconfirmed for [`MAX_UNCONFIRMED_FRAMES`] frames,
    /// then is lost; a point carried off the frame left the view; of two tracks on one
    /// point the older goes on.
    #[test]
    fn track_points_are_refined_on_the_patches_and_end_with_a_reason() {
        let rough = Homography::translation(6.9, 3.3);
        let refine = RefineParams::default();
        let points = [(40.0, 40.0), (150.0, 70.0), (235.0, 60.0), (40.5, 40.5)];
        let previous = features(&points, &[0, 1, 2, 3], Some(texture(0.0, 0.0, None)));
        // This frame: the texture moved by (6, 4), but flat where (150, 70) went.
        let current = features(&[], &[], Some(texture(6.0, 4.0, Some((156.0, 74.0)))));
        let mut ends = TrackEnds::default();
        let mut tracks =
            follow(live(&points, 7), &previous, &current, &carriers(&rough), Some(&refine), &mut [], &mut ends);
        assert_eq!(ends, TrackEnds { left_view: 1, lost: 0, replaced: 1, over_capacity: 0 });
        let ids: Vec<u64> = tracks.iter().map(|t| t.point.track_id).collect();
        assert_eq!(ids, [7, 8], "the older of two tracks on one point goes on");
        let p = tracks[0].point;
        // 1.1 px off as the homography carried it, within 0.5 px refined.
        assert!((p.x - 46.0).abs() < 0.5 && (p.y - 44.0).abs() < 0.5, "refined to the truth: {p:?}");
        assert!(p.zncc.unwrap() > 0.8 && p.missed_frames == 1, "{p:?}");
        assert_eq!((tracks[1].point.x, tracks[1].point.y), (156.9, 73.3), "unconfirmed: where the homography says");
        let still = Homography::IDENTITY;
        for frame in 2..=MAX_UNCONFIRMED_FRAMES + 1 {
            tracks = follow(tracks, &current, &current, &carriers(&still), Some(&refine), &mut [], &mut ends);
            let ids: Vec<u64> = tracks.iter().map(|t| t.point.track_id).collect();
            let expected: &[u64] = if frame <= MAX_UNCONFIRMED_FRAMES { &[7, 8] } else { &[7] };
            assert_eq!(ids, expected, "frame {frame}");
        }
        assert_eq!(ends.lost, 1);
    }
}
