//! `sim tube-run --scene-png F.png`: the worm in its tube seen from above at six moments of
//! the run, drawn from the same scene the ROS node publishes (`softworm_record::scene`):
//! each segment along the centre line at the model's length and diameter at its measured
//! pressure, coloured from blue (vented) to red (at its limit), anchors in contact outlined,
//! the prongs, the end plate and its holes' direction.

use crate::plot::ensure_font;
use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use softworm_model::{Actuator, Characteristic, Numerics};
use softworm_record::scene::{SegmentNow, WormShape, pressure_colour, spans};
use softworm_sim::{Outcome, Scenario, TraceRow};
use std::path::Path;

const PANEL_PX: (u32, u32) = (640, 430);
const FAMILY: &str = "sans-serif";

/// The moments drawn: the start, the tip before, in and after the bend, at the plate, and
/// the end of the run (the first row at or past each tip position).
fn moments<'a>(trace: &'a [TraceRow], shape: &WormShape) -> Vec<&'a TraceRow> {
    let t = &shape.tube;
    let bend = t.bend_radius_m * t.bend_angle_rad;
    let targets = [
        f64::NEG_INFINITY,
        t.straight_in_m - 0.02,
        t.straight_in_m + 0.5 * bend,
        t.straight_in_m + bend + 0.03,
        t.end_m() - 1e-3,
    ];
    let mut out: Vec<&TraceRow> = targets
        .iter()
        .filter_map(|&s| trace.iter().find(|r| r.tip_m >= s))
        .collect();
    if let Some(last) = trace.last() {
        out.push(last);
    }
    out.dedup_by(|a, b| a.time_s == b.time_s);
    out
}

/// Draws the run's scene to `path` (PNG, written atomically).
pub fn render(out: &Outcome, sc: &Scenario, path: &Path) -> Result<()> {
    ensure_font()?;
    let shape = sc.worm_shape();
    let tables = tables(sc);
    let rows = moments(&out.trace, &shape);
    anyhow::ensure!(!rows.is_empty(), "the run has no trace to draw");
    let columns = 2;
    let grid = rows.len().div_ceil(columns);
    let size = (PANEL_PX.0 * columns as u32, PANEL_PX.1 * grid as u32 + 60);
    let staged = crate::output::AtomicOutput::create(path)?;
    let tmp = staged.temp_path_for_writer().to_path_buf();
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE)?;
        let body = root.titled(
            "The worm in its tube, from above (colour: pressure, blue vented to red at the limit; outlined: an anchor pressing on the tube)",
            (FAMILY, 18),
        )?;
        let cells = body.split_evenly((grid, columns));
        for (row, area) in rows.iter().zip(cells.iter()) {
            let now = state_at(row, &tables);
            panel(area, &shape, &now, row)?;
        }
        root.present()?;
        Ok(())
    };
    draw()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("cannot write the scene {}", path.display()))?;
    staged.commit()
}

/// Each segment's model table (the controller's belief, shared by content).
pub fn tables(sc: &Scenario) -> Vec<Option<Characteristic>> {
    sc.segments
        .iter()
        .map(|s| {
            Actuator::new(s.actuator.clone(), Numerics::default())
                .ok()
                .and_then(|a| Characteristic::shared(a, s.max_pressure_pa).ok())
        })
        .collect()
}

