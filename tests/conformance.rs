//! Every real recording in `../shared/data/real` decodes to the reference figures of its
//! README: event count, first and last timestamp, x and y ranges, ON count.

mod common;

use eventpoint::SensorSize;
use eventpoint::events::stats::StreamStats;
use eventpoint::formats::{EventReader, Format, ReadOptions};

/// One row of the README's table.
struct Reference {
    file: &'static str,
    format: Format,
    count: u64,
    t: (i64, i64),
    x: (u16, u16),
    y: (u16, u16),
    on: u64,
}

const RPG: [(&str, i64, i64, u64); 6] = [
    ("boxes_rotation", 49_006_624, 49_012_157, 12_823),
    ("boxes_translation", 18_579_911, 18_591_259, 13_456),
    ("dynamic_rotation", 17_276_289, 17_295_544, 12_479),
    ("dynamic_translation", 32_886_657, 32_925_995, 12_206),
    ("poster_translation", 49_303_025, 49_313_903, 13_502),
    ("shapes_translation", 51_980_787, 52_026_841, 13_107),
];

fn references() -> Vec<Reference> {
    let r = |file, format, count, t, x, y, on| Reference { file, format, count, t, x, y, on };
    vec![
        r(
            "prophesee/gen41_street_evt3.raw",
            Format::Evt3,
            219_596,
            (11_718_656, 11_727_457),
            (0, 1279),
            (0, 719),
            115_532,
        ),
        r("prophesee/gen3_blob_evt2.raw", Format::Evt2, 539_481, (1_317_888, 1_367_888), (60, 599), (18, 475), 367_855),
        r(
            "prophesee/gen3_sparklers_evt2.raw",
            Format::Evt2,
            521_252,
            (913_716_224, 913_812_095),
            (0, 639),
            (0, 479),
            185_861,
        ),
        r(
            "prophesee/imx636_sky_evt3.raw",
            Format::Evt3,
            1_218_618,
            (11_200_224, 21_968_221),
            (0, 1279),
            (0, 719),
            553_295,
        ),
        r("prophesee/imx636_sky.dat", Format::Dat, 1_218_618, (5_856, 10_773_853), (0, 1279), (0, 719), 553_295),
        r("prophesee/ncars_sample.dat", Format::Dat, 2_009, (0, 99_952), (0, 77), (0, 41), 1_350),
        r(
            "aedat4/davis346_static.aedat4",
            Format::Aedat4,
            78_830,
            (1_589_163_147_368_868, 1_589_163_149_728_813),
            (0, 345),
            (2, 259),
            41_257,
        ),
        r(
            "aedat4/dvxplorer_head.aedat4",
            Format::Aedat4,
            111_954,
            (1_605_537_493_718_345, 1_605_537_494_308_262),
            (0, 319),
            (0, 239),
            55_023,
        ),
    ]
}

fn check(reference: &Reference, stats: &StreamStats) {
    let f = reference.file;
    assert_eq!(stats.count, reference.count, "{f}: count");
    assert_eq!((stats.t_first_us, stats.t_last_us), (Some(reference.t.0), Some(reference.t.1)), "{f}: first/last t");
    assert_eq!(stats.x_range, Some(reference.x), "{f}: x range");
    assert_eq!(stats.y_range, Some(reference.y), "{f}: y range");
    assert_eq!(stats.on_count, reference.on, "{f}: ON count");
}

/// Streams the file in small batches, so that chunk boundaries are exercised too.
fn stats_of(path: &std::path::Path, sensor: Option<SensorSize>) -> (StreamStats, EventReader) {
    let options = ReadOptions { sensor, batch_events: 4093, ..ReadOptions::default() };
    let mut reader = EventReader::open(path, &options).unwrap_or_else(|e| panic!("{e}"));
    let mut stats = StreamStats::default();
    let mut batch = Default::default();
    while reader.next_batch(&mut batch).unwrap_or_else(|e| panic!("{e}")) {
        stats.add(&batch);
    }
    (stats, reader)
}

#[test]
fn binary_recordings_match_the_reference_figures() {
    let dir = common::real_data();
    for reference in references() {
        let (stats, reader) = stats_of(&dir.join(reference.file), None);
        assert_eq!(reader.format(), reference.format, "{}: detected format", reference.file);
        check(&reference, &stats);
    }
}

