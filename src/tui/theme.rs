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

/// The terminal's background the colours are chosen for; `T` switches. Both palettes follow
/// Okabe and Ito's colour-blind-safe set (orange, sky blue, bluish green, yellow, reddish
/// purple, vermillion, blue), so no two neighbouring series are told apart by red against
/// green alone.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Theme {
    #[default]
    Dark,
    Light,
}

impl Theme {
    pub fn next(self) -> Theme {
        match self {
            Theme::Dark => Theme::Light,
            Theme::Light => Theme::Dark,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Theme::Dark => "dark",
            Theme::Light => "light",
        }
    }
}

thread_local! {
    /// The theme of the frame being drawn (set by `ui::render` from the app's state).
    static CURRENT: std::cell::Cell<Theme> = const { std::cell::Cell::new(Theme::Dark) };
}

pub fn set(t: Theme) {
    CURRENT.with(|c| c.set(t));
}

pub fn current() -> Theme {
    CURRENT.with(|c| c.get())
}

/// Route, agent and series colours on a dark background (by index, modulo).
pub const PALETTE: [Color; 10] = [
    Color::Rgb(230, 159, 0),
    Color::Rgb(86, 180, 233),
    Color::Rgb(0, 190, 140),
    Color::Rgb(240, 228, 66),
    Color::Rgb(204, 121, 167),
    Color::Rgb(240, 110, 20),
    Color::Rgb(140, 160, 255),
    Color::Rgb(230, 230, 230),
    Color::Rgb(170, 220, 120),
    Color::Rgb(255, 180, 200),
];

/// The same hues, darker, for a light background.
pub const PALETTE_LIGHT: [Color; 10] = [
    Color::Rgb(170, 100, 0),
    Color::Rgb(0, 114, 178),
    Color::Rgb(0, 128, 90),
    Color::Rgb(130, 110, 0),
    Color::Rgb(170, 60, 130),
    Color::Rgb(200, 70, 0),
    Color::Rgb(60, 60, 200),
    Color::Rgb(60, 60, 60),
    Color::Rgb(80, 130, 20),
    Color::Rgb(180, 50, 90),
];

/// Colour `i` of the current theme's palette.
pub fn series(i: usize) -> Color {
    let p = match current() {
        Theme::Dark => &PALETTE,
        Theme::Light => &PALETTE_LIGHT,
    };
    p[i % p.len()]
}

/// Background of the selected agent's vision window.
pub fn outline_bg() -> Color {
    match current() {
        Theme::Dark => Color::Rgb(110, 90, 0),
        Theme::Light => Color::Rgb(255, 225, 140),
    }
}

/// Background of the cells of the agents the selected one hears (and of its range): a blue
/// that stands out from both the terminal's background and the vision window's yellow.
pub fn heard_bg() -> Color {
    match current() {
        Theme::Dark => Color::Rgb(0, 95, 150),
        Theme::Light => Color::Rgb(175, 215, 255),
    }
}

/// Background of a cell the selected agent attends to, by the weight `w` in [0, 1]: from
/// barely tinted to a full violet, a hue no car colour and neither selection highlight uses.
pub fn attention_bg(w: f32) -> Color {
    let w = w.clamp(0.0, 1.0);
    let mix = |a: f32, b: f32| (a + (b - a) * w) as u8;
    match current() {
        Theme::Dark => Color::Rgb(mix(50.0, 125.0), mix(30.0, 45.0), mix(60.0, 170.0)),
        Theme::Light => Color::Rgb(mix(245.0, 195.0), mix(235.0, 150.0), mix(255.0, 245.0)),
    }
}

/// Terminal style of a grid character.
pub fn cell(style: CellStyle, flash: bool) -> Style {
    match style {
        CellStyle::Empty => Style::new(),
        CellStyle::Road => Style::new().fg(Color::DarkGray),
        CellStyle::Source => Style::new().fg(Color::Gray),
        CellStyle::Block => Style::new().fg(Color::Gray).bg(Color::DarkGray),
        CellStyle::Car { color_index } => Style::new()
            .fg(series(color_index as usize))
            .add_modifier(Modifier::BOLD),
        CellStyle::Braking { color_index } => Style::new()
            .fg(series(color_index as usize))
            .add_modifier(Modifier::BOLD | Modifier::UNDERLINED),
        CellStyle::Collision if flash => Style::new()
            .fg(Color::White)
            .bg(Color::Red)
            .add_modifier(Modifier::BOLD),
        CellStyle::Collision => Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        CellStyle::Highlight => Style::new().fg(series(3)),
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
