//! Training (feature `train`): the exported ONNX model computes what burn computes, a
//! resumed or interrupted run continues exactly where it left off, and bad
//! configurations and checkpoints are refused with the reason.
#![cfg(feature = "train")]

use std::path::Path;
use std::process::Command;

use eventpoint::encode::{GrayFrame, NetworkInput};
use eventpoint::infer::architecture::{Architecture, Stem};
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::rng::Rng;
use eventpoint::train::burn::tensor::{Device, Tensor, TensorData};
use eventpoint::train::{EventPointNet, TrainConfig, TrainOptions, train};

/// A configuration small enough for a test: the shipped CPU preset's stages, the first
/// with `first_steps` steps and the others with 1, 48×32 crops, a narrow net.
fn tiny_config(first_steps: usize) -> TrainConfig {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/train.toml")).unwrap();
    let mut config: TrainConfig = toml::from_str(&text).unwrap();
    config.model = Architecture::table1(0.125, 16);
    config.batch_size = 2;
    config.data.crop = eventpoint::SensorSize::new(48, 32);
    config.validation.samples = 2;
    config.validation.every = 2;
    config.checkpoint_every = 2;
    for (k, stage) in config.stages.iter_mut().enumerate() {
        stage.steps = if k == 0 { first_steps } else { 1 };
        stage.adaptation.homographies = 2;
        // The last stage's 320×240 crops would dominate a test's time.
        stage.crop = None;
        // The shipped photos are fetched by tools/train-photos, not in a clean clone.
        if let Some(photos) = &mut stage.photos {
            *photos = vec![test_photo().to_path_buf()];
        }
    }
    config.validate().unwrap();
    config
}

/// A photograph stand-in (a procedural texture as PNG), written once per test process.
fn test_photo() -> &'static Path {
    static PHOTO: std::sync::OnceLock<(tempfile::TempDir, std::path::PathBuf)> = std::sync::OnceLock::new();
    &PHOTO
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("photo.png");
            eventpoint::sim::procedural::generate(eventpoint::sim::Procedural::Blobs, 200, 150, &mut Rng::new(2))
                .save_png(&path)
                .unwrap();
            (dir, path)
        })
        .1
}

fn options(dir: &Path, resume: bool, max_steps: Option<usize>) -> TrainOptions {
    TrainOptions { out_dir: dir.to_path_buf(), resume, max_steps, progress: false, stop: None }
}

/// The weights of the checkpoint in `dir`.
fn checkpoint_weights(dir: &Path, arch: &Architecture) -> Vec<(Vec<f32>, Vec<f32>)> {
    use eventpoint::train::burn::module::Module;
    EventPointNet::init(arch, 0, &Device::flex()).try_load_file(dir.join("checkpoint/model.bpk")).unwrap().weights()
}

#[test]
fn the_shipped_configurations_are_valid() {
    let read = |name: &str| TrainConfig::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join(name)).unwrap();
    let names = |c: &TrainConfig| c.stages.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&read("config/train-paper.toml")), ["bootstrap", "adaptation", "refine"]);
    let strided = read("config/train-strided.toml");
    assert_eq!(names(&strided), ["stem", "outputs", "outputs-fine"]);
    assert_eq!(strided.model.stem, Stem::Strided);
    assert!(strided.distill.is_some());
    let ablation = read("config/train-ablation.toml");
    assert_eq!(names(&ablation), ["bootstrap", "hard-negatives", "photos"]);
    assert_eq!(ablation.model.stem, Stem::Strided, "the shipped architecture");
    let cpu = read("config/train.toml");
    assert_eq!(
        names(&cpu),
        [
            "bootstrap",
            "adaptation",
            "adaptation",
            "refine",
            "hard-negatives",
            "hard-negatives-long",
            "photos",
            "photos-fine",
            "photos-large"
        ]
    );
}

