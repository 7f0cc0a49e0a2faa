//! The figures drawn with plotters into PNGs, each written atomically (a temporary file in
//! the target directory, then renamed).

use std::path::{Path, PathBuf};
use std::time::Instant;

use membrane::{Actuator, ActuatorParams};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::{
    gap_estimates, inflation_curves, preload_stiffness, sensor_reading, GapEstimate,
    InflationCurves, SENSOR_COUNTS, SENSOR_FULL_SCALE,
};
use super::{membrane_err, ActuatorError, Grid, Tables};

const FONT: &str = "sans-serif";
const SIZE: (u32, u32) = (1000, 700);

/// Colours of successive gaps (colour-blind safe, Okabe-Ito).
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
];

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draw into a PNG at `path` atomically: render into a temporary `.png` beside it, then rename.
fn write_png(
    path: &Path,
    draw: impl FnOnce(&Area) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), ActuatorError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let io = |source| ActuatorError::Io {
        path: path.to_path_buf(),
        source,
    };
    let tmp = tempfile::Builder::new()
        .prefix(".actuator-")
        .suffix(".png")
        .tempfile_in(dir)
        .map_err(io)?;
    let plot_err = |e: &dyn std::fmt::Display| ActuatorError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    {
        let root = BitMapBackend::new(tmp.path(), SIZE).into_drawing_area();
        draw(&root).map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    // tempfile creates the file private (0600); a figure is for everyone to read.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o644)).map_err(io)?;
    }
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

pub(super) fn mm(x: f64) -> f64 {
    x * 1e3
}

fn max_y<'a>(curves: impl IntoIterator<Item = &'a [(f64, f64)]>) -> f64 {
    curves
        .into_iter()
        .flat_map(|c| c.iter().map(|p| p.1))
        .fold(0.0, f64::max)
}

/// Fig. 5-9 as a PNG: pressure \[kPa\] against input for free inflation (dotted) and the
/// no-slip (solid) and frictionless (dashed) isolines of constant gap.
pub fn plot_inflation(
    path: &Path,
    c: &InflationCurves,
    params: &ActuatorParams,
) -> Result<(), ActuatorError> {
    let kpa = |pts: &[(f64, f64)]| pts.iter().map(|&(u, p)| (u, p * 1e-3)).collect::<Vec<_>>();
    let all = c
        .no_slip
        .iter()
        .chain(&c.frictionless)
        .map(|(_, v)| v.as_slice())
        .chain([c.free.as_slice()]);
    let y_max = max_y(all) * 1e-3 * 1.05;
    write_png(path, |root| {
        root.fill(&WHITE)?;
        let mut ch = ChartBuilder::on(root)
            .caption(
                format!(
                    "Free vs constrained inflation (cf. thesis Fig. 5-9), R {:.1} mm, h0 {:.2} mm",
                    mm(params.radius),
                    mm(params.thickness)
                ),
                (FONT, 24),
            )
            .margin(20)
            .x_label_area_size(55)
            .y_label_area_size(75)
            .build_cartesian_2d(0.0..1.0, 0.0..y_max)?;
        ch.configure_mesh()
            .x_desc("Input u [-]")
            .y_desc("Gauge pressure P [kPa]")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 16))
            .draw()?;
        ch.draw_series(DottedLineSeries::new(kpa(&c.free), 0, 7, |p| {
            Circle::new(p, 2, BLACK.filled())
        }))?
        .label("free inflation")
        .legend(|(x, y)| {
            EmptyElement::at((x, y))
                + Circle::new((4, 0), 2, BLACK.filled())
                + Circle::new((12, 0), 2, BLACK.filled())
                + Circle::new((20, 0), 2, BLACK.filled())
        });
        for (i, (gap, pts)) in c.no_slip.iter().enumerate() {
            let col = PALETTE[i % PALETTE.len()];
            ch.draw_series(LineSeries::new(kpa(pts), col.stroke_width(2)))?
                .label(format!("d = {:.1} mm", mm(*gap)))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], col.stroke_width(2)));
        }
        for (i, (_, pts)) in c.frictionless.iter().enumerate() {
            let col = PALETTE[i % PALETTE.len()];
            ch.draw_series(DashedLineSeries::new(kpa(pts), 8, 5, col.stroke_width(2)))?;
        }
        // Line style legend (no data): solid no-slip, dashed frictionless.
        let grey = RGBColor(90, 90, 90);
        ch.draw_series(LineSeries::new(
            Vec::<(f64, f64)>::new(),
            grey.stroke_width(2),
        ))?
        .label("no-slip contact (solid)")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], grey.stroke_width(2)));
        if !c.frictionless.is_empty() {
            ch.draw_series(LineSeries::new(
                Vec::<(f64, f64)>::new(),
                grey.stroke_width(2),
            ))?
            .label("frictionless contact (dashed)")
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new([(0, 0), (9, 0)], grey.stroke_width(2))
                    + PathElement::new([(15, 0), (24, 0)], grey.stroke_width(2))
            });
        }
        // Label each no-slip isoline with its gap in mm at its end, like the thesis' isolines.
        let anchor = TextStyle::from((FONT, 16).into_font()).color(&BLACK).pos(
            plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Right,
                plotters::style::text_anchor::VPos::Bottom,
            ),
        );
        for (gap, pts) in &c.no_slip {
            if let Some(&(u, p)) = pts.last() {
                ch.draw_series([Text::new(
                    format!("{:.1} mm", mm(*gap)),
                    (u - 0.005, p * 1e-3 + 0.005 * y_max),
                    anchor.clone(),
                )])?;
            }
        }
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()?;
        Ok(())
    })
}

