//! The loop's time: pacing a simulated source to its rate and the age of UDP initial poses.
//! A trait, so tests move time by hand instead of sleeping.

use std::cell::Cell;
use std::time::{Duration, Instant};

/// Monotonic time since the clock started, and waiting on it.
pub trait Clock {
    fn now(&self) -> Duration;
    fn sleep(&self, d: Duration);
}

/// The process's monotonic clock (`Instant`) and `thread::sleep`.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    start: Instant,
}

impl SystemClock {
    pub fn new() -> SystemClock {
        SystemClock {
            start: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> SystemClock {
        SystemClock::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }

    fn sleep(&self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// A clock that moves only when told to or slept on: tests of pacing and staleness.
#[derive(Debug, Default)]
pub struct ManualClock {
    now: Cell<Duration>,
}

impl ManualClock {
    pub fn advance(&self, d: Duration) {
        self.now.set(self.now.get() + d);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        self.now.get()
    }

    fn sleep(&self, d: Duration) {
        self.advance(d);
    }
}

/// Paces sets to one per `period`: waits until the next period boundary; a late set starts at
/// once and re-bases the schedule (no burst of catch-up sets), counted as an overrun when it
/// is more than a whole period late.
#[derive(Debug)]
pub struct Pacer {
    period: Duration,
    next_at: Duration,
    /// Sets that started later than their period allowed (the step is slower than the rate).
    pub overruns: u64,
}

impl Pacer {
    pub fn new(period: Duration, clock: &dyn Clock) -> Pacer {
        Pacer {
            period,
            next_at: clock.now(),
            overruns: 0,
        }
    }

    /// Waits for the next set's turn.
    pub fn wait(&mut self, clock: &dyn Clock) {
        let now = clock.now();
        if now < self.next_at {
            clock.sleep(self.next_at - now);
            self.next_at += self.period;
        } else {
            if now > self.next_at + self.period {
                self.overruns += 1;
            }
            self.next_at = now + self.period;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn sets_on_time_wait_for_their_boundary_and_late_ones_rebase() {
        let clock = ManualClock::default();
        let mut p = Pacer::new(100 * MS, &clock);
        p.wait(&clock); // the first set starts at once
        assert_eq!(clock.now(), Duration::ZERO);
        clock.advance(30 * MS); // a 30 ms step: the next set waits for 100 ms
        p.wait(&clock);
        assert_eq!(clock.now(), 100 * MS);
        clock.advance(150 * MS); // a 150 ms step: late, but not a whole period late
        p.wait(&clock);
        assert_eq!((clock.now(), p.overruns), (250 * MS, 0));
        clock.advance(350 * MS); // far behind: starts at once, counted, and re-based
        p.wait(&clock);
        assert_eq!((clock.now(), p.overruns), (600 * MS, 1));
        clock.advance(10 * MS);
        p.wait(&clock);
        assert_eq!(clock.now(), 700 * MS, "one period after the re-based start");
    }

    #[test]
    fn the_system_clock_moves_forward() {
        let c = SystemClock::new();
        let a = c.now();
        c.sleep(MS);
        assert!(c.now() >= a + MS);
    }
}
