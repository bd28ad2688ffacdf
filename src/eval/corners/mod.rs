//! The paper's event-corner baselines (Table 2): evHarris (Vasco et al. 2016), evFAST
//! (Mueggler et al. 2017), Arc* (Alzugaray & Chli 2018) and luvHarris (Glover et al.
//! 2021). Each decides event by event whether an event is a corner, from a surface of
//! the events before it. The planar protocol needs keypoints with descriptors, so the
//! corner events of a window become keypoints ([`keypoints`]) that ORB describes on the
//! window's time surface (`baseline::CvWorker::describe`), as the paper pairs them.
//!
//! - [`harris`]: the Harris response of both Harris detectors;
//! - [`arcs`]: the circle tests of evFAST and Arc*.

pub mod arcs;
pub mod harris;

use crate::encode::Window;
use crate::events::{EventBatch, SensorSize};
use crate::features::Keypoint;
use harris::{CORNER_THRESHOLD, Harris, PATCH};

/// Which event-corner detector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CornerDetector {
    /// Harris on the binary patch of the 25 newest pixels of the event's polarity in the
    /// 9×9 neighbourhood of each event.
    EvHarris,
    /// The newest timestamps of the event's polarity form one contiguous arc of a
    /// corner's length on both circles around it.
    EvFast,
    /// evFAST's circles searched from the newest element outwards, on a surface that
    /// ignores repeated events of a pixel, and corners wider than a half turn.
    ArcStar,
    /// Harris computed over a threshold ordinal surface at a fixed period, looked up per
    /// event.
    LuvHarris,
}

/// Events before a window that build the detectors' surfaces: recent enough that the
/// surfaces show the window's edges, long enough for Arc*'s filter.
pub const HISTORY_US: i64 = 50_000;

/// Pixels from the sensor's border where no detector looks (the outer circle's radius,
/// the Harris patch's reach).
const BORDER_PX: usize = 4;

/// Timestamp of a pixel that has not fired.
const NEVER_US: i64 = i64::MIN / 2;

/// Arc*'s filter: a pixel's event of the same polarity as its last one, within this time
/// of it, leaves the surface as it is (a pixel fires several times as one edge passes).
const ARC_STAR_REFRACTORY_US: i64 = 50_000;

/// Events of evHarris' binary patch: the newest of the 9×9 neighbourhood.
const EV_HARRIS_NEWEST: usize = 25;

/// Half the side of luvHarris' TOS update patch (7×7).
const TOS_RADIUS: usize = 3;

/// Neighbouring events a pixel of the TOS stays set for: two a row of the update patch,
/// which keeps edges about two pixels thick.
const TOS_KEEP: u8 = (2 * (2 * TOS_RADIUS + 1)) as u8;

/// Response of luvHarris' map above which an event is a corner: lower than evHarris'
/// threshold, since the TOS keeps edges two pixels thick where evHarris' patch of the 25
/// newest pixels fills a corner (on a moving square, the map peaks at about 10 on its
/// corners and stays under 4 along its edges).
const LUV_HARRIS_THRESHOLD: f32 = 5.0;

/// How often luvHarris recomputes its Harris map, microseconds of event time (it does so
/// as fast as its thread can; on 2 cores that is about every millisecond at 480×360).
const LUV_HARRIS_MAP_PERIOD_US: i64 = 1_000;

/// One event the detector called a corner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CornerEvent {
    /// Column.
    pub x: u16,
    /// Row.
    pub y: u16,
    /// Time, microseconds.
    pub t_us: i64,
}

/// The last timestamp per pixel, one surface per polarity.
struct ActiveEvents {
    width: usize,
    height: usize,
    t_us: [Vec<i64>; 2],
}

impl ActiveEvents {
    fn new(sensor: SensorSize) -> Self {
        let n = sensor.width as usize * sensor.height as usize;
        Self {
            width: sensor.width as usize,
            height: sensor.height as usize,
            t_us: [vec![NEVER_US; n], vec![NEVER_US; n]],
        }
    }

