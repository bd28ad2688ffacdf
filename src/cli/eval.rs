//! `eventpoint eval`: evaluation protocols.

use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::SensorSize;
use eventpoint::daemon::DaemonConfig;
use eventpoint::eval::baseline::{Baseline, CvWorker};
use eventpoint::eval::planar::{Method, PlanarProtocol, evaluate, markdown_table};
use eventpoint::eval::rpg::pictures;
use eventpoint::eval::track::{MotionKind, TrackProtocol};
use eventpoint::features::pair::PairParams;
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::sim::{SceneConfig, TextureSource};

/// Arguments of `eventpoint eval`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    protocol: Protocol,
}

#[derive(clap::Subcommand)]
enum Protocol {
    /// The paper's planar protocol (gaps 25/50/100 ms, Δt = 10 ms) on simulated scenes.
    Planar(PlanarArgs),
    /// Pictures of keypoints and matches on the real RPG slices (no ground truth).
    Rpg(RpgArgs),
    /// The daemon itself (its config file, pacing, slicer, model, tracker) over simulated
    /// sequences; every published homography scored against the truth.
    Track(TrackArgs),
    /// Feature age of the daemon's tracks on the same sequences as `track`: how long a
    /// track seeded at the first frame's keypoints stays within 5 (and 3) px of its point,
    /// over the time the point stays in view (the Event Camera / EDS benchmark's measure).
    Tracks(TrackArgs),
    /// The paper's stereo protocol on DSEC sequences (Sec. 4.2): left ↔ right matches
    /// scored by the ground-truth disparity at σ = 3, 6, 9 px. Needs the `dsec` feature.
    Dsec(DsecArgs),
    /// The paper's N-Caltech101 protocol (Sec. 4.3): two recordings of an object matched,
    /// DART's IOU matching score of the matches against the object contours.
    Ncaltech(NcaltechArgs),
    /// The noise filters on simulated streams with every noise event labelled: noise
    /// removed, signal kept and speed, beside dv-processing's background-activity filter.
    Denoise(DenoiseArgs),
}

/// Arguments of `eventpoint eval denoise`.
#[derive(clap::Args)]
struct DenoiseArgs {
    /// Textures: procedural kinds or image files.
    #[arg(long, num_args = 1.., default_value = "blobs")]
    texture: Vec<String>,
    /// Kinds of motion.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "translation,rotation,zoom,mixed")]
    motion: Vec<MotionKind>,
    /// Peak speed, pixels per second.
    #[arg(long, default_value_t = 450.0)]
    speed: f64,
    /// Background activity levels, events per pixel per second.
    #[arg(long, value_delimiter = ',', default_value = "1,3,10")]
    noise_hz: Vec<f64>,
    /// Hot pixels per stream.
    #[arg(long, default_value_t = 100)]
    hot_pixels: usize,
    /// Each hot pixel's rate, events per second.
    #[arg(long, default_value_t = 2000.0)]
    hot_rate_hz: f64,
    /// The background-activity window (ours and dv-processing's), µs.
    #[arg(long, default_value_t = 2000)]
    background_window_us: u32,
    /// The refractory period scored, µs.
    #[arg(long, default_value_t = 1000)]
    refractory_us: u32,
    /// Sensor size.
    #[arg(long, default_value = "480x360")]
    sensor: SensorSize,
    /// Length of each stream, milliseconds (hot pixels are learnt over the first second).
    #[arg(long, default_value_t = 3000)]
    duration_ms: i64,
    /// Scene seed of the first stream.
    #[arg(long, default_value_t = 9000)]
    seed: u64,
    /// Leave dv-processing out.
    #[arg(long)]
    no_dv_processing: bool,
    /// Folder for `denoise.md` and `denoise.json`.
    #[arg(long, default_value = "out/eval/denoise")]
    out: PathBuf,
}

/// Arguments of `eventpoint eval ncaltech`.
#[derive(clap::Args)]
struct NcaltechArgs {
    /// The folder holding `Caltech101/<category>/image_NNNN.bin` and
    /// `Caltech101_annotations/`, as N-Caltech101 is distributed or as `eventpoint
    /// simulate --ncaltech` writes it (or that `Caltech101` folder itself).
    root: PathBuf,
    #[command(flatten)]
    methods: Methods,
    /// Each frame's window, ms: one frame about the middle of each saccade.
    #[arg(long, default_value_t = 50.0)]
    window_ms: f64,
    /// Samples used per category, from the first (the paper: up to 50), paired in order.
    #[arg(long, default_value_t = 50)]
    max_per_category: usize,
    /// Leave every method's matches where its detector put them (no patch refinement).
    #[arg(long)]
    no_refine: bool,
    /// Folder for `ncaltech.md` and `ncaltech.json`.
    #[arg(long, default_value = "out/eval/ncaltech")]
    out: PathBuf,
}

