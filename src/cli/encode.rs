//! `eventpoint encode`: a picture of the events of one time window.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use eventpoint::SensorSize;
use eventpoint::encode::triplet::{self, TripletSpec};
use eventpoint::encode::{EncodeParams, Representation, Window, encode};
use eventpoint::events::stats::StreamStats;
use eventpoint::formats::read_window;

use super::InputArgs;

/// Arguments of `eventpoint encode`.
#[derive(clap::Args)]
pub struct Args {
    /// The event file.
    file: PathBuf,
    /// Start of the window, seconds in the file's own clock (default: its first event).
    #[arg(long)]
    t: Option<f64>,
    /// Window length, milliseconds.
    #[arg(long, default_value_t = 10.0)]
    window_ms: f64,
    /// Representation.
    #[arg(long, value_enum, default_value_t = Representation::Tencode)]
    repr: Representation,
    /// Decay constant of `time-surface-exp`, milliseconds.
    #[arg(long, default_value_t = 10.0)]
    tau_ms: f64,
    /// Instead: the three Tencode frames F_h, F_m, F_l centred on T (Sec. 3.2), with these
    /// lengths in ms, written as OUT with `_h`, `_m`, `_l` before the extension.
    #[arg(long, value_delimiter = ',', value_name = "H,M,L")]
    triplet_ms: Option<Vec<f64>>,
    /// Output PNG.
    #[arg(long, short)]
    out: PathBuf,
    #[command(flatten)]
    input: InputArgs,
}

fn us(seconds: f64) -> i64 {
    (seconds * 1e6).round() as i64
}

pub fn run(args: Args) -> Result<()> {
    if !(args.window_ms > 0.0) {
        bail!("--window-ms must be positive");
    }
    if args.triplet_ms.as_ref().is_some_and(|l| l.len() != 3) {
        bail!("--triplet-ms takes three lengths, H,M,L");
    }
    let options = args.input.options();
    let t_start = match args.t {
        Some(t) => us(t),
        None => first_timestamp(&args.file, &options)?,
    };
    let (span_before, span_after) = match &args.triplet_ms {
        Some(l) => {
            let longest = us(l.iter().copied().fold(0.0, f64::max) * 1e-3);
            (longest / 2 + 1, longest / 2 + 1)
        }
        None => (0, us(args.window_ms * 1e-3)),
    };
    let (events, sensor) = read_window(&args.file, &options, t_start - span_before, t_start + span_after)?;
    let sensor = match sensor {
        Some(s) => s,
        None => {
            infer_sensor(&events).context("the file gives no sensor size and the window has no event; give --sensor")?
        }
    };
    if events.is_empty() {
        eprintln!("warning: no events in the window; the picture is empty");
    }
    match &args.triplet_ms {
        Some(l) => {
            let spec = TripletSpec { high_us: us(l[0] * 1e-3), mid_us: us(l[1] * 1e-3), low_us: us(l[2] * 1e-3) };
            spec.validate().map_err(anyhow::Error::msg)?;
            let frames =
                triplet::encode(&events, t_start, &spec, eventpoint::encode::NetworkInput::TencodeGray, sensor);
            for (frame, tag) in frames.iter().zip(["h", "m", "l"]) {
                let path = suffixed(&args.out, tag);
                frame.save_png(&path).with_context(|| format!("writing {}", path.display()))?;
                println!("{}", path.display());
            }
        }
        None => {
            let window = Window::starting_at(t_start, us(args.window_ms * 1e-3));
            let params = EncodeParams { decay_tau_us: args.tau_ms * 1e3 };
            let frame = encode(args.repr, &events, window, sensor, &params);
            frame.save_png(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
            println!("{} ({} events, {sensor})", args.out.display(), events.len());
        }
    }
    Ok(())
}

/// Timestamp of the file's first event.
fn first_timestamp(path: &std::path::Path, options: &eventpoint::formats::ReadOptions) -> Result<i64> {
    let mut reader = eventpoint::formats::EventReader::open(path, options)?;
    let mut batch = eventpoint::EventBatch::default();
    if !reader.next_batch(&mut batch)? {
        bail!("{}: the file holds no events", path.display());
    }
    Ok(batch.t_us[0])
}

/// The smallest sensor holding every event.
fn infer_sensor(events: &eventpoint::EventBatch) -> Option<SensorSize> {
    let s = StreamStats::of(events);
    let (x, y) = (s.x_range?, s.y_range?);
    Some(SensorSize::new(x.1.saturating_add(1), y.1.saturating_add(1)))
}

/// `out.png` with `tag` → `out_tag.png`.
fn suffixed(path: &std::path::Path, tag: &str) -> PathBuf {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("frame");
    let ext = path.extension().and_then(|s| s.to_str()).unwrap_or("png");
    path.with_file_name(format!("{stem}_{tag}.{ext}"))
}
