//! The ROS 2 source: `event_camera_msgs/msg/EventPacket` messages of a ROS 2 camera node
//! (`metavision_driver`, `libcaer_driver`) heard live over rmw_zenoh, the ROS 2
//! middleware on zenoh, without a ROS 2 install. What it relies on of rmw_zenoh's rules:
//!
//! - data keys are `<domain_id>/<topic without its leading />/<type>/<type hash>`, the
//!   type mangled as `event_camera_msgs::msg::dds_::EventPacket_` and the hash
//!   `RIHS01_<sha256>` (subscribed with `*` in its place, so any version is heard);
//! - payloads are CDR with its 4-byte encapsulation header ([`parse_event_packet`]);
//! - each sample's attachment carries the publisher's sequence number, source timestamp
//!   (ns since the epoch) and 16-byte GID, which give lost packets (gaps in a GID's
//!   sequence) and the transport delay;
//! - every publisher announces itself with a liveliness token
//!   `@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>`
//!   (`/` written `%`), from which the camera node and its QoS are logged.
//!
//! Payloads decode by every event_camera_codecs encoding ([`PacketStream`]).

use std::collections::HashMap;
use std::time::Duration;

use tokio::sync::mpsc;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};

use super::{Ingest, SourceSection};
use super::{PacketCounts, SourceCounters};
use crate::events::{EventBatch, SensorSize};
use crate::formats::event_packet::{PacketStream, parse_event_packet};
use crate::formats::{OutOfSensor, ReadError};
use crate::runtime::Shutdown;

/// The ROS 2 type of event packets as rmw_zenoh writes it in keys.
const EVENT_PACKET_KEY_TYPE: &str = "event_camera_msgs::msg::dds_::EventPacket_";

/// The zenoh key of `topic`'s EventPackets in ROS 2 domain `domain_id`, any type hash.
pub fn data_key(domain_id: u32, topic: &str) -> String {
    format!("{domain_id}/{}/{EVENT_PACKET_KEY_TYPE}/*", topic.trim_matches('/'))
}

/// What rmw_zenoh attaches to every sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's count of messages, from 1.
    pub sequence_number: i64,
    /// When it was published, ns since the Unix epoch (the publisher's clock).
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub gid: [u8; 16],
}

impl Attachment {
    /// Reads an attachment in either layout rmw_zenoh has used: two little-endian i64 and
    /// the GID with its length byte (16), or the same fields each after its name
    /// (`sequence_number`, ...) as zenoh-ext strings.
    pub fn parse(bytes: &[u8]) -> Option<Self> {
        let mut r = bytes;
        let mut take = |n: usize| -> Option<&[u8]> {
            let (head, tail) = r.split_at_checked(n)?;
            r = tail;
            Some(head)
        };
        let keyed = bytes.first() == Some(&15) && bytes.get(1..16) == Some(b"sequence_number".as_slice());
        let mut field = |name: &str, n: usize| -> Option<Vec<u8>> {
            if keyed {
                let len = *take(1)?.first()? as usize;
                (take(len)? == name.as_bytes()).then_some(())?;
            }
            Some(take(n)?.to_vec())
        };
        let i64_of = |b: Vec<u8>| i64::from_le_bytes(b.try_into().ok()?).into();
        let sequence_number: Option<i64> = i64_of(field("sequence_number", 8)?);
        let source_timestamp_ns: Option<i64> = i64_of(field("source_timestamp", 8)?);
        let gid_field = field("source_gid", 17)?;
        (gid_field[0] == 16).then_some(())?;
        Some(Self {
            sequence_number: sequence_number?,
            source_timestamp_ns: source_timestamp_ns?,
            gid: gid_field[1..].try_into().ok()?,
        })
    }
}

/// A subscriber on a ROS 2 topic of EventPackets.
pub struct Ros2Source {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    publishers: Subscriber<FifoChannelHandler<Sample>>,
    key: String,
    topic: String,
    idle: Option<Duration>,
    stream: PacketStream,
    /// The first packet, read by [`Ros2Source::sensor`].
    first: Option<Sample>,
    counts: PacketCounts,
    /// The last sequence number of each publisher (by GID).
    last_seq: HashMap<[u8; 16], i64>,
    /// The RIHS01 hash of the EventPacket definition this source decodes.
    expected_hash: String,
    /// How much of `evt3` packets to decode to keep up with the camera.
    keep_up: super::keep_up::LiveKeepUp,
}

