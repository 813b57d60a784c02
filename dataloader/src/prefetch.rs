//! A bounded background prefetch queue: one producer thread runs ahead of the consumer by at most
//! `capacity` items. Items arrive in production order, so prefetching never changes what a
//! deterministic producer yields. Dropping the [`Prefetcher`] stops the producer.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

/// Background producer with a bounded queue.
pub struct Prefetcher<T: Send + 'static> {
    rx: Option<Receiver<T>>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl<T: Send + 'static> Prefetcher<T> {
    /// Starts a thread that calls `produce` until it returns `None` (or the prefetcher is dropped),
    /// keeping at most `capacity` (≥ 1) finished items queued.
    pub fn spawn<F>(capacity: usize, mut produce: F) -> Self
    where
        F: FnMut() -> Option<T> + Send + 'static,
    {
        let (tx, rx): (SyncSender<T>, Receiver<T>) = sync_channel(capacity.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = stop.clone();
        let handle = std::thread::Builder::new()
            .name("momad-prefetch".into())
            .spawn(move || {
                while !stop2.load(Ordering::Relaxed) {
                    let Some(mut item) = produce() else { return };
                    // Poll instead of blocking forever so a dropped consumer stops the thread.
                    loop {
                        match tx.try_send(item) {
                            Ok(()) => break,
                            Err(TrySendError::Full(back)) => {
                                if stop2.load(Ordering::Relaxed) {
                                    return;
                                }
                                item = back;
                                std::thread::sleep(Duration::from_micros(200));
                            }
                            Err(TrySendError::Disconnected(_)) => return,
                        }
                    }
                }
            })
            .ok();
        Self {
            rx: Some(rx),
            stop,
            handle,
        }
    }

    /// The next item, blocking until it is ready; `None` when the producer is done.
    pub fn next(&mut self) -> Option<T> {
        self.rx.as_ref()?.recv().ok()
    }
}

impl<T: Send + 'static> Drop for Prefetcher<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicUsize;

    use super::*;

    #[test]
    fn yields_in_order_then_ends() {
        let mut i = 0;
        let mut p = Prefetcher::spawn(3, move || {
            i += 1;
            (i <= 10).then_some(i)
        });
        let got: Vec<i32> = std::iter::from_fn(|| p.next()).collect();
        assert_eq!(got, (1..=10).collect::<Vec<_>>());
    }

    #[test]
    fn runs_ahead_by_at_most_capacity() {
        let produced = Arc::new(AtomicUsize::new(0));
        let c = produced.clone();
        let mut p = Prefetcher::spawn(2, move || Some(c.fetch_add(1, Ordering::SeqCst)));
        assert_eq!(p.next(), Some(0));
        std::thread::sleep(Duration::from_millis(50));
        // One item consumed, `capacity` queued, one held by the producer waiting to send.
        assert!(
            produced.load(Ordering::SeqCst) <= 1 + 2 + 1,
            "{}",
            produced.load(Ordering::SeqCst)
        );
        drop(p);
    }
}
