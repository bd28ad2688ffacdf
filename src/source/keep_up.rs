//! How much of a paced replay, or of a live camera's EVT3 packets ([`LiveKeepUp`]), the
//! reader decodes, so that it keeps up with the sensor's clock: all of it while it is on
//! time and the rate budget wants every event, less when it falls behind or when the
//! budget would thin most of what it decodes anyway.
//!
//! A 2-core host decodes an HD stream at a few tens of Mev/s beside the model; a camera
//! in a burst sends 100–300 Mev/s. Decoding everything and thinning afterwards falls
//! seconds behind; skipping raw blocks undecoded costs a few percent of decoding them
//! ([`crate::formats::EventReader::set_keep_share`]), so the reader stays on the clock
//! and the frames stay fresh, with fewer events, every one skipped counted.

use std::time::{Duration, Instant};

use crate::events::EventBatch;

/// The share decoded goes up again while the reader is at most this late.
const ON_TIME: Duration = Duration::from_millis(5);

/// The share decoded goes down while the reader is later than this.
const BEHIND: Duration = Duration::from_millis(20);

/// How often the share is reconsidered, in wall time.
const STEP: Duration = Duration::from_millis(10);

/// The least share decoded.
const MIN_SHARE: f64 = 1.0 / 64.0;

/// A reader this late even at the least share (it cannot even skip as fast as the
/// sensor sends) jumps over the bytes of its lateness unread.
const JUMP_LATE: Duration = Duration::from_millis(50);

/// The share of a paced replay to decode, adjusted as the replay goes.
#[derive(Debug)]
pub struct KeepUp {
    /// The rate budget, events per second of wall time (0: none).
    budget_per_wall_s: f64,
    /// Wall seconds per second of sensor time.
    wall_per_event_s: f64,
    /// The share that keeps the reader on time: down by a third when behind, up by a
    /// tenth and a little when on time (found again within a few hundred ms).
    on_time_share: f64,
    /// The share asked of the reader now.
    share: f64,
    /// At the last step: when, the events offered so far (decoded and skipped), and the
    /// newest event's time.
    last_step: Option<(Instant, u64, i64)>,
    /// Where this pass over the file started: byte position, events offered so far and
    /// the first event's time (for the bytes and events per µs of sensor time).
    pass_start: Option<(u64, u64, i64)>,
    /// When the reader last jumped.
    last_jump: Option<Instant>,
}

/// A jump over unread bytes, and the events estimated in them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jump {
    /// Bytes to jump over.
    pub bytes: u64,
    /// Events per byte so far in this pass.
    pub events_per_byte: f64,
    /// Bytes per µs of sensor time so far in this pass.
    pub bytes_per_us: f64,
}

impl KeepUp {
    /// For a replay at `wall_per_event_s` wall seconds per sensor second under a budget
    /// of `budget_mev_s` million events per wall second (0: none). The reader then
    /// decodes no more than the budget keeps: skipping whole blocks is the budget's
    /// random thinning done before decoding (a budget that thins otherwise, by pixel,
    /// is not given here).
    pub fn new(budget_mev_s: f64, wall_per_event_s: f64) -> Self {
        Self {
            budget_per_wall_s: budget_mev_s * 1e6,
            wall_per_event_s,
            on_time_share: 1.0,
            share: 1.0,
            last_step: None,
            pass_start: None,
            last_jump: None,
        }
    }

    /// A new pass over the file starts (its bytes and events are counted afresh).
    pub fn new_pass(&mut self) {
        self.pass_start = None;
    }

    /// Whether to jump, after a piece `late` whose newest event is at `newest_t_us`,
    /// the reader at byte `position` with `offered` events read (decoded or skipped):
    /// only at the least share and over 50 ms late, at most once in 50 ms,
    /// over the bytes of the sensor time it is late by.
    pub fn jump(
        &mut self,
        now: Instant,
        late: Duration,
        position: u64,
        offered: u64,
        newest_t_us: i64,
    ) -> Option<Jump> {
        let &mut (start, offered_then, t_then_us) = self.pass_start.get_or_insert((position, offered, newest_t_us));
        let recent = self.last_jump.is_some_and(|at| now.duration_since(at) < JUMP_LATE);
        if self.share > MIN_SHARE || late <= JUMP_LATE || recent || position <= start || newest_t_us <= t_then_us {
            return None;
        }
        let bytes_per_us = (position - start) as f64 / (newest_t_us - t_then_us) as f64;
        let late_us = late.as_secs_f64() * 1e6 / self.wall_per_event_s;
        self.last_jump = Some(now);
        Some(Jump {
            bytes: (late_us * bytes_per_us) as u64,
            events_per_byte: (offered - offered_then) as f64 / (position - start) as f64,
            bytes_per_us,
        })
    }

