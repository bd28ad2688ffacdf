//! Event packets in MCAP logs: ROS 2 `event_camera_msgs/msg/EventPacket` (CDR), as the
//! ROS 2 event-camera drivers record them. Packets of the first topic carrying them are
//! decoded as one continuous stream (the payload of consecutive packets continues the
//! sensor's word stream), so timestamps are the sensor clock, as event_camera_codecs
//! gives them. Encodings `evt3` and `mono` are supported (`mono`: one little-endian u64
//! per event — bits 0–31 nanoseconds after the packet's `time_base`, 32–47 x, 48–62 y,
//! 63 polarity — read as `(time_base + offset) / 1000` µs, truncating); other encodings,
//! other topics and other messages are skipped and counted. MCAP gives no byte offsets of message payloads, so
//! errors inside a packet name the packet's index and log time.

use std::io::Read;
use std::path::PathBuf;

use super::evt3::Evt3Decoder;
use super::{ByteSource, DecodeReport, Decoder, OutOfSensor, ReadError, ReadOptions};
use crate::events::{EventBatch, SensorSize};

/// The first bytes of every MCAP file.
pub const MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// The ROS 2 message type of event packets.
pub const EVENT_PACKET: &str = "event_camera_msgs/msg/EventPacket";

/// The fields of an EventPacket this reader uses.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EventPacket<'a> {
    /// Sensor width and height.
    pub width: u32,
    /// Sensor height.
    pub height: u32,
    /// Payload encoding (`evt3`, `mono`, ...).
    pub encoding: String,
    /// Time base of the packet, nanoseconds (`mono` offsets count from it).
    pub time_base_ns: u64,
    /// Whether the payload's words are big-endian.
    pub big_endian: bool,
    /// Encoded events.
    pub events: &'a [u8],
}

/// A reader of CDR (XCDR1) fields: alignment counts from the end of the 4-byte header.
struct Cdr<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn bytes(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        self.pos = self.pos.div_ceil(align) * align;
        let s = self
            .body
            .get(self.pos..self.pos + n)
            .ok_or_else(|| format!("truncated at byte {} of the message", self.pos + 4))?;
        self.pos += n;
        Ok(s)
    }

    fn u64(&mut self) -> Result<u64, String> {
        let b: [u8; 8] = self.bytes(8, 8)?.try_into().expect("8 bytes");
        Ok(if self.little { u64::from_le_bytes(b) } else { u64::from_be_bytes(b) })
    }

    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.bytes(4, 4)?.try_into().expect("4 bytes");
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    /// A string or a byte sequence: u32 length, then the bytes.
    fn sequence(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.bytes(n, 1)
    }
}

/// Parses a CDR-encoded (little- or big-endian) EventPacket; the payload is borrowed.
pub fn parse_event_packet(data: &[u8]) -> Result<EventPacket<'_>, String> {
    let header = data.get(..4).ok_or("shorter than the CDR header")?;
    let little = match header[1] {
        0 => false,
        1 => true,
        k => return Err(format!("unknown CDR representation {k}")),
    };
    let mut cdr = Cdr { body: &data[4..], pos: 0, little };
    cdr.u32()?; // header.stamp.sec
    cdr.u32()?; // header.stamp.nanosec
    cdr.sequence()?; // header.frame_id
    let height = cdr.u32()?;
    let width = cdr.u32()?;
    cdr.bytes(8, 8)?; // seq
    let time_base_ns = cdr.u64()?;
    let encoding = String::from_utf8_lossy(cdr.sequence()?).trim_end_matches('\0').to_string();
    let big_endian = cdr.bytes(1, 1)?[0] != 0;
    let events = cdr.sequence()?;
    Ok(EventPacket { width, height, encoding, time_base_ns, big_endian, events })
}

