//! `cradle actuator`: the actuator design figures and tables of thesis Chapter 5, computed with
//! the membrane physics library (crate `membrane`).
//!
//! Data flow: the physical model's dimensionless tables are generated once per run
//! ([`Tables::generate`], a few seconds optimised), the actuators of Table 5-7 (design) or of the
//! tested side actuator (Section 5-7, Table 5-8 fitted values) are built on them, and each figure
//! is first computed as plain data ([`inflation_curves`], [`preload_stiffness`],
//! [`gap_estimates`]) and then drawn with plotters into a PNG that is written atomically
//! (temporary file in the target directory, then rename). The tables are printed by
//! [`table_5_4`] and [`optimise`] next to the thesis' values.
//!
//! SI units inside; mm, kPa, kN/m and mL only in the printed and plotted output.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use membrane::design::{self, NeckDimensions, Requirement};
use membrane::{Actuator, ActuatorParams, Contact, MechanicsTables, MembraneError, TableSpec};
use plotters::coord::Shift;
use plotters::prelude::*;

/// Errors of the actuator commands; each names what is at fault.
#[derive(Debug, thiserror::Error)]
pub enum ActuatorError {
    /// The membrane library refused an evaluation.
    #[error("{context}: {source}")]
    Membrane {
        /// What was being computed.
        context: String,
        /// The library's error.
        source: MembraneError,
    },
    /// Drawing a figure failed (fonts are the usual cause).
    #[error(
        "cannot draw '{path}': {message} (text needs a system sans-serif font found by \
         fontconfig: install fonts-dejavu-core, `make deps` does it)"
    )]
    Plot {
        /// Figure being drawn.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// Creating, writing or renaming a file failed.
    #[error("cannot write '{path}': {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The optimisation found no feasible design on the thickness grid.
    #[error("no feasible design for any h0 in the grid {0}")]
    Infeasible(String),
    /// A command-line value is unusable.
    #[error("{0}")]
    Usage(String),
}

fn membrane_err(context: impl Into<String>) -> impl FnOnce(MembraneError) -> ActuatorError {
    let context = context.into();
    move |source| ActuatorError::Membrane { context, source }
}

/// Resolution of the physical model's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Grid {
    /// The membrane library's default grid (41 x 41 contact nodes, 260 free-inflation nodes);
    /// interpolation error <= 1e-4 against direct solves. Seconds to generate in a release build.
    Full,
    /// A coarse grid (9 x 11 contact nodes, 40 free-inflation nodes) for quick looks and tests
    /// in debug builds; curves are visibly less smooth.
    Coarse,
}

impl Grid {
    /// The table specification of this grid.
    pub fn spec(self) -> TableSpec {
        match self {
            Grid::Full => TableSpec::default(),
            // D/R 0.05-0.8 covers 5-15 mm gaps for R = 25-60 mm.
            Grid::Coarse => TableSpec {
                depth_min: 0.05,
                depth_max: 0.8,
                n_depth: 9,
                radius_max: 1.0,
                n_radius: 11,
                eta_min: 0.005,
                eta_max: 1.3,
                n_eta: 40,
                substeps: 1,
            },
        }
    }
}

/// The physical model's tables for both contact models.
#[derive(Debug, Clone)]
pub struct Tables {
    /// No-slip contact (the thesis' design and fitted model, Section 5-4-2).
    pub no_slip: Arc<MechanicsTables>,
    /// Frictionless contact (only Fig. 5-9 uses it).
    pub frictionless: Option<Arc<MechanicsTables>>,
}

