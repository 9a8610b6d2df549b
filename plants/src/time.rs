//! Simulation time as an integer count of nanoseconds.
//!
//! Lockstep runs must be bit-exact across processes, so time is never accumulated as a
//! float: the simulator computes `t_k = k · dt` in integer nanoseconds and converts to
//! seconds only where a model needs `f64` (see ARCHITECTURE.md §3.3).

use std::fmt;

/// A point in simulation time, in nanoseconds since the start of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SimTime(pub u64);

impl SimTime {
    /// The start of a run.
    pub const ZERO: SimTime = SimTime(0);

    /// Time from whole nanoseconds.
    pub const fn from_nanos(ns: u64) -> Self {
        SimTime(ns)
    }

    /// Time from seconds, rounded to the nearest nanosecond. Negative or non-finite input
    /// gives `None`.
    pub fn from_secs_f64(s: f64) -> Option<Self> {
        if !s.is_finite() || s < 0.0 || s > (u64::MAX as f64) / 1e9 {
            return None;
        }
        Some(SimTime((s * 1e9).round() as u64))
    }

    /// Nanoseconds since the start of the run.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// Seconds since the start of the run.
    pub fn as_secs_f64(self) -> f64 {
        // Split to keep full precision for long runs.
        (self.0 / 1_000_000_000) as f64 + (self.0 % 1_000_000_000) as f64 * 1e-9
    }

    /// Microseconds (MAVLink `time_usec` convention), truncated.
    pub const fn as_micros(self) -> u64 {
        self.0 / 1_000
    }

    /// `self + d`, saturating at the end of representable time.
    pub const fn saturating_add(self, d: SimTime) -> SimTime {
        SimTime(self.0.saturating_add(d.0))
    }
}

impl fmt::Display for SimTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.6} s", self.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_exact_multiples() {
        let dt = SimTime::from_secs_f64(0.001).unwrap();
        assert_eq!(dt.as_nanos(), 1_000_000);
        let t = SimTime(dt.0 * 20_000);
        assert_eq!(t.as_secs_f64(), 20.0);
        assert_eq!(SimTime::from_secs_f64(-1.0), None);
        assert_eq!(SimTime::from_secs_f64(f64::NAN), None);
        assert_eq!(SimTime(1_500_000_000).as_micros(), 1_500_000);
    }
}
