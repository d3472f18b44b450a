//! A bounded multi-producer, single-consumer channel that never blocks the
//! producer: when full, the oldest item is dropped and counted.
//!
//! Sensor paths must never wait on a slow stage (a LiDAR socket that is not
//! drained loses packets in the kernel instead, silently); dropping the
//! oldest keeps the freshest data flowing and makes the loss visible.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use tokio::sync::Notify;

struct Shared<T> {
    queue: Mutex<VecDeque<T>>,
    capacity: usize,
    notify: Notify,
    dropped: AtomicU64,
    senders: AtomicU64,
}

/// Sending half; cheap to clone.
pub struct Sender<T> {
    shared: Arc<Shared<T>>,
}

/// Receiving half.
pub struct Receiver<T> {
    shared: Arc<Shared<T>>,
}

/// A channel holding at most `capacity` items (at least 1).
pub fn channel<T>(capacity: usize) -> (Sender<T>, Receiver<T>) {
    let capacity = capacity.max(1);
    let shared = Arc::new(Shared {
        queue: Mutex::new(VecDeque::with_capacity(capacity)),
        capacity,
        notify: Notify::new(),
        dropped: AtomicU64::new(0),
        senders: AtomicU64::new(1),
    });
    (
        Sender {
            shared: shared.clone(),
        },
        Receiver { shared },
    )
}

impl<T> Sender<T> {
    /// Enqueues `item`; returns true when an older item had to be dropped.
    pub fn send(&self, item: T) -> bool {
        let dropped = {
            let mut q = self
                .shared
                .queue
                .lock()
                .unwrap_or_else(|poison| poison.into_inner());
            let dropped = if q.len() >= self.shared.capacity {
                q.pop_front();
                true
            } else {
                false
            };
            q.push_back(item);
            dropped
        };
        if dropped {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
        self.shared.notify.notify_one();
        dropped
    }

    /// Items dropped so far because the consumer was behind.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

impl<T> Clone for Sender<T> {
    fn clone(&self) -> Self {
        self.shared.senders.fetch_add(1, Ordering::Relaxed);
        Sender {
            shared: self.shared.clone(),
        }
    }
}

impl<T> Drop for Sender<T> {
    fn drop(&mut self) {
        if self.shared.senders.fetch_sub(1, Ordering::AcqRel) == 1 {
            self.shared.notify.notify_one();
        }
    }
}

impl<T> Receiver<T> {
    /// Waits for the next item; `None` once every sender is gone and the
    /// queue is empty.
    pub async fn recv(&mut self) -> Option<T> {
        let shared = self.shared.clone();
        loop {
            let notified = shared.notify.notified();
            if let Some(item) = self.try_recv() {
                return Some(item);
            }
            if self.shared.senders.load(Ordering::Acquire) == 0 {
                return self.try_recv();
            }
            notified.await;
        }
    }

    /// Takes the next item if there is one.
    pub fn try_recv(&mut self) -> Option<T> {
        self.shared
            .queue
            .lock()
            .unwrap_or_else(|poison| poison.into_inner())
            .pop_front()
    }

    /// Items dropped so far because this consumer was behind.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn full_channel_drops_oldest_and_counts() {
        let (tx, mut rx) = channel(3);
        for i in 0..5 {
            tx.send(i);
        }
        assert_eq!(tx.dropped(), 2);
        assert_eq!(rx.recv().await, Some(2));
        assert_eq!(rx.recv().await, Some(3));
        assert_eq!(rx.recv().await, Some(4));
        drop(tx);
        assert_eq!(rx.recv().await, None);
    }

    #[tokio::test]
    async fn receiver_wakes_on_send_from_another_task() {
        let (tx, mut rx) = channel(1);
        let h = tokio::spawn(async move { rx.recv().await });
        tokio::task::yield_now().await;
        tx.send(7u32);
        assert_eq!(h.await.unwrap(), Some(7));
    }
}
