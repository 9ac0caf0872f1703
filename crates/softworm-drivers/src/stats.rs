//! Driver statistics and the Ack latency histogram.

use crate::link::LinkStats;
use softworm_firmware_proto::StatusFlags;
use std::time::Duration;

/// Width of one histogram bucket (µs).
const BUCKET_US: u64 = 10;
/// Buckets: 0 .. 100 ms in 10 µs steps, then one overflow bucket.
const BUCKETS: usize = 10_000;

/// A fixed-resolution latency histogram: 10 µs buckets up to 100 ms, one overflow bucket.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    counts: Box<[u64]>,
    total: u64,
    max: Duration,
    sum: Duration,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            counts: vec![0; BUCKETS + 1].into_boxed_slice(),
            total: 0,
            max: Duration::ZERO,
            sum: Duration::ZERO,
        }
    }
}

impl LatencyHistogram {
    /// An empty histogram.
    pub fn new() -> LatencyHistogram {
        LatencyHistogram::default()
    }

    /// Records one latency.
    pub fn record(&mut self, d: Duration) {
        let us = u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
        let i = usize::try_from(us / BUCKET_US)
            .unwrap_or(BUCKETS)
            .min(BUCKETS);
        self.counts[i] += 1;
        self.total += 1;
        self.max = self.max.max(d);
        self.sum += d;
    }

    /// How many latencies were recorded.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// The `q`-quantile (0..=1): the upper edge of the bucket holding it (so at most 10 µs
    /// above the true value), the maximum for values beyond 100 ms; `None` when empty.
    pub fn quantile(&self, q: f64) -> Option<Duration> {
        if self.total == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                if i == BUCKETS {
                    return Some(self.max);
                }
                let edge = Duration::from_micros((i as u64 + 1) * BUCKET_US);
                return Some(edge.min(self.max));
            }
        }
        Some(self.max)
    }

    /// The summary: count, p50, p99, max, mean.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.total,
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            max: (self.total > 0).then_some(self.max),
            mean: (self.total > 0)
                .then(|| self.sum / u32::try_from(self.total).unwrap_or(u32::MAX)),
        }
    }
}

/// A latency distribution in a few numbers; the durations are `None` when nothing was
/// recorded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LatencySummary {
    /// Number of latencies recorded.
    pub count: u64,
    /// Median.
    pub p50: Option<Duration>,
    /// 99th percentile.
    pub p99: Option<Duration>,
    /// Largest.
    pub max: Option<Duration>,
    /// Mean.
    pub mean: Option<Duration>,
}

/// What a [`BoardDriver`](crate::BoardDriver) has done since it started, summed over every
/// connection.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DriverStats {
    /// Link counters (frames, bytes, CRC and framing errors of the decoders), summed over
    /// every link opened.
    pub link: LinkStats,
    /// New host messages sent (retransmissions not included).
    pub messages_sent: u64,
    /// Retransmissions after an Ack timeout.
    pub retries: u64,
    /// Acks matched to an outstanding message.
    pub acks: u64,
    /// Acks that matched nothing outstanding (e.g. the late Ack of a retransmitted message).
    pub stray_acks: u64,
    /// Acks with a status other than `ok`.
    pub rejections: u64,
    /// The last rejection, as text.
    pub last_rejection: Option<String>,
    /// Links declared down because a message stayed unacknowledged after every retry.
    pub ack_failures: u64,
    /// Heartbeats sent.
    pub heartbeats_sent: u64,
    /// Heartbeats whose Ack had not come when the next one was due.
    pub heartbeats_missed: u64,
    /// Time from a message's first transmission to its Ack.
    pub ack_latency: LatencySummary,
    /// Samples received and published.
    pub samples_received: u64,
    /// Samples missing from the board's sample counter (gaps in seq).
    pub samples_lost: u64,
    /// Links opened that completed the handshake.
    pub connects: u64,
    /// Connections lost (port error, silence, missing Acks, board reset).
    pub disconnects: u64,
    /// Connections made after an earlier one was lost.
    pub reconnects: u64,
    /// Reconnections that found the board still configured and resumed it without
    /// `Configure` (so its channels kept their pressure).
    pub resumes: u64,
    /// Times the board reported a tripped watchdog while connected (cleared with
    /// `ClearFaults`; the set-points stay vented).
    pub watchdog_trips: u64,
    /// Times the driver vented the board because its rig was no longer polled (the
    /// controller stalled or died).
    pub liveness_vents: u64,
    /// The board's status flags in its last `Status`.
    pub board_status: Option<StatusFlags>,
    /// The board's firmware version `(major, minor, patch)` and channel count from `Version`.
    pub board_version: Option<(u8, u8, u8, u8)>,
    /// The board's protocol version `(major, minor)` from `Version`.
    pub board_protocol: Option<(u8, u8)>,
    /// Whether the current (or last) connection uses the checked CAN form (1.1).
    pub can_check: bool,
    /// `Reset`s sent on request ([`BoardDriver::reset_board`](crate::BoardDriver::reset_board)).
    pub resets: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles() {
        let mut h = LatencyHistogram::new();
        assert_eq!(h.quantile(0.5), None);
        for us in 1..=100u64 {
            h.record(Duration::from_micros(us * 100));
        }
        assert_eq!(h.count(), 100);
        assert_eq!(
            h.quantile(0.5),
            Some(Duration::from_micros(5_000 + 10)).map(|d| d.min(Duration::from_micros(5010)))
        );
        assert_eq!(h.quantile(0.99), Some(Duration::from_micros(9_910)));
        assert_eq!(h.quantile(1.0), Some(Duration::from_micros(10_000)));
        h.record(Duration::from_secs(1));
        assert_eq!(h.quantile(1.0), Some(Duration::from_secs(1)));
    }
}
