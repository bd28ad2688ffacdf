//! The daemon's counters and latencies: every component writes its own part of one
//! [`StatsBoard`]; the heartbeat ([`StatsBoard::snapshot`] every `stats.period_s`, frames
//! or not) logs them and the zenoh sink publishes them, and the run ends with them as
//! its summary.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::formats::DecodeReport;
use crate::source::{PacketCounts, SourceCounters};
use crate::stage::ring::RingStats;
use crate::stage::slicer::SlicerStats;
use crate::stage::timing::StageTiming;
use crate::stage::track::TrackerStats;

/// `[stats]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StatsSection {
    /// Seconds between statistics heartbeats (log line and zenoh `stats`), sent whether or
    /// not frames come.
    pub period_s: f64,
}

impl Default for StatsSection {
    fn default() -> Self {
        Self { period_s: 1.0 }
    }
}

impl StatsSection {
    /// Checks the period, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.period_s.is_finite() && self.period_s > 0.0) {
            return Err(format!("stats.period_s = {} must be positive", self.period_s));
        }
        Ok(())
    }
}

/// Median and 99th percentile of each stage's time over the recent frames, ms: what the
/// end-to-end latency is made of.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StageLatencies {
    /// From the window's newest events made to the window cut, [p50, p99]: the source's
    /// lag (`None` without real time).
    #[serde(default)]
    pub source_ms: Option<[f64; 2]>,
    /// Waiting in the frame queue for a worker, [p50, p99].
    pub queue_wait_ms: [f64; 2],
    /// The model's input from the window's events.
    pub encode_ms: [f64; 2],
    /// ONNX Runtime.
    pub infer_ms: [f64; 2],
    /// Keypoints and descriptors from the network outputs.
    pub postprocess_ms: [f64; 2],
    /// Matching, homographies and handing the result to the sinks.
    pub track_ms: [f64; 2],
    /// Of the tracking, the pair to the previous frame: matching its features.
    #[serde(default)]
    pub match_ms: [f64; 2],
    /// Of the tracking, refining that pair's matches on the frames' patches.
    #[serde(default)]
    pub refine_ms: [f64; 2],
    /// Of the tracking, estimating that pair's homography (RANSAC and refit).
    #[serde(default)]
    pub homography_ms: [f64; 2],
}

/// How full each queue between components is at the heartbeat: where a backlog builds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QueueDepths {
    /// Event batches from the source waiting for the slicer.
    pub source_batches: usize,
    /// Frames waiting for an inference worker.
    pub frames: usize,
    /// Inferred frames waiting for the tracker.
    pub inferred: usize,
    /// Results waiting for the zenoh sink.
    pub zenoh: usize,
    /// Results waiting for the MCAP recorder.
    pub mcap: usize,
}

