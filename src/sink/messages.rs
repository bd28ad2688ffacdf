//! What subscribers receive: the typed messages every sink sends, one per key under
//! `eventpoint/<camera>/` (see `docs/consumer.md` for the key layout):
//!
//! | key | message | when |
//! |---|---|---|
//! | `features` | [`FeaturesMessage`] | every tracked frame |
//! | `matches` | [`MatchesMessage`] | every tracked frame |
//! | `homography` | [`HomographyMessage`] | every tracked frame |
//! | `stats` | [`StatsMessage`] | every `stats.period_s`, frames or not |
//!
//! Each is JSON (zenoh encoding `application/json`, its schema named as
//! `eventpoint.<Name>/<version>`), with a [`Header`]: a sequence number, the sensor time
//! of the frame and the wall time it was sent. Downstream Rust code deserializes these
//! types; other languages build against the JSON Schemas generated from them
//! ([`schemas`], shipped in `docs/schemas/`).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::stage::chain::{FrameMatch, FrameRef, FrameResult};

/// Version of every message's layout; a consumer checks it before reading the rest.
pub const MESSAGES_VERSION: u32 = 3;

/// What every message starts with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Header {
    /// [`MESSAGES_VERSION`] of the sender.
    pub version: u32,
    /// The camera (`camera.name`).
    pub camera: String,
    /// Frame messages: the frame's number in the daemon's output, one more per frame
    /// made, so a gap is frames dropped at overload. Stats: the heartbeat's number.
    pub seq: u64,
    /// When the message was made, nanoseconds since the Unix epoch (the sender's clock).
    pub wall_time_ns: u64,
    /// Frame messages whose events came from ROS 2 packets: the frame's time on the ROS
    /// clock, ns since the epoch (the packets' header stamps against their sensor times).
    pub ros_time_ns: Option<i64>,
}

impl Header {
    fn now(camera: &str, seq: u64, ros_time_ns: Option<i64>) -> Self {
        let wall_time_ns =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        Self { version: MESSAGES_VERSION, camera: camera.into(), seq, wall_time_ns, ros_time_ns }
    }
}

/// One keypoint of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeypointMessage {
    /// Column, pixels; pixel centres are at integers (the first pixel spans −0.5..0.5).
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Detector probability, 0..1.
    pub score: f32,
    /// Its track: the same id as the keypoint it matched in the previous frame; an id
    /// is never given to another track.
    pub track_id: u64,
    /// The `seq` of the track's first frame.
    pub born_seq: u64,
    /// The time (window end) of the track's first frame, sensor µs.
    pub born_t_us: i64,
    /// Frames since the track's first: 0 in it, one more in each frame after.
    pub age_frames: u64,
}

/// A live track's point in a frame: carried on from the previous frame by the homography
/// and refined on the frame's patches, so that it follows the point the track was born
/// on, whether or not a keypoint shows it in this frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrackPointMessage {
    /// The track.
    pub track_id: u64,
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// The `seq` of the track's first frame.
    pub born_seq: u64,
    /// The time (window end) of the track's first frame, sensor µs.
    pub born_t_us: i64,
    /// Frames since the track's first: 0 in it, one more in each frame after.
    pub age_frames: u64,
    /// The index in `keypoints` of the keypoint that shows it in this frame, −1 for none.
    pub keypoint: i32,
    /// Frames in a row without a keypoint of its own, this one included (0: it has one).
    pub missed_frames: u32,
    /// Whether the patches placed it in this frame (else it was born here, or the
    /// homography or its keypoint alone placed it).
    pub refined: bool,
    /// ZNCC of its patches in the previous frame and this one, −1..1 (0 when not refined).
    pub zncc: f32,
    /// For a point a user asked to follow (`[tracker] points`, `eventpoint track
    /// --points`), its index in that list; −1 for a track a keypoint started.
    #[serde(default = "no_given_point")]
    pub given: i32,
}

/// [`TrackPointMessage::given`] of a track a keypoint started.
fn no_given_point() -> i32 {
    -1
}

/// Descriptors of a frame's keypoints, row after row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DescriptorsMessage {
    /// Floats per keypoint (D).
    pub dim: usize,
    /// `keypoints × dim` floats, each row of unit length, in keypoint order.
    pub values: Vec<f32>,
}

