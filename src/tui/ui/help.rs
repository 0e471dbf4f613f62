//! The `?` overlay.

use super::centered;
use crate::tui::theme;
use ratatui::Frame;
use ratatui::layout::Rect;
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Clear, Paragraph};

pub fn render(f: &mut Frame, area: Rect) {
    let lines = vec![
        Line::styled("CommNet Workbench: keys", theme::TITLE),
        Line::raw(""),
        Line::raw("  1 2 3 4 / Tab Train, Episode, Runs and Analysis views"),
        Line::raw(
            "  ?             this help (any key closes it)     q / Ctrl-C  quit (training saves first)",
        ),
        Line::raw(""),
        Line::styled("  Train", theme::TAB_ACTIVE),
        Line::raw("  t / space     start, pause or resume training   s  save a checkpoint now"),
        Line::raw("  + / -         animation speed of the live episode"),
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
            "  g / b, 0-9    take the wheel: force the selected agent's action (gas / brake, or",
        ),
        Line::raw("                action number) at this step and re-simulate with the same seed"),
        Line::raw(
            "  x             clear forced actions              n / N  next / previous episode seed",
        ),
        Line::raw(""),
        Line::styled("  Runs", theme::TAB_ACTIVE),
        Line::raw("  ↑ / ↓, Enter  select, open in the Episode view   r  resume its training"),
        Line::raw(
            "  space, c      mark runs, compare their curves    d  delete (asks y/n)   R  refresh",
        ),
        Line::raw("  a             open the run's saved analysis (commnet analyze RUN makes one)"),
        Line::raw(""),
        Line::styled("  Analysis", theme::TAB_ACTIVE),
        Line::raw(
            "  ↑ / ↓         highlight a c~ cluster in both PCA plots and map where it is emitted",
        ),
        Line::raw(
            "  m             map: emitting cells / mean |c~| per cell / braking rate per cell",
        ),
        Line::raw("  p             two-car probe (on the main axes)  z  vertical axis PC2 / PC3"),
    ];
    let r = centered(area, 96, lines.len() as u16 + 2);
    f.render_widget(Clear, r);
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" help ")),
        r,
    );
}