/// Counters and latencies of a run, as the periodic stats and the final summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DaemonStats {
    /// Events read from the source.
    pub events: u64,
    /// Events a paced replay skipped undecoded, to keep up with the sensor's clock or
    /// because the rate budget would have thinned them anyway (not in `events`).
    #[serde(default)]
    pub skipped_to_keep_up: u64,
    /// Events estimated in the bytes a paced replay jumped over unread, when it fell
    /// behind even skipping blocks (an estimate: bytes × the stream's events per byte).
    #[serde(default)]
    pub unread_to_keep_up: u64,
    /// Published frames that reached the tracker.
    pub frames: u64,
    /// Published frames dropped at the inference queue (overload).
    pub dropped_overload: u64,
    /// Steps between published frames dropped at the inference queue (overload): the
    /// tracker follows the motion over a longer step instead.
    #[serde(default)]
    pub dropped_steps: u64,
    /// What the filters before the ring dropped (ROI, hot pixels, refractory, background
    /// activity, thinning to the rate budget).
    #[serde(default)]
    pub filter: crate::filter::FilterStats,
    /// The ring buffer's counters (overwritten events, clamped times, clock resets).
    pub ring: RingStats,
    /// The slicer's counters (sparse windows skipped).
    pub slicer: SlicerStats,
    /// The tracker's counters.
    pub tracker: TrackerStats,
    /// Latency from a window's end to its tracked result handed to the sinks, median, ms.
    pub latency_p50_ms: f64,
    /// The same, 99th percentile, ms.
    pub latency_p99_ms: f64,
    /// How far behind the sensor's clock frames were published: from when a window's
    /// newest events were made (a live source's receipt, a paced replay's due time) to
    /// its result handed to the sinks, [p50, p99] over the recent frames, ms (`None`
    /// without real time: a replay as fast as it reads).
    #[serde(default)]
    pub lag_ms: Option<[f64; 2]>,
    /// What the latency is made of, stage by stage.
    pub stages: StageLatencies,
    /// How full the queues are (at the heartbeat; 0 in the final summary).
    pub queues: QueueDepths,
    /// A zenoh source's packets, by key.
    pub packets: BTreeMap<String, PacketCounts>,
    /// Frames the zenoh sink did not publish: its queue was full (with
    /// `zenoh.congestion_control = "drop"`) or a put failed (logged).
    pub unpublished: u64,
    /// Frames the Foxglove live view skipped because it was still drawing earlier ones.
    pub live_view_dropped: u64,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// The MCAP file recorded (`[record] mcap`, or the first free numbered file beside it).
    pub recording: Option<std::path::PathBuf>,
    /// What a file source's reader repaired or skipped (its last pass, when looped).
    pub decode: DecodeReport,
    /// In the final summary, what a person should know in words: no frame at all,
    /// windows stretched for a sparse stream, windows too sparse to track.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// Whether the daemon kept up over the last heartbeat period, and why not.
    #[serde(default)]
    pub health: super::health::Health,
}

/// Latencies kept for percentiles (the most recent ones).
const LATENCY_SAMPLES: usize = 4096;

/// The most recent frames' latencies (a bounded window, so percentiles follow the
/// present and memory stays flat).
#[derive(Default)]
struct RecentLatencies {
    total_ms: VecDeque<f64>,
    stages: VecDeque<StageTiming>,
    /// Frames pushed since the start.
    pushed: u64,
}

impl RecentLatencies {
    fn push(&mut self, total_ms: f64, stages: StageTiming) {
        if self.total_ms.len() == LATENCY_SAMPLES {
            self.total_ms.pop_front();
            self.stages.pop_front();
        }
        self.total_ms.push_back(total_ms);
        self.stages.push_back(stages);
        self.pushed += 1;
    }

    /// End-to-end [p50, p99] and the per-stage figures.
    fn summary(&self) -> ([f64; 2], StageLatencies) {
        let quantiles = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            [percentile(&v, 0.5), percentile(&v, 0.99)]
        };
        let stage = |f: fn(&StageTiming) -> f64| quantiles(self.stages.iter().map(f).collect());
        let known = |f: fn(&StageTiming) -> Option<f64>| {
            let v: Vec<f64> = self.stages.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| quantiles(v))
        };
        let stages = StageLatencies {
            source_ms: known(|s| s.source_ms),
            queue_wait_ms: stage(|s| s.queue_wait_ms),
            encode_ms: stage(|s| s.encode_ms),
            infer_ms: stage(|s| s.infer_ms),
            postprocess_ms: stage(|s| s.postprocess_ms),
            track_ms: stage(|s| s.track_ms),
            match_ms: stage(|s| s.match_ms),
            refine_ms: stage(|s| s.refine_ms),
            homography_ms: stage(|s| s.homography_ms),
        };
        (quantiles(self.total_ms.iter().copied().collect()), stages)
    }

    /// The frames' lag behind the sensor, [p50, p99], where their sources have real time.
    fn lag(&self) -> Option<[f64; 2]> {
        let mut v: Vec<f64> = self.stages.iter().filter_map(|s| s.lag_ms).collect();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| [percentile(&v, 0.5), percentile(&v, 0.99)])
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// The one place every component reports to (the source through its own
/// [`SourceCounters`], which the board reads).
#[derive(Default)]
pub struct StatsBoard {
    counters: Mutex<DaemonStats>,
    latencies: Mutex<RecentLatencies>,
    source: Arc<SourceCounters>,
}

