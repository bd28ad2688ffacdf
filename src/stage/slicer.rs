//! The slicer: which time windows become frames. On the event clock (replay) a window of
//! `window_us` ends every `period_us` of event time ([`Slicer::next_frame`]); on the wall
//! clock (live) the caller's timer asks for the window ending at the newest event
//! ([`Slicer::frame_ending_at`]). A window with fewer than `min_events` events, or fewer
//! than `min_edge_events` events beside another one (`EdgeCounter`), is skipped and
//! counted rather than sent to the model.
//!
//! Windows adapt to the event rate: a window that shows too little structure — fewer
//! than `stretch_edge_events` events beside another event — is stretched back in time,
//! doubling, up to `max_window_us`, and only skipped when even that is sparse. A quiet
//! scene or a sparse HD stream gives frames of enough events to track (the model still
//! sees a Tencode frame: times are normalized to its window), a busy one keeps the
//! window it was trained on. `max_window_us = window_us` is a fixed window.
//!
//! When the period is longer than `max_step_us`, the periods are cut into equal steps no
//! longer than it, and the windows ending between published frames are
//! [`FrameKind::Step`] frames: the tracker follows the motion through them, so that a
//! frame 100 ms after the last one is matched where the motion carried it rather than
//! searched for over the whole view, and nothing of theirs is published.

use serde::{Deserialize, Serialize};

use crate::encode::Window;
use crate::events::EventBatch;
use crate::stage::ring::EventRing;

/// Slicer settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SlicerConfig {
    /// Time between frame ends, microseconds (50 000 = 20 frames/s).
    pub period_us: i64,
    /// Window length Δt, microseconds: the shortest window, the model's.
    pub window_us: i64,
    /// Longest a window is stretched to, microseconds (`window_us`: no stretching).
    pub max_window_us: i64,
    /// A window with fewer edge events (beside another event) than this is stretched,
    /// up to `max_window_us`.
    pub stretch_edge_events: usize,
    /// Windows with fewer events are skipped.
    pub min_events: usize,
    /// Windows with fewer events that have another event at a neighbouring pixel are
    /// skipped (0: no such check). Sensor noise is spatially isolated, so a window where
    /// the view has stopped (a zoom's or a sweep's turning point) holds hundreds of noise
    /// events at VGA but almost no edge events; matching such a frame fails.
    pub min_edge_events: usize,
    /// Longest time between the frames the tracker sees, microseconds: a longer period is
    /// cut into steps ([`FrameKind::Step`]).
    pub max_step_us: i64,
}

impl Default for SlicerConfig {
    fn default() -> Self {
        Self {
            period_us: 50_000,
            window_us: 10_000,
            max_window_us: DEFAULT_MAX_WINDOW_US,
            stretch_edge_events: (DEFAULT_STRETCH_EDGE_DENSITY * 640.0 * 480.0) as usize,
            min_events: 100,
            min_edge_events: DEFAULT_MIN_EDGE_EVENTS,
            max_step_us: DEFAULT_MAX_STEP_US,
        }
    }
}

impl SlicerConfig {
    /// Windows per period: the published one and the steps before it.
    pub fn windows_per_period(&self) -> i64 {
        steps_across(self.period_us, self.max_step_us)
    }

    /// Time between windows (published or steps), microseconds: the wall clock's tick.
    pub fn tick_us(&self) -> i64 {
        self.period_us / self.windows_per_period()
    }

    /// What the `index`-th window of a schedule is: every [`Self::windows_per_period`]-th
    /// is published, from the first.
    fn kind_of(&self, index: u64) -> FrameKind {
        match index % self.windows_per_period() as u64 {
            0 => FrameKind::Published,
            _ => FrameKind::Step,
        }
    }

    /// The end of the `index`-th window of a schedule whose first window ends at
    /// `first_end_us`: published windows a whole period apart, steps evenly between.
    fn end_of(&self, first_end_us: i64, index: u64) -> i64 {
        let n = self.windows_per_period() as u64;
        let (period, within) = ((index / n) as i64, (index % n) as i64);
        first_end_us + period * self.period_us + within * self.period_us / n as i64
    }
}

/// The default `max_window_us`: 10 windows of the model's, two frame periods at 20
/// frames/s.
pub const DEFAULT_MAX_WINDOW_US: i64 = 100_000;

