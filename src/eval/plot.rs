//! The evaluation charts, drawn through [`crate::charts`]: the planar protocol's success
//! rate and match precision against the gap, one line per method; `eval track`'s
//! against the peak speed.

use super::planar::GapSummary;
use super::track::{DAEMON, TrackResult, TrackSummary};
use crate::charts::{COLOURS, Panel, Series, padded, svg};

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

/// Two panels (success rate, precision at `precision_px`) over the gaps, one line per
/// method.
pub fn planar_svg(rows: &[(String, Vec<GapSummary>)], precision_px: f64) -> Result<String, String> {
    let gaps = padded(rows.iter().flat_map(|(_, g)| g.iter().map(|s| s.gap_ms)), 10.0);
    type Measure = fn(&GapSummary) -> Option<f64>;
    let measures: [(String, Measure); 2] = [
        ("homography success (corner error < 5 px)".into(), |g| Some(g.success_rate)),
        (format!("match precision at {precision_px} px"), |g| g.match_precision),
    ];
    let panels: Vec<Panel> = measures
        .into_iter()
        .map(|(caption, measure)| {
            let lines = rows
                .iter()
                .map(|(name, gaps)| {
                    (name.clone(), gaps.iter().filter_map(|g| measure(g).map(|v| (g.gap_ms, v))).collect())
                })
                .collect();
            share_panel(caption, "gap between the frames, ms", gaps, lines)
        })
        .collect();
    svg("eval planar: frame pairs of simulated scenes", (960, 380), &panels)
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
    let speeds = padded(lines.iter().flat_map(|(_, p)| p.iter().map(|(s, _)| *s)), 50.0);
    type Measure = fn(&TrackSummary) -> Option<f64>;
    let measures: [(String, Measure); 2] = [
        ("homography success (corner error < 5 px)".into(), |s| (s.pairs > 0).then_some(s.success_rate)),
        (format!("match precision at {precision_px} px"), |s| s.match_precision),
    ];
    let panels: Vec<Panel> = measures
        .into_iter()
        .map(|(caption, measure)| {
            let points = lines
                .iter()
                .map(|(name, summaries)| {
                    (name.clone(), summaries.iter().filter_map(|(speed, s)| measure(s).map(|v| (*speed, v))).collect())
                })
                .filter(|(_, p): &(String, Vec<(f64, f64)>)| !p.is_empty())
                .collect();
            share_panel(caption, "peak speed, px/s", speeds, points)
        })
        .collect();
    let title = format!("eval track: homographies to the previous frame, a frame every {} ms", result.period_ms);
    svg(&title, (960, 380), &panels)
}
