#!/usr/bin/env python3
"""An independent generator of rig-data folders (docs/formats.md section 2), written apart
from softworm's own generator (crates/softworm-calibrate/src/synth.rs) so that the
calibration is checked against data it did not make itself.

What it shares with softworm is only the documented interface: the static physics comes from
`wormctl model sweep` (format section 3) on the declared actuator or on a truth actuator with
an `[effects]` table (config/README.md), read at arbitrary pressures by local cubic
interpolation here. Everything else is this file's own: the protocol (asymmetric up and down
steps, other step counts, hold times and sample rates, a clock that does not start at 0), a
regulator with a rate limit and a first-order response, the time-dependent effects
integrated on a 1 ms sub-step (lag, leak, relaxation, drift, as documented), the gauge
(its own noise and quantum) and the camera (its own noise, a few empty cells).

The pressure chain, per sub-step: the regulator (first-order toward the command,
rate-limited) gives p_reg; a valve lag, when present, makes the manifold p_m a first-order
lag of p_reg (else p_m = p_reg); a line lag, when present, makes the actuator's p_a a
first-order lag of p_m (else p_a = p_m); the leak takes its deficit from p_a while the
regulator holds; the wall's relaxation maps what is left to the load its static response
answers. The gauge reads p_m ("at the regulator", the documented place) or p_a ("at the
actuator").

It makes effects of softworm's library in more than one convention:
- hysteresis "instantaneous": G(t) = G0 [1 - g (1 - e^(-t/tau))], the declared modulus is
  the instantaneous one and the response relaxes below it (g 0.12-0.25, tau 0.6-2.5 s);
  "long_term": quasi-linear viscoelasticity G(t) = G_inf (1 + g e^(-t/tau)), the declared
  modulus is the long-term one, so the response is stiffer right after a pressure change and
  relaxes to the declared static response (g 0.17-0.35, tau 1.3-4 s). Both are exact QLV on
  the swept static response: the wall answers p_eff = p + g/(1-g) q (instantaneous) or
  (p + g q)/(1+g) (long-term), q the load retarded by the creep time (tau/(1-g), tau (1+g)).
  In the documented convention (one Prony term on an instantaneous modulus) a long-term set
  is relaxation_fraction g/(1+g), relaxation_time_s tau and modulus_scale 1+g (exact for a
  response that scales with the modulus, i.e. up to the fibers' own stretch).
- sensor_offset "regulator": the gauge reads gain * p_m + offset, upstream of any line lag
  (the documented convention); "actuator": the gauge reads gain * p_a + offset, the
  actuator's inlet after the line, and every such set has a line lag (0.3-0.8 s) the gauge
  sits behind: the gauge then lags the command, but the outputs follow the gauge without lag,
  so that lag is not in the data as a calibration sees it and is not an effect to name (it is
  in `truth`, not in `effects`).
- pneumatic_lag "line": the actuator lags the manifold and the gauge at the regulator sees
  the un-lagged p_m (the documented convention, visible); "valve": the regulator's output
  itself lags (p_m lags p_reg) and the gauge sees that lagged p_m, which is also what the
  actuator gets: the outputs follow the gauge, so nothing is visible between gauge and
  outputs (only between command and gauge). Its measured visibility is about 0 and its
  `expected_effects` is empty: the right answer is `none`.
- fiber_slack: the fibers carry load only past a slack strain of 0.6-2 % (a static
  `[effects]` key, as documented).
- gent also on a single-family -20 deg tube of the paper's geometry (declared in the
  folder's actuator.toml), where strain stiffening shows in the twist.

And PAIRS of effects in one recording (offset + lag, softer elastomer + relaxation, offset +
long-term relaxation, lag + leak, fiber angle + offset, ...: the list in PAIRS). Each effect
of a pair is made visible on its own: the set is also simulated with each effect alone (same
seed: protocol, regulator, noise levels) and the parameters are drawn again until each alone
is >= 3x the noise. Singles too; a lag in the valve is invisible by construction and kept,
and an effect still below 3x after 8 draws is kept with an empty `expected_effects` (Gent
on the extender, which its range does not strain enough: nothing to name). Visibility is
what a calibration sees of it: the RMS, per output, of the noise-free outputs minus the
nominal model (the declared actuator's static response) read at the noise-free gauge, over
the noise a calibration sees on that output: the camera's and the gauge's (noise and
quantum) through the nominal response's slope, in quadrature; the label keeps the largest
over outputs (`visibility`) and each (`visibility_per_output`: axial, radial, twist).

It also makes effects OUTSIDE softworm's library, which a calibration must not name:
a quadratic gauge nonlinearity, a pulsating supply (a periodic disturbance in the actuator
the gauge does not see), a camera that saturates, a regulator with stiction (a dead band:
its manifold stops short of the command, the gauge sees it, so the data stay explained).

Usage: independent_rig.py --wormctl PATH --repo DIR --out DIR [--seed N] [--count N]
       [--pairs M]
--count single-effect sets (cycling over the 17 single kinds: none, the 12 of the library
with their conventions, the 4 outside), --pairs pair sets (cycling over the 11 pair kinds in
PAIRS). Deterministic from --seed (each set draws from its own generator, seeded by the seed,
its index and kind). Pairs get 4-6 cycles of the protocol instead of 3-5 (about 1.5x the
samples). Writes one folder per data set under --out and `labels.json` there: a list of
{"folder", "actuator", "effect" (the one name, "none", or "combined" for a pair; an outside
effect's own name), "effects" (the library effects present, empty for none), "conventions"
({effect: convention} where the effect has several), "expected_effects" (those visible
>= 3x the noise: what a calibration should name), "accepted_effect_sets" (the expected set
and equivalent descriptions: a long-term relaxation also as relaxation plus modulus_drift's
modulus scale), "visibility" ({effect: ratio}), "visibility_per_output", "visibility_all"
(the whole set against the nominal), "truth_parameters" ({report parameter name: value} in
the documented convention), "parameter_floor" ({name: absolute tolerance} where the truth is
0: a drift within a 1 % change over the run), "truth" (this generator's own parameters),
"notes", "outside_library", "pair", "samples", "sample_hz", "run_s", "noise" (the camera's
and the gauge's standard deviations), "residual_floor" (per output, the RMS a perfect model
leaves: the camera noise and the gauge's noise and quantum through the truth response's
slope; the gauge's part is what a camera-only noise misses, about 4x it on a `none` set's
twist)}. Plain Python 3.11, no numpy.
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys

ACTUATORS = [
    # (name, file, highest command in kPa)
    ("paper-30", "config/actuators/paper-alpha-30.toml", 45.0),
    ("paper-70", "config/actuators/paper-alpha-70.toml", 40.0),
    ("anchor", "config/actuators/worm-rear-anchor.toml", 100.0),
    ("extender", "config/actuators/worm-extender.toml", 55.0),
    ("twister", "config/actuators/worm-twister.toml", 75.0),
]
# A single family at -20 deg on the paper's tube: it twists, and its large stretch at the
# top of the range is where a Gent law departs from neo-Hookean. Made from paper-alpha-m3.
M20 = ("paper-m20", "config/actuators/paper-alpha-m3.toml", 65.0)

# (effect, convention or None); conventions only for effects that have several.
SINGLES = [
    ("none", None),
    ("sensor_offset", "regulator"),
    ("sensor_offset", "actuator"),
    ("pneumatic_lag", "line"),
    ("pneumatic_lag", "valve"),
    ("leak", None),
    ("hysteresis", "instantaneous"),
    ("hysteresis", "long_term"),
    ("modulus_drift", None),
    ("fiber_angle_offset", None),
    ("gent", None),
    ("gent", "m20"),  # not a convention: the -20 deg tube (dropped from the label)
    ("fiber_slack", None),
    ("gauge_quadratic", None),
    ("pulsating_supply", None),
    ("saturating_camera", None),
    ("regulator_stiction", None),
]
PAIRS = [
    (("sensor_offset", "regulator"), ("pneumatic_lag", "line")),
    (("modulus_softer", None), ("hysteresis", "instantaneous")),
    (("sensor_offset", "regulator"), ("hysteresis", "long_term")),
    (("pneumatic_lag", "line"), ("leak", None)),
    (("fiber_angle_offset", None), ("sensor_offset", "regulator")),
    (("sensor_offset", "actuator"), ("hysteresis", "instantaneous")),
    (("gent", "m20"), ("pneumatic_lag", "line")),
    (("hysteresis", "long_term"), ("pneumatic_lag", "line")),
    (("leak", None), ("modulus_drift", None)),
    (("fiber_angle_offset", None), ("hysteresis", "instantaneous")),
    (("fiber_slack", None), ("pneumatic_lag", "line")),
]
OUTSIDE = ["gauge_quadratic", "pulsating_supply", "saturating_camera", "regulator_stiction"]
CONVENTIONS = {"sensor_offset", "pneumatic_lag", "hysteresis"}

SUBSTEP_S = 1e-3
SWEEP_STEPS = 400
VISIBLE = 3.0
OUTPUT_NAMES = ["axial_stretch", "radial_stretch", "twist_rad_per_m"]
TRIES = 8


class Sweep:
    """A static response table from `wormctl model sweep`, read by 4-point Lagrange."""

    def __init__(self, rows):
        self.p = [r[0] for r in rows]
        self.y = [r[1:4] for r in rows]
        self.top = self.p[-1]
        self.dp = self.p[1] - self.p[0]

    def at(self, p_kpa):
        if p_kpa < 0.0:
            p_kpa = 0.0
        if p_kpa > self.top:
            return None
        n = len(self.p)
        i = min(max(int(p_kpa / self.dp) - 1, 0), n - 4)
        xs = self.p[i:i + 4]
        out = [0.0, 0.0, 0.0]
        for a in range(4):
            w = 1.0
            for b in range(4):
                if a != b:
                    w *= (p_kpa - xs[b]) / (xs[a] - xs[b])
            ya = self.y[i + a]
            out[0] += w * ya[0]
            out[1] += w * ya[1]
            out[2] += w * ya[2]
        return out


class Sweeps:
    """`wormctl model sweep`, once per distinct (declared text, static effects, top)."""

    def __init__(self, wormctl, workdir):
        self.wormctl = wormctl
        self.workdir = workdir
        self.cache = {}

    def get(self, declared, effects, max_kpa):
        key = (declared, tuple(sorted(effects.items())), round(max_kpa, 6))
        if key not in self.cache:
            self.cache[key] = self._run(with_effects(declared, effects), max_kpa, len(self.cache))
        return self.cache[key]

    def _run(self, actuator_text, max_kpa, tag):
        path = os.path.join(self.workdir, f".truth-{tag}.toml")
        csv = os.path.join(self.workdir, f".sweep-{tag}.csv")
        with open(path, "w") as f:
            f.write(actuator_text)
        cmd = [self.wormctl, "model", "sweep", "--actuator", path, "--max-kpa",
               f"{max_kpa:.3f}", "--steps", str(SWEEP_STEPS), "--csv", csv]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode not in (0, 1) or not os.path.exists(csv):
            raise SystemExit(f"model sweep failed ({done.returncode}): {done.stderr}")
        rows = []
        with open(csv) as f:
            next(f)
            for line in f:
                cells = line.strip().split(",")
                try:
                    vals = [float(c) for c in cells[:4]]
                except ValueError:
                    break  # the stable branch ended (a limit point): keep what precedes it
                if not all(math.isfinite(v) for v in vals):
                    break
                rows.append(vals)
        os.remove(path)
        os.remove(csv)
        if len(rows) < 8:
            raise SystemExit(f"model sweep gave only {len(rows)} rows for {actuator_text!r}")
        return Sweep(rows)


def with_effects(text, effects):
    if not effects:
        return text
    body = "".join(f"{k} = {v!r}\n" for k, v in sorted(effects.items()))
    return text.rstrip("\n") + "\n\n[effects]\n" + body


def declared_text(repo, actuator):
    name, rel, _ = actuator
    with open(os.path.join(repo, rel)) as f:
        text = f.read()
    if name == "paper-m20":
        text = text.replace('name = "paper alpha -3"', 'name = "paper alpha -20"')
        text = text.replace("angle_deg = -3.0", "angle_deg = -20.0")
        assert "angle_deg = -20.0" in text, "paper-alpha-m3.toml changed its fiber line"
    return text


def protocol(rng, max_kpa, longer=False):
    """(time offset, list of (command_kpa, hold_s)), cycles returning to zero."""
    n_up = rng.choice([3, 4, 6, 7])
    n_down = rng.choice([2, 3, 5, 8])
    # Two effects in one recording get a little more of it (about 1.25x on average).
    cycles = rng.choice([4, 5, 6] if longer else [3, 4, 5])
    hold_up = rng.uniform(1.5, 4.0)
    hold_down = rng.uniform(1.0, 3.5)
    levels = [(0.0, rng.uniform(1.0, 3.0))]
    for _ in range(cycles):
        for i in range(1, n_up + 1):
            levels.append((max_kpa * i / n_up, hold_up))
        for i in range(n_down - 1, -1, -1):
            levels.append((max_kpa * i / n_down, hold_down))
    return rng.uniform(5.0, 900.0), levels


def draw(effect, convention, rng, run_s, max_kpa):
    """(static [effects] keys for the sweep, dynamic parameters, truth_parameters, notes)."""
    s = rng.choice([-1.0, 1.0])
    if effect == "sensor_offset":
        off = s * rng.uniform(2.5, 6.0)
        gain = 1.0 + rng.uniform(-0.02, 0.02)
        dyn = {"offset_kpa": off, "gain": gain}
        notes = []
        if convention == "actuator":
            # The gauge behind a line lag: that lag is out of the gauge-to-output relation.
            dyn["gauge_at"] = "actuator"
            dyn["lag_s"] = rng.uniform(0.3, 0.8)
            notes.append("gauge at the actuator behind a line lag (truth lag_s) that the "
                         "outputs do not show against the gauge: not an effect to name")
        return {}, dyn, {"sensor_offset_kpa": off, "sensor_gain": gain}, notes
    if effect == "pneumatic_lag":
        lag = rng.uniform(0.35, 1.2)
        if convention == "valve":
            return {}, {"valve_lag_s": lag}, {}, [
                "lag in the valve: the gauge sees the lagged manifold the actuator gets, so "
                "the outputs follow the gauge (nothing to name; lag_time_s has no equivalent)"]
        return {}, {"lag_s": lag}, {"lag_time_s": lag}, []
    if effect == "leak":
        k = rng.uniform(0.025, 0.06)
        return {}, {"leak_per_s": k}, {"leak_rate_per_s": k}, []
    if effect == "hysteresis":
        if convention == "long_term":
            g = rng.uniform(0.17, 0.35)
            tau = rng.uniform(1.3, 4.0)
            return {}, {"g": g, "tau_r_s": tau, "hyst": "long_term"}, {
                "relaxation_fraction": g / (1.0 + g), "relaxation_time_s": tau,
                "modulus_scale": 1.0 + g, "modulus_drift_per_s": 0.0}, [
                "long-term modulus declared: in the documented convention relaxation_fraction "
                "g/(1+g), relaxation_time_s tau, on an instantaneous modulus_scale 1+g"]
        g = rng.uniform(0.12, 0.25)
        tau = rng.uniform(0.6, 2.5)
        return {}, {"g": g, "tau_r_s": tau, "hyst": "instantaneous"}, {
            "relaxation_fraction": g, "relaxation_time_s": tau}, []
    if effect == "modulus_drift":
        kind = rng.choice(["scale", "drift", "both"])
        scale = 1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.2) if kind != "drift" else 1.0
        drift = s * rng.uniform(0.08, 0.14) / run_s if kind != "scale" else 0.0
        return {}, {"scale": scale, "drift_per_s": drift}, {
            "modulus_scale": scale, "modulus_drift_per_s": drift}, []
    if effect == "modulus_softer":
        # A softer batch of elastomer, no drift: reported as modulus_drift.
        scale = 1.0 - rng.uniform(0.12, 0.25)
        return {}, {"scale": scale, "drift_per_s": 0.0}, {
            "modulus_scale": scale, "modulus_drift_per_s": 0.0}, []
    if effect == "fiber_angle_offset":
        d = s * rng.uniform(2.5, 6.0)
        return {"fiber_angle_offset_deg": d}, {}, {"fiber_angle_offset_deg": d}, []
    if effect == "gent":
        jm = rng.uniform(1.5, 4.5)
        return {"gent_jm": jm}, {}, {"gent_jm": jm}, []
    if effect == "fiber_slack":
        slack = rng.uniform(0.006, 0.02)
        return {"fiber_slack_strain": slack}, {}, {"fiber_slack_strain": slack}, []
    if effect == "gauge_quadratic":
        # Reads high by 8 to 14 % at the top, nothing at zero: a curved gauge.
        return {}, {"quad_per_kpa": rng.uniform(0.08, 0.14) / max_kpa}, {}, []
    if effect == "pulsating_supply":
        return {}, {"amp_kpa": max_kpa * rng.uniform(0.06, 0.1),
                    "period_s": rng.uniform(0.9, 2.0)}, {}, []
    if effect == "saturating_camera":
        return {}, {"saturate_fraction": rng.uniform(0.55, 0.7)}, {}, []
    if effect == "regulator_stiction":
        return {}, {"band_kpa": rng.uniform(0.4, 1.2)}, {}, []
    return {}, {}, {}, []


def report_name(effect):
    return "modulus_drift" if effect == "modulus_softer" else effect


class Rig:
    """What one recording's bench is: protocol, regulator, sample rate, noise levels."""

    def __init__(self, rng, max_kpa, longer):
        self.t0, self.levels = protocol(rng, max_kpa, longer)
        self.hz = rng.choice([10.0, 16.0, 25.0, 40.0])
        self.run_s = sum(h for _, h in self.levels)
        self.reg_tau = rng.uniform(0.04, 0.12)
        self.rate_kpa_s = rng.uniform(150.0, 400.0)
        self.p_noise = rng.uniform(0.15, 0.45)
        self.quantum = rng.choice([0.05, 0.1, 0.2])
        self.s_noise = rng.uniform(3e-4, 7e-4)
        self.tw_noise = rng.uniform(0.02, 0.045)


