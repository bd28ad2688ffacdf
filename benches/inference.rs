//! Per-frame cost on this machine: ONNX Runtime inference of the paper-size network
//! and its lite variants at 640×480 and 320×240 (random weights: the cost does not
//! depend on them), ORB through OpenCV on the same frames, and post-processing plus
//! matching (with and without refinement, and the patches refinement needs) at 1000
//! keypoints, each kernel at every SIMD level this CPU runs (`…/scalar`, `…/avx2`,
//! `…/avx512`: the ratios in one run), and the tracker's whole frame.
//!
//! `scripts/setup && cargo bench --bench inference` (prints the CPU, its SIMD level and
//! each kernel's path first; `EVENTPOINT_SIMD=avx2` sets the level of the figures
//! without a level in their name).

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use eventpoint::SensorSize;
use eventpoint::encode::GrayFrame;
use eventpoint::eval::baseline::{Baseline, CvWorker};
use eventpoint::features::{
    DetectorParams, FloatDescriptors, Interpolation, MatchParams, detect, match_descriptors, match_float,
    sample_descriptors,
};
use eventpoint::infer::architecture::{Architecture, Stem};
use eventpoint::infer::{Model, SessionOptions};
use eventpoint::rng::Rng;
use eventpoint::runtime::simd::{Level, with_level};
use ndarray::Array3;