/// Decodes a `mono` payload into `out`; events outside `sensor` follow `policy` (dropped
/// ones are counted in `report`). Errors name the payload byte.
fn decode_mono(
    packet: &EventPacket,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    report: &mut DecodeReport,
    out: &mut EventBatch,
) -> Result<(), (usize, String)> {
    if !packet.events.len().is_multiple_of(8) {
        return Err((
            packet.events.len() / 8 * 8,
            format!("{} bytes is not a whole number of 8-byte events", packet.events.len()),
        ));
    }
    for (k, word) in packet.events.chunks_exact(8).enumerate() {
        let word: [u8; 8] = word.try_into().expect("8 bytes");
        let p = if packet.big_endian { u64::from_be_bytes(word) } else { u64::from_le_bytes(word) };
        let t_ns = packet.time_base_ns.saturating_add(p & 0xFFFF_FFFF);
        let (x, y, on) = ((p >> 32) as u16, ((p >> 48) & 0x7FFF) as u16, p >> 63 == 1);
        if let Some(s) = sensor
            && !s.contains(x, y)
        {
            match policy {
                OutOfSensor::Error => return Err((k * 8, format!("event at ({x}, {y}) outside the {s} sensor"))),
                OutOfSensor::Drop => {
                    report.out_of_sensor_dropped += 1;
                    continue;
                }
            }
        }
        out.push_raw((t_ns / 1000) as i64, x, y, on);
    }
    Ok(())
}

/// Largest MCAP record (or chunk, compressed or not) accepted: a corrupt length must not
/// make the reader allocate without bound (found by fuzzing).
const MAX_RECORD_BYTES: usize = 1 << 28;

fn reader_options() -> mcap::sans_io::LinearReaderOptions {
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
    topic: Option<String>,
    words: Option<Evt3Decoder>,
    sensor_override: Option<SensorSize>,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    packets: u64,
    /// A packet read ahead (to learn the sensor size on open).
    pending: Option<mcap::Message<'static>>,
    report: DecodeReport,
}

impl McapDecoder {
    pub fn new(src: ByteSource, options: &ReadOptions) -> Result<Self, ReadError> {
        let path = src.path().to_path_buf();
        let mut d = Self {
            messages: mcap::io::MessageReader::new_with_options(src, reader_options()),
            path,
            topic: None,
            words: None,
            sensor_override: options.sensor,
            sensor: options.sensor,
            policy: options.out_of_sensor,
            packets: 0,
            pending: None,
            report: DecodeReport::default(),
        };
        // Read up to the first event packet, so the sensor size is known from the start.
        while let Some(m) = d.next_message()? {
            if d.is_event_packet(&m) {
                let packet = parse_event_packet(&m.data).map_err(|e| d.bad(&m, e))?;
                d.sensor = d.sensor.or(Some(SensorSize::new(packet.width as u16, packet.height as u16)));
                d.pending = Some(m);
                break;
            }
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

    /// Whether `m` is an EventPacket of the decoded topic (the first one seen); counts the rest.
    fn is_event_packet(&mut self, m: &mcap::Message) -> bool {
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        if schema != EVENT_PACKET || m.channel.message_encoding != "cdr" {
            self.report.skip(&format!("messages {schema} on {}", m.channel.topic), 1);
            return false;
        }
        let topic = self.topic.get_or_insert_with(|| m.channel.topic.clone());
        if *topic != m.channel.topic {
            self.report.skip(&format!("event packets on {}", m.channel.topic), 1);
            return false;
        }
        true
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
            if packet.encoding == "mono" {
                let sensor = self.sensor_override.or(Some(SensorSize::new(packet.width as u16, packet.height as u16)));
                decode_mono(&packet, sensor, self.policy, &mut self.report, out)
                    .map_err(|(byte, what)| self.bad(&m, format!("payload byte {byte}: {what}")))?;
                self.packets += 1;
                any = true;
                continue;
            }
            if packet.encoding != "evt3" {
                self.report.skip(&format!("packets encoded {} on {}", packet.encoding, m.channel.topic), 1);
                self.packets += 1;
                continue;
            }
            let sensor = self.sensor_override.or(Some(SensorSize::new(packet.width as u16, packet.height as u16)));
            let words = self.words.get_or_insert_with(|| Evt3Decoder::new(sensor, self.policy, 0));
            let (packet_index, log_time) = (self.packets, m.log_time);
            words.decode(packet.events, 0, &self.path, out).map_err(|e| match e {
                // Offsets inside a packet's payload are not file offsets: say which packet.
                ReadError::Corrupt { path, offset, what } => ReadError::Corrupt {
                    path,
                    offset: 0,
                    what: format!(
                        "event packet {packet_index} (log time {log_time} ns), payload byte {offset}: {what}"
                    ),
                },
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
        self.sensor
    }

    fn report(&self) -> DecodeReport {
        let mut r = self.words.as_ref().map(|w| w.report()).unwrap_or_default();
        r.out_of_sensor_dropped += self.report.out_of_sensor_dropped;
        for (k, v) in &self.report.skipped {
            r.skip(k, *v);
        }
        r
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