def simulate(rig, dyn, tables):
    """The rig, sub-stepped and noise-free: rows (t, cmd, gauge, y or None) at rig.hz."""
    dt = SUBSTEP_S
    k_reg = 1.0 - math.exp(-dt / rig.reg_tau)
    lim = rig.rate_kpa_s * dt
    g = dyn.get("g", 0.0)
    long_term = dyn.get("hyst") == "long_term"
    tau_c = dyn.get("tau_r_s", 1.0) * ((1.0 + g) if long_term else 1.0 / (1.0 - g))
    e_c = math.exp(-dt / tau_c)
    band = dyn.get("band_kpa", 0.0)
    e_valve = math.exp(-dt / dyn["valve_lag_s"]) if "valve_lag_s" in dyn else None
    e_line = math.exp(-dt / dyn["lag_s"]) if "lag_s" in dyn else None
    e_leak = math.exp(-dyn["leak_per_s"] * dt) if "leak_per_s" in dyn else None
    amp = dyn.get("amp_kpa", 0.0)
    period = dyn.get("period_s", 1.0)
    gauge_at_actuator = dyn.get("gauge_at") == "actuator"
    gain = dyn.get("gain", 1.0)
    offset = dyn.get("offset_kpa", 0.0)
    quad = dyn.get("quad_per_kpa", 0.0)
    scale0 = dyn.get("scale", 1.0)
    drift = dyn.get("drift_per_s", 0.0)
    p_reg = p_m = p_a = deficit = q = 0.0
    t = 0.0
    rows = []
    next_sample = 0.0
    step_s = 1.0 / rig.hz
    prev_cmd = None
    for cmd, hold in rig.levels:
        end = t + hold
        held = prev_cmd is not None and abs(cmd - prev_cmd) < 1e-9
        if not held:
            deficit = 0.0  # a new command refills the actuator
        prev_cmd = cmd
        while t < end - 1e-12:
            # Regulator: first-order toward the command, rate-limited; with stiction it
            # stops once within the band.
            # (Comparisons written out: this loop is most of the generator's time.)
            err = cmd - p_reg
            if err > band or -err > band:
                step = err * k_reg
                p_reg += lim if step > lim else (-lim if step < -lim else step)
            # Valve (exact first-order step): the manifold behind the regulator.
            p_m = p_reg + (p_m - p_reg) * e_valve if e_valve is not None else p_reg
            # Supply line: the actuator behind the manifold.
            p_a = p_m + (p_a - p_m) * e_line if e_line is not None else p_m
            if e_leak is not None:
                target = p_a if p_a > 0.0 else 0.0
                deficit = target + (deficit - target) * e_leak
            p_wall = p_a - deficit
            if p_wall < 0.0:
                p_wall = 0.0
            if amp:
                p_wall += amp * math.sin(2 * math.pi * t / period)
                if p_wall < 0.0:
                    p_wall = 0.0
            if g > 0.0:
                q = p_wall + (q - p_wall) * e_c
                p_eff = (p_wall + g * q) / (1.0 + g) if long_term else p_wall + g / (1.0 - g) * q
            else:
                p_eff = p_wall
            t += dt
            if t >= next_sample - 1e-12:
                scale = scale0 * (1.0 + drift * t)
                y = read_tables(tables, p_eff, scale)
                p_g = p_a if gauge_at_actuator else p_m
                gauge = gain * p_g + offset + quad * p_g * p_g
                rows.append((t, cmd, gauge, y, p_eff, scale))
                next_sample += step_s
        t = end
    return rows


