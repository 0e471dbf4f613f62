//! Drawing an environment's [`TextGrid`]: the one task-rendering path every view uses.

use crate::analysis::record::Frame as EpFrame;
use crate::envs::render::{Scene, TextGrid};
use crate::tui::theme;
use ratatui::style::Style;
use ratatui::text::{Line, Span};

/// A grid as styled lines. `flash` makes collisions blink; `outline` marks character cells
/// (row, col) to highlight (a vision window), `range` a second set (communication range).
pub fn lines(
    g: &TextGrid,
    flash: bool,
    outline: &[(usize, usize)],
    range: &[(usize, usize)],
) -> Vec<Line<'static>> {
    lines_marked(g, flash, outline, range, &Marks::default())
}

/// What the selected agent listens to and who keeps silent, drawn over the grid
/// (`super::listen`): character cells shaded by the attention weight they receive, and cells
/// of agents whose gate is closed, dimmed.
#[derive(Clone, Debug, Default)]
pub struct Marks {
    pub weights: Vec<((usize, usize), f32)>,
    pub silent: Vec<(usize, usize)>,
}

/// [`lines`] with [`Marks`]: a weighted cell's background is [`theme::attention_bg`] of its
/// weight (over the range's), a silent cell is dimmed.
pub fn lines_marked(
    g: &TextGrid,
    flash: bool,
    outline: &[(usize, usize)],
    range: &[(usize, usize)],
    marks: &Marks,
) -> Vec<Line<'static>> {
    let mut out = Vec::with_capacity(g.height);
    for r in 0..g.height {
        let mut spans: Vec<Span<'static>> = Vec::new();
        let mut cur = String::new();
        let mut cur_style = Style::new();
        for c in 0..g.width {
            let cell = g.cells[r * g.width + c];
            let mut st = theme::cell(cell.style, flash);
            if range.contains(&(r, c)) {
                st = st.bg(theme::heard_bg());
            }
            if let Some(&(_, w)) = marks.weights.iter().find(|(at, _)| *at == (r, c)) {
                st = st.bg(theme::attention_bg(w));
            }
            if marks.silent.contains(&(r, c)) {
                st = st.add_modifier(ratatui::style::Modifier::DIM);
            }
            if outline.contains(&(r, c)) {
                st = st.bg(theme::outline_bg());
            }
            if st != cur_style && !cur.is_empty() {
                spans.push(Span::styled(std::mem::take(&mut cur), cur_style));
            }
            cur_style = st;
            cur.push(cell.ch);
        }
        if !cur.is_empty() {
            spans.push(Span::styled(cur, cur_style));
        }
        out.push(Line::from(spans));
    }
    out
}

/// Character cells covering the (2r+1)^2 window around a map cell; none for a task without a
/// map (levers).
pub fn window(scene: &Scene, center: (i32, i32), radius: i32) -> Vec<(usize, usize)> {
    scene
        .map
        .map_or_else(Vec::new, |m| m.window(center, radius))
}

/// Whether a frame shows a collision (for flashing): its style codes hold an `x`.
pub fn has_collision(f: &EpFrame) -> bool {
    f.styles.iter().any(|s| s.contains('x'))
}
