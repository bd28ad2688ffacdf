//! `eventpoint train`: self-supervised training from simulated events (feature `train`).

use std::path::PathBuf;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use eventpoint::train::{TrainConfig, TrainOptions, train};

/// Arguments of `eventpoint train`.
#[derive(clap::Args)]
pub struct Args {
    /// The training configuration (see `config/train.toml`).
    #[arg(long, default_value = "config/train.toml")]
    pub config: PathBuf,
    /// The run's directory: checkpoints, loss log and curve, exported model.
    #[arg(long, default_value = "runs/train")]
    pub out: PathBuf,
    /// Continue the run in `--out` from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many steps (saving a checkpoint), e.g. to fit a time slot.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Only write `model.onnx` again from the run's checkpoint, with this configuration's
    /// export settings (window, detector threshold).
    #[arg(long)]
    pub export: bool,
    /// Encode the samples as this input instead of the configuration's
    /// `data.representation` (the paper's Table 2 ablation; give it again to `--resume`
    /// and `--export`, the exported model's metadata names it).
    #[arg(long, value_enum)]
    pub representation: Option<eventpoint::encode::NetworkInput>,
}

/// Runs `eventpoint train`.
pub fn run(args: Args) -> Result<()> {
    let mut config = TrainConfig::from_file(&args.config)?;
    if let Some(input) = args.representation {
        config.data.representation = input;
    }
    if args.export {
        let path = eventpoint::train::export_checkpoint(&config, &args.out)?;
        println!("exported {}", path.display());
        return Ok(());
    }
    // SIGINT/SIGTERM end the run after the current step, with a checkpoint.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing the signal handler")?;
    }
    let options = TrainOptions {
        out_dir: args.out.clone(),
        resume: args.resume,
        max_steps: args.max_steps,
        progress: !args.json,
        stop: Some(stop),
    };
    let summary = train(&config, &options)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "step {}/{}: recent loss {:.4}{}, {:.0} s training; model {}",
            summary.step,
            summary.total_steps,
            summary.recent_loss,
            summary
                .validation
                .map(|(d, s)| format!(", validation detector {d:.4} descriptor {s:.4}"))
                .unwrap_or_default(),
            summary.wall_s,
            summary.onnx.display()
        );
    }
    Ok(())
}
