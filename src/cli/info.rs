//! `eventpoint info`: what an event file holds.

use std::path::PathBuf;

use anyhow::Result;
use eventpoint::events::Trigger;
use eventpoint::events::stats::StreamStats;
use eventpoint::formats::{DecodeReport, EventReader, Format};
use eventpoint::{EventBatch, SensorSize};
use serde::Serialize;

use super::InputArgs;

/// Arguments of `eventpoint info`.
#[derive(clap::Args)]
pub struct Args {
    /// The event file.
    file: PathBuf,
    #[command(flatten)]
    input: InputArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Everything `info` reports.
#[derive(Serialize)]
struct Info {
    file: PathBuf,
    bytes: u64,
    format: Format,
    sensor: Option<SensorSize>,
    #[serde(flatten)]
    stats: StreamStats,
    span_s: f64,
    rate_ev_s: f64,
    on_fraction: f64,
    monotonic: bool,
    /// External-trigger edges (formats that carry them apart from the CD events).
    triggers: TriggerStats,
    report: DecodeReport,
}

/// The trigger edges of a file, by input.
#[derive(Default, Serialize)]
struct TriggerStats {
    count: u64,
    first_us: Option<i64>,
    last_us: Option<i64>,
    /// Per trigger input: (rising, falling) edges.
    by_input: std::collections::BTreeMap<u16, (u64, u64)>,
}

impl TriggerStats {
    fn add(&mut self, edges: &[Trigger]) {
        for edge in edges {
            self.count += 1;
            self.first_us.get_or_insert(edge.t_us);
            self.last_us = Some(edge.t_us);
            let (rising, falling) = self.by_input.entry(edge.id).or_default();
            *if edge.rising { rising } else { falling } += 1;
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let bar = super::file_progress(&args.file);
    let mut reader = EventReader::open(&args.file, &args.input.options())?;
    let (mut stats, mut triggers) = (StreamStats::default(), TriggerStats::default());
    let mut batch = EventBatch::default();
    while reader.next_batch(&mut batch)? {
        stats.add(&batch);
        triggers.add(&reader.take_triggers());
        bar.set_position(reader.position());
    }
    bar.finish_and_clear();
    let info = Info {
        bytes: std::fs::metadata(&args.file)?.len(),
        file: args.file,
        format: reader.format(),
        sensor: reader.sensor(),
        span_s: stats.span_s(),
        rate_ev_s: stats.rate_ev_s(),
        on_fraction: stats.on_fraction(),
        monotonic: stats.time_backsteps == 0,
        triggers,
        report: reader.report(),
        stats,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        print_text(&info);
    }
    Ok(())
}

fn print_text(i: &Info) {
    let opt = |v: Option<i64>| v.map_or("-".to_string(), |t| t.to_string());
    println!("file       {} ({} bytes)", i.file.display(), i.bytes);
    println!("format     {}", i.format);
    println!("sensor     {}", i.sensor.map_or("unknown (give --sensor)".into(), |s| s.to_string()));
    println!("events     {}", i.stats.count);
    println!("time       {} .. {} us (span {:.6} s)", opt(i.stats.t_first_us), opt(i.stats.t_last_us), i.span_s);
    println!("rate       {:.3} Mev/s", i.rate_ev_s * 1e-6);
    println!(
        "polarity   ON {} ({:.1} %), OFF {}",
        i.stats.on_count,
        100.0 * i.on_fraction,
        i.stats.count - i.stats.on_count
    );
    if let (Some(x), Some(y)) = (i.stats.x_range, i.stats.y_range) {
        println!("x range    {}..{}", x.0, x.1);
        println!("y range    {}..{}", y.0, y.1);
    }
    if i.monotonic {
        println!("monotonic  yes");
    } else {
        println!("monotonic  no: {} backward steps, largest {} us", i.stats.time_backsteps, i.stats.max_backstep_us);
    }
    let r = &i.report;
    if r.out_of_sensor_dropped > 0 {
        println!("dropped    {} events outside the sensor", r.out_of_sensor_dropped);
    }
    if r.time_rollovers > 0 {
        println!("rollovers  {} timestamp counter wraps unwrapped", r.time_rollovers);
    }
    let t = &i.triggers;
    if t.count > 0 {
        let inputs: Vec<String> =
            t.by_input.iter().map(|(id, (up, down))| format!("input {id}: {up} rising, {down} falling")).collect();
        println!("triggers   {} edges, {} .. {} us ({})", t.count, opt(t.first_us), opt(t.last_us), inputs.join("; "));
    } else if r.trigger_events > 0 {
        println!("triggers   {} external-trigger events (counted; this format's are not decoded)", r.trigger_events);
    }
    for (kind, n) in &r.skipped {
        println!("skipped    {n} {kind}");
    }
}
