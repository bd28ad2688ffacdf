//! ROS 2 `event_camera_msgs/msg/EventPacket` messages (CDR) and every payload encoding
//! of `event_camera_codecs`, as the ROS 2 event-camera drivers write them:
//!
//! - `evt3`: Prophesee EVT 3.0 words; consecutive packets continue one word stream, so
//!   times are the sensor clock as the words give it;
//! - `mono`: one little-endian u64 an event — bits 0–31 nanoseconds after the packet's
//!   `time_base`, 32–47 x, 48–62 y, 63 polarity;
//! - `trigger`: one u64 a trigger edge — bits 0–31 nanoseconds after `time_base`, 48–62
//!   the trigger id, 63 the edge (1 rising); kept as [`Trigger`]s, not CD events;
//! - `libcaer` (iniVation DVS/DAVIS, `libcaer_driver`): 8 bytes an event, a u32 with
//!   polarity (bit 1), y (bits 2–16) and x (bits 17–31), then an i32 sensor time in µs
//!   counted from `time_base` (ns); a time smaller than the one before within a packet is
//!   a rollover of its 31 bits;
//! - `libcaer_cmp`: 16-bit words, a 4-bit code over 12 bits — TIME_HIGH (0: bits 12–23 of
//!   the time), TIME_LOW (1: bits 0–11), ADDR_X (2), ADDR_Y (3: y, polarity in bit 11;
//!   emits the event at the last x), VECT_BASE_Y (4: y and polarity of the next vector),
//!   VECT_8 (5: 8 valid bits, rows y..y+8, then y += 8); times in µs after `time_base`
//!   (µs), restarting at each packet.
//!
//! Times come out in µs on the clock each encoding defines (for `libcaer*` and `mono`
//! with a driver that sets `time_base` from the host: µs since the Unix epoch).

use std::path::Path;

use super::evt3::Evt3Decoder;
use super::{DecodeReport, OutOfSensor, ReadError};
use crate::events::{EventBatch, PendingTriggers, SensorSize, Trigger};

/// The ROS 2 message type of event packets.
pub const EVENT_PACKET: &str = "event_camera_msgs/msg/EventPacket";

/// The fields of an EventPacket this reader uses.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EventPacket<'a> {
    /// The header's stamp, nanoseconds (ROS time of the packet).
    pub stamp_ns: u64,
    /// Sensor width.
    pub width: u32,
    /// Sensor height.
    pub height: u32,
    /// Payload encoding (`evt3`, `mono`, ...).
    pub encoding: String,
    /// Time base of the packet (nanoseconds; µs for `libcaer_cmp`): payload times count from it.
    pub time_base: u64,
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
    let (sec, nanosec) = (cdr.u32()? as i32, cdr.u32()?);
    let stamp_ns = (sec.max(0) as u64) * 1_000_000_000 + nanosec as u64;
    cdr.sequence()?; // header.frame_id
    let height = cdr.u32()?;
    let width = cdr.u32()?;
    cdr.bytes(8, 8)?; // seq
    let time_base = cdr.u64()?;
    let encoding = String::from_utf8_lossy(cdr.sequence()?).trim_end_matches('\0').to_string();
    let big_endian = cdr.bytes(1, 1)?[0] != 0;
    let events = cdr.sequence()?;
    Ok(EventPacket { stamp_ns, width, height, encoding, time_base, big_endian, events })
}

/// Which messages of a ROS 2 log are the decoded topic's EventPackets: the topic asked
/// for, else the first with EventPackets; the rest are counted by topic.
#[derive(Default)]
pub struct TopicFilter {
    topic: Option<String>,
    skipped: DecodeReport,
}

impl TopicFilter {
    /// Keeps `topic`'s packets (`None`: the first topic's).
    pub fn new(topic: Option<String>) -> Self {
        Self { topic, skipped: DecodeReport::default() }
    }

    /// The topic decoded, once known.
    pub fn topic(&self) -> Option<&str> {
        self.topic.as_deref()
    }

