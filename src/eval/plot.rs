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
