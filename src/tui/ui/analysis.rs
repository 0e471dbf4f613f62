//! The Analysis view ("inspect saved communication clusters"): the PCA of the communication
//! vectors c~ and of the hidden states h side by side (braille canvases), coloured by c~
//! cluster and linked (selecting a cluster highlights its points in both and maps where it
//! was emitted), the per-cell comm-norm and braking maps, and for levers the PCA by ID.

use crate::analysis::plots::cluster_letter;
use crate::analysis::study::Study;
use crate::tui::analysis_view::{AnalysisView, LEVER_BANDS, MapKind};
use crate::tui::app::App;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Points};
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table, Wrap};

pub fn render(app: &App, f: &mut Frame, area: Rect) {
    let Some(v) = &app.analysis else {
        let lines = vec![
            Line::styled("No analysis loaded.", theme::TITLE),
            Line::raw(""),
            Line::raw("Select a run in the Runs view (3) and press a to open its saved analysis,"),
            Line::raw(
                "or create one with:  commnet analyze RUN [--episodes N] [--clusters K|auto]",
            ),
        ];
        f.render_widget(
            Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" analysis ")),
            area,
        );
        return;
    };
    let file = match &v.file {
        Ok(file) => file,
        Err(_) if v.missing => {
            let lines = vec![
                Line::styled(
                    format!("{} has no saved analysis yet.", v.run),
                    theme::TITLE,
                ),
                Line::raw(""),
                Line::raw("Make one with:"),
                Line::styled(format!("  commnet analyze {}", v.run), theme::WARN),
                Line::raw(""),
                Line::styled(
                    "(options: --episodes N, --clusters K|auto), then press a on the run again.",
                    theme::DIM,
                ),
            ];
            f.render_widget(
                Paragraph::new(lines)
                    .wrap(Wrap { trim: false })
                    .block(Block::default().borders(Borders::ALL).title(" analysis ")),
                area,
            );
            return;
        }
        Err(e) => {
            let lines = vec![
                Line::styled(
                    format!("The analysis of {} cannot be shown:", v.run),
                    theme::BAD,
                ),
                Line::raw(""),
                Line::raw(e.clone()),
                Line::raw(""),
                Line::raw(format!(
                    "Re-create it with:  commnet analyze {}   (the run itself is untouched)",
                    v.run
                )),
            ];
            f.render_widget(
                Paragraph::new(lines)
                    .wrap(Wrap { trim: false })
                    .block(Block::default().borders(Borders::ALL).title(" analysis ")),
                area,
            );
            return;
        }
    };
    if file.traffic.is_some() || file.combat.is_some() {
        traffic(v, f, area);
    } else if let Some(l) = &file.levers {
        levers(v, l, f, area);
    }
}

fn axis_label(st: &Study, hidden: bool, pc3: bool) -> String {
    let p = if hidden { &st.hidden_pca } else { &st.comm_pca };
    let r = |i: usize| p.explained_ratio.get(i).map_or(0.0, |x| x * 100.0);
    let y = if pc3 { 2 } else { 1 };
    format!("PC1 {:.0}% x PC{} {:.0}%", r(0), y + 1, r(y))
}

fn scatter<'a>(
    title: String,
    sets: &'a [Vec<(f64, f64)>],
    bounds: [(f64, f64); 2],
    color_of: impl Fn(usize) -> Color + 'a,
    order: Vec<usize>,
) -> Canvas<'a, impl Fn(&mut ratatui::widgets::canvas::Context<'_>) + 'a> {
    Canvas::default()
        .block(Block::default().borders(Borders::ALL).title(title))
        .marker(Marker::Braille)
        .x_bounds([bounds[0].0, bounds[0].1])
        .y_bounds([bounds[1].0, bounds[1].1])
        .paint(move |ctx| {
            for &c in &order {
                if let Some(pts) = sets.get(c) {
                    ctx.draw(&Points {
                        coords: pts,
                        color: color_of(c),
                    });
                }
            }
        })
}

