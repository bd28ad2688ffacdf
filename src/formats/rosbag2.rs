//! rosbag2 bags as ROS 2 users record them (`ros2 bag record`): a directory with a
//! `metadata.yaml` naming its storage (`sqlite3`, the Humble default, or `mcap`) and its
//! files in order, or one `.db3` file on its own. The `event_camera_msgs/msg/EventPacket`
//! messages of one topic (`ReadOptions::topic`, else the first recorded) are decoded as
//! one stream across the files ([`super::event_packet`]); other topics are skipped and
//! counted by topic. Errors name the bag file and the message (its row id in a `.db3`,
//! its index in an `.mcap`).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use super::event_packet::{PacketStream, TopicFilter, parse_event_packet};
use super::{ByteSource, DecodeReport, Decoder, ReadError, ReadOptions};
use crate::events::Trigger;
use crate::events::{EventBatch, SensorSize};

/// The first bytes of an SQLite database (a `.db3` bag file).
pub const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// Messages read from a `.db3` per query: memory stays bounded on long bags.
const DB3_CHUNK_MESSAGES: i64 = 256;

/// The part of `metadata.yaml` the reader needs.
#[derive(serde::Deserialize)]
struct Metadata {
    rosbag2_bagfile_information: BagInformation,
}

#[derive(serde::Deserialize)]
struct BagInformation {
    storage_identifier: String,
    relative_file_paths: Vec<PathBuf>,
}

/// One message as a bag or an MCAP log stores it.
pub struct Message {
    /// Its topic.
    pub topic: String,
    /// Its ROS 2 type, e.g. `event_camera_msgs/msg/EventPacket`.
    pub type_name: String,
    /// Where it is, for errors: a `.db3` row id or an `.mcap` message index.
    pub id: i64,
    /// When it was recorded, ns.
    pub log_time_ns: u64,
    /// Its CDR bytes.
    pub data: Vec<u8>,
}

/// The messages of one bag file, in recording order.
enum FileMessages {
    Db3 { db: rusqlite::Connection, path: PathBuf, after_id: i64, chunk: VecDeque<Message> },
    Mcap { messages: Box<mcap::io::MessageReader<ByteSource>>, path: PathBuf, index: i64 },
}

impl FileMessages {
    fn open(path: &Path) -> Result<Self, ReadError> {
        let mut magic = [0u8; 16];
        let is_db3 = std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic))
            .map_err(|e| ReadError::io(path, e))
            .map(|()| magic == SQLITE_MAGIC)?;
        if is_db3 {
            let flags = rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX;
            let db = rusqlite::Connection::open_with_flags(path, flags)
                .map_err(|e| ReadError::corrupt(path, 0, format!("SQLite: {e}")))?;
            return Ok(FileMessages::Db3 { db, path: path.to_path_buf(), after_id: i64::MIN, chunk: VecDeque::new() });
        }
        let file = std::fs::File::open(path).map_err(|e| ReadError::io(path, e))?;
        let src = ByteSource::new(Box::new(file), path.to_path_buf());
        let messages = mcap::io::MessageReader::new_with_options(src, super::mcap_events::reader_options());
        Ok(FileMessages::Mcap { messages: Box::new(messages), path: path.to_path_buf(), index: -1 })
    }

    fn path(&self) -> &Path {
        match self {
            FileMessages::Db3 { path, .. } | FileMessages::Mcap { path, .. } => path,
        }
    }

    fn next(&mut self) -> Result<Option<Message>, ReadError> {
        match self {
            FileMessages::Db3 { db, path, after_id, chunk } => {
                if chunk.is_empty() {
                    let sql = "SELECT m.id, t.name, t.type, m.timestamp, m.data FROM messages m \
                               JOIN topics t ON m.topic_id = t.id WHERE m.id > ?1 ORDER BY m.id LIMIT ?2";
                    let err = |e: rusqlite::Error| {
                        ReadError::corrupt(path, 0, format!("SQLite (is it a rosbag2 .db3?): {e}"))
                    };
                    let mut statement = db.prepare_cached(sql).map_err(err)?;
                    let rows = statement
                        .query_map((*after_id, DB3_CHUNK_MESSAGES), |r| {
                            Ok(Message {
                                id: r.get(0)?,
                                topic: r.get(1)?,
                                type_name: r.get(2)?,
                                log_time_ns: r.get::<_, i64>(3)?.max(0) as u64,
                                data: r.get(4)?,
                            })
                        })
                        .map_err(err)?;
                    for row in rows {
                        chunk.push_back(row.map_err(err)?);
                    }
                    if let Some(last) = chunk.back() {
                        *after_id = last.id;
                    }
                }
                Ok(chunk.pop_front())
            }
            FileMessages::Mcap { messages, path, index } => match messages.next() {
                None => Ok(None),
                Some(Err(e)) => Err(ReadError::corrupt(path, 0, format!("MCAP: {e}"))),
                Some(Ok(m)) => {
                    *index += 1;
                    let type_name = m.channel.schema.as_ref().map_or(String::new(), |s| s.name.clone());
                    Ok(Some(Message {
                        id: *index,
                        topic: m.channel.topic.clone(),
                        type_name,
                        log_time_ns: m.log_time,
                        data: m.data.into_owned(),
                    }))
                }
            },
        }
    }
}

/// The EventPacket messages of one topic of a ROS 2 recording — a rosbag2 bag (directory
/// or `.db3`) or an MCAP log — as recorded (CDR), in order: what `eventpoint publish
/// --ros2` replays as a ROS 2 camera.
pub struct EventPackets {
    decoder: Rosbag2Decoder,
}