impl Ros2Source {
    /// Subscribes to `section.topic` in ROS 2 domain `section.ros_domain_id` on `session`,
    /// and to the liveliness of its publishers.
    /// `evt3` packets are decoded only in part when they come faster than the rate budget
    /// of `keep_up` keeps, or (where it follows lateness) than this host decodes them.
    pub async fn on(
        session: &zenoh::Session,
        section: &SourceSection,
        keep_up: super::keep_up::LiveKeepUp,
    ) -> Result<Self, String> {
        let topic = section.topic.clone().ok_or("source.topic is required for a ros2 source")?;
        let key = data_key(section.ros_domain_id, &topic);
        let subscriber =
            session.declare_subscriber(key.clone()).await.map_err(|e| format!("zenoh subscriber {key}: {e}"))?;
        // Publishers of the topic, those already there included (history).
        let mangled = format!("%{}", topic.trim_matches('/').replace('/', "%"));
        let tokens = format!("@ros2_lv/{}/*/*/*/MP/**/{mangled}/{EVENT_PACKET_KEY_TYPE}/**", section.ros_domain_id);
        let publishers = session
            .liveliness()
            .declare_subscriber(tokens.clone())
            .history(true)
            .await
            .map_err(|e| format!("zenoh liveliness subscriber {tokens}: {e}"))?;
        let idle = (section.idle_timeout_s > 0.0).then(|| Duration::from_secs_f64(section.idle_timeout_s));
        let sensor = section.sensor_size()?;
        Ok(Self {
            subscriber,
            publishers,
            key,
            topic,
            idle,
            stream: PacketStream::new(sensor, OutOfSensor::Drop),
            keep_up,
            first: None,
            counts: PacketCounts::default(),
            last_seq: HashMap::new(),
            expected_hash: crate::formats::ros2_types::Definitions::shipped()
                .type_hash("event_camera_msgs/msg/EventPacket"),
        })
    }

    /// The sensor size of the first packet, waiting for it up to the idle timeout or the
    /// shutdown (`None` then).
    pub async fn sensor(&mut self, shutdown: &Shutdown) -> Option<SensorSize> {
        let sample = self.receive(shutdown).await?;
        if let Ok(packet) = parse_event_packet(&sample.payload().to_bytes()) {
            self.stream.learn_sensor(&packet);
        }
        self.first = Some(sample);
        self.stream.sensor()
    }

