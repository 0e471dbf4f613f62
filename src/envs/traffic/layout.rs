//! The three traffic maps: road cells, sources and routes (original-code §3.3).
//!
//! Every route is the exact list of cells a car visits, source cell first, destination last,
//! generated the way the authors' `Crossing*.lua` files do: one "part" (a source, its routes and
//! its blocks) is written out for the top-left quadrant and then mapped by the three rotations of
//! the square map. Sources and routes are stored in that generation order, so the global route
//! number of the code (`route1..route56`, the word the observation emits, original-code §3.3)
//! is the 0-based index in [`Layout::routes`] plus one.

use super::config::TrafficVersion;

/// A map cell `(row y, column x)`, 1-indexed with `(1, 1)` at the top-left (original-code §2),
/// the same convention as [`crate::envs::Env::position`].
pub type Cell = (i32, i32);

/// The direction a source's traffic enters the map in; used for drawing only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heading {
    North,
    South,
    East,
    West,
}

impl Heading {
    /// The heading of a one-cell move from `a` to `b`, if they are 4-neighbours.
    fn of_move(a: Cell, b: Cell) -> Option<Heading> {
        match (b.0 - a.0, b.1 - a.1) {
            (-1, 0) => Some(Heading::North),
            (1, 0) => Some(Heading::South),
            (0, 1) => Some(Heading::East),
            (0, -1) => Some(Heading::West),
            _ => None,
        }
    }
}

/// An arrival point. Sources are visited in this order when cars arrive (original-code §3.2).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Source {
    /// The cell where new cars are placed (the first cell of each of its routes).
    pub cell: Cell,
    /// Direction of travel when leaving the source.
    pub heading: Heading,
    /// 0-based indices into [`Layout::routes`] of the routes starting here, in the code's order
    /// (a route is drawn uniformly from this list).
    pub routes: Vec<usize>,
}

/// A traffic map: its size, blocks, sources and routes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Number of rows.
    pub height: i32,
    /// Number of columns.
    pub width: i32,
    /// Block cells. They never lie on a road and have no effect on the dynamics; they only matter
    /// for the observation when [`Layout::blocks_visible`] (easy) and for drawing.
    pub blocks: Vec<Cell>,
    /// Whether cars see the blocks (word `block`): true in easy, false in medium and hard
    /// (original-code §3.2).
    pub blocks_visible: bool,
    /// Sources in the code's visiting order.
    pub sources: Vec<Source>,
    /// All routes; route `r` (0-based) is the code's `route{r+1}`.
    pub routes: Vec<Vec<Cell>>,
}

impl Layout {
    /// The layout of a task version.
    pub fn for_version(version: TrafficVersion) -> Layout {
        match version {
            TrafficVersion::Easy => Layout::easy(),
            TrafficVersion::Medium => Layout::medium(),
            TrafficVersion::Hard => Layout::hard(),
        }
    }

    /// Easy, 7x7 (`CrossingEasy.lua`, original-code §3.3): two one-way roads crossing at (4,4), visible
    /// blocks on columns 3 and 5 and rows 3 and 5 off the roads. Source (1,4) southbound owns
    /// routes r1 (straight to (7,4)) and r3 (east at (4,4) to (4,7)); source (4,1) eastbound owns
    /// r2 (straight to (4,7)) and r4 (south at (4,4) to (7,4)). Every route has 7 cells.
    pub fn easy() -> Layout {
        let n = 7;
        let c = 4; // the crossing row and column
        let mut blocks = Vec::new();
        for y in (1..c).chain(c + 1..=n) {
            blocks.push((y, c - 1));
            blocks.push((y, c + 1));
        }
        for x in (1..c - 1).chain(c + 2..=n) {
            blocks.push((c - 1, x));
            blocks.push((c + 1, x));
        }
        let r1: Vec<Cell> = (1..=n).map(|y| (y, c)).collect();
        let r2: Vec<Cell> = (1..=n).map(|x| (c, x)).collect();
        let r3: Vec<Cell> = (1..=c)
            .map(|y| (y, c))
            .chain((c + 1..=n).map(|x| (c, x)))
            .collect();
        let r4: Vec<Cell> = (1..=c)
            .map(|x| (c, x))
            .chain((c + 1..=n).map(|y| (y, c)))
            .collect();
        let routes = vec![r1, r2, r3, r4];
        let sources = vec![
            Source {
                cell: (1, c),
                heading: Heading::South,
                routes: vec![0, 2],
            },
            Source {
                cell: (c, 1),
                heading: Heading::East,
                routes: vec![1, 3],
            },
        ];
        Layout {
            height: n,
            width: n,
            blocks,
            blocks_visible: true,
            sources,
            routes,
        }
    }

