//! `eventpoint convert`: rewrite an event file in another format, streaming.

use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::EventBatch;
use eventpoint::formats::{EventReader, Format, open_writer};

use super::InputArgs;

/// Arguments of `eventpoint convert`.
#[derive(clap::Args)]
pub struct Args {
    /// The input event file.
    input: PathBuf,
    /// The file to write.
    output: PathBuf,
    /// Output format (default: from the output's extension; `.raw` means EVT3).
    #[arg(long, value_enum)]
    to: Option<Format>,
    #[command(flatten)]
    read: InputArgs,
}

/// The output format: asked for, or implied by the file name.
pub fn output_format(path: &std::path::Path, asked: Option<Format>) -> Result<Format> {
    if let Some(f) = asked {
        return Ok(f);
    }
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "raw" {
        return Ok(Format::Evt3);
    }
    Format::from_extension(path)
        .with_context(|| format!("{}: cannot tell the output format from the name; give --to", path.display()))
}

pub fn run(args: Args) -> Result<()> {
    let format = output_format(&args.output, args.to)?;
    let bar = super::file_progress(&args.input);
    let mut reader = EventReader::open(&args.input, &args.read.options())?;
    let mut writer = open_writer(&args.output, format, reader.sensor())?;
    let mut batch = EventBatch::default();
    let mut count = 0u64;
    while reader.next_batch(&mut batch)? {
        writer.write_batch(&batch)?;
        count += batch.len() as u64;
        bar.set_position(reader.position());
    }
    writer.finish()?;
    bar.finish_and_clear();
    println!(
        "{} ({}) -> {} ({}): {count} events",
        args.input.display(),
        reader.format(),
        args.output.display(),
        format
    );
    let report = reader.report();
    if report != Default::default() {
        println!("read report: {}", serde_json::to_string(&report)?);
    }
    Ok(())
}
