#![doc = include_str!("../README.md")]

use softworm_hal::{Command, MAX_CHANNELS, PressureRig, RigBackend, RigError, Sample};
use std::fmt;
use std::time::{Duration, Instant};

/// What the implementation does with a set-point above its limit.
#[derive(Clone, Debug, PartialEq)]
pub enum LimitPolicy {
    /// Refuses it with [`RigError::Rejected`]; the limits per channel (Pa).
    Rejects(Vec<f64>),
    /// Accepts it, but the pressure cannot exceed this ceiling (Pa), e.g. the supply.
    Clamps(f64),
}

/// A rig under test and its clock.
pub trait RigHarness {
    /// The rig.
    fn rig(&mut self) -> &mut dyn PressureRig;
    /// Lets `seconds` pass (simulated or real).
    fn wait(&mut self, seconds: f64);
    /// What the rig does with set-points above its limit.
    fn limit_policy(&self) -> LimitPolicy;
    /// The channel count the rig must report, if known.
    fn expected_channels(&self) -> Option<usize> {
        None
    }
    /// The lowest and highest pressure (Pa) the rig can physically show on any channel, if
    /// it reports them (a protocol 1.1 board's vacuum and hardware limits).
    fn pressure_range_pa(&self) -> Option<(f64, f64)> {
        None
    }
}

/// Tunables of the suite.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// A reading within this of 0 counts as vented (Pa).
    pub vented_tolerance_pa: f64,
    /// The set-point used by the checks (Pa).
    pub test_pressure_pa: f64,
    /// The reading must exceed this fraction of the set-point.
    pub reach_fraction: f64,
    /// How long a channel may take to reach or leave the set-point (s).
    pub settle_s: f64,
    /// How long the sample stream is watched (s).
    pub stream_s: f64,
    /// Fewest samples expected in `stream_s`.
    pub min_samples: usize,
    /// Channels given a set-point (indices beyond `channels()` are skipped).
    pub channels_to_test: Vec<usize>,
    /// Polling period while waiting (s).
    pub poll_period_s: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            vented_tolerance_pa: 3_000.0,
            test_pressure_pa: 50_000.0,
            reach_fraction: 0.8,
            settle_s: 8.0,
            stream_s: 1.0,
            min_samples: 5,
            channels_to_test: vec![0, 3],
            poll_period_s: 0.005,
        }
    }
}

/// The outcome of one check: `Ok(detail)` or `Err(what failed)`.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckResult {
    /// The check's name.
    pub name: String,
    /// What it found.
    pub outcome: Result<String, String>,
}

/// Every check's outcome.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// In the order run.
    pub checks: Vec<CheckResult>,
}

impl Report {
    /// Whether every check passed.
    pub fn passed(&self) -> bool {
        !self.checks.is_empty() && self.checks.iter().all(|c| c.outcome.is_ok())
    }

    /// Panics with the whole report unless every check passed.
    pub fn assert_passed(&self) {
        assert!(self.passed(), "conformance failed:\n{self}");
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in &self.checks {
            match &c.outcome {
                Ok(d) => writeln!(f, "  ok   {}: {d}", c.name)?,
                Err(e) => writeln!(f, "  FAIL {}: {e}", c.name)?,
            }
        }
        Ok(())
    }
}

type Check = Result<String, String>;

/// Runs every check in order (see the module documentation).
pub fn run(h: &mut dyn RigHarness, cfg: &Config) -> Report {
    let mut report = Report::default();
    let mut record = |name: String, outcome: Check, h: &mut dyn RigHarness| {
        let _ = h.rig().send(&Command::VENT_ALL);
        report.checks.push(CheckResult { name, outcome });
    };
    let r = check_channels(h);
    let channels_ok = r.is_ok();
    record("channels".into(), r, h);
    if !channels_ok {
        return report;
    }
    let r = check_starts_vented(h, cfg);
    record("starts_vented".into(), r, h);
    let r = check_sample_order(h, cfg);
    record("sample_order".into(), r, h);
    let r = check_poll_never_blocks(h);
    record("poll_never_blocks".into(), r, h);
    let n = h.rig().channels();
    for &ch in cfg.channels_to_test.iter().filter(|&&c| c < n) {
        let r = check_setpoint_raises(h, cfg, ch);
        let raised = r.is_ok();
        record(format!("setpoint_channel_{ch}"), r, h);
        let r = if raised {
            check_vent_restores(h, cfg, ch)
        } else {
            Err("skipped: the set-point check failed".into())
        };
        record(format!("vent_channel_{ch}"), r, h);
    }
    let r = check_vent_overrides(h, cfg);
    record("vent_overrides_setpoint".into(), r, h);
    let r = check_limit(h, cfg);
    record("limit".into(), r, h);
    let r = check_readings_in_range(h, cfg);
    record("readings_in_range".into(), r, h);
    report
}

