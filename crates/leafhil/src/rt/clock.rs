//! Injectable clocks in integer nanoseconds: the real monotonic clock with absolute-deadline
//! sleeps, and a mock that jumps to each deadline at once (copper-rs `RobotClock::mock()`), so
//! every loop-level test runs faster than real time and replays byte for byte.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Where the loop gets its time and waits for its deadlines: real ([`MonotonicClock`],
/// [`SpinClock`]) or mock ([`MockClock`]). Integer nanoseconds, so a replay is exact.
pub trait Clock: Send {
    /// Monotonic time \[ns\].
    fn now_ns(&self) -> u64;
    /// Sleeps until the absolute time `deadline_ns`; returns at once if it has passed.
    fn sleep_until(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC with `clock_nanosleep(TIMER_ABSTIME)`: no drift from relative sleeps.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

/// CLOCK_MONOTONIC with a hybrid wait: `clock_nanosleep` to `spin_ns` before the deadline,
/// then spinning on the clock to the deadline itself. The timer's wake-up latency (the
/// kernel's hrtimer expiry, the scheduler, leaving an idle state) is paid before the
/// deadline instead of after it, at the price of a core kept busy for `spin_ns` a cycle.
#[derive(Debug, Clone, Copy)]
pub struct SpinClock {
    /// Time before each deadline spent spinning rather than sleeping \[ns\].
    pub spin_ns: u64,
}

impl Clock for SpinClock {
    fn now_ns(&self) -> u64 {
        MonotonicClock.now_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        MonotonicClock.sleep_until(deadline_ns.saturating_sub(self.spin_ns));
        while MonotonicClock.now_ns() < deadline_ns {
            std::hint::spin_loop();
        }
    }
}

/// The loop's clock for a real-time run: plain sleeps, or the hybrid wait when `spin_us` is
/// above zero.
pub fn realtime(spin_us: u32) -> Box<dyn Clock> {
    if spin_us == 0 {
        Box::new(MonotonicClock)
    } else {
        Box::new(SpinClock {
            spin_ns: u64::from(spin_us) * 1000,
        })
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        crate::num::ns_of_timespec(ts.tv_sec, ts.tv_nsec)
    }

    fn sleep_until(&self, deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let r = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // EINTR (a signal): sleep on to the same absolute deadline.
            if r != libc::EINTR {
                break;
            }
        }
    }
}

/// A clock that only moves when told: `sleep_until` jumps to the deadline plus an optional
/// wake latency, `advance` adds time (a test's stand-in for execution time).
#[derive(Debug, Clone, Default)]
pub struct MockClock {
    t: Arc<AtomicU64>,
    wake_latency: Arc<AtomicU64>,
}

impl MockClock {
    /// A mock clock standing at `start_ns` \[ns\].
    pub fn new(start_ns: u64) -> Self {
        Self {
            t: Arc::new(AtomicU64::new(start_ns)),
            wake_latency: Arc::new(AtomicU64::new(0)),
        }
    }
    /// Moves the clock `ns` \[ns\] on (the test's hand, between cycles).
    pub fn advance(&self, ns: u64) {
        self.t.fetch_add(ns, Ordering::SeqCst);
    }
    /// Makes each `sleep_until` overshoot its deadline by `ns` \[ns\], as a loaded kernel's
    /// wake-up would.
    #[cfg(test)]
    pub(crate) fn set_wake_latency(&self, ns: u64) {
        self.wake_latency.store(ns, Ordering::SeqCst);
    }
}

impl Clock for MockClock {
    fn now_ns(&self) -> u64 {
        self.t.load(Ordering::SeqCst)
    }
    fn sleep_until(&self, deadline_ns: u64) {
        let now = self.t.load(Ordering::SeqCst);
        if deadline_ns > now {
            self.t.store(
                deadline_ns + self.wake_latency.load(Ordering::SeqCst),
                Ordering::SeqCst,
            );
        }
    }
}

/// The deadline after `prev` for a loop that finished its work at `now` \[ns\]: the first one
/// still ahead. A loop that stalled (a hypervisor pause, a slow disk) skips the cycles it
/// missed instead of running them in a burst — the one rule the emulator's loop and the rig
/// players share. A cycle that ends exactly on the next deadline has overrun it.
pub fn next_deadline(prev: u64, now: u64, period: u64) -> u64 {
    let next = prev + period;
    if now >= next {
        next + ((now - next) / period + 1) * period
    } else {
        next
    }
}

/// Now on the wall clock [ns since the Unix epoch]; only ever a timestamp in a log or a
/// round trip against a kernel receive timestamp, never an input to the loop.
pub fn wall_clock_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mock_jumps_to_deadlines_and_never_goes_back() {
        let c = MockClock::new(100);
        c.sleep_until(1_000);
        assert_eq!(c.now_ns(), 1_000);
        c.sleep_until(500);
        assert_eq!(c.now_ns(), 1_000);
        c.set_wake_latency(7);
        c.sleep_until(2_000);
        assert_eq!(c.now_ns(), 2_007);
    }

    #[test]
    fn monotonic_sleeps_to_an_absolute_deadline() {
        let c = MonotonicClock;
        let t0 = c.now_ns();
        c.sleep_until(t0 + 2_000_000);
        assert!(c.now_ns() >= t0 + 2_000_000);
    }

    #[test]
    fn the_hybrid_wait_never_returns_before_the_deadline() {
        // Only an ordering, not a duration: nothing here asserts how long anything took.
        let c = SpinClock { spin_ns: 200_000 };
        for _ in 0..20 {
            let d = c.now_ns() + 300_000;
            c.sleep_until(d);
            assert!(c.now_ns() >= d);
        }
        let past = c.now_ns();
        c.sleep_until(past.saturating_sub(1_000_000)); // returns at once
    }
}
