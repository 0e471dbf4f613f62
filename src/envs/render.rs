//! A task-independent character grid: what an environment looks like, for the TUI (which maps
//! each [`CellStyle`] to terminal colours) and for the CLI `play` command (which prints
//! [`TextGrid::to_plain_string`]).
//!
//! Deliberately free of terminal types: `envs` depends on nothing else, so the grid carries
//! only characters and a small semantic style per character.
//!
//! A [`Scene`] is the fixed geometry of such a grid (which characters draw which map cell, the
//! vision radius, the action names): small and serialisable, so a recorded episode carries it
//! and a front end can outline vision windows on a recorded grid without the environment.

use serde::{Deserialize, Serialize};
use std::fmt;

/// The fixed drawing geometry of one environment configuration (see
/// [`crate::envs::EnvView::scene`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The map, for tasks whose agents have positions (traffic); `None` otherwise (levers).
    pub map: Option<MapGeometry>,
    /// Names of the action values of head 0, for tables (traffic: `gas`, `brake`).
    pub action_names: Vec<String>,
}

/// How a map of cells is laid out in the rendered grid: cell (row y, column x), 1-indexed as in
/// [`crate::envs::Env::position`], is drawn on character row `y - 1` from character column
/// `(x - 1) * cell_chars`, `cell_chars` characters wide.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapGeometry {
    /// Map rows.
    pub height: i32,
    /// Map columns.
    pub width: i32,
    /// Characters per cell.
    pub cell_chars: usize,
    /// The agents' vision radius v in cells: each observes the (2v+1) x (2v+1) window centred
    /// on itself (original-code §2).
    pub vision: i32,
}

impl MapGeometry {
    /// Where `cell` is drawn: the character row and column of its first character, and its
    /// width in characters; `None` off the map.
    pub fn origin(&self, (y, x): (i32, i32)) -> Option<(usize, usize, usize)> {
        if y < 1 || x < 1 || y > self.height || x > self.width {
            return None;
        }
        let (row, col) = ((y - 1) as usize, (x - 1) as usize * self.cell_chars);
        Some((row, col, self.cell_chars))
    }

    /// The character positions (row, column) covering the (2r+1) x (2r+1) window of cells
    /// centred on `center`, clipped to the map (a vision window for r = v, a communication
    /// range, or one cell for r = 0).
    pub fn window(&self, center: (i32, i32), radius: i32) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                if let Some((r, c, w)) = self.origin((center.0 + dy, center.1 + dx)) {
                    v.extend((0..w).map(|k| (r, c + k)));
                }
            }
        }
        v
    }
}

/// One unit's state in a [`StepTrace`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct UnitTrace {
    /// Map cell (row, column), 1-indexed.
    pub cell: (i32, i32),
    pub hp: i32,
    pub cooldown: u32,
    /// In play (a unit out of play neither acts, blocks nor is seen).
    pub alive: bool,
}

/// The full state of a game of units taking turns and what its last step did: with the
/// marines' actions, enough to re-derive every step from the one before (combat; see
/// [`crate::envs::EnvView::trace`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepTrace {
    /// Steps played so far.
    pub steps: usize,
    /// Every unit now, in unit order.
    pub units: Vec<UnitTrace>,
    /// The last step's initiative order (empty before the first step).
    pub order: Vec<usize>,
    /// The random numbers drawn in the last step after the order, in draw order, each with
    /// the unit that drew it (a bot's step: vertical when the draw is below 1 - |dx| / dist).
    pub draws: Vec<(usize, f64)>,
    /// What every unit did in the last step, bots included: 0-3 a move (up, down, left,
    /// right), 4 stay, 5 + k a shot at unit k; `None` for a unit out of play at its turn.
    pub commands: Vec<Option<usize>>,
    /// The last step's hits, (shooter, target), in turn order.
    pub hits: Vec<(usize, usize)>,
}

/// What a character depicts; front ends choose the actual colours.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum CellStyle {
    /// Off-road background.
    #[default]
    Empty,
    /// A road cell.
    Road,
    /// A road cell where agents enter the map.
    Source,
    /// An obstacle or wall.
    Block,
    /// An agent acting normally. `color_index` is the agent's slot index; front ends take it
    /// modulo their palette size.
    Car { color_index: u8 },
    /// An agent that chose to stay put (traffic: brake) on the last step.
    Braking { color_index: u8 },
    /// A cell where agents overlap or collided.
    Collision,
    /// Anything a front end wants to emphasise (a selected agent, its vision window...).
    Highlight,
}

