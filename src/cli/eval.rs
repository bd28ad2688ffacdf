//! `eventpoint eval`: evaluation protocols.

use std::path::PathBuf;

use anyhow::{Context, Result};
use eventpoint::eval::baseline::{Baseline, CvWorker};
use eventpoint::eval::planar::{evaluate, markdown_table, Method, PlanarProtocol};
use eventpoint::features::pair::PairParams;
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::sim::{SceneConfig, TextureSource};
use eventpoint::SensorSize;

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
}

/// Arguments of `eventpoint eval planar`.
#[derive(clap::Args)]
struct PlanarArgs {
    /// Models to evaluate (ONNX); each is a row group of the table.
    #[arg(long, num_args = 1..)]
    model: Vec<PathBuf>,
    /// Classical baselines on the same Tencode frames, through OpenCV.
    #[arg(long, value_enum, value_delimiter = ',')]
    baselines: Vec<Baseline>,
    /// Scene file (TOML, as for `simulate --config`); default: 320x240 shapes.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Texture instead of the scene file's: a procedural kind or an image file.
    #[arg(long)]
    texture: Option<String>,
    /// Sensor size instead of the scene file's.
    #[arg(long)]
    sensor: Option<SensorSize>,
    /// Number of sequences (seeds scene.seed, scene.seed + 1, ...).
    #[arg(long, default_value_t = 3)]
    sequences: usize,
    /// Folder for `planar.md`, `planar.json` and the chart `planar.svg`.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    match args.protocol {
        Protocol::Planar(a) => planar(a),
    }
}

fn planar(args: PlanarArgs) -> Result<()> {
    let mut scene = match &args.scene {
        Some(p) => SceneConfig::from_toml_file(p)?,
        None => SceneConfig::default(),
    };
    if let Some(t) = &args.texture {
        scene.texture = match clap::ValueEnum::from_str(t, true) {
            Ok(kind) => TextureSource::Procedural(kind),
            Err(_) => TextureSource::Image(PathBuf::from(t)),
        };
    }
    if let Some(s) = args.sensor {
        scene.sensor = s;
    }
    let protocol = PlanarProtocol::paper(scene, args.sequences);
    let params = PairParams::default();
    if args.model.is_empty() && args.baselines.is_empty() {
        anyhow::bail!("nothing to evaluate: give --model and/or --baselines");
    }
    let mut rows = Vec::new();
    for path in &args.model {
        let mut model = Model::load(path, SessionOptions::default())?;
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("model").to_string();
        rows.push((name, evaluate(&mut Method::Model(&mut model), &protocol, &params)?));
    }
    if !args.baselines.is_empty() {
        let mut worker = CvWorker::start()?;
        for b in &args.baselines {
            rows.push((b.name().to_string(), evaluate(&mut Method::Baseline(*b, &mut worker), &protocol, &params)?));
        }
    }
    let table = markdown_table(&rows);
    print!("{table}");
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("planar.md"), &table)?;
    let json: Vec<_> = rows.iter().map(|(m, g)| serde_json::json!({"method": m, "gaps": g})).collect();
    std::fs::write(args.out.join("planar.json"), serde_json::to_string_pretty(&json)?)?;
    std::fs::write(args.out.join("planar.svg"), eventpoint::eval::plot::planar_svg(&rows))?;
    println!("saved {}", args.out.join("planar.{md,json,svg}").display());
    Ok(())
}
