//! Every chart the tools write — evaluation results and training loss curves — as SVG
//! drawn with plotters: axes with numbers and titles, a legend, marks where they help.
//! SVG, so that text needs no font files and the charts diff as text.

use std::path::Path;

use plotters::prelude::*;

/// One line of a panel.
#[derive(Clone, Debug)]
pub struct Series {
    /// Its legend entry (`None`: no entry).
    pub name: Option<String>,
    /// Points in data units, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Colour, as RGB.
    pub colour: (u8, u8, u8),
    /// Line width, pixels.
    pub width: u32,
    /// Whether each point also gets a dot.
    pub markers: bool,
}

/// One plot of a chart.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Title above it.
    pub caption: String,
    /// Horizontal axis title.
    pub x_desc: String,
    /// Vertical axis title.
    pub y_desc: String,
    /// Horizontal range.
    pub x: (f64, f64),
    /// Vertical range (positive when `log_y`).
    pub y: (f64, f64),
    /// A logarithmic vertical axis (labels are the values, spaced by their logarithm).
    pub log_y: bool,
    /// The lines.
    pub series: Vec<Series>,
    /// Vertical marks at these x values, labelled (e.g. training stages).
    pub marks: Vec<(f64, String)>,
    /// The legend in the upper right corner (else lower left).
    pub legend_upper_right: bool,
}

/// Colours for lines told apart by colour alone (a colour-blind-safe set).
pub const COLOURS: [(u8, u8, u8); 8] = [
    (213, 94, 0),
    (0, 114, 178),
    (0, 158, 115),
    (230, 159, 0),
    (204, 121, 167),
    (86, 180, 233),
    (120, 120, 120),
    (240, 228, 66),
];

/// A range padded by 5 % each side (or ±`fallback` around a single value).
pub fn padded(values: impl Iterator<Item = f64>, fallback: f64) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        (0.0, 1.0)
    } else if hi > lo {
        (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
    } else {
        (lo - fallback, lo + fallback)
    }
}

