//! Whether the daemon keeps up, judged at each heartbeat from what changed since the one
//! before: `ok`, `degraded` (it sheds work or lags, but every frame still comes) or
//! `overloaded` (frames or events are lost, or it has fallen far behind the sensor), with
//! the reasons in words. A log line marks each change of state, so a service's journal
//! shows when trouble began and when it ended; the state goes out in `stats` and on its
//! own `health` topic.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::stats::DaemonStats;

/// Frames published this much later than a period behind the sensor, or more, degrade.
const DEGRADED_LAG_PERIODS: f64 = 3.0;

/// A lag past this overloads: the daemon is no longer in real time.
const OVERLOADED_LAG_MS: f64 = 1000.0;

/// How the daemon keeps up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum HealthState {
    /// Every frame on time, nothing shed.
    #[default]
    Ok,
    /// Work shed or frames late, none lost.
    Degraded,
    /// Frames or events lost, or far behind the sensor.
    Overloaded,
}

/// The state and why.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Health {
    /// The state over the last heartbeat period.
    pub state: HealthState,
    /// What made it so, in words (empty when ok).
    pub reasons: Vec<String>,
}

/// Judges each heartbeat against the one before.
#[derive(Debug)]
pub struct HealthMonitor {
    period_ms: f64,
    before: DaemonStats,
    state: HealthState,
}

impl HealthMonitor {
    /// A monitor for frames every `period_ms`.
    pub fn new(period_ms: f64) -> Self {
        Self { period_ms, before: DaemonStats::default(), state: HealthState::Ok }
    }

    /// The health over the period that ends with `now`, whose frames lagged at most
    /// `lag_ms` behind the sensor (their p99; `None` without real time or frames); logs
    /// a change of state.
    pub fn assess(&mut self, now: &DaemonStats, lag_ms: Option<f64>) -> Health {
        let b = &self.before;
        let mut overloaded = Vec::new();
        let mut degraded = Vec::new();
        // Counters whose growth over the period marks trouble: (the count now, before,
        // whether it means a loss, what it counts).
        let counters: [(u64, u64, bool, &str); 9] = [
            (now.dropped_overload, b.dropped_overload, true, "frames dropped at the inference queue"),
            (now.filter.thinned, b.filter.thinned, false, "events thinned to the rate budget (a burst)"),
            (
                now.skipped_to_keep_up,
                b.skipped_to_keep_up,
                false,
                "events skipped undecoded to keep up with the sensor (a burst)",
            ),
            (
                now.unread_to_keep_up,
                b.unread_to_keep_up,
                false,
                "events (estimated) jumped over unread to keep up with the sensor (a burst)",
            ),
            // Not `overwritten`: the ring overwrites its oldest events all the time once full.
            (
                now.ring.late_queries,
                b.ring.late_queries,
                true,
                "windows whose events the ring had overwritten before they were sliced",
            ),
            (now.dropped_steps, b.dropped_steps, false, "steps between frames dropped"),
            (
                now.tracker.keyframe_pairs_deferred,
                b.tracker.keyframe_pairs_deferred,
                false,
                "keyframe pairs deferred (the tracker was behind)",
            ),
            (
                now.tracker.refinements_skipped,
                b.tracker.refinements_skipped,
                false,
                "pairs left unrefined (the tracker was far behind)",
            ),
            (now.unpublished, b.unpublished, false, "frames not published (the network sink was full)"),
        ];
        for (now, before, loss, what) in counters {
            let grown = now.saturating_sub(before);
            if grown > 0 {
                let reason = format!("{grown} {what} since the last heartbeat");
                if loss { overloaded.push(reason) } else { degraded.push(reason) }
            }
        }
        match lag_ms {
            Some(lag) if lag > OVERLOADED_LAG_MS => {
                overloaded.push(format!("frames {lag:.0} ms behind the sensor (p99; over {OVERLOADED_LAG_MS:.0} ms)"))
            }
            Some(lag) if lag > DEGRADED_LAG_PERIODS * self.period_ms => degraded.push(format!(
                "frames {lag:.0} ms behind the sensor (p99; over {:.0} ms, {DEGRADED_LAG_PERIODS} frame periods)",
                DEGRADED_LAG_PERIODS * self.period_ms
            )),
            _ => {}
        }
        let state = match (overloaded.is_empty(), degraded.is_empty()) {
            (false, _) => HealthState::Overloaded,
            (true, false) => HealthState::Degraded,
            (true, true) => HealthState::Ok,
        };
        let reasons: Vec<String> = overloaded.into_iter().chain(degraded).collect();
        if state != self.state {
            match state {
                HealthState::Ok => tracing::info!(was = ?self.state, "health: ok again"),
                _ => tracing::warn!(health = ?state, reasons = %reasons.join("; "), "health changed"),
            }
            self.state = state;
        }
        self.before = now.clone();
        Health { state, reasons }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn losses_overload_shedding_degrades_and_a_quiet_period_is_ok_again() {
        let mut monitor = HealthMonitor::new(50.0);
        let mut s = DaemonStats::default();
        assert_eq!(monitor.assess(&s, Some(40.0)).state, HealthState::Ok);
        s.tracker.keyframe_pairs_deferred = 3;
        let h = monitor.assess(&s, Some(40.0));
        assert_eq!(h.state, HealthState::Degraded);
        assert!(h.reasons[0].starts_with("3 keyframe pairs deferred"), "{:?}", h.reasons);
        s.dropped_overload = 2;
        let h = monitor.assess(&s, Some(400.0));
        assert_eq!(h.state, HealthState::Overloaded);
        assert_eq!(h.reasons.len(), 2, "the drops and the lag: {:?}", h.reasons);
        // Nothing new since: ok, whatever the totals.
        assert_eq!(monitor.assess(&s, Some(45.0)), Health::default());
        assert_eq!(monitor.assess(&s, Some(1500.0)).state, HealthState::Overloaded, "far behind");
        assert_eq!(monitor.assess(&s, None).state, HealthState::Ok, "no real time: judged by counts only");
    }

    #[test]
    fn a_burst_thinned_to_the_budget_degrades_until_the_heartbeat_after_it() {
        let mut monitor = HealthMonitor::new(50.0);
        let mut s = DaemonStats::default();
        s.filter.thinned = 1_000_000;
        let h = monitor.assess(&s, Some(40.0));
        assert_eq!(h.state, HealthState::Degraded);
        assert!(h.reasons[0].contains("thinned to the rate budget"), "{:?}", h.reasons);
        // The old overwritten-events counter grows whenever the ring is full: not a loss.
        s.ring.overwritten = 5_000_000;
        assert_eq!(monitor.assess(&s, Some(40.0)).state, HealthState::Ok, "the burst is over");
        s.ring.late_queries = 1;
        assert_eq!(monitor.assess(&s, Some(40.0)).state, HealthState::Overloaded, "a window lost events");
    }
}