#[test]
fn a_stage_overrides_the_samples_crop_learning_rate_and_pair_weights_it_names() {
    let mut config = tiny_config(1);
    let last = config.stages.len() - 1;
    config.stages[last].learning_rate = Some(0.0003);
    config.stages[last].partner_gap_us = Some((90_000, 100_000));
    config.stages[last].partner_window_us = Some((10_000, 10_000));
    config.stages[last].descriptor_pair_weights = Some([0.2, 0.2, 1.0]);
    config.stages[last].speed_px_s = Some((50.0, 200.0));
    config.stages[last].crop = Some(eventpoint::SensorSize::new(64, 48));
    config.validate().unwrap();
    assert_eq!(config.stage_pair_weights(last), [0.2, 0.2, 1.0]);
    assert_eq!(config.stage_pair_weights(0), [1.0; 3]);
    assert_eq!(config.stage_learning_rate(last), 0.0003);
    assert_eq!(config.stage_learning_rate(0), config.optimizer.learning_rate);
    assert_eq!(config.stage_data(0).partner_gap_us, config.data.partner_gap_us);
    let data = config.stage_data(last);
    assert_eq!(data.partner_window_us, (10_000, 10_000));
    assert_eq!(data.speed_px_s, (50.0, 200.0));
    assert_eq!(config.stage_data(0).speed_px_s, config.data.speed_px_s);
    assert_eq!(config.stage_data(0).crop, config.data.crop);
    for seed in 0..4 {
        let sample = data.sample(seed).unwrap();
        assert!((90_000..=100_000).contains(&sample.partner_gap_us), "partner {} µs later", sample.partner_gap_us);
        assert_eq!((sample.frames[0].width, sample.frames[0].height), (64, 48));
    }
}

#[test]
fn photographs_train_the_descriptor_and_a_missing_one_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let photo = test_photo();
    let mut config = tiny_config(1);
    config.stages.truncate(1);
    config.stages[0].steps = 2;
    config.stages[0].textures = Some(vec![]);
    config.stages[0].photos = Some(vec![photo.to_path_buf()]);
    config.validate().unwrap();
    let out = dir.path().join("run");
    train(&config, &options(&out, false, None)).unwrap();
    // Exact labels of photographs do not exist: the detector loss of the steps is 0, the
    // descriptor's is not.
    let log = std::fs::read_to_string(out.join("loss.csv")).unwrap();
    let rows: Vec<Vec<&str>> = log.lines().filter(|l| l.contains(",train,")).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    for row in rows {
        assert_eq!(row[4].parse::<f64>().unwrap(), 0.0, "detector loss: {row:?}");
        assert!(row[5].parse::<f64>().unwrap() > 0.0, "descriptor loss: {row:?}");
    }
    config.stages[0].photos = Some(vec![dir.path().join("absent.png")]);
    let err = format!("{:#}", train(&config, &options(&dir.path().join("other"), false, None)).unwrap_err());
    assert!(err.contains("stages[0] (bootstrap)") && err.contains("absent.png"), "{err}");
}

/// The Table 2 ablation's inputs go through training, the exported metadata and
/// loading: a model trained on time surfaces says so, and every tool feeds it time
/// surfaces (`ModelInfo::input`).
#[test]
fn a_model_trained_on_another_representation_names_it_and_is_fed_it() {
    let dir = tempfile::tempdir().unwrap();
    for input in NetworkInput::ALL {
        let mut config = tiny_config(1);
        config.stages.truncate(1);
        config.data.representation = input;
        let out = dir.path().join(input.name());
        let summary = train(&config, &options(&out, false, None)).unwrap();
        let model = Model::load(&summary.onnx, SessionOptions::default()).unwrap();
        assert_eq!(model.info().representation.as_deref(), Some(input.name()));
        assert_eq!(model.info().input, input);
    }
    // The samples differ by representation alone: same seed, same scenes.
    let sample = |input| {
        let config = eventpoint::train::dataset::SampleConfig { representation: input, ..Default::default() };
        config.sample(3).unwrap()
    };
    let (surface, window) = (sample(NetworkInput::TimeSurface), sample(NetworkInput::TimeWindow));
    assert_eq!(surface.corners, window.corners);
    assert_ne!(surface.frames, window.frames);
    assert!(window.frames[0].data.contains(&0.5), "time windows are 0.5 where no event fell");
}

#[test]
fn onnx_export_matches_burn_on_random_frames() {
    onnx_export_matches_burn(Architecture::table1(0.25, 32));
}

#[test]
fn onnx_export_of_the_strided_stem_matches_burn_on_random_frames() {
    onnx_export_matches_burn(Architecture { stem: Stem::Strided, ..Architecture::table1(0.25, 32) });
}

