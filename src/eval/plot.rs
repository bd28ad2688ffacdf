//! The evaluation charts, drawn through [`crate::draw::charts`]: the planar protocol's success
//! rate and match precision against the gap, one line per method; `eval track`'s
//! against the peak speed.

use super::planar::GapSummary;
use super::track::{DAEMON, TrackResult, TrackSummary};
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