    /// Medium, 14x14 (`Crossing.lua`, original-code §3.3): southbound column 7, northbound column 8,
    /// westbound row 7, eastbound row 8. Sources S1 (1,7), S2 (7,14), S3 (8,1), S4 (14,8), each
    /// with routes 3k+1 straight (14 cells), 3k+2 right turn (13), 3k+3 left turn (15).
    pub fn medium() -> Layout {
        let n = 14;
        let l = n / 2 - 1; // the code's `length` (= road_length) = 6
        let mut layout = Layout::empty(n, false);
        for rot in 0..4 {
            let t = |c: Cell| rotate(c, n, rot);
            for y in 1..=l {
                layout.blocks.push(t((y, l)));
            }
            for x in 1..l {
                layout.blocks.push(t((l, x)));
            }
            let straight: Vec<Cell> = (1..=n).map(|y| t((y, l + 1))).collect();
            let right: Vec<Cell> = (1..=l + 1)
                .map(|y| t((y, l + 1)))
                .chain((1..=l).rev().map(|x| t((l + 1, x))))
                .collect();
            let left: Vec<Cell> = (1..=l + 2)
                .map(|y| t((y, l + 1)))
                .chain((l + 2..=n).map(|x| t((l + 2, x))))
                .collect();
            layout.push_source(t((1, l + 1)), vec![straight, right, left]);
        }
        layout
    }

