//! Read-ahead: the files of a recording parsed on a few threads ahead of the stream, bounded and in order.
//! Frames are independent files, so parsing them one after another leaves all but one core idle while the
//! chain waits; here up to `depth` frames beyond the one the stream asks for are parsed in parallel, and
//! handed out strictly in position order.
//!
//! This module owns the worker threads and the reorder buffer; it knows nothing of formats (the job does
//! the reading) and nothing of the stream's meaning.

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

struct State<R> {
    /// Next job a worker takes.
    next_job: usize,
    /// Jobs below this were handed out; workers stay within `depth` of it.
    handed_out: usize,
    done: BTreeMap<usize, R>,
    stop: bool,
}

struct Shared<R> {
    state: Mutex<State<R>>,
    changed: Condvar,
}

/// Jobs `start..total` run on worker threads, at most `depth` ahead of the consumer, results in order.
pub struct ReadAhead<R> {
    shared: Arc<Shared<R>>,
    workers: Vec<JoinHandle<()>>,
    total: usize,
}

impl<R> std::fmt::Debug for ReadAhead<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReadAhead").field("workers", &self.workers.len()).field("total", &self.total).finish()
    }
}

impl<R: Send + 'static> ReadAhead<R> {
    /// Starts `threads` workers running `job(k)` for `k` in `start..total`, at most `depth` jobs ahead of
    /// the last one taken with [`ReadAhead::take`].
    pub fn new(
        start: usize,
        total: usize,
        threads: usize,
        depth: usize,
        job: impl Fn(usize) -> R + Send + Sync + 'static,
    ) -> Self {
        let shared = Arc::new(Shared {
            state: Mutex::new(State { next_job: start, handed_out: start, done: BTreeMap::new(), stop: false }),
            changed: Condvar::new(),
        });
        let job = Arc::new(job);
        let depth = depth.max(1);
        let workers = (0..threads.max(1))
            .map(|_| {
                let (shared, job) = (shared.clone(), job.clone());
                std::thread::spawn(move || {
                    loop {
                        let k = {
                            let mut s = shared.state.lock().expect("read-ahead lock");
                            while !s.stop && s.next_job < total && s.next_job >= s.handed_out + depth {
                                s = shared.changed.wait(s).expect("read-ahead lock");
                            }
                            if s.stop || s.next_job >= total {
                                return;
                            }
                            s.next_job += 1;
                            s.next_job - 1
                        };
                        let r = job(k);
                        let mut s = shared.state.lock().expect("read-ahead lock");
                        s.done.insert(k, r);
                        shared.changed.notify_all();
                    }
                })
            })
            .collect();
        Self { shared, workers, total }
    }

    /// The result of job `k`, waiting for it; `k` must be the next position in order (the first call
    /// takes `start`). `None` past the last job.
    pub fn take(&mut self, k: usize) -> Option<R> {
        if k >= self.total {
            return None;
        }
        let mut s = self.shared.state.lock().expect("read-ahead lock");
        loop {
            if let Some(r) = s.done.remove(&k) {
                s.handed_out = k + 1;
                self.shared.changed.notify_all();
                return Some(r);
            }
            s = self.shared.changed.wait(s).expect("read-ahead lock");
        }
    }
}

impl<R> Drop for ReadAhead<R> {
    fn drop(&mut self) {
        if let Ok(mut s) = self.shared.state.lock() {
            s.stop = true;
        }
        self.shared.changed.notify_all();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

/// Threads worth reading with on this machine (none on one core).
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).min(4)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_order_and_bounded() {
        let running = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let peak = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let (r, p) = (running.clone(), peak.clone());
        let mut ahead = ReadAhead::new(3, 40, 4, 5, move |k| {
            let now = r.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            p.fetch_max(now, std::sync::atomic::Ordering::SeqCst);
            // Later jobs finish first.
            std::thread::sleep(std::time::Duration::from_micros(((40 - k) * 50) as u64));
            r.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
            k * 10
        });
        for k in 3..40 {
            assert_eq!(ahead.take(k), Some(k * 10));
            let s = ahead.shared.state.lock().unwrap();
            assert!(s.done.len() <= 5 && s.next_job <= s.handed_out + 5, "bounded read-ahead");
        }
        assert_eq!(ahead.take(40), None);
        assert!(peak.load(std::sync::atomic::Ordering::SeqCst) <= 4);
    }

    #[test]
    fn dropping_early_stops_the_workers() {
        let mut ahead = ReadAhead::new(0, 1_000_000, 2, 4, |k| k);
        assert_eq!(ahead.take(0), Some(0));
        drop(ahead);
    }
}
