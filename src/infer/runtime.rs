//! Finding and starting ONNX Runtime, once per process.
//!
//! The shared library is loaded at run time (`ort`'s `load-dynamic`), from the first of:
//! `$ORT_DYLIB_PATH`; a `libonnxruntime.so.*` next to the executable; the PyPI
//! `onnxruntime` wheel that `python3` imports (`<site-packages>/onnxruntime/capi/`).
//! `scripts/setup` installs that wheel. ONNX Runtime allows one environment per process,
//! so it lives in a `OnceLock` shared by every session (tests run as threads).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Oldest ONNX Runtime accepted (the `ort` API level the crate is built for).
pub const MIN_VERSION: (u32, u32) = (1, 31);
/// How to install it, for error messages.
pub const INSTALL_HINT: &str = "install it with `scripts/setup` (pip install onnxruntime==1.32.0) or set ORT_DYLIB_PATH to a libonnxruntime.so.1.3x file";

/// Why ONNX Runtime could not be started.
#[derive(Clone, Debug, thiserror::Error)]
pub enum RuntimeError {
    /// No library was found.
    #[error("ONNX Runtime not found (looked in {looked}); {INSTALL_HINT}")]
    NotFound {
        /// The places searched.
        looked: String,
    },
    /// A library was found but is too old.
    #[error("{path}: ONNX Runtime {found} is older than {}.{}; {INSTALL_HINT}", MIN_VERSION.0, MIN_VERSION.1)]
    TooOld {
        /// The library.
        path: PathBuf,
        /// Its version.
        found: String,
    },
    /// Loading or initializing failed.
    #[error("{path}: ONNX Runtime failed to start: {message}")]
    Start {
        /// The library.
        path: PathBuf,
        /// What it said.
        message: String,
    },
}

static ENVIRONMENT: OnceLock<Result<(ort::environment::Environment, PathBuf), RuntimeError>> = OnceLock::new();

/// The process's ONNX Runtime environment, started on first use.
pub fn environment() -> Result<&'static ort::environment::Environment, RuntimeError> {
    let started = ENVIRONMENT.get_or_init(|| {
        let path = find_library()?;
        let start_error =
            |e: &dyn std::fmt::Display| RuntimeError::Start { path: path.clone(), message: e.to_string() };
        let builder = ort::init_from(&path).map_err(|e| start_error(&e))?;
        let env = builder.with_name("eventpoint").build().map_err(|e| start_error(&e))?;
        tracing::info!(library = %path.display(), "ONNX Runtime started");
        Ok((env, path))
    });
    started.as_ref().map(|(env, _)| env).map_err(Clone::clone)
}

/// The library in use, once [`environment`] has started it.
pub fn library_path() -> Option<&'static Path> {
    ENVIRONMENT.get()?.as_ref().ok().map(|(_, p)| p.as_path())
}

/// Locates `libonnxruntime.so.<version>` (see the module doc for the order).
pub fn find_library() -> Result<PathBuf, RuntimeError> {
    let mut looked = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return check_version(p);
        }
        looked.push(format!("ORT_DYLIB_PATH={} (no such file)", p.display()));
    }
    if let Some(dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        if let Some(p) = newest_in(&dir) {
            return check_version(p);
        }
        looked.push(dir.display().to_string());
    }
    match python_wheel_dir() {
        Some(dir) => {
            if let Some(p) = newest_in(&dir) {
                return check_version(p);
            }
            looked.push(dir.display().to_string());
        }
        None => looked.push("python3's onnxruntime package (not importable)".into()),
    }
    Err(RuntimeError::NotFound { looked: looked.join(", ") })
}

/// The `capi` folder of the `onnxruntime` package python3 imports.
fn python_wheel_dir() -> Option<PathBuf> {
    let out = std::process::Command::new("python3")
        .args(["-c", "import onnxruntime, os; print(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi'))"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    out.status.success().then(|| PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// The `libonnxruntime.so.X.Y.Z` with the highest version in `dir` (the wheel has no
/// unversioned link, and the path must name the versioned file).
fn newest_in(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| Some((version_of(&p)?, p)))
        .max()
        .map(|(_, p)| p)
}

/// `(major, minor, patch)` from a `libonnxruntime.so.X.Y.Z` file name.
fn version_of(path: &Path) -> Option<(u32, u32, u32)> {
    let v = path.file_name()?.to_str()?.strip_prefix("libonnxruntime.so.")?;
    let mut parts = v.split('.').map(|p| p.parse::<u32>().ok());
    Some((parts.next()??, parts.next().flatten().unwrap_or(0), parts.next().flatten().unwrap_or(0)))
}

fn check_version(path: PathBuf) -> Result<PathBuf, RuntimeError> {
    match version_of(&path) {
        Some((major, minor, patch)) if (major, minor) < MIN_VERSION => {
            Err(RuntimeError::TooOld { path, found: format!("{major}.{minor}.{patch}") })
        }
        _ => Ok(path),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_come_from_file_names() {
        assert_eq!(version_of(Path::new("/x/libonnxruntime.so.1.32.0")), Some((1, 32, 0)));
        assert_eq!(version_of(Path::new("/x/libonnxruntime.so")), None);
        assert!(matches!(
            check_version(PathBuf::from("/x/libonnxruntime.so.1.20.1")),
            Err(RuntimeError::TooOld { .. })
        ));
    }
}
