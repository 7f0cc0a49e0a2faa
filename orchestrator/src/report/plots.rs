//! PNG plots of one scenario (plotters, bitmap backend): box plots of the 3D errors per
//! iteration (thesis Fig. 7-3), exceedance curves after the first and the last iteration
//! (Fig. 7-4) and the mean clamping force per iteration (Fig. 7-8).

use std::path::Path;

use plotters::prelude::*;

use crate::observer::{IterationSummary, TrialRecord};
use crate::scenario::Scenario;

type PlotResult = Result<(), (String, String)>;

fn err<E: std::fmt::Display>(name: &str) -> impl Fn(E) -> (String, String) + '_ {
    move |e| (name.to_string(), e.to_string())
}

/// The 3D errors (deg, mm) of every successful trial and ROI at iteration `i` of the last
/// fraction.
fn errors_at(s: &Scenario, trials: &[TrialRecord], i: u32) -> (Vec<f64>, Vec<f64>) {
    let f = s.fractions - 1;
    let mut rot = Vec::new();
    let mut tra = Vec::new();
    for t in trials.iter().filter(|t| t.ok()) {
        if let Some(r) = t.at(f, i) {
            for roi in &r.rois {
                rot.push(roi.rotation_error().to_degrees());
                tra.push(roi.translation_error() * 1e3);
            }
        }
    }
    (rot, tra)
}

/// Writes fig7-3_boxplots.png, fig7-4_exceedance.png, fig7-8_clamping_force.png.
pub fn write_all(
    dir: &Path,
    s: &Scenario,
    trials: &[TrialRecord],
    summary: &[IterationSummary],
) -> PlotResult {
    boxplots(&dir.join("fig7-3_boxplots.png"), s, trials)?;
    exceedance(&dir.join("fig7-4_exceedance.png"), s, trials)?;
    force(&dir.join("fig7-8_clamping_force.png"), s, summary)?;
    Ok(())
}

fn boxplots(path: &Path, s: &Scenario, trials: &[TrialRecord]) -> PlotResult {
    let name = "fig7-3_boxplots.png";
    let e = err::<Box<dyn std::error::Error>>(name);
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.into()))?;
    let panels = root.split_evenly((1, 2));
    let n = s.iterations;
    let data: Vec<(Vec<f64>, Vec<f64>)> = (0..n).map(|i| errors_at(s, trials, i)).collect();
    for (p, (title, tol, pick)) in panels.iter().zip([
        (
            "3D rotational error [deg]",
            s.rotation_tolerance.to_degrees(),
            0usize,
        ),
        (
            "3D translational error [mm]",
            s.translation_tolerance * 1e3,
            1usize,
        ),
    ]) {
        let series: Vec<&Vec<f64>> = data
            .iter()
            .map(|d| if pick == 0 { &d.0 } else { &d.1 })
            .collect();
        let ymax = series.iter().flat_map(|v| v.iter()).fold(tol, |a, &b| {
            if b.is_finite() {
                a.max(b)
            } else {
                a
            }
        }) * 1.1;
        let mut chart = ChartBuilder::on(p)
            .caption(format!("{}: {title}", s.name), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d((0u32..n).into_segmented(), 0f32..ymax as f32)
            .map_err(|x| e(x.into()))?;
        chart
            .configure_mesh()
            .x_desc("correction iteration")
            .y_desc(title)
            .draw()
            .map_err(|x| e(x.into()))?;
        chart
            .draw_series(
                series
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| !v.is_empty())
                    .map(|(i, v)| {
                        let q = Quartiles::new(v);
                        Boxplot::new_vertical(SegmentValue::CenterOf(i as u32), &q).width(20)
                    }),
            )
            .map_err(|x| e(x.into()))?;
        // The requirement (black) and the 95th percentile (red), as in Fig. 7-3.
        chart
            .draw_series(LineSeries::new(
                [
                    (SegmentValue::Exact(0), tol as f32),
                    (SegmentValue::Exact(n), tol as f32),
                ],
                BLACK.stroke_width(1),
            ))
            .map_err(|x| e(x.into()))?;
        chart
            .draw_series(LineSeries::new(
                series.iter().enumerate().map(|(i, v)| {
                    (
                        SegmentValue::CenterOf(i as u32),
                        crate::observer::percentile(v, 95.0) as f32,
                    )
                }),
                RED.stroke_width(2),
            ))
            .map_err(|x| e(x.into()))?;
    }
    root.present().map_err(|x| e(x.into()))?;
    Ok(())
}