    /// The share to decode now.
    pub fn share(&self) -> f64 {
        self.share
    }

    /// The share to decode after a piece that was ready `late` after it was due, at
    /// `now`, when `offered` events have been read (decoded or skipped) and the newest
    /// is at `newest_t_us`: a new share when it changed.
    pub fn after_piece(&mut self, now: Instant, late: Duration, offered: u64, newest_t_us: i64) -> Option<f64> {
        let Some((at, offered_then, t_then_us)) = self.last_step else {
            self.last_step = Some((now, offered, newest_t_us));
            return None;
        };
        if now.duration_since(at) < STEP {
            return None;
        }
        self.last_step = Some((now, offered, newest_t_us));
        if late > BEHIND {
            self.on_time_share = (self.on_time_share * (2.0 / 3.0)).max(MIN_SHARE);
        } else if late <= ON_TIME {
            self.on_time_share = (self.on_time_share * 1.1 + 0.01).min(1.0);
        }
        // The offered rate per second of wall time, at the pace the replay should have.
        let span_wall_s = (newest_t_us - t_then_us) as f64 * 1e-6 * self.wall_per_event_s;
        let budget_share = if self.budget_per_wall_s > 0.0 && span_wall_s > 0.0 && offered > offered_then {
            let rate = (offered - offered_then) as f64 / span_wall_s;
            (self.budget_per_wall_s / rate).min(1.0)
        } else {
            1.0
        };
        // Small moves are kept back: each new share restarts the decoder's spacing.
        let share = self.on_time_share.min(budget_share).max(MIN_SHARE);
        if (share - self.share).abs() > 0.02 * self.share || (share == 1.0 && self.share < 1.0) {
            self.share = share;
            return Some(share);
        }
        None
    }
}

/// A live camera's clock going back by more than this, or ahead by more, starts its
/// pacing again (a restarted camera, another publisher), µs.
const LIVE_CLOCK_BACK_US: i64 = 1_000_000;
const LIVE_CLOCK_AHEAD_US: i64 = 10_000_000;

/// [`KeepUp`] for a live source of EVT3 packets (zenoh, ROS 2): the sensor's clock runs
/// at real time, so a source is late by the wall time since its first packet less the
/// sensor time since that packet's events — what waits in the subscriber's queue.
#[derive(Debug)]
pub struct LiveKeepUp {
    keep_up: KeepUp,
    /// When the pacing started, and the newest event then.
    start: Option<(Instant, i64)>,
    /// The newest event so far.
    newest_t_us: i64,
    /// Events decoded so far (the decoder counts those it skipped).
    decoded: u64,
    /// Whether lateness lowers the share (not where the pipeline blocks its source on
    /// purpose, every frame wanted: only the budget does then).
    follows_lateness: bool,
}

impl LiveKeepUp {
    /// Under a rate budget of `budget_mev_s` million events a second (0: none); with
    /// `follows_lateness`, also less while the source is behind the camera's clock.
    pub fn new(budget_mev_s: f64, follows_lateness: bool) -> Self {
        Self {
            keep_up: KeepUp::new(budget_mev_s, 1.0),
            start: None,
            newest_t_us: i64::MIN,
            decoded: 0,
            follows_lateness,
        }
    }

    /// After a packet that gave `decoded`, with `skipped` events of the stream skipped
    /// undecoded so far: the share to decode from now on, when it changed.
    pub fn after_packet(&mut self, now: Instant, decoded: &EventBatch, skipped: u64) -> Option<f64> {
        self.decoded += decoded.len() as u64;
        self.after(now, decoded.t_us.last().copied(), self.decoded + skipped)
    }