    /// Hard, 18x18 (`CrossingHard.lua`, original-code §3.3): vertical roads on columns 5/6 and 13/14,
    /// horizontal roads on rows 5/6 and 13/14, four junctions. Eight sources in the order
    /// A0, B0, A1, B1, ... where A = (6,1) eastbound and B = (1,5) southbound and A_k, B_k are
    /// their k-th rotation; routes 14k+1..14k+7 belong to A_k, 14k+8..14k+14 to B_k.
    pub fn hard() -> Layout {
        let n = 18;
        let mut layout = Layout::empty(n, false);
        fn row(y: i32, xs: impl IntoIterator<Item = i32>) -> Vec<Cell> {
            xs.into_iter().map(|x| (y, x)).collect()
        }
        fn col(x: i32, ys: impl IntoIterator<Item = i32>) -> Vec<Cell> {
            ys.into_iter().map(|y| (y, x)).collect()
        }
        // Routes of A = (6,1), heading east, in the code's order.
        let a_routes: Vec<Vec<Cell>> = vec![
            // 1st left: north at the 1st junction to (1,6).
            [row(6, 1..=6), col(6, (1..=5).rev())].concat(),
            // 2nd left: north at the 2nd junction to (1,14).
            [row(6, 1..=14), col(14, (1..=5).rev())].concat(),
            // Straight to (6,18).
            row(6, 1..=18),
            // 1st right, then left: south on column 5, east on row 14 to (14,18).
            [row(6, 1..=5), col(5, 7..=14), row(14, 6..=18)].concat(),
            // 2nd right, then straight: south on column 13 to (18,13).
            [row(6, 1..=13), col(13, 7..=18)].concat(),
            // 1st right, then straight: south on column 5 to (18,5).
            [row(6, 1..=5), col(5, 7..=18)].concat(),
            // 1st right, then right: south on column 5, west on row 13 to (13,1).
            [row(6, 1..=5), col(5, 7..=13), row(13, (1..=4).rev())].concat(),
        ];
        // Routes of B = (1,5), heading south.
        let b_routes: Vec<Vec<Cell>> = vec![
            // 1st right: west on row 5 to (5,1).
            [col(5, 1..=5), row(5, (1..=4).rev())].concat(),
            // 2nd right: west on row 13 to (13,1).
            [col(5, 1..=13), row(13, (1..=4).rev())].concat(),
            // Straight to (18,5).
            col(5, 1..=18),
            // 1st left, then right: east on row 6, south on column 13 to (18,13).
            [col(5, 1..=6), row(6, 6..=13), col(13, 7..=18)].concat(),
            // 2nd left, then straight: east on row 14 to (14,18).
            [col(5, 1..=14), row(14, 6..=18)].concat(),
            // 1st left, then straight: east on row 6 to (6,18).
            [col(5, 1..=6), row(6, 6..=18)].concat(),
            // 1st left, then left: east on row 6, north on column 14 to (1,14).
            [col(5, 1..=6), row(6, 6..=14), col(14, (1..=5).rev())].concat(),
        ];
        let mut base_blocks: Vec<Cell> = Vec::new();
        base_blocks.extend((1..=4).map(|y| (y, 4)));
        base_blocks.extend((7..=12).map(|y| (y, 4)));
        for x in 1..=3 {
            base_blocks.extend([(4, x), (7, x), (12, x)]);
        }
        base_blocks.extend((7..=11).map(|y| (y, 7)));
        for rot in 0..4 {
            let t = |c: Cell| rotate(c, n, rot);
            layout.blocks.extend(base_blocks.iter().map(|&c| t(c)));
            let map_all = |rs: &[Vec<Cell>]| -> Vec<Vec<Cell>> {
                rs.iter()
                    .map(|r| r.iter().map(|&c| t(c)).collect())
                    .collect()
            };
            layout.push_source(t((6, 1)), map_all(&a_routes));
            layout.push_source(t((1, 5)), map_all(&b_routes));
        }
        layout
    }

    fn empty(n: i32, blocks_visible: bool) -> Layout {
        Layout {
            height: n,
            width: n,
            blocks: Vec::new(),
            blocks_visible,
            sources: Vec::new(),
            routes: Vec::new(),
        }
    }

    fn push_source(&mut self, cell: Cell, routes: Vec<Vec<Cell>>) {
        let first = self.routes.len();
        let heading = routes
            .first()
            .and_then(|r| Heading::of_move(r[0], r[1]))
            .unwrap_or(Heading::South);
        self.routes.extend(routes);
        self.sources.push(Source {
            cell,
            heading,
            routes: (first..self.routes.len()).collect(),
        });
    }

    /// Whether `(y, x)` lies on the map.
    pub fn contains(&self, (y, x): Cell) -> bool {
        y >= 1 && y <= self.height && x >= 1 && x <= self.width
    }

    /// Row-major index of an on-map cell into per-cell arrays of size `height * width`.
    #[inline]
    pub fn cell_index(&self, (y, x): Cell) -> usize {
        debug_assert!(self.contains((y, x)));
        ((y - 1) * self.width + (x - 1)) as usize
    }

    /// Per-cell flags (row-major, see [`Layout::cell_index`]) marking the cells of any route.
    pub fn road_mask(&self) -> Vec<bool> {
        let mut mask = vec![false; (self.height * self.width) as usize];
        for r in &self.routes {
            for &c in r {
                mask[self.cell_index(c)] = true;
            }
        }
        mask
    }

    /// Per-cell flags marking the block cells.
    pub fn block_mask(&self) -> Vec<bool> {
        let mut mask = vec![false; (self.height * self.width) as usize];
        for &c in &self.blocks {
            mask[self.cell_index(c)] = true;
        }
        mask
    }
}

