//! The summaries of `eventpoint eval track`: its scored pairs grouped by method,
//! reference and gap, by motion kind and by speed, the daemon's frames and times, and
//! the markdown tables of them.

use std::path::PathBuf;

use super::track::{
    DAEMON, Reference, SequenceRecord, TrackPair, TrackProtocol, TrackResult, TrackSummary, TrackTiming,
};
use crate::daemon::DaemonStats;

/// Gap classes: whole slicer periods up to 3, then "4 or more".
const GAP_CLASSES: i64 = 4;

pub(super) fn summarize(
    model: PathBuf,
    (period_ms, wall_frames_per_s): (f64, Option<f64>),
    sequences: Vec<SequenceRecord>,
    pairs: Vec<TrackPair>,
    protocol: &TrackProtocol,
) -> TrackResult {
    let class = |p: &TrackPair| ((p.gap_ms / period_ms).round() as i64).clamp(1, GAP_CLASSES);
    let label = |c: i64| {
        let ms = c as f64 * period_ms;
        if c < GAP_CLASSES { format!("{ms} ms") } else { format!("≥ {ms} ms") }
    };
    let mut methods: Vec<String> = vec![DAEMON.to_string()];
    for p in &pairs {
        if !methods.contains(&p.method) {
            methods.push(p.method.clone());
        }
    }
    let mut by_gap = Vec::new();
    for method in &methods {
        for reference in [Reference::Previous, Reference::Keyframe] {
            for c in 1..=GAP_CLASSES {
                let group: Vec<&TrackPair> =
                    pairs.iter().filter(|p| &p.method == method && p.reference == reference && class(p) == c).collect();
                if !group.is_empty() {
                    by_gap.push((method.clone(), reference, TrackSummary::of(label(c), group.into_iter())));
                }
            }
        }
    }
    let to_previous = |method: &str| {
        let method = method.to_string();
        pairs.iter().filter(move |p| p.method == method && p.reference == Reference::Previous)
    };
    let mut by_motion = Vec::new();
    let mut by_motion_speed = Vec::new();
    let mut by_speed = Vec::new();
    for method in &methods {
        for &kind in &protocol.motions {
            let group = to_previous(method).filter(|p| sequences[p.sequence].motion == kind);
            by_motion.push((method.clone(), TrackSummary::of(kind.name().to_string(), group)));
            for &speed in &protocol.speeds_px_s {
                let group = to_previous(method).filter(|p| {
                    let s = &sequences[p.sequence];
                    s.motion == kind && s.speed_px_s == speed
                });
                let summary = TrackSummary::of(format!("{} {speed} px/s", kind.name()), group);
                by_motion_speed.push((method.clone(), kind, speed, summary));
            }
        }
        for &speed in &protocol.speeds_px_s {
            let group = to_previous(method).filter(|p| sequences[p.sequence].speed_px_s == speed);
            by_speed.push((method.clone(), speed, TrackSummary::of(format!("{speed} px/s"), group)));
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let stats = |f: fn(&DaemonStats) -> f64| median(sequences.iter().map(|s| f(&s.daemon)).collect());
    let timing = TrackTiming {
        frames_due: sequences.iter().map(|s| s.frames_due).sum(),
        frames_tracked: sequences.iter().map(|s| s.daemon.frames).sum(),
        frames_dropped: sequences.iter().map(|s| s.daemon.dropped_overload).sum(),
        windows_skipped: sequences.iter().map(|s| s.daemon.slicer.skipped_sparse).sum(),
        steps_tracked: sequences.iter().map(|s| s.daemon.tracker.steps).sum(),
        steps_dropped: sequences.iter().map(|s| s.daemon.dropped_steps).sum(),
        keyframe_pairs_deferred: sequences.iter().map(|s| s.daemon.tracker.keyframe_pairs_deferred).sum(),
        latency_p50_ms: stats(|d| d.latency_p50_ms),
        latency_p99_ms: sequences.iter().map(|s| s.daemon.latency_p99_ms).fold(0.0, f64::max),
        stage_p50_ms: [
            stats(|d| d.stages.encode_ms[0]),
            stats(|d| d.stages.infer_ms[0]),
            stats(|d| d.stages.postprocess_ms[0]),
            stats(|d| d.stages.track_ms[0]),
        ],
    };
    TrackResult {
        model,
        period_ms,
        wall_frames_per_s,
        by_gap,
        by_motion,
        by_motion_speed,
        by_speed,
        timing,
        sequences,
        pairs,
    }
}

/// The summaries as markdown: per gap, per motion kind, and the frames and times.
pub fn markdown(result: &TrackResult, precision_px: f64) -> String {
    let f = |v: Option<f64>, digits: usize| v.map_or("–".to_string(), |x| format!("{x:.digits$}"));
    let header =
        format!("| pairs | success | precision@{precision_px}px | median corner error px | matches | inliers |\n");
    let row = |s: &TrackSummary| {
        format!(
            "| {} | {:.0} % | {} | {} | {:.0} | {:.0} |\n",
            s.pairs,
            100.0 * s.success_rate,
            f(s.match_precision, 2),
            f(s.median_corner_error_px, 2),
            s.matches,
            s.inliers
        )
    };
    let pace = result
        .wall_frames_per_s
        .map_or("as fast as it reads".to_string(), |f| format!("{f:.1} per second of wall time"));
    let mut md = format!("model `{}`, a frame every {} ms, {pace}\n\n", result.model.display(), result.period_ms);
    md += &format!("| method | reference | gap {header}|---|---|---|---|---|---|---|---|---|\n");
    for (method, reference, s) in &result.by_gap {
        let name = match reference {
            Reference::Previous => "previous frame",
            Reference::Keyframe => "keyframe",
        };
        md += &format!("| {method} | {name} | {} {}", s.group, row(s));
    }
    md += &format!("\n| method | to previous {header}|---|---|---|---|---|---|---|---|\n");
    let groups = result
        .by_motion
        .iter()
        .map(|(m, s)| (m, s))
        .chain(result.by_speed.iter().map(|(m, _, s)| (m, s)))
        .chain(result.by_motion_speed.iter().map(|(m, _, _, s)| (m, s)));
    for (method, s) in groups {
        md += &format!("| {method} | {} {}", s.group, row(s));
    }
    let t = &result.timing;
    md += &format!(
        "\nthe daemon's frames: {} due, {} tracked, {} dropped (overload), {} windows skipped (sparse); \
         steps between them: {} tracked, {} dropped; keyframe pairs deferred (behind): {}; latency p50 {:.1} ms \
         (median over sequences), p99 {:.1} ms (worst sequence); stage medians: encode {:.1}, infer {:.1}, \
         post-process {:.1}, track {:.1} ms\n",
        t.frames_due,
        t.frames_tracked,
        t.frames_dropped,
        t.windows_skipped,
        t.steps_tracked,
        t.steps_dropped,
        t.keyframe_pairs_deferred,
        t.latency_p50_ms,
        t.latency_p99_ms,
        t.stage_p50_ms[0],
        t.stage_p50_ms[1],
        t.stage_p50_ms[2],
        t.stage_p50_ms[3],
    );
    md
}
