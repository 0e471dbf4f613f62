//! The train view: the live episode, the training curves, the status line and progress gauge.

use super::{fit, grid, legend, listen};
use crate::tui::app::App;
use crate::tui::player::agent_number;
use crate::tui::theme;
use crate::tui::worker::WorkerState;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{
    Axis, Block, Borders, Chart, Dataset, Gauge, GraphType, LegendPosition, Paragraph,
};

pub fn render(app: &App, f: &mut Frame, area: Rect) {
    // An open bAbI run, no training under way: its record.
    if let (None, Some(v)) = (&app.snapshot, &app.story) {
        return super::story_train::render(v, f, area);
    }
    let Some(s) = &app.snapshot else {
        f.render_widget(
            Paragraph::new("building the model...").block(Block::default().borders(Borders::ALL)),
            area,
        );
        return;
    };
    if let WorkerState::Failed(msg) = &s.state {
        f.render_widget(
            Paragraph::new(vec![
                Line::styled("training failed", theme::BAD),
                Line::raw(msg.clone()),
            ])
            .block(Block::default().borders(Borders::ALL)),
            area,
        );
        return;
    }
    let offer = app
        .resume_offer
        .as_deref()
        .filter(|_| s.state == WorkerState::Ready);
    let [head, main, gauge] = Layout::vertical([
        Constraint::Length(2 + offer.is_some() as u16),
        Constraint::Min(8),
        Constraint::Length(1),
    ])
    .areas(area);
    // Status line.
    let state = match &s.state {
        WorkerState::Ready => Span::styled(" READY: press t to start training ", theme::KEY),
        WorkerState::Running => {
            Span::styled(" TRAINING ", Style::new().fg(Color::Black).bg(Color::Green))
        }
        WorkerState::Paused => {
            Span::styled(" PAUSED ", Style::new().fg(Color::Black).bg(Color::Yellow))
        }
        WorkerState::Finished => {
            Span::styled(" FINISHED ", Style::new().fg(Color::Black).bg(Color::Cyan))
        }
        WorkerState::Stopped => Span::styled(" STOPPED ", theme::WARN),
        WorkerState::Failed(_) => Span::styled(" FAILED ", theme::BAD),
    };
    let progress = crate::tui::app::progress(s);
    let remaining = match app.remaining_s() {
        Some((r, true)) => format!("~{} (estimating)", hms(r)),
        Some((r, false)) => hms(r),
        None if s.state == WorkerState::Running => "estimating".into(),
        None => "-".into(),
    };
    let line1 = Line::from(vec![
        state,
        Span::raw(format!("  {}  ", s.title)),
        Span::styled(s.paper_cell.clone(), theme::DIM),
        Span::raw(format!(
            "  run: {}",
            s.run_id.as_deref().unwrap_or("(created on start)")
        )),
    ]);
    // Most wanted first, so an 80-column terminal still shows the clock and the ETA.
    let line2 = format!(
        " epoch {}/{}  update {}/{}  elapsed {}  remaining {}  {:.0} episodes/s  {:.0} agent-steps/s  {} updates in all",
        (s.epoch + 1).min(s.epochs.max(1)),
        s.epochs,
        s.update_in_epoch,
        s.updates_per_epoch,
        hms(app.elapsed_s()),
        remaining,
        s.episodes_per_s,
        s.agent_steps_per_s,
        s.updates,
    );
    let w = head.width as usize;
    let mut head_lines = vec![fit::line(line1, w), Line::raw(fit::text(&line2, w))];
    if let Some(id) = offer {
        head_lines.push(fit::line(
            Line::from(vec![
                Span::styled(" r ", theme::KEY),
                Span::styled(format!(" resumes the unfinished run {id}"), theme::WARN),
                Span::styled(" (t starts a new one)", theme::DIM),
            ]),
            w,
        ));
    }
    f.render_widget(Paragraph::new(head_lines), head);
    f.render_widget(
        Gauge::default()
            .gauge_style(Style::new().fg(Color::Cyan))
            .ratio(progress.clamp(0.0, 1.0))
            .label(format!("{:.1}%", progress * 100.0)),
        gauge,
    );
    // Live episode on the left, curves on the right.
    let live = app
        .live
        .as_deref()
        .and_then(|r| Some((&r.scene, r.episodes.first()?)));
    let gw = live.and_then(|(_, e)| e.frames.first()).map_or(30, |fr| {
        fr.grid.first().map_or(30, |r| r.chars().count()) as u16 + 2
    });
    // The grid takes its own width (combat's 15 x 15 map is 77 columns), leaving the charts at
    // least 30 where the terminal is wide enough.
    let widest = main.width.saturating_sub(30).max(60);
    let [left, right] = Layout::horizontal([
        // Wide enough for the legend and the metrics' explanation where there is room.
        Constraint::Length(gw.clamp(if main.width >= 110 { 44 } else { 30 }, widest)),
        Constraint::Min(30),
    ])
    .areas(main);
    match live {
        Some((scene, ep)) if !ep.frames.is_empty() => {
            let k = app.anim_frame.min(ep.frames.len() - 1);
            let fr = &ep.frames[k];
            let flash = app.tick % 4 < 2 && grid::has_collision(fr);
            // The selected car (up/down) gets its vision window outlined.
            let alive: Vec<_> = fr.agents.iter().filter(|a| a.alive).collect();
            let mut outline = Vec::new();
            let mut who = String::new();
            let sel = (!alive.is_empty()).then(|| alive[app.train_sel % alive.len()]);
            if let Some(a) = sel {
                if let Some(pos) = a.pos {
                    outline = grid::window(scene, pos, scene.map.map_or(0, |m| m.vision));
                }
                who = format!("selected: agent {} {}", agent_number(a.slot), a.label);
            }
            // The selected agent's attention (its last round) and the closed gates, as the
            // Episode view draws them.
            let round = sel.and_then(|a| listen::round(a, usize::MAX)).unwrap_or(0);
            let marks = listen::marks(scene, fr, sel, round);
            let mut lines = grid::lines_marked(&fr.text_grid(), flash, &outline, &[], &marks);
            lines.push(Line::raw(""));
            // The last frame shows the outcome and has no agents of its own: count the ones
            // that played.
            let players = if fr.agents.is_empty() {
                ep.frames[..k]
                    .iter()
                    .rev()
                    .find(|f| !f.agents.is_empty())
                    .map_or(0, |f| f.agents.iter().filter(|a| a.alive).count())
            } else {
                alive.len()
            };
            lines.push(Line::styled(
                format!(
                    "step {}/{}  agents {players}  speed x{}",
                    fr.t,
                    ep.frames.len() - 1,
                    app.anim_speed
                ),
                theme::DIM,
            ));
            if !who.is_empty() {
                lines.push(Line::styled(who, theme::WARN));
            }
            lines.extend(listen::lines(fr, sel, round));
            lines.push(Line::styled(
                if ep.success {
                    "episode: success".to_string()
                } else {
                    "episode: failure".to_string()
                },
                if ep.success { theme::OK } else { theme::BAD },
            ));
            // The room under the grid: what the numbers mean, then what the glyphs mean.
            let room = left.height.saturating_sub(2) as usize;
            let explain = metrics_explained(s.task);
            if lines.len() + 1 + explain.len() <= room {
                lines.push(Line::raw(""));
                lines.extend(explain);
            }
            let mut legend = legend::lines(s.task, scene.map.is_some());
            let (att, gate) = listen::has(fr);
            legend.extend(listen::legend(att, gate));
            if lines.len() + 1 + legend.len() <= room {
                lines.push(Line::raw(""));
                lines.extend(legend);
            }
            let inner = left.width.saturating_sub(2) as usize;
            let lines: Vec<Line> = lines.into_iter().map(|l| fit::line(l, inner)).collect();
            f.render_widget(
                Paragraph::new(lines).block(
                    Block::default()
                        .borders(Borders::ALL)
                        .title(" live episode (current policy) "),
                ),
                left,
            );
        }
        _ => f.render_widget(
            Paragraph::new("no episode yet").block(Block::default().borders(Borders::ALL)),
            left,
        ),
    }
    render_curves(
        f,
        right,
        (&s.metrics, &s.partial),
        s.outcome_names,
        app.smoothing,
        s.supervised,
    );
}

