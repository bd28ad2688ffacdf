//! Decoder throughput per core, in events per second, with baselines in the same run:
//! the `evt3` crate on the same EVT3 bytes, and a plain copy of the input bytes.
//!
//! `cargo bench --bench decoders`

use std::io::Cursor;
use std::path::Path;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use eventpoint::formats::evt3::Evt3Decoder;
use eventpoint::formats::{EventReader, Format, OutOfSensor, ReadOptions, write_file};
use eventpoint::sim::{Procedural, Scene, SceneConfig};
use eventpoint::{EventBatch, SensorSize};

#[path = "common.rs"]
#[allow(dead_code)] // only the real data of the benchmarks' shared helpers
mod common;

fn read_all(bytes: &[u8], format: Format, sensor: Option<SensorSize>) -> usize {
    let options = ReadOptions { format: Some(format), sensor, ..ReadOptions::default() };
    let mut r = EventReader::from_reader(Box::new(Cursor::new(bytes.to_vec())), Path::new("bench"), &options).unwrap();
    let mut batch = EventBatch::default();
    let mut n = 0;
    while r.next_batch(&mut batch).unwrap() {
        n += batch.len();
    }
    n
}

/// EVT3 on a dense scene (vector words, 1.4 words an event) and a sparse one (3.8 words
/// an event, mostly time words), against the `evt3` crate and a copy of the input; our
/// decoder also without its chunk decoders, and skipping every block undecoded.
fn evt3(c: &mut Criterion) {
    let sensor = Some(SensorSize::new(1280, 720));
    for (name, file) in
        [("dense_gen41", "prophesee/gen41_street_evt3.raw"), ("sparse_imx636", "prophesee/imx636_sky_evt3.raw")]
    {
        let body = common::raw_body(file);
        let mut out = EventBatch::with_capacity(1 << 21);
        let decode = |out: &mut EventBatch, word_loop_only: bool| {
            out.clear();
            let d = Evt3Decoder::new(sensor, OutOfSensor::Error, 0);
            let mut d = if word_loop_only { d.word_loop_only() } else { d };
            d.decode(&body, 0, Path::new("bench"), out).unwrap();
        };
        decode(&mut out, false);
        let count = out.len();
        let mut g = c.benchmark_group(format!("evt3_decode_{name}"));
        g.throughput(Throughput::Elements(count as u64));
        g.bench_function("eventpoint", |b| b.iter(|| decode(&mut out, false)));
        g.bench_function("eventpoint_word_loop_only", |b| b.iter(|| decode(&mut out, true)));
        // What a reader that falls behind pays for the blocks it skips undecoded.
        g.bench_function("eventpoint_skipped_undecoded", |b| {
            b.iter(|| {
                let mut d = Evt3Decoder::new(sensor, OutOfSensor::Error, 0);
                d.set_keep_share(0.0);
                out.clear();
                d.decode(&body, 0, Path::new("bench"), &mut out).unwrap();
                assert_eq!(d.skipped_events() as usize + out.len(), count);
            })
        });
        let mut sink = evt3::ColumnarEventSink::with_cd_capacity(1 << 21);
        g.bench_function("evt3_crate", |b| {
            b.iter(|| {
                sink.clear();
                let mut d = evt3::Evt3Decoder::new();
                d.decode_bytes_into(&body, &mut sink);
                assert_eq!(sink.cd.x.len(), count);
            })
        });
        let mut copy = Vec::with_capacity(body.len());
        g.bench_function("memcpy_of_input", |b| {
            b.iter(|| {
                copy.clear();
                copy.extend_from_slice(&body);
            })
        });
        g.finish();
    }
}

fn evt2(c: &mut Criterion) {
    let file = std::fs::read(common::real_data().join("prophesee/gen3_blob_evt2.raw")).unwrap();
    let count = read_all(&file, Format::Evt2, None);
    let mut g = c.benchmark_group("evt2_decode");
    g.throughput(Throughput::Elements(count as u64));
    g.bench_function("eventpoint_reader", |b| b.iter(|| assert_eq!(read_all(&file, Format::Evt2, None), count)));
    g.finish();
}

/// Formats without a real file large enough: a simulated recording written by our writers.
fn written_formats(c: &mut Criterion) {
    let sensor = SensorSize::new(320, 240);
    let scene = Scene::new(SceneConfig::procedural(sensor, Procedural::Polygons, 1)).unwrap();
    let (events, _) = scene.simulate(300_000);
    let dir = tempfile::tempdir().unwrap();
    let mut g = c.benchmark_group("reader");
    for format in [Format::Rpg, Format::Csv, Format::Npy, Format::Evt3] {
        let path = dir.path().join(format!("sim.{}", format.name()));
        write_file(&path, format, Some(sensor), &events).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        g.throughput(Throughput::Elements(events.len() as u64));
        g.bench_with_input(BenchmarkId::from_parameter(format.name()), &bytes, |b, bytes| {
            b.iter(|| assert_eq!(read_all(bytes, format, Some(sensor)), events.len()))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = evt3, evt2, written_formats
}
criterion_main!(benches);
