//! Tencode encoding and ring-buffer insertion per core, events per second, each beside a
//! baseline in the same run (a plain copy of the same columns).
//!
//! `cargo bench --bench pipeline`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use eventpoint::buffer::EventRing;
use eventpoint::encode::{tencode, GrayFrame, RgbFrame, Window};
use eventpoint::sim::{Procedural, Scene, SceneConfig};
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
    let chunks: Vec<EventBatch> = (0..ev.len()).step_by(65_536).map(|s| ev.slice(s..(s + 65_536).min(ev.len()))).collect();
    let ring = EventRing::new(1 << 22);
    let mut g = c.benchmark_group("ring_insert");
    g.throughput(Throughput::Elements(ev.len() as u64));
    g.bench_function("append_64k_batches", |b| b.iter(|| chunks.iter().for_each(|c| ring.append(c))));
    let mut out = EventBatch::default();
    g.bench_function("read_window_all", |b| b.iter(|| ring.read_window(i64::MIN, i64::MAX, &mut out)));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = encode, ring
}
criterion_main!(benches);
