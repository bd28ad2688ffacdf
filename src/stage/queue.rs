//! The bounded queue between the slicer and the inference workers ([`frame_queue`]), by
//! `[inference] overload`: with `drop-oldest`, when inference falls behind the oldest
//! waiting frame is dropped (and counted, [`drop_oldest`]) so that the newest is
//! processed and memory stays bounded; with `block` the slicer (and so the source) waits.
//! Built on crossbeam-channel; several workers may share it.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};

use super::chain::Frame;

/// The sending side; dropping it ends the stream once the queue is drained.
pub struct Producer<T> {
    tx: Sender<T>,
    /// Used only to evict the oldest item when full.
    evict: Receiver<T>,
    dropped: Arc<AtomicU64>,
}

/// The receiving side; clone it for more workers.
pub struct Consumer<T> {
    rx: Receiver<T>,
    dropped: Arc<AtomicU64>,
}

impl<T> Clone for Consumer<T> {
    fn clone(&self) -> Self {
        Self { rx: self.rx.clone(), dropped: self.dropped.clone() }
    }
}

/// A queue of at most `capacity` items (at least 1) that drops the oldest when full.
pub fn drop_oldest<T>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    (Producer { tx, evict: rx.clone(), dropped: dropped.clone() }, Consumer { rx, dropped })
}

impl<T> Producer<T> {
    /// Enqueues `item`, dropping the oldest waiting item if the queue is full. Returns
    /// `false` when every consumer has gone (the item is dropped and counted).
    pub fn push(&self, item: T) -> bool {
        self.push_with(item, drop)
    }

    /// [`push`](Self::push), handing each dropped item to `dropped` (to account for
    /// what it carried).
    pub fn push_with(&self, mut item: T, mut dropped: impl FnMut(T)) -> bool {
        loop {
            match self.tx.try_send(item) {
                Ok(()) => return true,
                Err(TrySendError::Full(back)) => {
                    item = back;
                    if let Ok(oldest) = self.evict.try_recv() {
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                        dropped(oldest);
                    }
                }
                Err(TrySendError::Disconnected(_)) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    return false;
                }
            }
        }
    }

    /// Items dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Items waiting.
    pub fn len(&self) -> usize {
        self.tx.len()
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.tx.is_empty()
    }
}

impl<T> Consumer<T> {
    /// The next item, waiting for it; `None` once the producer is gone and the queue empty.
    pub fn recv(&self) -> Option<T> {
        self.rx.recv().ok()
    }

    /// The next item, waiting at most `timeout`; `Err(true)` once the stream has ended,
    /// `Err(false)` on timeout.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<T, bool> {
        self.rx.recv_timeout(timeout).map_err(|e| matches!(e, RecvTimeoutError::Disconnected))
    }

    /// Items dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Items waiting.
    pub fn len(&self) -> usize {
        self.rx.len()
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }
}

/// What to do when frames arrive faster than inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Overload {
    /// Drop the oldest waiting frame (counted): the live default.
    DropOldest,
    /// Make the source wait: every frame is processed (deterministic replays).
    Block,
}

/// The slicer's end of the frame queue.
pub struct FrameSender {
    queue: FrameQueueKind<Producer<Frame>, crossbeam_channel::Sender<Frame>>,
    dropped: DroppedFrames,
}

/// A worker's end of the frame queue; clone it for more workers.
#[derive(Clone)]
pub struct FrameReceiver {
    queue: FrameQueueKind<Consumer<Frame>, Receiver<Frame>>,
}

#[derive(Clone)]
enum FrameQueueKind<D, B> {
    DropOldest(D),
    Block(B),
}

/// The frames the queue dropped, so that whoever puts results back in frame order does
/// not wait for them.
#[derive(Clone, Default)]
pub struct DroppedFrames {
    seqs: Arc<Mutex<BTreeSet<u64>>>,
    count: Arc<AtomicU64>,
    steps: Arc<AtomicU64>,
}

impl DroppedFrames {
    fn add(&self, frame: &Frame) {
        self.seqs.lock().expect("dropped frames lock").insert(frame.seq);
        let counter = if frame.published_seq.is_some() { &self.count } else { &self.steps };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Whether frame `seq` was dropped (forgetting it: each is asked about once).
    pub fn take(&self, seq: u64) -> bool {
        self.seqs.lock().expect("dropped frames lock").remove(&seq)
    }

    /// Published frames dropped so far.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Steps between published frames dropped so far (the tracker follows the motion
    /// over a longer step instead).
    pub fn steps(&self) -> u64 {
        self.steps.load(Ordering::Relaxed)
    }
}

/// A frame queue of `capacity` frames with the `overload` policy, and the record of what
/// it dropped.
pub fn frame_queue(capacity: usize, overload: Overload) -> (FrameSender, FrameReceiver, DroppedFrames) {
    let dropped = DroppedFrames::default();
    let (tx, rx) = match overload {
        Overload::DropOldest => {
            let (p, c) = drop_oldest(capacity);
            (FrameQueueKind::DropOldest(p), FrameQueueKind::DropOldest(c))
        }
        Overload::Block => {
            let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
            (FrameQueueKind::Block(tx), FrameQueueKind::Block(rx))
        }
    };
    (FrameSender { queue: tx, dropped: dropped.clone() }, FrameReceiver { queue: rx }, dropped)
}

impl FrameSender {
    /// Queues `frame` (dropping the oldest, or waiting, as the policy says); `false` once
    /// every worker has gone.
    pub fn send(&self, frame: Frame) -> bool {
        match &self.queue {
            FrameQueueKind::DropOldest(p) => p.push_with(frame, |f| self.dropped.add(&f)),
            FrameQueueKind::Block(tx) => tx.send(frame).is_ok(),
        }
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        match &self.queue {
            FrameQueueKind::DropOldest(p) => p.len(),
            FrameQueueKind::Block(tx) => tx.len(),
        }
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl FrameReceiver {
    /// The next frame, waiting for it; `None` once the slicer has gone and the queue is empty.
    pub fn recv(&self) -> Option<Frame> {
        match &self.queue {
            FrameQueueKind::DropOldest(c) => c.recv(),
            FrameQueueKind::Block(rx) => rx.recv().ok(),
        }
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        match &self.queue {
            FrameQueueKind::DropOldest(c) => c.len(),
            FrameQueueKind::Block(rx) => rx.len(),
        }
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_the_oldest_and_counts_it() {
        let (p, c) = drop_oldest(3);
        for i in 0..10 {
            assert!(p.push(i));
        }
        assert_eq!(p.dropped(), 7);
        drop(p);
        let got: Vec<i32> = std::iter::from_fn(|| c.recv()).collect();
        assert_eq!(got, vec![7, 8, 9], "the newest survive");
        assert_eq!(c.recv_timeout(Duration::from_millis(1)), Err(true));
    }

    #[test]
    fn a_slow_consumer_sees_bounded_memory_and_every_item_is_seen_or_counted() {
        let (p, c) = drop_oldest::<Vec<u8>>(2);
        let worker = std::thread::spawn(move || {
            let mut seen = 0u64;
            while let Some(frame) = c.recv() {
                assert_eq!(frame.len(), 1 << 16);
                std::thread::sleep(Duration::from_micros(200));
                seen += 1;
            }
            seen
        });
        let total = 2000u64;
        for _ in 0..total {
            p.push(vec![0u8; 1 << 16]);
        }
        let dropped = p.dropped();
        drop(p);
        let seen = worker.join().unwrap();
        assert!(dropped > 0, "the producer outran the consumer");
        assert_eq!(seen + dropped, total, "nothing is lost silently");
    }
}