/// A stand-in teacher: seeded weights with biases of 0.1 (so that no cell's descriptor is
/// 0 where a frame has no events), exported into `dir`.
fn write_teacher(dir: &Path, arch: Architecture, seed: u64) -> std::path::PathBuf {
    let mut config = tiny_config(1);
    config.model = arch;
    let mut weights = arch.he_weights(seed);
    weights.iter_mut().for_each(|(_, b)| b.fill(0.1));
    let net = EventPointNet::from_weights(&arch, &weights, &Device::flex());
    let path = dir.join("teacher.onnx");
    std::fs::write(&path, eventpoint::train::export::onnx_bytes(&net, &config, 0)).unwrap();
    path
}

/// The training rows of a run's log: (loss, detector, descriptor).
fn train_rows(dir: &Path) -> Vec<[f64; 3]> {
    let log = std::fs::read_to_string(dir.join("loss.csv")).unwrap();
    log.lines()
        .filter(|l| l.contains(",train,"))
        .map(|l| {
            let row: Vec<f64> = l.split(',').skip(3).take(3).map(|v| v.parse().unwrap()).collect();
            [row[0], row[1], row[2]]
        })
        .collect()
}

/// A configuration with one distillation stage from `teacher` into `student`.
fn distill_config(teacher: &Path, student: Architecture, steps: usize) -> TrainConfig {
    let mut config = tiny_config(1);
    config.model = student;
    config.distill =
        Some(eventpoint::train::config::DistillConfig { teacher: teacher.to_path_buf(), init_from_teacher: true });
    config.stages.truncate(1);
    let stage = &mut config.stages[0];
    stage.name = "distill".into();
    stage.steps = steps;
    stage.labels = eventpoint::train::config::Labels::Teacher;
    stage.detector_weight = 1.0;
    stage.descriptor_weight = 1.0;
    stage.stem_weight = Some(1.0);
    config.validation.every = 100;
    config.validate().unwrap();
    config
}

#[test]
fn a_student_starts_from_its_teacher_and_learns_its_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let table1 = Architecture::table1(0.125, 16);
    let teacher = write_teacher(dir.path(), table1, 5);
    // A student of the teacher's own shape starts as the teacher: every loss is 0.
    let same = dir.path().join("same");
    train(&distill_config(&teacher, table1, 1), &options(&same, false, None)).unwrap();
    assert_eq!(train_rows(&same), [[0.0; 3]], "a copy of the teacher must give its outputs exactly");
    // A strided student takes every layer of the teacher's shape and learns the rest.
    let strided = Architecture { stem: Stem::Strided, ..table1 };
    let config = distill_config(&teacher, strided, 12);
    let run = dir.path().join("strided");
    train(&config, &options(&run, false, None)).unwrap();
    let weights = checkpoint_weights(&run, &strided);
    assert_eq!(weights[0].0.len(), 8 * 6 * 6, "conv1a is the strided stem's");
    let initial = EventPointNet::init(&strided, config.seed, &Device::flex()).weights();
    assert_ne!(weights[0], initial[0], "the stem learns");
    let rows = train_rows(&run);
    let mean = |r: &[[f64; 3]]| r.iter().map(|v| v[0]).sum::<f64>() / r.len() as f64;
    assert!(rows[0][0] > 0.0, "{rows:?}");
    assert!(mean(&rows[8..]) < mean(&rows[..4]), "the distillation loss must fall: {rows:?}");
    // A teacher that is not an EventPoint model is refused, naming the file.
    let bogus = dir.path().join("bogus.onnx");
    std::fs::write(&bogus, eventpoint::infer::probe::corner_probe(16, 10_000)).unwrap();
    let err = format!(
        "{:#}",
        train(&distill_config(&bogus, strided, 1), &options(&dir.path().join("b"), false, None)).unwrap_err()
    );
    assert!(err.contains("bogus.onnx") && err.contains("conv1a"), "{err}");
}

