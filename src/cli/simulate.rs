//! `eventpoint simulate`: events and ground truth of a textured plane under camera motion.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use eventpoint::SensorSize;
use eventpoint::formats::{Format, open_writer};
use eventpoint::sim::{CameraConfig, MotionConfig, Scene, SceneConfig, TextureSource};

/// Arguments of `eventpoint simulate`.
#[derive(clap::Args)]
pub struct Args {
    /// Where to write the events.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Output format (default: from the extension; `.raw` means EVT3).
    #[arg(long, value_enum)]
    pub to: Option<Format>,
    /// Scene from a TOML file (see `config/sim/`), instead of the scene options below
    /// (texture, sensor, t-start, seed, motion and camera).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Texture: polygons, stripes, checkerboard, blobs, shapes, or an image file.
    #[arg(long, default_value = "shapes")]
    pub texture: String,
    /// Sensor size.
    #[arg(long, default_value = "320x240")]
    pub sensor: SensorSize,
    /// Duration, milliseconds.
    #[arg(long, default_value_t = 1000)]
    pub duration_ms: i64,
    /// Timestamp of the first instant, microseconds.
    #[arg(long, default_value_t = 0)]
    pub t_start_us: i64,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Peak translation speed, pixels per second.
    #[arg(long, default_value_t = MotionConfig::default().speed_px_s)]
    pub speed_px_s: f64,
    /// Translation amplitude, fraction of the sensor's larger side.
    #[arg(long, default_value_t = MotionConfig::default().translation_amplitude)]
    pub translation: f64,
    /// Rotation amplitude, degrees.
    #[arg(long, default_value_t = MotionConfig::default().rotation_deg)]
    pub rotation_deg: f64,
    /// Zoom amplitude.
    #[arg(long, default_value_t = MotionConfig::default().zoom)]
    pub zoom: f64,
    /// Perspective amplitude.
    #[arg(long, default_value_t = MotionConfig::default().perspective)]
    pub perspective: f64,
    /// Contrast threshold (ON and OFF), log intensity.
    #[arg(long, default_value_t = CameraConfig::default().contrast_on)]
    pub contrast: f64,
    /// Per-pixel threshold mismatch (standard deviation).
    #[arg(long, default_value_t = CameraConfig::default().threshold_sigma)]
    pub threshold_sigma: f64,
    /// Refractory period, microseconds.
    #[arg(long, default_value_t = CameraConfig::default().refractory_us)]
    pub refractory_us: i64,
    /// Background-activity noise, events per pixel per second.
    #[arg(long, default_value_t = CameraConfig::default().noise_rate_hz)]
    pub noise_hz: f64,
    /// Ground-truth JSON (default: the output path with `.gt.json`).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Ground-truth sampling period, milliseconds.
    #[arg(long, default_value_t = 1.0)]
    pub gt_step_ms: f64,
    /// Also save the texture as a PNG here.
    #[arg(long)]
    pub texture_png: Option<PathBuf>,
    /// A stereo pair in DSEC's layout instead (`--out` is the sequence folder: events,
    /// rectification maps, calibration, exact disparity maps), for `eval dsec`. Needs
    /// the `dsec` feature.
    #[arg(long)]
    pub stereo: bool,
    #[cfg(feature = "dsec")]
    #[command(flatten)]
    pub rig: StereoArgs,
    /// N-Caltech101's layout instead (`--out` is the dataset's root: `Caltech101/`,
    /// `Caltech101_annotations/`): an ATIS-sized sensor's three saccades before pictures
    /// of objects with exact contours, in pairs of two views of each, for `eval ncaltech`.
    #[arg(long, conflicts_with = "stereo")]
    pub ncaltech: bool,
    #[command(flatten)]
    pub saccades: SaccadeArgs,
}

/// The recordings of `simulate --ncaltech`.
#[derive(clap::Args)]
pub struct SaccadeArgs {
    /// Object textures, one category each: procedural kinds or image files (default:
    /// blobs, the kind no training uses).
    #[arg(long, num_args = 1.., requires = "ncaltech")]
    pub objects: Vec<String>,
    /// Samples per category, in pairs (two views of one object).
    #[arg(long, default_value_t = 10, requires = "ncaltech")]
    pub samples_per_category: usize,
    /// Side of the saccades' triangle, pixels of image motion.
    #[arg(long, default_value_t = 10.0, requires = "ncaltech")]
    pub saccade_px: f64,
    /// Duration of each of the three saccades, ms.
    #[arg(long, default_value_t = 100.0, requires = "ncaltech")]
    pub saccade_ms: f64,
    /// What is behind the objects.
    #[arg(long, value_enum, default_value = "clutter", requires = "ncaltech")]
    pub background: eventpoint::sim::ncaltech::Background,
}

