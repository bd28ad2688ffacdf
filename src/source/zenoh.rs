//! The zenoh source: event packets ([`super::wire`]) from `source.key`, on the process's
//! one session. An async task: it waits for a packet, the idle timeout or the
//! [`Shutdown`], whichever comes first, so a stop is obeyed at once even before the
//! first packet. Malformed packets are dropped, logged and counted by key.

use std::time::Duration;

use tokio::sync::mpsc;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use super::keep_up::LiveKeepUp;
use super::wire::{self, Packet};
use super::{Ingest, SourceSection};
use super::{PacketCounts, SourceCounters};
use crate::events::{EventBatch, SensorSize};
use crate::formats::evt3::Evt3Decoder;
use crate::formats::{OutOfSensor, ReadError};
use crate::runtime::Shutdown;

/// Why no first packet came.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FirstPacket {
    /// The daemon was told to stop while waiting.
    Stopped,
    /// None within `source.idle_timeout_s` (seconds).
    IdleTimeout(f64),
    /// The session closed.
    Closed,
}

/// What waiting for the next packet gave.
enum Received {
    Packet(Packet),
    /// Nothing for `source.idle_timeout_s`.
    Idle,
    /// The session closed.
    Closed,
    Stopped,
}

/// A subscriber on the events key, decoding packets into batches.
pub struct ZenohSource {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    key: String,
    idle: Option<Duration>,
    evt3: Option<Evt3Decoder>,
    /// The first packet, read by [`ZenohSource::sensor`] to learn the sensor size.
    first: Option<Packet>,
    counts: PacketCounts,
    /// How much of the EVT3 words to decode to keep up with the camera.
    keep_up: LiveKeepUp,
}

impl ZenohSource {
    /// Subscribes to `section.key` on `session` (the process's one session, shared with
    /// the zenoh sink). EVT3 packets are decoded only in part when they come faster than
    /// the rate budget of `keep_up` keeps, or (where it follows lateness) than this
    /// host decodes them.
    pub async fn on(session: &zenoh::Session, section: &SourceSection, keep_up: LiveKeepUp) -> Result<Self, String> {
        let subscriber = session
            .declare_subscriber(section.key.clone())
            .await
            .map_err(|e| format!("zenoh subscriber {}: {e}", section.key))?;
        let idle = (section.idle_timeout_s > 0.0).then(|| Duration::from_secs_f64(section.idle_timeout_s));
        Ok(Self {
            subscriber,
            key: section.key.clone(),
            idle,
            evt3: None,
            first: None,
            counts: PacketCounts::default(),
            keep_up,
        })
    }

    /// The sensor size of the first packet, waiting for it up to the idle timeout or the
    /// shutdown.
    pub async fn sensor(&mut self, shutdown: &Shutdown) -> Result<SensorSize, FirstPacket> {
        let packet = match self.first.take() {
            Some(p) => p,
            None => match self.receive(shutdown).await {
                Received::Packet(p) => p,
                Received::Stopped => return Err(FirstPacket::Stopped),
                Received::Idle => return Err(FirstPacket::IdleTimeout(self.idle.unwrap_or_default().as_secs_f64())),
                Received::Closed => return Err(FirstPacket::Closed),
            },
        };
        let sensor = match &packet {
            Packet::Columns(s, _) | Packet::Evt3(s, _) => *s,
        };
        self.first = Some(packet);
        Ok(sensor)
    }

    /// The next well-formed packet; malformed ones are counted and skipped.
    async fn receive(&mut self, shutdown: &Shutdown) -> Received {
        loop {
            let sample = tokio::select! {
                sample = self.subscriber.recv_async() => sample,
                _ = shutdown.triggered() => return Received::Stopped,
                _ = Self::idle_for(self.idle) => return Received::Idle,
            };
            let Ok(sample) = sample else { return Received::Closed };
            self.counts.received += 1;
            match wire::decode(&sample.payload().to_bytes()) {
                Ok(p) => return Received::Packet(p),
                Err(e) => {
                    self.counts.malformed += 1;
                    tracing::warn!(key = %self.key, error = %e, dropped = self.counts.malformed, "event packet dropped");
                }
            }
        }
    }

    /// Completes after the idle timeout; never without one.
    async fn idle_for(idle: Option<Duration>) {
        match idle {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending().await,
        }
    }

    /// Sends every packet's events to `out` until the idle timeout, the session's end or
    /// the shutdown; counts them on `counters`.
    pub async fn run(
        mut self,
        out: mpsc::Sender<Ingest>,
        counters: &SourceCounters,
        shutdown: &Shutdown,
    ) -> Result<(), ReadError> {
        loop {
            let packet = match self.first.take() {
                Some(p) => p,
                None => match self.receive(shutdown).await {
                    Received::Packet(p) => p,
                    Received::Idle => {
                        tracing::info!(key = %self.key, idle_s = self.idle.unwrap_or_default().as_secs_f64(), "no event packet for the idle timeout: the source ends");
                        break;
                    }
                    Received::Closed | Received::Stopped => break,
                },
            };
            // Events are taken as made when their packet arrives (the network's delay is
            // not seen).
            let made_at = Some(std::time::Instant::now());
            let mut batch = EventBatch::default();
            match packet {
                Packet::Columns(_, events) => batch = events,
                Packet::Evt3(sensor, words) => {
                    let decoder = self.evt3.get_or_insert_with(|| Evt3Decoder::new(Some(sensor), OutOfSensor::Drop, 0));
                    decoder.decode(&words, 0, std::path::Path::new(&self.key), &mut batch)?;
                    let now = std::time::Instant::now();
                    if let Some(share) = self.keep_up.after_packet(now, &batch, decoder.skipped_events()) {
                        decoder.set_keep_share(share);
                    }
                }
            }
            let (events, counts) = (batch.len() as u64, self.counts.clone());
            let skipped = self.evt3.as_ref().map_or(0, Evt3Decoder::skipped_events);
            counters.update(|c| {
                c.events += events;
                c.skipped_to_keep_up = skipped;
                c.packets.insert(self.key.clone(), counts);
            });
            let arrival = super::Arrival { batch, ros_offset_ns: None, made_at };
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