/// The default edge events per sensor pixel below which a window is stretched: a 10 ms
/// window of a hand-held 320×240 DVXplorer (tracked to 0.6 px forward and back) holds
/// about 2 % of its pixels' worth of events.
pub const DEFAULT_STRETCH_EDGE_DENSITY: f64 = 0.01;

/// The default `min_edge_events` (models/README.md: what it was measured against).
pub const DEFAULT_MIN_EDGE_EVENTS: usize = 200;

/// The default `max_step_us`: at 50 ms apart the tracker holds 97–98 % of frame pairs of
/// unseen scenes at up to 700 px/s (models/README.md), and one step a period keeps a
/// 100 ms period within the 20 frames/s budget of 2 cores.
pub const DEFAULT_MAX_STEP_US: i64 = 50_000;

/// Most windows a period is cut into: past this the steps cost more model time than a
/// shorter period would.
const MAX_WINDOWS_PER_PERIOD: i64 = 8;

/// Into how many equal steps a gap of `gap_us` is cut so that none is longer than
/// `max_step_us` (1 to 8: past that the steps cost more model time than a shorter period
/// would).
pub fn steps_across(gap_us: i64, max_step_us: i64) -> i64 {
    let step = max_step_us.max(1);
    ((gap_us.abs() + step - 1) / step).clamp(1, MAX_WINDOWS_PER_PERIOD)
}

/// The windows the slicer would put between `first` and `last` (each as long as
/// `first`, evenly spaced, none more than `max_step_us` after the one before): the steps
/// a tracker follows from one to the other, oldest first; none where `last` is not later.
pub fn step_windows(first: Window, last: Window, max_step_us: i64) -> Vec<Window> {
    let gap_us = last.t1_us - first.t1_us;
    if gap_us <= 0 {
        return Vec::new();
    }
    let n = steps_across(gap_us, max_step_us);
    (1..n).map(|k| Window { t0_us: first.t0_us + k * gap_us / n, t1_us: first.t1_us + k * gap_us / n }).collect()
}

/// What a window is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrameKind {
    /// A frame of the published rate: its features, matches and homographies go out.
    Published,
    /// A window between two published ones: the tracker follows the motion through it,
    /// nothing of it is published.
    Step,
}

/// Counters of a slicer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SlicerStats {
    /// Windows handed on as published frames.
    pub frames: u64,
    /// Windows handed on as steps between published frames ([`FrameKind::Step`]).
    #[serde(default)]
    pub steps: u64,
    /// Windows skipped for having too few events, or too few edge events (noise).
    pub skipped_sparse: u64,
    /// Of those, the step windows.
    #[serde(default)]
    pub skipped_sparse_steps: u64,
    /// Windows handed on (frames or steps) stretched past `window_us` for structure.
    #[serde(default)]
    pub stretched: u64,
    /// Windows of which the ring had already dropped events.
    pub truncated: u64,
    /// Wall-clock ticks with no event newer than the last frame's (nothing to show).
    pub skipped_idle: u64,
}

/// How the note of a run that made no frame begins ([`SlicerStats::notes`]): what a
/// person must not miss, which the command line prints as a warning.
pub const NO_FRAME: &str = "no frame:";

impl SlicerStats {
    /// What a person should know of these counts under `config`, in words (empty when
    /// every window was a frame of the configured length): no frame at all, windows
    /// stretched, windows skipped as too sparse.
    pub fn notes(&self, config: &SlicerConfig) -> Vec<String> {
        let ms = |us: i64| us as f64 / 1e3;
        let handed_on = self.frames + self.steps;
        let mut notes = Vec::new();
        if self.frames == 0 {
            notes.push(match self.skipped_sparse {
                0 => format!("{NO_FRAME} the stream is shorter than one frame period and has too few events"),
                n => format!(
                    "{NO_FRAME} all {n} windows were too sparse to track (under {} events, or under {} beside \
                     another event, even stretched to {} ms) — is the stream noise? see slicer.min_edge_events",
                    config.min_events,
                    config.min_edge_events,
                    ms(config.max_window_us.max(config.window_us))
                ),
            });
        } else if self.skipped_sparse > 0 {
            notes.push(format!(
                "{} of {} windows skipped as too sparse to track, even stretched to {} ms",
                self.skipped_sparse,
                handed_on + self.skipped_sparse,
                ms(config.max_window_us.max(config.window_us))
            ));
        }
        if self.stretched > 0 {
            notes.push(format!(
                "{} of {handed_on} windows stretched past {} ms (up to {} ms): the stream is sparse, under {} \
                 events beside another in {} ms",
                self.stretched,
                ms(config.window_us),
                ms(config.max_window_us),
                config.stretch_edge_events,
                ms(config.window_us)
            ));
        }
        notes
    }
}

