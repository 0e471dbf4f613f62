//! The Story view: a bAbI test question as its sentence agents (paper section 4.4, Appendix E).
//! One row per agent (its words, its time word, how far each hop moved it, its part in the
//! answer), the question and the answer distribution, and the sentences hidden by the user.

use super::fit::{self, Fit};
use crate::tui::app::App;
use crate::tui::story_view::StoryView;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::Modifier;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table, TableState};

/// Width from which the answers and the legend go beside the sentences rather than under them.
const WIDE: u16 = 120;

pub fn render(app: &App, f: &mut Frame, area: Rect) {
    let Some(v) = &app.story else {
        f.render_widget(
            Paragraph::new(
                "No bAbI run open. Open one from the Runs view (3, then Enter), or start the workbench on a bAbI preset.",
            )
            .block(Block::default().borders(Borders::ALL)),
            area,
        );
        return;
    };
    let [head, main] = Layout::vertical([Constraint::Length(2), Constraint::Min(8)]).areas(area);
    f.render_widget(Paragraph::new(header(v, head.width as usize)), head);
    let wide = main.width >= WIDE;
    let [table, side] = if wide {
        Layout::horizontal([Constraint::Min(60), Constraint::Length(54)]).areas(main)
    } else {
        let n = answer_rows(main.height) as u16;
        Layout::vertical([Constraint::Min(6), Constraint::Length(n + 3)]).areas(main)
    };
    agents_table(app, v, f, table);
    if wide {
        let n = 8;
        let [ans, legend_area] =
            Layout::vertical([Constraint::Length(n as u16 + 3), Constraint::Min(0)]).areas(side);
        answers(v, f, ans, n);
        let w = legend_area.width.saturating_sub(2) as usize;
        let lines: Vec<Line> = legend(&v.model.cfg.hops.to_string())
            .into_iter()
            .map(|l| fit::line(l, w))
            .collect();
        f.render_widget(
            Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" legend ")),
            legend_area,
        );
    } else {
        answers(v, f, side, answer_rows(main.height));
    }
}

/// Answers listed under the sentences in a narrow terminal: 3 at 24 rows, more when taller.
fn answer_rows(height: u16) -> usize {
    (height.saturating_sub(16) as usize / 2).clamp(3, 6)
}

fn header(v: &StoryView, w: usize) -> Vec<Line<'static>> {
    let t = &v.trace;
    let q = &v.data.test[v.index];
    let right = t.predicted == t.answer;
    let l1 = Line::from(vec![
        Span::styled(format!(" {} ", v.summary.task_label()), theme::KEY),
        Span::raw(format!("  {}  {}", v.summary.model, v.source)),
    ]);
    let l2 = Line::from(vec![
        Span::raw(format!(
            " test question {}/{}  (task {}, story {})  ",
            v.index + 1,
            v.n_questions(),
            q.task,
            v.story_number(v.index)
        )),
        if right {
            Span::styled("answered right", theme::OK)
        } else {
            Span::styled("answered wrong", theme::BAD)
        },
        Span::styled(
            if t.n_hidden() > 0 {
                format!("  {} hidden (x restores)", t.n_hidden())
            } else {
                String::new()
            },
            theme::WARN,
        ),
    ]);
    vec![fit::line(l1, w), fit::line(l2, w)]
}

fn agents_table(app: &App, v: &StoryView, f: &mut Frame, area: Rect) {
    let t = &v.trace;
    let k = v.model.cfg.hops;
    let mut header: Vec<Fit> = ["", "#", "t", "sentence (one agent each)"]
        .map(Fit::from)
        .into();
    header.extend((1..=k).map(|i| Fit::Text(format!("Δh{i}"))));
    header.extend(["D·h", "share"].map(Fit::from));
    let mut widths = vec![
        Constraint::Length(2),
        Constraint::Length(3),
        Constraint::Length(3),
        Constraint::Min(16),
    ];
    widths.extend((0..k).map(|_| Constraint::Length(5)));
    widths.extend([Constraint::Length(6), Constraint::Length(5)]);
    // A narrow table drops the share, then the time word, before it cuts the sentences.
    let inner = area.width.saturating_sub(2);
    let keep = fit::keep_columns(inner, &widths, &[5 + k, 2]);
    let widths = fit::pick(&widths, &keep);
    let head = Row::new(fit::row(&fit::pick(&header, &keep), inner, &widths)).style(theme::TITLE);
    let rows: Vec<Row> = t
        .agents
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let mark = format!(
                "{}{}",
                if a.hidden { "x" } else { " " },
                if a.supporting { "*" } else { " " }
            );
            let mut cells = vec![
                Fit::Text(mark),
                Fit::Text((a.statement + 1).to_string()),
                Fit::Text(a.time.to_string()),
                Fit::Text(a.words.clone()),
            ];
            if a.hidden {
                cells.extend((0..k + 2).map(|_| Fit::from("-")));
            } else {
                cells.extend(a.moved.iter().map(|&m| Fit::Num(m as f64, 2)));
                cells.push(Fit::Num(a.contribution as f64, 2));
                // Rounded to 0, a share is 0 % whatever its sign.
                let pct = (100.0 * a.share).round();
                cells.push(Fit::Text(format!("{:.0}%", pct + 0.0)));
            }
            let row = Row::new(fit::row(&fit::pick(&cells, &keep), inner, &widths));
            if i == v.selected {
                row.style(theme::SELECTED)
            } else if a.hidden {
                row.style(theme::DIM.add_modifier(Modifier::CROSSED_OUT))
            } else if a.supporting {
                row.style(theme::WARN)
            } else {
                row
            }
        })
        .collect();
    let title = format!(
        " {} sentence agents{} · D·h: part of the logit of `{}` ",
        t.agents.len(),
        if t.n_hidden() > 0 {
            format!(" ({} hidden)", t.n_hidden())
        } else {
            String::new()
        },
        v.word(t.predicted)
    );
    let mut state = TableState::default().with_selected(Some(v.selected));
    f.render_stateful_widget(
        Table::new(rows, widths).header(head).block(
            Block::default()
                .borders(Borders::ALL)
                .title(fit::text(&title, inner as usize)),
        ),
        area,
        &mut state,
    );
    app.hits.borrow_mut().list = Some((super::table_rows(area), state.offset()));
}