/// `panels` side by side under `title`, `size` pixels in all, as an SVG document.
pub fn svg(title: &str, size: (u32, u32), panels: &[Panel]) -> Result<String, String> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let root = root.titled(title, ("sans-serif", 18)).map_err(|e| e.to_string())?;
        for (area, panel) in root.split_evenly((1, panels.len().max(1))).iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn draw_panel(area: &DrawingArea<SVGBackend, plotters::coord::Shift>, panel: &Panel) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    // A log axis is drawn as log10 of the values on a linear one, labelled with the values.
    let y_of = |v: f64| if panel.log_y { v.log10() } else { v };
    let (y0, y1) = (y_of(panel.y.0), y_of(panel.y.1));
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.caption, ("sans-serif", 15))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(panel.x.0..panel.x.1, y0..y1)
        .map_err(err)?;
    let log_y = panel.log_y;
    let y_label = move |v: &f64| {
        if log_y {
            let value = 10f64.powf(*v);
            if (0.01..1000.0).contains(&value) { format!("{value:.3}") } else { format!("{value:.0e}") }
        } else {
            format!("{v:.2}")
        }
    };
    // Whole numbers on a wide axis (steps, px/s, ms), one decimal on a narrow one.
    let wide = panel.x.1 - panel.x.0 >= 20.0;
    let x_label = move |v: &f64| if wide { format!("{v:.0}") } else { format!("{v:.1}") };
    chart
        .configure_mesh()
        .x_desc(&panel.x_desc)
        .y_desc(&panel.y_desc)
        .x_label_formatter(&x_label)
        .y_label_formatter(&y_label)
        .draw()
        .map_err(err)?;
    for (x, label) in &panel.marks {
        let grey = RGBColor(150, 150, 150);
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(*x, y0), (*x, y1)], grey.stroke_width(1))))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                label.clone(),
                (*x, y1),
                ("sans-serif", 12).into_font().color(&grey),
            )))
            .map_err(err)?;
    }
    let mut named = 0;
    for s in &panel.series {
        let colour = RGBColor(s.colour.0, s.colour.1, s.colour.2);
        let points: Vec<(f64, f64)> = s.points.iter().map(|&(x, y)| (x, y_of(y))).collect();
        let style = colour.stroke_width(s.width);
        let drawn = chart.draw_series(LineSeries::new(points.clone(), style)).map_err(err)?;
        if let Some(name) = &s.name {
            named += 1;
            drawn.label(name.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
        }
        if s.markers {
            chart.draw_series(points.into_iter().map(|p| Circle::new(p, 3, colour.filled()))).map_err(err)?;
        }
    }
    if named > 0 {
        chart
            .configure_series_labels()
            .position(if panel.legend_upper_right {
                SeriesLabelPosition::UpperRight
            } else {
                SeriesLabelPosition::LowerLeft
            })
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// Why a loss chart could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum LossChartError {
    /// The CSV could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The CSV.
        path: std::path::PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A line of it is malformed.
    #[error("{path}:{line}: {what}")]
    Line {
        /// The CSV.
        path: std::path::PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// plotters failed.
    #[error("drawing {path}: {0}", path = .1.display())]
    Draw(String, std::path::PathBuf),
}

/// The training loss curve of a trainer's `loss.csv` (columns `step, stage, split, loss,
/// …`): the loss per step (light), its running mean over 25 steps, the validation loss
/// (dots), on a log axis, with a mark where each stage starts.
pub fn loss_svg(csv: &Path) -> Result<String, LossChartError> {
    let text =
        std::fs::read_to_string(csv).map_err(|source| LossChartError::Read { path: csv.to_path_buf(), source })?;
    let (mut train, mut validation, mut stages) = (Vec::new(), Vec::new(), Vec::<(f64, String)>::new());
    for (k, line) in text.lines().enumerate().skip(1).filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |what: String| LossChartError::Line { path: csv.to_path_buf(), line: k + 1, what };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 4 {
            return Err(bad(format!("{} fields, expected at least 4 (step, stage, split, loss)", f.len())));
        }
        let step: f64 = f[0].parse().map_err(|_| bad(format!("step {:?} is not a number", f[0])))?;
        let loss: f64 = f[3].parse().map_err(|_| bad(format!("loss {:?} is not a number", f[3])))?;
        if stages.last().is_none_or(|(_, name)| name != f[1]) {
            stages.push((step, f[1].to_string()));
        }
        // A loss of 0 or NaN has no place on a log axis; the CSV keeps it.
        if loss > 0.0 && loss.is_finite() {
            if f[2] == "validation" { validation.push((step, loss)) } else { train.push((step, loss)) }
        }
    }
    let smoothed: Vec<(f64, f64)> = train
        .iter()
        .enumerate()
        .map(|(k, &(step, _))| {
            let from = k.saturating_sub(24);
            (step, train[from..=k].iter().map(|p| p.1).sum::<f64>() / (k - from + 1) as f64)
        })
        .collect();
    let all = || train.iter().chain(&validation);
    let (lo, hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let y = if lo.is_finite() { (lo / 1.2, hi * 1.2) } else { (0.1, 1.0) };
    let panel = Panel {
        caption: "loss per step".into(),
        x_desc: "training step".into(),
        y_desc: "loss (log scale)".into(),
        x: (0.0, all().map(|p| p.0).fold(1.0, f64::max)),
        y,
        log_y: true,
        series: vec![
            Series {
                name: Some("train, per step".into()),
                points: train.clone(),
                colour: (190, 200, 230),
                width: 1,
                markers: false,
            },
            Series {
                name: Some("train, mean of 25 steps".into()),
                points: smoothed,
                colour: COLOURS[1],
                width: 2,
                markers: false,
            },
            Series { name: Some("validation".into()), points: validation, colour: COLOURS[0], width: 2, markers: true },
        ],
        marks: stages,
        legend_upper_right: true,
    };
    let title = format!("training loss: {}", csv.display());
    svg(&title, (960, 480), &[panel]).map_err(|e| LossChartError::Draw(e, csv.to_path_buf()))
}