    /// Whether a message on `topic` of ROS 2 type `type_name` (CDR when `cdr`) is one to
    /// decode; counts it when not.
    pub fn accept(&mut self, topic: &str, type_name: &str, cdr: bool) -> bool {
        if type_name != EVENT_PACKET || !cdr {
            self.skipped.skip(&format!("messages {type_name} on {topic}"), 1);
            return false;
        }
        let decoded = self.topic.get_or_insert_with(|| topic.to_string());
        if decoded != topic {
            self.skipped.skip(&format!("event packets on {topic}"), 1);
            return false;
        }
        true
    }

    /// What was skipped, as a note for errors (empty when nothing was).
    pub fn losses_note(&self) -> String {
        self.skipped.losses_note()
    }

    /// `stream`'s report with the skipped messages added.
    pub fn report(&self, stream: &PacketStream) -> DecodeReport {
        let mut r = stream.report();
        for (k, v) in &self.skipped.skipped {
            r.skip(k, *v);
        }
        r
    }
}

/// Bit 31 rollover of `libcaer` times, µs.
const LIBCAER_ROLLOVER_US: u64 = 1 << 31;

/// Decodes the packets of one topic in order, keeping what continues from packet to
/// packet (the EVT3 word stream), and counts what it skips.
pub struct PacketStream {
    sensor_override: Option<SensorSize>,
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    evt3: Option<Evt3Decoder>,
    report: DecodeReport,
    triggers: PendingTriggers,
    packets: u64,
    ros_offset_ns: Option<i64>,
    /// The share of `evt3` words decoded ([`Evt3Decoder::set_keep_share`]).
    keep_share: f64,
}

impl PacketStream {
    /// A stream whose sensor is `sensor_override`, else each packet's width and height.
    pub fn new(sensor_override: Option<SensorSize>, policy: OutOfSensor) -> Self {
        Self {
            sensor_override,
            sensor: sensor_override,
            policy,
            evt3: None,
            report: DecodeReport::default(),
            triggers: PendingTriggers::default(),
            packets: 0,
            ros_offset_ns: None,
            keep_share: 1.0,
        }
    }

    /// Decodes only `share` (0 to 1) of `evt3` packets' words from now on, skipping the
    /// rest undecoded and counting its events ([`Self::skipped_events`]): how a live
    /// source keeps up with a camera faster than it decodes. Other encodings decode whole.
    pub fn set_keep_share(&mut self, share: f64) {
        self.keep_share = share;
        if let Some(words) = &mut self.evt3 {
            words.set_keep_share(share);
        }
    }

    /// Events of `evt3` packets skipped undecoded so far.
    pub fn skipped_events(&self) -> u64 {
        self.evt3.as_ref().map_or(0, Evt3Decoder::skipped_events)
    }

    /// The ROS clock against the sensor clock, ns: the last packet's header stamp minus
    /// its first event's time (`None` before a packet with events). A frame at sensor
    /// time `t_us` is at ROS time `t_us * 1000 + offset`.
    pub fn ros_offset_ns(&self) -> Option<i64> {
        self.ros_offset_ns
    }

    /// The sensor size (the override, or the first packet's).
    pub fn sensor(&self) -> Option<SensorSize> {
        self.sensor
    }

    /// Learns the sensor size from a packet, unless already known.
    pub fn learn_sensor(&mut self, packet: &EventPacket) {
        self.sensor = self.sensor.or(Some(SensorSize::new(packet.width as u16, packet.height as u16)));
    }

    /// Packets decoded so far.
    pub fn packets(&self) -> u64 {
        self.packets
    }

    /// What was skipped or repaired, the EVT3 word stream's counters included.
    pub fn report(&self) -> DecodeReport {
        let mut r = self.evt3.as_ref().map(|w| w.report()).unwrap_or_default();
        r.out_of_sensor_dropped += self.report.out_of_sensor_dropped;
        r.trigger_events += self.report.trigger_events;
        for (k, v) in &self.report.skipped {
            r.skip(k, *v);
        }
        r.skip_untaken_triggers(&self.triggers);
        r
    }