/// Polls until `seconds` have passed, returning every sample seen.
pub fn observe(h: &mut dyn RigHarness, seconds: f64, period_s: f64) -> Result<Vec<Sample>, String> {
    let mut out = Vec::new();
    let steps = (seconds / period_s).ceil().max(1.0) as usize;
    for _ in 0..steps {
        h.wait(period_s);
        match h.rig().poll() {
            Ok(Some(s)) => out.push(s),
            Ok(None) => {}
            Err(e) => return Err(format!("poll failed: {e}")),
        }
    }
    Ok(out)
}

/// Polls until a sample satisfies `pred` (returned) or `seconds` pass (`Err` with the last
/// sample seen).
pub fn wait_for(
    h: &mut dyn RigHarness,
    seconds: f64,
    period_s: f64,
    mut pred: impl FnMut(&Sample) -> Result<bool, String>,
) -> Result<Sample, String> {
    let steps = (seconds / period_s).ceil().max(1.0) as usize;
    let mut last = None;
    for _ in 0..steps {
        h.wait(period_s);
        match h.rig().poll() {
            Ok(Some(s)) => {
                if pred(&s)? {
                    return Ok(s);
                }
                last = Some(s);
            }
            Ok(None) => {}
            Err(e) => return Err(format!("poll failed: {e}")),
        }
    }
    Err(format!(
        "not within {seconds} s; last sample: {}",
        show(last.as_ref())
    ))
}

fn show(s: Option<&Sample>) -> String {
    match s {
        None => "none".into(),
        Some(s) => format!(
            "seq {} t {:.3} s pressures {:?}",
            s.seq,
            s.time_s,
            s.pressure_pa
                .iter()
                .map(|p| p.map(|p| p.round()))
                .collect::<Vec<_>>()
        ),
    }
}

fn send(h: &mut dyn RigHarness, cmd: &Command) -> Result<(), String> {
    h.rig().send(cmd).map_err(|e| format!("send failed: {e}"))
}

fn one_channel(ch: usize, pa: f64) -> Command {
    let mut c = Command::VENT_ALL;
    c.vent_mask &= !(1 << ch);
    c.setpoint_pa[ch] = pa;
    c
}

fn reading(s: &Sample, ch: usize) -> Result<f64, String> {
    s.pressure_pa[ch]
        .ok_or_else(|| format!("channel {ch} has no valid reading in sample {}", s.seq))
}

fn check_channels(h: &mut dyn RigHarness) -> Check {
    let n = h.rig().channels();
    if !(1..=MAX_CHANNELS).contains(&n) {
        return Err(format!("channels() = {n}, must be 1..={MAX_CHANNELS}"));
    }
    if let Some(e) = h.expected_channels()
        && e != n
    {
        return Err(format!("channels() = {n}, expected {e}"));
    }
    Ok(format!("{n} channels"))
}

fn check_starts_vented(h: &mut dyn RigHarness, cfg: &Config) -> Check {
    let samples = observe(h, 0.5, cfg.poll_period_s)?;
    if samples.is_empty() {
        return Err("no sample in 0.5 s".into());
    }
    let n = h.rig().channels();
    for s in &samples {
        for ch in 0..n {
            let p = reading(s, ch)?;
            if p.abs() > cfg.vented_tolerance_pa {
                return Err(format!(
                    "channel {ch} reads {p} Pa at start: {}",
                    show(Some(s))
                ));
            }
        }
    }
    Ok(format!(
        "{} samples, all channels within {} Pa of 0",
        samples.len(),
        cfg.vented_tolerance_pa
    ))
}

