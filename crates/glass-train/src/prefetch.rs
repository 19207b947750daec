//! Samples built off the critical path: a worker thread builds the samples of a pass in their
//! order while the network steps, at most a few ahead (a bounded queue). Every sample depends
//! on its own seed only, so the samples, and the run, are the same as when they are built in the
//! loop.

use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::Scope;

/// Where the samples of a pass come from.
pub enum Samples<'scope, T> {
    /// Built by the consumer, one by one, when it asks.
    Inline(Box<dyn FnMut(usize) -> T + 'scope>),
    /// Built by a worker thread of the scope, in order, into a queue.
    Worker(Receiver<T>),
}

impl<'scope, T: Send + 'scope> Samples<'scope, T> {
    /// The samples `build(0)`, `build(1)`, ..., `build(count - 1)`: with `ahead` = 0 built
    /// inline, else by a worker of `scope` that keeps at most `ahead` finished ones queued
    /// (plus the one it is building). The worker stops when the receiver is dropped.
    pub fn new<'env, F>(
        scope: &'scope Scope<'scope, 'env>,
        count: usize,
        ahead: usize,
        build: F,
    ) -> Self
    where
        F: FnMut(usize) -> T + Send + 'scope,
    {
        if ahead == 0 {
            return Samples::Inline(Box::new(build));
        }
        let (send, receive) = sync_channel(ahead - 1);
        let mut build = build;
        scope.spawn(move || {
            for i in 0..count {
                if send.send(build(i)).is_err() {
                    break;
                }
            }
        });
        Samples::Worker(receive)
    }

    /// Sample `i` (the samples are asked for in order, each once).
    pub fn get(&mut self, i: usize) -> T {
        match self {
            Samples::Inline(build) => build(i),
            Samples::Worker(queue) => queue
                .recv()
                .expect("the sample worker builds every sample it was asked for"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worker_and_inline_give_the_same_samples_in_order() {
        for ahead in [0, 1, 3] {
            let got: Vec<u64> = std::thread::scope(|s| {
                let mut samples = Samples::new(s, 10, ahead, |i| (i as u64) * 7 + 1);
                (0..10).map(|i| samples.get(i)).collect()
            });
            assert_eq!(
                got,
                (0..10).map(|i| i * 7 + 1).collect::<Vec<u64>>(),
                "ahead {ahead}"
            );
        }
    }

    #[test]
    fn a_consumer_that_stops_early_ends_the_worker() {
        std::thread::scope(|s| {
            let mut samples = Samples::new(s, 1_000_000, 2, |i| i);
            assert_eq!(samples.get(0), 0);
            drop(samples);
        });
    }
}
