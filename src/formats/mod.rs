//! Event file formats: streaming readers, writers, and format detection.
//!
//! Every reader decodes in chunks with constant memory and hands out [`EventBatch`]es.
//! Bad input never panics: it gives a [`ReadError`] naming the file and the byte offset
//! (binary formats) or line (text formats), or a repair that is counted in the
//! [`DecodeReport`] and documented on the format's module.

pub mod aedat4;
pub mod dat;
#[cfg(feature = "dsec")]
pub mod dsec;
#[cfg(feature = "dsec")]
pub mod dsec_stereo;
pub mod event_packet;
pub mod evt2;
pub mod evt3;
pub mod mcap_events;
pub mod ncaltech;
pub mod npy;
pub mod points;
mod prophesee_header;
pub mod ros2_types;
pub mod rosbag2;
mod source;
pub mod text;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::events::{EventBatch, SensorSize};
pub use source::ByteSource;

/// The signature at the start of every HDF5 file.
const HDF5_MAGIC: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// Events decoded per call of [`EventReader::next_batch`] (about 1.3 MB of columns).
pub const DEFAULT_BATCH_EVENTS: usize = 1 << 17;

/// A supported event file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Text, one event a line: `t[s] x y p` (RPG Event Camera Dataset), `p` in {0, 1}.
    Rpg,
    /// CSV with a header naming the columns (see [`text`]).
    Csv,
    /// Prophesee EVT 2.0 `.raw`.
    Evt2,
    /// Prophesee EVT 3.0 `.raw`.
    Evt3,
    /// Prophesee `.dat` (CD events, 8 bytes each).
    Dat,
    /// iniVation AEDAT 4.0.
    Aedat4,
    /// NumPy `.npy`, a structured array with fields t, x, y, p, or an (N, 4) array.
    Npy,
    /// DSEC `events.h5` (HDF5, Blosc-Zstd); needs the `dsec` cargo feature.
    Dsec,
    /// MCAP logs of ROS 2 `event_camera_msgs/msg/EventPacket` (every event_camera_codecs
    /// encoding, see [`event_packet`]).
    Mcap,
    /// rosbag2 bags of EventPackets: a directory with `metadata.yaml` and `.db3` or
    /// `.mcap` files, or one `.db3` file ([`rosbag2`]).
    Rosbag2,
    /// N-Caltech101 / N-MNIST `.bin`: 5 bytes an event ([`ncaltech`]).
    Ncaltech,
}

impl Format {
    /// Every format, for listings.
    pub const ALL: [Format; 11] = [
        Format::Rpg,
        Format::Csv,
        Format::Evt2,
        Format::Evt3,
        Format::Dat,
        Format::Aedat4,
        Format::Npy,
        Format::Dsec,
        Format::Mcap,
        Format::Rosbag2,
        Format::Ncaltech,
    ];

    /// Short lowercase name, as accepted by `--format`.
    pub fn name(self) -> &'static str {
        match self {
            Format::Rpg => "rpg",
            Format::Csv => "csv",
            Format::Evt2 => "evt2",
            Format::Evt3 => "evt3",
            Format::Dat => "dat",
            Format::Aedat4 => "aedat4",
            Format::Npy => "npy",
            Format::Dsec => "dsec",
            Format::Mcap => "mcap",
            Format::Rosbag2 => "rosbag2",
            Format::Ncaltech => "ncaltech",
        }
    }

    /// Whether [`open_writer`] can write this format.
    pub fn writable(self) -> bool {
        matches!(self, Format::Rpg | Format::Csv | Format::Npy | Format::Evt3)
    }

    /// The format a file name's extension suggests, where it is unambiguous.
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "txt" => Format::Rpg,
            "csv" => Format::Csv,
            "dat" => Format::Dat,
            "aedat4" => Format::Aedat4,
            "npy" => Format::Npy,
            "evt3" => Format::Evt3,
            "evt2" => Format::Evt2,
            "h5" | "hdf5" => Format::Dsec,
            "mcap" => Format::Mcap,
            "db3" => Format::Rosbag2,
            _ => return None,
        })
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why reading an event file failed. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The operating system could not open or read the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The bytes do not follow the format.
    #[error("{path}: byte {offset}: {what}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Offset of the offending byte from the start of the file.
        offset: u64,
        /// What is wrong there.
        what: String,
    },
    /// The file ends in the middle of a record.
    #[error("{path}: truncated at byte {offset}: {what}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Offset where the incomplete record starts.
        offset: u64,
        /// What was being read.
        what: String,
    },
    /// A text line that cannot be parsed.
    #[error("{path}: line {line}: {what}")]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// What is wrong on it.
        what: String,
    },
    /// The format needs a cargo feature this build lacks, or a file rather than a stream.
    #[error("{path}: {what}")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is missing.
        what: String,
    },
    /// The format could not be recognized.
    #[error("{path}: unknown event file format ({why}); name one with --format")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// What was looked at.
        why: String,
    },
}

