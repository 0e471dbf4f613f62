//! The runs view: every saved run, broken ones included, and an overlay of marked runs' curves.

use super::fit::{self, Fit};
use crate::tui::app::App;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::Style;
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::{
    Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph, Row, Table, TableState,
};

pub fn render(app: &App, f: &mut Frame, area: Rect) {
    let [list, lower] = if app.compare {
        Layout::vertical([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(area)
    } else {
        [area, Rect::default()]
    };
    // The sort column is marked with its direction.
    let header = [
        "", "run", "task", "model", "module", "status", "epochs", "best", "an.", "date",
    ]
    .map(|h| {
        Fit::Text(if h == app.run_sort.header() {
            format!("{h}{}", if app.sort_desc { "▼" } else { "▲" })
        } else {
            h.to_string()
        })
    });
    let shown = app.visible_runs();
    let widths = [
        Constraint::Length(1),
        Constraint::Length(34),
        Constraint::Length(8),
        Constraint::Length(15),
        Constraint::Length(6),
        Constraint::Length(9),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(3),
        Constraint::Min(16),
    ];
    // A narrow list drops the analysis mark, the module, the date and the model (in that
    // order) before it cuts a run's name; cells are fitted to their columns (`…` where text
    // is cut, fewer decimals for a score).
    let inner = list.width.saturating_sub(2);
    let keep = fit::keep_columns(inner, &widths, &[8, 4, 9, 3]);
    let widths = fit::pick(&widths, &keep);
    let fitted = |cells: Vec<Fit>| Row::new(fit::row(&fit::pick(&cells, &keep), inner, &widths));
    let header = fitted(header.to_vec()).style(theme::TITLE);
    let rows: Vec<Row> = shown
        .iter()
        .map(|&i| (i, &app.runs[i]))
        .map(|(i, r)| {
            let mark = if app.marked.contains(&r.listing.id) {
                "*"
            } else {
                " "
            };
            let row = match &r.listing.summary {
                Ok(s) => {
                    let g = |p: &str| {
                        s.config
                            .pointer(p)
                            .and_then(|v| v.as_str())
                            .unwrap_or("?")
                            .to_string()
                    };
                    let status = if s.damage.is_some() {
                        "damaged".to_string()
                    } else {
                        s.state_label().to_string()
                    };
                    let date = s
                        .status
                        .as_ref()
                        .map_or(s.modified_unix, |x| x.updated_unix);
                    // A bAbI run: its task(s), CommNet or Independent, and its error in %.
                    let (task, kind, best) = match &r.babi {
                        Some(b) => (
                            b.task_label(),
                            b.model.to_string(),
                            b.error().map_or(Fit::from("-"), |(e, _)| {
                                format!("{:.1}%", 100.0 * e).into()
                            }),
                        ),
                        None => (
                            g("/task/name"),
                            g("/model/kind"),
                            r.best.map_or(Fit::from("-"), |b| Fit::Num(b, 3)),
                        ),
                    };
                    fitted(vec![
                        mark.into(),
                        r.listing.id.clone().into(),
                        task.into(),
                        kind.into(),
                        g("/model/module").into(),
                        status.into(),
                        s.epochs.to_string().into(),
                        best,
                        if r.has_analysis { "yes" } else { "" }.into(),
                        date_string(date).into(),
                    ])
                }
                Err(_) => fitted(vec![
                    mark.into(),
                    r.listing.id.clone().into(),
                    "BROKEN".into(),
                ])
                .style(theme::BAD),
            };
            if i == app.run_sel {
                row.style(theme::SELECTED)
            } else {
                row
            }
        })
        .collect();
    let title = if app.confirm_delete {
        format!(
            " delete {}? y / n ",
            app.runs
                .get(app.run_sel)
                .map_or("", |r| r.listing.id.as_str())
        )
    } else {
        let filter = if app.run_filter.is_empty() && !app.filter_edit {
            String::new()
        } else {
            format!(
                " filter /{}{} ({} shown)",
                app.run_filter,
                if app.filter_edit { "_" } else { "" },
                shown.len()
            )
        };
        format!(
            " saved runs in {} ({}){filter} ",
            app.dir.display(),
            app.runs.len()
        )
    };
    if app.runs.is_empty() {
        f.render_widget(
            Paragraph::new("No saved runs yet. Train one in the Train view (1, then t).")
                .block(Block::default().borders(Borders::ALL).title(title)),
            list,
        );
    } else {
        // The selected run's problem in full, on the table's bottom border (a row's columns are
        // too narrow for it).
        let problem = app
            .runs
            .get(app.run_sel)
            .and_then(|r| match &r.listing.summary {
                Err(e) => Some(format!(" broken: {e} ")),
                Ok(s) => s.damage.as_ref().map(|d| format!(" damaged: {d} ")),
            });
        // A selected bAbI run's errors in full (the list's `best` column has one of them).
        let babi = app
            .runs
            .get(app.run_sel)
            .and_then(|r| r.babi.as_ref())
            .map(|b| {
                let test = b
                    .test_error
                    .map_or("not tested yet".into(), |e| format!("{:.1} %", 100.0 * e));
                let valid = b.best_valid().map_or("-".into(), |(e, ep)| {
                    format!("{:.1} % (epoch {ep})", 100.0 * e)
                });
                format!(
                    " {} {}: test error {test}, best validation error {valid}; Enter opens its stories ",
                    b.task_label(),
                    b.model
                )
            });
        // The table scrolls to keep the selected run on screen.
        let mut state =
            TableState::default().with_selected(shown.iter().position(|&i| i == app.run_sel));
        f.render_stateful_widget(
            Table::new(rows, widths).header(header).block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(title)
                    .title_bottom(match (problem, babi) {
                        (Some(p), _) => Line::styled(fit::text(&p, inner as usize), theme::BAD),
                        (None, b) => Line::styled(
                            fit::text(&b.unwrap_or_default(), inner as usize),
                            theme::DIM,
                        ),
                    })
                    .border_style(if app.confirm_delete {
                        theme::BAD
                    } else {
                        Style::new()
                    }),
            ),
            list,
            &mut state,
        );
        app.hits.borrow_mut().list = Some((super::table_rows(list), state.offset()));
    }
    if app.compare {
        let series: Vec<(String, Vec<(f64, f64)>)> = app
            .runs
            .iter()
            .filter(|r| {
                app.marked.contains(&r.listing.id)
                    || app.marked.is_empty()
                        && app
                            .runs
                            .get(app.run_sel)
                            .is_some_and(|s| s.listing.id == r.listing.id)
            })
            .map(|r| {
                (
                    r.listing.id.clone(),
                    r.metrics
                        .iter()
                        .map(|m| (m.epoch as f64, m.score))
                        .collect(),
                )
            })
            .collect();
        let max_x = series
            .iter()
            .flat_map(|s| s.1.iter().map(|p| p.0))
            .fold(2.0, f64::max);
        let ds: Vec<Dataset> = series
            .iter()
            .enumerate()
            .map(|(i, (name, d))| {
                Dataset::default()
                    .name(name.clone())
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::new().fg(theme::series(i)))
                    .data(d)
            })
            .collect();
        f.render_widget(
            Chart::new(ds)
                .block(
                    Block::default()
                        .borders(Borders::ALL)
                        .title(" score per epoch (marked runs; space marks) "),
                )
                .x_axis(Axis::default().bounds([1.0, max_x]).labels(vec![
                    Line::raw("1"),
                    Line::raw(format!("{}", max_x as usize)),
                ]))
                .y_axis(
                    Axis::default()
                        .bounds([0.0, 1.0])
                        .labels(vec![Line::raw("0"), Line::raw("1")]),
                ),
            lower,
        );
    }
}

/// UTC date and time of a Unix timestamp (civil-from-days, no time crate needed).
fn date_string(t: u64) -> String {
    let days = (t / 86_400) as i64;
    let secs = t % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}",
        secs / 3600,
        (secs / 60) % 60
    )
}