/// Arguments of `eventpoint eval dsec`.
#[derive(clap::Args)]
struct DsecArgs {
    /// DSEC sequence folders (events/{left,right}/{events,rectify_map}.h5,
    /// calibration/cam_to_cam.yaml, disparity/{event/*.png,timestamps.txt}), as DSEC
    /// distributes them or as `eventpoint simulate --stereo` writes them.
    #[arg(required = true, num_args = 1..)]
    sequences: Vec<PathBuf>,
    #[command(flatten)]
    methods: Methods,
    /// Each frame's window before its disparity time, ms (the paper: 50).
    #[arg(long, default_value_t = 50.0)]
    window_ms: f64,
    /// At most this many disparity times per sequence, spread evenly (0: all).
    #[arg(long, default_value_t = 0)]
    max_frames: usize,
    /// Leave every method's matches where its detector put them (no patch refinement).
    #[arg(long)]
    no_refine: bool,
    /// Rectified matching: candidates within this many pixels of a keypoint's row, at a
    /// disparity from 0 to half the width (0: match over the whole frame).
    #[arg(long, default_value_t = 2.0)]
    row_band_px: f32,
    /// Keypoints nearer the frame's edge are not used, pixels (every method's; the
    /// detector's own border is 4).
    #[arg(long, default_value_t = eventpoint::features::keypoints::STEREO_BORDER_PX)]
    border_px: usize,
    /// Folder for `dsec.md` and `dsec.json`.
    #[arg(long, default_value = "out/eval/dsec")]
    out: PathBuf,
}

/// Arguments of `eventpoint eval track`.
#[derive(clap::Args)]
struct TrackArgs {
    /// The daemon's configuration (its source, recording and zenoh are replaced by the
    /// sequences, nothing and off).
    #[arg(long, default_value = "config/default.toml")]
    config: PathBuf,
    /// Model instead of the configuration's `inference.model`.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Time between frames instead of the configuration's `slicer.period_ms`.
    #[arg(long)]
    period_ms: Option<f64>,
    /// Frames per second of wall time: each sequence replayed slower or faster than real
    /// time so that the daemon publishes at this rate whatever the period (e.g. 20 with
    /// `--period-ms 25`: half speed); default: the configuration's `source.speed`.
    #[arg(long)]
    frames_per_s: Option<f64>,
    /// Also follow given points (`[tracker] points`): a grid this many pixels apart,
    /// from the first frame; `eval tracks` scores how many stay within 3 px of the truth
    /// to the end.
    #[arg(long)]
    given_grid_px: Option<f32>,
    /// Classical methods on the windows the daemon published, each to the previous one:
    /// OpenCV's on the Tencode frames (ecc: dense alignment, no matches), the event-corner
    /// detectors on the events; `eval tracks` takes klt (pyramidal Lucas–Kanade from the
    /// daemon's first-frame keypoints on the same frames), the baseline of its tracks.
    #[arg(long, value_enum, value_delimiter = ',')]
    baselines: Vec<Baseline>,
    /// Textures: procedural kinds or image files (e.g. `out/textures/*.png` from
    /// `tools/eval-textures`); default: blobs, the procedural kind no training uses.
    #[arg(long, num_args = 1.., default_value = "blobs")]
    texture: Vec<String>,
    /// Also score `eventpoint match` on the published windows, each to the one before
    /// (the daemon's model and tracker settings, through the slicer's steps between them,
    /// with no motion from before): method `match` in the tables.
    #[arg(long = "match")]
    score_match: bool,
    /// Kinds of motion.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "translation,rotation,zoom,mixed")]
    motion: Vec<MotionKind>,
    /// Peak speeds, pixels per second.
    #[arg(long, value_delimiter = ',', default_value = "250,450,700")]
    speed: Vec<f64>,
    /// Sensor size.
    #[arg(long, default_value = "480x360")]
    sensor: SensorSize,
    /// Length of each sequence, milliseconds.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(i64).range(100..))]
    duration_ms: i64,
    /// Scene seed of the first sequence (the next ones count up).
    #[arg(long, default_value_t = 9000)]
    seed: u64,
    /// Correct-match threshold of the precision measure, pixels.
    #[arg(long, default_value_t = 3.0)]
    precision_px: f64,
    /// The sensor's background activity, events per pixel per second.
    #[arg(long, default_value_t = eventpoint::sim::CameraConfig::default().noise_rate_hz)]
    noise_hz: f64,
    /// Folder for `track.md`, `track.json`, the chart `track.svg` and the scratch sequence.
    #[arg(long, default_value = "out/eval/track")]
    out: PathBuf,
}