/// Emits windows as event time advances.
#[derive(Clone, Debug)]
pub struct Slicer {
    config: SlicerConfig,
    /// End of the event clock's first window since the start or the last restart.
    first_end_us: Option<i64>,
    /// Windows due since then (event clock) or ticks (wall clock): which is published.
    index: u64,
    /// End of the last wall-clock frame.
    last_end_us: Option<i64>,
    edges: EdgeCounter,
    stats: SlicerStats,
    /// Whether a published frame came since the start or the last restart.
    published_since_start: bool,
}

impl Slicer {
    /// A slicer; the first window ends one window length after the first event.
    pub fn new(config: SlicerConfig) -> Self {
        Self {
            config,
            first_end_us: None,
            index: 0,
            last_end_us: None,
            edges: EdgeCounter::default(),
            stats: SlicerStats::default(),
            published_since_start: false,
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> SlicerStats {
        self.stats
    }

    /// Starts the schedule again at `t_us`, the first event of a new event clock (see
    /// [`crate::stage::ring::ClockChange`]): the next event-clock window ends one window
    /// length after it, and the next wall-clock frame shows it even if its time is older
    /// than the last frame's.
    pub fn restart_at(&mut self, t_us: i64) {
        self.first_end_us = Some(t_us + self.config.window_us);
        self.index = 0;
        self.last_end_us = None;
        self.published_since_start = false;
    }

    /// At the end of a stream that gave no published frame since it (re)started — a
    /// recording shorter than its first window — the window ending just after
    /// `newest_t_us`, unless sparse: every recording with structure gives a frame.
    pub fn last_frame(&mut self, ring: &EventRing, newest_t_us: i64, out: &mut EventBatch) -> Option<Window> {
        if self.published_since_start {
            return None;
        }
        self.take(ring, newest_t_us + 1, out, FrameKind::Published)
    }

    /// The next due window whose end is at or before `newest_t_us`, with its events
    /// copied from `ring` into `out`; `None` when no window is due. Sparse windows are
    /// skipped (counted) and the next one is tried.
    pub fn next_frame(
        &mut self,
        ring: &EventRing,
        newest_t_us: i64,
        out: &mut EventBatch,
    ) -> Option<(Window, FrameKind)> {
        let c = self.config;
        loop {
            let first = *self.first_end_us.get_or_insert(ring.oldest_t_us()? + c.window_us);
            let end = c.end_of(first, self.index);
            if end > newest_t_us {
                return None;
            }
            let kind = c.kind_of(self.index);
            self.index += 1;
            if let Some(window) = self.take(ring, end, out, kind) {
                return Some((window, kind));
            }
        }
    }

    /// The wall-clock tick's frame (the timer ticks every [`SlicerConfig::tick_us`]): the
    /// window ending just after `newest_t_us` (the newest event received), or `None` when
    /// no newer event arrived since the last frame (counted idle) or the window is sparse
    /// (counted).
    pub fn frame_ending_at(
        &mut self,
        ring: &EventRing,
        newest_t_us: i64,
        out: &mut EventBatch,
    ) -> Option<(Window, FrameKind)> {
        let kind = self.config.kind_of(self.index);
        self.index += 1;
        let end = newest_t_us + 1;
        if self.last_end_us.is_some_and(|last| end <= last) {
            self.stats.skipped_idle += 1;
            return None;
        }
        self.last_end_us = Some(end);
        self.take(ring, end, out, kind).map(|w| (w, kind))
    }

    /// The window ending at `end_us`, stretched (doubling) while it shows too little
    /// structure, unless even the longest is sparse.
    fn take(&mut self, ring: &EventRing, end_us: i64, out: &mut EventBatch, kind: FrameKind) -> Option<Window> {
        let c = self.config;
        let max_us = c.max_window_us.max(c.window_us);
        // Edge events are counted up to what decides: the stretch target where a window
        // may still grow, the skip threshold otherwise.
        let goal = match max_us > c.window_us {
            true => c.stretch_edge_events.max(c.min_edge_events),
            false => c.min_edge_events,
        };
        let mut length_us = c.window_us;
        let (window, read, edges) = loop {
            let window = Window { t0_us: end_us - length_us, t1_us: end_us };
            let read = ring.read_window(window.t0_us, window.t1_us, out);
            let edges = if goal > 0 { self.edges.count(out, goal) } else { 0 };
            if (read.events >= c.min_events && edges >= goal) || length_us >= max_us {
                break (window, read, edges);
            }
            length_us = (2 * length_us).min(max_us);
        };
        self.stats.truncated += read.truncated as u64;
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!(t1_us = end_us, length_us, events = read.events, edges, "window");
        }
        let sparse = read.events < c.min_events || edges < c.min_edge_events;
        let step = kind == FrameKind::Step;
        if sparse {
            self.stats.skipped_sparse += 1;
            self.stats.skipped_sparse_steps += step as u64;
            return None;
        }
        match kind {
            FrameKind::Published => (self.stats.frames, self.published_since_start) = (self.stats.frames + 1, true),
            FrameKind::Step => self.stats.steps += 1,
        }
        self.stats.stretched += (length_us > c.window_us) as u64;
        Some(window)
    }

    /// The settings.
    pub fn config(&self) -> SlicerConfig {
        self.config
    }

    /// Whether `window` (one this slicer handed on) was stretched past `window_us`.
    pub fn stretched(&self, window: Window) -> bool {
        window.t1_us - window.t0_us > self.config.window_us
    }
}

/// Counts a window's edge events: those with another event at one of the 8 neighbouring
/// pixels. Moving edges fire runs of neighbouring pixels; background noise (0.1 Hz a pixel
/// gives ~300 events a 10 ms window at 640×480) almost never lands beside another event,
/// and a hot pixel firing again does not count as its own neighbour.
#[derive(Clone, Debug, Default)]
struct EdgeCounter {
    /// Events per pixel of the current window, with a one-pixel margin all round so that
    /// neighbours never leave the grid; zero between calls.
    hits: Vec<u8>,
}

impl EdgeCounter {
    /// Edge events of `events`, counted until `enough` is reached.
    fn count(&mut self, events: &EventBatch, enough: usize) -> usize {
        let (Some(&max_x), Some(&max_y)) = (events.x.iter().max(), events.y.iter().max()) else { return 0 };
        let stride = max_x as usize + 3;
        let cells = stride * (max_y as usize + 3);
        if self.hits.len() < cells {
            self.hits.resize(cells, 0);
        }
        let cell = |x: u16, y: u16| (y as usize + 1) * stride + x as usize + 1;
        for (&x, &y) in events.x.iter().zip(&events.y) {
            let h = &mut self.hits[cell(x, y)];
            *h = h.saturating_add(1);
        }
        let mut edge = 0;
        for (&x, &y) in events.x.iter().zip(&events.y) {
            let c = cell(x, y);
            let neighbours =
                [c - stride - 1, c - stride, c - stride + 1, c - 1, c + 1, c + stride - 1, c + stride, c + stride + 1];
            edge += neighbours.iter().any(|&n| self.hits[n] != 0) as usize;
            if edge >= enough {
                break;
            }
        }
        for (&x, &y) in events.x.iter().zip(&events.y) {
            self.hits[cell(x, y)] = 0;
        }
        edge
    }
}

/// `[slicer]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlicerSection {
    /// Time between frames, milliseconds.
    pub period_ms: f64,
    /// Window length Δt, milliseconds: the shortest window, the model's.
    pub window_ms: f64,
    /// Longest a window is stretched to when it shows too little structure,
    /// milliseconds (`window_ms`: a fixed window).
    pub max_window_ms: f64,
    /// Edge events per sensor pixel below which a window is stretched.
    pub stretch_edge_density: f64,
    /// Windows with fewer events are skipped.
    pub min_events: usize,
    /// Windows with fewer events beside another event (isolated noise left out) are
    /// skipped; 0: no such check.
    pub min_edge_events: usize,
    /// Longest time between the frames the tracker sees, milliseconds: a longer period is
    /// cut into steps the tracker follows the motion through without publishing them.
    pub max_step_ms: f64,
    /// Which clock paces frames.
    pub clock: SlicerClock,
}