def read_tables(tables, p_kpa, scale):
    """Outputs at a modulus scale, linear in ln(scale) between the swept scales."""
    if len(tables) == 1:
        return tables[0][1].at(p_kpa)
    for (s0, a), (s1, b) in zip(tables, tables[1:]):
        if s0 <= scale <= s1:
            ya, yb = a.at(p_kpa), b.at(p_kpa)
            if ya is None or yb is None:
                return None
            w = math.log(scale / s0) / math.log(s1 / s0)
            return [ya[k] + w * (yb[k] - ya[k]) for k in range(3)]
    return None


def tables_for(sweeps, declared, static, dyn, run_s, top):
    scale = dyn.get("scale", 1.0)
    drift = dyn.get("drift_per_s", 0.0)
    if drift == 0.0:
        eff = dict(static)
        if scale != 1.0:
            eff["modulus_scale"] = scale  # a static batch factor: one sweep
        return [(scale, sweeps.get(declared, eff, top))]
    # The modulus over the run spans these scales; swept on a fine grid (ratio 1.02).
    end = scale * (1 + drift * run_s)
    lo, hi = min(scale, end) * 0.99, max(scale, end) * 1.01
    n = max(2, int(math.ceil(math.log(hi / lo) / math.log(1.02))) + 1)
    scales = [lo * (hi / lo) ** (i / (n - 1)) for i in range(n)]
    return [(s, sweeps.get(declared, dict(static, modulus_scale=s), top)) for s in scales]