impl ReadError {
    pub(crate) fn corrupt(path: &Path, offset: u64, what: impl Into<String>) -> Self {
        ReadError::Corrupt { path: path.to_path_buf(), offset, what: what.into() }
    }

    pub(crate) fn truncated(path: &Path, offset: u64, what: impl Into<String>) -> Self {
        ReadError::Truncated { path: path.to_path_buf(), offset, what: what.into() }
    }

    pub(crate) fn bad_line(path: &Path, line: u64, what: impl Into<String>) -> Self {
        ReadError::BadLine { path: path.to_path_buf(), line, what: what.into() }
    }

    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        ReadError::Io { path: path.to_path_buf(), source }
    }
}

/// What to do with an event whose coordinates lie outside the sensor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum OutOfSensor {
    /// Stop with a [`ReadError`] naming where the event is.
    #[default]
    Error,
    /// Drop the event and count it in [`DecodeReport::out_of_sensor_dropped`].
    Drop,
}

/// How to read a file; the defaults detect everything.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// Format to use instead of detecting it.
    pub format: Option<Format>,
    /// Sensor size to use where the file has none, or instead of the file's.
    pub sensor: Option<SensorSize>,
    /// Policy for coordinates outside the sensor.
    pub out_of_sensor: OutOfSensor,
    /// Events per batch (a hint; a batch may be somewhat larger).
    pub batch_events: usize,
    /// The topic of a log with several (ROS 2 MCAP logs and bags): its event packets are
    /// read, the others skipped and counted; `None`: the first topic with event packets.
    pub topic: Option<String>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            format: None,
            sensor: None,
            out_of_sensor: OutOfSensor::Error,
            batch_events: DEFAULT_BATCH_EVENTS,
            topic: None,
        }
    }
}

/// Counted repairs and skipped content of one read, so that nothing is lost silently.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct DecodeReport {
    /// Events dropped because they lay outside the sensor (policy [`OutOfSensor::Drop`]).
    pub out_of_sensor_dropped: u64,
    /// Events whose timestamp is smaller than the one before; they are kept as decoded.
    pub time_backsteps: u64,
    /// Rollovers of the format's timestamp counter that were unwrapped.
    pub time_rollovers: u64,
    /// External-trigger edges: not CD events, so not in the batches; readers keep them
    /// apart ([`EventReader::take_triggers`]).
    pub trigger_events: u64,
    /// Words or records of kinds that carry no CD event and were skipped (by kind).
    pub skipped: BTreeMap<String, u64>,
}

impl DecodeReport {
    pub(crate) fn skip(&mut self, kind: &str, n: u64) {
        *self.skipped.entry(kind.to_string()).or_insert(0) += n;
    }

    /// Counts the trigger edges `pending` could not keep (its caller never took them).
    pub(crate) fn skip_untaken_triggers(&mut self, pending: &crate::events::PendingTriggers) {
        if pending.overflowed() > 0 {
            let what = format!(
                "external-trigger events never taken (more than {} waiting)",
                crate::events::PendingTriggers::CAPACITY
            );
            self.skip(&what, pending.overflowed());
        }
    }