/// Arguments of `eventpoint eval rpg`.
#[derive(clap::Args)]
struct RpgArgs {
    #[command(flatten)]
    methods: Methods,
    /// Folder of `<scene>/events.txt` slices.
    #[arg(long, default_value = "../shared/data/real/rpg_ecd")]
    data: PathBuf,
    /// Folder for the pictures and `rpg.json`.
    #[arg(long, default_value = "out/eval/rpg")]
    out: PathBuf,
}

/// Which methods `eval planar`, `eval rpg` and `eval dsec` run, side by side on the same
/// frames.
#[derive(clap::Args)]
struct Methods {
    /// Models to run (ONNX; default: the shipped model, built into the binary); each is
    /// a row group of the tables.
    #[arg(long, num_args = 1..)]
    model: Vec<PathBuf>,
    /// Run no model when no `--model` is given (baselines only).
    #[arg(long, conflicts_with = "model")]
    no_model: bool,
    /// Classical baselines on the same windows: OpenCV's (orb, sift; ecc for the
    /// homography protocols) on the Tencode frames, the event-corner detectors (evharris,
    /// evfast, arcstar, luvharris) on the events, described by ORB on the time surface.
    #[arg(long, value_enum, value_delimiter = ',')]
    baselines: Vec<Baseline>,
}

impl Methods {
    /// The models to run, each with its name in the tables; an error when nothing would run.
    fn models(&self) -> Result<Vec<(Model, String)>> {
        if self.no_model && self.baselines.is_empty() {
            anyhow::bail!("nothing to run: --no-model needs --baselines");
        }
        models_to_run(&self.model, self.no_model)
    }

    /// An error for a dense baseline, which a protocol scoring matches cannot use.
    fn only_matching_baselines(&self) -> Result<()> {
        if let Some(b) = self.baselines.iter().find(|b| b.is_dense()) {
            anyhow::bail!("{} aligns whole frames by a homography and has no matches to score", b.name());
        }
        Ok(())
    }
}

/// Arguments of `eventpoint eval planar`.
#[derive(clap::Args)]
struct PlanarArgs {
    #[command(flatten)]
    methods: Methods,
    /// Scene file (TOML, as for `simulate --config`); default: 320x240 shapes.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Textures instead of the scene file's: procedural kinds or image files; the
    /// sequences run on each in turn and the table averages over all.
    #[arg(long, num_args = 1..)]
    texture: Vec<String>,
    /// Detector threshold τ for every model (default: each model's own, else 0.015).
    #[arg(long)]
    threshold: Option<f32>,
    /// Sensor size instead of the scene file's.
    #[arg(long)]
    sensor: Option<SensorSize>,
    /// Non-maximum suppression radius for every model, pixels (default: 4).
    #[arg(long)]
    nms_radius: Option<usize>,
    /// Correct-match threshold of the precision measure, pixels (the paper: 3).
    #[arg(long, default_value_t = 3.0)]
    precision_px: f64,
    /// Lowe's ratio test on every method's matches (best / second-best distance below
    /// this); default: mutual nearest neighbours only.
    #[arg(long)]
    ratio: Option<f32>,
    /// Leave every method's matches where its detector put them (no patch refinement
    /// before the homography; see `features::refine`).
    #[arg(long)]
    no_refine: bool,
    /// Half the side of the refinement's patches, pixels of the level compared
    /// (default: 16, 33×33; see `features::refine`).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..))]
    refine_patch_radius: Option<u16>,
    /// Farthest refinement moves a match along each axis, half-resolution pixels
    /// (default: 3, so 6 frame pixels; at most 6).
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=eventpoint::features::refine::MAX_SEARCH_RADIUS as i64))]
    refine_search_radius: Option<u16>,
    /// Number of sequences per texture (seeds scene.seed, scene.seed + 1, ...).
    #[arg(long, default_value_t = 3)]
    sequences: usize,
    /// Folder for `planar.md`, `planar.json` and the chart `planar.svg`.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
}

