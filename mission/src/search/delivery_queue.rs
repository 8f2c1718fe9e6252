//! Sightings held back until their delivery time: the rendered-image cameras' fixed latency in
//! simulated time (`--perception images`).

use contextslam_hal::Polled;
use std::collections::VecDeque;

/// Items in delivery order, each with the time (µs) from which it may be delivered.
#[derive(Clone, Debug)]
pub struct DeliveryQueue<T> {
    queue: VecDeque<(i64, T)>,
}

impl<T> Default for DeliveryQueue<T> {
    fn default() -> Self {
        DeliveryQueue {
            queue: VecDeque::new(),
        }
    }
}

impl<T> DeliveryQueue<T> {
    /// Holds `item` until `release_us`. Callers push in order of release.
    pub fn push(&mut self, release_us: i64, item: T) {
        self.queue.push_back((release_us, item));
    }

    /// The items released by `now_us`, into `out` from its start; those that do not fit are
    /// dropped and counted, as a device's full buffer drops them.
    pub fn poll(&mut self, now_us: i64, out: &mut [T]) -> Polled {
        let mut polled = Polled::default();
        let mut slots = out.iter_mut();
        while self.queue.front().is_some_and(|(t, _)| *t <= now_us) {
            let Some((_, item)) = self.queue.pop_front() else {
                break;
            };
            if let Some(slot) = slots.next() {
                *slot = item;
                polled.written += 1;
            } else {
                polled.dropped += 1;
            }
        }
        polled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_wait_for_their_time_and_overflow_is_counted() {
        let mut q = DeliveryQueue::default();
        for (t, v) in [(10, 1), (20, 2), (20, 3), (30, 4)] {
            q.push(t, v);
        }
        let mut out = [0; 1];
        assert_eq!(q.poll(5, &mut out).written, 0);
        let p = q.poll(20, &mut out);
        assert_eq!((p.written, p.dropped, out[0]), (1, 2, 1));
        let p = q.poll(40, &mut out);
        assert_eq!((p.written, p.dropped, out[0]), (1, 0, 4));
    }
}