    /// One line per thing skipped or dropped, for warnings (empty: nothing was).
    pub fn losses(&self) -> Vec<String> {
        let mut lines: Vec<String> = self.skipped.iter().map(|(kind, n)| format!("skipped {n} {kind}")).collect();
        if self.out_of_sensor_dropped > 0 {
            lines.push(format!("dropped {} events outside the sensor", self.out_of_sensor_dropped));
        }
        if self.trigger_events > 0 {
            lines.push(format!("{} external-trigger events kept apart (not CD events)", self.trigger_events));
        }
        lines
    }

    /// [`DecodeReport::losses`] as a note to append to a message: ` (a, b)`, or nothing.
    pub fn losses_note(&self) -> String {
        let losses = self.losses();
        if losses.is_empty() { String::new() } else { format!(" ({})", losses.join(", ")) }
    }
}

/// Format-specific decoding behind [`EventReader`].
pub(crate) trait Decoder: Send {
    /// Appends the next events to `out` (at least one unless the stream ended).
    /// Returns `Ok(false)` once the stream has ended and nothing was appended.
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError>;
    /// The sensor size, from the file or the options.
    fn sensor(&self) -> Option<SensorSize>;
    /// Counters of what was repaired or skipped so far.
    fn report(&self) -> DecodeReport;
    /// Bytes of the input consumed so far (for progress).
    fn position(&self) -> u64;
    /// External-trigger edges decoded since the last call, where the format has them
    /// (EVT3 `EXT_TRIGGER` words, ROS 2 `trigger` and `evt3` packets).
    fn take_triggers(&mut self) -> Vec<crate::events::Trigger> {
        Vec::new()
    }
    /// ROS time minus sensor time, ns, where the format stamps its packets (ROS 2).
    fn ros_offset_ns(&self) -> Option<i64> {
        None
    }
    /// Decodes only `share` of the input from now on, skipping the rest undecoded
    /// (counted in [`Decoder::skipped_events`]); `false` where the format cannot skip.
    fn set_keep_share(&mut self, _share: f64) -> bool {
        false
    }
    /// Events skipped undecoded so far.
    fn skipped_events(&self) -> u64 {
        0
    }
    /// Jumps over up to `bytes` of the input unread, to go on where the stream is
    /// now: returns the bytes jumped over (`None` where the format cannot jump).
    fn jump(&mut self, _bytes: u64) -> Result<Option<u64>, ReadError> {
        Ok(None)
    }
}

/// A streaming reader over one event file of any supported format.
pub struct EventReader {
    path: PathBuf,
    format: Format,
    decoder: Box<dyn Decoder>,
    batch_events: usize,
    last_t_us: i64,
    time_backsteps: u64,
}

impl EventReader {
    /// Opens `path`, detecting the format unless `options.format` names one.
    pub fn open(path: impl AsRef<Path>, options: &ReadOptions) -> Result<Self, ReadError> {
        let path = path.as_ref();
        if options.format == Some(Format::Rosbag2) || (options.format.is_none() && path.is_dir()) {
            return Self::open_rosbag2(path, options);
        }
        let mut file = File::open(path).map_err(|e| ReadError::io(path, e))?;
        let mut magic = [0u8; 16];
        let read = file.read(&mut magic).map_err(|e| ReadError::io(path, e))?;
        let is_hdf5 = magic[..read].starts_with(HDF5_MAGIC);
        if options.format == Some(Format::Dsec) || (options.format.is_none() && is_hdf5) {
            return Self::open_dsec(path, options);
        }
        if options.format.is_none() && magic[..read].starts_with(rosbag2::SQLITE_MAGIC) {
            return Self::open_rosbag2(path, options);
        }
        let file = File::open(path).map_err(|e| ReadError::io(path, e))?;
        Self::from_reader(Box::new(file), path, options)
    }

    fn open_rosbag2(path: &Path, options: &ReadOptions) -> Result<Self, ReadError> {
        Ok(Self {
            path: path.to_path_buf(),
            format: Format::Rosbag2,
            decoder: Box::new(rosbag2::Rosbag2Decoder::open(path, options)?),
            batch_events: options.batch_events.max(1),
            last_t_us: i64::MIN,
            time_backsteps: 0,
        })
    }