/// `eventpoint/<camera>/features`: a frame's keypoints, strongest first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FeaturesMessage {
    /// Sequence number and wall time.
    pub header: Header,
    /// First microsecond of the frame's window, sensor time.
    pub t0_us: i64,
    /// First microsecond after it: the frame's time.
    pub t_us: i64,
    /// When the keypoints' and tracks' positions hold, sensor µs: the time by which 15 %
    /// of the window's events had come, where a Tencode frame shows its edges
    /// (docs/consumer.md). Homographies map one frame's positions at this time to
    /// another's.
    pub features_t_us: i64,
    /// Events in the window.
    pub events: u64,
    /// Whether the window was stretched past the configured `slicer.window_ms` because
    /// that held too few events to show the scene (`t_us − t0_us` is its length).
    #[serde(default)]
    pub window_stretched: bool,
    /// How far behind the sensor's clock the frame was published, ms: from when its
    /// newest events were made (a live source's receipt of their packet, a paced
    /// replay's due time) to its result handed to the sinks; `null` without real time
    /// (a replay as fast as it reads).
    #[serde(default)]
    pub lag_ms: Option<f64>,
    /// The keypoints.
    pub keypoints: Vec<KeypointMessage>,
    /// Every live track's point, oldest track first: the tracks to follow.
    #[serde(default)]
    pub tracks: Vec<TrackPointMessage>,
    /// The keypoints' descriptors, when `[zenoh] descriptors = true`.
    pub descriptors: Option<DescriptorsMessage>,
}

/// An earlier frame a frame was matched to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameRefMessage {
    /// Its sequence number.
    pub seq: u64,
    /// Its time (window end), sensor µs.
    pub t_us: i64,
}

impl From<FrameRef> for FrameRefMessage {
    fn from(f: FrameRef) -> Self {
        Self { seq: f.seq, t_us: f.t_us }
    }
}

/// One match: keypoint `i` of the earlier frame is keypoint `j` of this one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MatchMessage {
    /// Keypoint index in the earlier frame's `features`.
    pub i: u32,
    /// Keypoint index in this frame's `features`.
    pub j: u32,
    /// Where the match lies in this frame, pixels (refined when `tracker.refine`; the
    /// homography is fitted to these).
    pub x: f32,
    /// Where the match lies in this frame, pixels.
    pub y: f32,
    /// Kept by the homography's RANSAC.
    pub inlier: bool,
}

impl From<&FrameMatch> for MatchMessage {
    fn from(m: &FrameMatch) -> Self {
        Self { i: m.i, j: m.j, x: m.x, y: m.y, inlier: m.inlier }
    }
}

/// A frame's matches to one earlier frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MatchSet {
    /// The earlier frame.
    pub earlier: FrameRefMessage,
    /// The matches.
    pub matches: Vec<MatchMessage>,
}

/// `eventpoint/<camera>/matches`: a frame's matches to the previous frame and to the
/// keyframe (`null` where there was no such frame: the first after a start or a reset
/// of the event clock).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MatchesMessage {
    /// Sequence number and wall time.
    pub header: Header,
    /// The frame's time, sensor µs.
    pub t_us: i64,
    /// To the previous tracked frame.
    pub to_previous: Option<MatchSet>,
    /// To the keyframe (the same set as `to_previous` when that is the keyframe).
    pub to_keyframe: Option<MatchSet>,
}

/// A homography from an earlier frame's pixels to this frame's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HomographyEstimate {
    /// The earlier frame.
    pub earlier: FrameRefMessage,
    /// Row-major 3×3, mapping `[x, y, 1]` of the earlier frame to this one; `null` when
    /// too few matches agreed on one.
    pub h: Option<[[f64; 3]; 3]>,
    /// Matches it was fitted to.
    pub matches: u64,
    /// Of which inliers (0 without a homography).
    pub inliers: u64,
}

/// `eventpoint/<camera>/homography`: the frame's motion from the previous frame and from
/// the keyframe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HomographyMessage {
    /// Sequence number and wall time.
    pub header: Header,
    /// The frame's time, sensor µs.
    pub t_us: i64,
    /// From the previous tracked frame.
    pub to_previous: Option<HomographyEstimate>,
    /// From the keyframe.
    pub to_keyframe: Option<HomographyEstimate>,
}

/// `eventpoint/<camera>/stats`: the daemon's counters ([`crate::sink::stats::DaemonStats`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StatsMessage {
    /// The heartbeat's number and wall time.
    pub header: Header,
    /// Every counter and latency.
    pub stats: crate::sink::stats::DaemonStats,
}

/// `eventpoint/<camera>/health`: whether the daemon keeps up, at every heartbeat (the
/// same as `stats.health`, for subscribers that watch only that).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HealthMessage {
    /// The heartbeat's number and wall time.
    pub header: Header,
    /// `ok`, `degraded` or `overloaded` over the last heartbeat period, and why.
    pub health: crate::sink::health::Health,
}

impl HealthMessage {
    /// The health of the heartbeat `stats`, under its header.
    pub fn of(stats: &StatsMessage) -> Self {
        Self { header: stats.header.clone(), health: stats.stats.health.clone() }
    }
}

