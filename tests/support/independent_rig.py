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

It also makes effects OUTSIDE softworm's library, which a calibration must not name:
a quadratic gauge nonlinearity, a pulsating supply (a periodic disturbance in the actuator
the gauge does not see), a camera that saturates, a regulator with stiction (a dead band:
its manifold stops short of the command, the gauge sees it, so the data stay explained).

Usage: independent_rig.py --wormctl PATH --repo DIR --out DIR [--seed N] [--count N]
Writes one folder per data set under --out and `labels.json` there: a list of
{"folder", "actuator", "effect", "outside_library", "truth"}. Plain Python 3.11, no numpy.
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

IN_LIBRARY = [
    "none",
    "sensor_offset",
    "pneumatic_lag",
    "leak",
    "hysteresis",
    "modulus_drift",
    "fiber_angle_offset",
    "gent",
]
OUTSIDE = ["gauge_quadratic", "pulsating_supply", "saturating_camera", "regulator_stiction"]

SUBSTEP_S = 1e-3
SWEEP_STEPS = 400


class Sweep:
    """A static response table from `wormctl model sweep`, read by 4-point Lagrange."""

    def __init__(self, rows):
        self.p = [r[0] for r in rows]
        self.y = [r[1:4] for r in rows]
        self.top = self.p[-1]

    def at(self, p_kpa):
        if p_kpa < 0.0:
            p_kpa = 0.0
        if p_kpa > self.top:
            return None
        n = len(self.p)
        dp = self.p[1] - self.p[0]
        i = min(max(int(p_kpa / dp) - 1, 0), n - 4)
        xs = self.p[i:i + 4]
        out = [0.0, 0.0, 0.0]
        for a in range(4):
            w = 1.0
            for b in range(4):
                if a != b:
                    w *= (p_kpa - xs[b]) / (xs[a] - xs[b])
            for k in range(3):
                out[k] += w * self.y[i + a][k]
        return out


def sweep(wormctl, actuator_text, max_kpa, workdir, tag):
    path = os.path.join(workdir, f".truth-{tag}.toml")
    csv = os.path.join(workdir, f".sweep-{tag}.csv")
    with open(path, "w") as f:
        f.write(actuator_text)
    cmd = [wormctl, "model", "sweep", "--actuator", path, "--max-kpa", f"{max_kpa:.3f}",
           "--steps", str(SWEEP_STEPS), "--csv", csv]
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
        raise SystemExit(f"model sweep gave only {len(rows)} rows for {tag}")
    return Sweep(rows)


def with_effects(text, effects):
    if not effects:
        return text
    body = "".join(f"{k} = {v!r}\n" for k, v in effects.items())
    return text.rstrip("\n") + "\n\n[effects]\n" + body


def protocol(rng, max_kpa):
    """(time offset, list of (command_kpa, hold_s)), cycles returning to zero."""
    n_up = rng.choice([3, 4, 6, 7])
    n_down = rng.choice([2, 3, 5, 8])
    cycles = rng.choice([3, 4, 5])
    hold_up = rng.uniform(1.5, 4.0)
    hold_down = rng.uniform(1.0, 3.5)
    levels = [(0.0, rng.uniform(1.0, 3.0))]
    for _ in range(cycles):
        for i in range(1, n_up + 1):
            levels.append((max_kpa * i / n_up, hold_up))
        for i in range(n_down - 1, -1, -1):
            levels.append((max_kpa * i / n_down, hold_down))
    return rng.uniform(5.0, 900.0), levels


