//! Imports point one way: every top-level module of the library has a place in the
//! layers below, and its code (tests aside) names only modules of lower layers through
//! `crate::`. So no module imports the one that assembles it, and there is no import
//! circle. A new module takes its place in `LAYERS`; a test that fails here names the
//! file and the import that points the wrong way.

use std::path::{Path, PathBuf};

/// Bottom to top: the event model and what the process gives every component, the
/// building blocks, the data path (filters → sources → stages → sinks), the daemon that
/// assembles it, and what stands beside it.
const LAYERS: &[&str] = &[
    "events", "rng", "runtime", "encode", "geometry", "formats", "infer", "features", "sim", "draw", "filter",
    "source", "stage", "sink", "daemon", "eval", "train",
];

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The file's code without its test module (by convention the file's last item).
fn without_tests(text: &str) -> &str {
    text.find("#[cfg(test)]\nmod tests").map_or(text, |at| &text[..at])
}

#[test]
fn every_module_imports_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let rank = |module: &str| LAYERS.iter().position(|m| *m == module);
    let mut wrong = Vec::new();
    for file in &files {
        let relative = file.strip_prefix(&src).unwrap();
        let first = relative.components().next().unwrap().as_os_str().to_str().unwrap();
        let module = first.trim_end_matches(".rs");
        // The crate root and the command line sit above everything.
        if matches!(module, "lib" | "main" | "cli") {
            continue;
        }
        let own = rank(module).unwrap_or_else(|| panic!("src/{module}: not in LAYERS (tests/layering.rs)"));
        let text = std::fs::read_to_string(file).unwrap();
        for (at, _) in without_tests(&text).match_indices("crate::") {
            let name: String = text[at + 7..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            if name == module {
                continue;
            }
            match rank(&name) {
                Some(r) if r < own => {}
                _ => {
                    let line = text[..at].lines().count();
                    wrong.push(format!("src/{}:{line}: {module} imports crate::{name}", relative.display()));
                }
            }
        }
    }
    assert!(files.len() > 50, "read the sources: {}", files.len());
    assert!(wrong.is_empty(), "imports that point up or sideways:\n{}", wrong.join("\n"));
}

#[test]
fn no_source_file_is_past_800_lines() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let lines = std::fs::read_to_string(f).unwrap().lines().count();
            (lines > 800).then(|| format!("{} ({lines} lines)", f.strip_prefix(&src).unwrap().display()))
        })
        .collect();
    assert!(long.is_empty(), "a file past ~800 lines is two concepts: {long:?}");
}