    #[cfg(feature = "dsec")]
    fn open_dsec(path: &Path, options: &ReadOptions) -> Result<Self, ReadError> {
        Ok(Self {
            path: path.to_path_buf(),
            format: Format::Dsec,
            decoder: Box::new(dsec::DsecDecoder::open(path, options)?),
            batch_events: options.batch_events.max(1),
            last_t_us: i64::MIN,
            time_backsteps: 0,
        })
    }

    #[cfg(not(feature = "dsec"))]
    fn open_dsec(path: &Path, _options: &ReadOptions) -> Result<Self, ReadError> {
        Err(ReadError::Unsupported {
            path: path.to_path_buf(),
            what: "DSEC/HDF5 files need the `dsec` cargo feature: `scripts/setup` (libhdf5-dev), then build with `--features dsec`".into(),
        })
    }

    /// Reads events from any byte stream; `path` is the name used in errors.
    pub fn from_reader(input: Box<dyn Read + Send>, path: &Path, options: &ReadOptions) -> Result<Self, ReadError> {
        let mut src = ByteSource::new(input, path.to_path_buf());
        let format = match options.format {
            Some(f) => f,
            None => detect(&mut src)?,
        };
        let decoder: Box<dyn Decoder> = match format {
            Format::Rpg => Box::new(text::TextDecoder::new(src, options, text::Dialect::Rpg)?),
            Format::Csv => Box::new(text::TextDecoder::new(src, options, text::Dialect::Csv)?),
            Format::Evt2 => Box::new(evt2::Evt2Decoder::new(src, options)?),
            Format::Evt3 => Box::new(evt3::Evt3FileDecoder::new(src, options)?),
            Format::Dat => Box::new(dat::DatDecoder::new(src, options)?),
            Format::Aedat4 => Box::new(aedat4::Aedat4Decoder::new(src, options)?),
            Format::Npy => Box::new(npy::NpyDecoder::new(src, options)?),
            Format::Mcap => Box::new(mcap_events::McapDecoder::new(src, options)?),
            Format::Ncaltech => Box::new(ncaltech::NcaltechDecoder::new(src, options)),
            Format::Dsec | Format::Rosbag2 => {
                return Err(ReadError::Unsupported {
                    path: path.to_path_buf(),
                    what: format!("{format} is read from a file or directory, not a stream"),
                });
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            format,
            decoder,
            batch_events: options.batch_events.max(1),
            last_t_us: i64::MIN,
            time_backsteps: 0,
        })
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The format in use.
    pub fn format(&self) -> Format {
        self.format
    }

    /// The sensor size, from the file's header or the options; `None` if neither says.
    pub fn sensor(&self) -> Option<SensorSize> {
        self.decoder.sensor()
    }

    /// Clears `out` and fills it with the next events. Returns `Ok(false)` at the end.
    pub fn next_batch(&mut self, out: &mut EventBatch) -> Result<bool, ReadError> {
        out.clear();
        while out.is_empty() {
            if !self.decoder.decode(out, self.batch_events)? {
                return Ok(false);
            }
        }
        let mut last = self.last_t_us;
        let mut backsteps = 0u64;
        for &t in &out.t_us {
            backsteps += (t < last) as u64;
            last = t;
        }
        self.last_t_us = last;
        self.time_backsteps += backsteps;
        Ok(true)
    }

    /// Sets how many events [`EventReader::next_batch`] decodes at most from now on.
    pub fn set_batch_events(&mut self, batch_events: usize) {
        self.batch_events = batch_events.max(1);
    }

    /// How many events [`EventReader::next_batch`] decodes at most.
    pub fn batch_events(&self) -> usize {
        self.batch_events
    }

    /// Decodes only `share` (0 to 1) of the input from now on, spread evenly through it,
    /// and skips the rest undecoded, counting its events ([`EventReader::skipped_events`]):
    /// how a reader keeps up with a sensor faster than it can decode. `false` where the
    /// format cannot skip (every event is then decoded). EVT 3.0 skips blocks of ~1000 words.
    pub fn set_keep_share(&mut self, share: f64) -> bool {
        self.decoder.set_keep_share(share)
    }

    /// Events skipped undecoded so far ([`EventReader::set_keep_share`]).
    pub fn skipped_events(&self) -> u64 {
        self.decoder.skipped_events()
    }

    /// Jumps over up to `bytes` of the input unread and unscanned (the events in them
    /// are not known, only the bytes), then finds its footing again in the stream:
    /// what a reader far behind a sensor does when even skipping blocks cannot catch
    /// up. Returns the bytes jumped over, `None` where the format cannot jump (EVT 3.0
    /// can: it resumes decoding once a TIME_HIGH, an ADDR_Y and a VECT_BASE_X have set
    /// its registers again, the events before that skipped and counted).
    pub fn jump(&mut self, bytes: u64) -> Result<Option<u64>, ReadError> {
        self.decoder.jump(bytes)
    }

    /// Reads every remaining event into one batch.
    pub fn read_all(&mut self) -> Result<EventBatch, ReadError> {
        let mut all = EventBatch::default();
        let mut batch = EventBatch::default();
        while self.next_batch(&mut batch)? {
            all.extend_from(&batch);
        }
        Ok(all)
    }

    /// Bytes of the input consumed so far.
    pub fn position(&self) -> u64 {
        self.decoder.position()
    }

    /// What was repaired or skipped so far.
    pub fn report(&self) -> DecodeReport {
        let mut r = self.decoder.report();
        r.time_backsteps = self.time_backsteps;
        r
    }

    /// External-trigger edges read since the last call, in order: EVT3 `EXT_TRIGGER`
    /// words (files and ROS 2 `evt3` packets) and ROS 2 `trigger` packets. Other formats
    /// count theirs in the report. At most [`PendingTriggers::CAPACITY`] wait between
    /// calls; edges beyond are counted in the report.
    ///
    /// [`PendingTriggers::CAPACITY`]: crate::events::PendingTriggers::CAPACITY
    pub fn take_triggers(&mut self) -> Vec<crate::events::Trigger> {
        self.decoder.take_triggers()
    }

    /// ROS time minus sensor time, ns, from the last ROS 2 packet's header stamp (`None`
    /// for formats without one).
    pub fn ros_offset_ns(&self) -> Option<i64> {
        self.decoder.ros_offset_ns()
    }
}

/// Reads a whole file with default options: its events and sensor size.
pub fn read_file(path: impl AsRef<Path>) -> Result<(EventBatch, Option<SensorSize>), ReadError> {
    let mut reader = EventReader::open(path, &ReadOptions::default())?;
    let events = reader.read_all()?;
    Ok((events, reader.sensor()))
}

/// Reads the events with `t0_us <= t < t1_us`, stopping once the stream has passed `t1_us`.
pub fn read_window(
    path: impl AsRef<Path>,
    options: &ReadOptions,
    t0_us: i64,
    t1_us: i64,
) -> Result<(EventBatch, Option<SensorSize>), ReadError> {
    let mut read = read_windows(path, options, &[(t0_us, t1_us)])?;
    Ok((read.windows.remove(0), read.sensor))
}

/// The events of several windows of one file, read in one pass.
#[derive(Clone, Debug)]
pub struct WindowsRead {
    /// The events of each window, in the order asked.
    pub windows: Vec<EventBatch>,
    /// The file's sensor size, if known.
    pub sensor: Option<SensorSize>,
    /// First timestamp of the file.
    pub t_first_us: Option<i64>,
    /// Last timestamp read (the file's last when `reached_end`).
    pub t_last_us: Option<i64>,
    /// Whether the whole file was read.
    pub reached_end: bool,
}

/// Reads the events of each `[t0_us, t1_us)` window, stopping once the stream has passed
/// the last window's end.
pub fn read_windows(
    path: impl AsRef<Path>,
    options: &ReadOptions,
    windows: &[(i64, i64)],
) -> Result<WindowsRead, ReadError> {
    let mut reader = EventReader::open(path, options)?;
    let end = windows.iter().map(|w| w.1).max().unwrap_or(i64::MIN);
    let mut out = vec![EventBatch::default(); windows.len()];
    let mut batch = EventBatch::default();
    let (mut t_first_us, mut t_last_us, mut reached_end) = (None, None, true);
    while reader.next_batch(&mut batch)? {
        t_first_us.get_or_insert(batch.t_us[0]);
        t_last_us = batch.t_us.last().copied();
        for (w, dest) in windows.iter().zip(out.iter_mut()) {
            for i in 0..batch.len() {
                if (w.0..w.1).contains(&batch.t_us[i]) {
                    dest.push(batch.get(i));
                }
            }
        }
        if batch.t_us[0] >= end {
            reached_end = false;
            break;
        }
    }
    Ok(WindowsRead { windows: out, sensor: reader.sensor(), t_first_us, t_last_us, reached_end })
}

/// Looks at the start of the stream (without consuming it) to name its format.
fn detect(src: &mut ByteSource) -> Result<Format, ReadError> {
    let head = src.peek(4096)?.to_vec();
    let path = src.path().to_path_buf();
    if head.starts_with(aedat4::MAGIC) {
        return Ok(Format::Aedat4);
    }
    if head.starts_with(npy::MAGIC) {
        return Ok(Format::Npy);
    }
    if head.starts_with(mcap_events::MAGIC) {
        return Ok(Format::Mcap);
    }
    // `.bin` names many things: N-Caltech101 only when its records read as events. Before
    // the `%` header: a sample whose first event lies in column 37 starts with `%`.
    let is_bin = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("bin"));
    if is_bin && ncaltech::plausible(&head, head.len() < 4096) {
        return Ok(Format::Ncaltech);
    }
    if head.first() == Some(&b'%') {
        let text = String::from_utf8_lossy(&head).to_ascii_lowercase();
        let header_lines: Vec<&str> = text.lines().take_while(|l| l.starts_with('%')).collect();
        let says = |needle: &str| header_lines.iter().any(|l| l.contains(needle));
        if says("evt 3.0") || says("format evt3") {
            return Ok(Format::Evt3);
        }
        if says("evt 2.0") || says("format evt2") {
            return Ok(Format::Evt2);
        }
        if Format::from_extension(&path) == Some(Format::Dat) || says("% version") || says("% data file") {
            return Ok(Format::Dat);
        }
        return Err(ReadError::UnknownFormat {
            path,
            why: "a `%` header without `evt 2.0`, `evt 3.0` or DAT lines".into(),
        });
    }
    if let Some(f) = Format::from_extension(&path) {
        return Ok(f);
    }
    let first_line = head.split(|&b| b == b'\n').next().unwrap_or(&[]);
    let first_line = String::from_utf8_lossy(first_line);
    let first_field = first_line.trim_start().chars().next();
    if first_line.contains(',') && first_field.is_some_and(|c| c.is_ascii_alphabetic()) {
        return Ok(Format::Csv);
    }
    if first_field.is_some_and(|c| c.is_ascii_digit() || c == '-' || c == '.' || c == '#') {
        return Ok(Format::Rpg);
    }
    Err(ReadError::UnknownFormat { path, why: "no known magic number, header or extension".into() })
}

