//! The training loop: samples from the simulator (generated one step ahead on another
//! thread), the stage's targets, the paper's losses, an optimizer step; validation,
//! checkpoints, the loss log and the ONNX export on the way.
//!
//! A run lives in one directory:
//! - `checkpoint/` — `model.bpk`, `optimizer.bpk` (burnpack) and `state.json` (step,
//!   configuration), replaced as a whole at each checkpoint so a crash leaves the last one;
//! - `loss.csv` — one row per step (and validation rows), `loss.svg` — the curve;
//! - `model.onnx` — the exported net of the last checkpoint.
//!
//! Every random choice (initial weights, each step's samples, pseudo-label warps) is drawn
//! from the seed and the step number, so a resumed run continues exactly where the
//! interrupted one would have gone.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use burn::module::Module;
use burn::optim::{
    AdamWConfig, GradientsParams, ModuleOptimizer, OptimizerRecord, SgdConfig, decay::WeightDecayConfig,
};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::batch::{self, Batch};
use super::config::{Labels, OptimizerKind, TrainConfig};
use super::distill::{Teacher, distill_loss};
use super::loss::{descriptor_loss, focal_loss, one_hot};
use super::net::EventPointNet;
use crate::rng::Rng;
use crate::train::dataset::{FRAMES, Sample};

/// How `train` runs (besides the configuration).
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The run's directory.
    pub out_dir: PathBuf,
    /// Continue from `out_dir/checkpoint` (which must exist and match the configuration).
    pub resume: bool,
    /// Stop after this many steps in this invocation (with a checkpoint), e.g. to time-box.
    pub max_steps: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
    /// Set (e.g. by a signal handler) to stop after the current step with a checkpoint.
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    /// Steps completed in total (including those before a resume).
    pub step: usize,
    /// Steps the schedule has.
    pub total_steps: usize,
    /// Mean training loss over the last 50 steps.
    pub recent_loss: f64,
    /// Last validation losses (detector, descriptor), if any ran.
    pub validation: Option<(f64, f64)>,
    /// Seconds spent training, over all invocations of the run.
    pub wall_s: f64,
    /// Seconds this invocation waited for the simulator (when it is the bottleneck).
    pub sample_wait_s: f64,
    /// The exported model.
    pub onnx: PathBuf,
}

/// What `checkpoint/state.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct CheckpointState {
    /// Steps done.
    step: usize,
    /// The configuration the run was started with.
    config: TrainConfig,
    /// Seconds spent training, over all invocations.
    train_s: f64,
}

/// Losses of one step.
#[derive(Clone, Copy, Debug, Default)]
struct StepLoss {
    total: f64,
    detector: f64,
    descriptor: f64,
}