/// The CPU, its SIMD level and the path each kernel takes, before any figure.
fn print_machine() {
    println!(
        "CPU: {} ({} cores)",
        eventpoint::runtime::simd::cpu_name(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!("CPU features: {}", eventpoint::runtime::simd::cpu_features().join(" "));
    println!(
        "SIMD level in force: {} (widest this CPU has: {})",
        eventpoint::runtime::simd::level(),
        eventpoint::runtime::simd::detected()
    );
    for (kernel, path) in kernel_paths() {
        println!("  {kernel}: {path}");
    }
}

/// The path each hot kernel takes at the level in force on this thread, for reports
/// beside measurements (`cargo bench`): (kernel, path).
fn kernel_paths() -> Vec<(&'static str, String)> {
    let vector = |name: &str| match eventpoint::runtime::simd::level() {
        Level::Scalar => "scalar".to_string(),
        level => format!("{level} ({name})"),
    };
    vec![
        ("EVT3 decoding", eventpoint::formats::evt3::kernel_name().to_string()),
        ("detection (softmax, candidates)", vector("multiversion + compaction")),
        (
            "descriptor sampling",
            match eventpoint::runtime::simd::level() {
                Level::Avx512 => "avx512 (64-bit gathers)".to_string(),
                Level::Avx2 => "avx2 (row loads + 4x4 transposes; bilinear: scalar)".to_string(),
                Level::Scalar => "scalar".to_string(),
            },
        ),
        ("matching (8-bit mutual nearest neighbours)", eventpoint::features::int8::kernel_name().to_string()),
        ("match refinement (ZNCC)", eventpoint::features::refine::kernel_name().to_string()),
        ("patch levels (blur, quantize)", vector("multiversion")),
        (
            "patch warping (bilinear)",
            match eventpoint::runtime::simd::level() {
                Level::Scalar => "scalar".to_string(),
                _ => "avx2 (32-bit gathers)".to_string(),
            },
        ),
        ("RANSAC scoring", vector("multiversion")),
    ]
}

/// Runs `f` at `level` (which `Level::all_supported` listed).
fn at<R>(level: Level, f: impl FnOnce() -> R) -> R {
    with_level(level, f).expect("a supported level")
}

/// ORB through OpenCV on the same kind of frame, beside the networks (includes sending
/// the frame to the worker: about 0.3 MB over a pipe at 640x480).
fn orb(c: &mut Criterion) {
    let Ok(mut worker) = CvWorker::start() else {
        eprintln!("OpenCV missing (scripts/setup): ORB skipped");
        return;
    };
    let mut g = c.benchmark_group("ort_inference");
    for (w, h) in [(640, 480), (320, 240)] {
        let frame = test_frame(w, h);
        g.bench_function(format!("orb_opencv/{w}x{h}"), |b| {
            b.iter(|| worker.features(Baseline::Orb, &frame, 1000).unwrap())
        });
    }
    g.finish();
}

/// A sparse frame like a Tencode one: 5 % of the pixels lit.
fn test_frame(w: u16, h: u16) -> GrayFrame {
    let mut frame = GrayFrame::zeros(SensorSize::new(w, h));
    let mut rng = Rng::new(2);
    frame.data.iter_mut().for_each(|v| *v = if rng.unit() < 0.05 { rng.unit() as f32 } else { 0.0 });
    frame
}

fn machine(_: &mut Criterion) {
    print_machine();
}

fn inference(c: &mut Criterion) {
    let mut g = c.benchmark_group("ort_inference");
    for (name, arch) in [
        ("paper_w1.0", Architecture::PAPER),
        ("half_w0.5", Architecture::table1(0.5, 256)),
        ("quarter_w0.25", Architecture::table1(0.25, 128)),
        ("quarter_w0.25_strided", Architecture { stem: Stem::Strided, ..Architecture::table1(0.25, 128) }),
    ] {
        let mut model =
            Model::from_bytes(&arch.random_onnx(1, 10_000), Path::new(name), SessionOptions::default()).unwrap();
        for (w, h) in [(640, 480), (320, 240)] {
            let frame = test_frame(w, h);
            g.bench_function(format!("{name}/{w}x{h}"), |b| b.iter(|| model.run(&frame).unwrap()));
        }
    }
    // The shipped model (quarter width, strided stem, distilled) and its teacher (Table 1's
    // stem, shipped before it).
    for (name, file) in [("shipped", "models/eventpoint.onnx"), ("table1_teacher", "models/eventpoint-table1.onnx")] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        let mut model = Model::load(&path, SessionOptions::default()).unwrap();
        for (w, h) in [(640, 480), (320, 240)] {
            let frame = test_frame(w, h);
            g.bench_function(format!("{name}/{w}x{h}"), |b| b.iter(|| model.run(&frame).unwrap()));
        }
    }
    g.finish();
}

/// 1000 keypoints: detection, bicubic descriptor sampling, mutual-NN matching (D = 256
/// and the lite D = 128, 64).
fn postprocess_and_match(c: &mut Criterion) {
    let (hc, wc) = (60, 80);
    let mut rng = Rng::new(3);
    // A realistic map: the dustbin wins in most cells; 1500 cells hold a clear peak.
    let mut semi = Array3::from_shape_fn((65, hc, wc), |(k, _, _)| if k == 64 { 6.0 } else { rng.normal() as f32 });
    for _ in 0..1500 {
        let (k, i, j) = (rng.below(64) as usize, rng.below(hc as u64) as usize, rng.below(wc as u64) as usize);
        semi[[k, i, j]] = 12.0;
    }
    let params = DetectorParams { top_k: Some(1000), ..DetectorParams::default() };
    let mut g = c.benchmark_group("postprocess_match_1000kp");
    for level in Level::all_supported() {
        g.bench_function(format!("detect_640x480/{level}"), |b| b.iter(|| at(level, || detect(semi.view(), &params))));
    }
    let kps = detect(semi.view(), &params);
    assert_eq!(kps.len(), 1000);
    for dim in [256, 128, 64] {
        let desc = Array3::from_shape_fn((dim, hc, wc), |_| rng.normal() as f32);
        // Every level at the shipped model's D = 128; the others at the level in force.
        let levels: Vec<Level> =
            if dim == 128 { Level::all_supported().collect() } else { vec![eventpoint::runtime::simd::level()] };
        for &level in &levels {
            g.bench_function(format!("sample_bicubic_d{dim}/{level}"), |b| {
                b.iter(|| at(level, || sample_descriptors(desc.view(), &kps, Interpolation::Bicubic)))
            });
        }
        let d1 = sample_descriptors(desc.view(), &kps, Interpolation::Bicubic);
        let d2 = sample_descriptors(desc.view(), &kps[..], Interpolation::Bilinear);
        for &level in &levels {
            g.bench_function(format!("match_d{dim}/{level}"), |b| {
                b.iter(|| at(level, || match_descriptors(d1.view(), d2.view(), &MatchParams::default())))
            });
        }
        if dim == 128 {
            // As the tracker matches: both frames' descriptors quantized at extraction.
            let (p1, p2) = (FloatDescriptors::new(d1.clone()), FloatDescriptors::new(d2.clone()));
            for &level in &levels {
                g.bench_function(format!("match_prepared_d128/{level}"), |b| {
                    b.iter(|| at(level, || match_float(&p1, &p2, &MatchParams::default())))
                });
            }
            // The well-kept-crate alternative: the f32 similarity matrix from
            // `matrixmultiply` (ndarray's `dot`, AVX2 + FMA where the CPU has them), then
            // the mutual nearest neighbours from it.
            g.bench_function("match_d128/f32_matrixmultiply", |b| b.iter(|| mutual_nearest_f32(&d1, &d2)));
        }
    }
    g.finish();
}

/// Mutual nearest neighbours from the full f32 similarity matrix (the baseline for the
/// 8-bit kernels): how many pairs are mutual.
fn mutual_nearest_f32(a: &ndarray::Array2<f32>, b: &ndarray::Array2<f32>) -> usize {
    let s = a.dot(&b.t());
    let argmax = |v: ndarray::ArrayView1<f32>| {
        v.iter().enumerate().fold((0, f32::NEG_INFINITY), |m, (j, &x)| if x > m.1 { (j, x) } else { m }).0
    };
    let rows: Vec<usize> = s.rows().into_iter().map(argmax).collect();
    let cols: Vec<usize> = s.columns().into_iter().map(argmax).collect();
    rows.iter().enumerate().filter(|&(i, &j)| cols[j] == i).count()
}

/// The same on the shipped model's real outputs: a simulated 640×480 polygons scene,
/// one 10 ms Tencode frame, the strongest 1000 keypoints at the model's threshold.
fn postprocess_shipped_model(c: &mut Criterion) {
    use eventpoint::sim::{MotionConfig, Procedural, Scene, SceneConfig};
    let sensor = SensorSize::new(640, 480);
    let mut scene = SceneConfig::procedural(sensor, Procedural::Polygons, 3);
    scene.motion = MotionConfig { speed_px_s: 400.0, ..MotionConfig::default() };
    let (events, _) = Scene::new(scene).unwrap().simulate(560_000);
    let window = eventpoint::encode::Window::starting_at(40_000, 10_000);
    let frame = eventpoint::encode::tencode::gray(&events, 0..events.len(), window, sensor);
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/eventpoint.onnx");
    let mut model = Model::load(&shipped, SessionOptions::default()).unwrap();
    let mut params = eventpoint::features::pair::PairParams::for_model(model.info());
    params.detector.top_k = Some(1000);
    let out = model.run(&frame).unwrap();
    let kps = detect(out.semi.view(), &params.detector);
    println!("shipped model, 640x480 polygons frame: {} keypoints", kps.len());
    let mut g = c.benchmark_group("postprocess_shipped_640x480");
    let d = sample_descriptors(out.desc.view(), &kps, Interpolation::Bicubic);
    for level in Level::all_supported() {
        g.bench_function(format!("detect/{level}"), |b| {
            b.iter(|| at(level, || detect(out.semi.view(), &params.detector)))
        });
        g.bench_function(format!("sample_bicubic/{level}"), |b| {
            b.iter(|| at(level, || sample_descriptors(out.desc.view(), &kps, Interpolation::Bicubic)))
        });
        g.bench_function(format!("match/{level}"), |b| {
            b.iter(|| at(level, || match_descriptors(d.view(), d.view(), &MatchParams::default())))
        });
    }
    // The tracker's work per frame pair, 50 ms apart (the daemon's 20 frames/s): mutual
    // matching, refinement on the patches and RANSAC; and the same without refinement.
    let later = eventpoint::encode::Window::starting_at(90_000, 10_000);
    let next = eventpoint::encode::tencode::gray(&events, 0..events.len(), later, sensor);
    let (first, _) = eventpoint::features::pair::extract(&mut model, &frame, &params).unwrap();
    let (second, _) = eventpoint::features::pair::extract(&mut model, &next, &params).unwrap();
    let pair = eventpoint::features::pair::match_pair(&first, &second, &params);
    let inliers = pair.homography.as_ref().map_or(0, |h| h.inlier_count);
    let unrefined = eventpoint::features::pair::PairParams { refine: None, ..params };
    let plain = eventpoint::features::pair::match_pair(&first, &second, &unrefined);
    println!(
        "frames 50 ms apart: {} matches ({} before refinement), {inliers} inliers",
        pair.matches.len(),
        plain.matches.len()
    );
    // Refinement alone, on the pair's matches: the figure per 1000 matches is this × 1000 / matches.
    let (pa, pb) = (first.patches.clone().unwrap(), second.patches.clone().unwrap());
    let points: Vec<([f32; 2], [f32; 2])> = plain
        .matches
        .iter()
        .map(|m| {
            let (p, q) = (first.keypoints[m.i], second.keypoints[m.j]);
            ([p.x, p.y], [q.x, q.y])
        })
        .collect();
    let refine = params.refine.unwrap();
    for level in Level::all_supported() {
        // What extraction adds for refinement: both levels of the frame's patches.
        g.bench_function(format!("patch_frame/{level}"), |b| {
            b.iter(|| at(level, || eventpoint::features::PatchFrame::from_gray(&frame)))
        });
        // What refining from a frame warped by the predicted motion adds (rotation,
        // zoom): both levels resampled.
        use eventpoint::geometry::Homography;
        let turn = Homography::translation(320.0, 240.0)
            .compose(&Homography::rotation_scale(0.05, 1.05))
            .compose(&Homography::translation(-320.0, -240.0));
        g.bench_function(format!("warp_patch_frame/{level}"), |b| b.iter(|| at(level, || pa.warped(&turn))));
        g.bench_function(format!("refine_{}_matches/{level}", points.len()), |b| {
            b.iter(|| {
                at(level, || {
                    points
                        .iter()
                        .map(|&(p, q)| eventpoint::features::refine::refine_point(&pa, p, &pb, q, &refine))
                        .collect::<Vec<_>>()
                })
            })
        });
        g.bench_function(format!("match_refine_ransac_50ms_apart/{level}"), |b| {
            b.iter(|| at(level, || eventpoint::features::pair::match_pair(&first, &second, &params)))
        });
    }
    g.bench_function("match_ransac_50ms_apart_unrefined", |b| {
        b.iter(|| eventpoint::features::pair::match_pair(&first, &second, &unrefined))
    });
    g.finish();
    // As the daemon runs the model: operator threads asleep between frames
    // (`[inference] spinning = false`), so they leave the cores to the tracker.
    let daemon_options = SessionOptions { spinning: false, ..SessionOptions::default() };
    let mut daemon_model = Model::load(&shipped, daemon_options).unwrap();
    whole_frame(c, &events, sensor, &mut daemon_model, &params);
}

/// The tracker's whole frame as the daemon runs it, refinement on: the model,
/// post-processing and patches (`extract`), then matching to the previous frame and to
/// the keyframe (on a second thread), refinement and RANSAC (`Tracker::update`), over
/// successive frames 50 ms apart. Prints the p50 and p99 of the frame time.
fn whole_frame(
    c: &mut Criterion,
    events: &eventpoint::EventBatch,
    sensor: SensorSize,
    model: &mut Model,
    params: &eventpoint::features::pair::PairParams,
) {
    use eventpoint::stage::track::{Pace, Tracker, TrackerParams};
    let frames: Vec<GrayFrame> = (0..10)
        .map(|k| {
            let window = eventpoint::encode::Window::starting_at(10_000 + 50_000 * (k % 2) + 5_000 * (k / 2), 10_000);
            eventpoint::encode::tencode::gray(events, 0..events.len(), window, sensor)
        })
        .collect();
    for (name, refine) in [("refined", params.refine), ("unrefined", None)] {
        let tracker_params = TrackerParams {
            pair: eventpoint::features::pair::PairParams { refine, ..*params },
            ..TrackerParams::default()
        };
        let mut tracker = Tracker::new(tracker_params);
        let mut times_ms = Vec::new();
        // Per stage, summed: the model, post-processing + patches, tracking, and within
        // it each pair's matching, refinement and RANSAC.
        let mut stages = [0f64; 9];
        let mut g = c.benchmark_group("whole_frame_640x480");
        let mut k = 0usize;
        g.bench_function(format!("model_postprocess_track_{name}"), |b| {
            b.iter(|| {
                let t0 = std::time::Instant::now();
                let (features, timing) =
                    eventpoint::features::pair::extract(model, &frames[k % frames.len()], &tracker_params.pair)
                        .unwrap();
                let t1 = std::time::Instant::now();
                let update = tracker.update(k as i64 * 50_000, features, Pace::OnTime);
                times_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                stages[0] += timing.infer_ms;
                stages[1] += (t1 - t0).as_secs_f64() * 1e3 - timing.infer_ms;
                stages[2] += t1.elapsed().as_secs_f64() * 1e3;
                for (at, pair) in [(3, &update.to_previous), (6, &update.to_keyframe)] {
                    if let Some(p) = pair {
                        stages[at] += p.match_ms;
                        stages[at + 1] += p.refine_ms;
                        stages[at + 2] += p.homography_ms;
                    }
                }
                k += 1;
                update.track_ids.len()
            })
        });
        g.finish();
        if times_ms.is_empty() {
            // Filtered out on the command line.
            continue;
        }
        times_ms.sort_by(f64::total_cmp);
        let q = |p: f64| times_ms[((times_ms.len() - 1) as f64 * p).round() as usize];
        let mean = stages.map(|s| s / times_ms.len() as f64);
        println!(
            "whole frame, refinement {name}: p50 {:.1} ms, p99 {:.1} ms over {} frames",
            q(0.5),
            q(0.99),
            times_ms.len()
        );
        println!(
            "  means: model {:.1}, post-processing + patches {:.1}, tracking {:.1} ms (previous frame: match {:.1}, \
             refine {:.1}, RANSAC {:.1}; keyframe: {:.1}, {:.1}, {:.1})",
            mean[0], mean[1], mean[2], mean[3], mean[4], mean[5], mean[6], mean[7], mean[8]
        );
    }
}

/// RANSAC alone on 1000 correspondences, 1 px noise, at inlier shares of 60 % and 30 %
/// (keyframe pairs far apart): iterations grow as the share falls.
fn ransac(c: &mut Criterion) {
    use eventpoint::geometry::{Homography, RansacParams, estimate_homography};
    let truth = Homography([[0.98, -0.05, 14.0], [0.04, 1.02, -9.0], [2e-5, -3e-5, 1.0]]);
    let mut rng = Rng::new(11);
    let mut g = c.benchmark_group("ransac_1000_matches");
    for share in [0.6, 0.3] {
        let a: Vec<[f64; 2]> = (0..1000).map(|_| [rng.unit() * 640.0, rng.unit() * 480.0]).collect();
        let b: Vec<[f64; 2]> = a
            .iter()
            .map(|p| {
                if rng.unit() < share {
                    let (u, v) = truth.apply(p[0], p[1]).unwrap();
                    [u + rng.normal(), v + rng.normal()]
                } else {
                    [rng.unit() * 640.0, rng.unit() * 480.0]
                }
            })
            .collect();
        let params = RansacParams::default();
        let estimate = estimate_homography(&a, &b, &params).unwrap();
        println!("inlier share {share}: {} iterations, {} inliers", estimate.iterations, estimate.inlier_count);
        g.bench_function(format!("inliers_{:.0}pct", share * 100.0), |bench| {
            bench.iter(|| estimate_homography(&a, &b, &params))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = machine, inference, orb, postprocess_and_match, postprocess_shipped_model, ransac
}
criterion_main!(benches);