    /// After a packet whose newest event is at `newest_t_us` (`None`: it had none
    /// decoded), with `offered` events received so far (decoded or skipped).
    fn after(&mut self, now: Instant, newest_t_us: Option<i64>, offered: u64) -> Option<f64> {
        let t_us = newest_t_us?;
        let jumped = self.newest_t_us != i64::MIN
            && (t_us < self.newest_t_us - LIVE_CLOCK_BACK_US || t_us > self.newest_t_us + LIVE_CLOCK_AHEAD_US);
        self.newest_t_us = if jumped { t_us } else { self.newest_t_us.max(t_us) };
        if jumped || self.start.is_none() {
            self.start = Some((now, t_us));
        }
        let (wall, first_us) = self.start.expect("set above");
        let due = Duration::from_secs_f64((self.newest_t_us - first_us).max(0) as f64 * 1e-6);
        let late = match self.follows_lateness {
            true => now.duration_since(wall).saturating_sub(due),
            false => Duration::ZERO,
        };
        self.keep_up.after_piece(now, late, offered, self.newest_t_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reader that runs late decodes less until it is on time, then comes back to
    /// everything; a stream over the budget is decoded at the budget's share (with its
    /// margin) even on time.
    #[test]
    fn the_share_falls_while_behind_and_recovers_on_time() {
        let start = Instant::now();
        let mut keep_up = KeepUp::new(0.0, 1.0);
        let (mut share, mut offered, mut t_us) = (1.0, 0u64, 0i64);
        let mut step = |k: &mut KeepUp, i: u32, late_ms: u64, rate_mev_s: f64| {
            offered += (rate_mev_s * 1e4) as u64;
            t_us += 10_000;
            if let Some(s) = k.after_piece(start + STEP * i, Duration::from_millis(late_ms), offered, t_us) {
                share = s;
            }
            share
        };
        step(&mut keep_up, 0, 0, 100.0);
        let behind: Vec<f64> = (1..=6).map(|i| step(&mut keep_up, i, 50, 100.0)).collect();
        assert!(behind.windows(2).all(|w| w[1] < w[0]), "{behind:?}");
        assert!(behind[5] < 0.1, "{behind:?}");
        let recovered = (7..=80).map(|i| step(&mut keep_up, i, 0, 100.0)).last().unwrap();
        assert_eq!(recovered, 1.0, "back to every event once on time");

        let mut budgeted = KeepUp::new(30.0, 1.0);
        let shares: Vec<f64> = (0..20).map(|i| step(&mut budgeted, i, 0, 300.0)).collect();
        assert!((shares[19] - 30.0 / 300.0).abs() < 0.01, "{shares:?}");
    }

    /// Only a reader late past the jump threshold at the least share jumps, over the
    /// bytes of the sensor time it is late by, and not again at once.
    #[test]
    fn a_reader_late_at_the_least_share_jumps_over_its_lateness() {
        let start = Instant::now();
        // 2 bytes and 1 event a µs of sensor time, replayed ×2 (0.5 wall s a sensor s).
        let mut keep_up = KeepUp::new(0.0, 0.5);
        let late = Duration::from_millis(100);
        assert_eq!(keep_up.jump(start, late, 0, 0, 0), None, "the first piece starts the pass");
        assert_eq!(keep_up.jump(start, late, 2_000, 1_000, 1_000), None, "not at the least share yet");
        for i in 1..=12 {
            keep_up.after_piece(start + STEP * i, late, 1_000 * i as u64, 1_000 * i as i64);
        }
        assert_eq!(keep_up.share(), MIN_SHARE);
        let now = start + STEP * 13;
        assert_eq!(keep_up.jump(now, Duration::from_millis(40), 2_000, 1_000, 1_000), None, "on time enough");
        let jump = keep_up.jump(now, late, 2_000, 1_000, 1_000).expect("a jump");
        // 100 ms late at ×2 is 200 ms of sensor time: 400 000 bytes.
        assert_eq!((jump.bytes, jump.events_per_byte, jump.bytes_per_us), (400_000, 0.5, 2.0));
        assert_eq!(keep_up.jump(now + STEP, late, 4_000, 2_000, 2_000), None, "not twice within the threshold");
    }

    /// A live source whose packets wait in its queue (the wall clock runs ahead of the
    /// sensor's) decodes less, and all again once it is on time; a camera's clock that
    /// jumps starts the pacing again rather than reading as lateness.
    #[test]
    fn a_live_source_behind_its_packets_decodes_less_and_recovers() {
        let mut live = LiveKeepUp::new(0.0, true);
        let start = Instant::now();
        let mut share = 1.0;
        // 100 ms of wall time for every 50 ms of sensor time: ever later.
        for i in 0..20u32 {
            let now = start + Duration::from_millis(10 * i as u64);
            if let Some(s) = live.after(now, Some(5_000 * i as i64), 1_000 * i as u64) {
                share = s;
            }
        }
        assert!(share < 0.5, "share {share} while behind");
        // The camera's clock jumps 20 s ahead: not lateness; then on time for a while.
        let restart = start + Duration::from_millis(300);
        for i in 0..200u32 {
            let now = restart + Duration::from_millis(10 * i as u64);
            let t_us = 20_000_000 + 10_000 * i as i64;
            if let Some(s) = live.after(now, Some(t_us), 50_000 + 1_000 * i as u64) {
                share = s;
            }
        }
        assert_eq!(share, 1.0, "on time again");
        assert_eq!(live.after(restart, None, 0), None, "a packet without events changes nothing");
        // A source its pipeline blocks on purpose is late only by the budget.
        let mut blocked = LiveKeepUp::new(0.0, false);
        let changes = (0..20u32)
            .filter_map(|i| {
                let now = start + Duration::from_millis(10 * i as u64);
                blocked.after(now, Some(5_000 * i as i64), 1_000 * i as u64)
            })
            .count();
        assert_eq!(changes, 0);
    }
}