impl EventPackets {
    /// The packets of `topic` (`None`: the first topic with EventPackets) in the recording at `path`.
    pub fn open(path: &Path, topic: Option<String>) -> Result<Self, ReadError> {
        let options = ReadOptions { topic, ..ReadOptions::default() };
        Ok(Self { decoder: Rosbag2Decoder::open(path, &options)? })
    }

    /// The topic read.
    pub fn topic(&self) -> Option<&str> {
        self.decoder.topics.topic()
    }

    /// The next packet, `None` at the end.
    pub fn next_packet(&mut self) -> Result<Option<Message>, ReadError> {
        Ok(self.decoder.next_packet()?.map(|(_, m)| m))
    }
}

/// [`Decoder`] over a rosbag2 bag.
pub(crate) struct Rosbag2Decoder {
    files: VecDeque<PathBuf>,
    current: Option<FileMessages>,
    topics: TopicFilter,
    stream: PacketStream,
    /// A packet read ahead (to learn the sensor size on open).
    pending: Option<(PathBuf, Message)>,
}

impl Rosbag2Decoder {
    /// Opens the bag at `path`: a directory with `metadata.yaml`, or one `.db3` file.
    pub fn open(path: &Path, options: &ReadOptions) -> Result<Self, ReadError> {
        let files = if path.is_dir() {
            let metadata_path = path.join("metadata.yaml");
            let text = std::fs::read_to_string(&metadata_path).map_err(|e| ReadError::io(&metadata_path, e))?;
            let metadata: Metadata = serde_yaml_ng::from_str(&text).map_err(|e| {
                let line = e.location().map_or(0, |l| l.line());
                ReadError::BadLine {
                    path: metadata_path.clone(),
                    line: line as u64,
                    what: format!("rosbag2 metadata: {e}"),
                }
            })?;
            let info = metadata.rosbag2_bagfile_information;
            if !["sqlite3", "mcap"].contains(&info.storage_identifier.as_str()) {
                return Err(ReadError::Unsupported {
                    path: metadata_path,
                    what: format!("rosbag2 storage `{}` (readable: sqlite3, mcap)", info.storage_identifier),
                });
            }
            if info.relative_file_paths.is_empty() {
                return Err(ReadError::corrupt(&metadata_path, 0, "relative_file_paths lists no bag file"));
            }
            let files: VecDeque<PathBuf> = info.relative_file_paths.iter().map(|f| path.join(f)).collect();
            if let Some(missing) = files.iter().find(|f| !f.is_file()) {
                return Err(ReadError::io(
                    missing,
                    std::io::Error::new(std::io::ErrorKind::NotFound, "listed in metadata.yaml but not in the bag"),
                ));
            }
            files
        } else {
            VecDeque::from([path.to_path_buf()])
        };
        let mut d = Self {
            files,
            current: None,
            topics: TopicFilter::new(options.topic.clone()),
            stream: PacketStream::new(options.sensor, options.out_of_sensor),
            pending: None,
        };
        // The first packet, read ahead so the sensor size is known from the start.
        if let Some((file, m)) = d.next_packet()? {
            let packet = parse_event_packet(&m.data).map_err(|e| Self::bad(&file, &m, e))?;
            d.stream.learn_sensor(&packet);
            d.pending = Some((file, m));
        }
        if d.pending.is_none() {
            let what = match &options.topic {
                Some(topic) => format!("no event packets on topic {topic}"),
                None => "no event_camera_msgs/msg/EventPacket messages".into(),
            };
            return Err(ReadError::corrupt(path, 0, format!("{what}{}", d.topics.losses_note())));
        }
        Ok(d)
    }

    /// The next EventPacket of the decoded topic, across the bag's files; counts the rest.
    fn next_packet(&mut self) -> Result<Option<(PathBuf, Message)>, ReadError> {
        if let Some(p) = self.pending.take() {
            return Ok(Some(p));
        }
        loop {
            let current = match &mut self.current {
                Some(c) => c,
                None => match self.files.pop_front() {
                    Some(f) => self.current.insert(FileMessages::open(&f)?),
                    None => return Ok(None),
                },
            };
            let Some(m) = current.next()? else {
                self.current = None;
                continue;
            };
            // rosbag2 records ROS 2 messages as CDR (each topic's `serialization_format`).
            if self.topics.accept(&m.topic, &m.type_name, true) {
                return Ok(Some((current.path().to_path_buf(), m)));
            }
        }
    }

    fn bad(file: &Path, m: &Message, what: String) -> ReadError {
        ReadError::corrupt(file, 0, format!("event packet (message {}) on {}: {what}", m.id, m.topic))
    }
}

impl Decoder for Rosbag2Decoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let mut any = false;
        while out.len() < batch_events {
            let Some((file, m)) = self.next_packet()? else { break };
            let packet = parse_event_packet(&m.data).map_err(|e| Self::bad(&file, &m, e))?;
            self.stream.decode(&packet, &file, &m.topic, out).map_err(|e| match e {
                ReadError::Corrupt { what, .. } => Self::bad(&file, &m, what),
                other => other,
            })?;
            any = true;
        }
        Ok(any)
    }

    fn position(&self) -> u64 {
        self.stream.packets()
    }

    fn sensor(&self) -> Option<SensorSize> {
        self.stream.sensor()
    }

    fn report(&self) -> DecodeReport {
        self.topics.report(&self.stream)
    }

    fn take_triggers(&mut self) -> Vec<Trigger> {
        self.stream.take_triggers()
    }

    fn ros_offset_ns(&self) -> Option<i64> {
        self.stream.ros_offset_ns()
    }
}
