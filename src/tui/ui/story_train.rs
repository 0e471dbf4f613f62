//! The Train view of an open bAbI run: its curves per epoch (training and validation error,
//! the cross-entropy per question of both), the best epoch, the test error, and per task the
//! validation error of a joint run. bAbI trains from the command line (`commnet train`); the
//! workbench reads its record.

use super::fit;
use crate::train::babi::BabiMetrics;
use crate::tui::story_view::StoryView;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::{
    Axis, Block, Borders, Chart, Dataset, GraphType, LegendPosition, Paragraph,
};

pub fn render(v: &StoryView, f: &mut Frame, area: Rect) {
    let m = &v.summary.metrics;
    let [head, charts] = Layout::vertical([Constraint::Length(2), Constraint::Min(8)]).areas(area);
    let w = head.width as usize;
    let last = m.last();
    let best = v.summary.best_valid().map_or("-".into(), |(e, ep)| {
        format!("{:.1} % (epoch {ep})", 100.0 * e)
    });
    let test = v
        .summary
        .test_error
        .map_or("not yet tested".into(), |e| format!("{:.1} %", 100.0 * e));
    let l1 = Line::from(vec![
        ratatui::text::Span::styled(format!(" {} ", v.summary.task_label()), theme::KEY),
        ratatui::text::Span::raw(format!("  {}  {}", v.summary.model, v.source)),
    ]);
    let l2 = format!(
        " epochs {}  best validation error {best}  test error {test}  {}",
        m.len(),
        last.map_or(
            "train it: commnet train --preset NAME --babi-dir DIR".into(),
            |l| {
                format!(
                    "{:.0} questions/s  wall {:.0} s",
                    l.questions_per_s, l.wall_s
                )
            }
        )
    );
    f.render_widget(
        Paragraph::new(vec![fit::line(l1, w), Line::raw(fit::text(&l2, w))]),
        head,
    );
    let tasks = last.map_or(0, |l| l.valid_task_error.len());
    let [left, right] = if tasks > 1 && charts.width >= 100 {
        Layout::horizontal([Constraint::Min(60), Constraint::Length(26)]).areas(charts)
    } else {
        [charts, Rect::default()]
    };
    let [a, b] =
        Layout::vertical([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(left);
    let pts = |g: fn(&BabiMetrics) -> f64| -> Vec<(f64, f64)> {
        m.iter().map(|x| (x.epoch as f64, g(x))).collect()
    };
    let (te, ve) = (
        pts(|x| 100.0 * x.train_error),
        pts(|x| 100.0 * x.valid_error),
    );
    let (tl, vl) = (pts(|x| x.train_loss), pts(|x| x.valid_loss));
    let title = last.map_or(" error (%) per epoch (no epoch yet) ".into(), |l| {
        format!(
            " error (%): training {:.1}  validation {:.1} ",
            100.0 * l.train_error,
            100.0 * l.valid_error
        )
    });
    chart(f, a, title, &te, &ve, 1);
    let title = last.map_or(" cross-entropy per question ".into(), |l| {
        format!(
            " cross-entropy per question: training {:.3}  validation {:.3} ",
            l.train_loss, l.valid_loss
        )
    });
    chart(f, b, title, &tl, &vl, 3);
    if let Some(l) = last.filter(|_| right.width > 0) {
        let mut lines = vec![Line::styled("task  valid. error", theme::TITLE)];
        let mut by_task: Vec<(usize, f64)> = l
            .valid_task_error
            .iter()
            .filter_map(|(t, e)| Some((t.parse().ok()?, *e)))
            .collect();
        by_task.sort_by_key(|x| x.0);
        for (t, e) in by_task {
            let style = if e > 0.05 { theme::BAD } else { Style::new() };
            lines.push(Line::styled(format!("{t:>4}  {:>8.1} %", 100.0 * e), style));
        }
        f.render_widget(
            Paragraph::new(lines).block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" per task (> 5 %: failed) "),
            ),
            right,
        );
    }
}

/// Training (blue) and validation (orange) series over the epochs, y labelled with `d` decimals.
fn chart(
    f: &mut Frame,
    area: Rect,
    title: String,
    train: &[(f64, f64)],
    valid: &[(f64, f64)],
    d: usize,
) {
    let n = train.len().max(2) as f64;
    let hi = train
        .iter()
        .chain(valid)
        .map(|p| p.1)
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.1;
    let ds = |name: &'static str, data, c: Color| {
        Dataset::default()
            .name(name)
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(c))
            .data(data)
    };
    f.render_widget(
        Chart::new(vec![
            ds("training", train, theme::series(1)),
            ds("validation", valid, theme::series(0)),
        ])
        .block(Block::default().borders(Borders::ALL).title(title))
        .legend_position(Some(LegendPosition::TopRight))
        .hidden_legend_constraints((Constraint::Percentage(60), Constraint::Percentage(80)))
        .x_axis(
            Axis::default()
                .bounds([1.0, n])
                .labels(vec![Line::raw("1"), Line::raw(format!("{}", n as usize))])
                .style(theme::DIM),
        )
        .y_axis(
            Axis::default()
                .bounds([0.0, hi])
                .labels(vec![Line::raw("0"), Line::raw(format!("{hi:.d$}"))])
                .style(theme::DIM),
        ),
        area,
    );
}