/// The stereo rig of `simulate --stereo`.
#[cfg(feature = "dsec")]
#[derive(clap::Args)]
pub struct StereoArgs {
    /// The plane the rig looks at.
    #[arg(long, value_enum, default_value = "fronto", requires = "stereo")]
    pub plane: eventpoint::sim::stereo::Plane,
    /// Lighting: dark scenes are dim and noisy, as the paper's night sequences.
    #[arg(long, value_enum, default_value = "bright", requires = "stereo")]
    pub lighting: eventpoint::sim::stereo::Lighting,
    /// Distance to the plane at the view's centre, metres.
    #[arg(long, default_value_t = 6.0, requires = "stereo")]
    pub depth_m: f64,
    /// Distance between the two cameras, metres (DSEC's: 0.6).
    #[arg(long, default_value_t = 0.6, requires = "stereo")]
    pub baseline_m: f64,
    /// Focal length, pixels (default: 0.875 × the sensor width, as DSEC's).
    #[arg(long, requires = "stereo")]
    pub focal_px: Option<f64>,
    /// Radial distortion k1 of the right camera, undone by its rectification map (0: none).
    #[arg(long, default_value_t = -0.05, requires = "stereo", allow_negative_numbers = true)]
    pub right_k1: f64,
    /// Disparity maps per second (DSEC: 10).
    #[arg(long, default_value_t = 10.0, requires = "stereo")]
    pub disparity_hz: f64,
}

impl Args {
    /// The scene these arguments describe.
    pub fn scene_config(&self) -> Result<SceneConfig> {
        if let Some(path) = &self.config {
            return Ok(SceneConfig::from_toml_file(path)?);
        }
        let texture = TextureSource::from_name(&self.texture);
        Ok(SceneConfig {
            sensor: self.sensor,
            texture,
            motion: MotionConfig {
                speed_px_s: self.speed_px_s,
                translation_amplitude: self.translation,
                rotation_deg: self.rotation_deg,
                zoom: self.zoom,
                perspective: self.perspective,
            },
            camera: CameraConfig {
                contrast_on: self.contrast,
                contrast_off: self.contrast,
                threshold_sigma: self.threshold_sigma,
                refractory_us: self.refractory_us,
                noise_rate_hz: self.noise_hz,
                ..CameraConfig::default()
            },
            seed: self.seed,
            t_start_us: self.t_start_us,
        })
    }
}

/// What a simulation produced, for the caller to print or save.
pub struct Outcome {
    pub scene: Scene,
    pub events: u64,
    pub wall_s: f64,
    pub gt_path: PathBuf,
}

/// Simulates in 10 ms pieces straight into the writer (constant memory) and saves the
/// ground truth.
pub fn simulate(args: &Args) -> Result<Outcome> {
    let format = super::convert::output_format(&args.out, args.to)?;
    let scene = Scene::new(args.scene_config()?)?;
    let sensor = scene.config.sensor;
    if let Some(p) = &args.texture_png {
        scene.texture.save_png(p).with_context(|| format!("writing {}", p.display()))?;
    }
    let duration_us = args.duration_ms.max(0) * 1000;
    let mut writer = open_writer(&args.out, format, Some(sensor))?;
    // Cleared however it ends, so that an error is printed on a line of its own.
    let bar = indicatif::ProgressBar::new(duration_us as u64).with_finish(indicatif::ProgressFinish::AndClear);
    let started = Instant::now();
    let mut events = 0u64;
    scene.simulate_into(duration_us, 10_000, |batch, t| {
        events += batch.len() as u64;
        bar.set_position((t - scene.config.t_start_us) as u64);
        writer.write_batch(batch)
    })?;
    writer.finish()?;
    let wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let gt_path = args.gt.clone().unwrap_or_else(|| {
        let mut p = args.out.clone().into_os_string();
        p.push(".gt.json");
        p.into()
    });
    let gt = scene.ground_truth(duration_us, (args.gt_step_ms * 1e3).round().max(1.0) as i64);
    std::fs::write(&gt_path, serde_json::to_vec(&gt)?).with_context(|| format!("writing {}", gt_path.display()))?;
    Ok(Outcome { scene, events, wall_s, gt_path })
}