    /// The next sample, logging publishers as they come and go; `None` at the idle
    /// timeout, the session's end or the shutdown.
    async fn receive(&mut self, shutdown: &Shutdown) -> Option<Sample> {
        loop {
            let idle = async {
                match self.idle {
                    Some(d) => tokio::time::sleep(d).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                sample = self.subscriber.recv_async() => return sample.ok(),
                token = self.publishers.recv_async() => match token {
                    Ok(token) => log_publisher(&token),
                    Err(_) => return None,
                },
                _ = shutdown.triggered() => return None,
                _ = idle => {
                    tracing::info!(topic = %self.topic, "no event packet for the idle timeout: the source ends");
                    return None;
                }
            }
        }
    }

    /// Counts a sample's place in its publisher's sequence (gaps are packets lost) and
    /// checks its type hash.
    fn account(&mut self, sample: &Sample) {
        self.counts.received += 1;
        let hash = sample.key_expr().as_str().rsplit('/').next().unwrap_or_default();
        if hash != self.expected_hash {
            if self.counts.type_hash_mismatches == 0 {
                tracing::warn!(topic = %self.topic, hash, expected = %self.expected_hash, "EventPacket type hash differs from the definition decoded: another event_camera_msgs version? decoding anyway");
            }
            self.counts.type_hash_mismatches += 1;
        }
        let Some(attachment) = sample.attachment().map(|a| a.to_bytes()) else { return };
        match Attachment::parse(&attachment) {
            Some(a) => match self.last_seq.insert(a.gid, a.sequence_number) {
                Some(last) if a.sequence_number > last + 1 => {
                    let lost = (a.sequence_number - last - 1) as u64;
                    self.counts.lost += lost;
                    tracing::warn!(topic = %self.topic, lost, total_lost = self.counts.lost, "event packets lost");
                }
                Some(last) if a.sequence_number <= last => {
                    self.counts.out_of_order += 1;
                    tracing::warn!(topic = %self.topic, seq = a.sequence_number, after = last, "event packet out of order");
                }
                _ => {}
            },
            None => self.counts.bad_attachments += 1,
        }
    }

    /// Sends every packet's events to `out` until the idle timeout, the session's end or
    /// the shutdown; counts them on `counters` under the topic's key.
    pub async fn run(
        mut self,
        out: mpsc::Sender<Ingest>,
        counters: &SourceCounters,
        shutdown: &Shutdown,
    ) -> Result<(), ReadError> {
        let path = std::path::PathBuf::from(&self.key);
        loop {
            let sample = match self.first.take() {
                Some(s) => s,
                None => match self.receive(shutdown).await {
                    Some(s) => s,
                    None => break,
                },
            };
            self.account(&sample);
            // Events are taken as made when their packet arrives (the network's delay is
            // not seen).
            let made_at = Some(std::time::Instant::now());
            let mut batch = EventBatch::default();
            let payload = sample.payload().to_bytes();
            let decoded = parse_event_packet(&payload)
                .map_err(|e| ReadError::corrupt(&path, 0, e))
                .and_then(|packet| self.stream.decode(&packet, &path, &self.topic, &mut batch));
            if let Err(e) = decoded {
                self.counts.malformed += 1;
                tracing::warn!(topic = %self.topic, error = %e, dropped = self.counts.malformed, "event packet dropped");
                continue;
            }
            let now = std::time::Instant::now();
            if let Some(share) = self.keep_up.after_packet(now, &batch, self.stream.skipped_events()) {
                self.stream.set_keep_share(share);
            }
            let (events, counts, decode) = (batch.len() as u64, self.counts.clone(), self.stream.report());
            let skipped = self.stream.skipped_events();
            counters.update(|c| {
                c.events += events;
                c.skipped_to_keep_up = skipped;
                c.packets.insert(self.key.clone(), counts);
                c.decode = decode;
            });
            let arrival = super::Arrival { batch, ros_offset_ns: self.stream.ros_offset_ns(), made_at };
            if !arrival.batch.is_empty() && out.send(Ingest::Events(arrival)).await.is_err() {
                break;
            }
        }
        let counts = self.counts.clone();
        counters.update(|c| {
            c.packets.insert(self.key.clone(), counts);
        });
        Ok(())
    }
}

/// Logs a publisher's liveliness token: its node and QoS as it appears, and its going.
fn log_publisher(token: &Sample) {
    let parts: Vec<&str> = token.key_expr().as_str().split('/').collect();
    // @ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>
    let field = |k: usize| parts.get(k).map_or(String::new(), |s| s.replace('%', "/"));
    match token.kind() {
        SampleKind::Put => {
            tracing::info!(node = %format!("{}/{}", field(7).trim_end_matches('/'), field(8)), topic = %field(9), type_hash = %field(11), qos = %field(12), "ROS 2 event publisher found")
        }
        SampleKind::Delete => tracing::info!(node = %field(8), topic = %field(9), "ROS 2 event publisher left"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attachments_of_both_layouts_parse_and_others_do_not() {
        let gid: [u8; 16] = std::array::from_fn(|k| k as u8 + 1);
        let mut plain = Vec::new();
        plain.extend_from_slice(&42i64.to_le_bytes());
        plain.extend_from_slice(&1_702_000_000_000_000_000i64.to_le_bytes());
        plain.push(16);
        plain.extend_from_slice(&gid);
        let expected = Attachment { sequence_number: 42, source_timestamp_ns: 1_702_000_000_000_000_000, gid };
        assert_eq!(Attachment::parse(&plain), Some(expected));
        let mut keyed = Vec::new();
        for (name, value) in
            [("sequence_number", &plain[..8]), ("source_timestamp", &plain[8..16]), ("source_gid", &plain[16..])]
        {
            keyed.push(name.len() as u8);
            keyed.extend_from_slice(name.as_bytes());
            keyed.extend_from_slice(value);
        }
        assert_eq!(Attachment::parse(&keyed), Some(expected));
        assert_eq!(Attachment::parse(&plain[..20]), None, "truncated");
        assert_eq!(Attachment::parse(b""), None);
    }

    #[test]
    fn the_data_key_follows_rmw_zenoh() {
        assert_eq!(
            data_key(0, "/event_camera/events"),
            "0/event_camera/events/event_camera_msgs::msg::dds_::EventPacket_/*"
        );
        assert_eq!(data_key(7, "dvs"), "7/dvs/event_camera_msgs::msg::dds_::EventPacket_/*");
    }
}
