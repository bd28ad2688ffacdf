//! `eventpoint track`: follows points a user gives through an event file, as the
//! daemon's tracker follows its own (carried by the homographies, refined on the Tencode
//! frames), and writes each point's position in every frame, or when it was lost.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::formats::points::read_points_csv;
use eventpoint::stage::carry::{GivenPoints, MIN_CARRY_ZNCC};
use eventpoint::stage::chain::replay;

use super::replay::{Chain, ChainArgs};

/// Arguments of `eventpoint track`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    chain: ChainArgs,
    /// The points to follow: a CSV of `x,y` a line, pixels (a header line is allowed).
    #[arg(long)]
    points: PathBuf,
    /// Follow them from the first frame at or after this sensor time, µs (default: the
    /// first frame).
    #[arg(long)]
    start_us: Option<i64>,
    /// Write the tracks here (CSV: `point,t_us,x,y,state`, `t_us` the sensor time the
    /// position holds at, when 15 % of its frame's events had come; state `given` in the first
    /// frame, `detected` where a keypoint shows the point, `refined` where the patches
    /// placed it, `carried` where the homography alone did, `lost` once at the end of a
    /// track); default: stdout.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let points = read_points_csv(&args.points)?;
    let Chain { options, model, mut config, .. } = args.chain.chain()?;
    let start_us = args.start_us.unwrap_or(i64::MIN);
    config.given = Some(GivenPoints { start_us, points: points.clone() });
    let mut out: Box<dyn Write> = match &args.out {
        Some(path) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("{}", path.display()))?,
        )),
        None => Box::new(std::io::stdout().lock()),
    };
    writeln!(out, "point,t_us,x,y,state")?;
    // Per point: the time it was lost, once followed.
    let (mut followed, mut lost_at) = (false, vec![None; points.len()]);
    let stats = replay(&args.chain.events, &options, model, &config, |result, _| {
        let t_us = result.features_t_us;
        let mut seen = vec![false; points.len()];
        let mut lines = String::new();
        for (i, p) in result.tracks.iter().filter_map(|p| p.given.map(|i| (i as usize, p))) {
            seen[i] = true;
            let state = match (p.keypoint, p.zncc) {
                (None, None) if p.missed_frames == 0 => "given",
                (Some(_), _) => "detected",
                (None, Some(z)) if z >= MIN_CARRY_ZNCC => "refined",
                _ => "carried",
            };
            lines += &format!("{i},{t_us},{:.3},{:.3},{state}\n", p.x, p.y);
        }
        followed |= seen.iter().any(|&s| s);
        for (i, lost) in lost_at.iter_mut().enumerate().filter(|(i, lost)| followed && !seen[*i] && lost.is_none()) {
            *lost = Some(t_us);
            lines += &format!("{i},{t_us},,,lost\n");
        }
        out.write_all(lines.as_bytes()).map_err(|e| e.to_string())
    })?;
    out.flush()?;
    drop(out);
    let lost: Vec<String> =
        lost_at.iter().enumerate().filter_map(|(i, t)| t.map(|t| format!("{i} at {:.3} s", t as f64 * 1e-6))).collect();
    match (followed, lost.is_empty()) {
        (false, _) => {
            eprintln!("warning: {}: no frame at or after the start to follow the points from", args.points.display())
        }
        (true, true) => eprintln!("note: all {} points followed to the end", points.len()),
        (true, false) => eprintln!(
            "note: {} of {} points followed to the end; lost: {}",
            points.len() - lost.len(),
            points.len(),
            lost.join(", ")
        ),
    }
    args.chain.report(&config, &stats)
}