    /// The trigger edges decoded since the last call (`trigger` packets, and `evt3`
    /// packets' EXT_TRIGGER words), in order.
    pub fn take_triggers(&mut self) -> Vec<Trigger> {
        let mut edges = self.triggers.take();
        if let Some(words) = &mut self.evt3 {
            edges.extend(words.take_triggers());
        }
        edges
    }

    /// Counts a packet that is skipped (`what`, e.g. "packets encoded x on /topic").
    pub fn skip(&mut self, what: &str) {
        self.report.skip(what, 1);
    }

    /// Decodes one packet into `out`. `path` and `topic` name it in errors and counts;
    /// errors say which payload byte.
    pub fn decode(
        &mut self,
        packet: &EventPacket,
        path: &Path,
        topic: &str,
        out: &mut EventBatch,
    ) -> Result<(), ReadError> {
        self.learn_sensor(packet);
        let first_new = out.len();
        let sensor = self.sensor_override.or(Some(SensorSize::new(packet.width as u16, packet.height as u16)));
        let bad = |offset: usize, what: String| ReadError::corrupt(path, 0, format!("payload byte {offset}: {what}"));
        let mut emit = Emit { sensor, policy: self.policy, report: &mut self.report, out };
        match packet.encoding.as_str() {
            "evt3" => {
                let keep_share = self.keep_share;
                let words = self.evt3.get_or_insert_with(|| {
                    let mut words = Evt3Decoder::new(sensor, self.policy, 0);
                    words.set_keep_share(keep_share);
                    words
                });
                words.decode(packet.events, 0, path, emit.out).map_err(|e| match e {
                    // Offsets inside a packet's payload are not file offsets.
                    ReadError::Corrupt { path, offset, what } => {
                        ReadError::Corrupt { path, offset: 0, what: format!("payload byte {offset}: {what}") }
                    }
                    other => other,
                })?;
            }
            "mono" => {
                for (k, p) in words_u64(packet).map_err(|(o, w)| bad(o, w))?.enumerate() {
                    let t_ns = packet.time_base.saturating_add(p & 0xFFFF_FFFF);
                    let (x, y, on) = ((p >> 32) as u16, ((p >> 48) & 0x7FFF) as u16, p >> 63 == 1);
                    emit.event((t_ns / 1000) as i64, x, y, on).map_err(|w| bad(k * 8, w))?;
                }
            }
            "trigger" => {
                for p in words_u64(packet).map_err(|(o, w)| bad(o, w))? {
                    let t_ns = packet.time_base.saturating_add(p & 0xFFFF_FFFF);
                    let trigger =
                        Trigger { t_us: (t_ns / 1000) as i64, id: ((p >> 48) & 0x7FFF) as u16, rising: p >> 63 == 1 };
                    self.triggers.push(trigger);
                    self.report.trigger_events += 1;
                }
            }
            "libcaer" => {
                if !packet.events.len().is_multiple_of(8) {
                    return Err(bad(
                        packet.events.len() / 8 * 8,
                        format!("{} bytes is not a whole number of 8-byte events", packet.events.len()),
                    ));
                }
                let (mut high_us, mut last_low) = (0u64, 0u64);
                for (k, e) in packet.events.chunks_exact(8).enumerate() {
                    let word = |b: &[u8]| {
                        let b: [u8; 4] = b.try_into().expect("4 bytes");
                        if packet.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) }
                    };
                    let (data, low) = (word(&e[..4]), word(&e[4..]) as i32 as i64 as u64);
                    if low < last_low {
                        high_us += LIBCAER_ROLLOVER_US;
                    }
                    last_low = low;
                    let t_ns = packet.time_base.wrapping_add((high_us.wrapping_add(low)).wrapping_mul(1000));
                    let (x, y, on) =
                        (((data >> 17) & 0x7FFF) as u16, ((data >> 2) & 0x7FFF) as u16, (data >> 1) & 1 == 1);
                    emit.event((t_ns / 1000) as i64, x, y, on).map_err(|w| bad(k * 8, w))?;
                }
            }
            "libcaer_cmp" => decode_libcaer_cmp(packet, &mut emit).map_err(|(o, w)| bad(o, w))?,
            other => {
                self.report.skip(&format!("packets encoded {other} on {topic}"), 1);
                return Ok(());
            }
        }
        if let Some(&first_us) = out.t_us.get(first_new)
            && packet.stamp_ns > 0
        {
            self.ros_offset_ns = Some(packet.stamp_ns as i64 - first_us * 1000);
        }
        self.packets += 1;
        Ok(())
    }
}

