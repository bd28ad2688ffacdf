//! Truncated, corrupt and unknown files, coordinates outside the sensor, bad text:
//! a typed error that names the file and the byte offset or line, never a panic.

mod common;

use std::path::{Path, PathBuf};

use eventpoint::SensorSize;
use eventpoint::formats::{EventReader, Format, OutOfSensor, ReadError, ReadOptions};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn read(path: &Path, options: &ReadOptions) -> Result<eventpoint::EventBatch, ReadError> {
    EventReader::open(path, options)?.read_all()
}

#[test]
fn every_real_file_cut_anywhere_errors_cleanly_or_reads_a_prefix() {
    let real = common::real_data();
    let dir = tempfile::tempdir().unwrap();
    for file in [
        "prophesee/gen41_street_evt3.raw",
        "prophesee/gen3_blob_evt2.raw",
        "prophesee/ncars_sample.dat",
        "aedat4/dvxplorer_head.aedat4",
    ] {
        let bytes = std::fs::read(real.join(file)).unwrap();
        let ext = Path::new(file).extension().unwrap().to_str().unwrap();
        for cut in [1, 13, 100, 301, bytes.len() / 3 + 1, bytes.len() - 1] {
            let p = write(dir.path(), &format!("cut.{ext}"), &bytes[..cut]);
            match read(&p, &ReadOptions::default()) {
                Ok(ev) => assert!(ev.len() < 300_000, "{file} cut at {cut}"),
                Err(e) => {
                    let msg = e.to_string();
                    assert!(msg.contains("cut."), "{file} cut at {cut}: error names the file: {msg}");
                    assert!(
                        matches!(
                            e,
                            ReadError::Truncated { .. } | ReadError::Corrupt { .. } | ReadError::UnknownFormat { .. }
                        ),
                        "{file} cut at {cut}: {msg}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_partial_evt3_word_is_a_truncation_at_its_offset() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "t.raw", b"% evt 3.0\n% end\n\x00\x80\x05");
    let e = read(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, ReadError::Truncated { offset: 18, .. }), "{e}");
    assert!(e.to_string().contains("t.raw"));
}

#[test]
fn out_of_sensor_events_error_with_offset_or_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    // EVT2: TIME_HIGH, then a CD_ON at x = 700 on a 640x480 Gen3 sensor.
    let mut bytes = b"% plugin_name hal_plugin_gen3_fx3\n% evt 2.0\n".to_vec();
    let header = bytes.len() as u64;
    bytes.extend_from_slice(&0x8000_0001u32.to_le_bytes());
    bytes.extend_from_slice(&(0x1000_0000u32 | (700 << 11) | 5).to_le_bytes());
    bytes.extend_from_slice(&(0x1000_0000u32 | (7 << 11) | 5).to_le_bytes());
    let p = write(dir.path(), "wide.raw", &bytes);
    match read(&p, &ReadOptions::default()) {
        Err(ReadError::Corrupt { offset, what, .. }) => {
            assert_eq!(offset, header + 4);
            assert!(what.contains("(700, 5)") && what.contains("640x480"), "{what}");
        }
        other => panic!("{other:?}"),
    }
    let options = ReadOptions { out_of_sensor: OutOfSensor::Drop, ..Default::default() };
    let mut r = EventReader::open(&p, &options).unwrap();
    assert_eq!(r.read_all().unwrap().len(), 1);
    assert_eq!(r.report().out_of_sensor_dropped, 1);
}

#[test]
fn text_errors_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[u8], u64, &str); 4] = [
        ("a.txt", b"0.1 1 2 1\n0.2 1 2\n", 2, "fields"),
        ("b.txt", b"0.1 1 2 1\n0.2 x 2 1\n", 2, "x `x`"),
        ("c.txt", b"# comment\n0.1 1 2 1\n0.2 1 2 7\n", 3, "polarity"),
        ("d.csv", b"t_us,x,y,p\n10,1,2,1\n11,70000,2,1\n", 3, "not a pixel"),
    ];
    for (name, text, line_no, what_part) in cases {
        let p = write(dir.path(), name, text);
        match read(&p, &ReadOptions::default()) {
            Err(ReadError::BadLine { line, what, path }) => {
                assert_eq!(line, line_no, "{name}: {what}");
                assert!(what.contains(what_part), "{name}: {what}");
                assert!(path.ends_with(name));
            }
            other => panic!("{name}: {other:?}"),
        }
    }
    let p = write(dir.path(), "e.txt", b"0.1 300 2 1\n");
    let options = ReadOptions { sensor: Some(SensorSize::new(240, 180)), ..Default::default() };
    assert!(matches!(read(&p, &options), Err(ReadError::BadLine { line: 1, .. })));
}

#[test]
fn unknown_and_mislabelled_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "mystery.bin", b"\x00\x01\x02\x03 not events");
    assert!(matches!(read(&p, &ReadOptions::default()), Err(ReadError::UnknownFormat { .. })));
    let p = write(dir.path(), "head.raw", b"% Date 2020\n% camera something\n\x00\x00");
    assert!(matches!(read(&p, &ReadOptions::default()), Err(ReadError::UnknownFormat { .. })));
    let p = write(dir.path(), "fake.aedat4", b"#!AER-DAT4.0\r\n\xff\xff\xff\x7f");
    assert!(matches!(read(&p, &ReadOptions::default()), Err(ReadError::Corrupt { offset: 14, .. })));
    let dict = b"{'descr': '<c8', 'fortran_order': False, 'shape': (1,), }\n";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    npy.extend_from_slice(dict);
    let p = write(dir.path(), "bad.npy", &npy);
    let options = ReadOptions { format: Some(Format::Npy), ..Default::default() };
    assert!(matches!(read(&p, &options), Err(ReadError::Corrupt { .. })));
    let missing = dir.path().join("nope.raw");
    let e = read(&missing, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, ReadError::Io { .. }) && e.to_string().contains("nope.raw"));
}

#[test]
fn non_monotonic_timestamps_are_kept_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "back.csv", b"t_us,x,y,p\n10,1,1,1\n8,1,1,0\n12,1,1,1\n11,2,2,0\n");
    let mut r = EventReader::open(&p, &ReadOptions::default()).unwrap();
    let ev = r.read_all().unwrap();
    assert_eq!(ev.t_us, vec![10, 8, 12, 11]);
    assert_eq!(r.report().time_backsteps, 2);
}

#[test]
fn mcap_packets_with_events_outside_the_sensor_name_the_packet() {
    let path = common::real_data().join("mcap/ros2_eventpacket_evt3.mcap");
    let options = ReadOptions { sensor: Some(SensorSize::new(100, 100)), ..Default::default() };
    let e = read(&path, &options).unwrap_err().to_string();
    assert!(
        e.contains("ros2_eventpacket_evt3.mcap") && e.contains("event packet") && e.contains("payload byte"),
        "{e}"
    );
    let options = ReadOptions { out_of_sensor: OutOfSensor::Drop, ..options };
    let mut r = EventReader::open(&path, &options).unwrap();
    let kept = r.read_all().unwrap().len() as u64;
    assert_eq!(kept + r.report().out_of_sensor_dropped, 82_469, "kept + dropped = all");
}