/// Why writing an event file failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The operating system could not create or write the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The events cannot be represented in the format.
    #[error("{path}: event {index}: {what}")]
    Unrepresentable {
        /// The file.
        path: PathBuf,
        /// Index of the event in the written stream.
        index: u64,
        /// Why it does not fit.
        what: String,
    },
    /// The format has no writer.
    #[error("{path}: writing {format} is not supported (writable: rpg, csv, npy, evt3)")]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The format asked for.
        format: Format,
    },
}

/// A streaming writer of one event file.
pub trait EventWriter {
    /// Appends a batch of events (timestamps should not decrease).
    fn write_batch(&mut self, events: &EventBatch) -> Result<(), WriteError>;
    /// Completes the file (headers that need the event count, buffered bytes).
    fn finish(self: Box<Self>) -> Result<(), WriteError>;
}

/// Creates `path` and a writer for `format` on it.
pub fn open_writer(
    path: &Path,
    format: Format,
    sensor: Option<SensorSize>,
) -> Result<Box<dyn EventWriter>, WriteError> {
    let io = |source| WriteError::Io { path: path.to_path_buf(), source };
    let file = || -> Result<BufWriter<File>, WriteError> {
        Ok(BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?))
    };
    Ok(match format {
        Format::Rpg => Box::new(text::TextWriter::new(file()?, path, text::Dialect::Rpg, sensor)?),
        Format::Csv => Box::new(text::TextWriter::new(file()?, path, text::Dialect::Csv, sensor)?),
        Format::Npy => Box::new(npy::NpyWriter::new(File::create(path).map_err(io)?, path)?),
        Format::Evt3 => Box::new(evt3::Evt3Writer::new(file()?, path, sensor)?),
        other => return Err(WriteError::Unsupported { path: path.to_path_buf(), format: other }),
    })
}

