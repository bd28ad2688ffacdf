//! Tencode encoding, ring-buffer insertion and the simulator per core, events per second;
//! encoding and insertion beside a baseline in the same run (a plain copy of the columns).
//!
//! `cargo bench --bench pipeline`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use eventpoint::encode::{GrayFrame, RgbFrame, Window, tencode};
use eventpoint::sim::{Procedural, Scene, SceneConfig};
use eventpoint::stage::ring::EventRing;
use eventpoint::{EventBatch, SensorSize};

fn events() -> (EventBatch, SensorSize) {
    let sensor = SensorSize::new(640, 480);
    let scene = Scene::new(SceneConfig::procedural(sensor, Procedural::Polygons, 2)).unwrap();
    (scene.simulate(100_000).0, sensor)
}

fn encode(c: &mut Criterion) {
    let (ev, sensor) = events();
    let window = Window::starting_at(0, 100_000);
    let mut g = c.benchmark_group("tencode");
    g.throughput(Throughput::Elements(ev.len() as u64));
    let mut rgb = RgbFrame::black(sensor);
    g.bench_function("rgb_640x480", |b| b.iter(|| tencode::rgb_into(&ev, 0..ev.len(), window, &mut rgb)));
    let mut gray = GrayFrame::zeros(sensor);
    g.bench_function("gray_640x480", |b| b.iter(|| tencode::gray_into(&ev, 0..ev.len(), window, &mut gray)));
    let mut copy = EventBatch::with_capacity(ev.len());
    g.bench_function("copy_of_columns", |b| {
        b.iter(|| {
            copy.clear();
            copy.extend_from(&ev);
        })
    });
    g.finish();
}

fn ring(c: &mut Criterion) {
    let (ev, _) = events();
    let chunks: Vec<EventBatch> =
        (0..ev.len()).step_by(65_536).map(|s| ev.slice(s..(s + 65_536).min(ev.len()))).collect();
    let ring = EventRing::new(1 << 22);
    let mut g = c.benchmark_group("ring_insert");
    g.throughput(Throughput::Elements(ev.len() as u64));
    // Each pass starts the recording's clock again: one reset a pass, as a looped replay
    // without time shifting would give.
    g.bench_function("append_64k_batches", |b| {
        b.iter(|| {
            chunks.iter().for_each(|c| {
                ring.append(c);
            })
        })
    });
    g.finish();
    let mut g = c.benchmark_group("ring_read");
    let mut out = EventBatch::default();
    g.throughput(Throughput::Elements(ring.len() as u64));
    g.bench_function("read_window_full_ring", |b| b.iter(|| ring.read_window(i64::MIN, i64::MAX, &mut out)));
    g.finish();
}

/// The simulator at training-crop and VGA sizes: 100 ms of scene per iteration, so the
/// time per iteration over 100 ms is the fraction of real time it needs.
fn simulate(c: &mut Criterion) {
    let mut g = c.benchmark_group("simulate_100ms");
    for (w, h) in [(160, 120), (320, 240), (640, 480)] {
        let scene = Scene::new(SceneConfig::procedural(SensorSize::new(w, h), Procedural::Shapes, 3)).unwrap();
        let events = scene.simulate(100_000).0.len();
        g.throughput(Throughput::Elements(events as u64));
        g.bench_function(format!("shapes_{w}x{h}"), |b| b.iter(|| scene.simulate(100_000)));
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = encode, ring, simulate
}
criterion_main!(benches);
