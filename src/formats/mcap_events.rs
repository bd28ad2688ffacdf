//! Event packets in MCAP logs: ROS 2 `event_camera_msgs/msg/EventPacket` (CDR), as the
//! ROS 2 event-camera drivers record them, in any encoding of
//! [`super::event_packet`]. The packets of one topic — `ReadOptions::topic`, else the
//! first that carries them — are decoded as one stream; other topics and other messages
//! are skipped and counted by topic. MCAP gives no byte offsets of message payloads, so
//! errors inside a packet name the packet's index and log time.

use std::io::Read;
use std::path::PathBuf;

pub use super::event_packet::EVENT_PACKET;
use super::event_packet::{PacketStream, TopicFilter, parse_event_packet};
use super::{ByteSource, DecodeReport, Decoder, ReadError, ReadOptions};
use crate::events::Trigger;
use crate::events::{EventBatch, SensorSize};

/// The first bytes of every MCAP file.
pub const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Largest MCAP record (or chunk, compressed or not) accepted: a corrupt length must not
/// make the reader allocate without bound (found by fuzzing).
const MAX_RECORD_BYTES: usize = 1 << 28;

pub(super) fn reader_options() -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions {
        record_length_limit: Some(MAX_RECORD_BYTES),
        prevalidate_chunk_crcs: true,
        ..Default::default()
    }
}

/// [`Decoder`] over an MCAP file.
pub(crate) struct McapDecoder {
    messages: mcap::io::MessageReader<ByteSource>,
    path: PathBuf,
    /// The topic decoded: the one asked for, else the first with event packets.
    topics: TopicFilter,
    stream: PacketStream,
    /// Event packets of the topic read so far (errors name the packet by it).
    packets: u64,
    /// A packet read ahead (to learn the sensor size on open).
    pending: Option<mcap::Message<'static>>,
}

impl McapDecoder {
    pub fn new(src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let path = src.path().to_path_buf();
        let mut d = Self {
            messages: mcap::io::MessageReader::new_with_options(src, reader_options()),
            path,
            topics: TopicFilter::new(options.topic.clone()),
            stream: PacketStream::new(options.sensor, options.out_of_sensor),
            packets: 0,
            pending: None,
        };
        // Read up to the first event packet, so the sensor size is known from the start.
        while let Some(m) = d.next_message()? {
            if d.is_event_packet(&m) {
                let packet = parse_event_packet(&m.data).map_err(|e| d.bad(&m, e))?;
                d.stream.learn_sensor(&packet);
                d.pending = Some(m);
                break;
            }
        }
        if let Some(topic) = &options.topic
            && d.pending.is_none()
        {
            return Err(ReadError::corrupt(
                &d.path,
                0,
                format!("no event packets on topic {topic}{}", d.topics.losses_note()),
            ));
        }
        Ok(d)
    }

    fn next_message(&mut self) -> Result<Option<mcap::Message<'static>>, ReadError> {
        if let Some(m) = self.pending.take() {
            return Ok(Some(m));
        }
        match self.messages.next() {
            None => Ok(None),
            Some(Ok(m)) => Ok(Some(m)),
            Some(Err(e)) => Err(ReadError::corrupt(&self.path, 0, format!("MCAP: {e}"))),
        }
    }

    /// Whether `m` is an EventPacket of the decoded topic; counts the rest by topic.
    fn is_event_packet(&mut self, m: &mcap::Message) -> bool {
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        self.topics.accept(&m.channel.topic, schema, m.channel.message_encoding == "cdr")
    }

    fn bad(&self, m: &mcap::Message, what: String) -> ReadError {
        ReadError::corrupt(&self.path, 0, format!("event packet {} (log time {} ns): {what}", self.packets, m.log_time))
    }
}

impl Decoder for McapDecoder {
    fn decode(&mut self, out: &mut EventBatch, batch_events: usize) -> Result<bool, ReadError> {
        let mut any = false;
        while out.len() < batch_events {
            let Some(m) = self.next_message()? else { break };
            if !self.is_event_packet(&m) {
                continue;
            }
            let packet = parse_event_packet(&m.data).map_err(|e| self.bad(&m, e))?;
            let decoded = self.stream.decode(&packet, &self.path, &m.channel.topic, out);
            decoded.map_err(|e| match e {
                // Offsets inside a packet's payload are not file offsets: say which packet.
                ReadError::Corrupt { what, .. } => self.bad(&m, what),
                other => other,
            })?;
            self.packets += 1;
            any = true;
        }
        Ok(any)
    }

    fn position(&self) -> u64 {
        self.packets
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

impl Read for ByteSource {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let avail = self.peek(1).map_err(|e| std::io::Error::other(e.to_string()))?;
        let n = avail.len().min(buf.len());
        buf[..n].copy_from_slice(&avail[..n]);
        self.consume(n);
        Ok(n)
    }
}