fn check_sample_order(h: &mut dyn RigHarness, cfg: &Config) -> Check {
    let samples = observe(h, cfg.stream_s, cfg.poll_period_s)?;
    if samples.len() < cfg.min_samples {
        return Err(format!(
            "{} samples in {} s, expected at least {}",
            samples.len(),
            cfg.stream_s,
            cfg.min_samples
        ));
    }
    for w in samples.windows(2) {
        if w[1].seq <= w[0].seq {
            return Err(format!(
                "seq not increasing: {} then {}",
                w[0].seq, w[1].seq
            ));
        }
        if !(w[1].time_s.is_finite() && w[1].time_s >= w[0].time_s) {
            return Err(format!(
                "time not non-decreasing: {} then {}",
                w[0].time_s, w[1].time_s
            ));
        }
    }
    let gaps = samples
        .windows(2)
        .filter(|w| w[1].seq != w[0].seq + 1)
        .count();
    Ok(format!(
        "{} samples, seq {}..{}, {gaps} skips",
        samples.len(),
        samples[0].seq,
        samples[samples.len() - 1].seq
    ))
}

fn check_readings_in_range(h: &mut dyn RigHarness, cfg: &Config) -> Check {
    let Some((lo, hi)) = h.pressure_range_pa() else {
        return Ok("skipped: the rig reports no pressure range (a 1.0 board)".into());
    };
    if let LimitPolicy::Rejects(limits) = h.limit_policy()
        && let Some((i, l)) = limits.iter().enumerate().find(|&(_, &l)| l > hi)
    {
        return Err(format!(
            "channel {i}: limit {l} Pa above the rig's own range up to {hi} Pa"
        ));
    }
    send(h, &one_channel(0, cfg.test_pressure_pa))?;
    let samples = observe(h, cfg.stream_s, cfg.poll_period_s)?;
    let tol = cfg.vented_tolerance_pa;
    let mut n = 0;
    for s in &samples {
        for (c, p) in s.pressure_pa.iter().take(h.rig().channels()).enumerate() {
            let Some(p) = *p else { continue };
            n += 1;
            if !(p.is_finite() && p >= lo - tol && p <= hi + tol) {
                return Err(format!(
                    "channel {c} read {p} Pa (seq {}), outside the rig's range {lo}..={hi} Pa",
                    s.seq
                ));
            }
        }
    }
    if n == 0 {
        return Err(format!("no reading in {} s", cfg.stream_s));
    }
    Ok(format!("{n} readings within {lo}..={hi} Pa"))
}

fn check_poll_never_blocks(h: &mut dyn RigHarness) -> Check {
    let start = Instant::now();
    let mut some = 0;
    for _ in 0..1000 {
        match h.rig().poll() {
            Ok(Some(_)) => some += 1,
            Ok(None) => {}
            Err(e) => return Err(format!("poll failed: {e}")),
        }
    }
    let took = start.elapsed();
    if took > Duration::from_secs(1) {
        return Err(format!("1000 polls took {took:?}: poll blocks"));
    }
    if some > 500 {
        return Err(format!(
            "{some} of 1000 back-to-back polls returned a sample: poll waits for samples"
        ));
    }
    Ok(format!("1000 polls in {took:?}, {some} returned a sample"))
}

fn check_setpoint_raises(h: &mut dyn RigHarness, cfg: &Config, ch: usize) -> Check {
    let target = cfg.test_pressure_pa;
    send(h, &one_channel(ch, target))?;
    let n = h.rig().channels();
    let tol = cfg.vented_tolerance_pa;
    let start = Instant::now();
    let s = wait_for(h, cfg.settle_s, cfg.poll_period_s, |s| {
        for other in (0..n).filter(|&o| o != ch) {
            let p = reading(s, other)?;
            if p.abs() > tol {
                return Err(format!(
                    "channel {other} rose to {p} Pa while only channel {ch} was set: {}",
                    show(Some(s))
                ));
            }
        }
        Ok(reading(s, ch)? >= cfg.reach_fraction * target)
    })?;
    Ok(format!(
        "channel {ch} reached {:.0} Pa of {target} Pa (wall {:?}), others vented",
        s.pressure_pa[ch].unwrap_or(f64::NAN),
        start.elapsed()
    ))
}

