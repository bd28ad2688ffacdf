//! The daemon's zenoh source: event packets ([`crate::publish::wire`]) from a key.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use zenoh::Wait;

use super::{DaemonConfig, DaemonError};
use crate::events::{EventBatch, SensorSize};
use crate::formats::OutOfSensor;
use crate::formats::evt3::Evt3Decoder;
use crate::publish::wire::{self, Packet};

/// How often a wait for packets looks at the stop flag: a stop is obeyed within this.
const STOP_POLL: Duration = Duration::from_millis(100);

/// Why no first packet came.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum FirstPacket {
    /// The daemon was told to stop while waiting.
    Stopped,
    /// None within `source.idle_timeout_s` (seconds).
    IdleTimeout(f64),
    /// The session closed.
    Closed,
}

/// A subscriber on the events key, decoding packets into batches.
pub(super) struct ZenohSource {
    subscriber: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    _session: zenoh::Session,
    idle: Option<Duration>,
    last_packet: Instant,
    evt3: Option<Evt3Decoder>,
    /// The first packet, read by [`ZenohSource::sensor`] to learn the sensor size.
    first: Option<Packet>,
    bad_packets: u64,
}

impl ZenohSource {
    /// Subscribes to `source.key` on `session` (the process's one session, shared with
    /// the publisher).
    pub fn on(session: &zenoh::Session, config: &DaemonConfig) -> Result<Self, DaemonError> {
        let subscriber = session
            .declare_subscriber(config.source.key.clone())
            .wait()
            .map_err(|e| DaemonError::Config(format!("zenoh subscriber {}: {e}", config.source.key)))?;
        let idle = (config.source.idle_timeout_s > 0.0).then(|| Duration::from_secs_f64(config.source.idle_timeout_s));
        Ok(Self {
            subscriber,
            _session: session.clone(),
            idle,
            last_packet: Instant::now(),
            evt3: None,
            first: None,
            bad_packets: 0,
        })
    }

    /// The sensor size of the first packet, waiting for it up to the idle timeout, or
    /// until `stop` is set (checked every [`STOP_POLL`]).
    pub fn sensor(&mut self, stop: &AtomicBool) -> Result<SensorSize, FirstPacket> {
        let packet = match self.first.take() {
            Some(p) => p,
            None => loop {
                if stop.load(Ordering::SeqCst) {
                    return Err(FirstPacket::Stopped);
                }
                match self.receive(STOP_POLL) {
                    Some(Some(p)) => break p,
                    Some(None) => continue,
                    None if self.idle.is_some() => {
                        return Err(FirstPacket::IdleTimeout(self.idle.unwrap_or_default().as_secs_f64()));
                    }
                    None => return Err(FirstPacket::Closed),
                }
            },
        };
        let sensor = match &packet {
            Packet::Columns(s, _) | Packet::Evt3(s, _) => *s,
        };
        self.first = Some(packet);
        Ok(sensor)
    }

    /// The next packet: `Some(None)` when none came within `max_wait`, `None` once idle
    /// for the timeout.
    fn receive(&mut self, max_wait: Duration) -> Option<Option<Packet>> {
        loop {
            let wait = self.idle.map_or(max_wait, |d| d.saturating_sub(self.last_packet.elapsed()).min(max_wait));
            match self.subscriber.recv_timeout(wait.max(Duration::from_millis(1))) {
                Ok(Some(sample)) => {
                    self.last_packet = Instant::now();
                    match wire::decode(&sample.payload().to_bytes()) {
                        Ok(p) => return Some(Some(p)),
                        Err(e) => {
                            self.bad_packets += 1;
                            tracing::warn!(error = %e, dropped = self.bad_packets, "event packet dropped");
                        }
                    }
                }
                Ok(None) if self.idle.is_some_and(|d| self.last_packet.elapsed() >= d) => return None,
                Ok(None) => return Some(None),
                Err(_) => return None,
            }
        }
    }

    /// Fills `out` with the next packet's events: `Some(true)` with events, `Some(false)`
    /// when nothing arrived within `max_wait`, `None` at the end (idle timeout or session
    /// closed).
    pub fn next_batch(&mut self, out: &mut EventBatch, max_wait: Duration) -> Result<Option<bool>, DaemonError> {
        let packet = match self.first.take() {
            Some(p) => p,
            None => match self.receive(max_wait) {
                None => return Ok(None),
                Some(None) => return Ok(Some(false)),
                Some(Some(p)) => p,
            },
        };
        out.clear();
        match packet {
            Packet::Columns(_, events) => *out = events,
            Packet::Evt3(sensor, words) => {
                let decoder = self.evt3.get_or_insert_with(|| Evt3Decoder::new(Some(sensor), OutOfSensor::Drop, 0));
                decoder.decode(&words, 0, std::path::Path::new("zenoh"), out)?;
            }
        }
        Ok(Some(!out.is_empty()))
    }
}