impl PlanarArgs {
    /// `params` with the matching and refinement options every method shares.
    fn matching(&self, mut params: PairParams) -> PairParams {
        params.matching.ratio = self.ratio;
        if let Some(refine) = params.refine.as_mut() {
            refine.patch_radius = self.refine_patch_radius.map_or(refine.patch_radius, usize::from);
            refine.search_radius = self.refine_search_radius.map_or(refine.search_radius, usize::from);
        }
        if self.no_refine {
            params.refine = None;
        }
        params
    }
}

pub fn run(args: Args) -> Result<()> {
    match args.protocol {
        Protocol::Planar(a) => planar(a),
        Protocol::Rpg(a) => rpg(a),
        Protocol::Track(a) => track(a, false),
        Protocol::Tracks(a) => track(a, true),
        Protocol::Dsec(a) => dsec(a),
        Protocol::Ncaltech(a) => ncaltech(a),
        Protocol::Denoise(a) => denoise(a),
    }
}

#[cfg(not(feature = "dsec"))]
fn dsec(_args: DsecArgs) -> Result<()> {
    anyhow::bail!("DSEC sequences are HDF5: build with `--features dsec` (scripts/setup installs libhdf5-dev)")
}

#[cfg(feature = "dsec")]
fn dsec(args: DsecArgs) -> Result<()> {
    use eventpoint::eval::dsec::{DsecProtocol, evaluate, markdown_table};
    use eventpoint::formats::dsec_stereo::StereoSequence;
    args.methods.only_matching_baselines()?;
    let sequences: Vec<StereoSequence> =
        args.sequences.iter().map(|dir| StereoSequence::open(dir)).collect::<Result<_, _>>()?;
    let protocol = DsecProtocol {
        window_ms: args.window_ms,
        max_frames: args.max_frames,
        row_band_px: (args.row_band_px > 0.0).then_some(args.row_band_px),
        border_px: args.border_px,
    };
    let bar = progress_bar("frame pairs");
    let mut results = Vec::new();
    for_each_method(&args.methods, args.no_refine, |name, method, params| {
        for sequence in &sequences {
            bar.set_message(format!("{name} on {}", sequence.dir.display()));
            let result = evaluate(method, sequence, &protocol, params, advance(&bar))?;
            results.push((name.to_string(), result));
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    let rows: Vec<_> = results.iter().map(|(m, r)| (m.clone(), r.summary.clone())).collect();
    let json: Vec<_> = results
        .iter()
        .map(|(m, r)| serde_json::json!({"method": m, "protocol": protocol, "summary": r.summary, "pairs": r.pairs}))
        .collect();
    save_results(&args.out, "dsec", &markdown_table(&rows), &json)
}

/// Prints `table` and saves it as `out/<stem>.md`, beside `json` as `out/<stem>.json`.
fn save_results(out: &std::path::Path, stem: &str, table: &str, json: &[serde_json::Value]) -> Result<()> {
    print!("{table}");
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join(format!("{stem}.md")), table)?;
    std::fs::write(out.join(format!("{stem}.json")), serde_json::to_string_pretty(json)?)?;
    println!("saved {}", out.join(format!("{stem}.{{md,json}}")).display());
    Ok(())
}

/// A progress bar counting `what`, with a message of what runs.
fn progress_bar(what: &str) -> indicatif::ProgressBar {
    let template = format!("{{bar:30}} {{pos}}/{{len}} {what}, {{elapsed}} {{msg}}");
    // Cleared however it ends, so that an error is printed on a line of its own.
    indicatif::ProgressBar::new(0)
        .with_style(indicatif::ProgressStyle::with_template(&template).expect("template"))
        .with_finish(indicatif::ProgressFinish::AndClear)
}

/// A protocol's progress callback (done, total) moving `bar`.
fn advance(bar: &indicatif::ProgressBar) -> impl FnMut(usize, usize) + '_ {
    move |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    }
}

