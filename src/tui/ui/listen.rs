//! Whom the selected agent listens to and who speaks (docs/beyond-comm.md), as the rollout
//! recorded them: a targeted-attention model's weights a_ij per round
//! ([`AgentFrame::attention`]) and a gated model's gate draws ([`AgentFrame::gate`]). Nothing
//! is recomputed: the views draw the episode trace.

use super::grid::{self, Marks};
use crate::analysis::record::{AgentFrame, Frame as EpFrame};
use crate::envs::render::Scene;
use crate::tui::player::agent_number;
use crate::tui::theme;
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};

/// The round shown for agent `a`: `want` (`usize::MAX`: the last), clamped to the rounds it
/// has; `None` without attention.
pub fn round(a: &AgentFrame, want: usize) -> Option<usize> {
    (!a.attention.is_empty()).then(|| want.min(a.attention.len() - 1))
}

/// The weight `a` gave `slot` at `round` (itself included).
pub fn weight(a: &AgentFrame, round: usize, slot: usize) -> Option<f32> {
    a.attention
        .get(round)?
        .iter()
        .find(|(s, _)| *s == slot)
        .map(|&(_, w)| w)
}

/// The grid marks of frame `fr` for the selected agent `sel` at `round`: the cells of the
/// agents it attends to, shaded by weight, and the cells of agents whose gate is closed.
pub fn marks(scene: &Scene, fr: &EpFrame, sel: Option<&AgentFrame>, round: usize) -> Marks {
    let mut m = Marks::default();
    if let Some(a) = sel
        && let Some(ws) = a.attention.get(round)
    {
        for &(s, w) in ws.iter().filter(|(s, _)| *s != a.slot) {
            if let Some(pos) = fr.agents.iter().find(|o| o.slot == s).and_then(|o| o.pos) {
                m.weights
                    .extend(grid::window(scene, pos, 0).into_iter().map(|c| (c, w)));
            }
        }
    }
    for o in fr.agents.iter().filter(|o| o.gate == Some(false)) {
        if let Some(pos) = o.pos {
            m.silent.extend(grid::window(scene, pos, 0));
        }
    }
    m
}

/// The lines under the grid: whom the selected agent attends to at `round` (heaviest first),
/// and whose gate is open.
pub fn lines(fr: &EpFrame, sel: Option<&AgentFrame>, round: usize) -> Vec<Line<'static>> {
    let mut out = Vec::new();
    if let Some(a) = sel
        && let Some(ws) = a.attention.get(round)
    {
        let mut ws = ws.clone();
        ws.sort_by(|x, y| y.1.total_cmp(&x.1));
        let mut spans = vec![Span::styled(
            format!(
                "#{} listens (round {}/{}):",
                agent_number(a.slot),
                round + 1,
                a.attention.len()
            ),
            theme::WARN,
        )];
        for (s, w) in ws {
            let who = if s == a.slot {
                "self".to_string()
            } else {
                format!("#{}", agent_number(s))
            };
            spans.push(Span::raw(format!(" {who} ")));
            spans.push(Span::styled(
                format!("{w:.2}"),
                Style::new()
                    .bg(theme::attention_bg(w))
                    .add_modifier(Modifier::BOLD),
            ));
        }
        out.push(Line::from(spans));
    }
    let gated: Vec<&AgentFrame> = fr.agents.iter().filter(|o| o.gate.is_some()).collect();
    if !gated.is_empty() {
        let open: Vec<String> = gated
            .iter()
            .filter(|o| o.gate == Some(true))
            .map(|o| format!("#{}", agent_number(o.slot)))
            .collect();
        out.push(Line::styled(
            format!(
                "gate open: {} ({} of {} speak next step)",
                if open.is_empty() {
                    "none".to_string()
                } else {
                    open.join(" ")
                },
                open.len(),
                gated.len()
            ),
            theme::DIM,
        ));
    }
    out
}

/// Legend entries for what [`marks`] draws, for the marks the frame has.
pub fn legend(attention: bool, gate: bool) -> Vec<Line<'static>> {
    let entry = |glyph: &'static str, style: Style, meaning: &'static str| {
        Line::from(vec![
            Span::raw(" ".repeat(7usize.saturating_sub(glyph.chars().count()))),
            Span::styled(glyph, style),
            Span::styled(format!("  {meaning}"), theme::DIM),
        ])
    };
    let mut out = Vec::new();
    if attention {
        let mut spans = vec![Span::raw("   ")];
        spans.extend(
            [0.0, 0.33, 0.67, 1.0]
                .map(|w| Span::styled("▒", Style::new().bg(theme::attention_bg(w)))),
        );
        spans.push(Span::styled(
            "  attended to, weight 0 to 1 (r: round)",
            theme::DIM,
        ));
        out.push(Line::from(spans));
    }
    if gate {
        out.push(entry(
            "@3",
            Style::new().add_modifier(Modifier::DIM),
            "dim: gate shut, silent next step",
        ));
    }
    out
}

/// Whether frame `fr` holds attention weights and gate draws.
pub fn has(fr: &EpFrame) -> (bool, bool) {
    (
        fr.agents.iter().any(|a| !a.attention.is_empty()),
        fr.agents.iter().any(|a| a.gate.is_some()),
    )
}
