//! Publishing results over zenoh: on the process's one session (peer mode by default,
//! or client of a router; shared with a zenoh source), one publisher per key under `eventpoint/<camera>/`: `features`
//! ([`super::features_message`]), `homography` ([`super::homography_message`]) and
//! `stats` (the daemon's counters), each a JSON message with a `version`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;
use zenoh::Wait;

use super::{features_message, homography_message};
use crate::pipeline::FrameResult;

/// First wait of a client before it tries its router again.
const FIRST_ROUTER_RETRY: Duration = Duration::from_millis(500);
/// Longest wait of a client between tries of its router.
const MAX_ROUTER_RETRY: Duration = Duration::from_secs(8);

/// How to join zenoh (`[zenoh]` in the daemon's configuration).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohSection {
    /// Publish at all.
    pub enabled: bool,
    /// `"peer"`, `"client"` (through a router) or `"router"`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (peers or a router).
    pub connect: Vec<String>,
    /// Find peers by multicast scouting (off: only `connect`/`listen`).
    pub multicast_scouting: bool,
}

impl Default for ZenohSection {
    fn default() -> Self {
        Self { enabled: false, mode: "peer".into(), listen: vec![], connect: vec![], multicast_scouting: true }
    }
}

impl ZenohSection {
    /// Opens the session these settings describe. A client whose router is not up yet
    /// tries again, after 0.5 s and then twice as long each time up to 8 s, logging each
    /// failure, until it connects — or until `stop` is set (`Ok(None)`).
    pub fn open(&self, stop: &AtomicBool) -> Result<Option<zenoh::Session>, String> {
        let config = self.zenoh_config()?;
        let mut wait = FIRST_ROUTER_RETRY;
        for attempt in 1u32.. {
            match zenoh::open(config.clone()).wait() {
                Ok(session) => {
                    if attempt > 1 {
                        tracing::info!(attempt, endpoints = ?self.connect, "connected to the zenoh router");
                    }
                    return Ok(Some(session));
                }
                Err(e) if self.mode == "client" => {
                    tracing::warn!(error = %e, endpoints = ?self.connect, attempt, retry_in_s = wait.as_secs_f64(), "no zenoh router reachable; trying again");
                    let until = Instant::now() + wait;
                    while Instant::now() < until {
                        if stop.load(Ordering::SeqCst) {
                            return Ok(None);
                        }
                        std::thread::sleep(Duration::from_millis(50));
                    }
                    wait = (wait * 2).min(MAX_ROUTER_RETRY);
                }
                Err(e) => return Err(format!("zenoh: {e}")),
            }
        }
        unreachable!("attempts count up without end")
    }

    /// The zenoh configuration these settings give.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, String> {
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value).map_err(|e| format!("zenoh.{key}: {e}"))
        };
        if !["peer", "client", "router"].contains(&self.mode.as_str()) {
            return Err(format!("zenoh.mode = {:?} must be \"peer\", \"client\" or \"router\"", self.mode));
        }
        set(&mut c, "mode", format!("{:?}", self.mode))?;
        set(&mut c, "listen/endpoints", serde_json::to_string(&self.listen).expect("strings"))?;
        set(&mut c, "connect/endpoints", serde_json::to_string(&self.connect).expect("strings"))?;
        set(&mut c, "scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        // A peer or router that went away is tried again every second at most (zenoh's
        // default backs off to 4 s), so a restarted subscriber or router is found quickly.
        set(
            &mut c,
            "connect/retry",
            r#"{"period_init_ms": 500, "period_max_ms": 1000, "period_increase_factor": 2}"#.into(),
        )?;
        Ok(c)
    }
}

/// Publishes each frame's results and the periodic stats.
pub struct ZenohPublisher {
    camera: String,
    features: zenoh::pubsub::Publisher<'static>,
    homography: zenoh::pubsub::Publisher<'static>,
    stats: zenoh::pubsub::Publisher<'static>,
    _session: zenoh::Session,
}

impl ZenohPublisher {
    /// Declares the publishers of `camera` on `session` (the process's one session,
    /// shared with a zenoh source).
    pub fn on(session: &zenoh::Session, camera: &str) -> Result<Self, String> {
        let declare = |topic: &str| {
            session
                .declare_publisher(format!("eventpoint/{camera}/{topic}"))
                .wait()
                .map_err(|e| format!("zenoh publisher {topic}: {e}"))
        };
        Ok(Self {
            camera: camera.into(),
            features: declare("features")?,
            homography: declare("homography")?,
            stats: declare("stats")?,
            _session: session.clone(),
        })
    }

    /// Publishes one frame's features and homographies.
    pub fn frame(&self, result: &FrameResult) -> Result<(), String> {
        for (publisher, message) in [
            (&self.features, features_message(&self.camera, result)),
            (&self.homography, homography_message(&self.camera, result)),
        ] {
            publisher.put(serde_json::to_vec(&message).expect("JSON")).wait().map_err(|e| format!("zenoh put: {e}"))?;
        }
        Ok(())
    }

    /// Publishes the daemon's counters.
    pub fn stats(&self, stats: &impl Serialize) -> Result<(), String> {
        let message = serde_json::json!({"version": super::FEATURES_VERSION, "camera": self.camera, "stats": stats});
        self.stats.put(serde_json::to_vec(&message).expect("JSON")).wait().map_err(|e| format!("zenoh put: {e}"))
    }
}