/// What the score and failure curves measure, per task.
fn metrics_explained(task: &str) -> Vec<Line<'static>> {
    let lines: &[&str] = match task {
        "levers" => &[
            "score = (distinct-1)/(m-1),",
            "  the code's; 1: all differ",
            "failure: share of games",
            "  where a lever is shared",
        ],
        "traffic" => &[
            "score = 1 - failure",
            "failure: share of episodes",
            "  with a collision",
        ],
        "combat" => &["score: share of games won", "failure: games lost or drawn"],
        _ => &[],
    };
    lines.iter().map(|l| Line::styled(*l, theme::DIM)).collect()
}

/// TensorBoard's smoothing: an exponential moving average with weight `w` on the past,
/// debiased so the first points are not pulled towards zero. `w = 0` returns the points.
pub fn ema(points: &[(f64, f64)], w: f64) -> Vec<(f64, f64)> {
    let mut last = 0.0;
    points
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| {
            last = last * w + (1.0 - w) * y;
            (x, last / (1.0 - w.powi(i as i32 + 1)))
        })
        .collect()
}

fn hms(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

/// (min, max) of the points with a little headroom; never below zero when no point is (a
/// loss, a rate), so the axis does not show impossible negative values.
fn bounds(v: &[(f64, f64)]) -> [f64; 2] {
    let lo = v.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = v.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return [0.0, 1.0];
    }
    let pad = ((hi - lo) * 0.1).max(1e-3);
    let floor = if lo >= 0.0 { 0.0 } else { f64::NEG_INFINITY };
    [(lo - pad).max(floor), hi + pad]
}