/// The three messages of one frame.
pub struct FrameMessages {
    /// Keypoints.
    pub features: FeaturesMessage,
    /// Matches.
    pub matches: MatchesMessage,
    /// Homographies.
    pub homography: HomographyMessage,
}

impl FrameMessages {
    /// The messages of `result`, made now; descriptors go in when the result has them.
    pub fn of(camera: &str, result: &FrameResult) -> Self {
        let header = Header::now(camera, result.seq, result.ros_time_ns);
        let t_us = result.window.t1_us;
        let keypoints = result
            .keypoints
            .iter()
            .zip(&result.track_ids)
            .zip(&result.track_born)
            .map(|((k, &track_id), born)| KeypointMessage {
                x: k.x,
                y: k.y,
                score: k.score,
                track_id,
                born_seq: born.seq,
                born_t_us: born.t_us,
                age_frames: result.seq.saturating_sub(born.seq),
            })
            .collect();
        let tracks = result
            .tracks
            .iter()
            .zip(&result.tracks_born)
            .map(|(p, born)| TrackPointMessage {
                track_id: p.track_id,
                x: p.x,
                y: p.y,
                born_seq: born.seq,
                born_t_us: born.t_us,
                age_frames: result.seq.saturating_sub(born.seq),
                keypoint: p.keypoint.map_or(-1, |j| j as i32),
                missed_frames: p.missed_frames,
                refined: p.zncc.is_some(),
                zncc: p.zncc.unwrap_or(0.0),
                given: p.given.map_or(-1, |i| i as i32),
            })
            .collect();
        let descriptors = result
            .descriptors
            .as_ref()
            .map(|d| DescriptorsMessage { dim: d.ncols(), values: d.iter().copied().collect() });
        let set = |from: Option<FrameRef>, matches: &[FrameMatch]| {
            from.map(|from| MatchSet {
                earlier: from.into(),
                matches: matches.iter().map(MatchMessage::from).collect(),
            })
        };
        let estimate = |from: Option<FrameRef>, h: Option<[[f64; 3]; 3]>, matches: &[FrameMatch]| {
            from.map(|from| HomographyEstimate {
                earlier: from.into(),
                h,
                matches: matches.len() as u64,
                inliers: if h.is_some() { matches.iter().filter(|m| m.inlier).count() as u64 } else { 0 },
            })
        };
        Self {
            features: FeaturesMessage {
                header: header.clone(),
                t0_us: result.window.t0_us,
                t_us,
                features_t_us: result.features_t_us,
                events: result.events as u64,
                window_stretched: result.window_stretched,
                lag_ms: result.lag_ms,
                keypoints,
                tracks,
                descriptors,
            },
            matches: MatchesMessage {
                header: header.clone(),
                t_us,
                to_previous: set(result.previous, &result.matches_to_previous),
                to_keyframe: set(result.keyframe, &result.matches_to_keyframe),
            },
            homography: HomographyMessage {
                header,
                t_us,
                to_previous: estimate(result.previous, result.homography_to_previous, &result.matches_to_previous),
                to_keyframe: estimate(result.keyframe, result.homography_to_keyframe, &result.matches_to_keyframe),
            },
        }
    }
}

impl StatsMessage {
    /// The heartbeat `seq` of `stats`, made now.
    pub fn of(camera: &str, seq: u64, stats: &crate::sink::stats::DaemonStats) -> Self {
        Self { header: Header::now(camera, seq, None), stats: stats.clone() }
    }
}

/// The JSON Schema of every message, by the key it is sent on (`features`, `matches`,
/// `homography`, `stats`): what `eventpoint schema` writes and `docs/schemas/` ships.
pub fn schemas() -> Vec<(&'static str, serde_json::Value)> {
    let schema = |s: schemars::Schema| serde_json::to_value(s).expect("schemas are JSON");
    vec![
        ("features", schema(schemars::schema_for!(FeaturesMessage))),
        ("matches", schema(schemars::schema_for!(MatchesMessage))),
        ("homography", schema(schemars::schema_for!(HomographyMessage))),
        ("stats", schema(schemars::schema_for!(StatsMessage))),
        ("health", schema(schemars::schema_for!(HealthMessage))),
    ]
}

/// The name of the message sent on `key`, e.g. `eventpoint.Features` (its MCAP schema name).
pub fn schema_name(key: &str) -> String {
    let name = match key {
        "features" => "Features",
        "matches" => "Matches",
        "homography" => "Homography",
        "stats" => "Stats",
        "health" => "Health",
        other => other,
    };
    format!("eventpoint.{name}")
}