impl Default for SlicerSection {
    fn default() -> Self {
        Self {
            period_ms: 50.0,
            window_ms: 10.0,
            max_window_ms: DEFAULT_MAX_WINDOW_US as f64 / 1e3,
            stretch_edge_density: DEFAULT_STRETCH_EDGE_DENSITY,
            min_events: 100,
            min_edge_events: DEFAULT_MIN_EDGE_EVENTS,
            max_step_ms: DEFAULT_MAX_STEP_US as f64 / 1e3,
            clock: SlicerClock::Auto,
        }
    }
}

/// The clock frames are emitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SlicerClock {
    /// `event` for file sources, `wall` for live (zenoh, ros2) sources.
    Auto,
    /// A window ends every period of event time: replays give the same frames at any
    /// speed (deterministic).
    Event,
    /// A frame every period of wall time, of the newest Δt of events received: live
    /// sources keep their frame rate whatever the events' timestamps do.
    Wall,
}

impl SlicerSection {
    /// Whether frames follow the wall clock, for a `live` source (a camera heard over
    /// the network) or not (a file).
    pub fn wall_clock(&self, live: bool) -> bool {
        match self.clock {
            SlicerClock::Auto => live,
            SlicerClock::Event => false,
            SlicerClock::Wall => true,
        }
    }
}

