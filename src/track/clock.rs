//! The library's monotonic clock: nanoseconds since the first use in this process. Frame
//! arrivals and publications are stamped on it, and `vrp_tracker_latest_at` takes display
//! times on it (`vrp_clock_now_ns`), so an engine asks for the pose at the moment its frame
//! will be shown. Thread-safe.

use std::sync::OnceLock;
use std::time::Instant;

fn epoch() -> Instant {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    *EPOCH.get_or_init(Instant::now)
}

/// Now, nanoseconds on the library's clock.
pub fn now_ns() -> u64 {
    ns_of(Instant::now())
}

/// `t` on the library's clock (0 for instants before its epoch).
pub fn ns_of(t: Instant) -> u64 {
    u64::try_from(t.saturating_duration_since(epoch()).as_nanos()).unwrap_or(u64::MAX)
}
