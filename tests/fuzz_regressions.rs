//! Inputs kept from fuzzing (`fuzz/regressions/<target>/`), replayed through the same
//! entry point the fuzz targets use: each must end in events or an error, never a panic.

use std::path::Path;

use eventpoint::formats::{Format, fuzzing};

fn formats_of(target: &str) -> Vec<Option<Format>> {
    match target {
        "evt2" => vec![Some(Format::Evt2)],
        "evt3" => vec![Some(Format::Evt3)],
        "dat" => vec![Some(Format::Dat)],
        "aedat4" => vec![Some(Format::Aedat4)],
        "npy" => vec![Some(Format::Npy)],
        "text" => vec![Some(Format::Rpg), Some(Format::Csv)],
        "mcap" => vec![Some(Format::Mcap)],
        "detect" => vec![None],
        other => panic!("fuzz/regressions/{other}: no such fuzz target"),
    }
}

#[test]
fn every_kept_input_decodes_or_errors_without_panicking() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
    let mut replayed = 0;
    for target in std::fs::read_dir(&root).unwrap() {
        let target = target.unwrap().path();
        let name = target.file_name().unwrap().to_str().unwrap().to_string();
        for input in std::fs::read_dir(&target).unwrap() {
            let input = input.unwrap().path();
            let data = std::fs::read(&input).unwrap();
            for format in formats_of(&name) {
                let outcome = std::panic::catch_unwind(|| fuzzing::decode(&data, format));
                assert!(outcome.is_ok(), "{} panicked as {format:?}", input.display());
            }
            replayed += 1;
        }
    }
    assert!(replayed > 0, "no regression inputs found under {}", root.display());
}