/// Trains per `config`, writing into `options.out_dir`.
pub fn train(config: &TrainConfig, options: &TrainOptions) -> anyhow::Result<TrainSummary> {
    config.validate().map_err(|e| anyhow::anyhow!("training configuration: {e}"))?;
    let dir = &options.out_dir;
    let checkpoint_dir = dir.join("checkpoint");
    for k in 0..config.stages.len() {
        config.stage_data(k).check_photos().with_context(|| {
            format!(
                "stages[{k}] ({}) (tools/train-photos fetches the photos config/train.toml names)",
                config.stages[k].name
            )
        })?;
    }
    let device = Device::flex().autodiff();
    let teacher = load_teacher(config)?;
    // A crash between the two renames of `save_checkpoint` leaves only the previous one.
    let previous = dir.join("checkpoint.old");
    if !checkpoint_dir.exists() && previous.exists() {
        std::fs::rename(&previous, &checkpoint_dir)?;
    }
    let (mut net, mut optimizer, mut step, mut train_s) = if options.resume {
        let state = read_state(&checkpoint_dir)?;
        if state.config.model != config.model {
            bail!(
                "{}: the checkpoint is of architecture {:?}, the configuration asks for {:?}",
                checkpoint_dir.display(),
                state.config.model,
                config.model
            );
        }
        if state.config.seed != config.seed || state.config.batch_size != config.batch_size {
            bail!("{}: the checkpoint was trained with another seed or batch size", checkpoint_dir.display());
        }
        let net = EventPointNet::init(&config.model, config.seed, &device)
            .try_load_file(checkpoint_dir.join("model.bpk"))
            .map_err(|e| anyhow::anyhow!("{}: {e}", checkpoint_dir.join("model.bpk").display()))?;
        let record = OptimizerRecord::load(checkpoint_dir.join("optimizer.bpk"))
            .map_err(|e| anyhow::anyhow!("{}: {e}", checkpoint_dir.join("optimizer.bpk").display()))?;
        let optimizer = make_optimizer(config).load_record(record);
        truncate_log(&dir.join("loss.csv"), state.step)?;
        (net, optimizer, state.step, state.train_s)
    } else {
        if checkpoint_dir.exists() {
            bail!("{} holds a run already: pass --resume to continue it, or another --out", dir.display());
        }
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut log = std::fs::File::create(dir.join("loss.csv"))?;
        writeln!(log, "step,stage,split,loss,detector,descriptor,seconds")?;
        let net = match (&teacher, &config.distill) {
            (Some(teacher), Some(distill)) => EventPointNet::from_weights(
                &config.model,
                &teacher.student_weights(&config.model, config.seed, distill),
                &device,
            ),
            _ => EventPointNet::init(&config.model, config.seed, &device),
        };
        (net, make_optimizer(config), 0, 0.0)
    };
    let total = config.total_steps();
    let end = options.max_steps.map_or(total, |m| (step + m).min(total));
    let validation = validation_samples(config)?;
    let stop = options.stop.clone().unwrap_or_default();
    let samples = spawn_sampler(config.clone(), step, end);
    let bar = options.progress.then(|| {
        let bar = indicatif::ProgressBar::new(total as u64).with_position(step as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} step {pos}/{len} {wide_bar} {eta} {msg}")
                .expect("valid template"),
        );
        bar
    });
    let mut log = std::fs::OpenOptions::new().append(true).open(dir.join("loss.csv"))?;
    let mut recent = std::collections::VecDeque::new();
    let mut last_validation = None;
    let started = Instant::now();
    let mut sample_wait_s = 0.0;
    while step < end {
        let (stage_index, _) = config.stage_at(step).expect("step inside the schedule");
        let stage = &config.stages[stage_index];
        let waiting = Instant::now();
        let batch_samples = samples.recv().context("the sample generator stopped")??;
        sample_wait_s += waiting.elapsed().as_secs_f64();
        let labels: Vec<Vec<u8>> = match stage.labels {
            Labels::Exact | Labels::Teacher => batch_samples.iter().flat_map(|s| s.labels.iter().cloned()).collect(),
            Labels::Homographic => {
                let mut rng = Rng::new(config.seed ^ 0x4841).fork(step as u64);
                batch::homographic_labels(&net.valid(), &batch_samples, &stage.adaptation, &mut rng, &Device::flex())
            }
        };
        let pair_weights = config.stage_pair_weights(stage_index);
        let mut batch = batch::build(&batch_samples, labels, config.loss.hinge.epsilon_px, pair_weights, &device);
        if stage.labels == Labels::Homographic {
            batch.labelled.fill(true);
        }
        let (loss, parts) = match (stage.labels, &teacher) {
            (Labels::Teacher, Some(teacher)) => {
                let (out, stem) = net.forward_with_stem(batch.images.clone());
                let weights = [stage.detector_weight, stage.descriptor_weight, stage.stem_weight.unwrap_or(0.0)];
                let (loss, [detector, descriptor, stem]) =
                    distill_loss(&out, stem, &teacher.targets(&batch.images), weights);
                let total = weights[0] * detector + weights[1] * descriptor + weights[2] * stem;
                (loss, StepLoss { total, detector, descriptor })
            }
            _ => step_loss(
                &net,
                &batch,
                config,
                stage.detector_weight,
                stage.descriptor_weight,
                stage.hardest_negative_weight,
            ),
        };
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optimizer.step(config.stage_learning_rate(stage_index), net, grads);
        step += 1;
        recent.push_back(parts.total);
        if recent.len() > 50 {
            recent.pop_front();
        }
        let seconds = train_s + started.elapsed().as_secs_f64();
        writeln!(
            log,
            "{step},{},train,{:.6},{:.6},{:.6},{seconds:.1}",
            stage.name, parts.total, parts.detector, parts.descriptor
        )?;
        if !parts.total.is_finite() {
            bail!("step {step}: the loss is {} (lower optimizer.learning_rate)", parts.total);
        }
        if step % config.validation.every == 0 || step == total {
            let v = validate(&net.valid(), &validation, config);
            writeln!(
                log,
                "{step},{},validation,{:.6},{:.6},{:.6},{seconds:.1}",
                stage.name, v.total, v.detector, v.descriptor
            )?;
            last_validation = Some((v.detector, v.descriptor));
        }
        if let Some(bar) = &bar {
            bar.inc(1);
            bar.set_message(format!("{} loss {:.4}", stage.name, parts.total));
        }
        let interrupted = stop.load(Ordering::Relaxed);
        if step % config.checkpoint_every == 0 || step == end || interrupted {
            log.flush()?;
            save_checkpoint(
                dir,
                &net,
                &optimizer,
                &CheckpointState { step, config: config.clone(), train_s: seconds },
            )?;
        }
        if interrupted {
            tracing::warn!(step, "interrupted: checkpoint saved, continue with --resume");
            break;
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    train_s += started.elapsed().as_secs_f64();
    let onnx = dir.join("model.onnx");
    Ok(TrainSummary {
        step,
        total_steps: total,
        recent_loss: recent.iter().sum::<f64>() / recent.len().max(1) as f64,
        validation: last_validation,
        wall_s: train_s,
        sample_wait_s,
        onnx,
    })
}

/// The `[distill]` teacher, checked against the student where a stage compares their
/// first blocks.
fn load_teacher(config: &TrainConfig) -> anyhow::Result<Option<Teacher>> {
    let Some(distill) = &config.distill else { return Ok(None) };
    let teacher = Teacher::load(&distill.teacher).context("[distill] teacher")?;
    let stem_channels = |a: &crate::infer::architecture::Architecture| a.layers()[1].2;
    let compares_stems = config.stages.iter().any(|s| s.stem_weight.unwrap_or(0.0) > 0.0);
    if compares_stems && stem_channels(&teacher.architecture) != stem_channels(&config.model) {
        bail!(
            "[distill] teacher {} ({}) has another first-block width than the model ({}): stem_weight needs them equal",
            distill.teacher.display(),
            teacher.architecture.describe(),
            config.model.describe()
        );
    }
    Ok(Some(teacher))
}

/// The optimizer the configuration names.
fn make_optimizer(config: &TrainConfig) -> ModuleOptimizer {
    let o = &config.optimizer;
    let decay = (o.weight_decay > 0.0).then(|| WeightDecayConfig::new(o.weight_decay as f32));
    match o.kind {
        OptimizerKind::Sgd => SgdConfig::new().with_weight_decay(decay).init(),
        OptimizerKind::Adamw => AdamWConfig::new().with_weight_decay(o.weight_decay as f32).init(),
    }
}

/// The weighted loss of a batch: Σ_t w_t·focal(F_t) per sample (averaged over the samples
/// whose images are labelled) and the hinge loss over the descriptor pairs.
fn step_loss(
    net: &EventPointNet,
    batch: &Batch,
    config: &TrainConfig,
    detector_weight: f64,
    descriptor_weight: f64,
    hardest_negative_weight: Option<f64>,
) -> (Tensor<1>, StepLoss) {
    let device = batch.images.device();
    let out = net.forward(batch.images.clone());
    let (hc, wc) = batch.cells;
    let [w_h, w_m, w_l] = config.loss.frame_weights;
    // Images without labels weigh 0; the others are scaled up so that the loss keeps its
    // size whatever share of the batch they are.
    let labelled = batch.labelled.iter().filter(|&&l| l).count().max(1);
    let share = batch.labelled.len() as f32 / labelled as f32;
    let weights: Vec<f32> = (0..batch.labels.len())
        .map(|i| {
            let frame = [w_h, w_m, w_l, w_l][i % FRAMES] as f32 * FRAMES as f32;
            if batch.labelled[i] { frame * share } else { 0.0 }
        })
        .collect();
    let n = weights.len();
    let weights = Tensor::<4>::from_data(TensorData::new(weights, [n, 1, 1, 1]), &device);
    let target = one_hot(&batch.labels, hc, wc, &device);
    let detector = focal_loss(out.semi, target, config.loss.focal, Some(weights));
    let desc_a = out.desc.clone().select(0, batch.pair_a.clone());
    let desc_b = out.desc.select(0, batch.pair_b.clone());
    let descriptor = descriptor_loss(
        desc_a,
        desc_b,
        batch.correspondence.clone(),
        batch.mask.clone(),
        config.loss.hinge,
        hardest_negative_weight,
    );
    let parts = StepLoss {
        detector: detector.clone().into_scalar::<f32>() as f64,
        descriptor: descriptor.clone().into_scalar::<f32>() as f64,
        total: 0.0,
    };
    let parts = StepLoss { total: detector_weight * parts.detector + descriptor_weight * parts.descriptor, ..parts };
    (detector.mul_scalar(detector_weight).add(descriptor.mul_scalar(descriptor_weight)), parts)
}

/// Validation losses of `net` (no autodiff) on the fixed split, with exact labels.
fn validate(net: &EventPointNet, samples: &[Sample], config: &TrainConfig) -> StepLoss {
    let device = Device::flex();
    let mut sum = StepLoss::default();
    let chunks = samples.chunks(config.batch_size);
    let count = chunks.len() as f64;
    for chunk in chunks {
        let labels = chunk.iter().flat_map(|s| s.labels.iter().cloned()).collect();
        let batch = batch::build(chunk, labels, config.loss.hinge.epsilon_px, [1.0; 3], &device);
        let (_, parts) = step_loss(net, &batch, config, 1.0, 1.0, None);
        sum.detector += parts.detector / count;
        sum.descriptor += parts.descriptor / count;
    }
    sum.total = sum.detector + sum.descriptor;
    sum
}

/// The seed of sample `k` of step `step` (training) — validation seeds have the top bit set,
/// so the splits never share a scene.
fn sample_seed(seed: u64, step: usize, k: usize) -> u64 {
    Rng::new(seed).fork(step as u64).fork(k as u64).next_u64() & !(1 << 63)
}

/// The validation split.
fn validation_samples(config: &TrainConfig) -> anyhow::Result<Vec<Sample>> {
    (0..config.validation.samples)
        .map(|k| {
            let seed = Rng::new(config.seed ^ 0x56_414c).fork(k as u64).next_u64() | (1 << 63);
            config.data.sample(seed).map_err(|e| anyhow::anyhow!("validation sample {k}: {e}"))
        })
        .collect()
}

/// Generates the samples of steps `from..to` on a thread, one step ahead of training.
fn spawn_sampler(
    config: TrainConfig,
    from: usize,
    to: usize,
) -> crossbeam_channel::Receiver<anyhow::Result<Vec<Sample>>> {
    let (tx, rx) = crossbeam_channel::bounded(1);
    std::thread::Builder::new()
        .name("train-samples".into())
        .spawn(move || {
            for step in from..to {
                let (stage, _) = config.stage_at(step).expect("step inside the schedule");
                let data = config.stage_data(stage);
                let batch: anyhow::Result<Vec<Sample>> = (0..config.batch_size)
                    .map(|k| {
                        data.sample(sample_seed(config.seed, step, k))
                            .map_err(|e| anyhow::anyhow!("step {step}, sample {k}: {e}"))
                    })
                    .collect();
                if tx.send(batch).is_err() {
                    return;
                }
            }
        })
        .expect("spawning the sample thread");
    rx
}

/// Reads `checkpoint/state.json`.
fn read_state(checkpoint_dir: &Path) -> anyhow::Result<CheckpointState> {
    let path = checkpoint_dir.join("state.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: no checkpoint to resume (start without --resume)", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a checkpoint state", path.display()))
}

/// Writes the checkpoint into a fresh directory and swaps it in, then exports ONNX and
/// redraws the loss curve.
fn save_checkpoint(
    dir: &Path,
    net: &EventPointNet,
    optimizer: &ModuleOptimizer,
    state: &CheckpointState,
) -> anyhow::Result<()> {
    let fresh = dir.join("checkpoint.new");
    let _ = std::fs::remove_dir_all(&fresh);
    std::fs::create_dir_all(&fresh)?;
    let err =
        |what: &str, e: burn::store::RecordError| anyhow::anyhow!("saving the {what} in {}: {e}", fresh.display());
    net.clone().save_file(fresh.join("model.bpk")).map_err(|e| err("model", e))?;
    optimizer.to_record().save(fresh.join("optimizer.bpk")).map_err(|e| err("optimizer", e))?;
    std::fs::write(fresh.join("state.json"), serde_json::to_string_pretty(state)?)?;
    let current = dir.join("checkpoint");
    let old = dir.join("checkpoint.old");
    let _ = std::fs::remove_dir_all(&old);
    if current.exists() {
        std::fs::rename(&current, &old)?;
    }
    std::fs::rename(&fresh, &current)?;
    let _ = std::fs::remove_dir_all(&old);
    let onnx = super::export::onnx_bytes(net, &state.config, state.step);
    let tmp = dir.join("model.onnx.new");
    std::fs::write(&tmp, onnx)?;
    std::fs::rename(&tmp, dir.join("model.onnx"))?;
    std::fs::write(dir.join("loss.svg"), crate::draw::charts::loss_svg(&dir.join("loss.csv"))?)?;
    Ok(())
}

/// Writes `dir/model.onnx` again from the checkpoint in `dir`, with the export settings
/// of `config` (window, detector threshold), e.g. after choosing the threshold; returns
/// the path.
pub fn export_checkpoint(config: &TrainConfig, dir: &Path) -> anyhow::Result<PathBuf> {
    let checkpoint = dir.join("checkpoint");
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(checkpoint.join("state.json"))
            .with_context(|| format!("{}: no checkpoint", checkpoint.display()))?,
    )?;
    let step = state["step"].as_u64().context("state.json has no step")? as usize;
    let net = EventPointNet::init(&config.model, config.seed, &Device::flex())
        .try_load_file(checkpoint.join("model.bpk"))
        .map_err(|e| anyhow::anyhow!("{}: {e}", checkpoint.join("model.bpk").display()))?;
    let path = dir.join("model.onnx");
    std::fs::write(&path, super::export::onnx_bytes(&net, config, step))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Drops the log rows after `step` (written after the checkpoint a resumed run restarts from).
fn truncate_log(path: &Path, step: usize) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut kept = String::new();
    for (n, line) in text.lines().enumerate() {
        let row_step = line.split(',').next().and_then(|s| s.parse::<usize>().ok());
        if n == 0 || row_step.is_some_and(|s| s <= step) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    std::fs::write(path, kept).with_context(|| format!("writing {}", path.display()))
}