fn check_vent_restores(h: &mut dyn RigHarness, cfg: &Config, ch: usize) -> Check {
    send(h, &Command::VENT_ALL)?;
    let tol = cfg.vented_tolerance_pa;
    let s = wait_for(h, cfg.settle_s, cfg.poll_period_s, |s| {
        Ok(reading(s, ch)?.abs() <= tol)
    })?;
    Ok(format!(
        "channel {ch} back to {:.0} Pa",
        s.pressure_pa[ch].unwrap_or(f64::NAN)
    ))
}

fn check_vent_overrides(h: &mut dyn RigHarness, cfg: &Config) -> Check {
    let mut cmd = Command::VENT_ALL;
    cmd.setpoint_pa[0] = cfg.test_pressure_pa;
    send(h, &cmd)?;
    let samples = observe(h, 1.5, cfg.poll_period_s)?;
    if samples.is_empty() {
        return Err("no sample in 1.5 s".into());
    }
    for s in &samples {
        let p = reading(s, 0)?;
        if p.abs() > cfg.vented_tolerance_pa {
            return Err(format!("channel 0 rose to {p} Pa with its vent bit set"));
        }
    }
    Ok(format!(
        "channel 0 stayed vented over {} samples",
        samples.len()
    ))
}

fn check_limit(h: &mut dyn RigHarness, cfg: &Config) -> Check {
    match h.limit_policy() {
        LimitPolicy::Rejects(limits) => {
            let limit = *limits
                .first()
                .ok_or("LimitPolicy::Rejects without limits")?;
            match h.rig().send(&one_channel(0, limit + 10_000.0)) {
                Err(RigError::Rejected(why)) => {
                    let samples = observe(h, 1.0, cfg.poll_period_s)?;
                    if let Some(s) = samples
                        .iter()
                        .find(|s| s.pressure_pa[0].is_some_and(|p| p > cfg.vented_tolerance_pa))
                    {
                        return Err(format!(
                            "rejected set-point was applied anyway: {}",
                            show(Some(s))
                        ));
                    }
                    send(h, &one_channel(0, limit))?;
                    send(h, &Command::VENT_ALL)?;
                    Ok(format!(
                        "{} Pa rejected ({why}); {limit} Pa accepted",
                        limit + 10_000.0
                    ))
                }
                Err(e) => Err(format!(
                    "over-limit set-point failed with the wrong error: {e}"
                )),
                Ok(()) => Err(format!(
                    "set-point {} Pa above the limit {limit} Pa was accepted",
                    limit + 10_000.0
                )),
            }
        }
        LimitPolicy::Clamps(ceiling) => {
            send(h, &one_channel(0, 100.0 * ceiling.max(1e5)))?;
            let samples = observe(h, 2.0, cfg.poll_period_s)?;
            let peak = samples
                .iter()
                .filter_map(|s| s.pressure_pa[0])
                .fold(f64::MIN, f64::max);
            if peak > ceiling + cfg.vented_tolerance_pa {
                return Err(format!(
                    "channel 0 reached {peak} Pa, above the ceiling {ceiling} Pa"
                ));
            }
            send(h, &Command::VENT_ALL)?;
            wait_for(h, cfg.settle_s, cfg.poll_period_s, |s| {
                Ok(reading(s, 0)?.abs() <= cfg.vented_tolerance_pa)
            })?;
            Ok(format!(
                "absurd set-point accepted and clamped: peak {peak:.0} Pa <= ceiling {ceiling} Pa"
            ))
        }
    }
}