/// Runs `each` with every model of `methods`, then every baseline (on one OpenCV
/// worker), each with its own matching parameters (without refinement if `no_refine`).
fn for_each_method(
    methods: &Methods,
    no_refine: bool,
    mut each: impl FnMut(&str, &mut Method, &PairParams) -> Result<()>,
) -> Result<()> {
    let own_params = |mut params: PairParams| {
        if no_refine {
            params.refine = None;
        }
        params
    };
    for (mut model, name) in methods.models()? {
        let params = own_params(PairParams::for_model(model.info()));
        each(&name, &mut Method::Model(&mut model), &params)?;
    }
    if !methods.baselines.is_empty() {
        let mut worker = CvWorker::start()?;
        for b in &methods.baselines {
            each(b.name(), &mut Method::Baseline(*b, &mut worker), &own_params(PairParams::default()))?;
        }
    }
    Ok(())
}

/// `eval ncaltech`.
fn ncaltech(args: NcaltechArgs) -> Result<()> {
    use eventpoint::eval::ncaltech::{Dataset, NcaltechProtocol, evaluate, markdown_table};
    args.methods.only_matching_baselines()?;
    let dataset = Dataset::open(&args.root)?;
    let protocol = NcaltechProtocol { window_ms: args.window_ms, max_per_category: args.max_per_category };
    let bar = progress_bar("sample pairs");
    let mut results = Vec::new();
    for_each_method(&args.methods, args.no_refine, |name, method, params| {
        bar.set_message(name.to_string());
        let result = evaluate(method, &dataset, &protocol, params, advance(&bar))?;
        results.push((name.to_string(), result));
        Ok(())
    })?;
    bar.finish_and_clear();
    let rows: Vec<_> = results.iter().map(|(m, r)| (m.clone(), r.summary.clone())).collect();
    let json: Vec<_> = results
        .iter()
        .map(|(m, r)| serde_json::json!({"method": m, "protocol": protocol, "summary": r.summary, "pairs": r.pairs}))
        .collect();
    save_results(&args.out, "ncaltech", &markdown_table(&rows), &json)
}

/// Textures named on the command line: procedural kinds, else image files.
fn denoise(args: DenoiseArgs) -> Result<()> {
    use eventpoint::eval::denoise::{DenoiseProtocol, evaluate, markdown};
    let protocol = DenoiseProtocol {
        sensor: args.sensor,
        textures: textures(&args.texture),
        motions: args.motion,
        speed_px_s: args.speed,
        duration_ms: args.duration_ms,
        noise_hz: args.noise_hz,
        hot_pixels: args.hot_pixels,
        hot_rate_hz: args.hot_rate_hz,
        background_window_us: args.background_window_us,
        refractory_us: args.refractory_us,
        seed: args.seed,
        dv_processing: !args.no_dv_processing,
    };
    let rows = evaluate(&protocol, &args.out)?;
    let json: Vec<_> = rows.iter().map(|r| serde_json::to_value(r).expect("row")).collect();
    save_results(&args.out, "denoise", &markdown(&rows, &protocol), &json)
}

fn textures(names: &[String]) -> Vec<TextureSource> {
    names.iter().map(|t| TextureSource::from_name(t)).collect()
}

/// A grid of points `spacing_px` apart over `sensor` (half a spacing from its borders),
/// written as `given_points.csv` in `out` for `[tracker] points`: its path.
fn given_grid(out: &std::path::Path, sensor: SensorSize, spacing_px: f32) -> Result<PathBuf> {
    anyhow::ensure!(spacing_px >= 1.0, "--given-grid-px must be at least 1");
    let along = |n: u16| (0..).map(move |k| (k as f32 + 0.5) * spacing_px).take_while(move |&v| v < n as f32);
    let mut csv = String::from("x,y\n");
    for y in along(sensor.height) {
        for x in along(sensor.width) {
            csv += &format!("{x},{y}\n");
        }
    }
    std::fs::create_dir_all(out)?;
    let path = out.join("given_points.csv");
    std::fs::write(&path, csv).with_context(|| format!("{}", path.display()))?;
    Ok(path)
}