    /// Whether the circles and patches around `(x, y)` lie on the sensor.
    fn away_from_border(&self, x: usize, y: usize) -> bool {
        (BORDER_PX..self.width - BORDER_PX).contains(&x) && (BORDER_PX..self.height - BORDER_PX).contains(&y)
    }

    /// The timestamps of `circle` around `(x, y)` in polarity `p`'s surface.
    fn circle<const N: usize>(&self, p: usize, x: usize, y: usize, circle: &[(i32, i32); N]) -> [i64; N] {
        circle.map(|(dx, dy)| self.t_us[p][(y as i32 + dy) as usize * self.width + (x as i32 + dx) as usize])
    }
}

/// One detector's state over a stream of events.
enum State {
    Fast(ActiveEvents),
    ArcStar {
        surface: ActiveEvents,
        latest_us: [Vec<i64>; 2],
    },
    EvHarris {
        surface: ActiveEvents,
        harris: Harris,
        scratch: Vec<f32>,
    },
    LuvHarris {
        tos: Vec<u8>,
        width: usize,
        height: usize,
        harris: Harris,
        image: Vec<f32>,
        map: Vec<f32>,
        map_due_us: i64,
    },
}

impl State {
    fn new(detector: CornerDetector, sensor: SensorSize) -> Self {
        let n = sensor.width as usize * sensor.height as usize;
        match detector {
            CornerDetector::EvFast => State::Fast(ActiveEvents::new(sensor)),
            CornerDetector::ArcStar => {
                State::ArcStar { surface: ActiveEvents::new(sensor), latest_us: [vec![NEVER_US; n], vec![NEVER_US; n]] }
            }
            CornerDetector::EvHarris => {
                State::EvHarris { surface: ActiveEvents::new(sensor), harris: Harris::default(), scratch: Vec::new() }
            }
            CornerDetector::LuvHarris => State::LuvHarris {
                tos: vec![0; n],
                width: sensor.width as usize,
                height: sensor.height as usize,
                harris: Harris::default(),
                image: Vec::new(),
                map: vec![0.0; n],
                map_due_us: NEVER_US,
            },
        }
    }

    /// Takes the event `(x, y, t_us, p)` into the surfaces and, when `test` is set, says
    /// whether it is a corner.
    fn event(&mut self, x: usize, y: usize, t_us: i64, p: usize, test: bool) -> bool {
        match self {
            State::Fast(s) => {
                s.t_us[p][y * s.width + x] = t_us;
                test && s.away_from_border(x, y) && {
                    arcs::fast_arc(&s.circle(p, x, y, &arcs::INNER), arcs::INNER_ARC)
                        && arcs::fast_arc(&s.circle(p, x, y, &arcs::OUTER), arcs::OUTER_ARC)
                }
            }
            State::ArcStar { surface: s, latest_us } => {
                let i = y * s.width + x;
                let repeated =
                    t_us <= latest_us[p][i] + ARC_STAR_REFRACTORY_US && latest_us[1 - p][i] <= latest_us[p][i];
                latest_us[p][i] = t_us;
                if repeated {
                    return false;
                }
                s.t_us[p][i] = t_us;
                test && s.away_from_border(x, y) && {
                    arcs::arc_star(&s.circle(p, x, y, &arcs::INNER), arcs::INNER_ARC)
                        && arcs::arc_star(&s.circle(p, x, y, &arcs::OUTER), arcs::OUTER_ARC)
                }
            }
            State::EvHarris { surface: s, harris, scratch } => {
                s.t_us[p][y * s.width + x] = t_us;
                if !test || !s.away_from_border(x, y) {
                    return false;
                }
                // The patch's pixels that have fired, newest first.
                let mut fired: Vec<(i64, usize)> = (0..PATCH * PATCH)
                    .map(|k| {
                        let (px, py) = (x + k % PATCH - PATCH / 2, y + k / PATCH - PATCH / 2);
                        (s.t_us[p][py * s.width + px], k)
                    })
                    .filter(|&(t, _)| t > NEVER_US)
                    .collect();
                if fired.len() < EV_HARRIS_NEWEST {
                    return false;
                }
                fired.select_nth_unstable_by(EV_HARRIS_NEWEST - 1, |a, b| b.cmp(a));
                let mut patch = [0.0f32; PATCH * PATCH];
                for &(_, k) in &fired[..EV_HARRIS_NEWEST] {
                    patch[k] = 1.0;
                }
                harris.response_at_centre(&patch, scratch) > CORNER_THRESHOLD
            }
            State::LuvHarris { tos, width, height, harris, image, map, map_due_us } => {
                let (w, h) = (*width, *height);
                let (x0, x1) = (x.saturating_sub(TOS_RADIUS), (x + TOS_RADIUS + 1).min(w));
                for py in y.saturating_sub(TOS_RADIUS)..(y + TOS_RADIUS + 1).min(h) {
                    for v in &mut tos[py * w + x0..py * w + x1] {
                        *v = if *v > u8::MAX - TOS_KEEP { *v - 1 } else { 0 };
                    }
                }
                tos[y * w + x] = u8::MAX;
                if !test {
                    return false;
                }
                if t_us >= *map_due_us {
                    image.clear();
                    image.extend(tos.iter().map(|&v| v as f32 / u8::MAX as f32));
                    harris.response_map(image, w, h, map);
                    *map_due_us = t_us + LUV_HARRIS_MAP_PERIOD_US;
                }
                map[y * w + x] > LUV_HARRIS_THRESHOLD
            }
        }
    }
}