/// The schema of the message sent on `key` in its zenoh encoding, with the version,
/// e.g. `eventpoint.Features/2`.
pub fn encoding_schema(key: &str) -> String {
    format!("{}/{MESSAGES_VERSION}", schema_name(key))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage::carry::TrackPoint;

    /// The shipped schemas are what the types generate: run `eventpoint schema` after
    /// changing a message.
    #[test]
    fn the_shipped_schemas_are_the_generated_ones() {
        let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/schemas");
        for (key, schema) in schemas() {
            let path = shipped.join(format!("{key}.json"));
            let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let on_disk: serde_json::Value = serde_json::from_str(&text).unwrap();
            assert_eq!(on_disk, schema, "{} is stale: run `eventpoint schema`", path.display());
        }
    }

    #[test]
    fn frame_messages_round_trip_through_json() {
        use crate::encode::Window;
        use crate::features::Keypoint;
        let result = FrameResult {
            seq: 7,
            window: Window { t0_us: 40_000, t1_us: 50_000 },
            features_t_us: 42_500,
            window_stretched: false,
            lag_ms: Some(31.5),
            ros_time_ns: None,
            events: 1234,
            keypoints: vec![Keypoint { x: 1.5, y: 2.0, score: 0.9 }, Keypoint { x: 10.0, y: 20.0, score: 0.4 }],
            track_ids: vec![3, 11],
            track_born: vec![FrameRef { seq: 7, t_us: 50_000 }, FrameRef { seq: 4, t_us: 20_000 }],
            tracks: vec![
                TrackPoint {
                    track_id: 2,
                    x: 30.0,
                    y: 4.5,
                    zncc: Some(0.7),
                    keypoint: None,
                    missed_frames: 2,
                    given: Some(0),
                },
                TrackPoint {
                    track_id: 11,
                    x: 10.2,
                    y: 19.9,
                    zncc: Some(0.8),
                    keypoint: Some(1),
                    missed_frames: 0,
                    given: None,
                },
            ],
            tracks_born: vec![FrameRef { seq: 1, t_us: -10_000 }, FrameRef { seq: 4, t_us: 20_000 }],
            descriptors: Some(ndarray::Array2::from_shape_vec((2, 2), vec![1.0, 0.0, 0.0, 1.0]).unwrap()),
            previous: Some(FrameRef { seq: 6, t_us: 0 }),
            keyframe: Some(FrameRef { seq: 2, t_us: -200_000 }),
            homography_to_previous: Some([[1.0, 0.0, 2.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            inliers_to_previous: 1,
            homography_to_keyframe: None,
            keyframe_t_us: -200_000,
            matches_to_previous: vec![FrameMatch { i: 0, j: 1, x: 10.0, y: 20.0, inlier: true }],
            matches_to_keyframe: vec![FrameMatch { i: 4, j: 0, x: 1.5, y: 2.0, inlier: false }],
        };
        let m = FrameMessages::of("cam0", &result);
        assert_eq!(m.features.header.seq, 7);
        assert_eq!(m.features.keypoints[1].track_id, 11);
        let k = m.features.keypoints[1];
        assert_eq!((k.born_seq, k.born_t_us, k.age_frames), (4, 20_000, 3));
        assert_eq!(m.features.keypoints[0].age_frames, 0, "a track born in this frame");
        let [carried, shown] = [m.features.tracks[0], m.features.tracks[1]];
        assert_eq!((carried.track_id, carried.born_seq, carried.age_frames, carried.keypoint), (2, 1, 6, -1));
        assert_eq!((shown.track_id, shown.age_frames, shown.keypoint, shown.missed_frames), (11, 3, 1, 0));
        assert_eq!((carried.given, shown.given), (0, -1));
        assert_eq!(m.features.descriptors.as_ref().unwrap().values, vec![1.0, 0.0, 0.0, 1.0]);
        assert_eq!(m.matches.to_keyframe.as_ref().unwrap().earlier.seq, 2);
        let h = m.homography.to_previous.as_ref().unwrap();
        assert_eq!((h.matches, h.inliers, h.earlier.seq), (1, 1, 6));
        assert_eq!(m.homography.to_keyframe.as_ref().unwrap().h, None);
        let back: FeaturesMessage = serde_json::from_slice(&serde_json::to_vec(&m.features).unwrap()).unwrap();
        assert_eq!(back, m.features);
        let back: MatchesMessage = serde_json::from_slice(&serde_json::to_vec(&m.matches).unwrap()).unwrap();
        assert_eq!(back, m.matches);
        let back: HomographyMessage = serde_json::from_slice(&serde_json::to_vec(&m.homography).unwrap()).unwrap();
        assert_eq!(back, m.homography);
    }
}
