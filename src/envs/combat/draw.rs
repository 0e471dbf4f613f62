//! The combat map as a text grid, for the TUI and `commnet play`.

use super::{Combat, Outcome, Team};
use crate::envs::render::{CellStyle, TextGrid};

/// Characters per map cell: a unit's label and health, e.g. ` A3:2`.
pub const CELL_CHARS: usize = 5;

impl Combat {
    /// Top-left grid position (row, column) of a map cell in [`Combat::draw`]'s grid, or `None`
    /// off the map.
    pub fn cell_origin(&self, (y, x): (i32, i32)) -> Option<(usize, usize)> {
        let s = self.config().size as i32;
        ((1..=s).contains(&y) && (1..=s).contains(&x))
            .then(|| ((y - 1) as usize, (x - 1) as usize * CELL_CHARS))
    }

    /// Draw the map, 5 characters per cell, one row per map row, then two status rows.
    ///
    /// An empty cell is `  .  `. A unit in play shows its label, `A{k}` for the model's
    /// marines and `B{k}` for the bots (lower-case `a`/`b` while cooling down), and its health
    /// after a colon: ` A3:2`. When several units in play share a cell the lowest-numbered is
    /// shown and the colon becomes `+`. Units out of play are not drawn. Marines take their
    /// slot's colour, bots the block style.
    pub fn draw(&self) -> TextGrid {
        let size = self.config().size;
        let mut g = TextGrid::new((size * CELL_CHARS).max(60), size + 3);
        for y in 1..=size as i32 {
            for x in 1..=size as i32 {
                if let Some((row, col)) = self.cell_origin((y, x)) {
                    g.put_str(row, col, "  .  ", CellStyle::Road);
                }
            }
        }
        let units = self.units();
        for (k, u) in units.iter().enumerate() {
            let first = units
                .iter()
                .position(|o| !o.killed && o.cell == u.cell)
                .is_some_and(|f| f == k);
            if u.killed || !first {
                continue;
            }
            let shared = units
                .iter()
                .filter(|o| !o.killed && o.cell == u.cell)
                .count()
                > 1;
            let mut label = self.unit_label(k);
            if u.cooldown > 0 {
                label = label.to_lowercase();
            }
            let text = format!(
                "{:>5}",
                format!("{label}{}{}", if shared { '+' } else { ':' }, u.hp)
            );
            let style = match self.team_of(k) {
                Team::Model => CellStyle::Car {
                    color_index: k.min(u8::MAX as usize) as u8,
                },
                Team::Bots => CellStyle::Block,
            };
            if let Some((row, col)) = self.cell_origin(u.cell) {
                g.put_str(row, col, &text, style);
            }
        }
        let state = match self.outcome() {
            Outcome::Running => "running",
            Outcome::Win => "won",
            Outcome::Loss => "lost",
            Outcome::Draw => "draw",
            Outcome::TimeOut => "time-out (draw)",
        };
        g.put_str(
            size,
            0,
            &format!(
                "step {}/{}  A: {} up, hp {}  B: {} up, hp {}  {state}",
                self.steps_done(),
                self.config().max_steps,
                self.alive(Team::Model),
                self.health(Team::Model),
                self.alive(Team::Bots),
                self.health(Team::Bots),
            ),
            CellStyle::Highlight,
        );
        g.put_str(
            size + 1,
            0,
            "A marines, B bots; a/b cooling down; :hp, +hp stacked",
            CellStyle::Road,
        );
        g.put_str(size + 2, 0, &self.shots_line(), CellStyle::Collision);
        g
    }

    /// Who shot whom in the last step and who fell in it: `hits A1>B2 B3>A1  down B2`. A
    /// unit fell when a hit of this step took its last health (its health before the step is
    /// its health now plus the hits it took).
    pub fn shots_line(&self) -> String {
        let hits = self.last_hits();
        if hits.is_empty() {
            return String::new();
        }
        let mut s = String::from("hits");
        for &(a, b) in hits {
            s += &format!(" {}>{}", self.unit_label(a), self.unit_label(b));
        }
        let mut down: Vec<usize> = hits.iter().map(|&(_, t)| t).collect();
        down.sort_unstable();
        down.dedup();
        down.retain(|&t| {
            let taken = hits.iter().filter(|h| h.1 == t).count() as i32 * super::ATTACK;
            let hp = self.units()[t].hp;
            hp <= 0 && hp + taken > 0
        });
        if !down.is_empty() {
            s += "  down";
            for t in down {
                s += &format!(" {}", self.unit_label(t));
            }
        }
        s
    }

    /// A unit's health, cooldown and target (the nearest enemy with health left, `B2@1` for
    /// bot 2 at distance 1), the agent table's columns; nothing for a unit out of play.
    pub fn unit_columns(&self, unit: usize) -> Vec<(&'static str, String)> {
        let Some(u) = self.units().get(unit).filter(|u| !u.killed) else {
            return Vec::new();
        };
        let target = self
            .nearest_enemy(unit, |_| true)
            .map_or("-".into(), |(e, d)| format!("{}@{d}", self.unit_label(e)));
        vec![
            ("hp", u.hp.to_string()),
            ("cd", u.cooldown.to_string()),
            ("target", target),
        ]
    }

    /// One slot's marine in words: label, health, cooldown and cell, or that it is down.
    pub fn describe_unit(&self, unit: usize) -> String {
        let Some(u) = self.units().get(unit) else {
            return String::new();
        };
        if u.killed {
            format!("{} down", self.unit_label(unit))
        } else {
            format!(
                "{} hp {} cd {} at ({}, {})",
                self.unit_label(unit),
                u.hp,
                u.cooldown,
                u.cell.0,
                u.cell.1
            )
        }
    }
}
