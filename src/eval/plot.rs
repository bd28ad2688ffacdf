//! The evaluation charts, drawn through [`crate::draw::charts`]: the planar protocol's success
//! rate and match precision against the gap, one line per method; `eval track`'s
//! against the peak speed; `eval tracks`' feature age per sequence and its tracks'
//! error over time, the daemon's and KLT's.

use super::feature_age::TrackErrorAt;
use super::planar::GapSummary;
use super::track::{DAEMON, SequenceRecord, TrackResult, TrackSummary};
use crate::draw::charts::{COLOURS, Panel, Series, padded, svg};

/// A panel of shares (0 to 1) over `x`, one line per named list of points.
fn share_panel(caption: String, x_desc: &str, x: (f64, f64), lines: Vec<(String, Vec<(f64, f64)>)>) -> Panel {
    Panel {
        caption,
        x_desc: x_desc.into(),
        y_desc: "share".into(),
        x,
        y: (0.0, 1.0),
        log_y: false,
        series: lines
            .into_iter()
            .enumerate()
            .map(|(k, (name, points))| Series {
                name: Some(name),
                points,
                colour: COLOURS[k % COLOURS.len()],
                width: 2,
                markers: true,
            })
            .collect(),
        marks: Vec::new(),
        legend_upper_right: false,
    }
}

/// Two panels, homography success and match precision at `precision_px`, over `x`, one
/// line per named list of `(x, summary)` (lines without points are left out).
fn success_and_precision<S>(
    title: &str,
    x_desc: &str,
    lines: &[(String, Vec<(f64, &S)>)],
    success: fn(&S) -> Option<f64>,
    precision: fn(&S) -> Option<f64>,
    precision_px: f64,
) -> Result<String, String> {
    let x = padded(lines.iter().flat_map(|(_, p)| p.iter().map(|(x, _)| *x)), 10.0);
    let measures = [
        ("homography success (corner error < 5 px)".to_string(), success),
        (format!("match precision at {precision_px} px"), precision),
    ];
    let panels: Vec<Panel> = measures
        .into_iter()
        .map(|(caption, measure)| {
            let points = lines
                .iter()
                .map(|(name, summaries)| {
                    (name.clone(), summaries.iter().filter_map(|(x, s)| measure(s).map(|v| (*x, v))).collect())
                })
                .filter(|(_, p): &(String, Vec<(f64, f64)>)| !p.is_empty())
                .collect();
            share_panel(caption, x_desc, x, points)
        })
        .collect();
    svg(title, (960, 380), &panels)
}

/// Two panels (success rate, precision at `precision_px`) over the gaps, one line per
/// method.
pub fn planar_svg(rows: &[(String, Vec<GapSummary>)], precision_px: f64) -> Result<String, String> {
    let lines: Vec<(String, Vec<(f64, &GapSummary)>)> =
        rows.iter().map(|(name, gaps)| (name.clone(), gaps.iter().map(|g| (g.gap_ms, g)).collect())).collect();
    success_and_precision(
        "eval planar: frame pairs of simulated scenes",
        "gap between the frames, ms",
        &lines,
        |g| Some(g.success_rate),
        |g| g.match_precision,
        precision_px,
    )
}

/// `eval track`'s chart: homography success and match precision (frame to previous)
/// against the peak speed, one line per method over every motion kind when baselines
/// ran beside the daemon, else one line per motion kind.
pub fn track_svg(result: &TrackResult, precision_px: f64) -> Result<String, String> {
    let several_methods = result.by_speed.iter().any(|(m, _, _)| m != DAEMON);
    let mut lines: Vec<(String, Vec<(f64, &TrackSummary)>)> = Vec::new();
    let mut add = |name: String, speed: f64, summary| match lines.iter_mut().find(|(n, _)| *n == name) {
        Some((_, points)) => points.push((speed, summary)),
        None => lines.push((name, vec![(speed, summary)])),
    };
    if several_methods {
        result.by_speed.iter().for_each(|(m, speed, s)| add(m.clone(), *speed, s));
    } else {
        result.by_motion_speed.iter().for_each(|(_, kind, speed, s)| add(kind.name().to_string(), *speed, s));
    }
    let title = format!("eval track: homographies to the previous frame, a frame every {} ms", result.period_ms);
    success_and_precision(
        &title,
        "peak speed, px/s",
        &lines,
        |s| (s.pairs > 0).then_some(s.success_rate),
        |s| s.match_precision,
        precision_px,
    )
}

