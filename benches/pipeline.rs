//! Tencode encoding, ring-buffer insertion, the filters before the ring and the simulator
//! per core, events per second; encoding, insertion and filtering beside a baseline in the
//! same run (a plain copy of the columns).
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

/// Each filter before the ring alone, and the default chain, on 1280×720 and 640×480
/// streams with background activity (3 Hz a pixel) and 100 hot pixels, in packets of
/// 10 000 events; beside a copy of each packet (the work every filter does at least).
/// Prints the stream's size, so that throughput reads as real time too.
fn filters(c: &mut Criterion) {
    use eventpoint::filter::FilterSection;
    use eventpoint::sim::noise::NoiseConfig;
    let none = FilterSection::none;
    for (w, h) in [(1280, 720), (640, 480)] {
        let sensor = SensorSize::new(w, h);
        let scene = Scene::new(SceneConfig::procedural(sensor, Procedural::Polygons, 4)).unwrap();
        let (signal, _) = scene.simulate(100_000);
        let noise = NoiseConfig { background_hz: 3.0, hot_pixels: 100, hot_rate_hz: 2000.0, seed: 1 };
        let stream = noise.add_to(&signal, sensor, (0, 100_000)).events;
        println!("filter_{w}x{h}: {} events in 100 ms ({:.1} Mev/s)", stream.len(), stream.len() as f64 / 1e5);
        let mut g = c.benchmark_group(format!("filter_{w}x{h}"));
        g.throughput(Throughput::Elements(stream.len() as u64));
        let packets: Vec<EventBatch> =
            (0..stream.len()).step_by(10_000).map(|i| stream.slice(i..(i + 10_000).min(stream.len()))).collect();
        let mut packet = EventBatch::default();
        g.bench_function("copy_of_columns", |b| {
            b.iter(|| {
                for p in &packets {
                    packet.clear();
                    packet.extend_from(p);
                    packet.shift_time(1);
                }
            })
        });
        let sections = [
            ("hot_pixels", FilterSection { hot_pixels: true, ..none() }),
            ("refractory_1ms", FilterSection { refractory_us: 1000, ..none() }),
            ("background_2ms", FilterSection { background_window_us: 2000, ..none() }),
            ("rate_budget_random", FilterSection { max_rate_mev_s: 1.0, ..none() }),
            ("roi_half", FilterSection { roi: vec![[0, 0, w / 2, h].into()], ..none() }),
            ("default_chain", FilterSection::default()),
        ];
        for (name, section) in sections {
            // One chain over every pass, each pass the stream again 100 ms later: the
            // filters' maps warm and their clock going on, as in a long run.
            let mut filters = section.build(sensor).unwrap();
            let mut offset_us = 0;
            g.bench_function(name, |b| {
                b.iter(|| {
                    offset_us += 100_000;
                    for p in &packets {
                        packet.clear();
                        packet.extend_from(p);
                        packet.shift_time(offset_us);
                        filters.apply(&mut packet);
                    }
                })
            });
        }
        g.finish();
    }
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
    targets = encode, ring, filters, simulate
}
criterion_main!(benches);