def truth_for(effect, rng, run_s, max_kpa):
    """(static [effects] keys for the sweep, dynamic parameters for this file)."""
    s = rng.choice([-1.0, 1.0])
    if effect == "sensor_offset":
        return {}, {"offset_kpa": s * rng.uniform(2.5, 6.0), "gain": 1.0 + rng.uniform(-0.02, 0.02)}
    if effect == "pneumatic_lag":
        return {}, {"lag_s": rng.uniform(0.35, 1.2)}
    if effect == "leak":
        return {}, {"leak_per_s": rng.uniform(0.025, 0.06)}
    if effect == "hysteresis":
        return {}, {"g": rng.uniform(0.12, 0.25), "tau_r_s": rng.uniform(0.6, 2.5)}
    if effect == "modulus_drift":
        kind = rng.choice(["scale", "drift", "both"])
        scale = 1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.2) if kind != "drift" else 1.0
        drift = s * rng.uniform(0.08, 0.14) / run_s if kind != "scale" else 0.0
        return {}, {"scale": scale, "drift_per_s": drift}
    if effect == "fiber_angle_offset":
        return {"fiber_angle_offset_deg": s * rng.uniform(2.5, 6.0)}, {}
    if effect == "gent":
        return {"gent_jm": rng.uniform(1.5, 4.5)}, {}
    if effect == "gauge_quadratic":
        # Reads high by 8 to 14 % at the top, nothing at zero: a curved gauge.
        return {}, {"quad_per_kpa": rng.uniform(0.08, 0.14) / max_kpa}
    if effect == "pulsating_supply":
        return {}, {"amp_kpa": max_kpa * rng.uniform(0.06, 0.1), "period_s": rng.uniform(0.9, 2.0)}
    if effect == "saturating_camera":
        return {}, {"saturate_fraction": rng.uniform(0.55, 0.7)}
    if effect == "regulator_stiction":
        return {}, {"band_kpa": rng.uniform(0.4, 1.2)}
    return {}, {}


def simulate(rng, levels, t0, hz, dyn, tables, max_kpa):
    """The rig, sub-stepped: returns rows (t, cmd, gauge, y or None, p_eff) at `hz`."""
    reg_tau = rng.uniform(0.04, 0.12)
    rate_kpa_s = rng.uniform(150.0, 400.0)
    g = dyn.get("g", 0.0)
    tau_c = dyn.get("tau_r_s", 1.0) / (1.0 - g)
    band = dyn.get("band_kpa", 0.0)
    p_m = p_a = deficit = q = 0.0
    t = 0.0
    rows = []
    next_sample = 0.0
    prev_cmd = None
    for cmd, hold in levels:
        end = t + hold
        held = prev_cmd is not None and abs(cmd - prev_cmd) < 1e-9
        if not held:
            deficit = 0.0  # a new command refills the actuator
        prev_cmd = cmd
        while t < end - 1e-12:
            # Regulator: first-order toward the command, rate-limited; with stiction it
            # stops once within the band.
            err = cmd - p_m
            if abs(err) > band:
                step = err * (1.0 - math.exp(-SUBSTEP_S / reg_tau))
                lim = rate_kpa_s * SUBSTEP_S
                p_m += max(-lim, min(lim, step))
            # Supply line (exact first-order step).
            if "lag_s" in dyn:
                p_a = p_m + (p_a - p_m) * math.exp(-SUBSTEP_S / dyn["lag_s"])
            else:
                p_a = p_m
            if "leak_per_s" in dyn:
                target = max(p_a, 0.0)
                deficit = target + (deficit - target) * math.exp(-dyn["leak_per_s"] * SUBSTEP_S)
            p_wall = max(p_a - deficit, 0.0)
            if "amp_kpa" in dyn:
                p_wall = max(p_wall + dyn["amp_kpa"] * math.sin(2 * math.pi * t / dyn["period_s"]), 0.0)
            q = p_wall + (q - p_wall) * math.exp(-SUBSTEP_S / tau_c)
            p_eff = p_wall + g / (1.0 - g) * q if g > 0.0 else p_wall
            t += SUBSTEP_S
            if t >= next_sample - 1e-12:
                scale = dyn.get("scale", 1.0) * (1.0 + dyn.get("drift_per_s", 0.0) * t)
                y = read_tables(tables, p_eff, scale)
                rows.append((t, cmd, p_m, y))
                next_sample += 1.0 / hz
        t = end
    return [(t0 + r[0], r[1], r[2], r[3]) for r in rows]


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