#[test]
fn rpg_text_slices_match_the_reference_figures() {
    let dir = common::real_data().join("rpg_ecd");
    for (name, t0, t1, on) in RPG {
        let (stats, reader) = stats_of(&dir.join(name).join("events.txt"), Some(SensorSize::new(240, 180)));
        assert_eq!(reader.format(), Format::Rpg);
        assert_eq!(stats.count, 30_000, "{name}");
        assert_eq!((stats.t_first_us, stats.t_last_us), (Some(t0), Some(t1)), "{name}");
        assert_eq!(stats.on_count, on, "{name}");
        let (x, y) = (stats.x_range.unwrap(), stats.y_range.unwrap());
        assert!(x.1 < 240 && y.1 < 180, "{name}: inside the DAVIS240C");
    }
}

#[test]
fn sensor_sizes_come_from_headers_and_plugin_names() {
    let dir = common::real_data();
    let expect = [
        ("prophesee/gen41_street_evt3.raw", Some(SensorSize::new(1280, 720))),
        ("prophesee/gen3_blob_evt2.raw", Some(SensorSize::new(640, 480))),
        ("prophesee/imx636_sky_evt3.raw", Some(SensorSize::new(1280, 720))),
        ("prophesee/imx636_sky.dat", Some(SensorSize::new(1280, 720))),
        ("prophesee/ncars_sample.dat", None),
        ("aedat4/davis346_static.aedat4", Some(SensorSize::new(346, 260))),
        ("aedat4/dvxplorer_head.aedat4", Some(SensorSize::new(320, 240))),
        ("mcap/ros2_eventpacket_evt3.mcap", Some(SensorSize::new(1280, 720))),
    ];
    for (file, sensor) in expect {
        let reader = EventReader::open(dir.join(file), &ReadOptions::default()).unwrap();
        assert_eq!(reader.sensor(), sensor, "{file}");
    }
}

#[test]
fn evt3_and_dat_of_the_same_recording_agree_up_to_a_time_offset() {
    let dir = common::real_data().join("prophesee");
    let (evt3, _) = eventpoint::formats::read_file(dir.join("imx636_sky_evt3.raw")).unwrap();
    let (dat, _) = eventpoint::formats::read_file(dir.join("imx636_sky.dat")).unwrap();
    assert_eq!(evt3.len(), dat.len());
    let offset = evt3.t_us[0] - dat.t_us[0];
    let mut shifted = dat.clone();
    shifted.shift_time(offset);
    assert_eq!(evt3, shifted, "same events, same order, constant offset {offset} us");
}

/// The AVX-512 chunk decoder (used where the CPU has it) and the word loop give the
/// same events and report on both real EVT3 recordings, sparse and dense.
#[test]
fn evt3_chunk_decoder_and_word_loop_agree_on_real_recordings() {
    for file in ["imx636_sky_evt3.raw", "gen41_street_evt3.raw"] {
        let body = common::raw_body(&common::real_data().join("prophesee").join(file));
        let kept = eventpoint::formats::fuzzing::evt3_decoders_agree(&body, Some(SensorSize::new(1280, 720)));
        assert!(kept > 100_000, "{file}: {kept} events");
    }
}