impl Tables {
    /// Generate the no-slip tables and, if `frictionless`, the frictionless ones.
    pub fn generate(grid: Grid, frictionless: bool) -> Result<Self, ActuatorError> {
        let spec = grid.spec();
        let gen = |c: Contact| {
            MechanicsTables::generate(c, &spec)
                .map(Arc::new)
                .map_err(membrane_err(format!("generating the {c:?} tables")))
        };
        Ok(Self {
            no_slip: gen(Contact::NoSlip)?,
            frictionless: if frictionless {
                Some(gen(Contact::Frictionless)?)
            } else {
                None
            },
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Figure data
// ---------------------------------------------------------------------------------------------

/// One curve: a label and its points in SI units (x, y).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
}

/// Fig. 5-9 data: gauge pressure \[Pa\] against input u for free inflation and, per gap, for
/// constrained inflation with each contact model.
#[derive(Debug, Clone, PartialEq)]
pub struct InflationCurves {
    /// Free inflation P(u).
    pub free: Vec<(f64, f64)>,
    /// Per gap \[m\]: the no-slip isoline P(u) against a plate at that gap.
    pub no_slip: Vec<(f64, Vec<(f64, f64)>)>,
    /// Per gap \[m\]: the frictionless isoline.
    pub frictionless: Vec<(f64, Vec<(f64, f64)>)>,
}

/// Inputs 0, 1/(n-1), ..., 1.
fn inputs(n: usize) -> Vec<f64> {
    (0..n).map(|i| i as f64 / (n - 1) as f64).collect()
}

/// Pressure along inflation (u from 0 to 1) against a plate at `gap`. A state the model cannot
/// give (past the free-inflation limit point, contact radius beyond the table) ends the curve:
/// the isoline is drawn as far as the model is valid.
fn isoline(act: &Actuator, gap: f64, us: &[f64]) -> Vec<(f64, f64)> {
    let gas = act.nominal_gas();
    us.iter()
        .map_while(|&u| act.state_at_gap(u, gap, gas).ok().map(|s| (u, s.pressure)))
        .collect()
}

/// Fig. 5-9 for the parameter set `params`: free inflation and the isolines at `gaps` \[m\],
/// `n_u` inputs from 0 to 1.
pub fn inflation_curves(
    params: &ActuatorParams,
    tables: &Tables,
    gaps: &[f64],
    n_u: usize,
) -> Result<InflationCurves, ActuatorError> {
    let us = inputs(n_u);
    let ns = Actuator::physical(params.clone(), tables.no_slip.clone())
        .map_err(membrane_err("building the no-slip actuator"))?;
    let free = us
        .iter()
        .map_while(|&u| ns.free_pressure(u).ok().map(|p| (u, p)))
        .collect();
    let no_slip = gaps.iter().map(|&g| (g, isoline(&ns, g, &us))).collect();
    let frictionless = match &tables.frictionless {
        Some(t) => {
            let fr = Actuator::physical(params.clone(), t.clone())
                .map_err(membrane_err("building the frictionless actuator"))?;
            gaps.iter().map(|&g| (g, isoline(&fr, g, &us))).collect()
        }
        None => Vec::new(),
    };
    Ok(InflationCurves {
        free,
        no_slip,
        frictionless,
    })
}

/// Fig. 5-7 data: stiffness \[N/m\] at the preload `force` \[N\] for each gap \[m\]: (gap, k).
pub fn preload_stiffness(
    act: &Actuator,
    force: f64,
    gaps: &[f64],
) -> Result<Vec<(f64, f64)>, ActuatorError> {
    let curve = design::stiffness_at_preload(act, force, gaps).map_err(membrane_err(format!(
        "stiffness at the {force} N preload (R {:.1} mm)",
        act.params().radius * 1e3
    )))?;
    Ok(curve.into_iter().map(|(g, _, k)| (g, k)).collect())
}

/// Full scale of the pressure sensor of the test setup, Fig. 5-10 item 3: 1.2 MPa.
pub const SENSOR_FULL_SCALE: f64 = 1.2e6;
/// Counts of the 10-bit ADC of the ATmega328P micro-controller of Fig. 5-10 item 2.
pub const SENSOR_COUNTS: f64 = 1024.0;

/// A pressure as read by the test setup's sensor: rounded to its resolution full scale / counts
/// (1.17 kPa). Assumption: the sensor spans its full scale over the ADC's full range.
pub fn sensor_reading(pressure: f64) -> f64 {
    let q = SENSOR_FULL_SCALE / SENSOR_COUNTS;
    (pressure / q).round() * q
}

/// Fig. 5-14 data for one true gap: along inflation, the gap estimated from (u, P) with the
/// pressure of the model as read by the sensor ([`sensor_reading`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GapEstimate {
    /// True distance of the contact surface from the clamp plane \[m\].
    pub true_gap: f64,
    /// (u, estimated gap \[m\]).
    pub estimated: Vec<(f64, f64)>,
}

/// Fig. 5-14: for each true gap \[m\], inflate from u = 0 to 1 against the plate, read the
/// pressure through `read` and estimate the gap with [`Actuator::estimate_gap`]. Also returns
/// the free-inflation deflection delta(u) (the estimate's upper bound).
pub fn gap_estimates(
    act: &Actuator,
    true_gaps: &[f64],
    n_u: usize,
    read: impl Fn(f64) -> f64,
) -> (Vec<GapEstimate>, Vec<(f64, f64)>) {
    let us = inputs(n_u);
    let gas = act.nominal_gas();
    let est = true_gaps
        .iter()
        .map(|&g| GapEstimate {
            true_gap: g,
            estimated: us
                .iter()
                .map_while(|&u| {
                    let st = act.state_at_gap(u, g, gas).ok()?;
                    Some((u, st.pressure))
                })
                .filter_map(|(u, p)| act.estimate_gap(u, read(p)).ok().map(|d| (u, d)))
                .collect(),
        })
        .collect();
    let free = us
        .iter()
        .filter_map(|&u| act.free_deflection(u).ok().map(|d| (u, d)))
        .collect();
    (est, free)
}

// ---------------------------------------------------------------------------------------------
// Plotting
// ---------------------------------------------------------------------------------------------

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

fn mm(x: f64) -> f64 {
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

// ---------------------------------------------------------------------------------------------
// Tables
// ---------------------------------------------------------------------------------------------

/// One row of Table 5-4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffnessRow {
    /// Loading mode.
    pub mode: &'static str,
    /// Subconscious moment of Table 5-3 \[N m\].
    pub moment: f64,
    /// Value printed in Table 5-4 \[N/m\].
    pub thesis: f64,
    /// Value of `membrane::design::minimum_stiffness` \[N/m\].
    pub computed: f64,
}

/// Maximum errors of Table 3-1 used by Table 5-4: 0.6 mm, 0.3 deg.
pub const DELTA_MAX: f64 = 0.6e-3;
/// See [`DELTA_MAX`] \[rad\].
pub fn theta_max() -> f64 {
    0.3f64.to_radians()
}

/// Table 5-4 with the Fig. 5-2 dimensions, beside the thesis' 11.4, 1.5 and 5.9 kN/m.
pub fn table_5_4() -> [StiffnessRow; 3] {
    let k = design::minimum_stiffness(&NeckDimensions::default(), DELTA_MAX, theta_max());
    [
        StiffnessRow {
            mode: "extension",
            moment: 1.30,
            thesis: 11.4e3,
            computed: k[0],
        },
        StiffnessRow {
            mode: "lateral bending",
            moment: 0.64,
            thesis: 1.5e3,
            computed: k[1],
        },
        StiffnessRow {
            mode: "axial rotation",
            moment: 0.43,
            thesis: 5.9e3,
            computed: k[2],
        },
    ]
}

/// The lever arm L1 + L2 \[m\] (L1 kept at 65 mm) at which the extension formula of Table 5-4
/// gives `target` \[N/m\]: bisection, the formula falls with the arm beyond L1.
pub fn extension_lever_arm_for(target: f64) -> f64 {
    let l1 = NeckDimensions::default().l1;
    let k = |s: f64| {
        let d = NeckDimensions {
            l2: s - l1,
            ..NeckDimensions::default()
        };
        design::minimum_stiffness(&d, DELTA_MAX, theta_max())[0]
    };
    let (mut lo, mut hi) = (l1, 1.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if k(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Table 5-4 as text.
pub fn format_table_5_4(rows: &[StiffnessRow]) -> String {
    let d = NeckDimensions::default();
    let mut s = format!(
        "Table 5-4: minimum actuator stiffness (delta_max 0.6 mm, theta_max 0.3 deg; \
         L1 {:.0} mm, L2 {:.0} mm, L3 {:.0} mm, L4 {:.0} mm)\n",
        mm(d.l1),
        mm(d.l2),
        mm(d.l3),
        mm(d.l4)
    );
    s += &format!(
        "{:<16} {:>12} {:>16} {:>16} {:>12} {:>8}\n",
        "mode", "moment [N m]", "computed [kN/m]", "thesis [kN/m]", "diff [kN/m]", "diff %"
    );
    for r in rows {
        s += &format!(
            "{:<16} {:>12.2} {:>16.2} {:>16.1} {:>+12.2} {:>+8.1}\n",
            r.mode,
            r.moment,
            r.computed * 1e-3,
            r.thesis * 1e-3,
            (r.computed - r.thesis) * 1e-3,
            (r.computed / r.thesis - 1.0) * 100.0
        );
    }
    let arm = extension_lever_arm_for(11.4e3);
    let k = design::minimum_stiffness(
        &NeckDimensions {
            l2: arm - d.l1,
            ..d
        },
        DELTA_MAX,
        theta_max(),
    );
    s += &format!(
        "The extension value 11.4 kN/m needs a lever arm L1 + L2 = {:.1} mm (Fig. 5-2: {:.0} mm); \
         with that arm the formulas give extension {:.2} and lateral bending {:.2} kN/m.\n",
        mm(arm),
        mm(d.l1 + d.l2),
        k[0] * 1e-3,
        k[1] * 1e-3
    );
    s
}

/// Table 5-7: the thesis' optimum (h0, R_side, R_back, V_side, V_back) in SI units.
pub const TABLE_5_7: [f64; 5] = [0.23e-3, 39.3e-3, 58.4e-3, 73.1e-6, 144.5e-6];

/// Result of the Section 5-6 optimisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    /// Membrane thickness h0 \[m\].
    pub thickness: f64,
    /// Side design.
    pub side: design::Design,
    /// Back design.
    pub back: design::Design,
    /// Objective of Eq. (5-32).
    pub objective: f64,
    /// Per grid thickness: (h0, objective or None when infeasible).
    pub scan: Vec<(f64, Option<f64>)>,
}

/// Requirements of Section 5-4: preload, k_min (Table 5-4) and R bound (Table 5-7), side.
pub fn side_requirement() -> Requirement {
    Requirement {
        preload: PRELOAD_SIDE,
        min_stiffness: 5.9e3,
        max_radius: 40e-3,
    }
}

/// See [`side_requirement`]; back actuator.
pub fn back_requirement() -> Requirement {
    Requirement {
        preload: PRELOAD_BACK,
        min_stiffness: 11.4e3,
        max_radius: 60e-3,
    }
}

/// Section 5-6, Eq. (5-32): at each thickness of `thicknesses` \[m\] design both actuators with
/// `membrane::design::optimise` (smallest feasible R and V) and keep the lowest objective.
/// `log` receives one progress line per thickness.
/// `tube_volume` \[m^3\] is V_tube of both actuators (Table 5-7's caption lost its value).
pub fn optimise(
    tables: &Tables,
    thicknesses: &[f64],
    tube_volume: f64,
    log: &mut dyn FnMut(&str),
) -> Result<Optimum, ActuatorError> {
    let make = |p: ActuatorParams| Actuator::physical(p, tables.no_slip.clone());
    let base = ActuatorParams {
        tube_volume,
        ..ActuatorParams::side_optimal()
    };
    let (side, back) = (side_requirement(), back_requirement());
    let mut best: Option<Optimum> = None;
    let mut scan = Vec::new();
    let t0 = Instant::now();
    for (i, &h0) in thicknesses.iter().enumerate() {
        let t = Instant::now();
        let r = design::optimise(&base, &side, &back, &[h0], &make);
        let line = match &r {
            Some((_, s, b, j)) => format!(
                "R_side {:.2} mm, R_back {:.2} mm, V_side {:.1} mL, V_back {:.1} mL, objective {j:.5}",
                mm(s.radius),
                mm(b.radius),
                s.piston_volume * 1e6,
                b.piston_volume * 1e6
            ),
            None => "infeasible".to_string(),
        };
        log(&format!(
            "[{}/{}] h0 {:.3} mm: {line} ({:.1} s, total {:.0} s)",
            i + 1,
            thicknesses.len(),
            mm(h0),
            t.elapsed().as_secs_f64(),
            t0.elapsed().as_secs_f64()
        ));
        scan.push((h0, r.as_ref().map(|x| x.3)));
        if let Some((h, s, b, j)) = r {
            if best.as_ref().is_none_or(|o| j < o.objective) {
                best = Some(Optimum {
                    thickness: h,
                    side: s,
                    back: b,
                    objective: j,
                    scan: Vec::new(),
                });
            }
        }
    }
    let mut best = best.ok_or_else(|| {
        ActuatorError::Infeasible(
            thicknesses
                .iter()
                .map(|h| format!("{:.3}", mm(*h)))
                .collect::<Vec<_>>()
                .join(", ")
                + " mm",
        )
    })?;
    best.scan = scan;
    Ok(best)
}

/// The range of h0 outside which no design can beat `objective`: the radius terms of Eq. (5-32)
/// are at least 2 lambda (R >= 20 mm), so (h0 / 0.25 mm - 1)^2 <= objective - 0.02 \[m, m\].
pub fn thickness_bound(objective: f64) -> (f64, f64) {
    let w = (objective - 0.02).max(0.0).sqrt();
    (0.25e-3 * (1.0 - w), 0.25e-3 * (1.0 + w))
}

/// The optimum as text beside Table 5-7.
pub fn format_table_5_7(o: &Optimum) -> String {
    let got = [
        o.thickness,
        o.side.radius,
        o.back.radius,
        o.side.piston_volume,
        o.back.piston_volume,
    ];
    let names = [
        ("h0", "mm", 1e3, 3),
        ("R_side", "mm", 1e3, 2),
        ("R_back", "mm", 1e3, 2),
        ("V_side", "mL", 1e6, 2),
        ("V_back", "mL", 1e6, 2),
    ];
    let mut s = String::from("Table 5-7: optimised actuator parameters (Section 5-6, Eq. 5-32)\n");
    s += &format!(
        "{:<8} {:>5} {:>10} {:>10} {:>10} {:>8}\n",
        "param", "unit", "computed", "thesis", "diff", "diff %"
    );
    for ((n, u, f, d), (g, t)) in names.iter().zip(got.iter().zip(TABLE_5_7.iter())) {
        s += &format!(
            "{:<8} {:>5} {:>10.d$} {:>10.d$} {:>+10.d$} {:>+8.1}\n",
            n,
            u,
            g * f,
            t * f,
            (g - t) * f,
            (g / t - 1.0) * 100.0
        );
    }
    s += &format!(
        "objective (Eq. 5-32): computed {:.5}, at the Table 5-7 values {:.5}\n",
        o.objective,
        design::objective(TABLE_5_7[0], TABLE_5_7[1], TABLE_5_7[2])
    );
    s += &format!(
        "lowest stiffness at the preload over 5-15 mm: side {:.2} kN/m (>= 5.9), back {:.2} kN/m (>= 11.4)\n",
        o.side.min_stiffness * 1e-3,
        o.back.min_stiffness * 1e-3
    );
    let (lo, hi) = thickness_bound(o.objective);
    s += &format!(
        "any h0 outside [{:.3}, {:.3}] mm has a larger objective (R >= 20 mm bound)\n",
        mm(lo),
        mm(hi)
    );
    s
}

// ---------------------------------------------------------------------------------------------
// Command line
// ---------------------------------------------------------------------------------------------

/// `cradle actuator ...` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ActuatorCommand {
    /// Write the figures of thesis Chapter 5 as PNGs: Fig. 5-9 (pressure vs input, free and
    /// constrained inflation), Fig. 5-7 (stiffness at the nominal preload vs gap) and Fig. 5-14
    /// (contact distance estimated from input and pressure).
    #[command(after_help = "Example:\n  cradle actuator plots --out docs/figures")]
    Plots {
        /// Output directory (created if missing).
        #[arg(long, default_value = "docs/figures")]
        out: PathBuf,
        /// Resolution of the physical model's tables.
        #[arg(long, value_enum, default_value_t = Grid::Full)]
        grid: Grid,
        /// Inputs u per curve (Figs. 5-9, 5-14).
        #[arg(long, default_value_t = 101)]
        n_u: usize,
        /// Gaps per stiffness curve over 5-15 mm (Fig. 5-7).
        #[arg(long, default_value_t = 41)]
        n_gap: usize,
    },
    /// Print Table 5-4 (minimum stiffness per loading mode, Section 5-4-2) beside the thesis'
    /// values, with the difference.
    #[command(after_help = "Example:\n  cradle actuator stiffness")]
    Stiffness,
    /// Run the parameter optimisation of Section 5-6 (Eq. 5-32) on the no-slip physical model
    /// and print the optimum beside Table 5-7. Progress goes to stderr.
    #[command(
        after_help = "Example:\n  cradle actuator optimise\n  cradle actuator optimise --h0 0.23,0.25"
    )]
    Optimise {
        /// Membrane thicknesses to scan [mm], comma-separated (default: 0.17 to 0.33 in 0.01
        /// steps, then 0.001 steps around the best; the printed bound shows that the scan covers
        /// every h0 that could do better).
        #[arg(long, value_delimiter = ',')]
        h0: Option<Vec<f64>>,
        /// Resolution of the physical model's tables.
        #[arg(long, value_enum, default_value_t = Grid::Full)]
        grid: Grid,
        /// Tube volume V_tube of both actuators [mL]. Table 5-7's caption lost its value; the
        /// default is the initial value of Table 5-8, 12.6 mL.
        #[arg(long, default_value_t = membrane::params::TABLE_5_7_TUBE_VOLUME * 1e6)]
        tube_ml: f64,
    },
}

/// Run one `cradle actuator` subcommand, printing results to stdout and progress to stderr.
pub fn run(cmd: &ActuatorCommand) -> Result<(), ActuatorError> {
    let mut log = |s: &str| eprintln!("{s}");
    match cmd {
        ActuatorCommand::Plots {
            out,
            grid,
            n_u,
            n_gap,
        } => {
            let opts = PlotOptions {
                out: out.clone(),
                grid: *grid,
                n_u: *n_u,
                n_gap: *n_gap,
            };
            for p in plots(&opts, &mut log)? {
                println!("{}", p.display());
            }
        }
        ActuatorCommand::Stiffness => print!("{}", format_table_5_4(&table_5_4())),
        ActuatorCommand::Optimise { h0, grid, tube_ml } => {
            if !(tube_ml.is_finite() && *tube_ml >= 0.0) {
                return Err(ActuatorError::Usage(format!(
                    "--tube-ml {tube_ml} must be a volume >= 0 mL"
                )));
            }
            let tube = tube_ml * 1e-6;
            let hs: Vec<f64> = match h0 {
                Some(v) if !v.is_empty() => v.iter().map(|h| h * 1e-3).collect(),
                Some(_) => return Err(ActuatorError::Usage("--h0 needs a value".into())),
                None => (0..=16).map(|i| 0.17e-3 + 0.01e-3 * i as f64).collect(),
            };
            if let Some(h) = hs.iter().find(|h| !(0.1e-3..=5e-3).contains(*h)) {
                return Err(ActuatorError::Usage(format!(
                    "--h0 {} mm is outside the Table 5-7 bounds 0.1-5 mm",
                    mm(*h)
                )));
            }
            let t = Instant::now();
            log(&format!(
                "generating the no-slip tables ({grid:?} grid) ..."
            ));
            let tables = Tables::generate(*grid, false)?;
            log(&format!(
                "tables ready ({:.1} s)",
                t.elapsed().as_secs_f64()
            ));
            let mut o = optimise(&tables, &hs, tube, &mut log)?;
            if h0.is_none() {
                // Refine: 0.001 mm steps within one coarse step of the best thickness.
                let fine: Vec<f64> = (-9..=9)
                    .map(|i| o.thickness + 1e-6 * i as f64)
                    .filter(|h| *h != o.thickness)
                    .collect();
                log("refining around the best thickness ...");
                let f = optimise(&tables, &fine, tube, &mut log)?;
                let mut scan = std::mem::take(&mut o.scan);
                scan.extend(f.scan.iter().copied());
                if f.objective < o.objective {
                    o = f;
                }
                o.scan = scan;
            }
            println!("V_tube {:.2} mL (both actuators)", tube_ml);
            print!("{}", format_table_5_7(&o));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_reading_rounds_to_the_adc_step() {
        // 1.2 MPa / 1024 = 1171.875 Pa (Fig. 5-10: 1.2 MPa sensor, 10-bit ADC).
        assert_eq!(sensor_reading(1171.875 * 3.4), 1171.875 * 3.0);
        assert_eq!(sensor_reading(1171.875 * 3.6), 1171.875 * 4.0);
    }

    #[test]
    fn lever_arm_inverts_the_extension_formula() {
        // With the Fig. 5-2 arm (124 mm) the formula gives the library's extension value back.
        let k = table_5_4()[0].computed;
        let s = extension_lever_arm_for(k);
        assert!((s - 0.124).abs() < 1e-9, "{s}");
    }

    #[test]
    fn thickness_bound_brackets_the_objective() {
        // At the bound the thickness term alone plus the smallest radius terms (2 lambda) equals
        // the objective (Eq. 5-32 with R = 20 mm).
        let (lo, hi) = thickness_bound(0.12);
        for h in [lo, hi] {
            assert!((design::objective(h, 20e-3, 20e-3) - 0.12).abs() < 1e-12);
        }
    }

    #[test]
    fn geometric_estimate_recovers_the_gap_from_exact_pressure() {
        // Round trip through the model: the pressure of the state at a known gap, read without
        // quantisation, gives that gap back once the membrane touches, and delta(u) before.
        let act = Actuator::geometric(ActuatorParams::tested_side_fitted()).unwrap();
        let (est, free) = gap_estimates(&act, &[8e-3], 21, |p| p);
        assert!(!est[0].estimated.is_empty());
        for &(u, d) in &est[0].estimated {
            let delta = free.iter().find(|f| f.0 == u).unwrap().1;
            let expect = delta.min(8e-3);
            assert!((d - expect).abs() < 1e-9, "u {u}: {d} vs {expect}");
        }
    }
}