/// One actuator's Fig. 5-7 curve.
#[derive(Debug, Clone, PartialEq)]
pub struct StiffnessCurve {
    /// Legend text.
    pub label: String,
    /// (gap \[m\], k \[N/m\]).
    pub points: Vec<(f64, f64)>,
    /// Required minimum stiffness \[N/m\].
    pub requirement: f64,
}

/// Fig. 5-7 as a PNG: stiffness \[kN/m\] at the nominal preload against gap, with the
/// requirement lines.
pub fn plot_stiffness(path: &Path, curves: &[StiffnessCurve]) -> Result<(), ActuatorError> {
    let y_max = curves
        .iter()
        .map(|c| max_y([c.points.as_slice()]).max(c.requirement))
        .fold(0.0, f64::max)
        * 1e-3
        * 1.1;
    write_png(path, |root| {
        root.fill(&WHITE)?;
        let mut ch = ChartBuilder::on(root)
            .caption(
                "Stiffness at the nominal preload, no-slip model (cf. thesis Fig. 5-7)",
                (FONT, 24),
            )
            .margin(20)
            .x_label_area_size(55)
            .y_label_area_size(75)
            .build_cartesian_2d(5.0..15.0, 0.0..y_max)?;
        ch.configure_mesh()
            .x_desc("Distance to the contact surface d [mm]")
            .y_desc("Stiffness k [kN/m]")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 16))
            .draw()?;
        for (i, c) in curves.iter().enumerate() {
            let col = PALETTE[i % PALETTE.len()];
            let pts: Vec<_> = c.points.iter().map(|&(g, k)| (mm(g), k * 1e-3)).collect();
            ch.draw_series(LineSeries::new(pts, col.stroke_width(3)))?
                .label(c.label.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], col.stroke_width(3)));
            let req = c.requirement * 1e-3;
            ch.draw_series(DashedLineSeries::new(
                [(5.0, req), (15.0, req)],
                10,
                6,
                col.stroke_width(2),
            ))?
            .label(format!("requirement k > {req:.1} kN/m (Table 5-4)"))
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new([(0, 0), (9, 0)], col.stroke_width(2))
                    + PathElement::new([(15, 0), (24, 0)], col.stroke_width(2))
            });
        }
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font((FONT, 16))
            .draw()?;
        Ok(())
    })
}