/// Writes a whole batch to `path` in `format`.
pub fn write_file(
    path: &Path,
    format: Format,
    sensor: Option<SensorSize>,
    events: &EventBatch,
) -> Result<(), WriteError> {
    let mut w = open_writer(path, format, sensor)?;
    w.write_batch(events)?;
    w.finish()
}

/// The entry point of the `cargo fuzz` targets (`fuzz/`) and of their regression tests.
pub mod fuzzing {
    use super::*;

    /// Decodes `data` as `format` (detected when `None`) twice — as the file says, and
    /// with a small sensor whose outside events are dropped — in small batches, so that
    /// chunk boundaries and every bounds path are exercised. Returns the event counts;
    /// errors are fine, panics are bugs.
    pub fn decode(data: &[u8], format: Option<Format>) -> [Result<usize, ReadError>; 2] {
        let plain = ReadOptions { format, batch_events: 97, ..ReadOptions::default() };
        let small =
            ReadOptions { sensor: Some(SensorSize::new(64, 48)), out_of_sensor: OutOfSensor::Drop, ..plain.clone() };
        [plain, small].map(|options| {
            let input = Box::new(std::io::Cursor::new(data.to_vec()));
            let mut reader = EventReader::from_reader(input, Path::new("fuzz-input"), &options)?;
            let events = reader.read_all()?;
            let _ = reader.report();
            Ok(events.len())
        })
    }

