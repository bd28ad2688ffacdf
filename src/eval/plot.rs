//! An SVG chart of the planar results: success rate and match precision against the
//! gap, one line per method (SVG so labels need no font files).

use super::planar::GapSummary;

const W: f64 = 720.0;
const H: f64 = 300.0;
const COLOURS: [&str; 8] = ["#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"];

/// `text` with XML's special characters escaped.
fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Two panels (success rate, precision at 3 px) over the gaps, one polyline per method.
pub fn planar_svg(rows: &[(String, Vec<GapSummary>)]) -> String {
    let gaps: Vec<f64> = rows.first().map(|r| r.1.iter().map(|g| g.gap_ms).collect()).unwrap_or_default();
    let mut svg = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{W}' height='{H}' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n"
    );
    type Measure = fn(&GapSummary) -> Option<f64>;
    let panels: [(&str, Measure); 2] = [
        ("homography success (corner error &lt; 5 px)", |g| Some(g.success_rate)),
        ("match precision at 3 px", |g| g.match_precision),
    ];
    for (p, (title, value)) in panels.iter().enumerate() {
        let (x0, y0, pw, ph) = (60.0 + p as f64 * 340.0, 40.0, 260.0, 200.0);
        svg += &format!("<text x='{}' y='20' text-anchor='middle'>{title}</text>\n", x0 + pw / 2.0);
        svg += &format!("<rect x='{x0}' y='{y0}' width='{pw}' height='{ph}' fill='none' stroke='black'/>\n");
        for k in 0..=4 {
            let v = k as f64 / 4.0;
            let y = y0 + ph * (1.0 - v);
            svg += &format!(
                "<line x1='{x0}' x2='{}' y1='{y}' y2='{y}' stroke='#ddd'/><text x='{}' y='{}' text-anchor='end'>{v:.2}</text>\n",
                x0 + pw,
                x0 - 4.0,
                y + 4.0
            );
        }
        let x_of = |i: usize| x0 + pw * (i as f64 + 0.5) / gaps.len().max(1) as f64;
        for (i, g) in gaps.iter().enumerate() {
            svg += &format!("<text x='{}' y='{}' text-anchor='middle'>{g} ms</text>\n", x_of(i), y0 + ph + 16.0);
        }
        for (r, (name, summaries)) in rows.iter().enumerate() {
            let colour = COLOURS[r % COLOURS.len()];
            let points: Vec<String> = summaries
                .iter()
                .enumerate()
                .filter_map(|(i, s)| {
                    value(s).map(|v| format!("{:.1},{:.1}", x_of(i), y0 + ph * (1.0 - v.clamp(0.0, 1.0))))
                })
                .collect();
            svg +=
                &format!("<polyline points='{}' fill='none' stroke='{colour}' stroke-width='2'/>\n", points.join(" "));
            if p == 1 {
                let ly = y0 + 14.0 + 16.0 * r as f64;
                svg += &format!("<text x='{}' y='{ly}' fill='{colour}'>{}</text>\n", x0 + pw + 8.0, escape(name));
            }
        }
    }
    svg + "</svg>\n"
}

/// `eval track`'s chart: homography success and match precision (frame to previous)
/// against the peak speed, one line per method over every motion kind when baselines
/// ran beside the daemon, else one line per motion kind; drawn with plotters.
pub fn track_svg(result: &super::track::TrackResult, precision_px: f64) -> Result<String, String> {
    use super::track::TrackSummary;
    use plotters::prelude::*;
    let several_methods = result.by_speed.iter().any(|(m, _, _)| m != super::track::DAEMON);
    // (line name, [(speed, summary)]) in drawing order.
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
    let speeds: Vec<f64> = lines.iter().flat_map(|(_, p)| p.iter().map(|(s, _)| *s)).collect();
    let (low, high) = match (speeds.iter().copied().reduce(f64::min), speeds.iter().copied().reduce(f64::max)) {
        (Some(a), Some(b)) if b > a => (a - 0.05 * (b - a), b + 0.05 * (b - a)),
        (Some(a), _) => (a - 50.0, a + 50.0),
        _ => (0.0, 1.0),
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 380)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let title = format!("eval track: homographies to the previous frame, a frame every {} ms", result.period_ms);
        let root = root.titled(&title, ("sans-serif", 18)).map_err(|e| e.to_string())?;
        let panels = root.split_evenly((1, 2));
        type Measure = fn(&TrackSummary) -> Option<f64>;
        let measures: [(String, Measure); 2] = [
            ("homography success (corner error < 5 px)".to_string(), |s| (s.pairs > 0).then_some(s.success_rate)),
            (format!("match precision at {precision_px} px"), |s| s.match_precision),
        ];
        for (panel, (caption, measure)) in panels.iter().zip(measures) {
            let mut chart = ChartBuilder::on(panel)
                .caption(caption, ("sans-serif", 15))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(48)
                .build_cartesian_2d(low..high, 0.0..1.0)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc("peak speed, px/s")
                .y_desc("share of frame pairs / matches")
                .draw()
                .map_err(|e| e.to_string())?;
            let mut drawn = 0;
            for (k, (name, summaries)) in lines.iter().enumerate() {
                let points: Vec<(f64, f64)> =
                    summaries.iter().filter_map(|(speed, s)| measure(s).map(|v| (*speed, v))).collect();
                if points.is_empty() {
                    continue;
                }
                drawn += 1;
                let colour = Palette99::pick(k).to_rgba();
                chart
                    .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                    .map_err(|e| e.to_string())?
                    .label(name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
                chart
                    .draw_series(points.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| e.to_string())?;
            }
            if drawn > 0 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::LowerLeft)
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| e.to_string())?;
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}