/// The code's rotations of a square `n x n` map (`build_roads` in `Crossing.lua` and
/// `CrossingHard.lua`): 0 = identity, 1 = (y,x)->(x, n+1-y), 2 = (y,x)->(n+1-x, y),
/// 3 = (y,x)->(n+1-y, n+1-x).
fn rotate((y, x): Cell, n: i32, rot: u8) -> Cell {
    match rot {
        0 => (y, x),
        1 => (x, n + 1 - y),
        2 => (n + 1 - x, y),
        _ => (n + 1 - y, n + 1 - x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lengths(l: &Layout, source: usize) -> Vec<usize> {
        l.sources[source]
            .routes
            .iter()
            .map(|&r| l.routes[r].len())
            .collect()
    }

    fn ends(l: &Layout, source: usize) -> Vec<Cell> {
        l.sources[source]
            .routes
            .iter()
            .map(|&r| *l.routes[r].last().unwrap())
            .collect()
    }

    fn check_routes_well_formed(l: &Layout) {
        for (s, src) in l.sources.iter().enumerate() {
            for &r in &src.routes {
                let route = &l.routes[r];
                assert_eq!(route[0], src.cell, "route {} starts at source {}", r + 1, s);
                for w in route.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    assert_eq!(
                        (a.0 - b.0).abs() + (a.1 - b.1).abs(),
                        1,
                        "route {}: {:?} -> {:?} is not a 4-neighbour step",
                        r + 1,
                        a,
                        b
                    );
                }
                for &c in route {
                    assert!(l.contains(c), "route {} leaves the map at {:?}", r + 1, c);
                }
                let mut sorted = route.clone();
                sorted.sort();
                sorted.dedup();
                assert_eq!(sorted.len(), route.len(), "route {} revisits a cell", r + 1);
            }
        }
        // Every route belongs to exactly one source.
        let mut owned: Vec<usize> = l.sources.iter().flat_map(|s| s.routes.clone()).collect();
        owned.sort();
        assert_eq!(owned, (0..l.routes.len()).collect::<Vec<_>>());
        // Blocks never lie on a road (so they cannot add to a cell's item count).
        let road = l.road_mask();
        for &b in &l.blocks {
            assert!(!road[l.cell_index(b)], "block {:?} on a road", b);
        }
    }

    /// A destination cell is never passed through by another route: this is what makes the
    /// sequential check-and-remove loop matter only for cars sharing their destination.
    fn check_destinations_are_terminal(l: &Layout) {
        for r in &l.routes {
            let dst = *r.last().unwrap();
            for other in &l.routes {
                if let Some(i) = other.iter().position(|&c| c == dst) {
                    assert_eq!(i, other.len() - 1, "{:?} is mid-route elsewhere", dst);
                }
            }
        }
    }

    #[test]
    fn easy_layout_matches_the_original_code() {
        let l = Layout::easy();
        check_routes_well_formed(&l);
        check_destinations_are_terminal(&l);
        assert_eq!((l.height, l.width), (7, 7));
        assert_eq!(l.blocks.len(), 20);
        assert!(l.blocks_visible);
        assert_eq!(l.routes.len(), 4);
        assert_eq!(l.sources[0].cell, (1, 4));
        assert_eq!(l.sources[0].heading, Heading::South);
        assert_eq!(l.sources[0].routes, vec![0, 2]);
        assert_eq!(l.sources[1].cell, (4, 1));
        assert_eq!(l.sources[1].heading, Heading::East);
        assert_eq!(l.sources[1].routes, vec![1, 3]);
        for r in &l.routes {
            assert_eq!(r.len(), 7);
        }
        assert_eq!(ends(&l, 0), vec![(7, 4), (4, 7)]);
        assert_eq!(ends(&l, 1), vec![(4, 7), (7, 4)]);
        // r3 turns east at the crossing.
        assert_eq!(l.routes[2][3], (4, 4));
        assert_eq!(l.routes[2][4], (4, 5));
        assert_eq!(l.road_mask().iter().filter(|&&b| b).count(), 13);
    }

    #[test]
    fn medium_layout_matches_the_original_code() {
        let l = Layout::medium();
        check_routes_well_formed(&l);
        check_destinations_are_terminal(&l);
        assert_eq!(l.routes.len(), 12);
        assert_eq!(l.blocks.len(), 44);
        assert!(!l.blocks_visible);
        let cells: Vec<Cell> = l.sources.iter().map(|s| s.cell).collect();
        assert_eq!(cells, vec![(1, 7), (7, 14), (8, 1), (14, 8)]);
        let headings: Vec<Heading> = l.sources.iter().map(|s| s.heading).collect();
        assert_eq!(
            headings,
            vec![Heading::South, Heading::West, Heading::East, Heading::North]
        );
        for s in 0..4 {
            assert_eq!(l.sources[s].routes, vec![3 * s, 3 * s + 1, 3 * s + 2]);
            assert_eq!(lengths(&l, s), vec![14, 13, 15], "source {}", s + 1);
        }
        assert_eq!(ends(&l, 0), vec![(14, 7), (7, 1), (8, 14)]);
        assert_eq!(ends(&l, 1), vec![(7, 1), (1, 8), (14, 7)]);
        assert_eq!(ends(&l, 2), vec![(8, 14), (14, 7), (1, 8)]);
        assert_eq!(ends(&l, 3), vec![(1, 8), (8, 14), (7, 1)]);
        // Right-hand traffic: r2 turns west on row 7, r3 turns east on row 8.
        assert_eq!(l.routes[1][6..8], [(7, 7), (7, 6)]);
        assert_eq!(l.routes[2][7..9], [(8, 7), (8, 8)]);
        assert_eq!(l.road_mask().iter().filter(|&&b| b).count(), 52);
    }

    #[test]
    fn hard_layout_matches_the_original_code() {
        let l = Layout::hard();
        check_routes_well_formed(&l);
        check_destinations_are_terminal(&l);
        assert_eq!(l.routes.len(), 56);
        let cells: Vec<Cell> = l.sources.iter().map(|s| s.cell).collect();
        assert_eq!(
            cells,
            vec![
                (6, 1),
                (1, 5),
                (1, 13),
                (5, 18),
                (18, 6),
                (14, 1),
                (13, 18),
                (18, 14)
            ]
        );
        let headings: Vec<Heading> = l.sources.iter().map(|s| s.heading).collect();
        use Heading::*;
        assert_eq!(
            headings,
            vec![East, South, South, West, North, East, West, North]
        );
        for k in 0..4 {
            assert_eq!(
                lengths(&l, 2 * k),
                vec![11, 19, 18, 26, 25, 17, 16],
                "A{}",
                k
            );
            assert_eq!(
                lengths(&l, 2 * k + 1),
                vec![9, 17, 18, 26, 27, 19, 20],
                "B{}",
                k
            );
            assert_eq!(
                l.sources[2 * k].routes,
                (14 * k..14 * k + 7).collect::<Vec<_>>()
            );
            assert_eq!(
                l.sources[2 * k + 1].routes,
                (14 * k + 7..14 * k + 14).collect::<Vec<_>>()
            );
        }
        assert_eq!(
            ends(&l, 0),
            vec![
                (1, 6),
                (1, 14),
                (6, 18),
                (14, 18),
                (18, 13),
                (18, 5),
                (13, 1)
            ]
        );
        assert_eq!(
            ends(&l, 1),
            vec![
                (5, 1),
                (13, 1),
                (18, 5),
                (18, 13),
                (14, 18),
                (6, 18),
                (1, 14)
            ]
        );
        // The rotated pairs' endpoints are the rotations of the base pair's.
        for rot in 1..4u8 {
            let k = rot as usize;
            let a: Vec<Cell> = ends(&l, 0).iter().map(|&c| rotate(c, 18, rot)).collect();
            let b: Vec<Cell> = ends(&l, 1).iter().map(|&c| rotate(c, 18, rot)).collect();
            assert_eq!(ends(&l, 2 * k), a);
            assert_eq!(ends(&l, 2 * k + 1), b);
        }
        assert_eq!(l.road_mask().iter().filter(|&&b| b).count(), 128);
    }
}
