//! The calibration as a Markdown report for people.

use crate::Calibration;
use softworm_formats::RmsByOutput;
use std::fmt::Write;

fn cell(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.3e}"))
}

fn rows(out: &mut String, label: &str, a: &RmsByOutput) {
    let _ = writeln!(
        out,
        "| {label} | {} | {} | {} |",
        cell(a.axial_stretch),
        cell(a.radial_stretch),
        cell(a.twist_rad_per_m)
    );
}

/// The report as Markdown; `plots` lists image paths (relative to the report) to embed.
pub fn render(c: &Calibration, source: &str, plots: &[String]) -> String {
    let r = &c.report;
    let mut s = String::new();
    let _ = writeln!(s, "# Calibration of {source}\n");
    let _ = writeln!(
        s,
        "**Identified effect: `{}`**\n",
        r.identified_effect.as_str()
    );
    if let Some(list) = &r.identified_effects
        && !list.is_empty()
    {
        let _ = writeln!(
            s,
            "| effect (strongest first) | reading | held-out RMS without it (axial, radial, twist) |\n|---|---|---|"
        );
        for e in list {
            let w = &e.heldout_rms_without;
            let f = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.2e}"));
            let _ = writeln!(
                s,
                "| {} | {} | {}, {}, {} |",
                e.effect.as_str(),
                e.extra
                    .get("convention")
                    .and_then(|c| c.as_str())
                    .unwrap_or("-"),
                f(w.axial_stretch),
                f(w.radial_stretch),
                f(w.twist_rad_per_m)
            );
        }
        s.push('\n');
    }
    if !r.parameters.is_empty() {
        let _ = writeln!(s, "| parameter | value | one sigma |\n|---|---|---|");
        let unc = r.extra.get("parameter_uncertainty");
        for (k, v) in &r.parameters {
            let u = unc
                .and_then(|u| u.get(k))
                .and_then(|x| x.as_f64())
                .map_or("-".into(), |x| format!("{x:.3e}"));
            let _ = writeln!(s, "| {k} | {v:.4e} | {u} |");
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "Noise estimated from the data: pressure {:.3} kPa, axial {:.2e}, radial {:.2e}, twist {:.2e} rad/m. Nominal held-out RMS: {:.2} x noise.\n",
        c.noise.pressure_pa / 1e3,
        c.noise.outputs[0],
        c.noise.outputs[1],
        c.noise.outputs[2],
        c.heldout_rms_normalized_before
    );
    let _ = writeln!(s, "## Diagnosis of the nominal residual\n");
    for d in &c.diagnosis {
        let _ = writeln!(s, "- {d}");
    }
    let _ = writeln!(
        s,
        "\n## RMS per output\n\n| | axial stretch | radial stretch | twist (rad/m) |\n|---|---|---|---|"
    );
    rows(&mut s, "fitting cycles, before", &r.rms_before);
    rows(&mut s, "fitting cycles, after", &r.rms_after);
    rows(&mut s, "held-out cycles, before", &r.heldout_rms_before);
    rows(&mut s, "held-out cycles, after", &r.heldout_rms_after);
    let _ = writeln!(
        s,
        "\n## Candidates (best first)\n\n| effects | held-out RMS / noise | held-out RMS / nominal | BIC | parameters |\n|---|---|---|---|---|"
    );
    for f in &c.candidates {
        let params: Vec<String> = f
            .parameters
            .iter()
            // A singular covariance (a parameter the data do not move) has no sigma.
            .map(|(n, v, u)| {
                if u.is_finite() {
                    format!("{n} = {v:.4} +- {u:.2e}")
                } else {
                    format!("{n} = {v:.4} (no sigma: the data do not move it)")
                }
            })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {:.2} | {:.3} | {:.1} | {} |",
            f.label(),
            f.heldout_rms_normalized,
            f.heldout_rms_normalized / c.heldout_rms_normalized_before.max(1e-12),
            f.score,
            params.join(", ")
        );
    }
    if !plots.is_empty() {
        let _ = writeln!(s, "\n## Plots\n");
        for p in plots {
            let _ = writeln!(s, "![{p}]({p})\n");
        }
    }
    s
}
