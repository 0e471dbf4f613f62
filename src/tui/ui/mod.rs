//! Rendering: a pure function of the [`App`] state, one module per view.

mod analysis;
mod episode;
pub mod fit;
pub mod grid;
mod help;
mod legend;
mod listen;
mod runs;
mod story;
mod story_train;
mod train;

use super::app::{App, Tab};
use super::theme;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Tabs, Wrap};

/// Smallest terminal the workbench draws in.
pub const MIN_WIDTH: u16 = 80;
pub const MIN_HEIGHT: u16 = 24;

pub fn render(app: &App, f: &mut Frame) {
    theme::set(app.theme);
    *app.hits.borrow_mut() = Default::default();
    let area = f.area();
    if area.width < MIN_WIDTH || area.height < MIN_HEIGHT {
        let msg = vec![
            Line::styled("CommNet Workbench", theme::TITLE),
            Line::raw(""),
            Line::raw(format!(
                "The terminal is {}x{}; the workbench needs at least {MIN_WIDTH}x{MIN_HEIGHT}.",
                area.width, area.height
            )),
            Line::raw("Enlarge the window (training, if any, continues meanwhile). q quits."),
        ];
        f.render_widget(Paragraph::new(msg).wrap(Wrap { trim: true }), area);
        return;
    }
    let [top, body, status, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(10),
        Constraint::Length(1),
        Constraint::Length(1),
    ])
    .areas(area);
    let tabs = app.tabs();
    let titles: Vec<Line> = tabs.iter().map(|t| Line::raw(t.title())).collect();
    let sel = tabs.iter().position(|&t| t == app.tab).unwrap_or(0);
    let tabs_w = titles.iter().map(|l| l.width() as u16 + 3).sum::<u16>();
    let [tabs_area, title_area] =
        Layout::horizontal([Constraint::Length(tabs_w.max(46)), Constraint::Min(10)]).areas(top);
    // Where each tab is drawn (" title " and a divider), for clicks.
    let mut x = tabs_area.x;
    for (t, l) in tabs.iter().zip(&titles) {
        let w = l.width() as u16 + 2;
        app.hits
            .borrow_mut()
            .tabs
            .push((Rect::new(x, tabs_area.y, w, 1).intersection(tabs_area), *t));
        x += w + 1;
    }
    f.render_widget(
        Tabs::new(titles)
            .select(sel)
            .highlight_style(theme::TAB_ACTIVE)
            .divider("|"),
        tabs_area,
    );
    f.render_widget(
        Paragraph::new(Line::styled("CommNet Workbench", theme::TITLE)).right_aligned(),
        title_area,
    );
    match app.tab {
        Tab::Train => train::render(app, f, body),
        Tab::Episode => episode::render(app, f, body),
        Tab::Runs => runs::render(app, f, body),
        Tab::Analysis => analysis::render(app, f, body),
        Tab::Story => story::render(app, f, body),
    }
    let msg = app.message.clone().unwrap_or_default();
    f.render_widget(
        Paragraph::new(Line::from(vec![
            Span::styled(format!(" {:>4.0} fps ", app.fps), theme::DIM),
            Span::raw(msg),
        ])),
        status,
    );
    f.render_widget(key_bar(app, keys.width as usize), keys);
    if app.help {
        help::render(f, area, app.help_scroll);
    }
}

fn key_bar(app: &App, width: usize) -> Paragraph<'static> {
    let keys: &[(&str, &str)] = match app.tab {
        // An open bAbI run's record (bAbI trains from the command line).
        Tab::Train if app.snapshot.is_none() && app.story.is_some() => &[
            ("5", "its stories"),
            ("3", "runs"),
            ("Tab", "view"),
            ("?", "help"),
            ("q", "quit"),
        ],
        Tab::Train => &[
            ("t", "start/pause"),
            ("s", "save"),
            ("↑/↓", "agent"),
            ("+/-", "speed"),
            ("e", "smooth"),
            ("Tab", "view"),
            ("?", "help"),
            ("q", "quit"),
        ],
        Tab::Episode => &[
            ("←/→", "step"),
            ("Home/End", "ends"),
            ("space", "play"),
            ("↑/↓", "agent"),
            ("[/] Enter", "force"),
            ("n", "seed"),
            ("?", "help"),
        ],
        Tab::Runs => &[
            ("↑/↓", "select"),
            ("Enter", "open"),
            ("r", "resume"),
            ("/", "filter"),
            ("o", "sort"),
            ("space", "mark"),
            ("c", "compare"),
            ("a", "analysis"),
            ("d", "delete"),
            ("?", "help"),
        ],
        Tab::Story => &[
            ("←/→", "question"),
            ("↑/↓", "sentence"),
            ("space", "hide"),
            ("x", "all"),
            ("w", "wrong"),
            ("?", "help"),
        ],

        Tab::Analysis => &[
            ("↑/↓", "cluster"),
            ("m", "map"),
            ("p", "probe"),
            ("z", "PC2/PC3"),
            ("Tab", "view"),
            ("?", "help"),
            ("q", "quit"),
        ],
    };
    let mut spans = Vec::new();
    for (k, l) in keys {
        spans.push(Span::styled(format!(" {k} "), theme::KEY));
        spans.push(Span::styled(format!(" {l}  "), theme::KEY_LABEL));
    }
    Paragraph::new(fit::line(Line::from(spans), width))
}

/// How far the help overlay scrolls in a terminal `height` rows high.
pub fn help_max_scroll(height: u16) -> u16 {
    help::max_scroll(height)
}

/// The data rows of a bordered table with a one-line header drawn in `area`.
pub fn table_rows(area: Rect) -> Rect {
    Rect {
        x: area.x + 1,
        y: area.y + 2,
        width: area.width.saturating_sub(2),
        height: area.height.saturating_sub(3),
    }
}

/// A centred rectangle of at most `w x h` inside `r`.
pub fn centered(r: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(r.width);
    let h = h.min(r.height);
    Rect {
        x: r.x + (r.width - w) / 2,
        y: r.y + (r.height - h) / 2,
        width: w,
        height: h,
    }
}