/// One line of each of `eval tracks`' panels: a name and, per sequence, its feature age
/// at 5 px and its tracks frame by frame.
type TrackLine<'a> = (&'static str, Vec<(f64, &'a [TrackErrorAt])>);

/// One later frame of a line's sequences pooled: the mean time since the first frame
/// (ms), the share of in-view seeds within 5 px, and the mean of the median errors (px).
type PooledFrame = (f64, f64, Option<f64>);

/// The frame-by-frame records of `line` pooled by frame number.
fn pooled(line: &[(f64, &[TrackErrorAt])]) -> Vec<PooledFrame> {
    let frames = line.iter().map(|(_, e)| e.len()).max().unwrap_or(0);
    (0..frames)
        .filter_map(|k| {
            let at: Vec<&TrackErrorAt> = line.iter().filter_map(|(_, e)| e.get(k)).collect();
            let seen: usize = at.iter().map(|e| e.in_view).sum();
            let medians: Vec<f64> = at.iter().filter_map(|e| e.median_error_px).collect();
            let t_ms = at.iter().map(|e| e.t_ms).sum::<f64>() / at.len().max(1) as f64;
            (seen > 0).then(|| {
                let within = at.iter().map(|e| e.within_5px).sum::<usize>() as f64 / seen as f64;
                (t_ms, within, (!medians.is_empty()).then(|| medians.iter().sum::<f64>() / medians.len() as f64))
            })
        })
        .collect()
}

/// `eval tracks`' chart: the feature age at 5 px of each sequence, the share of seeds
/// within 5 px of their truth over time, and the median error of the live tracks over
/// time, one line for the daemon and one for KLT where it ran.
pub fn tracks_svg(sequences: &[SequenceRecord]) -> Result<String, String> {
    let mut lines: Vec<TrackLine> = vec![(
        DAEMON,
        sequences.iter().map(|r| (r.feature_age.at[0].feature_age, r.track_errors[0].as_slice())).collect(),
    )];
    if sequences.iter().all(|r| r.klt_feature_age.is_some()) {
        let klt = sequences
            .iter()
            .map(|r| (r.klt_feature_age.as_ref().map_or(0.0, |k| k.at[0].feature_age), r.track_errors[1].as_slice()));
        lines.push(("KLT", klt.collect()));
    }
    let series = |points: Vec<(&'static str, Vec<(f64, f64)>)>| -> Vec<Series> {
        points
            .into_iter()
            .enumerate()
            .map(|(k, (name, points))| Series {
                name: Some(name.to_string()),
                points,
                colour: COLOURS[k % COLOURS.len()],
                width: 2,
                markers: true,
            })
            .collect()
    };
    let per_sequence = lines
        .iter()
        .map(|(n, l)| (*n, l.iter().enumerate().map(|(i, (age, _))| (i as f64 + 1.0, *age)).collect()))
        .collect();
    let pooled: Vec<(&'static str, Vec<PooledFrame>)> = lines.iter().map(|(n, l)| (*n, pooled(l))).collect();
    let within = pooled.iter().map(|(n, p)| (*n, p.iter().map(|&(t, w, _)| (t, w)).collect())).collect();
    let errors: Vec<(&'static str, Vec<(f64, f64)>)> =
        pooled.iter().map(|(n, p)| (*n, p.iter().filter_map(|&(t, _, e)| Some((t, e?))).collect())).collect();
    let t = padded(pooled.iter().flat_map(|(_, p)| p.iter().map(|q| q.0)), 50.0);
    let e_max = errors.iter().flat_map(|(_, p)| p.iter().map(|q| q.1)).fold(1.0, f64::max);
    let panel = |caption: &str, x_desc: &str, y_desc: &str, x, y, series: Vec<Series>| Panel {
        caption: caption.into(),
        x_desc: x_desc.into(),
        y_desc: y_desc.into(),
        x,
        y,
        log_y: false,
        series,
        marks: Vec::new(),
        // The lines fall from the upper left; the errors grow towards the upper right.
        legend_upper_right: !y_desc.starts_with("pixels"),
    };
    let panels = [
        panel(
            "feature age at 5 px",
            "sequence",
            "feature age",
            (0.5, sequences.len() as f64 + 0.5),
            (0.0, 1.0),
            series(per_sequence),
        ),
        panel(
            "seeds within 5 px of their truth",
            "time since the first frame, ms",
            "share of seeds in view",
            t,
            (0.0, 1.0),
            series(within),
        ),
        panel(
            "median error of the live tracks",
            "time since the first frame, ms",
            "pixels",
            t,
            (0.0, e_max * 1.05),
            series(errors),
        ),
    ];
    svg("eval tracks: tracks seeded at the first frame's keypoints", (1440, 380), &panels)
}
