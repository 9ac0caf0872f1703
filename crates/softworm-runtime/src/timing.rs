//! Loop period statistics over a window, without allocating in the loop.

/// The periods of the last `N` iterations, summarised once per window.
pub struct PeriodStats {
    window: Vec<f64>,
    filled: usize,
    /// Iterations since start.
    pub iterations: u64,
    /// Iterations that started more than half a period late, since start.
    pub overruns: u64,
    scratch: Vec<f64>,
}

impl PeriodStats {
    /// A window of `n` periods (allocated here, once).
    pub fn new(n: usize) -> PeriodStats {
        let n = n.max(2);
        PeriodStats {
            window: vec![0.0; n],
            filled: 0,
            iterations: 0,
            overruns: 0,
            scratch: vec![0.0; n],
        }
    }

    /// Adds one measured period (s); `late` says it started more than half a period late.
    /// Returns `Some((p50, p99, max))` when the window is full (and starts the next).
    pub fn push(&mut self, period_s: f64, late: bool) -> Option<(f64, f64, f64)> {
        self.iterations += 1;
        if late {
            self.overruns += 1;
        }
        self.window[self.filled] = period_s;
        self.filled += 1;
        if self.filled < self.window.len() {
            return None;
        }
        self.filled = 0;
        self.scratch.copy_from_slice(&self.window);
        self.scratch.sort_unstable_by(f64::total_cmp);
        let n = self.scratch.len();
        let at = |q: f64| self.scratch[((q * (n - 1) as f64).round() as usize).min(n - 1)];
        Some((at(0.5), at(0.99), self.scratch[n - 1]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_window() {
        let mut s = PeriodStats::new(100);
        let mut out = None;
        for i in 0..100 {
            out = s.push(1e-3 + i as f64 * 1e-6, i == 99);
        }
        let (p50, p99, max) = out.expect("window full");
        assert!((p50 - 1.050e-3).abs() < 1.1e-6, "{p50}");
        assert!((p99 - 1.098e-3).abs() < 1.1e-6, "{p99}");
        assert!((max - 1.099e-3).abs() < 1e-12);
        assert_eq!((s.iterations, s.overruns), (100, 1));
        assert!(s.push(1.0, false).is_none(), "a new window starts");
    }
}