/// One character of a [`TextGrid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct GridCell {
    pub ch: char,
    pub style: CellStyle,
}

impl GridCell {
    /// A blank background character.
    pub const BLANK: GridCell = GridCell {
        ch: ' ',
        style: CellStyle::Empty,
    };
}

/// A `width x height` block of styled characters, row-major (`cells[row * width + column]`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TextGrid {
    /// Characters per row.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// `width * height` characters, row by row.
    pub cells: Vec<GridCell>,
}

impl TextGrid {
    /// A grid of blanks.
    pub fn new(width: usize, height: usize) -> TextGrid {
        TextGrid {
            width,
            height,
            cells: vec![GridCell::BLANK; width * height],
        }
    }

    /// The character at (`row`, `col`), if inside.
    pub fn get(&self, row: usize, col: usize) -> Option<&GridCell> {
        if row < self.height && col < self.width {
            self.cells.get(row * self.width + col)
        } else {
            None
        }
    }

    /// Set one character; outside positions are ignored.
    pub fn set(&mut self, row: usize, col: usize, cell: GridCell) {
        if row < self.height && col < self.width {
            self.cells[row * self.width + col] = cell;
        }
    }

    /// Write `text` from (`row`, `col`) rightwards in one style, clipped at the right edge.
    pub fn put_str(&mut self, row: usize, col: usize, text: &str, style: CellStyle) {
        for (i, ch) in text.chars().enumerate() {
            self.set(row, col + i, GridCell { ch, style });
        }
    }

    /// Restyle `len` characters from (`row`, `col`), keeping their characters (for example to
    /// highlight a selected cell).
    pub fn restyle(&mut self, row: usize, col: usize, len: usize, style: CellStyle) {
        for c in col..col + len {
            if row < self.height && c < self.width {
                self.cells[row * self.width + c].style = style;
            }
        }
    }

    /// One row's characters.
    pub fn row_string(&self, row: usize) -> String {
        if row >= self.height {
            return String::new();
        }
        self.cells[row * self.width..(row + 1) * self.width]
            .iter()
            .map(|c| c.ch)
            .collect()
    }

    /// The characters only, rows separated by `\n` (no trailing newline).
    pub fn to_plain_string(&self) -> String {
        (0..self.height)
            .map(|r| self.row_string(r))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl fmt::Display for TextGrid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_plain_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_writes_and_prints() {
        let mut g = TextGrid::new(4, 2);
        g.put_str(0, 1, "ab", CellStyle::Road);
        g.put_str(1, 2, "xyz", CellStyle::Collision); // clipped
        g.set(5, 5, GridCell::BLANK); // ignored
        assert_eq!(g.to_plain_string(), " ab \n  xy");
        assert_eq!(g.get(0, 1).map(|c| c.style), Some(CellStyle::Road));
        assert_eq!(g.get(1, 3).map(|c| c.ch), Some('y'));
        assert_eq!(g.get(2, 0), None);
        g.restyle(0, 0, 10, CellStyle::Highlight);
        assert_eq!(g.get(0, 3).map(|c| c.style), Some(CellStyle::Highlight));
        assert_eq!(g.to_string(), g.to_plain_string());
    }

    #[test]
    fn map_geometry_places_cells_and_clips_windows() {
        let m = MapGeometry {
            height: 3,
            width: 4,
            cell_chars: 3,
            vision: 1,
        };
        assert_eq!(m.origin((1, 1)), Some((0, 0, 3)));
        assert_eq!(m.origin((3, 4)), Some((2, 9, 3)));
        assert_eq!(m.origin((0, 1)), None);
        assert_eq!(m.origin((1, 5)), None);
        assert_eq!(m.window((2, 2), 0), vec![(1, 3), (1, 4), (1, 5)]);
        // A corner's 3x3 window keeps its 4 cells on the map: 12 characters.
        let w = m.window((1, 1), 1);
        assert_eq!(w.len(), 12);
        assert!(w.contains(&(0, 0)) && w.contains(&(1, 5)) && !w.contains(&(2, 0)));
    }
}