/// A harness around any [`RigBackend`], driven as the runtime's loop drives the rig it opens:
/// connected once; every millisecond while time passes, told the loop's clock
/// ([`PressureRig::set_time`], real seconds since the harness connected) and sent the last
/// command again (the loop sends one every period, which a rate-limiting decorator relies
/// on); vented and disconnected when dropped. This is how the rigs a daemon actually drives
/// (the simulated plant in real time, a board behind its driver, either behind the runtime's
/// limits) meet the suite.
pub struct BackendHarness {
    backend: Box<dyn RigBackend>,
    rig: LoopRig,
    start: Instant,
    policy: LimitPolicy,
    channels: Option<usize>,
    range_pa: Option<(f64, f64)>,
}

impl BackendHarness {
    /// Connects `backend`; `policy` is what its rig does above a limit.
    pub fn connect(
        mut backend: Box<dyn RigBackend>,
        policy: LimitPolicy,
    ) -> Result<Self, RigError> {
        let mut rig = backend.connect()?;
        rig.set_time(0.0);
        Ok(Self {
            backend,
            rig: LoopRig {
                inner: rig,
                last: None,
            },
            start: Instant::now(),
            policy,
            channels: None,
            range_pa: None,
        })
    }

    /// The channel count the rig must report.
    pub fn expect_channels(mut self, n: usize) -> Self {
        self.channels = Some(n);
        self
    }

    /// The physical range (Pa) every reading must lie in.
    pub fn expect_range_pa(mut self, lo: f64, hi: f64) -> Self {
        self.range_pa = Some((lo, hi));
        self
    }

    /// What the rig does above a limit, when a decorator changed it.
    pub fn with_limit_policy(mut self, policy: LimitPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// Puts a decorator around the connected rig (e.g. the runtime's limits).
    pub fn wrap(
        mut self,
        f: impl FnOnce(Box<dyn PressureRig + Send>) -> Box<dyn PressureRig + Send>,
    ) -> Self {
        let inner = std::mem::replace(&mut self.rig.inner, Box::new(Unplugged));
        self.rig.inner = f(inner);
        self
    }

    /// What the backend says it is.
    pub fn describe(&self) -> String {
        self.backend.describe()
    }
}

impl RigHarness for BackendHarness {
    fn rig(&mut self) -> &mut dyn PressureRig {
        &mut self.rig
    }

    fn wait(&mut self, seconds: f64) {
        let until = self.start.elapsed().as_secs_f64() + seconds.max(0.0);
        loop {
            let now = self.start.elapsed().as_secs_f64();
            self.rig.inner.set_time(now);
            if let Some(cmd) = self.rig.last {
                // What the loop does each period; a refusal was said when it was first sent.
                let _ = self.rig.inner.send(&cmd);
            }
            if now >= until {
                break;
            }
            std::thread::sleep(Duration::from_secs_f64((until - now).min(1e-3)));
        }
    }

    fn limit_policy(&self) -> LimitPolicy {
        self.policy.clone()
    }

    fn expected_channels(&self) -> Option<usize> {
        self.channels
    }

    fn pressure_range_pa(&self) -> Option<(f64, f64)> {
        self.range_pa
    }
}

impl Drop for BackendHarness {
    fn drop(&mut self) {
        let _ = self.rig.inner.send(&Command::VENT_ALL);
        self.backend.disconnect();
    }
}

/// The rig as the loop holds it: every command sent is kept, to be sent again each period.
struct LoopRig {
    inner: Box<dyn PressureRig + Send>,
    last: Option<Command>,
}

impl PressureRig for LoopRig {
    fn channels(&self) -> usize {
        self.inner.channels()
    }
    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        self.last = Some(*cmd);
        self.inner.send(cmd)
    }
    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        self.inner.poll()
    }
    fn set_time(&mut self, now_s: f64) {
        self.inner.set_time(now_s);
    }
}

/// Stands in for the rig for the instant [`BackendHarness::wrap`] moves it.
struct Unplugged;

impl PressureRig for Unplugged {
    fn channels(&self) -> usize {
        0
    }
    fn send(&mut self, _cmd: &Command) -> Result<(), RigError> {
        Err(RigError::Disconnected("unplugged".into()))
    }
    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        Err(RigError::Disconnected("unplugged".into()))
    }
}
