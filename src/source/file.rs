//! The file source: any event file the readers decode, replayed at `source.speed` (real
//! time, a factor, or as fast as it reads) and looped when `source.loop` is set, with
//! times continuing across passes.
//!
//! It runs on a blocking thread (decoding is CPU work and file reads block); pacing
//! sleeps until each batch's last event is due, and the [`Shutdown`] is looked at
//! between batches, a few milliseconds apart when paced.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::SourceCounters;
use super::{Arrival, Ingest, SourceSection};
use crate::events::SensorSize;
use crate::events::{CLOCK_JUMP_AHEAD_US, CLOCK_RESET_BACK_US};
use crate::formats::{EventReader, ReadError, ReadOptions};
use crate::runtime::Shutdown;

/// Events per read batch when the source is paced (real time or a factor), at first: so
/// events arrive smoothly rather than in bursts. The batch then grows or shrinks to hold
/// about [`PACED_BATCH_SPAN_US`] of events ([`paced_batch_events`]), so that a stream of
/// 300 Mev/s is read in a few hundred batches a second, not tens of thousands.
const PACED_BATCH_EVENTS: usize = 8192;

/// The most events a paced batch grows to.
const MAX_PACED_BATCH_EVENTS: usize = 1 << 20;

/// Longest stretch of event time one paced batch carries: a sparse scene's 8192 events
/// may span 70 ms, which would reach the slicer as one burst of several frames (and
/// overflow the frame queue) where a camera delivers a packet every millisecond or so.
const PACED_BATCH_SPAN_US: i64 = 1000;

/// An event file to replay.
pub struct FileSource {
    path: PathBuf,
    read: ReadOptions,
    looped: bool,
    /// Wall seconds per event second; 0 for as fast as it reads.
    wall_per_event_s: f64,
}

impl FileSource {
    /// The file of a validated `[source]`.
    pub fn new(section: &SourceSection) -> Result<Self, String> {
        let wall_per_event_s = section.speed.wall_per_event_s()?;
        let read = ReadOptions {
            format: section.format,
            sensor: section.sensor_size()?,
            topic: section.topic.clone(),
            batch_events: if wall_per_event_s > 0.0 { PACED_BATCH_EVENTS } else { ReadOptions::default().batch_events },
            ..ReadOptions::default()
        };
        Ok(Self { path: section.path.clone(), read, looped: section.looped, wall_per_event_s })
    }

    /// The file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    /// The sensor size: `source.sensor`, else the file's header (`None` when neither says).
    pub fn sensor(&self) -> Result<Option<SensorSize>, ReadError> {
        Ok(self.read.sensor.or(EventReader::open(&self.path, &self.read)?.sensor()))
    }

    /// Reads the file (every pass, when looped) into `out` until its end or `shutdown`;
    /// counts events and the reader's repairs on `counters`.
    pub fn run(
        self,
        out: &mpsc::Sender<Ingest>,
        counters: &SourceCounters,
        shutdown: &Shutdown,
    ) -> Result<(), ReadError> {
        let (mut t0, mut shift_us) = (None::<i64>, 0i64);
        let mut paced_from = None::<(Instant, i64)>;
        loop {
            let mut reader = EventReader::open(&self.path, &self.read)?;
            let mut last = None::<i64>;
            loop {
                let mut batch = crate::events::EventBatch::with_capacity(reader.batch_events());
                if shutdown.is_triggered() || !reader.next_batch(&mut batch)? {
                    break;
                }
                if self.wall_per_event_s > 0.0 {
                    reader.set_batch_events(paced_batch_events(&batch, reader.batch_events()));
                }
                batch.shift_time(shift_us);
                let newest = *batch.t_us.last().expect("non-empty batch");
                t0.get_or_insert(batch.t_us[0]);
                // Pacing starts at the first event, and again where the file's clock goes
                // back or jumps (the ring restarts there too).
                let new_clock = last.is_some_and(|l| {
                    batch.t_us[0] < l - CLOCK_RESET_BACK_US || batch.t_us[0] > l + CLOCK_JUMP_AHEAD_US
                });
                if new_clock || paced_from.is_none() {
                    paced_from = Some((Instant::now(), batch.t_us[0]));
                }
                last = Some(newest);
                let paced = paced_from.filter(|_| self.wall_per_event_s > 0.0);
                let pieces = match paced {
                    Some(_) => split_by_span(batch, PACED_BATCH_SPAN_US),
                    None => vec![batch],
                };
                for piece in pieces {
                    // Paced on the event clock: a piece is due when its last event is (and
                    // a reader that falls behind sends it late: the frames' lag says so).
                    let made_at = paced.map(|(wall, first)| {
                        let newest = *piece.t_us.last().expect("non-empty piece");
                        let due =
                            Duration::from_secs_f64(((newest - first) as f64 * 1e-6 * self.wall_per_event_s).max(0.0));
                        if let Some(wait) = due.checked_sub(wall.elapsed()) {
                            std::thread::sleep(wait);
                        }
                        wall + due
                    });
                    let events = piece.len() as u64;
                    let arrival = Arrival { batch: piece, ros_offset_ns: reader.ros_offset_ns(), made_at };
                    if out.blocking_send(Ingest::Events(arrival)).is_err() {
                        // The stages have stopped (an error, reported by them).
                        return Ok(());
                    }
                    counters.update(|c| c.events += events);
                }
            }
            let report = reader.report();
            counters.update(|c| c.decode = report);
            match (self.looped, last, t0) {
                // `end` is already shifted: the next pass starts right after it.
                (true, Some(end), Some(start)) if !shutdown.is_triggered() => shift_us = end - start + 1,
                _ => return Ok(()),
            }
        }
    }
}

