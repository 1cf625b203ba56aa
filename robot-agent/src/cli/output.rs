//! `--out DIR`: the time series as CSV and figures like the paper's
//! Figs. 7–9 as SVG (plotters): tracking error per state, the XY paths of
//! all controllers over the orchard, and the control inputs. With several
//! seeds each curve is the mean over seeds with a ±1 σ band.

use crate::orchard::Orchard;
use crate::trial::TrialResult;
use plotters::prelude::*;
use std::path::Path as FsPath;

/// Writes `<controller>_seed<k>.csv` for every result.
pub fn write_csv(dir: &FsPath, results: &[TrialResult]) -> std::io::Result<()> {
    use crate::record::{csv_header, csv_line};
    std::fs::create_dir_all(dir)?;
    for r in results {
        // Every column of the record, as the server's CSV (without `seq`).
        let mut s = csv_header(&[]);
        s.push('\n');
        for k in &r.records {
            s.push_str(&csv_line(&[], k));
            s.push('\n');
        }
        std::fs::write(dir.join(format!("{}_seed{}.csv", r.controller, r.seed)), s)?;
    }
    Ok(())
}

const COLORS: [RGBColor; 6] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];
const STRIDE: usize = 10;

/// Per controller: (name, times, mean, std) of a series over seeds.
type Series = Vec<(String, Vec<f64>, Vec<f64>, Vec<f64>)>;

/// Mean and σ over seeds of `f`, per controller, every `STRIDE`-th record.
fn series(results: &[TrialResult], names: &[String], f: &dyn Fn(&crate::trial::TickRecord) -> f64) -> Series {
    names
        .iter()
        .map(|n| {
            let runs: Vec<&TrialResult> = results.iter().filter(|r| &r.controller == n).collect();
            let len = runs.iter().map(|r| r.records.len()).min().unwrap_or(0);
            let (mut t, mut m, mut s) = (Vec::new(), Vec::new(), Vec::new());
            for i in (0..len).step_by(STRIDE) {
                let xs: Vec<f64> = runs.iter().map(|r| f(&r.records[i])).collect();
                let k = xs.len() as f64;
                let mean = xs.iter().sum::<f64>() / k;
                let sd = if xs.len() > 1 { (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (k - 1.0)).sqrt() } else { 0.0 };
                t.push(runs[0].records[i].t);
                m.push(mean);
                s.push(sd);
            }
            (n.clone(), t, m, s)
        })
        .collect()
}

fn panel(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    title: &str,
    ylabel: &str,
    data: &Series,
    reference: Option<(&[f64], &[f64])>,
) -> Result<(), FigureError> {
    let e = |e: &dyn std::fmt::Display| FigureError::Draw(e.to_string());
    let tmax = data.iter().flat_map(|d| d.1.last().copied()).fold(1.0, f64::max);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for d in data {
        for (m, s) in d.2.iter().zip(&d.3) {
            lo = lo.min(m - s);
            hi = hi.max(m + s);
        }
    }
    if let Some((_, r)) = reference {
        r.iter().for_each(|v| {
            lo = lo.min(*v);
            hi = hi.max(*v);
        });
    }
    if !(lo.is_finite() && hi.is_finite()) || hi - lo < 1e-9 {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = 0.05 * (hi - lo);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..tmax, (lo - pad)..(hi + pad))
        .map_err(|x| e(&x))?;
    chart.configure_mesh().x_desc("time [s]").y_desc(ylabel).draw().map_err(|x| e(&x))?;
    if let Some((t, r)) = reference {
        chart
            .draw_series(LineSeries::new(t.iter().copied().zip(r.iter().copied()), BLACK.stroke_width(1)))
            .map_err(|x| e(&x))?
            .label("reference")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK));
    }
    for (i, (name, t, m, s)) in data.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        if s.iter().any(|v| *v > 0.0) {
            let upper: Vec<(f64, f64)> = t.iter().zip(m.iter().zip(s)).map(|(t, (m, s))| (*t, m + s)).collect();
            let lower: Vec<(f64, f64)> = t.iter().zip(m.iter().zip(s)).rev().map(|(t, (m, s))| (*t, m - s)).collect();
            chart.draw_series(std::iter::once(Polygon::new([upper, lower].concat(), c.mix(0.2).filled()))).map_err(|x| e(&x))?;
        }
        chart
            .draw_series(LineSeries::new(t.iter().copied().zip(m.iter().copied()), c.stroke_width(1)))
            .map_err(|x| e(&x))?
            .label(name.to_uppercase())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|x| e(&x))?;
    Ok(())
}

