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

use super::keep_up::KeepUp;
use super::{Arrival, Ingest, SourceCounters, SourceSection};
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

/// Longest stretch of wall time one paced batch carries: a sparse scene's 8192 events
/// may span 70 ms, which would reach the slicer as one burst of several frames (and
/// overflow the frame queue) where a camera delivers a packet every millisecond or so.
/// In wall time, so that a replay ×100 is not cut into pieces of 10 µs.
const PACED_BATCH_SPAN_US: i64 = 1000;

/// An event file to replay.
pub struct FileSource {
    path: PathBuf,
    read: ReadOptions,
    looped: bool,
    /// Wall seconds per event second; 0 for as fast as it reads.
    wall_per_event_s: f64,
    /// The rate budget, million events per second of wall time (0: none).
    budget_mev_s: f64,
}

impl FileSource {
    /// The file of a validated `[source]`, under a rate budget of `budget_mev_s`
    /// million events per second of wall time (0: none): a paced replay skips blocks
    /// undecoded that the budget would thin anyway, and those it cannot decode in time.
    pub fn new(section: &SourceSection, budget_mev_s: f64) -> Result<Self, String> {
        let wall_per_event_s = section.speed.wall_per_event_s()?;
        let read = ReadOptions {
            format: section.format,
            sensor: section.sensor_size()?,
            topic: section.topic.clone(),
            batch_events: if wall_per_event_s > 0.0 { PACED_BATCH_EVENTS } else { ReadOptions::default().batch_events },
            ..ReadOptions::default()
        };
        Ok(Self { path: section.path.clone(), read, looped: section.looped, wall_per_event_s, budget_mev_s })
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
    /// counts events, those skipped to keep up, and the reader's repairs on `counters`.
    pub fn run(
        self,
        out: &mpsc::Sender<Ingest>,
        counters: &SourceCounters,
        shutdown: &Shutdown,
    ) -> Result<(), ReadError> {
        let (mut t0, mut shift_us) = (None::<i64>, 0i64);
        let mut paced_from = None::<(Instant, i64)>;
        let mut keep_up = KeepUp::new(self.budget_mev_s, self.wall_per_event_s);
        // Events handed on and skipped undecoded, over every pass.
        let (mut offered, mut skipped_before, mut unread_estimate) = (0u64, 0u64, 0u64);
        // Sensor time a jump wanted past the end of the file.
        let mut jumped_past_end_us = 0i64;
        let mut batch_events = self.read.batch_events;
        // A paced batch's span in event time.
        let span_us = (PACED_BATCH_SPAN_US as f64 / self.wall_per_event_s.max(1e-9)).round() as i64;
        loop {
            let mut reader = EventReader::open(&self.path, &self.read)?;
            // A looped pass goes on at the share and batch size the last one ended with.
            let can_skip = self.wall_per_event_s > 0.0 && reader.set_keep_share(keep_up.share());
            reader.set_batch_events(batch_events);
            keep_up.new_pass();
            let mut last = None::<i64>;
            loop {
                let mut batch = crate::events::EventBatch::with_capacity(reader.batch_events());
                if shutdown.is_triggered() || !reader.next_batch(&mut batch)? {
                    break;
                }
                if self.wall_per_event_s > 0.0 {
                    reader.set_batch_events(paced_batch_events(&batch, reader.batch_events(), span_us));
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
                    Some(_) => split_by_span(batch, span_us),
                    None => vec![batch],
                };
                for piece in pieces {
                    // Paced on the event clock: a piece is due when its last event is (and
                    // a reader that falls behind sends it late: the frames' lag says so).
                    let newest = *piece.t_us.last().expect("non-empty piece");
                    let events = piece.len() as u64;
                    let skipped = skipped_before + reader.skipped_events();
                    offered += events;
                    let mut made_at = None;
                    if let Some((wall, first)) = paced {
                        let due =
                            Duration::from_secs_f64(((newest - first) as f64 * 1e-6 * self.wall_per_event_s).max(0.0));
                        let elapsed = wall.elapsed();
                        if can_skip {
                            let (now, late) = (Instant::now(), elapsed.saturating_sub(due));
                            if let Some(share) = keep_up.after_piece(now, late, offered + skipped, newest) {
                                reader.set_keep_share(share);
                            }
                            let position = reader.position();
                            if let Some(jump) = keep_up.jump(now, late, position, offered + skipped, newest) {
                                let jumped = reader.jump(jump.bytes)?.unwrap_or(0);
                                unread_estimate += (jump.bytes as f64 * jump.events_per_byte).round() as u64;
                                // Past the end of a looped file: the next pass starts as
                                // much later.
                                jumped_past_end_us += ((jump.bytes - jumped) as f64 / jump.bytes_per_us) as i64;
                            }
                        }
                        if let Some(wait) = due.checked_sub(elapsed) {
                            std::thread::sleep(wait);
                        }
                        made_at = Some(wall + due);
                    }
                    let arrival = Arrival { batch: piece, ros_offset_ns: reader.ros_offset_ns(), made_at };
                    if out.blocking_send(Ingest::Events(arrival)).is_err() {
                        // The stages have stopped (an error, reported by them).
                        return Ok(());
                    }
                    counters.update(|c| {
                        c.events += events;
                        c.skipped_to_keep_up = skipped;
                        c.unread_to_keep_up = unread_estimate;
                    });
                }
            }
            skipped_before += reader.skipped_events();
            batch_events = reader.batch_events();
            let report = reader.report();
            counters.update(|c| c.decode = report);
            match (self.looped, last, t0) {
                // `end` is already shifted: the next pass starts right after it.
                (true, Some(end), Some(start)) if !shutdown.is_triggered() => {
                    shift_us = end - start + 1 + std::mem::take(&mut jumped_past_end_us);
                }
                _ => return Ok(()),
            }
        }
    }
}

/// The next paced batch's size after `batch`, read with `batch_events`: doubled while a
/// batch spans under a quarter of `span_us` (of event time: [`PACED_BATCH_SPAN_US`] of
/// wall time at the replay's pace), halved while one spans more
/// (it is then cut into pieces, a copy), between [`PACED_BATCH_EVENTS`] and
/// [`MAX_PACED_BATCH_EVENTS`]. By span alone, not by how full the batch came: a reader
/// may give fewer events than asked (EVT 3.0 reads words, of which an event takes 1–4,
/// and skips blocks when it keeps up by decoding fewer).
fn paced_batch_events(batch: &crate::events::EventBatch, batch_events: usize, span_us: i64) -> usize {
    let spans_us = match (batch.t_us.first(), batch.t_us.last()) {
        (Some(first), Some(last)) => last - first,
        _ => return batch_events,
    };
    let next = if spans_us < span_us / 4 {
        batch_events * 2
    } else if spans_us > span_us {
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
        assert_eq!(paced_batch_events(&dense, 8192, 1000), 16_384, "82 µs of events: read more at once");
        let sparse: EventBatch = (0..8192).map(|k| crate::events::Event { t_us: k, x: 0, y: 0, on: true }).collect();
        assert_eq!(paced_batch_events(&sparse, 65_536, 1000), 32_768, "8 ms of events: read fewer");
        assert_eq!(paced_batch_events(&sparse, 8192, 1000), 8192, "never below the first size");
        let fewer = dense.slice(0..100);
        assert_eq!(paced_batch_events(&fewer, 8192, 1000), 16_384, "fewer events than asked, as briefly: read more");
        assert_eq!(paced_batch_events(&dense, 1 << 20, 1000), 1 << 20, "never past the largest size");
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