/// Each segment's shape by the model at its measured pressure.
pub fn state_at(row: &TraceRow, tables: &[Option<Characteristic>]) -> Vec<SegmentNow> {
    tables
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let p = row.measured_pa.get(i).copied().unwrap_or(f64::NAN);
            let at = c.as_ref().and_then(|c| c.interpolate(p.max(0.0)));
            SegmentNow {
                pressure_pa: p,
                stretch: at.map_or(1.0, |a| a.axial_stretch),
                diameter_m: at.map_or(f64::NAN, |a| a.outer_diameter_m),
                twist_rad: at.map_or(0.0, |a| a.twist_angle_rad),
                contact: at.is_some_and(|a| a.contact_normal_force_n > 0.0),
            }
        })
        .collect()
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    shape: &WormShape,
    now: &[SegmentNow],
    row: &TraceRow,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let t = &shape.tube;
    let (ex, ey, _) = t.at(t.end_m());
    // Millimetres, with the same scale on both axes.
    let (x0, x1) = (-15.0, ex.max(t.straight_in_m) * 1e3 + 20.0);
    let (w, h) = area.dim_in_pixel();
    let plot_w = w as f64 - 70.0;
    let plot_h = h as f64 - 70.0;
    let mm_per_px = (x1 - x0) / plot_w;
    let y_span = plot_h * mm_per_px;
    let y0 = -20.0;
    let y1 = (y0 + y_span).max(ey * 1e3 + 15.0);
    let distance = row.tip_m - shape.start_tip_m;
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "t = {:.1} s: tip at {:.0} mm of {:.0}",
                row.time_s,
                row.tip_m * 1e3,
                t.end_m() * 1e3
            ),
            (FAMILY, 16),
        )
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x [mm]")
        .y_desc("y [mm]")
        .label_style((FAMILY, 12))
        .draw()?;
    let along = |a: f64, b: f64, offset: f64| -> Vec<(f64, f64)> {
        let n = (((b - a) / 0.5e-3).ceil() as usize).clamp(1, 4_000);
        (0..=n)
            .map(|k| {
                let s = a + (b - a) * k as f64 / n as f64;
                let (x, y, hd) = t.at(s);
                ((x - offset * hd.sin()) * 1e3, (y + offset * hd.cos()) * 1e3)
            })
            .collect()
    };
    let wall = RGBColor(90, 90, 90);
    for side in [1.0, -1.0] {
        chart.draw_series(LineSeries::new(
            along(-0.01, t.end_m(), side * t.inner_radius_m),
            wall.stroke_width(2),
        ))?;
    }
    chart.draw_series(LineSeries::new(
        along(-0.01, t.end_m(), 0.0),
        RGBColor(200, 200, 200).stroke_width(1),
    ))?;
    // The plate, across the tube at its end.
    let (_, _, hd) = t.at(t.end_m());
    let plate: Vec<(f64, f64)> = [-1.0, 1.0]
        .iter()
        .map(|s| {
            let o = s * (t.inner_radius_m + 2e-3);
            ((ex - o * hd.sin()) * 1e3, (ey + o * hd.cos()) * 1e3)
        })
        .collect();
    chart.draw_series(LineSeries::new(plate, RGBColor(40, 40, 60).stroke_width(4)))?;
    let sp = spans(shape, now, distance);
    for (i, (b, &(rear, front))) in shape.bodies.iter().zip(&sp).enumerate() {
        let n = now.get(i).copied().unwrap_or_default();
        let dia_mm = if n.diameter_m.is_finite() && n.diameter_m > 0.0 {
            n.diameter_m * 1e3
        } else {
            b.diameter_m * 1e3
        };
        // The body as its outline along the centre line (clean through the bend): one
        // side forward, the other back.
        let half = 0.5e-3 * dia_mm;
        let outline = |half: f64| {
            let mut pts = along(rear, front, half);
            pts.extend(along(rear, front, -half).into_iter().rev());
            pts
        };
        let c = pressure_colour(n.pressure_pa, b.max_pressure_pa);
        let rgb = RGBColor(
            (c.r * 255.0) as u8,
            (c.g * 255.0) as u8,
            (c.b * 255.0) as u8,
        );
        chart.draw_series(std::iter::once(Polygon::new(outline(half), rgb.filled())))?;
        if b.anchor && n.contact {
            let mut ring = outline(half);
            ring.push(ring[0]);
            chart.draw_series(std::iter::once(PathElement::new(
                ring,
                BLACK.stroke_width(3),
            )))?;
        }
        // The connector in front of it.
        let link = 0.25 * b.diameter_m;
        let mut pts = along(front, front + b.connector_m, link);
        pts.extend(along(front, front + b.connector_m, -link).into_iter().rev());
        chart.draw_series(std::iter::once(Polygon::new(
            pts,
            RGBColor(120, 120, 120).filled(),
        )))?;
    }
    // The prongs.
    let tip = shape.start_tip_m + distance;
    chart.draw_series(std::iter::once(PathElement::new(
        along(tip - shape.prong_length_m, tip, 0.0),
        RGBColor(60, 60, 70).stroke_width(2),
    )))?;
    Ok(())
}