def visibility(rig, rows, nominal):
    """Per output: RMS of the outputs minus the nominal model at the gauge, over the noise a
    calibration sees there: the camera's and the gauge's through the nominal slope."""
    var_g = rig.p_noise ** 2 + rig.quantum ** 2 / 12.0
    sums = [0.0, 0.0, 0.0]
    slopes = [0.0, 0.0, 0.0]
    n = 0
    h = 0.25
    for _, _, gauge, y, _, _ in rows:
        yn = nominal.at(gauge)
        lo, hi = nominal.at(max(gauge - h, 0.0)), nominal.at(gauge + h)
        if y is None or yn is None or hi is None:
            continue
        width = gauge + h - max(gauge - h, 0.0)
        for k in range(3):
            sums[k] += (y[k] - yn[k]) ** 2
            slopes[k] += ((hi[k] - lo[k]) / width) ** 2
        n += 1
    n = max(n, 1)
    sig = [rig.s_noise, rig.s_noise, rig.tw_noise]
    return [math.sqrt(sums[k] / n) / math.sqrt(sig[k] ** 2 + var_g * slopes[k] / n)
            for k in range(3)]


def residual_floor(rig, rows, tables, gain):
    """Per output: the RMS a perfect model leaves, the camera's noise and the gauge's (noise
    and quantum) passed through the static response's slope. An upper bound where the model
    filters the reading (a lag, a relaxation)."""
    var_g = rig.p_noise ** 2 + rig.quantum ** 2 / 12.0
    sums = [0.0, 0.0, 0.0]
    n = 0
    h = 0.25
    for _, _, _, _, p_eff, scale in rows:
        lo = read_tables(tables, max(p_eff - h, 0.0), scale)
        hi = read_tables(tables, p_eff + h, scale)
        if lo is None or hi is None:
            continue
        width = p_eff + h - max(p_eff - h, 0.0)
        for k in range(3):
            sums[k] += ((hi[k] - lo[k]) / width / gain) ** 2
        n += 1
    sig = [rig.s_noise, rig.s_noise, rig.tw_noise]
    n = max(n, 1)
    return {OUTPUT_NAMES[k]: math.sqrt(sig[k] ** 2 + var_g * sums[k] / n) for k in range(3)}