/// The corner events `detector` finds among the events of `window` in `events` (sorted
/// by time), its surfaces built from the [`HISTORY_US`] before the window on.
pub fn corner_events(
    detector: CornerDetector,
    events: &EventBatch,
    window: Window,
    sensor: SensorSize,
) -> Vec<CornerEvent> {
    let mut state = State::new(detector, sensor);
    let range = events.window(window.t0_us - HISTORY_US, window.t1_us);
    let (w, h) = (sensor.width as usize, sensor.height as usize);
    let mut corners = Vec::new();
    for i in range {
        let (x, y, t_us) = (events.x[i] as usize, events.y[i] as usize, events.t_us[i]);
        if x >= w || y >= h {
            continue;
        }
        let test = t_us >= window.t0_us;
        if state.event(x, y, t_us, usize::from(events.p[i] > 0), test) && test {
            corners.push(CornerEvent { x: x as u16, y: y as u16, t_us });
        }
    }
    corners
}

/// Keypoints from a window's corner events: each corner event votes for its pixel with a
/// weight rising linearly over the window (the frame's geometry is that of its end, and
/// a fast corner's early events lie behind it), and the strongest pixels at least
/// `nms_radius_px` apart (in both axes) are kept, at most `max_keypoints`, strongest first.
pub fn keypoints(
    corners: &[CornerEvent],
    window: Window,
    sensor: SensorSize,
    nms_radius_px: usize,
    max_keypoints: usize,
) -> Vec<Keypoint> {
    let (w, h) = (sensor.width as usize, sensor.height as usize);
    let mut votes = vec![0.0f32; w * h];
    let len_us = window.len_us().max(1) as f32;
    for c in corners {
        votes[c.y as usize * w + c.x as usize] += (c.t_us - window.t0_us + 1) as f32 / len_us;
    }
    let mut candidates: Vec<usize> = (0..w * h).filter(|&i| votes[i] > 0.0).collect();
    // Strongest first; equal votes in pixel order, so that the result is deterministic.
    candidates.sort_by(|&a, &b| votes[b].total_cmp(&votes[a]).then(a.cmp(&b)));
    let mut suppressed = vec![false; w * h];
    let mut kept = Vec::new();
    for i in candidates {
        if kept.len() == max_keypoints {
            break;
        }
        if suppressed[i] {
            continue;
        }
        let (x, y) = (i % w, i / w);
        kept.push(Keypoint { x: x as f32, y: y as f32, score: votes[i] });
        for sy in y.saturating_sub(nms_radius_px)..(y + nms_radius_px + 1).min(h) {
            suppressed[sy * w + x.saturating_sub(nms_radius_px)..sy * w + (x + nms_radius_px + 1).min(w)].fill(true);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    const SENSOR: SensorSize = SensorSize { width: 128, height: 128 };
    /// Side of the moving square, pixels.
    const SIDE: f64 = 30.0;

    /// Top-left corner of the square at `t_us`: it moves right and down.
    fn square_at(t_us: i64) -> (f64, f64) {
        let t_ms = t_us as f64 / 1e3;
        (20.0 + 0.8 * t_ms, 24.0 + 0.5 * t_ms)
    }

    /// The events of a bright square on a dark background sweeping across the sensor for
    /// 80 ms: a pixel fires ON when the square's leading edges reach it and OFF when its
    /// trailing edges leave it.
    fn moving_square() -> EventBatch {
        let mut events = EventBatch::with_capacity(100_000);
        let inside = |x: usize, y: usize, t_us: i64| {
            let (left, top) = square_at(t_us);
            let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
            cx >= left && cx < left + SIDE && cy >= top && cy < top + SIDE
        };
        let step_us = 50;
        for t_us in (step_us..80_000).step_by(step_us as usize) {
            for y in 0..SENSOR.height as usize {
                for x in 0..SENSOR.width as usize {
                    let (before, now) = (inside(x, y, t_us - step_us), inside(x, y, t_us));
                    if before != now {
                        events.push_raw(t_us, x as u16, y as u16, now);
                    }
                }
            }
        }
        events
    }

    /// Distance from `(x, y)` to the nearest corner of the square at `t_us`.
    fn to_nearest_corner(x: f64, y: f64, t_us: i64) -> f64 {
        let (left, top) = square_at(t_us);
        [(left, top), (left + SIDE, top), (left, top + SIDE), (left + SIDE, top + SIDE)]
            .iter()
            .map(|(cx, cy)| (x + 0.5 - cx).hypot(y + 0.5 - cy))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn every_detector_finds_the_corners_of_a_moving_square_and_not_its_edges() {
        let events = moving_square();
        let window = Window { t0_us: 60_000, t1_us: 70_000 };
        let in_window = events.window(window.t0_us, window.t1_us).len();
        for detector in
            [CornerDetector::EvHarris, CornerDetector::EvFast, CornerDetector::ArcStar, CornerDetector::LuvHarris]
        {
            let corners = corner_events(detector, &events, window, SENSOR);
            let near = corners.iter().filter(|c| to_nearest_corner(c.x as f64, c.y as f64, c.t_us) < 4.0).count();
            assert!(corners.len() >= 20, "{detector:?}: {} corner events of {in_window}", corners.len());
            assert!(corners.len() * 4 < in_window, "{detector:?}: {} of {in_window} events", corners.len());
            assert!(near * 10 >= corners.len() * 8, "{detector:?}: {near} of {} near a corner", corners.len());
            let keypoints = keypoints(&corners, window, SENSOR, 4, 10);
            let found = keypoints.iter().filter(|k| to_nearest_corner(k.x as f64, k.y as f64, window.t1_us) < 4.0);
            assert!(found.count() >= 2, "{detector:?}: keypoints {keypoints:?}");
        }
    }

    #[test]
    fn keypoints_are_the_strongest_pixels_apart_and_favour_recent_votes() {
        let window = Window { t0_us: 0, t1_us: 1000 };
        let at = |x: u16, y: u16, t_us: i64| CornerEvent { x, y, t_us };
        // Two votes early at (10, 10); one late at (12, 10), within the NMS radius; one
        // late at (30, 30).
        let corners = [at(10, 10, 0), at(10, 10, 100), at(12, 10, 999), at(30, 30, 900)];
        let kept = keypoints(&corners, window, SENSOR, 4, 10);
        let places: Vec<(f32, f32)> = kept.iter().map(|k| (k.x, k.y)).collect();
        assert_eq!(places, [(12.0, 10.0), (30.0, 30.0)], "{kept:?}");
        assert_eq!(keypoints(&corners, window, SENSOR, 4, 1).len(), 1);
    }
}