fn traffic(v: &AnalysisView, f: &mut Frame, area: Rect) {
    let (Some(st), Some(pts)) = (v.study(), v.points()) else {
        return;
    };
    let [plots, lower] =
        Layout::vertical([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(area);
    let [left, right] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(plots);
    let sel = v.cluster;
    let color_of = move |c: usize| match sel {
        Some(s) if s != c => Color::DarkGray,
        _ => theme::cluster(c),
    };
    // Dimmed clusters first, so the highlighted one is drawn on top.
    let mut order: Vec<usize> = (0..pts.comm.len()).filter(|&c| Some(c) != sel).collect();
    order.extend(sel);
    let y = if v.pc3 { 2 } else { 1 };
    let (cs, hs) = if v.pc3 {
        (&pts.comm_pc3, &pts.hidden_pc3)
    } else {
        (&pts.comm, &pts.hidden)
    };
    f.render_widget(
        scatter(
            format!(" c~ = C h  ({}) ", axis_label(st, false, v.pc3)),
            cs,
            [pts.comm_bounds[0], pts.comm_bounds[y]],
            color_of,
            order.clone(),
        ),
        left,
    );
    f.render_widget(
        scatter(
            format!(" hidden h  ({}) ", axis_label(st, true, v.pc3)),
            hs,
            [pts.hidden_bounds[0], pts.hidden_bounds[y]],
            color_of,
            order,
        ),
        right,
    );
    let map_w = (st.heat.cols as u16 * 2 + 2).max(30);
    let [table_area, map_area] =
        Layout::horizontal([Constraint::Min(40), Constraint::Length(map_w)]).areas(lower);
    match v.file.as_ref().ok().and_then(|x| x.combat.as_ref()) {
        Some(c) => combat_table(v, c, f, table_area),
        None => cluster_table(v, st, f, table_area),
    }
    heat_map(v, st, f, map_area);
}

fn pct(x: f32) -> String {
    format!("{:.0}%", x * 100.0)
}

fn cluster_table(v: &AnalysisView, st: &Study, f: &mut Frame, area: Rect) {
    let s = &st.silence;
    let header = Row::new(vec![
        "",
        "size",
        "|c~|",
        "silent",
        "brakes",
        "others",
        "listen",
        "emitted at",
    ])
    .style(theme::TITLE);
    let mut rows: Vec<Row> = st
        .clusters
        .iter()
        .map(|c| {
            let cells: Vec<String> = c
                .cells
                .iter()
                .take(3)
                .map(|x| format!("{},{}", x.row, x.col))
                .collect();
            let row = Row::new(vec![
                cluster_letter(c.id).to_string(),
                c.size.to_string(),
                format!("{:.2}", c.mean_norm),
                pct(c.silent_fraction),
                pct(c.emitter_brake_rate),
                pct(c.other_brake_rate),
                pct(c.listener_brake_rate),
                cells.join(" "),
            ]);
            if v.cluster == Some(c.id) {
                row.style(theme::SELECTED)
            } else {
                row.style(Style::new().fg(theme::cluster(c.id)))
            }
        })
        .collect();
    rows.insert(
        0,
        Row::new(vec![
            "all".to_string(),
            st.samples.len().to_string(),
            String::new(),
            pct(s.comm_silent_fraction),
            pct(st.brake_rate),
            String::new(),
            pct(st.listener_brake_rate),
            String::new(),
        ])
        .style(if v.cluster.is_none() {
            theme::SELECTED
        } else {
            Style::new()
        }),
    );
    let widths = [
        Constraint::Length(3),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Min(8),
    ];
    let [t_area, note_area] =
        Layout::vertical([Constraint::Min(3), Constraint::Length(3)]).areas(area);
    f.render_widget(
        Table::new(rows, widths).header(header).block(
            Block::default().borders(Borders::ALL).title(format!(
                " {}: {}, k = {} ",
                v.run, st.label, st.clustering.k
            )),
        ),
        t_area,
    );
    let note = vec![
        Line::from(vec![
            Span::styled("near-silent", theme::TITLE),
            Span::raw(format!(
                " (<{:.0}% of max norm): c~ {}, h {}; around the mean: c~ {}, h {}",
                s.threshold * 100.0,
                pct(s.comm_silent_fraction),
                pct(s.hidden_silent_fraction),
                pct(s.comm_centered_silent_fraction),
                pct(s.hidden_centered_silent_fraction)
            )),
        ]),
        Line::styled(
            "brakes: emitter braked; others: another car braked; listen: listeners braked",
            theme::DIM,
        ),
    ];
    f.render_widget(Paragraph::new(note).wrap(Wrap { trim: true }), note_area);
}

/// Combat's tables: the samples by what the emitter did (the scatter plots' colours) and by
/// its health, with their spread over the c~ clusters.
fn combat_table(
    v: &AnalysisView,
    c: &crate::analysis::combat::CombatAnalysis,
    f: &mut Frame,
    area: Rect,
) {
    let st = &c.main;
    let k = st.clustering.k;
    let mut head = vec!["".to_string(), "n".into(), "share".into(), "|c~|".into()];
    head.extend(["|h|".into(), "shoots".into()]);
    head.extend((0..k).map(|i| cluster_letter(i).to_string()));
    let line = |r: &crate::analysis::combat::GroupRow| {
        let mut cells = vec![
            r.group.clone(),
            r.samples.to_string(),
            pct(r.share),
            format!("{:.2}", r.mean_comm_norm),
            format!("{:.2}", r.mean_hidden_norm),
            pct(r.shoot_rate),
        ];
        cells.extend(
            r.per_cluster
                .iter()
                .map(|&n| pct(n as f32 / r.samples.max(1) as f32)),
        );
        Row::new(cells)
    };
    let mut rows: Vec<Row> = c
        .by_act
        .iter()
        .enumerate()
        .map(|(i, r)| {
            line(r).style(if v.cluster == Some(i) {
                theme::SELECTED
            } else {
                Style::new().fg(theme::cluster(i))
            })
        })
        .collect();
    rows.extend(c.by_health.iter().map(|r| line(r).style(theme::DIM)));
    let mut widths = vec![
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(7),
    ];
    widths.extend((0..k).map(|_| Constraint::Length(4)));
    let [t_area, note_area] =
        Layout::vertical([Constraint::Min(3), Constraint::Length(2)]).areas(area);
    f.render_widget(
        Table::new(rows, widths)
            .header(Row::new(head).style(theme::TITLE))
            .block(Block::default().borders(Borders::ALL).title(format!(
                " {}: {}, {} samples, k = {} ",
                v.run,
                st.label,
                st.samples.len(),
                k
            ))),
        t_area,
    );
    f.render_widget(
        Paragraph::new(Line::styled(
            "points coloured by what the emitter did; A.. share of the row in each c~ cluster",
            theme::DIM,
        ))
        .wrap(Wrap { trim: true }),
        note_area,
    );
}

/// Shade from `lo` (dark) to the colour `hi` by `a` in [0, 1].
fn shade(hi: (u8, u8, u8), a: f32) -> Color {
    let a = a.clamp(0.0, 1.0);
    let mix = |c: u8| (40.0 + (c as f32 - 40.0) * a) as u8;
    Color::Rgb(mix(hi.0), mix(hi.1), mix(hi.2))
}

/// The listening map (attention at a round, or the gate) the view's map kind names.
fn listening_map(v: &AnalysisView) -> Option<&crate::analysis::listening::CellMeans> {
    let l = v.file.as_ref().ok()?.listening.as_ref()?;
    match v.map {
        MapKind::Attention(r) => l.attention.get(r),
        MapKind::GateOpen => l.gate_open.as_ref(),
        _ => None,
    }
}

fn heat_map(v: &AnalysisView, st: &Study, f: &mut Frame, area: Rect) {
    let h = &st.heat;
    let layout: Vec<Vec<char>> = v
        .file
        .as_ref()
        .ok()
        .and_then(|x| x.traffic.as_ref())
        .map(|t| t.layout.iter().map(|r| r.chars().collect()).collect())
        .unwrap_or_default();
    // Values per cell for the chosen map.
    let mut vals: Vec<Option<f32>> = vec![None; h.rows * h.cols];
    let hi = match v.map {
        MapKind::Emitted => {
            let chosen = v.cluster;
            let counts = v.points().and_then(|p| {
                p.emitted
                    .get(chosen.unwrap_or(p.emitted.len().saturating_sub(1)))
            });
            for (val, &n) in vals.iter_mut().zip(counts.into_iter().flatten()) {
                if n > 0 {
                    *val = Some(n as f32);
                }
            }
            chosen.map_or((230, 230, 230), |c| {
                crate::analysis::plots::CLUSTER_RGB[c % crate::analysis::plots::CLUSTER_RGB.len()]
            })
        }
        MapKind::CommNorm => {
            vals.clone_from(&h.mean_norm);
            (90, 140, 255)
        }
        MapKind::Brakes => {
            for (i, v) in vals.iter_mut().enumerate() {
                *v = h.brake_rate(i);
            }
            (255, 70, 70)
        }
        MapKind::Attention(_) | MapKind::GateOpen => {
            if let Some(m) = listening_map(v) {
                vals.clone_from(&m.mean);
                vals.resize(h.rows * h.cols, None);
            }
            if v.map == MapKind::GateOpen {
                (0, 190, 140)
            } else {
                (240, 160, 40)
            }
        }
    };
    let max = vals.iter().flatten().copied().fold(f32::MIN, f32::max);
    let min = vals.iter().flatten().copied().fold(f32::MAX, f32::min);
    let mut lines = Vec::with_capacity(h.rows + 1);
    for r in 0..h.rows {
        let mut spans = Vec::with_capacity(h.cols);
        for c in 0..h.cols {
            let road = layout.get(r).and_then(|l| l.get(c)).copied().unwrap_or('.');
            match vals[r * h.cols + c] {
                Some(x) => {
                    let a = if max > min {
                        (x - min) / (max - min)
                    } else {
                        1.0
                    };
                    // Glyph density as well as colour, so the map reads without colours too.
                    let glyph = ["░░", "▒▒", "▓▓", "██"][((a * 4.0) as usize).min(3)];
                    spans.push(Span::styled(
                        glyph,
                        Style::new().fg(shade(hi, 0.3 + 0.7 * a)),
                    ));
                }
                None if road != '.' => spans.push(Span::styled("··", theme::DIM)),
                None => spans.push(Span::raw("  ")),
            }
        }
        lines.push(Line::from(spans));
    }
    let scale = if max >= min {
        match v.map {
            MapKind::Emitted => format!("{min:.0}..{max:.0} vectors"),
            MapKind::CommNorm => format!("{min:.2}..{max:.2}"),
            MapKind::Brakes | MapKind::GateOpen => {
                format!("{:.0}%..{:.0}%", min * 100.0, max * 100.0)
            }
            MapKind::Attention(_) => format!("{min:.2}..{max:.2} mean weight"),
        }
    } else {
        "no data".into()
    };
    lines.push(Line::styled(scale, theme::DIM));
    let combat = v.file.as_ref().is_ok_and(|x| x.combat.is_some());
    let group = |c: usize| match combat {
        true => crate::analysis::combat::ACTS
            .get(c)
            .map_or(String::new(), |s| s.to_string()),
        false => cluster_letter(c).to_string(),
    };
    let what = match (v.map, v.cluster) {
        (MapKind::Emitted, Some(c)) => format!(" {} {} ", group(c), v.map.title()),
        (MapKind::Emitted, None) => " all c~ emitted at ".to_string(),
        (MapKind::Brakes, _) if combat => " shooting rate per cell ".to_string(),
        (m, _) => format!(" {} ", m.title()),
    };
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(what)),
        area,
    );
}