def write_folder(folder, rig, rows, declared, dyn, tables, max_kpa, rng):
    drop = 0.01
    sat = None
    if "saturate_fraction" in dyn:
        rest = tables[0][1].at(0.0)[1]
        high = tables[0][1].at(max_kpa)[1]
        sat = rest + dyn["saturate_fraction"] * (high - rest)
    lines = ["time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m"]
    for t, cmd, gauge, y, _, _ in rows:
        if y is None:
            raise SystemExit(f"{folder}: no equilibrium at t = {t:.2f} s")
        gauge = round((gauge + rng.gauss(0.0, rig.p_noise)) / rig.quantum) * rig.quantum
        ax = y[0] + rng.gauss(0.0, rig.s_noise)
        rad = y[1] + rng.gauss(0.0, rig.s_noise)
        tw = y[2] + rng.gauss(0.0, rig.tw_noise)
        if sat is not None:
            rad = min(rad, sat + rng.gauss(0.0, rig.s_noise * 0.3))
        cells = [f"{ax:.6f}", f"{rad:.6f}", f"{tw:.5f}"]
        cells = ["" if rng.random() < drop else c for c in cells]
        lines.append(f"{rig.t0 + t:.4f},{cmd:.3f},{gauge:.3f}," + ",".join(cells))
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "samples.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(folder, "actuator.toml"), "w") as f:
        f.write(declared)


