//! PNG plots of one scenario (plotters, bitmap backend): box plots of the 3D errors per
//! iteration (thesis Fig. 7-3), exceedance curves after the first and the last iteration
//! (Fig. 7-4) and the mean clamping force per iteration (Fig. 7-8), from what
//! [`master::report::stream`] gathered of the trials.

use std::path::Path;

use plotters::prelude::*;

use master::observer::IterationSummary;
use master::report::stream::{BoxStats, PlotData};
use master::scenario::Scenario;

type PlotResult = Result<(), (String, String)>;

fn err<E: std::fmt::Display>(name: &str) -> impl Fn(E) -> (String, String) + '_ {
    move |e| (name.to_string(), e.to_string())
}

/// Draws into a bitmap of `size` and writes it to `path` as a PNG: indexed (a palette) when
/// the picture has at most 256 colours, as these plots do, and at the best compression, which
/// makes each file 5-10 times smaller than the bitmap backend's own RGB encoding.
fn to_png(
    path: &Path,
    size: (u32, u32),
    name: &str,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> PlotResult,
) -> PlotResult {
    let mut buf = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(err(name))?;
    }
    write_png(path, size, &buf).map_err(err(name))
}

/// `rgb` (row-major, 3 bytes a pixel) as a PNG file.
pub fn write_png(
    path: &Path,
    (w, h): (u32, u32),
    rgb: &[u8],
) -> Result<(), Box<dyn std::error::Error>> {
    // The colours, in order of appearance, if there are at most 256.
    let mut palette: Vec<[u8; 3]> = Vec::new();
    let mut index: std::collections::HashMap<[u8; 3], u8> = Default::default();
    let mut indices = Vec::with_capacity(rgb.len() / 3);
    // Most pixels repeat the one before them: looked up only when the colour changes.
    let mut last: Option<([u8; 3], u8)> = None;
    for px in rgb.chunks_exact(3) {
        let c = [px[0], px[1], px[2]];
        if let Some((_, i)) = last.filter(|(lc, _)| *lc == c) {
            indices.push(i);
            continue;
        }
        let i = match index.get(&c) {
            Some(&i) => i,
            None if palette.len() < 256 => {
                let i = palette.len() as u8;
                palette.push(c);
                index.insert(c, i);
                i
            }
            None => {
                indices.clear();
                break;
            }
        };
        last = Some((c, i));
        indices.push(i);
    }
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_compression(png::Compression::Default);
    enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    enc.set_depth(png::BitDepth::Eight);
    if indices.len() == rgb.len() / 3 {
        enc.set_color(png::ColorType::Indexed);
        enc.set_palette(palette.concat());
        enc.write_header()?.write_image_data(&indices)?;
    } else {
        enc.set_color(png::ColorType::Rgb);
        enc.write_header()?.write_image_data(rgb)?;
    }
    Ok(())
}

/// Writes fig7-3_boxplots.png, fig7-4_exceedance.png, fig7-8_clamping_force.png.
pub fn write_all(
    dir: &Path,
    s: &Scenario,
    data: &PlotData,
    summary: &[IterationSummary],
) -> PlotResult {
    boxplots(&dir.join("fig7-3_boxplots.png"), s, data)?;
    exceedance(&dir.join("fig7-4_exceedance.png"), s, data)?;
    force(&dir.join("fig7-8_clamping_force.png"), s, summary)?;
    Ok(())
}

fn boxplots(path: &Path, s: &Scenario, data: &PlotData) -> PlotResult {
    let name = "fig7-3_boxplots.png";
    let e = err::<Box<dyn std::error::Error>>(name);
    to_png(path, (1000, 420), name, |root| {
        root.fill(&WHITE).map_err(|x| e(x.into()))?;
        let panels = root.split_evenly((1, 2));
        let n = s.iterations;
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
            let series: Vec<&BoxStats> = data.boxes.iter().map(|b| &b[pick]).collect();
            let ymax = series
                .iter()
                .filter_map(|b| b.max_finite)
                .fold(tol, f64::max)
                * 1.1;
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
                        .filter(|(_, b)| b.n > 0 && b.quartiles.iter().all(|q| q.is_finite()))
                        .map(|(i, b)| {
                            // Quartiles of five values whose quartiles are these (the fences,
                            // 1.5 IQR beyond them, follow).
                            let [q1, median, q3] = b.quartiles;
                            let q = Quartiles::new(&[q1, q1, median, q3, q3]);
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
                    series
                        .iter()
                        .enumerate()
                        .map(|(i, b)| (SegmentValue::CenterOf(i as u32), b.p95 as f32)),
                    RED.stroke_width(2),
                ))
                .map_err(|x| e(x.into()))?;
        }
        Ok(())
    })
}

fn exceedance(path: &Path, s: &Scenario, data: &PlotData) -> PlotResult {
    let name = "fig7-4_exceedance.png";
    let e = err::<Box<dyn std::error::Error>>(name);
    to_png(path, (1000, 420), name, |root| {
        root.fill(&WHITE).map_err(|x| e(x.into()))?;
        let panels = root.split_evenly((1, 2));
        for (p, (title, pick)) in panels.iter().zip([
            ("3D rotational error [deg]", 0usize),
            ("3D translational error [mm]", 1usize),
        ]) {
            let mut chart = ChartBuilder::on(p)
                .caption(format!("{}: P(error > e)", s.name), ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..data.xmax[pick], 0f64..1f64)
                .map_err(|x| e(x.into()))?;
            chart
                .configure_mesh()
                .x_desc(title)
                .y_desc("probability of exceeding")
                .draw()
                .map_err(|x| e(x.into()))?;
            for (ci, (i, curves)) in data.exceedance.iter().enumerate() {
                let color = Palette99::pick(ci).to_rgba();
                chart
                    .draw_series(LineSeries::new(
                        curves[pick].iter().copied(),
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
        Ok(())
    })
}

fn force(path: &Path, s: &Scenario, summary: &[IterationSummary]) -> PlotResult {
    let name = "fig7-8_clamping_force.png";
    let e = err::<Box<dyn std::error::Error>>(name);
    to_png(path, (600, 420), name, |root| {
        root.fill(&WHITE).map_err(|x| e(x.into()))?;
        let pts: Vec<(f64, f64)> = summary
            .iter()
            .enumerate()
            .filter(|(_, r)| r.mean_force_n.is_finite())
            .map(|(i, r)| (i as f64, r.mean_force_n))
            .collect();
        let ymax = pts.iter().map(|p| p.1).fold(s.f_min, f64::max).max(s.f_max) * 1.1;
        let mut chart = ChartBuilder::on(root)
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
        for (lim, c) in [(s.f_min, BLACK), (s.f_max, RED)] {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, lim), ((summary.len().max(2) - 1) as f64, lim)],
                    c.stroke_width(1),
                ))
                .map_err(|x| e(x.into()))?;
        }
        Ok(())
    })
}
