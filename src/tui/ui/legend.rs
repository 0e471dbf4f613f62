//! The legend of a task's grid: every glyph and colour the grid draws, drawn as the grid draws
//! it, with what it means. Shown under the grid where there is room, and in the help.

use crate::envs::render::CellStyle;
use crate::tui::theme;
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};

/// One entry: the glyph, its style, its meaning.
type Entry = (&'static str, Style, &'static str);

fn entries(task: &str) -> Vec<Entry> {
    let st = |c: CellStyle| theme::cell(c, false);
    let car = st(CellStyle::Car { color_index: 2 });
    match task {
        "traffic" => vec![
            ("@3", car, "car 3 moving (colour: its slot)"),
            (
                "=3",
                st(CellStyle::Braking { color_index: 2 }),
                "car 3 braking (underlined)",
            ),
            (
                "X3",
                st(CellStyle::Collision),
                "collision (lowest car shown)",
            ),
            (
                "v ^ < >",
                st(CellStyle::Source),
                "entry; the arrow: cars' heading",
            ),
            (".", st(CellStyle::Road), "road"),
            (
                "###",
                st(CellStyle::Block),
                "off road (hard: blocks the view)",
            ),
        ],
        "levers" => vec![
            ("#", car, "the lever this agent pulled"),
            (
                "#",
                st(CellStyle::Collision),
                "a lever pulled by two or more agents",
            ),
            (".", st(CellStyle::Empty), "a lever it did not pull"),
        ],
        "combat" => vec![
            ("A3:2", car, "marine 3 (the model's), 2 health points"),
            (
                "B3:2",
                st(CellStyle::Block),
                "bot 3 (the enemy), 2 health points",
            ),
            ("a3 b3", car, "lower case: cooling down after a shot"),
            ("A3+2", car, "several units share the cell"),
            (".", st(CellStyle::Road), "empty cell"),
        ],
        _ => Vec::new(),
    }
}

/// The legend as lines, the selection's highlights included when the task has a map.
pub fn lines(task: &str, map: bool) -> Vec<Line<'static>> {
    let mut e = entries(task);
    if map {
        e.push((
            "   ",
            Style::new().bg(theme::outline_bg()),
            "the selected agent's vision",
        ));
        e.push((
            "   ",
            Style::new().bg(theme::heard_bg()),
            "agents it hears (Episode view)",
        ));
    }
    if e.is_empty() {
        return Vec::new();
    }
    let mut out = vec![Line::styled(
        "legend",
        theme::DIM.add_modifier(Modifier::UNDERLINED),
    )];
    out.extend(e.into_iter().map(|(glyph, style, meaning)| {
        Line::from(vec![
            Span::raw(" ".repeat(7usize.saturating_sub(glyph.chars().count()))),
            Span::styled(glyph, style),
            Span::styled(format!("  {meaning}"), theme::DIM),
        ])
    }));
    out
}
