//! `eventpoint chart`: draws a chart again from the numbers a tool saved.

use std::path::PathBuf;

use anyhow::{Context, Result};

/// Arguments of `eventpoint chart`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    chart: Chart,
}

#[derive(clap::Subcommand)]
enum Chart {
    /// The loss curve of a training run's `loss.csv` (what `train` draws as `loss.svg`).
    Loss {
        /// The CSV.
        csv: PathBuf,
        /// The SVG to write (default: beside the CSV, `.svg` for `.csv`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

pub fn run(args: Args) -> Result<()> {
    match args.chart {
        Chart::Loss { csv, out } => {
            let out = out.unwrap_or_else(|| csv.with_extension("svg"));
            let svg = eventpoint::draw::charts::loss_svg(&csv)?;
            std::fs::write(&out, svg).with_context(|| format!("writing {}", out.display()))?;
            println!("saved {}", out.display());
            Ok(())
        }
    }
}
