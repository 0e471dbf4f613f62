//! Colours and styles, in one place.

use crate::envs::render::CellStyle;
use ratatui::style::{Color, Modifier, Style};

pub const TITLE: Style = Style::new().fg(Color::Cyan).add_modifier(Modifier::BOLD);
pub const KEY: Style = Style::new().fg(Color::Black).bg(Color::Cyan);
pub const KEY_LABEL: Style = Style::new().fg(Color::Gray);
pub const DIM: Style = Style::new().fg(Color::DarkGray);
pub const OK: Style = Style::new().fg(Color::Green);
pub const WARN: Style = Style::new().fg(Color::Yellow);
pub const BAD: Style = Style::new().fg(Color::Red).add_modifier(Modifier::BOLD);
pub const SELECTED: Style = Style::new().fg(Color::Black).bg(Color::Yellow);
pub const TAB_ACTIVE: Style = Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD);

/// Route and agent colours (by slot index, modulo).
pub const PALETTE: [Color; 10] = [
    Color::LightRed,
    Color::LightGreen,
    Color::LightBlue,
    Color::LightMagenta,
    Color::LightCyan,
    Color::Yellow,
    Color::Rgb(255, 150, 50),
    Color::Rgb(150, 200, 255),
    Color::Rgb(200, 150, 255),
    Color::Rgb(180, 255, 150),
];

/// Terminal style of a grid character.
pub fn cell(style: CellStyle, flash: bool) -> Style {
    match style {
        CellStyle::Empty => Style::new(),
        CellStyle::Road => Style::new().fg(Color::DarkGray),
        CellStyle::Source => Style::new().fg(Color::Gray),
        CellStyle::Block => Style::new().fg(Color::Gray).bg(Color::DarkGray),
        CellStyle::Car { color_index } => Style::new()
            .fg(PALETTE[color_index as usize % PALETTE.len()])
            .add_modifier(Modifier::BOLD),
        CellStyle::Braking { color_index } => Style::new()
            .fg(PALETTE[color_index as usize % PALETTE.len()])
            .add_modifier(Modifier::BOLD | Modifier::UNDERLINED),
        CellStyle::Collision if flash => Style::new()
            .fg(Color::White)
            .bg(Color::Red)
            .add_modifier(Modifier::BOLD),
        CellStyle::Collision => Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        CellStyle::Highlight => Style::new().fg(Color::Yellow),
    }
}

/// A c~ cluster's colour (the same RGB as the exported figures).
pub fn cluster(id: usize) -> Color {
    let (r, g, b) =
        crate::analysis::plots::CLUSTER_RGB[id % crate::analysis::plots::CLUSTER_RGB.len()];
    Color::Rgb(r, g, b)
}

/// Colour of lever-ID band `b` of [`crate::tui::analysis_view::LEVER_BANDS`]: blue (low IDs)
/// to red (high), as in the Fig. 4 export.
pub fn id_band(b: usize) -> Color {
    let a = b as f32 / (crate::tui::analysis_view::LEVER_BANDS - 1) as f32;
    Color::Rgb(
        (30.0 + 200.0 * a) as u8,
        (60.0 + 40.0 * (1.0 - a)) as u8,
        (230.0 * (1.0 - a) + 20.0) as u8,
    )
}