fn exceedance(path: &Path, s: &Scenario, trials: &[TrialRecord]) -> PlotResult {
    let name = "fig7-4_exceedance.png";
    let e = err::<Box<dyn std::error::Error>>(name);
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.into()))?;
    let panels = root.split_evenly((1, 2));
    let iters: Vec<u32> = if s.iterations > 2 {
        vec![1, s.iterations - 1]
    } else {
        vec![s.iterations - 1]
    };
    for (p, (title, pick)) in panels.iter().zip([
        ("3D rotational error [deg]", 0usize),
        ("3D translational error [mm]", 1usize),
    ]) {
        let curves: Vec<(u32, Vec<f64>)> = iters
            .iter()
            .map(|&i| {
                let d = errors_at(s, trials, i);
                let mut v = if pick == 0 { d.0 } else { d.1 };
                v.retain(|x| x.is_finite());
                v.sort_by(|a, b| a.total_cmp(b));
                (i, v)
            })
            .collect();
        let xmax = curves
            .iter()
            .flat_map(|(_, v)| v.last())
            .fold(1e-3f64, |a, &b| a.max(b))
            * 1.05;
        let mut chart = ChartBuilder::on(p)
            .caption(format!("{}: P(error > e)", s.name), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..xmax, 0f64..1f64)
            .map_err(|x| e(x.into()))?;
        chart
            .configure_mesh()
            .x_desc(title)
            .y_desc("probability of exceeding")
            .draw()
            .map_err(|x| e(x.into()))?;
        for (ci, (i, v)) in curves.iter().enumerate() {
            let n = v.len().max(1) as f64;
            let color = Palette99::pick(ci).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    v.iter()
                        .enumerate()
                        .map(|(j, x)| (*x, 1.0 - (j as f64 + 1.0) / n)),
                    color.stroke_width(2),
                ))
                .map_err(|x| e(x.into()))?
                .label(format!("after iteration {i}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()
            .map_err(|x| e(x.into()))?;
    }
    root.present().map_err(|x| e(x.into()))?;
    Ok(())
}

fn force(path: &Path, s: &Scenario, summary: &[IterationSummary]) -> PlotResult {
    let name = "fig7-8_clamping_force.png";
    let e = err::<Box<dyn std::error::Error>>(name);
    let root = BitMapBackend::new(path, (600, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.into()))?;
    let pts: Vec<(f64, f64)> = summary
        .iter()
        .enumerate()
        .filter(|(_, r)| r.mean_force_n.is_finite())
        .map(|(i, r)| (i as f64, r.mean_force_n))
        .collect();
    let ymax = pts
        .iter()
        .map(|p| p.1)
        .fold(s.min_clamping_force, f64::max)
        .max(s.max_clamping_force)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: mean clamping force", s.name),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..(summary.len().max(2) - 1) as f64, 0f64..ymax)
        .map_err(|x| e(x.into()))?;
    chart
        .configure_mesh()
        .x_desc("correction iteration")
        .y_desc("force [N]")
        .draw()
        .map_err(|x| e(x.into()))?;
    chart
        .draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2)))
        .map_err(|x| e(x.into()))?;
    chart
        .draw_series(pts.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
        .map_err(|x| e(x.into()))?;
    for (lim, c) in [(s.min_clamping_force, BLACK), (s.max_clamping_force, RED)] {
        chart
            .draw_series(LineSeries::new(
                [(0.0, lim), ((summary.len().max(2) - 1) as f64, lim)],
                c.stroke_width(1),
            ))
            .map_err(|x| e(x.into()))?;
    }
    root.present().map_err(|x| e(x.into()))?;
    Ok(())
}
