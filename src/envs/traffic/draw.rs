//! Drawing the junction as text ([`TrafficJunction::render`], [`EnvView`]): apart from the
//! simulation, which never depends on it.

use super::{CELL_CHARS, Cell, Heading, TrafficJunction};
use crate::envs::EnvView;
use crate::envs::render::{CellStyle, GridCell, MapGeometry, Scene, TextGrid};

impl TrafficJunction {
    /// Top-left grid position `(row, column)` of a map cell in [`TrafficJunction::render`]'s
    /// grid; the cell spans [`CELL_CHARS`] characters.
    pub fn grid_origin(&self, (y, x): Cell) -> (usize, usize) {
        (
            (y - 1).max(0) as usize,
            (x - 1).max(0) as usize * CELL_CHARS,
        )
    }

    /// Draw the map: 3 characters per cell, one row per map row.
    ///
    /// Roads are ` . `, sources show their heading (` v `, ` > `, ` < `, ` ^ `), visible blocks
    /// `###` (invisible ones are left blank). A car shows a marker and its 1-based slot id
    /// (its `agent{n}` word): `@7 ` when it drove on, `=7 ` when it braked, and `X7 ` (style
    /// [`CellStyle::Collision`], lowest id shown) when its cell holds more than one car or a car
    /// there was charged a collision on the last step.
    pub fn render(&self) -> TextGrid {
        let l = &self.stat.layout;
        let mut g = TextGrid::new(l.width as usize * CELL_CHARS, l.height as usize);
        for y in 1..=l.height {
            for x in 1..=l.width {
                let idx = l.cell_index((y, x));
                let (row, col) = self.grid_origin((y, x));
                if self.stat.source_cell[idx] {
                    let heading = l
                        .sources
                        .iter()
                        .find(|s| s.cell == (y, x))
                        .map(|s| s.heading);
                    let ch = match heading {
                        Some(Heading::North) => '^',
                        Some(Heading::South) => 'v',
                        Some(Heading::East) => '>',
                        Some(Heading::West) => '<',
                        None => '.',
                    };
                    g.put_str(row, col, &format!(" {ch} "), CellStyle::Source);
                } else if self.stat.road[idx] {
                    g.put_str(row, col, " . ", CellStyle::Road);
                } else if l.blocks_visible && self.stat.block[idx] {
                    g.put_str(row, col, "###", CellStyle::Block);
                }
            }
        }
        // Cars, lowest slot first so that it is the one shown in a shared cell.
        let mut drawn = vec![false; self.occupancy.len()];
        for (slot, s) in self.slots.iter().enumerate() {
            if !s.active {
                continue;
            }
            let cell = self.cell_of(s);
            let idx = l.cell_index(cell);
            if drawn[idx] {
                continue;
            }
            drawn[idx] = true;
            let color_index = slot.min(u8::MAX as usize) as u8;
            let (marker, style) = if s.braked && !s.spawned {
                ('=', CellStyle::Braking { color_index })
            } else {
                ('@', CellStyle::Car { color_index })
            };
            let (row, col) = self.grid_origin(cell);
            g.put_str(row, col, &format!("{marker}{:<2}", slot + 1), style);
        }
        for s in self.slots.iter().filter(|s| s.active) {
            let cell = self.cell_of(s);
            let idx = l.cell_index(cell);
            let collided = s.collisions > 0.0 && !s.spawned;
            if self.occupancy[idx] > 1 || collided {
                let (row, col) = self.grid_origin(cell);
                g.set(
                    row,
                    col,
                    GridCell {
                        ch: 'X',
                        style: CellStyle::Collision,
                    },
                );
                g.restyle(row, col, CELL_CHARS, CellStyle::Collision);
            }
        }
        g
    }
}

impl EnvView for TrafficJunction {
    /// The map at [`CELL_CHARS`] characters per cell, as [`TrafficJunction::grid_origin`]
    /// places it, and the two actions.
    fn scene(&self) -> Scene {
        let l = &self.stat.layout;
        Scene {
            map: Some(MapGeometry {
                height: l.height,
                width: l.width,
                cell_chars: CELL_CHARS,
                vision: self.stat.config.vision as i32,
            }),
            action_names: vec!["gas".into(), "brake".into()],
        }
    }

    fn render(&self) -> TextGrid {
        TrafficJunction::render(self)
    }

    fn describe(&self, slot: usize) -> String {
        self.car(slot)
            .map(|c| format!("route {}", c.route + 1))
            .unwrap_or_default()
    }
}