/// The task's own outcomes that are shares of episodes (every point in 0..1: combat's win,
/// draw and loss rates), in the task's order, as points: one per finished epoch, then one per
/// update of the epoch in progress. The others (combat's enemy health left) are returned apart,
/// with their last value, for the chart's title.
#[allow(clippy::type_complexity)]
fn outcome_series(
    names: &[&'static str],
    metrics: &[crate::train::EpochMetrics],
    partial: &[crate::tui::worker::UpdatePoint],
) -> (
    Vec<(&'static str, Vec<(f64, f64)>)>,
    Vec<(&'static str, f64)>,
) {
    let (mut rates, mut others) = (Vec::new(), Vec::new());
    for &name in names {
        let pts: Vec<(f64, f64)> = metrics
            .iter()
            .filter_map(|m| m.outcomes.get(name).map(|&v| (m.epoch as f64, v)))
            .chain(
                partial
                    .iter()
                    .filter_map(|p| p.outcomes.get(name).map(|&v| (p.x, v))),
            )
            .collect();
        let Some(&(_, last)) = pts.last() else {
            continue;
        };
        if pts.iter().all(|p| (0.0..=1.0).contains(&p.1)) {
            rates.push((name, pts));
        } else {
            others.push((name, last));
        }
    }
    (rates, others)
}

/// Colours of the outcome series, in order (Okabe and Ito: bluish green, blue, vermillion,
/// reddish purple, ...), so win, draw and loss never meet as red against green alone.
const OUTCOME_COLOURS: [usize; 6] = [2, 6, 5, 4, 1, 0];

/// The curves: score, failure and curriculum (or, for a task that names its outcomes, those
/// that are rates: combat's win, draw and loss); reward and baseline loss (REINFORCE) or
/// cross-entropy (supervised), one point per finished epoch followed by one per update of the
/// epoch in progress (`partial`), so the charts move before the first epoch ends. With
/// `smoothing > 0` each series is drawn smoothed ([`ema`]), its raw points dimmed behind it.
pub fn render_curves(
    f: &mut Frame,
    area: Rect,
    (metrics, partial): (
        &[crate::train::EpochMetrics],
        &[crate::tui::worker::UpdatePoint],
    ),
    outcome_names: &[&'static str],
    smoothing: f64,
    supervised: bool,
) {
    let [a, b, c] = if supervised {
        let [a, b] =
            Layout::vertical([Constraint::Percentage(60), Constraint::Percentage(40)]).areas(area);
        [a, b, Rect::default()]
    } else {
        Layout::vertical([
            Constraint::Percentage(45),
            Constraint::Percentage(30),
            Constraint::Percentage(25),
        ])
        .areas(area)
    };
    let sm = |v: &[(f64, f64)]| ema(v, smoothing);
    let smoothed = if smoothing > 0.0 {
        format!("  smoothed {smoothing:.2} (e)")
    } else {
        String::new()
    };
    // The epoch axis: 1..n over finished epochs, from 0 while the first is in progress.
    let n = (metrics.len() + usize::from(!partial.is_empty())).max(2) as f64;
    let xb = [
        if metrics.is_empty() && !partial.is_empty() {
            0.0
        } else {
            1.0
        },
        n,
    ];
    let points = |e: fn(&crate::train::EpochMetrics) -> f64,
                  u: fn(&crate::tui::worker::UpdatePoint) -> f64| {
        metrics
            .iter()
            .map(|m| (m.epoch as f64, e(m)))
            .chain(partial.iter().map(|p| (p.x, u(p))))
            .collect::<Vec<(f64, f64)>>()
    };
    let score = points(|m| m.score, |p| p.score);
    let fail = points(|m| m.failure, |p| p.failure);
    let cur: Vec<(f64, f64)> = metrics
        .iter()
        .filter_map(|m| m.curriculum_value.map(|v| (m.epoch as f64, v)))
        .collect();
    let reward = points(|m| m.reward, |p| p.reward);
    let bl = points(|m| m.baseline_loss, |p| p.baseline_loss);
    let last = metrics.last();
    let (score_s, fail_s, cur_s) = (sm(&score), sm(&fail), sm(&cur));
    fn line<'a>(name: &'static str, data: &'a [(f64, f64)], color: Color) -> Dataset<'a> {
        Dataset::default()
            .name(name)
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(color))
            .data(data)
    }
    fn raw(data: &[(f64, f64)]) -> Dataset<'_> {
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme::DIM)
            .data(data)
    }
    let (rates, others) = outcome_series(outcome_names, metrics, partial);
    let rates_s: Vec<Vec<(f64, f64)>> = rates.iter().map(|(_, v)| sm(v)).collect();
    let mut ds = Vec::new();
    if rates.is_empty() {
        if smoothing > 0.0 {
            ds.extend([raw(&score), raw(&fail), raw(&cur)]);
        }
        ds.push(line("score", &score_s, theme::series(1)));
        ds.push(line("failure", &fail_s, theme::series(0)));
    } else {
        if smoothing > 0.0 {
            ds.extend(rates.iter().map(|(_, v)| raw(v)));
            ds.push(raw(&cur));
        }
        for (i, ((name, _), v)) in rates.iter().zip(&rates_s).enumerate() {
            let colour = theme::series(OUTCOME_COLOURS[i % OUTCOME_COLOURS.len()]);
            ds.push(line(name, v, colour));
        }
    }
    if !cur.is_empty() {
        ds.push(line("curriculum", &cur_s, theme::series(3)));
    }
    let cur_note = last
        .and_then(|m| m.curriculum_value)
        .map(|v| format!("  curriculum {v:.2}"))
        .unwrap_or_default();
    let title = if !rates.is_empty() {
        let mut parts: Vec<String> = rates
            .iter()
            .map(|(n, v)| format!("{n} {:.3}", v.last().map_or(0.0, |p| p.1)))
            .collect();
        parts.extend(others.iter().map(|(n, v)| format!("{n} {v:.2}")));
        format!(" {}{cur_note}{smoothed} ", parts.join("  "))
    } else {
        match last {
            Some(m) => format!(
                " score {:.3}  failure {:.3}{cur_note}{smoothed} ",
                m.score, m.failure
            ),
            None => " score / failure (no epoch yet) ".into(),
        }
    };
    let x_axis = || x_axis(xb);
    // Fitted to the data (all three are fractions: kept within 0..1), so a curve that moves
    // between 0.02 and 0.05 is not a flat line at the bottom.
    let all: Vec<(f64, f64)> = if rates.is_empty() {
        score.iter().chain(&fail).chain(&cur).copied().collect()
    } else {
        rates
            .iter()
            .flat_map(|(_, v)| v)
            .chain(&cur)
            .copied()
            .collect()
    };
    let yb = bounds(&all);
    let yb = [yb[0].max(0.0), yb[1].min(1.0).max(yb[0] + 1e-3)];
    f.render_widget(
        Chart::new(ds)
            .block(Block::default().borders(Borders::ALL).title(title))
            .legend_position(Some(LegendPosition::TopLeft))
            // Keep the legend (three names) unless the chart is tiny.
            .hidden_legend_constraints((Constraint::Percentage(60), Constraint::Percentage(80)))
            .x_axis(x_axis())
            .y_axis(
                Axis::default()
                    .bounds(yb)
                    .labels(vec![
                        Line::raw(format!("{:.2}", yb[0])),
                        Line::raw(format!("{:.2}", yb[1])),
                    ])
                    .style(theme::DIM),
            ),
        a,
    );
    let series = |f: &mut Frame,
                  area: Rect,
                  name: &str,
                  v: Option<f64>,
                  data: &[(f64, f64)],
                  i: usize,
                  d: usize| {
        let title = format!(
            " {name} {}{smoothed} ",
            v.map(|v| format!("{v:.*}", d + 1)).unwrap_or_default()
        );
        single_series(f, area, title, data, &sm(data), theme::series(i), d, xb);
    };
    if supervised {
        let xent = points(|m| m.xent, |p| p.xent);
        series(
            f,
            b,
            "cross-entropy per agent",
            last.map(|m| m.xent),
            &xent,
            2,
            3,
        );
    } else {
        series(
            f,
            b,
            "reward per episode",
            last.map(|m| m.reward),
            &reward,
            2,
            2,
        );
        series(
            f,
            c,
            "baseline loss",
            last.map(|m| m.baseline_loss),
            &bl,
            4,
            3,
        );
    }
}

/// The epoch axis, labelled at its two ends.
fn x_axis(xb: [f64; 2]) -> Axis<'static> {
    Axis::default()
        .bounds(xb)
        .labels(vec![
            Line::raw(format!("{}", xb[0] as usize)),
            Line::raw(format!("{}", xb[1] as usize)),
        ])
        .style(theme::DIM)
}

