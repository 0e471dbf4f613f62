//! Figures for a paper: `commnet analyze ... --plots DIR` writes SVG files named after the
//! paper figures they correspond to (plotters' SVG backend; no font or C dependency):
//! - `fig3-left-comm-pca.svg`: first two principal components of c~, coloured by cluster;
//! - `fig3-middle-probe-locations.svg`: for each talking cluster of the two-car probe, where it
//!   was emitted (coloured circles) and where the other car braked (red);
//! - `fig3-right-hidden-pca.svg`: the same samples' hidden states, same colours;
//! - `fig4-lever-hidden-pca.svg`: 3-D PCA of the lever agents' hidden states, shaded by ID;
//! - `fig6-left-comm-norm.svg` and `fig6-right-brake-locations.svg`: per cell, the mean norm
//!   of c~ and the braking rate (Appendix D).

use super::file::{AnalysisFile, TrafficAnalysis};
use super::levers::LeverStudy;
use super::study::{HeatMaps, Study};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Cluster colours, shared with the TUI so a cluster looks the same everywhere.
pub const CLUSTER_RGB: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
];

/// The letter a cluster is shown under (A, B, C, ... as in the paper's Fig. 3).
pub fn cluster_letter(id: usize) -> char {
    (b'A' + (id % 26) as u8) as char
}

fn color(id: usize) -> RGBColor {
    let (r, g, b) = CLUSTER_RGB[id % CLUSTER_RGB.len()];
    RGBColor(r, g, b)
}

type DrawResult<T> = Result<T, String>;

fn e<E: std::fmt::Debug>(x: E) -> String {
    format!("{x:?}")
}

fn bounds(pts: impl Iterator<Item = (f32, f32)>) -> ((f32, f32), (f32, f32)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for (x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return ((-1.0, 1.0), (-1.0, 1.0));
    }
    let pad = |a: f32, b: f32| {
        let p = ((b - a) * 0.05).max(1e-3);
        (a - p, b + p)
    };
    (pad(x0, x1), pad(y0, y1))
}