fn levers(v: &AnalysisView, l: &crate::analysis::levers::LeverStudy, f: &mut Frame, area: Rect) {
    let Some(p) = &v.lever_points else { return };
    let [plot, side] =
        Layout::horizontal([Constraint::Percentage(65), Constraint::Percentage(35)]).areas(area);
    let y = if v.pc3 { 2 } else { 1 };
    let sets = if v.pc3 { &p.by_band_pc3 } else { &p.by_band };
    let r = |i: usize| l.pca.explained_ratio.get(i).map_or(0.0, |x| x * 100.0);
    f.render_widget(
        scatter(
            format!(
                " lever hidden states, PC1 {:.0}% x PC{} {:.0}%, shaded by ID ",
                r(0),
                y + 1,
                r(y)
            ),
            sets,
            [p.bounds[0], p.bounds[y]],
            theme::id_band,
            (0..LEVER_BANDS).collect(),
        ),
        plot,
    );
    let rho = |xs: &[f64]| {
        xs.iter()
            .map(|r| format!("{r:+6.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut lines = vec![
        Line::styled(v.run.to_string(), theme::TITLE),
        Line::raw(format!(
            "{} games, {:.1}% all levers distinct",
            l.games,
            l.success_rate * 100.0
        )),
        Line::raw(format!(
            "{} agents, hidden states of {} dims",
            l.samples.len(),
            l.dims
        )),
        Line::raw(""),
        Line::styled("Spearman rank correlation", theme::TITLE),
        Line::styled("                  PC1    PC2    PC3", theme::DIM),
        Line::raw(format!("with the ID:   {}", rho(&l.spearman_id))),
        Line::raw(format!("with the rank: {}", rho(&l.spearman_rank))),
        Line::raw(""),
        Line::styled("ID bands", theme::TITLE),
    ];
    let band = (p.max_id as usize + 1).div_ceil(LEVER_BANDS);
    for b in 0..LEVER_BANDS {
        lines.push(Line::from(vec![
            Span::styled("██ ", Style::new().fg(theme::id_band(b))),
            Span::raw(format!(
                "IDs {}..{}",
                b * band,
                ((b + 1) * band).min(p.max_id as usize + 1) - 1
            )),
        ]));
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" Fig. 4 ")),
        side,
    );
}
