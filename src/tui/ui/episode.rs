//! The episode view: step through an episode by hand, inspect every agent, take the wheel.

use super::fit::{self, Fit};
use super::grid;
use super::listen;
use crate::tui::app::App;
use crate::tui::player::agent_number;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Cell, Paragraph, Row, Table, TableState};

pub fn render(app: &App, f: &mut Frame, area: Rect) {
    let Some(p) = &app.player else {
        f.render_widget(
            Paragraph::new(
                "No policy loaded. Open a saved run from the Runs view (press 3, then Enter).",
            )
            .block(Block::default().borders(Borders::ALL)),
            area,
        );
        return;
    };
    let rec = &p.record;
    let Some(fr) = rec.frames.get(p.frame) else {
        return;
    };
    let tg = fr.text_grid();
    let gw = (tg.width as u16 + 2).clamp(30, 60);
    let [left, right] =
        Layout::horizontal([Constraint::Length(gw), Constraint::Min(30)]).areas(area);
    // Selected agent: outline its vision window and the agents it hears.
    let scene = &p.scene;
    let sel = fr.agents.get(p.selected);
    let mut outline = Vec::new();
    let mut heard = Vec::new();
    if let Some(a) = sel
        && let Some(pos) = a.pos
    {
        let v = scene.map.map_or(0, |m| m.vision);
        outline = grid::window(scene, pos, v);
        for other in &fr.agents {
            if a.hears.contains(&other.slot)
                && let Some(op) = other.pos
            {
                heard.extend(grid::window(scene, op, 0));
            }
        }
        if let Some(r) = p.trainer.model.spec.cfg.comm_range {
            heard.extend(grid::window(scene, pos, r as i32));
        }
    }
    let flash = app.tick % 4 < 2 && grid::has_collision(fr);
    // Targeted attention shades the agents the selected one attends to; a closed gate dims.
    let round = sel.and_then(|a| listen::round(a, p.round));
    let marks = listen::marks(scene, fr, sel, round.unwrap_or(0));
    let mut lines = grid::lines_marked(&tg, flash, &outline, &heard, &marks);
    lines.push(Line::raw(""));
    let last = rec.frames.len() - 1;
    lines.push(Line::raw(format!(
        "step {}/{last}  seed {}  {}",
        fr.t,
        p.seed,
        if p.playing { "playing" } else { "paused" }
    )));
    let forced: Vec<String> = p
        .overrides
        .iter()
        .map(|&(t, _, s, a)| format!("t{t}:#{}={}", agent_number(s), p.action_name(a)))
        .collect();
    if !forced.is_empty() {
        lines.push(Line::styled(
            format!("forced: {}", forced.join(" ")),
            theme::WARN,
        ));
    }
    // The listing ends in `…` when it is wider than the panel (heaviest weights first).
    let inner_w = left.width.saturating_sub(2) as usize;
    lines.extend(
        listen::lines(fr, sel, round.unwrap_or(0))
            .into_iter()
            .map(|l| fit::line(l, inner_w)),
    );
    if p.frame == last {
        lines.push(Line::styled(
            format!(
                "end: {}  reward {:.3}",
                if rec.success { "success" } else { "failure" },
                rec.total_reward
            ),
            if rec.success { theme::OK } else { theme::BAD },
        ));
    }
    let (has_att, has_gate) = listen::has(fr);
    let legend = listen::legend(has_att, has_gate);
    if !legend.is_empty()
        && lines.len() + 1 + legend.len() <= left.height.saturating_sub(2) as usize
    {
        lines.push(Line::raw(""));
        lines.extend(legend.into_iter().map(|l| fit::line(l, inner_w)));
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(fit::text(
            &format!(" {} ", p.source),
            left.width.saturating_sub(2) as usize,
        ))),
        left,
    );
    // Agent table.
    let names = &scene.action_names;
    // The task's own columns (combat: hp, cd, target), named by the first agent that has them.
    let extra: Vec<String> = fr
        .agents
        .iter()
        .find(|a| !a.columns.is_empty())
        .map(|a| a.columns.iter().map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    let e = extra.len();
    let mut header: Vec<Fit> = ["#", "who", "pos"].map(Fit::from).into();
    header.extend(extra.iter().map(|k| Fit::from(k.as_str())));
    header.extend(["P(action)", "act"].map(Fit::from));
    // A targeted-attention model's weight from the selected agent to each row's, a gated
    // model's gate draw, beside the action they go with.
    let (has_att, has_gate) = listen::has(fr);
    let l = has_att as usize + has_gate as usize;
    if has_att {
        header.push(Fit::from("att"));
    }
    if has_gate {
        header.push(Fit::from("gate"));
    }
    header.extend(["b(s)", "|c|", "hears"].map(Fit::from));
    let mut widths = vec![
        Constraint::Length(4),
        Constraint::Length(10),
        Constraint::Length(6),
    ];
    widths.extend(
        extra
            .iter()
            .map(|k| Constraint::Length((k.len() as u16).max(3) + 3)),
    );
    // With the task's own columns beside it, the action distribution gets less room (combat's
    // 15 actions are cut with an ellipsis, the chosen one is in `act`).
    let probs_max = if e > 0 { 20 } else { 40 };
    widths.extend([
        Constraint::Length((5 * names.len() as u16).clamp(10, probs_max)),
        Constraint::Length(6),
    ]);
    widths.extend((0..l).map(|_| Constraint::Length(5)));
    widths.extend([
        Constraint::Length(7),
        Constraint::Length(6),
        Constraint::Length(5),
    ]);
    let [table_area, info] =
        Layout::vertical([Constraint::Min(5), Constraint::Length(4)]).areas(right);
    // A narrow table drops hears, |c|, who, pos and the task's own columns (in that order), and
    // fits its cells to the widths it gets (fewer decimals, then `…`), never cutting one
    // silently.
    let inner = table_area.width.saturating_sub(2);
    let mut drop_order = vec![7 + e + l, 6 + e + l, 1, 2];
    drop_order.extend((3..3 + e).rev());
    let keep = fit::keep_columns(inner, &widths, &drop_order);
    let widths = fit::pick(&widths, &keep);
    let header = Row::new(fit::row(&fit::pick(&header, &keep), inner, &widths)).style(theme::TITLE);
    let rows: Vec<Row> = fr
        .agents
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let probs = a.probs.first().map_or(Fit::Text(String::new()), |p| {
                Fit::Nums(p.iter().map(|&x| x as f64).collect(), 2)
            });
            let act = a
                .action
                .first()
                .map(|&x| {
                    names
                        .get(x as usize)
                        .cloned()
                        .unwrap_or_else(|| x.to_string())
                })
                .unwrap_or_default();
            let pos = a
                .pos
                .map(|(y, x)| format!("{y},{x}"))
                .unwrap_or_else(|| "-".into());
            let mut cells = vec![
                Fit::Text(agent_number(a.slot).to_string()),
                Fit::Text(if a.alive {
                    a.label.clone()
                } else {
                    "(absent)".into()
                }),
                Fit::Text(pos),
            ];
            cells.extend(extra.iter().map(|k| {
                let v = a.columns.iter().find(|(n, _)| n == k);
                Fit::Text(v.map_or(String::new(), |(_, v)| v.clone()))
            }));
            cells.extend([probs, Fit::Text(act)]);
            if has_att {
                let w = sel
                    .zip(round)
                    .and_then(|(s, r)| listen::weight(s, r, a.slot));
                cells.push(w.map_or(Fit::from("-"), |w| Fit::Num(w as f64, 2)));
            }
            if has_gate {
                cells.push(Fit::from(match a.gate {
                    Some(true) => "open",
                    Some(false) => "shut",
                    None => "-",
                }));
            }
            cells.extend([
                Fit::Num(a.baseline as f64, 3),
                Fit::Num(a.comm_norm as f64, 2),
                Fit::Text(a.hears.len().to_string()),
            ]);
            let row = Row::new(
                fit::row(&fit::pick(&cells, &keep), inner, &widths)
                    .into_iter()
                    .map(Cell::from),
            );
            if i == p.selected {
                row.style(theme::SELECTED)
            } else if !a.alive {
                row.style(theme::DIM)
            } else {
                row
            }
        })
        .collect();
    // The table scrolls to keep the selected agent on screen (hard traffic has 20).
    let mut state = TableState::default().with_selected(Some(p.selected));
    f.render_stateful_widget(
        Table::new(rows, widths).header(header).block(
            Block::default()
                .borders(Borders::ALL)
                .title(format!(" agents at step {} ", fr.t)),
        ),
        table_area,
        &mut state,
    );
    app.hits.borrow_mut().list = Some((super::table_rows(table_area), state.offset()));
    let reward: f32 = fr.rewards.iter().sum();
    let info_lines = vec![
        Line::raw(format!(
            "reward: step {reward:.3}  episode {:.3}",
            rec.total_reward
        )),
        Line::from(vec![
            Span::styled("take the wheel: ", theme::DIM),
            Span::styled("[ ]", theme::KEY),
            Span::styled(" pick ", theme::DIM),
            Span::styled(format!(" {} ", p.action_name(p.pick)), theme::SELECTED),
            Span::styled(" Enter", theme::KEY),
            Span::styled(
                format!(
                    " forces it for agent {} here",
                    sel.map_or(0, |a| agent_number(a.slot))
                ),
                theme::DIM,
            ),
        ]),
    ];
    let w = info.width.saturating_sub(2) as usize;
    let info_lines: Vec<Line> = info_lines.into_iter().map(|l| fit::line(l, w)).collect();
    f.render_widget(
        Paragraph::new(info_lines).block(Block::default().borders(Borders::ALL)),
        info,
    );
}