    /// Decodes `data` as EVT 3.0 words (no header) with and without the AVX-512 chunk
    /// decoder, in odd-sized pieces, under both out-of-sensor policies, and panics if
    /// events or reports differ. Returns the events kept under the `Drop` policy.
    pub fn evt3_decoders_agree(data: &[u8], sensor: Option<SensorSize>) -> usize {
        let decode = |decoder: evt3::Evt3Decoder| {
            let mut decoder = decoder;
            let mut out = EventBatch::default();
            let mut at = 0;
            for piece in data.chunks(2 * 1_531) {
                let result = decoder.decode(piece, at, Path::new("fuzz-input"), &mut out);
                at += piece.len() as u64;
                if result.is_err() {
                    return (out, decoder.report(), result.is_err());
                }
            }
            (out, decoder.report(), false)
        };
        // Where the CPU (or EVENTPOINT_SIMD) leaves only the word loop, the comparison
        // checks it against itself: say which it was.
        eprintln!("EVT3: {} compared with the word loop", evt3::kernel_name());
        let mut kept = 0;
        for policy in [OutOfSensor::Error, OutOfSensor::Drop] {
            let chunked = decode(evt3::Evt3Decoder::new(sensor, policy, 0));
            let words = decode(evt3::Evt3Decoder::new(sensor, policy, 0).word_loop_only());
            assert!(chunked == words, "the chunk decoder and the word loop disagree ({policy:?})");
            kept = chunked.0.len();
        }
        kept
    }
}