/// The next paced batch's size after `batch`, read with `batch_events`: doubled while a
/// full batch spans under a quarter of [`PACED_BATCH_SPAN_US`], halved while one spans
/// more (it is then cut into pieces, a copy), between [`PACED_BATCH_EVENTS`] and [`MAX_PACED_BATCH_EVENTS`].
fn paced_batch_events(batch: &crate::events::EventBatch, batch_events: usize) -> usize {
    let span_us = match (batch.t_us.first(), batch.t_us.last()) {
        (Some(first), Some(last)) => last - first,
        _ => return batch_events,
    };
    let full = batch.len() >= batch_events;
    let next = if full && span_us < PACED_BATCH_SPAN_US / 4 {
        batch_events * 2
    } else if span_us > PACED_BATCH_SPAN_US {
        batch_events / 2
    } else {
        batch_events
    };
    next.clamp(PACED_BATCH_EVENTS, MAX_PACED_BATCH_EVENTS)
}

/// `batch` cut into consecutive pieces, each starting a new piece where an event lies
/// `span_us` or more after the piece's first (a batch within the span stays whole).
fn split_by_span(batch: crate::events::EventBatch, span_us: i64) -> Vec<crate::events::EventBatch> {
    let t = &batch.t_us;
    if t.is_empty() || t[t.len() - 1] - t[0] < span_us {
        return vec![batch];
    }
    let mut pieces = Vec::new();
    let mut start = 0;
    for i in 1..t.len() {
        if t[i] - t[start] >= span_us {
            pieces.push(batch.slice(start..i));
            start = i;
        }
    }
    pieces.push(batch.slice(start..t.len()));
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::EventBatch;

    #[test]
    fn paced_batches_grow_in_a_burst_and_shrink_after_it() {
        let dense: EventBatch =
            (0..8192).map(|k| crate::events::Event { t_us: k / 100, x: 0, y: 0, on: true }).collect();
        assert_eq!(paced_batch_events(&dense, 8192), 16_384, "82 µs of events: read more at once");
        let sparse: EventBatch = (0..8192).map(|k| crate::events::Event { t_us: k, x: 0, y: 0, on: true }).collect();
        assert_eq!(paced_batch_events(&sparse, 65_536), 32_768, "8 ms of events: read fewer");
        assert_eq!(paced_batch_events(&sparse, 8192), 8192, "never below the first size");
        let short = dense.slice(0..100);
        assert_eq!(paced_batch_events(&short, 8192), 8192, "a batch the file ended: no growth");
    }

    #[test]
    fn a_sparse_batch_is_cut_into_pieces_of_at_most_the_span() {
        let mut batch = EventBatch::default();
        for t_us in [0, 400, 999, 1000, 2500, 2600, 9000] {
            batch.push_raw(t_us, 1, 2, true);
        }
        let pieces = split_by_span(batch.clone(), 1000);
        let times: Vec<Vec<i64>> = pieces.iter().map(|p| p.t_us.clone()).collect();
        assert_eq!(times, vec![vec![0, 400, 999], vec![1000], vec![2500, 2600], vec![9000]]);
        assert_eq!(pieces.iter().map(EventBatch::len).sum::<usize>(), batch.len(), "no event lost");
        let dense = batch.slice(0..3);
        assert_eq!(split_by_span(dense, 1000).len(), 1, "a batch within the span stays whole");
    }
}
