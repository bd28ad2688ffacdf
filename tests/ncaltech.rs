//! N-Caltech101 `.bin` samples and their annotation files, written by an independent
//! writer from the dataset's documented layout (numpy, tests/peers/ncaltech_sample.py),
//! read back as the dataset's own reader decodes them; truncated files named with the
//! byte.

use std::path::Path;

use eventpoint::formats::ncaltech::{Annotation, annotation_path};
use eventpoint::formats::{EventReader, Format, ReadOptions};

#[test]
fn a_sample_and_its_annotation_read_back_as_the_dataset_reader_reads_them() {
    let dir = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/ncaltech_sample.py");
    let out = std::process::Command::new("python3").arg(script).arg(dir.path()).output().expect("python3 with numpy");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("expected.json")).unwrap()).unwrap();
    let sample = dir.path().join("Caltech101/ant/image_0001.bin");
    let mut reader = EventReader::open(&sample, &ReadOptions::default()).unwrap();
    assert_eq!(reader.format(), Format::Ncaltech);
    let events = reader.read_all().unwrap();
    let sum = |v: Vec<i64>| v.iter().sum::<i64>();
    assert_eq!(events.len() as i64, expected["count"].as_i64().unwrap());
    assert_eq!(sum(events.t_us.clone()), expected["sum_t"].as_i64().unwrap());
    assert_eq!(sum(events.x.iter().map(|&v| v as i64).collect()), expected["sum_x"].as_i64().unwrap());
    assert_eq!(sum(events.y.iter().map(|&v| v as i64).collect()), expected["sum_y"].as_i64().unwrap());
    assert_eq!(sum(events.p.iter().map(|&v| v as i64).collect()), expected["sum_p"].as_i64().unwrap());
    let first = &expected["first"];
    assert_eq!(
        [events.t_us[0], events.x[0] as i64, events.y[0] as i64, events.p[0] as i64],
        [0, 1, 2, 3].map(|k| first[k].as_i64().unwrap())
    );
    assert_eq!(reader.report().time_rollovers, 1, "the overflow marker");

    let annotation = Annotation::read(&annotation_path(&sample).unwrap()).unwrap();
    let points = |v: &serde_json::Value| -> Vec<[f64; 2]> {
        v.as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
    };
    assert_eq!(annotation.bbox, points(&expected["bbox"]));
    assert_eq!(annotation.contour, points(&expected["contour"]));
    assert!(annotation.contains(100.0, 80.0) && !annotation.contains(190.0, 140.0));

    // Truncated: the sample cut mid-event, the annotation mid-contour.
    let bytes = std::fs::read(&sample).unwrap();
    let cut = dir.path().join("cut.bin");
    std::fs::write(&cut, &bytes[..bytes.len() - 2]).unwrap();
    let err = EventReader::open(&cut, &ReadOptions::default()).unwrap().read_all().unwrap_err().to_string();
    assert!(
        err.contains("cut.bin") && err.contains(&format!("{}", bytes.len() - 5)) && err.contains("3 bytes of 5"),
        "{err}"
    );
    let ann = std::fs::read(annotation_path(&sample).unwrap()).unwrap();
    std::fs::write(&cut, &ann[..ann.len() - 3]).unwrap();
    let err = Annotation::read(&cut).unwrap_err().to_string();
    assert!(err.contains("cut.bin") && err.contains("contour") && err.contains("ends"), "{err}");
}