/// The exported ONNX model of a seeded `arch` net gives burn's outputs on random frames.
fn onnx_export_matches_burn(arch: Architecture) {
    let device = Device::flex();
    let net = EventPointNet::init(&arch, 7, &device);
    let mut config = tiny_config(1);
    config.model = arch;
    let bytes = eventpoint::train::export::onnx_bytes(&net, &config, 0);
    let mut model = Model::from_bytes(
        &bytes,
        Path::new("exported.onnx"),
        SessionOptions { intra_threads: 1, ..Default::default() },
    )
    .unwrap();
    assert_eq!(model.info().window_us, Some(config.export_window_us));
    assert_eq!(model.info().detection_threshold, Some(config.export_detection_threshold));
    let mut rng = Rng::new(3);
    for (w, h) in [(64, 48), (40, 24)] {
        let frame = GrayFrame { width: w, height: h, data: (0..w * h).map(|_| rng.unit() as f32).collect() };
        let ort = model.run(&frame).unwrap();
        let input = Tensor::<4>::from_data(TensorData::new(frame.data.clone(), [1, 1, h, w]), &device);
        let out = net.forward(input);
        for (name, burn_out, ort_out) in [("semi", out.semi, &ort.semi), ("desc", out.desc, &ort.desc)] {
            let burn_values = burn_out.into_data().try_to_vec::<f32>().unwrap();
            assert_eq!(burn_values.len(), ort_out.len(), "{name} size");
            let max_diff = burn_values.iter().zip(ort_out.iter()).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(max_diff <= 1e-4, "{name} at {w}x{h}: ORT and burn differ by {max_diff}");
        }
    }
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    let mut config = tiny_config(1);
    // A step after the split runs with a stage's own learning rate and partner frames.
    config.stages[3].learning_rate = Some(0.0003);
    config.stages[3].partner_gap_us = Some((20_000, 100_000));
    config.stages[3].partner_window_us = Some((10_000, 10_000));
    config.stages[3].descriptor_pair_weights = Some([0.2, 0.2, 1.0]);
    config.stages[3].hardest_negative_weight = Some(1.0);
    let (straight, split) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let total = config.total_steps();
    let all = train(&config, &options(straight.path(), false, None)).unwrap();
    assert_eq!((all.step, all.total_steps), (total, total));
    let first = train(&config, &options(split.path(), false, Some(3))).unwrap();
    assert_eq!(first.step, 3);
    let rest = train(&config, &options(split.path(), true, None)).unwrap();
    assert_eq!(rest.step, total);
    assert_eq!(
        checkpoint_weights(straight.path(), &config.model),
        checkpoint_weights(split.path(), &config.model),
        "3 steps + resume must give the weights of all steps in one go"
    );
    let log = std::fs::read_to_string(split.path().join("loss.csv")).unwrap();
    let steps: Vec<usize> =
        log.lines().filter(|l| l.contains(",train,")).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(steps, (1..=total).collect::<Vec<_>>());
    // The same losses step for step (all but the wall-clock column).
    let losses = |log: &str| -> Vec<String> {
        log.lines().map(|l| l.rsplit_once(',').map_or(l, |(head, _)| head).to_string()).collect()
    };
    assert_eq!(losses(&log), losses(&std::fs::read_to_string(straight.path().join("loss.csv")).unwrap()));
    for file in ["model.onnx", "loss.svg", "checkpoint/optimizer.bpk", "checkpoint/state.json"] {
        assert!(split.path().join(file).is_file(), "{file} written");
    }
    // The exported model runs and its outputs have the contract's shapes.
    let mut model =
        Model::load(&split.path().join("model.onnx"), SessionOptions { intra_threads: 1, ..Default::default() })
            .unwrap();
    let out = model.run(&GrayFrame::zeros(eventpoint::SensorSize::new(48, 32))).unwrap();
    assert_eq!(out.semi.dim(), (65, 4, 6));
    assert_eq!(out.desc.dim(), (16, 4, 6));
}