/// Writes `tracking_error.svg` (Fig. 7), `xy_paths.svg` (Fig. 8) and `control_inputs.svg` (Fig. 9).
/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// plotters' error, drawn into its message (its type is generic over the backend).
    #[error("{0}")]
    Draw(String),
}

pub fn write_figures(dir: &FsPath, results: &[TrialResult], orchard: &Orchard) -> Result<(), FigureError> {
    std::fs::create_dir_all(dir)?;
    let mut names: Vec<String> = Vec::new();
    for r in results {
        if !names.contains(&r.controller) {
            names.push(r.controller.clone());
        }
    }
    let e = |e: &dyn std::fmt::Display| FigureError::Draw(e.to_string());
    // Fig. 7: tracking errors.
    let path = dir.join("tracking_error.svg");
    let root = SVGBackend::new(&path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let areas = root.split_evenly((3, 1));
    let ex = series(results, &names, &|k| k.truth.map_or(f64::NAN, |p| p.x) - k.reference.x);
    let ey = series(results, &names, &|k| k.truth.map_or(f64::NAN, |p| p.y) - k.reference.y);
    let et = series(results, &names, &|k| crate::geometry::wrap_angle(k.truth.map_or(f64::NAN, |p| p.theta) - k.reference.theta));
    panel(&areas[0], "x − x_r (ground truth)", "[m]", &ex, None)?;
    panel(&areas[1], "y − y_r (ground truth)", "[m]", &ey, None)?;
    panel(&areas[2], "θ − θ_r (ground truth, wrapped)", "[rad]", &et, None)?;
    root.present().map_err(|x| e(&x))?;
    // Fig. 9: control inputs against the reference.
    let path = dir.join("control_inputs.svg");
    let root = SVGBackend::new(&path, (1200, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let areas = root.split_evenly((2, 1));
    let first = &results[0].records;
    let rt: Vec<f64> = first.iter().step_by(STRIDE).map(|k| k.t).collect();
    let rv: Vec<f64> = first.iter().step_by(STRIDE).map(|k| k.reference.v).collect();
    let rw: Vec<f64> = first.iter().step_by(STRIDE).map(|k| k.reference.omega).collect();
    panel(&areas[0], "v command", "[m/s]", &series(results, &names, &|k| k.command.v), Some((&rt, &rv)))?;
    panel(&areas[1], "ω command", "[rad/s]", &series(results, &names, &|k| k.command.omega), Some((&rt, &rw)))?;
    root.present().map_err(|x| e(&x))?;
    // Fig. 8: XY paths over the orchard.
    let path = dir.join("xy_paths.svg");
    let root = SVGBackend::new(&path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (x0, x1, y0, y1) = orchard.extent();
    let mut chart = ChartBuilder::on(&root)
        .caption("XY paths (ground truth) over the orchard", ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d((x0 - 5.0)..(x1 + 5.0), (y0 - 3.5)..(y1 + 3.5))
        .map_err(|x| e(&x))?;
    chart.configure_mesh().x_desc("x (east) [m]").y_desc("y (north) [m]").draw().map_err(|x| e(&x))?;
    chart.draw_series(orchard.trees().into_iter().map(|(x, y)| Circle::new((x, y), 2, RGBColor(60, 120, 60).filled()))).map_err(|x| e(&x))?;
    chart
        .draw_series(LineSeries::new(first.iter().step_by(STRIDE).map(|k| (k.reference.x, k.reference.y)), BLACK.stroke_width(1)))
        .map_err(|x| e(&x))?
        .label("reference")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK));
    let xs = series(results, &names, &|k| k.truth.map_or(f64::NAN, |p| p.x));
    let ys = series(results, &names, &|k| k.truth.map_or(f64::NAN, |p| p.y));
    for (i, (n, sx)) in names.iter().zip(&xs).enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(sx.2.iter().copied().zip(ys[i].2.iter().copied()), c.stroke_width(1)))
            .map_err(|x| e(&x))?
            .label(n.to_uppercase())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