/// A reader keeping up with a fast sensor: decoding a share of the blocks gives exactly
/// the full decode's events of those blocks, the skipped ones counted to the event; after
/// a jump over unread bytes it finds its footing and then gives exactly the full
/// decode's events from there on, on both real EVT3 recordings.
#[test]
fn evt3_skipping_and_jumping_keep_every_decoded_event_exact() {
    use eventpoint::formats::OutOfSensor;
    use eventpoint::formats::evt3::Evt3Decoder;
    use std::path::Path;
    let sensor = Some(SensorSize::new(1280, 720));
    for file in ["imx636_sky_evt3.raw", "gen41_street_evt3.raw"] {
        let body = common::raw_body(&common::real_data().join("prophesee").join(file));
        let decode = |share: f64| {
            let mut d = Evt3Decoder::new(sensor, OutOfSensor::Error, 0);
            d.set_keep_share(share);
            let mut out = eventpoint::EventBatch::default();
            d.decode(&body, 0, Path::new(file), &mut out).unwrap();
            (out, d.skipped_events())
        };
        let (full, none_skipped) = decode(1.0);
        assert_eq!(none_skipped, 0);
        let (part, skipped) = decode(0.3);
        assert_eq!(part.len() as u64 + skipped, full.len() as u64, "{file}: every event decoded or counted");
        let share = part.len() as f64 / full.len() as f64;
        assert!((0.2..0.4).contains(&share), "{file}: {share:.3} of the events decoded at a share of 0.3");
        // Every decoded event is the full decode's, in order.
        let mut k = 0;
        for i in 0..part.len() {
            while (full.t_us[k], full.x[k], full.y[k], full.p[k]) != (part.t_us[i], part.x[i], part.y[i], part.p[i]) {
                k += 1;
                assert!(k < full.len(), "{file}: decoded event {i} is not in the full decode");
            }
            k += 1;
        }
        // A jump from a third of the file to two thirds.
        let (a, b) = ((body.len() / 3) & !1, (2 * body.len() / 3) & !1);
        let mut d = Evt3Decoder::new(sensor, OutOfSensor::Error, 0);
        let mut before = eventpoint::EventBatch::default();
        d.decode(&body[..a], 0, Path::new(file), &mut before).unwrap();
        d.lose_footing();
        let mut after = eventpoint::EventBatch::default();
        d.decode(&body[b..], b as u64, Path::new(file), &mut after).unwrap();
        assert!(after.len() > full.len() / 10, "{file}: {} events after the jump", after.len());
        let tail = full.slice(full.len() - after.len()..full.len());
        assert_eq!((&after.t_us, &after.x, &after.y, &after.p), (&tail.t_us, &tail.x, &tail.y, &tail.p), "{file}");
    }
}

#[test]
fn what_was_skipped_is_reported() {
    let dir = common::real_data();
    let mut r = EventReader::open(dir.join("aedat4/davis346_static.aedat4"), &ReadOptions::default()).unwrap();
    r.read_all().unwrap();
    let rep = r.report();
    assert_eq!(rep.skipped.get("frme_packets"), Some(&59), "{rep:?}");
    assert!(rep.skipped.contains_key("imus_packets"), "{rep:?}");
    let mut r = EventReader::open(dir.join("mcap/ros2_eventpacket_evt3.mcap"), &ReadOptions::default()).unwrap();
    r.read_all().unwrap();
    assert_eq!(r.report().trigger_events, 2, "the README's two external-trigger words");
    let triggers = r.take_triggers();
    assert_eq!(triggers.len(), 2, "kept as triggers, not only counted: {triggers:?}");
    assert!(triggers.iter().all(|t| (14_224_870..=15_476_187).contains(&t.t_us)), "on the sensor clock: {triggers:?}");
    let mut r = EventReader::open(dir.join("prophesee/imx636_sky_evt3.raw"), &ReadOptions::default()).unwrap();
    r.read_all().unwrap();
    assert_eq!(r.report().time_rollovers, 1, "the 24-bit counter wraps once in 11..22 s");
}

/// DSEC `events.h5` (Blosc-Zstd), against the same events as CSV, both made by
/// `tools/make_dsec_fixture.py` with h5py and hdf5plugin.
#[cfg(feature = "dsec")]
#[test]
fn dsec_h5_matches_its_csv_twin() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let options = ReadOptions { batch_events: 1000, ..ReadOptions::default() };
    let mut reader = EventReader::open(data.join("dsec_mini.h5"), &options).unwrap();
    assert_eq!(reader.format(), Format::Dsec);
    assert_eq!(reader.sensor(), Some(SensorSize::new(640, 480)));
    let h5 = reader.read_all().unwrap();
    let (csv, _) = eventpoint::formats::read_file(data.join("dsec_mini.csv")).unwrap();
    assert_eq!(h5.len(), 6000);
    assert_eq!(h5, csv);
}

#[cfg(not(feature = "dsec"))]
#[test]
fn dsec_h5_without_the_feature_says_how_to_get_it() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let e = EventReader::open(data.join("dsec_mini.h5"), &ReadOptions::default()).err().unwrap();
    assert!(e.to_string().contains("--features dsec"), "{e}");
}