/// Fig. 5-14 as a PNG: estimated gap \[mm\] against input, per true gap (thin line at the true
/// value), with the free-inflation deflection as the dotted upper bound.
pub fn plot_estimation(
    path: &Path,
    est: &[GapEstimate],
    free: &[(f64, f64)],
    _params: &ActuatorParams,
) -> Result<(), ActuatorError> {
    let y_max = est.iter().map(|e| e.true_gap).fold(0.0, f64::max).max(0.0) * 1e3 * 1.25;
    write_png(path, |root| {
        root.fill(&WHITE)?;
        let mut ch = ChartBuilder::on(root)
            .caption(
                format!(
                    "Distance estimated from (u, P), P read to {:.2} kPa (cf. thesis Fig. 5-14)",
                    SENSOR_FULL_SCALE / SENSOR_COUNTS * 1e-3
                ),
                (FONT, 24),
            )
            .margin(20)
            .x_label_area_size(55)
            .y_label_area_size(75)
            .right_y_label_area_size(75)
            .build_cartesian_2d(0.0..1.0, 0.0..y_max)?
            .set_secondary_coord(0.0..1.0, 0.0..y_max);
        ch.configure_mesh()
            .x_desc("Input u [-]")
            .y_desc("Estimated distance [mm]")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 16))
            .draw()?;
        // The thesis puts the distance axis on the right: label both sides.
        ch.configure_secondary_axes()
            .y_desc("Estimated distance [mm]")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 16))
            .draw()?;
        let free_mm: Vec<_> = free
            .iter()
            .map(|&(u, d)| (u, mm(d)))
            .filter(|p| p.1 <= y_max)
            .collect();
        ch.draw_series(DottedLineSeries::new(free_mm, 0, 7, |p| {
            Circle::new(p, 2, BLACK.filled())
        }))?
        .label("free-inflation deflection delta(u) (upper bound)")
        .legend(|(x, y)| {
            EmptyElement::at((x, y))
                + Circle::new((4, 0), 2, BLACK.filled())
                + Circle::new((12, 0), 2, BLACK.filled())
                + Circle::new((20, 0), 2, BLACK.filled())
        });
        for (i, e) in est.iter().enumerate() {
            let col = PALETTE[i % PALETTE.len()];
            let g = mm(e.true_gap);
            ch.draw_series(DashedLineSeries::new(
                [(0.0, g), (1.0, g)],
                6,
                6,
                col.mix(0.6).stroke_width(1),
            ))?;
            let pts: Vec<_> = e.estimated.iter().map(|&(u, d)| (u, mm(d))).collect();
            ch.draw_series(LineSeries::new(pts.clone(), col.stroke_width(1)))?;
            ch.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, col.filled())))?
                .label(format!("true d = {g:.1} mm"))
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new([(0, 0), (24, 0)], col.stroke_width(1))
                        + Circle::new((12, 0), 3, col.filled())
                });
        }
        let grey = RGBColor(90, 90, 90);
        ch.draw_series(LineSeries::new(
            Vec::<(f64, f64)>::new(),
            grey.stroke_width(1),
        ))?
        .label("true distance (thin dashed, same colour)")
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new([(0, 0), (6, 0)], grey.stroke_width(1))
                + PathElement::new([(12, 0), (18, 0)], grey.stroke_width(1))
        });
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()?;
        Ok(())
    })
}

/// Options of `cradle actuator plots`.
#[derive(Debug, Clone)]
pub struct PlotOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Table grid.
    pub grid: Grid,
    /// Inputs per curve (Figs. 5-9, 5-14).
    pub n_u: usize,
    /// Gaps per stiffness curve (Fig. 5-7).
    pub n_gap: usize,
}

