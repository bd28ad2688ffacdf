//! The MCAP recorder: frame results in an MCAP log that Foxglove opens, through the
//! `foxglove` crate's MCAP writer, on the channels of [`super::foxglove::FoxgloveChannels`]
//! (`/eventpoint/<camera>/{frame,annotations,features,matches,homography}`: the Tencode
//! picture as `foxglove.RawImage` and the overlay as `foxglove.ImageAnnotations` in
//! protobuf, the typed messages in JSON with their schemas), logged at the frames' window
//! ends (the event clock), in nanoseconds.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::{Context, McapWriterHandle};

use super::foxglove::FoxgloveChannels;
use crate::encode::RgbFrame;
use crate::stage::chain::FrameResult;

/// `[record]`.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordSection {
    /// Record frames, keypoints and features to this MCAP file.
    pub mcap: Option<PathBuf>,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct RecordError {
    /// The MCAP file.
    pub path: PathBuf,
    /// What failed.
    pub message: String,
}

/// Numbered files [`McapRecorder::create_new`] tries beside a recording that exists.
const MAX_NUMBERED_RECORDINGS: usize = 10_000;

/// Writes frame results to an MCAP file; call [`McapRecorder::finish`] to close it.
pub struct McapRecorder {
    /// The channels' context: they close when it goes.
    _context: Arc<Context>,
    writer: McapWriterHandle<BufWriter<File>>,
    channels: FoxgloveChannels,
    path: PathBuf,
}

impl McapRecorder {
    /// Creates `path` (replacing a file there) for the camera named `camera`: what a
    /// command's explicit output does.
    pub fn create(path: &Path, camera: &str) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|e| RecordError { path: path.into(), message: e.to_string() })?;
        Self::on(file, path, camera)
    }

    /// Creates a new file for the camera named `camera`: `path` if nothing is there, else
    /// the first free `<stem>.1.<ext>`, `<stem>.2.<ext>`, ... — so that a restarted
    /// service never truncates what it recorded before. [`McapRecorder::path`] says which.
    pub fn create_new(path: &Path, camera: &str) -> Result<Self, RecordError> {
        let (stem, ext) = (path.file_stem().unwrap_or_default().to_string_lossy(), path.extension());
        for n in 0..MAX_NUMBERED_RECORDINGS {
            let candidate = match (n, ext) {
                (0, _) => path.to_path_buf(),
                (n, Some(ext)) => path.with_file_name(format!("{stem}.{n}.{}", ext.to_string_lossy())),
                (n, None) => path.with_file_name(format!("{stem}.{n}")),
            };
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&candidate) {
                Ok(file) => return Self::on(file, &candidate, camera),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(RecordError { path: candidate, message: e.to_string() }),
            }
        }
        Err(RecordError {
            path: path.into(),
            message: format!("it and {MAX_NUMBERED_RECORDINGS} numbered recordings beside it exist; move some away"),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A recorder writing to the opened `file` at `path`.
    fn on(file: File, path: &Path, camera: &str) -> Result<Self, RecordError> {
        let err = |e: &dyn std::fmt::Display| RecordError { path: path.into(), message: e.to_string() };
        let context = Context::new();
        let writer = context.mcap_writer().create(BufWriter::new(file)).map_err(|e| err(&e))?;
        let channels = FoxgloveChannels::on(&context, camera).map_err(|e| err(&e))?;
        Ok(Self { _context: context, writer, channels, path: path.into() })
    }

    /// Records one frame: its Tencode picture, its keypoints and tracks drawn, its
    /// features, matches and homographies.
    pub fn record(&mut self, frame: &RgbFrame, result: &FrameResult) -> Result<(), RecordError> {
        self.channels.log(frame, result);
        Ok(())
    }

    /// Writes the summary and closes the file, leaving a valid MCAP.
    pub fn finish(self) -> Result<(), RecordError> {
        self.writer.close().map(|_| ()).map_err(|e| RecordError { path: self.path.clone(), message: e.to_string() })
    }
}