impl SlicerSection {
    /// The slicer's settings in microseconds, for a sensor of `sensor`.
    pub fn config(&self, sensor: crate::events::SensorSize) -> SlicerConfig {
        let pixels = sensor.width as f64 * sensor.height as f64;
        SlicerConfig {
            period_us: (self.period_ms * 1e3).round() as i64,
            window_us: (self.window_ms * 1e3).round() as i64,
            max_window_us: (self.max_window_ms * 1e3).round() as i64,
            stretch_edge_events: (self.stretch_edge_density * pixels).round() as usize,
            min_events: self.min_events,
            min_edge_events: self.min_edge_events,
            max_step_us: (self.max_step_ms * 1e3).round() as i64,
        }
    }

    /// Checks the times, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let times = [
            ("slicer.period_ms", self.period_ms),
            ("slicer.window_ms", self.window_ms),
            ("slicer.max_step_ms", self.max_step_ms),
        ];
        for (key, v) in times {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{key} = {v} must be positive"));
            }
        }
        if !(self.max_window_ms >= self.window_ms) {
            return Err(format!(
                "slicer.max_window_ms = {} must be at least slicer.window_ms = {} (equal: a fixed window)",
                self.max_window_ms, self.window_ms
            ));
        }
        if !(self.stretch_edge_density.is_finite() && (0.0..=1.0).contains(&self.stretch_edge_density)) {
            return Err(format!("slicer.stretch_edge_density = {} must be within 0 and 1", self.stretch_edge_density));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::Event;

    /// The default settings with a fixed window: what the tests below slice.
    fn fixed() -> SlicerConfig {
        SlicerConfig { max_window_us: 10_000, ..SlicerConfig::default() }
    }

    #[test]
    fn windows_on_the_event_clock_and_sparse_ones_skipped() {
        let ring = EventRing::new(10_000);
        // Dense from 0 to 100 ms, nothing from 100 to 200 ms, dense again to 300 ms.
        let times = (0..100_000).step_by(50).chain((200_000..300_000).step_by(50));
        ring.append(&times.map(|t| Event { t_us: t, x: 1, y: 1, on: true }).collect());
        let mut s = Slicer::new(SlicerConfig { min_edge_events: 0, ..fixed() });
        let mut out = EventBatch::default();
        let mut ends = Vec::new();
        while let Some((w, _)) = s.next_frame(&ring, 299_950, &mut out) {
            assert_eq!(out.len(), 200);
            ends.push(w.t1_us);
        }
        assert_eq!(ends, vec![10_000, 60_000, 210_000, 260_000]);
        assert_eq!(s.stats(), SlicerStats { frames: 4, skipped_sparse: 2, ..SlicerStats::default() });
    }

    #[test]
    fn step_windows_fall_evenly_between_two_windows() {
        let (first, last) = (Window { t0_us: 0, t1_us: 10_000 }, Window { t0_us: 100_000, t1_us: 110_000 });
        assert_eq!(step_windows(first, last, 50_000), vec![Window { t0_us: 50_000, t1_us: 60_000 }]);
        let thirds: Vec<i64> = step_windows(first, last, 40_000).iter().map(|w| w.t1_us).collect();
        assert_eq!(thirds, vec![43_333, 76_666]);
        assert!(step_windows(first, last, 100_000).is_empty(), "close enough: no step");
        assert!(step_windows(last, first, 10_000).is_empty(), "backwards: no step");
    }

    #[test]
    fn a_period_longer_than_the_step_is_cut_into_steps_on_both_clocks() {
        let ring = EventRing::new(100_000);
        ring.append(&(0..400_000).step_by(50).map(|t| Event { t_us: t, x: 1, y: 1, on: true }).collect());
        let config = SlicerConfig { period_us: 100_000, min_edge_events: 0, ..fixed() };
        assert_eq!((config.windows_per_period(), config.tick_us()), (2, 50_000));
        let mut s = Slicer::new(config);
        let mut out = EventBatch::default();
        let windows: Vec<(i64, FrameKind)> =
            std::iter::from_fn(|| s.next_frame(&ring, 399_950, &mut out)).map(|(w, k)| (w.t1_us, k)).collect();
        use FrameKind::{Published as P, Step as S};
        assert_eq!(
            windows,
            vec![
                (10_000, P),
                (60_000, S),
                (110_000, P),
                (160_000, S),
                (210_000, P),
                (260_000, S),
                (310_000, P),
                (360_000, S)
            ]
        );
        assert_eq!((s.stats().frames, s.stats().steps), (4, 4));
        // 70 ms cut in two steps of 35; a step as long as the period: no steps.
        let uneven = SlicerConfig { period_us: 70_000, ..config };
        assert_eq!(uneven.end_of(10_000, 3), 10_000 + 70_000 + 35_000);
        assert_eq!(SlicerConfig { max_step_us: 100_000, ..config }.windows_per_period(), 1);
        // On the wall clock every other tick is published.
        let mut s = Slicer::new(config);
        let kinds: Vec<FrameKind> =
            (0..4).map(|k| s.frame_ending_at(&ring, 100_000 + k * 50_000, &mut out).expect("a window").1).collect();
        assert_eq!(kinds, vec![P, S, P, S]);
    }

    #[test]
    fn windows_of_isolated_noise_are_skipped_and_edges_kept() {
        let ring = EventRing::new(100_000);
        // 0–10 ms: 600 events on a 7-pixel grid (none beside another, one pixel firing
        // again); 50–60 ms: a vertical edge sweeping right, 600 events.
        let mut events: Vec<Event> = (0..600)
            .map(|k| Event { t_us: k * 16, x: (7 * (k % 40)) as u16, y: (7 * (k / 40)) as u16, on: true })
            .collect();
        events.push(Event { t_us: 9_700, x: 0, y: 0, on: false });
        events.extend((0..600).map(|k| Event {
            t_us: 50_000 + k * 16,
            x: (k / 60) as u16,
            y: (k % 60) as u16,
            on: true,
        }));
        ring.append(&events.into_iter().collect());
        let config = SlicerConfig { min_edge_events: 500, ..fixed() };
        let mut s = Slicer::new(config);
        let mut out = EventBatch::default();
        let (w, _) = s.next_frame(&ring, 60_000, &mut out).expect("the edge's window");
        assert_eq!((w.t1_us, out.len()), (60_000, 600));
        assert_eq!(s.stats().skipped_sparse, 1, "the noise window");
        // Without the check both are frames.
        let mut s = Slicer::new(SlicerConfig { min_edge_events: 0, ..config });
        assert_eq!(s.next_frame(&ring, 60_000, &mut out).map(|(w, _)| w.t1_us), Some(10_000));
        let mut counter = EdgeCounter::default();
        let noise = ring.read_window(0, 10_000, &mut out);
        assert_eq!((noise.events, counter.count(&out, usize::MAX)), (601, 0));
        assert!(counter.hits.iter().all(|&h| h == 0), "left clear for the next window");
    }

    #[test]
    fn after_a_clock_reset_both_clocks_slice_the_new_events() {
        let events = |range: std::ops::Range<i64>| range.step_by(20).map(|t| Event { t_us: t, x: 1, y: 1, on: true });
        let config = SlicerConfig { min_edge_events: 0, ..fixed() };
        let mut out = EventBatch::default();
        for wall_clock in [false, true] {
            let ring = EventRing::new(100_000);
            let mut s = Slicer::new(config);
            ring.append(&events(500_000..600_000).collect());
            let before = if wall_clock {
                s.frame_ending_at(&ring, 599_980, &mut out)
            } else {
                s.next_frame(&ring, 599_980, &mut out)
            };
            assert!(before.is_some());
            // The log starts again at 0.
            let change = ring.append(&events(0..100_000).collect());
            s.restart_at(change.restart_at_us().expect("a reset"));
            let after = if wall_clock {
                s.frame_ending_at(&ring, 99_980, &mut out)
            } else {
                s.next_frame(&ring, 99_980, &mut out)
            };
            let (after, _) = after.expect("frames resume");
            assert!(after.t1_us <= 100_000, "{after:?}");
            assert_eq!(out.len(), 500, "wall clock {wall_clock}");
        }
    }

    #[test]
    fn wall_clock_frames_show_the_newest_events_once() {
        let ring = EventRing::new(10_000);
        ring.append(&(0..20_000).step_by(20).map(|t| Event { t_us: t, x: 1, y: 1, on: true }).collect());
        let mut s = Slicer::new(SlicerConfig { min_edge_events: 0, ..fixed() });
        let mut out = EventBatch::default();
        let (w, _) = s.frame_ending_at(&ring, 19_980, &mut out).unwrap();
        assert_eq!((w.t0_us, w.t1_us, out.len()), (9_981, 19_981, 500));
        assert_eq!(s.frame_ending_at(&ring, 19_980, &mut out), None, "no new events: idle");
        ring.append(&(20_000..20_100).step_by(20).map(|t| Event { t_us: t, x: 1, y: 1, on: true }).collect());
        assert!(s.frame_ending_at(&ring, 20_080, &mut out).is_some());
        assert_eq!(s.stats(), SlicerStats { frames: 2, skipped_idle: 1, ..SlicerStats::default() });
    }

    #[test]
    fn sparse_windows_stretch_until_they_show_structure() {
        let ring = EventRing::new(100_000);
        // An edge sweeping right, 40 events a millisecond (rows 0–39 of one column each
        // millisecond): 400 edge events in 10 ms.
        let events = (0..100_000i64).step_by(25).map(|t| Event {
            t_us: t,
            x: (t / 1000) as u16,
            y: (t % 1000 / 25) as u16,
            on: true,
        });
        ring.append(&events.collect());
        let config = SlicerConfig { stretch_edge_events: 1_500, min_edge_events: 200, ..SlicerConfig::default() };
        let mut s = Slicer::new(config);
        let mut out = EventBatch::default();
        // The first window ends at 10 ms; 400 edge events there, 1 500 wanted: stretched to
        // 40 ms reaches back before the first event (400 events), so up to the longest.
        let (w, _) = s.next_frame(&ring, 99_975, &mut out).expect("a frame");
        assert_eq!((w.t0_us, w.t1_us), (10_000 - 100_000, 10_000));
        // At 60 ms: 20 ms holds 800 edge events, 40 ms 1 600.
        let (w, _) = s.next_frame(&ring, 99_975, &mut out).expect("a frame");
        assert_eq!((w.t0_us, w.t1_us, out.len()), (20_000, 60_000, 1_600));
        assert_eq!(s.stats().stretched, 2);
        // The same stream at a fixed window: frames of 10 ms, none stretched.
        let mut s = Slicer::new(SlicerConfig { max_window_us: 10_000, ..config });
        let (w, _) = s.next_frame(&ring, 99_975, &mut out).expect("a frame");
        assert_eq!((w.t1_us - w.t0_us, out.len(), s.stats().stretched), (10_000, 400, 0));
        // Too sparse even at the longest: skipped and counted.
        let mut s = Slicer::new(SlicerConfig { min_edge_events: 5_000, ..config });
        assert_eq!(s.next_frame(&ring, 99_975, &mut out), None);
        assert_eq!((s.stats().skipped_sparse, s.stats().stretched), (2, 0));
    }
}