impl StatsBoard {
    /// Where the source counts what it reads and hears.
    pub fn source_counters(&self) -> Arc<SourceCounters> {
        self.source.clone()
    }

    /// Changes the counters (each component its own).
    pub fn update(&self, change: impl FnOnce(&mut DaemonStats)) {
        change(&mut self.counters.lock().expect("stats lock"));
    }

    /// The 99th percentile lag of the frames done since `mark` (a count of frames this
    /// call moves on to now), where their source has real time.
    pub fn lag_p99_since(&self, mark: &mut u64) -> Option<f64> {
        let recent = self.latencies.lock().expect("latencies lock");
        let new = (recent.pushed - *mark).min(recent.stages.len() as u64) as usize;
        *mark = recent.pushed;
        let mut v: Vec<f64> = recent.stages.iter().rev().take(new).filter_map(|s| s.lag_ms).collect();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| percentile(&v, 0.99))
    }

    /// Records one tracked frame's latency, ms, and its stages.
    pub fn frame_done(&self, total_ms: f64, stages: StageTiming) {
        self.latencies.lock().expect("latencies lock").push(total_ms, stages);
        self.update(|s| s.frames += 1);
    }

    /// Every counter now, with the latency percentiles.
    pub fn snapshot(&self) -> DaemonStats {
        let mut s = self.counters.lock().expect("stats lock").clone();
        let source = self.source.snapshot();
        (s.events, s.skipped_to_keep_up, s.unread_to_keep_up, s.decode, s.packets) =
            (source.events, source.skipped_to_keep_up, source.unread_to_keep_up, source.decode, source.packets);
        let recent = self.latencies.lock().expect("latencies lock");
        ([s.latency_p50_ms, s.latency_p99_ms], s.stages) = recent.summary();
        s.lag_ms = recent.lag();
        s
    }

    /// The heartbeat's log line.
    pub fn log(stats: &DaemonStats) {
        let q = &stats.queues;
        tracing::info!(
            events = stats.events,
            frames = stats.frames,
            dropped_overload = stats.dropped_overload,
            ring_overwritten = stats.ring.overwritten,
            clock_resets = stats.ring.clock_resets,
            skipped_sparse = stats.slicer.skipped_sparse,
            stretched = stats.slicer.stretched,
            skipped_idle = stats.slicer.skipped_idle,
            deferred = stats.tracker.keyframe_pairs_deferred,
            malformed_packets = stats.packets.values().map(|p| p.malformed).sum::<u64>(),
            queued = format!("{}/{}/{}/{}/{}", q.source_batches, q.frames, q.inferred, q.zenoh, q.mcap),
            latency_p50_ms = stats.latency_p50_ms,
            latency_p99_ms = stats.latency_p99_ms,
            lag_p99_ms = stats.lag_ms.map(|l| l[1]),
            infer_p50_ms = stats.stages.infer_ms[0],
            health = ?stats.health.state,
            "stats"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_follow_the_recent_frames() {
        let board = StatsBoard::default();
        for k in 0..(LATENCY_SAMPLES + 100) {
            // The first 100 frames were slow; they fall out of the window.
            let ms = if k < 100 { 1000.0 } else { (k % 10) as f64 };
            board.frame_done(ms, StageTiming { infer_ms: ms / 2.0, ..StageTiming::default() });
        }
        let s = board.snapshot();
        assert_eq!(s.frames, (LATENCY_SAMPLES + 100) as u64);
        assert!(s.latency_p99_ms <= 9.0, "{}", s.latency_p99_ms);
        assert!((4.0..=5.0).contains(&s.latency_p50_ms), "{}", s.latency_p50_ms);
        assert!(s.stages.infer_ms[0] <= 2.5);
    }
}