/// Where decoded events go: into the batch, or dropped and counted outside the sensor.
struct Emit<'a> {
    sensor: Option<SensorSize>,
    policy: OutOfSensor,
    report: &'a mut DecodeReport,
    out: &'a mut EventBatch,
}

impl Emit<'_> {
    fn event(&mut self, t_us: i64, x: u16, y: u16, on: bool) -> Result<(), String> {
        if let Some(s) = self.sensor
            && !s.contains(x, y)
        {
            match self.policy {
                OutOfSensor::Error => return Err(format!("event at ({x}, {y}) outside the {s} sensor")),
                OutOfSensor::Drop => {
                    self.report.out_of_sensor_dropped += 1;
                    return Ok(());
                }
            }
        }
        self.out.push_raw(t_us, x, y, on);
        Ok(())
    }
}

/// A payload of u64 words (`mono`, `trigger`), in the packet's byte order.
fn words_u64<'a>(packet: &'a EventPacket) -> Result<impl Iterator<Item = u64> + 'a, (usize, String)> {
    if !packet.events.len().is_multiple_of(8) {
        return Err((
            packet.events.len() / 8 * 8,
            format!("{} bytes is not a whole number of 8-byte words", packet.events.len()),
        ));
    }
    Ok(packet.events.chunks_exact(8).map(|w| {
        let w: [u8; 8] = w.try_into().expect("8 bytes");
        if packet.big_endian { u64::from_be_bytes(w) } else { u64::from_le_bytes(w) }
    }))
}

/// The `libcaer_cmp` word stream of one packet.
fn decode_libcaer_cmp(packet: &EventPacket, emit: &mut Emit) -> Result<(), (usize, String)> {
    if !packet.events.len().is_multiple_of(2) {
        return Err((packet.events.len() - 1, "an odd number of bytes is not a whole number of 16-bit words".into()));
    }
    let (mut high, mut low, mut x, mut vector_y, mut vector_on) = (0u64, 0u64, 0u16, 0u16, false);
    for (k, w) in packet.events.chunks_exact(2).enumerate() {
        let w = if packet.big_endian { u16::from_be_bytes([w[0], w[1]]) } else { u16::from_le_bytes([w[0], w[1]]) };
        let (code, rest) = (w >> 12, w & 0x0FFF);
        let t_us = || (packet.time_base + (high | low)) as i64;
        match code {
            0 => high = (rest as u64) << 12,
            1 => low = rest as u64,
            2 => x = rest & 0x7FF,
            3 => emit.event(t_us(), x, rest & 0x7FF, rest >> 11 == 1).map_err(|e| (k * 2, e))?,
            4 => (vector_y, vector_on) = (rest & 0x7FF, rest >> 11 == 1),
            5 => {
                for bit in 0..8 {
                    if rest & (1 << bit) != 0 {
                        emit.event(t_us(), x, vector_y + bit, vector_on).map_err(|e| (k * 2, e))?;
                    }
                }
                vector_y += 8;
            }
            // VECT_12 (6) is declared by event_camera_codecs but neither written nor
            // decoded by it; the rest are not codes at all.
            other => return Err((k * 2, format!("libcaer_cmp word code {other} is not one its encoder writes"))),
        }
    }
    Ok(())
}
