//! The mouse: a click on a tab switches views, a click on a row of the Runs list or of the
//! agent table selects it, the wheel scrolls the list under it (or the help).
//!
//! Rendering records where it drew what can be clicked ([`Hits`]); a click is read against the
//! last frame, which is what the user sees.

use super::app::{App, Tab};
use ratatui::crossterm::event::{
    KeyCode, KeyEvent, KeyModifiers, MouseButton, MouseEvent, MouseEventKind,
};
use ratatui::layout::{Position, Rect};

/// Clickable areas of the last frame drawn.
#[derive(Clone, Debug, Default)]
pub struct Hits {
    pub tabs: Vec<(Rect, Tab)>,
    /// The rows of the list on screen (runs or agents) and the index of its first shown row.
    pub list: Option<(Rect, usize)>,
}

impl App {
    pub fn on_mouse(&mut self, m: MouseEvent) {
        let at = Position::new(m.column, m.row);
        match m.kind {
            // The wheel is the arrow keys of whatever is under the pointer.
            MouseEventKind::ScrollDown => {
                self.on_key(KeyEvent::new(KeyCode::Down, KeyModifiers::NONE))
            }
            MouseEventKind::ScrollUp => self.on_key(KeyEvent::new(KeyCode::Up, KeyModifiers::NONE)),
            MouseEventKind::Down(MouseButton::Left) => {
                if self.help {
                    self.help = false;
                    return;
                }
                let hits = self.hits.borrow().clone();
                if let Some(&(_, t)) = hits.tabs.iter().find(|(r, _)| r.contains(at)) {
                    return self.set_tab(t);
                }
                if let Some((r, first)) = hits.list
                    && r.contains(at)
                {
                    self.click_row(first + (at.y - r.y) as usize);
                }
            }
            _ => {}
        }
    }

    /// Select row `i` of the list on screen.
    fn click_row(&mut self, i: usize) {
        match self.tab {
            Tab::Runs => {
                if let Some(&r) = self.visible_runs().get(i) {
                    self.run_sel = r;
                }
            }
            Tab::Episode => {
                if let Some(p) = &mut self.player
                    && p.record
                        .frames
                        .get(p.frame)
                        .is_some_and(|f| i < f.agents.len())
                {
                    p.selected = i;
                }
            }
            Tab::Story => {
                if let Some(v) = &mut self.story
                    && i < v.trace.agents.len()
                {
                    v.selected = i;
                }
            }
            _ => {}
        }
    }
}