fn scatter(path: &Path, title: &str, st: &Study, hidden: bool) -> DrawResult<()> {
    let proj = if hidden { &st.hidden_pca } else { &st.comm_pca };
    let xy = |s: &super::study::Sample| {
        if hidden {
            (s.hidden[0], s.hidden[1])
        } else {
            (s.comm[0], s.comm[1])
        }
    };
    let ((x0, x1), (y0, y1)) = bounds(st.samples.iter().map(xy));
    let root = SVGBackend::new(path, (720, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let pct = |i: usize| proj.explained_ratio.get(i).map_or(0.0, |r| r * 100.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(format!("PC1 ({:.0}% of variance)", pct(0)))
        .y_desc(format!("PC2 ({:.0}%)", pct(1)))
        .draw()
        .map_err(e)?;
    for c in &st.clusters {
        let col = color(c.id);
        chart
            .draw_series(
                st.samples
                    .iter()
                    .filter(|s| s.cluster as usize == c.id)
                    .map(|s| Circle::new(xy(s), 2, col.mix(0.5).filled())),
            )
            .map_err(e)?
            .label(format!(
                "{}: {} vectors, mean |c~| {:.2}",
                cluster_letter(c.id),
                c.size,
                c.mean_norm
            ))
            .legend(move |(x, y)| Circle::new((x + 6, y), 4, col.filled()));
    }
    if !hidden {
        for c in &st.clusters {
            chart
                .draw_series(std::iter::once(Text::new(
                    cluster_letter(c.id).to_string(),
                    (c.centre[0], c.centre[1]),
                    ("sans-serif", 20).into_font().color(&BLACK),
                )))
                .map_err(e)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// Cell size in pixels and the top-left corner of the grid.
const CELL: i32 = 30;
const ORIGIN: (i32, i32) = (20, 50);

fn cell_rect(row: i16, col: i16) -> [(i32, i32); 2] {
    let x = ORIGIN.0 + (col as i32 - 1) * CELL;
    let y = ORIGIN.1 + (row as i32 - 1) * CELL;
    [(x, y), (x + CELL, y + CELL)]
}

fn draw_layout(root: &DrawingArea<SVGBackend<'_>, Shift>, layout: &[String]) -> DrawResult<()> {
    for (r, row) in layout.iter().enumerate() {
        for (c, ch) in row.chars().enumerate() {
            let fill = match ch {
                '#' | 's' => RGBColor(235, 235, 235),
                'b' => RGBColor(120, 120, 120),
                _ => RGBColor(255, 255, 255),
            };
            let rect = cell_rect(r as i16 + 1, c as i16 + 1);
            root.draw(&Rectangle::new(rect, fill.filled())).map_err(e)?;
            if ch == '#' || ch == 's' {
                root.draw(&Rectangle::new(
                    rect,
                    RGBColor(200, 200, 200).stroke_width(1),
                ))
                .map_err(e)?;
            }
        }
    }
    Ok(())
}

/// Grid figure size for a layout.
fn grid_size(h: &HeatMaps, extra_w: u32) -> (u32, u32) {
    (
        (ORIGIN.0 * 2) as u32 + h.cols as u32 * CELL as u32 + extra_w,
        ORIGIN.1 as u32 + 30 + h.rows as u32 * CELL as u32,
    )
}

/// A per-cell heat map (white -> `hot`), with the scale in the title.
fn heat(
    path: &Path,
    title: &str,
    t: &TrafficAnalysis,
    values: &[Option<f32>],
    hot: RGBColor,
) -> DrawResult<()> {
    let h = &t.main.heat;
    let root = SVGBackend::new(path, grid_size(h, 0)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    draw_layout(&root, &t.layout)?;
    // Scaled from the smallest to the largest value, so a large common part does not flatten
    // the map; the range is in the title.
    let max = values.iter().flatten().copied().fold(f32::MIN, f32::max);
    let min = values.iter().flatten().copied().fold(f32::MAX, f32::min);
    for r in 0..h.rows {
        for c in 0..h.cols {
            if let Some(v) = values[r * h.cols + c] {
                let a = if max > min {
                    ((v - min) / (max - min)) as f64
                } else {
                    1.0
                };
                let rect = cell_rect(r as i16 + 1, c as i16 + 1);
                root.draw(&Rectangle::new(rect, hot.mix(0.05 + 0.95 * a).filled()))
                    .map_err(e)?;
            }
        }
    }
    root.draw(&Text::new(
        if max >= min {
            format!("{title} (palest {min:.3}, darkest {max:.3})")
        } else {
            format!("{title} (no data)")
        },
        (ORIGIN.0, 18),
        ("sans-serif", 16),
    ))
    .map_err(e)?;
    root.present().map_err(e)
}

fn probe_locations(path: &Path, t: &TrafficAnalysis) -> DrawResult<()> {
    let st = t.probe.as_ref().unwrap_or(&t.main);
    let h = &st.heat;
    let root = SVGBackend::new(path, grid_size(h, 260)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    draw_layout(&root, &t.layout)?;
    // The three talking clusters with the highest mean norm that the probe emitted.
    let mut talk: Vec<_> = st.clusters.iter().filter(|c| c.size > 0).collect();
    talk.sort_by(|a, b| b.mean_norm.total_cmp(&a.mean_norm));
    talk.truncate(3);
    let legend_x = ORIGIN.0 * 2 + h.cols as i32 * CELL;
    for (i, c) in talk.iter().enumerate() {
        let col = color(c.id);
        let max = c.cells.first().map_or(1, |x| x.count).max(1) as f64;
        for cc in c.cells.iter().take(6) {
            let [(x, y), _] = cell_rect(cc.row, cc.col);
            let r = 4.0 + 8.0 * (cc.count as f64 / max).sqrt();
            root.draw(&Circle::new(
                (x + CELL / 2, y + CELL / 2),
                r as i32,
                col.stroke_width(3),
            ))
            .map_err(e)?;
        }
        for cc in c.other_brake_cells.iter().take(4) {
            let [(x, y), _] = cell_rect(cc.row, cc.col);
            root.draw(&Circle::new((x + CELL / 2, y + CELL / 2), 5, RED.filled()))
                .map_err(e)?;
        }
        root.draw(&Text::new(
            format!(
                "{}: {} vectors, |c~| {:.2}",
                cluster_letter(c.id),
                c.size,
                c.mean_norm
            ),
            (legend_x, ORIGIN.1 + 20 * i as i32),
            ("sans-serif", 14).into_font().color(&col),
        ))
        .map_err(e)?;
    }
    root.draw(&Text::new(
        "red: the other car braking",
        (legend_x, ORIGIN.1 + 70),
        ("sans-serif", 14).into_font().color(&RED),
    ))
    .map_err(e)?;
    root.draw(&Text::new(
        format!("{}: where each cluster is emitted", st.label),
        (ORIGIN.0, 18),
        ("sans-serif", 16),
    ))
    .map_err(e)?;
    root.present().map_err(e)
}

fn lever_pca(path: &Path, l: &LeverStudy) -> DrawResult<()> {
    let root = SVGBackend::new(path, (720, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let span = |c: usize| {
        let (lo, hi) = l
            .samples
            .iter()
            .map(|s| s.coords[c])
            .fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(v), b.max(v)));
        if lo > hi {
            -1.0..1.0
        } else {
            lo..hi.max(lo + 1e-3)
        }
    };
    let rho = l.spearman_id.first().copied().unwrap_or(0.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Lever agents' hidden states, 3-D PCA, shaded by ID (Spearman PC1-ID {rho:.2})"
            ),
            ("sans-serif", 16),
        )
        .margin(20)
        .build_cartesian_3d(span(0), span(1), span(2))
        .map_err(e)?;
    chart.with_projection(|mut p| {
        p.pitch = 0.4;
        p.yaw = 0.6;
        p.scale = 0.85;
        p.into_matrix()
    });
    chart.configure_axes().draw().map_err(e)?;
    let max_id = l.samples.iter().map(|s| s.id).max().unwrap_or(1).max(1) as f64;
    chart
        .draw_series(l.samples.iter().map(|s| {
            let a = s.id as f64 / max_id;
            let c = RGBColor(
                (30.0 + 200.0 * a) as u8,
                (60.0 * (1.0 - a)) as u8,
                (230.0 * (1.0 - a)) as u8,
            );
            Circle::new((s.coords[0], s.coords[1], s.coords[2]), 2, c.filled())
        }))
        .map_err(e)?;
    root.present().map_err(e)
}

/// Write every figure the analysis supports into `dir`; returns the files written.
pub fn write_plots(a: &AnalysisFile, dir: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|x| format!("{}: {x}", dir.display()))?;
    let mut out = Vec::new();
    let mut go = |name: &str, f: &dyn Fn(&Path) -> DrawResult<()>| -> Result<(), String> {
        let p = dir.join(name);
        f(&p).map_err(|x| format!("{}: {x}", p.display()))?;
        out.push(p);
        Ok(())
    };
    if let Some(t) = &a.traffic {
        let run = &a.run;
        go("fig3-left-comm-pca.svg", &|p| {
            scatter(
                p,
                &format!("Communication vectors c~ = C h, {run}"),
                &t.main,
                false,
            )
        })?;
        go("fig3-right-hidden-pca.svg", &|p| {
            scatter(
                p,
                &format!("Hidden states h (colours: c~ clusters), {run}"),
                &t.main,
                true,
            )
        })?;
        go("fig3-middle-probe-locations.svg", &|p| {
            probe_locations(p, t)
        })?;
        go("fig6-left-comm-norm.svg", &|p| {
            heat(
                p,
                "Mean norm of communication vectors",
                t,
                &t.main.heat.mean_norm,
                RGBColor(20, 60, 200),
            )
        })?;
        let rates: Vec<Option<f32>> = (0..t.main.heat.visits.len())
            .map(|i| t.main.heat.brake_rate(i))
            .collect();
        go("fig6-right-brake-locations.svg", &|p| {
            heat(p, "Braking rate per cell", t, &rates, RGBColor(210, 30, 30))
        })?;
    }
    if let Some(l) = &a.levers {
        go("fig4-lever-hidden-pca.svg", &|p| lever_pca(p, l))?;
    }
    Ok(out)
}
