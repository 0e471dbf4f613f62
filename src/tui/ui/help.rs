//! The `?` overlay.

use super::centered;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::Rect;
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Clear, Paragraph};

/// The help, scrolled down by `scroll` lines (clamped so the last line stays reachable and
/// the box never scrolls past it).
pub fn render(f: &mut Frame, area: Rect, scroll: u16) {
    let lines = lines();
    let r = centered(area, 96, lines.len() as u16 + 2);
    let max_scroll = max_scroll(area.height);
    let visible = r.height.saturating_sub(2);
    let scroll = scroll.min(max_scroll);
    let title = if max_scroll > 0 {
        format!(
            " help: ↑/↓ scroll (lines {}-{} of {}), other keys close ",
            scroll + 1,
            scroll + visible,
            lines.len()
        )
    } else {
        " help ".to_string()
    };
    // Lines wider than the box end in `…` (an 80-column terminal).
    let w = r.width.saturating_sub(2) as usize;
    let lines: Vec<Line> = lines.into_iter().map(|l| super::fit::line(l, w)).collect();
    f.render_widget(Clear, r);
    f.render_widget(
        Paragraph::new(lines)
            .scroll((scroll, 0))
            .block(Block::default().borders(Borders::ALL).title(title)),
        r,
    );
}

/// How far the help scrolls in a terminal `height` rows high: its last line at the bottom.
pub fn max_scroll(height: u16) -> u16 {
    let n = lines().len() as u16;
    n.saturating_sub(height.min(n + 2).saturating_sub(2))
}

fn lines() -> Vec<Line<'static>> {
    let mut out = vec![
        Line::styled("CommNet Workbench: keys", theme::TITLE),
        Line::raw(""),
        Line::raw("  1 2 3 4 / Tab Train, Episode, Runs and Analysis views"),
        Line::raw("  j / k         the same as ↓ / ↑ in every list and in this help"),
        Line::raw(
            "  mouse         click a tab, a run or an agent; the wheel scrolls lists and this help",
        ),
        Line::raw(
            "  T             colours for a dark / light terminal (colour-blind-safe in both)",
        ),
        Line::raw(
            "  ?             this help (↑/↓ scroll, other keys close it)   q / Ctrl-C  quit (saves first)",
        ),
        Line::raw(""),
        Line::styled("  Train", theme::TAB_ACTIVE),
        Line::raw("  t / space     start, pause or resume training   s  save a checkpoint now"),
        Line::raw("  + / -         animation speed of the live episode"),
        Line::raw(
            "  e             smooth the charts (off, 0.6, 0.9, 0.99), raw points dimmed behind",
        ),
        Line::raw("  r             (READY) resume the unfinished run offered instead of a new one"),
        Line::raw(
            "  ↑ / ↓         select a car of the live episode: its vision window is outlined",
        ),
        Line::raw(""),
        Line::styled("  Episode (step through by hand)", theme::TAB_ACTIVE),
        Line::raw(
            "  ← / →         one step back / forward           Home / End  first / last step",
        ),
        Line::raw("  space         play / pause                      ↑ / ↓  select an agent"),
        Line::raw(
            "  [ / ], Enter  take the wheel: pick an action, Enter forces it for the selected",
        ),
        Line::raw("                agent at this step and re-simulates with the same seed"),
        Line::raw("  g / b         (traffic) force gas / brake directly"),
        Line::raw(
            "  r             attention: show the next round's weights (model.comm_rounds > 1)",
        ),
        Line::raw(
            "  x             clear forced actions              n / N  next / previous episode seed",
        ),
        Line::raw(""),
    ];
    for (task, name) in [
        ("traffic", "Traffic grid"),
        ("levers", "Levers grid"),
        ("combat", "Combat map"),
    ] {
        out.push(Line::styled(format!("  {name}"), theme::TAB_ACTIVE));
        out.extend(
            super::legend::lines(task, task != "levers")
                .into_iter()
                .skip(1),
        );
    }
    out.push(Line::styled(
        "  Attention and gate (model.comm = tarmac, model.gate)",
        theme::TAB_ACTIVE,
    ));
    out.push(Line::raw(
        "  att / gate    table: the selected agent's weight on each agent, each agent's gate",
    ));
    out.extend(super::listen::legend(true, true));
    out.push(Line::raw(""));
    out.extend(vec![
        Line::styled("  Runs", theme::TAB_ACTIVE),
        Line::raw("  ↑ / ↓, Enter  select, open in the Episode view   r  resume its training"),
        Line::raw(
            "  space, c      mark runs, compare their curves    d  delete (asks y/n)   R  refresh",
        ),
        Line::raw("  a             open the run's saved analysis (commnet analyze RUN makes one)"),
        Line::raw("  /             filter by run, task or model (Enter keeps, Esc clears)"),
        Line::raw("  o / O         sort by the next column / reverse the order (▲▼ in the header)"),
        Line::raw("                a bAbI run: Enter opens the Story view; best is its error in %"),
        Line::raw(""),
        Line::styled(
            "  5 Story (a bAbI run: one agent per sentence; Train shows its curves)",
            theme::TAB_ACTIVE,
        ),
        Line::raw(
            "  ← / →         previous / next test question   Home / End, PgUp / PgDn  jump",
        ),
        Line::raw("  ↑ / ↓, wheel  select a sentence                 n / N  next / previous story"),
        Line::raw(
            "  space, Enter  take the wheel: hide the sentence (or show it again), answer re-computed",
        ),
        Line::raw("  x             show every sentence again         w  next question answered wrongly"),
    ]);
    out.extend(super::story::legend("K"));
    out.extend(vec![
        Line::raw(""),
        Line::styled("  Analysis", theme::TAB_ACTIVE),
        Line::raw(
            "  ↑ / ↓         highlight a c~ cluster in both PCA plots and map where it is emitted",
        ),
        Line::raw(
            "  m             map: emitting cells / mean |c~| per cell / braking rate per cell",
        ),
        Line::raw(
            "                / attention received per round / gate open rate (attention, gate)",
        ),
        Line::raw("  p             two-car probe (on the main axes)  z  vertical axis PC2 / PC3"),
    ]);
    out
}