def make_set(args, sweeps, index, parts, actuator):
    """One folder: `parts` is a list of (effect, convention), one (a single) or two (a pair)."""
    name, _, max_kpa = actuator
    declared = declared_text(args.repo, actuator)
    tag = "+".join(e for e, _ in parts)
    rng = random.Random(f"{args.seed}/{index}/{tag}/{name}")
    pair = len(parts) == 2
    rig = Rig(rng, max_kpa, pair)
    top = max_kpa * 1.5
    nominal = sweeps.get(declared, {}, top)
    # Draw each effect's parameters until each alone is visible (3x the noise) on this rig;
    # a lag in the valve is invisible by construction and is not redrawn.
    drawn = []
    vis = {}
    vis_out = {}
    for effect, conv in parts:
        for attempt in range(TRIES):
            static, dyn, tp, notes = draw(effect, conv, rng, rig.run_s, max_kpa)
            if effect in OUTSIDE or effect == "none":
                break
            rows = simulate(rig, dyn, tables_for(sweeps, declared, static, dyn, rig.run_s, top))
            per_output = visibility(rig, rows, nominal)
            v = max(per_output)
            if v >= VISIBLE or conv == "valve":
                break
            print(f"  set {index}: {effect} at {v:.2f}x noise, drawn again", file=sys.stderr)
        if effect not in OUTSIDE and effect != "none":
            vis[report_name(effect)] = round(v, 2)
            vis_out[report_name(effect)] = [round(x, 2) for x in per_output]
        drawn.append((effect, conv, static, dyn, tp, notes))
    static, dyn, tp, notes = {}, {}, {}, []
    for _, _, s_, d_, t_, n_ in drawn:
        static.update(s_)
        dyn.update(d_)
        tp.update(t_)
        notes += n_
    tables = tables_for(sweeps, declared, static, dyn, rig.run_s, top)
    rows = simulate(rig, dyn, tables)
    both = max(visibility(rig, rows, nominal))
    folder = os.path.join(args.out, f"set-{index:02d}-{name}-{tag}")
    noise_rng = random.Random(f"{args.seed}/{index}/noise")
    write_folder(folder, rig, rows, declared, dyn, tables, max_kpa, noise_rng)
    effects = [report_name(e) for e, _ in parts if e != "none" and e not in OUTSIDE]
    conventions = {report_name(e): c for e, c in parts if e in CONVENTIONS and c}
    expected = [e for e in effects if vis.get(e, 0.0) >= VISIBLE]
    accepted = [expected]
    if conventions.get("hysteresis") == "long_term" and "modulus_drift" not in expected:
        # A stiffer instantaneous modulus that relaxes is also relaxation on a modulus scale.
        accepted.append(expected + ["modulus_drift"])
    if parts[0][0] in OUTSIDE:
        effect = parts[0][0]
    elif pair:
        effect = "combined"
    else:
        effect = effects[0] if effects else "none"
    truth = dict(static)
    truth.update(dyn)
    # A drift of zero is met within a 1 % change of the modulus over the whole run.
    parameter_floor = {}
    if "modulus_drift_per_s" in tp:
        parameter_floor["modulus_drift_per_s"] = 0.01 / rig.run_s
    return {
        "folder": os.path.basename(folder),
        "actuator": name,
        "effect": effect,
        "effects": effects,
        "conventions": conventions,
        "expected_effects": expected,
        "accepted_effect_sets": accepted,
        "visibility": vis,
        "visibility_per_output": vis_out,
        "visibility_all": round(both, 2),
        "truth_parameters": tp,
        "truth": truth,
        "notes": notes,
        "outside_library": parts[0][0] in OUTSIDE,
        "pair": pair,
        "samples": len(rows),
        "sample_hz": rig.hz,
        "run_s": rig.run_s,
        "noise": {"pressure_kpa": rig.p_noise, "axial_stretch": rig.s_noise,
                  "radial_stretch": rig.s_noise, "twist_rad_per_m": rig.tw_noise},
        "residual_floor": residual_floor(rig, rows, tables, dyn.get("gain", 1.0)),
        "parameter_floor": parameter_floor,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wormctl", required=True)
    ap.add_argument("--repo", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--count", type=int, default=24, help="single-effect sets")
    ap.add_argument("--pairs", type=int, default=0, help="sets with two effects")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    sweeps = Sweeps(args.wormctl, args.out)
    labels = []
    for i in range(args.count):
        effect, conv = SINGLES[i % len(SINGLES)]
        if conv == "m20":
            actuator, conv = M20, None
        else:
            actuator = ACTUATORS[(i + i // len(SINGLES)) % len(ACTUATORS)]
        labels.append(make_set(args, sweeps, i, [(effect, conv)], actuator))
        print(f"{labels[-1]['folder']}: {labels[-1]['samples']} samples, visibility "
              f"{labels[-1]['visibility']}", file=sys.stderr)
    for j in range(args.pairs):
        parts = list(PAIRS[j % len(PAIRS)])
        if any(c == "m20" for _, c in parts):
            actuator = M20
            parts = [(e, None if c == "m20" else c) for e, c in parts]
        else:
            actuator = ACTUATORS[(j + j // len(PAIRS)) % len(ACTUATORS)]
        labels.append(make_set(args, sweeps, args.count + j, parts, actuator))
        print(f"{labels[-1]['folder']}: {labels[-1]['samples']} samples, visibility "
              f"{labels[-1]['visibility']}", file=sys.stderr)
    with open(os.path.join(args.out, "labels.json"), "w") as f:
        json.dump(labels, f, indent=1)


if __name__ == "__main__":
    main()