def make_folder(args, rng, index, effect, actuator):
    name, rel, max_kpa = actuator
    with open(os.path.join(args.repo, rel)) as f:
        declared = f.read()
    t0, levels = protocol(rng, max_kpa)
    hz = rng.choice([10.0, 16.0, 25.0, 40.0])
    run_s = sum(h for _, h in levels)
    static, dyn = truth_for(effect, rng, run_s, max_kpa)
    folder = os.path.join(args.out, f"set-{index:02d}-{name}-{effect}")
    os.makedirs(folder, exist_ok=True)
    top = max_kpa * 1.5
    if "scale" in dyn:
        # The modulus over the run spans these scales; swept on a fine grid (ratio 1.02).
        lo = min(dyn["scale"], dyn["scale"] * (1 + dyn["drift_per_s"] * run_s)) * 0.99
        hi = max(dyn["scale"], dyn["scale"] * (1 + dyn["drift_per_s"] * run_s)) * 1.01
        n = max(2, int(math.ceil(math.log(hi / lo) / math.log(1.02))) + 1)
        scales = [lo * (hi / lo) ** (i / (n - 1)) for i in range(n)]
        tables = [(s, sweep(args.wormctl, with_effects(declared, {"modulus_scale": s}), top,
                            folder, f"{i}")) for i, s in enumerate(scales)]
    else:
        tables = [(1.0, sweep(args.wormctl, with_effects(declared, static), top, folder, "0"))]
    rows = simulate(rng, levels, t0, hz, dyn, tables, max_kpa)
    p_noise = rng.uniform(0.15, 0.45)
    quantum = rng.choice([0.05, 0.1, 0.2])
    s_noise = rng.uniform(3e-4, 7e-4)
    tw_noise = rng.uniform(0.02, 0.045)
    drop = 0.01
    sat = None
    if "saturate_fraction" in dyn:
        rest = tables[0][1].at(0.0)[1]
        high = tables[0][1].at(max_kpa)[1]
        sat = rest + dyn["saturate_fraction"] * (high - rest)
    lines = ["time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m"]
    for t, cmd, p_m, y in rows:
        if y is None:
            raise SystemExit(f"{folder}: no equilibrium at t = {t:.2f} s")
        gauge = p_m
        if "offset_kpa" in dyn:
            gauge = dyn["gain"] * p_m + dyn["offset_kpa"]
        if "quad_per_kpa" in dyn:
            gauge = p_m + dyn["quad_per_kpa"] * p_m * p_m
        gauge = round((gauge + rng.gauss(0.0, p_noise)) / quantum) * quantum
        ax = y[0] + rng.gauss(0.0, s_noise)
        rad = y[1] + rng.gauss(0.0, s_noise)
        tw = y[2] + rng.gauss(0.0, tw_noise)
        if sat is not None:
            rad = min(rad, sat + rng.gauss(0.0, s_noise * 0.3))
        cells = [f"{ax:.6f}", f"{rad:.6f}", f"{tw:.5f}"]
        cells = ["" if rng.random() < drop else c for c in cells]
        lines.append(f"{t:.4f},{cmd:.3f},{gauge:.3f}," + ",".join(cells))
    with open(os.path.join(folder, "samples.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(folder, "actuator.toml"), "w") as f:
        f.write(declared)
    truth = dict(static)
    truth.update(dyn)
    return {
        "folder": os.path.basename(folder),
        "actuator": name,
        "effect": effect,
        "outside_library": effect in OUTSIDE,
        "truth": truth,
        "samples": len(rows),
        "sample_hz": hz,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wormctl", required=True)
    ap.add_argument("--repo", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--count", type=int, default=24)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    os.makedirs(args.out, exist_ok=True)
    labels = []
    effects = IN_LIBRARY + OUTSIDE
    for i in range(args.count):
        effect = effects[i % len(effects)]
        actuator = ACTUATORS[(i + i // len(effects)) % len(ACTUATORS)]
        labels.append(make_folder(args, rng, i, effect, actuator))
        print(f"{labels[-1]['folder']}: {labels[-1]['samples']} samples", file=sys.stderr)
    with open(os.path.join(args.out, "labels.json"), "w") as f:
        json.dump(labels, f, indent=1)


if __name__ == "__main__":
    main()
