//! Write → read gives identical events, for every writable format, on real recordings
//! and on simulated ones.

mod common;

use eventpoint::formats::{EventReader, Format, ReadOptions, read_file, write_file};
use eventpoint::sim::{Procedural, Scene, SceneConfig};
use eventpoint::{EventBatch, SensorSize};

fn round_trip(events: &EventBatch, sensor: Option<SensorSize>, format: Format, name: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("rt.{}", format.name()));
    write_file(&path, format, sensor, events).unwrap_or_else(|e| panic!("{name}: {e}"));
    let options = ReadOptions { format: Some(format), sensor, batch_events: 1 << 12, ..Default::default() };
    let mut reader = EventReader::open(&path, &options).unwrap_or_else(|e| panic!("{name}: {e}"));
    let back = reader.read_all().unwrap_or_else(|e| panic!("{name} as {format}: {e}"));
    assert_eq!(back.len(), events.len(), "{name} as {format}: count");
    assert!(back == *events, "{name} as {format}: events differ");
}

#[test]
fn real_recordings_survive_every_writer() {
    let dir = common::real_data();
    for file in [
        "prophesee/gen41_street_evt3.raw",
        "prophesee/gen3_blob_evt2.raw",
        "prophesee/ncars_sample.dat",
        "aedat4/dvxplorer_head.aedat4",
        "rpg_ecd/shapes_translation/events.txt",
    ] {
        let (events, sensor) = read_file(dir.join(file)).unwrap();
        for format in [Format::Rpg, Format::Csv, Format::Npy, Format::Evt3] {
            round_trip(&events, sensor, format, file);
        }
    }
}

#[test]
fn simulated_recordings_with_rollover_and_long_gaps_survive_evt3() {
    let scene = Scene::new(SceneConfig::procedural(SensorSize::new(64, 48), Procedural::Checkerboard, 4)).unwrap();
    let (mut events, _) = scene.simulate(40_000);
    // Move the second half 30 s later: a gap longer than the 24-bit counter's range.
    let half = events.len() / 2;
    for t in &mut events.t_us[half..] {
        *t += 30_000_000;
    }
    events.shift_time(16_700_000); // start just before a counter rollover
    round_trip(&events, Some(SensorSize::new(64, 48)), Format::Evt3, "simulated");
    round_trip(&events, Some(SensorSize::new(64, 48)), Format::Npy, "simulated");
}

#[test]
fn imx636_converted_to_evt3_equals_its_dat_twin() {
    let dir = common::real_data().join("prophesee");
    let (dat, sensor) = read_file(dir.join("imx636_sky.dat")).unwrap();
    round_trip(&dat, sensor, Format::Evt3, "imx636_sky.dat");
}

/// A ROS 2 `event_camera_msgs/msg/EventPacket` in CDR (little-endian), encoding `mono`.
#[test]
fn ros2_mono_packets_decode_to_the_events_they_encode() {
    let (events, sensor) = read_file(common::real_data().join("mcap/ros2_eventpacket_evt3.mcap")).unwrap();
    let sensor = sensor.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mono.mcap");
    let mut writer = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap())).unwrap();
    let schema = writer.add_schema(eventpoint::formats::mcap_events::EVENT_PACKET, "ros2msg", b"").unwrap();
    let channel = writer.add_channel(schema, "/event_camera/events", "cdr", &Default::default()).unwrap();
    let mut start = 0;
    let mut seq = 0;
    while start < events.len() {
        let end = (start + 7919).min(events.len());
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: seq as u32,
            log_time: events.t_us[start] as u64 * 1000,
            publish_time: events.t_us[start] as u64 * 1000,
        };
        writer
            .write_to_known_channel(&header, &common::event_packet(sensor, seq, "mono", &events, start..end))
            .unwrap();
        start = end;
        seq += 1;
    }
    writer.finish().unwrap();
    drop(writer);
    let (back, back_sensor) = read_file(&path).unwrap();
    assert_eq!(back_sensor, Some(sensor));
    assert_eq!(back.len(), events.len());
    assert!(back == events, "mono packets give back the evt3 log's events");
}