/// Nominal preloads of Section 5-4-2 \[N\]: 15 N side, F_g / 2 = 21.4 N back.
pub const PRELOAD_SIDE: f64 = 15.0;
/// See [`PRELOAD_SIDE`].
pub const PRELOAD_BACK: f64 = 21.4;

/// Gaps of the isolines of Figs. 5-9 and 5-14 \[m\]: the working range 5-15 mm (Section 5-4-1)
/// in 2.5 mm steps.
pub fn figure_gaps() -> Vec<f64> {
    (0..5).map(|i| 5e-3 + 2.5e-3 * i as f64).collect()
}

/// `cradle actuator plots`: write the three figures into `opts.out`; returns their paths.
/// `log` receives progress lines.
pub fn plots(opts: &PlotOptions, log: &mut dyn FnMut(&str)) -> Result<Vec<PathBuf>, ActuatorError> {
    if opts.n_u < 2 || opts.n_gap < 2 {
        return Err(ActuatorError::Usage(
            "--n-u and --n-gap must be at least 2".into(),
        ));
    }
    std::fs::create_dir_all(&opts.out).map_err(|source| ActuatorError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let t = Instant::now();
    log(&format!(
        "generating the no-slip and frictionless tables ({:?} grid) ...",
        opts.grid
    ));
    let tables = Tables::generate(opts.grid, true)?;
    log(&format!(
        "tables ready ({:.1} s)",
        t.elapsed().as_secs_f64()
    ));
    let mut written = Vec::new();

    // Fig. 5-9 and 5-14: the tested side actuator with the fitted parameters (Table 5-8).
    let tested = ActuatorParams::tested_side_fitted();
    let gaps = figure_gaps();
    let c = inflation_curves(&tested, &tables, &gaps, opts.n_u)?;
    let p = opts.out.join("fig5-9_inflation.png");
    plot_inflation(&p, &c, &tested)?;
    log(&format!("wrote {}", p.display()));
    written.push(p);

    let gaps_k: Vec<f64> = (0..opts.n_gap)
        .map(|i| 5e-3 + 10e-3 * i as f64 / (opts.n_gap - 1) as f64)
        .collect();
    let mut curves = Vec::new();
    for (prm, force, k_min, name) in [
        (ActuatorParams::side_optimal(), PRELOAD_SIDE, 5.9e3, "side"),
        (ActuatorParams::back_optimal(), PRELOAD_BACK, 11.4e3, "back"),
    ] {
        let act = Actuator::physical(prm.clone(), tables.no_slip.clone())
            .map_err(membrane_err(format!("building the {name} actuator")))?;
        let points = preload_stiffness(&act, force, &gaps_k)?;
        if let Some(&(g, k)) = points.iter().min_by(|a, b| a.1.total_cmp(&b.1)) {
            log(&format!(
                "Fig. 5-7 {name}: lowest k {:.2} kN/m at d = {:.1} mm (required {:.1})",
                k * 1e-3,
                mm(g),
                k_min * 1e-3
            ));
        }
        curves.push(StiffnessCurve {
            label: format!(
                "{name} (Table 5-7), F = {force} N: R {:.1} mm, V {:.1} mL",
                mm(prm.radius),
                prm.piston_volume * 1e6
            ),
            points,
            requirement: k_min,
        });
    }
    let p = opts.out.join("fig5-7_stiffness.png");
    plot_stiffness(&p, &curves)?;
    log(&format!("wrote {}", p.display()));
    written.push(p);

    let act = Actuator::physical(tested.clone(), tables.no_slip.clone())
        .map_err(membrane_err("building the tested side actuator"))?;
    let (est, free) = gap_estimates(&act, &gaps, opts.n_u, sensor_reading);
    let p = opts.out.join("fig5-14_estimation.png");
    plot_estimation(&p, &est, &free, &tested)?;
    log(&format!("wrote {}", p.display()));
    written.push(p);
    Ok(written)
}