/// One series over epochs 1..n, with its own y range and `digits` decimals on the y labels.
/// `shown` is the line drawn in `color` (the smoothed data, or the data itself); raw points
/// that differ from it are dimmed behind.
#[allow(clippy::too_many_arguments)]
fn single_series(
    f: &mut Frame,
    area: Rect,
    title: String,
    data: &[(f64, f64)],
    shown: &[(f64, f64)],
    color: Color,
    digits: usize,
    xb: [f64; 2],
) {
    let yb = bounds(data);
    let mut ds = Vec::new();
    if shown != data {
        ds.push(
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(theme::DIM)
                .data(data),
        );
    }
    ds.push(
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(color))
            .data(shown),
    );
    let chart = Chart::new(ds)
        .block(Block::default().borders(Borders::ALL).title(title))
        .x_axis(x_axis(xb))
        .y_axis(
            Axis::default()
                .bounds(yb)
                .labels(vec![
                    Line::raw(format!("{:.*}", digits, yb[0])),
                    Line::raw(format!("{:.*}", digits, yb[1])),
                ])
                .style(theme::DIM),
        );
    f.render_widget(chart, area);
}

#[cfg(test)]
mod tests {
    use super::ema;

    #[test]
    fn smoothing_is_tensorboards_debiased_ema() {
        let p = [(1.0, 1.0), (2.0, 0.0), (3.0, 0.0)];
        assert_eq!(ema(&p, 0.0), p.to_vec());
        let s = ema(&p, 0.5);
        // 0.5 / 0.5 = 1; (0.25) / 0.75 = 1/3; 0.125 / 0.875 = 1/7.
        assert!((s[0].1 - 1.0).abs() < 1e-12);
        assert!((s[1].1 - 1.0 / 3.0).abs() < 1e-12);
        assert!((s[2].1 - 1.0 / 7.0).abs() < 1e-12);
    }
}
