//! One stop signal that every component of the daemon obeys: sources stop reading,
//! stages drain what they hold, sinks close their files valid.
//!
//! Async tasks wait for it beside their work ([`Shutdown::triggered`] in a `select!`);
//! the CPU-bound threads look at it between frames ([`Shutdown::is_triggered`]). SIGINT
//! and SIGTERM trigger it ([`Shutdown::on_signals`]), and so does any component that
//! fails, so that one failure stops the whole topology rather than leave a gap.

use std::sync::Arc;

use tokio::sync::watch;

/// A cloneable handle on the daemon's one stop signal.
#[derive(Clone, Debug)]
pub struct Shutdown {
    state: Arc<watch::Sender<bool>>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Self::new()
    }
}

impl Shutdown {
    /// A signal not yet triggered.
    pub fn new() -> Self {
        Self { state: Arc::new(watch::Sender::new(false)) }
    }

    /// Tells every component to stop; idempotent.
    pub fn trigger(&self) {
        self.state.send_replace(true);
    }

    /// Whether a stop has been asked for.
    pub fn is_triggered(&self) -> bool {
        *self.state.borrow()
    }

    /// Completes once a stop is asked for (at once if it already was).
    pub async fn triggered(&self) {
        let mut seen = self.state.subscribe();
        // The sender lives as long as `self`, so waiting cannot fail.
        let _ = seen.wait_for(|stopped| *stopped).await;
    }

    /// Triggers on SIGINT or SIGTERM (what systemd and Ctrl-C send); a task on the
    /// current tokio runtime.
    pub fn on_signals(&self) -> std::io::Result<()> {
        use tokio::signal::unix::{SignalKind, signal};
        let (mut interrupt, mut terminate) = (signal(SignalKind::interrupt())?, signal(SignalKind::terminate())?);
        let shutdown = self.clone();
        tokio::spawn(async move {
            let name = tokio::select! {
                _ = interrupt.recv() => "SIGINT",
                _ = terminate.recv() => "SIGTERM",
                // Stopped for another reason: nothing left to wait for.
                _ = shutdown.triggered() => return,
            };
            tracing::info!(signal = name, "stopping");
            shutdown.trigger();
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_clone_sees_one_trigger_and_waiters_wake() {
        let shutdown = Shutdown::new();
        let seen_by = shutdown.clone();
        assert!(!seen_by.is_triggered());
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        runtime.block_on(async {
            let waiter = tokio::spawn({
                let s = seen_by.clone();
                async move { s.triggered().await }
            });
            tokio::task::yield_now().await;
            assert!(!waiter.is_finished(), "nothing triggered yet");
            shutdown.trigger();
            tokio::time::timeout(std::time::Duration::from_secs(1), waiter).await.unwrap().unwrap();
            // A late waiter returns at once.
            seen_by.triggered().await;
        });
        assert!(seen_by.is_triggered());
    }
}
