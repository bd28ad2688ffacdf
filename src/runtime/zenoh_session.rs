//! The process's one zenoh session and the `[zenoh]` section that says how to join:
//! shared by the zenoh source and the zenoh sink (two sessions would both listen on
//! `[zenoh] listen` and the second would fail).

use std::time::Duration;

use zenoh::qos::CongestionControl;

use crate::runtime::Shutdown;

/// First wait of a client before it tries its router again.
const FIRST_ROUTER_RETRY: Duration = Duration::from_millis(500);
/// Longest wait of a client between tries of its router.
const MAX_ROUTER_RETRY: Duration = Duration::from_secs(8);

/// What a publisher does when the network cannot take a sample now.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Congestion {
    /// Drop the sample (zenoh counts it): a slow subscriber never slows the tracker.
    #[default]
    Drop,
    /// Wait until it can be sent: every sample reaches every subscriber.
    Block,
}

impl From<Congestion> for CongestionControl {
    fn from(c: Congestion) -> Self {
        match c {
            Congestion::Drop => CongestionControl::Drop,
            Congestion::Block => CongestionControl::Block,
        }
    }
}

/// How to join zenoh and what to publish there (`[zenoh]` in the daemon's configuration).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohSection {
    /// Publish results at all (the zenoh sink).
    pub enabled: bool,
    /// `"peer"`, `"client"` (through a router) or `"router"`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (peers or a router).
    pub connect: Vec<String>,
    /// Find peers by multicast scouting (off: only `connect`/`listen`).
    pub multicast_scouting: bool,
    /// What the sink's publishers do under congestion.
    pub congestion_control: Congestion,
    /// Send each keypoint's descriptor in `features` (D floats a keypoint: 0.5 MB a
    /// frame at 1000 keypoints, so off unless a subscriber matches on its own).
    pub descriptors: bool,
}

impl Default for ZenohSection {
    fn default() -> Self {
        Self {
            enabled: false,
            mode: "peer".into(),
            listen: vec![],
            connect: vec![],
            multicast_scouting: true,
            congestion_control: Congestion::Drop,
            descriptors: false,
        }
    }
}

impl ZenohSection {
    /// Opens the session these settings describe. A client whose router is not up yet
    /// tries again, after 0.5 s and then twice as long each time up to 8 s, logging each
    /// failure, until it connects — or until `shutdown` (`Ok(None)`).
    pub async fn open(&self, shutdown: &Shutdown) -> Result<Option<zenoh::Session>, String> {
        let config = self.zenoh_config()?;
        let mut wait = FIRST_ROUTER_RETRY;
        for attempt in 1u32.. {
            let opened = tokio::select! {
                opened = zenoh::open(config.clone()) => opened,
                _ = shutdown.triggered() => return Ok(None),
            };
            match opened {
                Ok(session) => {
                    if attempt > 1 {
                        tracing::info!(attempt, endpoints = ?self.connect, "connected to the zenoh router");
                    }
                    return Ok(Some(session));
                }
                Err(e) if self.mode == "client" => {
                    tracing::warn!(error = %e, endpoints = ?self.connect, attempt, retry_in_s = wait.as_secs_f64(), "no zenoh router reachable; trying again");
                    tokio::select! {
                        _ = tokio::time::sleep(wait) => {}
                        _ = shutdown.triggered() => return Ok(None),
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
