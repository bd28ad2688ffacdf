//! An MCAP recorder of frame results, in JSON with JSON-schema schemas, under topics
//! `/eventpoint/<camera>/{frame,annotations,features,matches,homography}`:
//!
//! - `frame`: the Tencode frame as `foxglove.RawImage` (`rgb8`, data in base64);
//! - `annotations`: keypoints as `foxglove.ImageAnnotations` points, drawn over the frame;
//! - `features`, `matches`, `homography`: the messages the zenoh sink publishes
//!   ([`super::messages`]), with the schemas generated from their types.
//!
//! Log times are the frames' window ends (the event clock), in nanoseconds.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use base64::Engine;
use serde_json::json;

use super::messages::{FrameMessages, schema_name, schemas};
use crate::encode::RgbFrame;
use crate::stage::chain::FrameResult;

const RAW_IMAGE_SCHEMA: &str = r#"{"title":"foxglove.RawImage","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"width":{"type":"integer"},"height":{"type":"integer"},"encoding":{"type":"string"},"step":{"type":"integer"},"data":{"type":"string","contentEncoding":"base64"}}}"#;
const ANNOTATIONS_SCHEMA: &str = r#"{"title":"foxglove.ImageAnnotations","type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"type":{"type":"integer"},"points":{"type":"array","items":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}}},"outline_color":{"type":"object"},"outline_colors":{"type":"array"},"fill_color":{"type":"object"},"thickness":{"type":"number"}}}},"texts":{"type":"array"}}}"#;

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
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    camera: String,
    channels: [u16; 5],
    sequence: u32,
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
        let mut writer = mcap::Writer::new(BufWriter::new(file)).map_err(|e| err(&e))?;
        let mut channel = |schema: &str, data: &str, topic: &str| -> Result<u16, RecordError> {
            let id = writer.add_schema(schema, "jsonschema", data.as_bytes()).map_err(|e| err(&e))?;
            writer
                .add_channel(id, &format!("/eventpoint/{camera}/{topic}"), "json", &BTreeMap::new())
                .map_err(|e| err(&e))
        };
        let schema = |key: &str| {
            let (_, schema) = schemas().into_iter().find(|(k, _)| *k == key).expect("every frame message has a schema");
            schema.to_string()
        };
        let channels = [
            channel("foxglove.RawImage", RAW_IMAGE_SCHEMA, "frame")?,
            channel("foxglove.ImageAnnotations", ANNOTATIONS_SCHEMA, "annotations")?,
            channel(&schema_name("features"), &schema("features"), "features")?,
            channel(&schema_name("matches"), &schema("matches"), "matches")?,
            channel(&schema_name("homography"), &schema("homography"), "homography")?,
        ];
        Ok(Self { writer, path: path.into(), camera: camera.into(), channels, sequence: 0 })
    }

    /// Records one frame: its Tencode picture, its keypoints drawn, its features, matches
    /// and homographies.
    pub fn record(&mut self, frame: &RgbFrame, result: &FrameResult) -> Result<(), RecordError> {
        let t_ns = (result.window.t1_us.max(0) as u64) * 1000;
        let stamp = json!({"sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000});
        let image = json!({
            "timestamp": stamp, "frame_id": self.camera, "width": frame.width, "height": frame.height,
            "encoding": "rgb8", "step": 3 * frame.width,
            "data": base64::engine::general_purpose::STANDARD.encode(&frame.data),
        });
        // Foxglove puts pixel (0, 0)'s top-left corner at (0, 0): pixel centres are at +0.5.
        let points: Vec<_> = result.keypoints.iter().map(|k| json!({"x": k.x + 0.5, "y": k.y + 0.5})).collect();
        let annotations = json!({
            "circles": [], "texts": [],
            "points": [{
                "timestamp": stamp, "type": 1, "points": points,
                "outline_color": {"r": 0.0, "g": 1.0, "b": 0.0, "a": 1.0}, "outline_colors": [],
                "fill_color": {"r": 0.0, "g": 1.0, "b": 0.0, "a": 1.0}, "thickness": 3.0,
            }],
        });
        let m = FrameMessages::of(&self.camera, result);
        let messages = [
            image,
            annotations,
            serde_json::to_value(&m.features).expect("messages serialize"),
            serde_json::to_value(&m.matches).expect("messages serialize"),
            serde_json::to_value(&m.homography).expect("messages serialize"),
        ];
        for (channel, message) in self.channels.iter().zip(messages) {
            let header = mcap::records::MessageHeader {
                channel_id: *channel,
                sequence: self.sequence,
                log_time: t_ns,
                publish_time: t_ns,
            };
            let bytes = serde_json::to_vec(&message).expect("JSON values serialize");
            self.writer
                .write_to_known_channel(&header, &bytes)
                .map_err(|e| RecordError { path: self.path.clone(), message: e.to_string() })?;
        }
        self.sequence += 1;
        Ok(())
    }

    /// Writes the summary and closes the file, leaving a valid MCAP.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.writer.finish().map(|_| ()).map_err(|e| RecordError { path: self.path.clone(), message: e.to_string() })
    }
}