/// `eval track`, or with `feature_age` `eval tracks` (the same runs, the tracks' table).
fn track(args: TrackArgs, feature_age: bool) -> Result<()> {
    let mut config = DaemonConfig::from_file(&args.config).map_err(anyhow::Error::msg)?;
    if let Some(model) = &args.model {
        config.inference.model = Some(model.clone());
    }
    if let Some(period_ms) = args.period_ms {
        anyhow::ensure!(period_ms > 0.0, "--period-ms must be positive");
        config.slicer.period_ms = period_ms;
    }
    if let Some(frames_per_s) = args.frames_per_s {
        anyhow::ensure!(frames_per_s > 0.0, "--frames-per-s must be positive");
        config.source.speed = eventpoint::daemon::config::Speed::Factor(frames_per_s * config.slicer.period_ms / 1e3);
    }
    if let Some(spacing_px) = args.given_grid_px {
        config.tracker.points = Some(given_grid(&args.out, args.sensor, spacing_px)?);
        config.tracker.points_start_us = i64::MIN;
    }
    if let Some(model) = &config.inference.model {
        anyhow::ensure!(
            model.is_file(),
            "{}: inference.model {} is not a file",
            args.config.display(),
            model.display()
        );
    }
    let textures = textures(&args.texture);
    for t in &textures {
        if let TextureSource::Image(p) = t {
            anyhow::ensure!(
                p.is_file(),
                "texture {}: no such file (tools/eval-textures fetches the evaluation photos)",
                p.display()
            );
        }
    }
    let protocol = TrackProtocol {
        sensor: args.sensor,
        textures,
        motions: args.motion.clone(),
        speeds_px_s: args.speed.clone(),
        duration_ms: args.duration_ms,
        seed: args.seed,
        precision_px: args.precision_px,
        score_match: args.score_match,
        noise_hz: args.noise_hz,
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let scratch = args.out.join("sequence.raw");
    let total = protocol.textures.len() * protocol.motions.len() * protocol.speeds_px_s.len();
    let bar = indicatif::ProgressBar::new(total as u64)
        .with_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} sequences, {elapsed} {msg}")
                .expect("template"),
        )
        .with_finish(indicatif::ProgressFinish::AndClear);
    if !feature_age && let Some(b) = args.baselines.iter().find(|b| b.is_tracker()) {
        anyhow::bail!(
            "--baselines {}: it follows points, not frame pairs; it is a baseline of `eval tracks`",
            b.name()
        );
    }
    let mut worker = if args.baselines.is_empty() { None } else { Some(CvWorker::start()?) };
    let baselines = worker.as_mut().map(|w| (args.baselines.as_slice(), w));
    let result = eventpoint::eval::track::evaluate(&config, &protocol, &scratch, baselines, |_, record| {
        bar.set_message(format!(
            "last: {} {} px/s, {} frames, {} dropped",
            record.motion.name(),
            record.speed_px_s,
            record.daemon.frames,
            record.daemon.dropped_overload
        ));
        bar.inc(1);
    });
    bar.finish_and_clear();
    let _ = std::fs::remove_file(&scratch);
    let result = result?;
    if feature_age {
        let mut table = eventpoint::eval::feature_age::markdown(&result.sequences, |r| r.feature_age.clone());
        if result.sequences.iter().any(|r| r.klt_feature_age.is_some()) {
            let klt = eventpoint::eval::feature_age::markdown(&result.sequences, |r| {
                r.klt_feature_age.clone().unwrap_or_default()
            });
            table +=
                &format!("\n## KLT (OpenCV pyramidal Lucas–Kanade) from the same seeds on the same frames\n\n{klt}");
        }
        print!("{table}");
        std::fs::write(args.out.join("tracks.md"), &table)?;
        let ages: Vec<_> = result
            .sequences
            .iter()
            .map(|r| (r.texture.name(), r.motion, r.speed_px_s, &r.feature_age, &r.klt_feature_age))
            .collect();
        std::fs::write(args.out.join("tracks.json"), serde_json::to_string_pretty(&ages)?)?;
        let svg = eventpoint::eval::plot::tracks_svg(&result.sequences).map_err(anyhow::Error::msg)?;
        std::fs::write(args.out.join("tracks.svg"), svg)?;
        println!("saved {}", args.out.join("tracks.{md,json,svg}").display());
        return Ok(());
    }
    let table = eventpoint::eval::track_summary::markdown(&result, args.precision_px);
    print!("{table}");
    std::fs::write(args.out.join("track.md"), &table)?;
    std::fs::write(args.out.join("track.json"), serde_json::to_string_pretty(&result)?)?;
    let svg = eventpoint::eval::plot::track_svg(&result, args.precision_px).map_err(anyhow::Error::msg)?;
    std::fs::write(args.out.join("track.svg"), svg)?;
    println!("saved {}", args.out.join("track.{md,json,svg}").display());
    Ok(())
}