/// The question and the `n` most probable answers, the true one marked (and added below them
/// with its rank when it is not among them).
fn answers(v: &StoryView, f: &mut Frame, area: Rect, n: usize) {
    let t = &v.trace;
    let w = area.width.saturating_sub(2) as usize;
    let mut lines = vec![Line::from(vec![
        Span::styled("Q ", theme::DIM),
        Span::styled(format!("{}?", t.question), theme::TITLE),
        Span::styled("  true answer ", theme::DIM),
        Span::raw(v.word(t.answer).to_string()),
    ])];
    let name_w = t
        .ranked
        .iter()
        .take(n)
        .chain(std::iter::once(&t.answer))
        .map(|&a| v.word(a).chars().count())
        .max()
        .unwrap_or(4)
        .min(16);
    let bar_w = w.saturating_sub(name_w + 17).min(20);
    let line = |a: u32, rank: Option<usize>| {
        let p = t.probs[a as usize];
        let filled = (p * bar_w as f32).round() as usize;
        let mut spans = vec![
            Span::raw(format!(" {:<name_w$} ", fit::text(v.word(a), name_w))),
            Span::raw(format!("{} ", prob(p))),
            Span::styled("█".repeat(filled), theme::OK),
            Span::styled("·".repeat(bar_w - filled.min(bar_w)), theme::DIM),
        ];
        if let Some(r) = rank {
            spans.push(Span::styled(format!(" rank {r}"), theme::DIM));
        }
        if a == t.answer {
            spans.push(Span::styled(" ✓", theme::OK));
        }
        fit::line(Line::from(spans), w)
    };
    for &a in t.ranked.iter().take(n) {
        lines.push(line(a, None));
    }
    if t.rank(t.answer) > n {
        lines.push(line(t.answer, Some(t.rank(t.answer))));
    }
    let title = format!(
        " answer: {} (logit {:.2} = bias {:.2} + Σ D·h) ",
        v.word(t.predicted),
        t.logit,
        t.bias
    );
    let lines: Vec<Line> = lines.into_iter().map(|l| fit::line(l, w)).collect();
    f.render_widget(
        Paragraph::new(lines).block(
            Block::default()
                .borders(Borders::ALL)
                .title(fit::text(&title, w)),
        ),
        area,
    );
}

/// A probability in 5 characters: 3 decimals, or the power of ten of a smaller one (`3e-7`),
/// so that hiding a sentence visibly moves even the unlikely answers.
fn prob(p: f32) -> String {
    if p >= 0.0005 || p == 0.0 {
        format!("{p:.3}")
    } else {
        format!("{p:>5.0e}")
    }
}

/// What every mark and column of the view means (beside the table, and in the help).
pub fn legend(hops: &str) -> Vec<Line<'static>> {
    let e: Vec<(String, &str)> = vec![
        ("*".into(), "a supporting fact of the question (data)"),
        ("x".into(), "hidden by you: left out as padding is"),
        ("#".into(), "the statement's number in its story"),
        ("t".into(), "its time word (1: the last statement)"),
        (
            format!("Δh1-{hops}"),
            "||h^k_j - h^(k-1)_j||: how far hop k moved",
        ),
        ("".into(), "the agent's state"),
        ("D·h".into(), "(D h^K_j)[a]: the agent's part of the logit"),
        ("".into(), "of the model's answer a (logit = b + Σ D·h)"),
        ("share".into(), "its D·h over the sum of the shown agents'"),
        ("✓".into(), "the true answer (the data's)"),
    ];
    e.into_iter()
        .map(|(g, m)| {
            Line::from(vec![
                Span::styled(format!("{g:>6}"), theme::TITLE),
                Span::styled(format!("  {m}"), theme::DIM),
            ])
        })
        .collect()
}