/// `simulate --stereo`: the pair into a DSEC sequence folder.
#[cfg(feature = "dsec")]
fn stereo(args: &Args) -> Result<()> {
    use eventpoint::sim::stereo::{StereoConfig, simulate};
    let mut scene = args.scene_config()?;
    if args.texture == "shapes" && args.config.is_none() {
        // The planar default is the training's; the stereo fixture is scored, so it
        // takes the procedural kind no training uses.
        scene.texture = TextureSource::Procedural(eventpoint::sim::stereo::DEFAULT_TEXTURE);
    }
    let rig = &args.rig;
    let config = StereoConfig {
        scene,
        plane: rig.plane,
        depth_m: rig.depth_m,
        baseline_m: rig.baseline_m,
        focal_px: rig.focal_px,
        right_k1: rig.right_k1,
        lighting: rig.lighting,
        disparity_hz: rig.disparity_hz,
        duration_us: args.duration_ms.max(0) * 1000,
    };
    let started = Instant::now();
    let summary = simulate(&config, &args.out)?;
    let [dl, dr] = summary.disparity_range_px;
    println!(
        "{}: stereo pair of {} (left {} events, right {}; {} moved off the sensor by the distortion), disparity {dl:.1}..{dr:.1} px, {} maps, simulated in {:.1} s",
        args.out.display(),
        config.scene.sensor,
        summary.events[0],
        summary.events[1],
        summary.distorted_off_sensor,
        summary.disparity_maps,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `simulate --ncaltech`: saccade recordings in N-Caltech101's layout.
fn ncaltech(args: &Args) -> Result<()> {
    use eventpoint::sim::ncaltech::{DEFAULT_OBJECT, FixtureConfig, write_fixture};
    use eventpoint::sim::trajectory::Saccades;
    let a = &args.saccades;
    if !(a.saccade_px.is_finite() && (0.0..=40.0).contains(&a.saccade_px)) {
        anyhow::bail!("--saccade-px {} must lie in [0, 40]", a.saccade_px);
    }
    if !(a.saccade_ms.is_finite() && a.saccade_ms > 0.0 && a.saccade_ms * 3.0 < 8000.0) {
        anyhow::bail!("--saccade-ms {}: three saccades must fit N-Caltech101's 23-bit microseconds", a.saccade_ms);
    }
    let objects = if a.objects.is_empty() {
        vec![TextureSource::Procedural(DEFAULT_OBJECT)]
    } else {
        a.objects.iter().map(|t| TextureSource::from_name(t)).collect()
    };
    let config = FixtureConfig {
        objects,
        samples_per_category: a.samples_per_category,
        saccades: Saccades { side_px: a.saccade_px, saccade_ms: a.saccade_ms },
        background: a.background,
        camera: args.scene_config()?.camera,
        seed: args.seed,
    };
    let started = Instant::now();
    let summary = write_fixture(&config, &args.out)?;
    println!(
        "{}: {} samples of {} categories ({} events; {} noise events in columns >= 256, which the format cannot hold, left out), simulated in {:.1} s",
        args.out.display(),
        summary.samples,
        config.objects.len(),
        summary.events,
        summary.unrepresentable_noise,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    if args.ncaltech {
        return ncaltech(&args);
    }
    if args.stereo {
        #[cfg(feature = "dsec")]
        return stereo(&args);
        #[cfg(not(feature = "dsec"))]
        anyhow::bail!(
            "--stereo writes DSEC's HDF5 layout: build with `--features dsec` (scripts/setup installs libhdf5-dev)"
        );
    }
    let o = simulate(&args)?;
    let sim_s = args.duration_ms as f64 * 1e-3;
    println!(
        "{}: {} events over {:.3} s of {} ({} corners known), simulated in {:.2} s ({:.2} Mev/s, {:.2}x real time)",
        args.out.display(),
        o.events,
        sim_s,
        match &o.scene.config.texture {
            TextureSource::Procedural(kind) => format!("{kind:?}").to_lowercase(),
            TextureSource::Image(p) => p.display().to_string(),
        },
        o.scene.texture.corners.len(),
        o.wall_s,
        o.events as f64 / o.wall_s.max(1e-9) * 1e-6,
        sim_s / o.wall_s.max(1e-9),
    );
    println!("ground truth: {}", o.gt_path.display());
    Ok(())
}