/// The models an evaluation runs, each with its name in the tables: those of `--model`,
/// else the shipped one (named `eventpoint`, as its file) unless `no_model`.
fn models_to_run(paths: &[PathBuf], no_model: bool) -> Result<Vec<(Model, String)>> {
    // A model's file name, or for a training run's `model.onnx` its run folder's.
    let name = |path: &std::path::Path| {
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
        let run = path.parent().and_then(|p| p.file_name()).and_then(|s| s.to_str());
        match (stem, run) {
            ("model", Some(run)) => run.to_string(),
            _ => stem.to_string(),
        }
    };
    if paths.is_empty() {
        if no_model {
            return Ok(Vec::new());
        }
        let (model, _) = Model::load_or_shipped(None, SessionOptions::default())?;
        return Ok(vec![(model, "eventpoint".to_string())]);
    }
    paths.iter().map(|path| Ok((Model::load(path, SessionOptions::default())?, name(path)))).collect()
}

fn planar(args: PlanarArgs) -> Result<()> {
    let mut scene = match &args.scene {
        Some(p) => SceneConfig::from_toml_file(p)?,
        None => SceneConfig::default(),
    };
    if let Some(s) = args.sensor {
        scene.sensor = s;
    }
    let mut protocol = PlanarProtocol::paper(scene, args.sequences);
    protocol.precision_px = args.precision_px;
    protocol.textures = textures(&args.texture);
    let params = args.matching(PairParams::default());
    let mut results = Vec::new();
    for (mut model, name) in args.methods.models()? {
        let mut params = args.matching(PairParams::for_model(model.info()));
        if let Some(r) = args.nms_radius {
            params.detector.nms_radius = r;
        }
        if let Some(t) = args.threshold {
            params.detector.threshold = t;
        }
        results.push((name, evaluate(&mut Method::Model(&mut model), &protocol, &params)?));
    }
    if !args.methods.baselines.is_empty() {
        let mut worker = CvWorker::start()?;
        for b in &args.methods.baselines {
            results.push((b.name().to_string(), evaluate(&mut Method::Baseline(*b, &mut worker), &protocol, &params)?));
        }
    }
    let rows: Vec<_> = results.iter().map(|(m, r)| (m.clone(), r.gaps.clone())).collect();
    let table = markdown_table(&rows, protocol.precision_px);
    print!("{table}");
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("planar.md"), &table)?;
    let json: Vec<_> =
        results.iter().map(|(m, r)| serde_json::json!({"method": m, "gaps": r.gaps, "pairs": r.pairs})).collect();
    std::fs::write(args.out.join("planar.json"), serde_json::to_string_pretty(&json)?)?;
    let svg = eventpoint::eval::plot::planar_svg(&rows, protocol.precision_px).map_err(anyhow::Error::msg)?;
    std::fs::write(args.out.join("planar.svg"), svg)?;
    println!("saved {}", args.out.join("planar.{md,json,svg}").display());
    Ok(())
}

fn rpg(args: RpgArgs) -> Result<()> {
    let models = args.methods.models()?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let params = PairParams::default();
    let mut all = Vec::new();
    for (mut model, tag) in models {
        let own = PairParams::for_model(model.info());
        all.push((tag.clone(), pictures(&mut Method::Model(&mut model), &tag, &args.data, &args.out, &own)?));
    }
    if !args.methods.baselines.is_empty() {
        let mut worker = CvWorker::start()?;
        for b in &args.methods.baselines {
            all.push((
                b.name().to_string(),
                pictures(&mut Method::Baseline(*b, &mut worker), b.name(), &args.data, &args.out, &params)?,
            ));
        }
    }
    println!("| method | scene | window ms | keypoints | matches | inliers |\n|---|---|---|---|---|---|");
    for (method, results) in &all {
        for r in results {
            println!(
                "| {method} | {} | {:.1} | {} / {} | {} | {} |",
                r.scene,
                r.window_us as f64 / 1e3,
                r.keypoints[0],
                r.keypoints[1],
                r.matches,
                r.inliers
            );
        }
    }
    let json: Vec<_> = all.iter().map(|(m, r)| serde_json::json!({"method": m, "slices": r})).collect();
    std::fs::write(args.out.join("rpg.json"), serde_json::to_string_pretty(&json)?)?;
    println!("saved pictures and rpg.json in {}", args.out.display());
    Ok(())
}