#[test]
fn bad_configurations_and_checkpoints_are_refused_with_the_reason() {
    let mut config = tiny_config(1);
    config.optimizer.learning_rate = 3.0;
    assert!(config.validate().unwrap_err().contains("optimizer.learning_rate"));
    let mut config = tiny_config(1);
    config.stages[1].steps = 0;
    assert!(config.validate().unwrap_err().contains("stages[1] (adaptation).steps"));
    let mut config = tiny_config(1);
    config.data.crop = eventpoint::SensorSize::new(50, 32);
    assert!(config.validate().unwrap_err().contains("crop"));
    let mut config = tiny_config(1);
    config.stages[3].learning_rate = Some(0.0);
    assert!(config.validate().unwrap_err().contains("stages[3] (refine).learning_rate"));
    let mut config = tiny_config(1);
    config.stages[3].hardest_negative_weight = Some(-1.0);
    assert!(config.validate().unwrap_err().contains("stages[3] (refine).hardest_negative_weight"));
    let mut config = tiny_config(1);
    config.stages[3].descriptor_pair_weights = Some([0.0, 0.0, 0.0]);
    assert!(config.validate().unwrap_err().contains("stages[3] (refine).descriptor_pair_weights"));
    let mut config = tiny_config(1);
    config.stages[3].partner_window_us = Some((10_000, 5_000));
    let err = config.validate().unwrap_err();
    assert!(err.contains("stages[3] (refine)") && err.contains("partner_window_us"), "{err}");
    let bad_key = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(bad_key.path(), "seed = 1\nlearning_rat = 0.1\n").unwrap();
    let err = TrainConfig::from_file(bad_key.path()).unwrap_err().to_string();
    assert!(err.contains("learning_rat"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let config = tiny_config(1);
    let err = train(&config, &options(dir.path(), true, None)).unwrap_err().to_string();
    assert!(err.contains("no checkpoint to resume"), "{err}");
    train(&config, &options(dir.path(), false, Some(1))).unwrap();
    let err = train(&config, &options(dir.path(), false, None)).unwrap_err().to_string();
    assert!(err.contains("--resume"), "{err}");
    let mut wider = config.clone();
    wider.model.width = 0.25;
    let err = train(&wider, &options(dir.path(), true, None)).unwrap_err().to_string();
    assert!(err.contains("architecture"), "{err}");
    // A checkpoint file of another shape (copied over by hand) is refused, not loaded.
    let other = tempfile::tempdir().unwrap();
    train(&wider, &options(other.path(), false, Some(1))).unwrap();
    std::fs::copy(other.path().join("checkpoint/model.bpk"), dir.path().join("checkpoint/model.bpk")).unwrap();
    let err = train(&config, &options(dir.path(), true, None)).unwrap_err().to_string();
    assert!(err.contains("model.bpk"), "{err}");
}

#[test]
fn a_killed_run_resumes_from_its_last_checkpoint_without_losing_or_repeating_steps() {
    let dir = tempfile::tempdir().unwrap();
    let config_path = dir.path().join("train.toml");
    let config = tiny_config(300);
    let total = config.total_steps();
    std::fs::write(&config_path, toml::to_string(&config).unwrap()).unwrap();
    let out = dir.path().join("run");
    let train_cmd = |resume: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_eventpoint"));
        cmd.args(["train", "--json", "--config"]).arg(&config_path).arg("--out").arg(&out);
        if resume {
            cmd.arg("--resume");
        }
        cmd
    };
    for signal in ["-KILL", "-TERM"] {
        let mut child = train_cmd(signal == "-TERM").spawn().unwrap();
        // Wait for a checkpoint past the last one (SIGKILL) or a few steps (SIGTERM).
        let state = out.join("checkpoint/state.json");
        let started = std::time::Instant::now();
        let before = std::fs::read_to_string(&state).ok();
        while std::fs::read_to_string(&state).ok() == before {
            assert!(started.elapsed().as_secs() < 120, "no checkpoint written");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        std::thread::sleep(std::time::Duration::from_millis(1500));
        Command::new("kill").arg(signal).arg(child.id().to_string()).status().unwrap();
        let status = child.wait().unwrap();
        let saved: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
        assert!((saved["step"].as_u64().unwrap() as usize) < total, "{signal} came mid-run");
        if signal == "-TERM" {
            assert!(status.success(), "SIGTERM saves a checkpoint and exits cleanly");
            let log = std::fs::read_to_string(out.join("loss.csv")).unwrap();
            let last = log.lines().filter(|l| l.contains(",train,")).count();
            assert_eq!(saved["step"].as_u64().unwrap() as usize, last, "the checkpoint is the last logged step");
        }
    }
    let finished = train_cmd(true).output().unwrap();
    assert!(finished.status.success(), "{}", String::from_utf8_lossy(&finished.stderr));
    let log = std::fs::read_to_string(out.join("loss.csv")).unwrap();
    let steps: Vec<usize> =
        log.lines().filter(|l| l.contains(",train,")).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(steps, (1..=total).collect::<Vec<_>>(), "every step once, in order");
}
