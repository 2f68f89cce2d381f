//! Procedural building blocks: facades that close the view off the road.
//!
//! Blocks sit on a fixed world grid, one per cell, wherever the cell stands clear of every
//! road, curb, walkway and barrier, so every camera of every sample sees the same city. They
//! are background: the renderer finds them per image column (see [`BuildingGrid::skyline`]).

use super::build::hash64;
use super::grid::{Grid, GridSpec};
use super::ground::{GroundItem, V2};
use super::vertical::{Building, Vertical};

/// Side of a building cell.
const CELL_M: f32 = 16.0;
/// How far beyond the map the city goes on.
const MARGIN_M: f32 = 160.0;
/// Free space kept between a block and anything on the ground (including the sidewalk strip):
/// front yards, so facades stand back from the road as in a town.
const CLEARANCE_M: f32 = 5.0;
/// Share of free cells left as empty lots.
const EMPTY_LOT_SHARE: u64 = 15;
/// Height range of the blocks.
const MIN_HEIGHT_M: f32 = 6.0;
const MAX_HEIGHT_M: f32 = 30.0;
/// Most blocks kept per column: the first two met (a ray beside the first one's corner, off the
/// column's middle ray, sees the second), then each that rises above all before.
pub(crate) const MAX_FACADES: usize = 6;
const ALWAYS_KEPT: usize = 2;
/// Facades further than this are not looked for.
pub(crate) const MAX_RANGE_M: f32 = 240.0;

/// The blocks, bucketed one per cell.
#[derive(Debug, Clone)]
pub(crate) struct BuildingGrid {
    spec: GridSpec,
    /// Index into `buildings` per cell, or `u32::MAX`.
    cells: Vec<u32>,
    buildings: Vec<Building>,
}

/// The blocks one column of pixels may see, nearest first.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Skyline {
    pub blocks: [Building; MAX_FACADES],
    pub len: usize,
}

impl Skyline {
    /// The blocks, nearest first.
    pub fn blocks(&self) -> &[Building] {
        &self.blocks[..self.len.min(MAX_FACADES)]
    }
}

impl BuildingGrid {
    /// Places blocks around the primitives of a scene whose ground is indexed by `ground`.
    pub fn place(
        ground: &Grid<GroundItem>,
        verticals: &[Vertical],
        bounds: (V2, V2),
    ) -> BuildingGrid {
        let gs = ground.spec;
        // Occupancy of the ground cells: anything on the ground, or an upright primitive.
        let mut occupied: Vec<bool> = (0..gs.cell_count())
            .map(|c| !ground.items_in(c).is_empty())
            .collect();
        for v in verticals {
            let (min, max) = v.bounds();
            if let Some((lo, hi)) = gs.cell_range([min[0], min[1]], [max[0], max[1]]) {
                for iy in lo[1]..=hi[1] {
                    for ix in lo[0]..=hi[0] {
                        occupied[iy as usize * gs.nx as usize + ix as usize] = true;
                    }
                }
            }
        }
        let spec = GridSpec::covering(bounds.0, bounds.1, MARGIN_M, CELL_M);
        let mut cells = vec![u32::MAX; spec.cell_count()];
        let mut buildings = Vec::new();
        for iy in 0..spec.ny {
            for ix in 0..spec.nx {
                let h = hash64(((ix as u64) << 32) ^ iy as u64 ^ 0xB111_D111);
                if h % 100 < EMPTY_LOT_SHARE {
                    continue;
                }
                let r = spec.cell_rect(ix, iy);
                let inset = |k: u32| 1.0 + ((h >> (8 * k)) & 0xFF) as f32 / 255.0 * 2.5;
                let min = [r[0] + inset(1), r[1] + inset(2)];
                let max = [r[2] - inset(3), r[3] - inset(4)];
                let free = match gs.cell_range(
                    [min[0] - CLEARANCE_M, min[1] - CLEARANCE_M],
                    [max[0] + CLEARANCE_M, max[1] + CLEARANCE_M],
                ) {
                    None => true,
                    Some((lo, hi)) => (lo[1]..=hi[1]).all(|y| {
                        (lo[0]..=hi[0]).all(|x| !occupied[y as usize * gs.nx as usize + x as usize])
                    }),
                };
                if !free {
                    continue;
                }
                let height_m = MIN_HEIGHT_M
                    + ((h >> 40) & 0xFFFF) as f32 / 65535.0 * (MAX_HEIGHT_M - MIN_HEIGHT_M);
                cells[iy as usize * spec.nx as usize + ix as usize] = buildings.len() as u32;
                buildings.push(Building {
                    min,
                    max,
                    height_m,
                    style: (h >> 16) as u32,
                });
            }
        }
        BuildingGrid {
            spec,
            cells,
            buildings,
        }
    }

    pub fn len(&self) -> usize {
        self.buildings.len()
    }

    /// The building whose footprint holds `p`, if any.
    #[cfg(test)]
    pub fn at(&self, p: V2) -> Option<&Building> {
        let c = self.spec.cell_of(p)?;
        let b = self.buildings.get(*self.cells.get(c)? as usize)?;
        (p[0] >= b.min[0] && p[0] <= b.max[0] && p[1] >= b.min[1] && p[1] <= b.max[1]).then_some(b)
    }

    /// Walks the cells along the horizontal ray from `o` in unit direction `dir` and keeps
    /// the blocks it meets, nearest first: the first two, then each one taller in view than
    /// all before it (lower ones behind are hidden). `eye_z` is the viewer's height.
    pub fn skyline(&self, o: V2, dir: V2, eye_z: f32) -> Skyline {
        let mut out = Skyline::default();
        let s = &self.spec;
        let (gx, gy) = ((o[0] - s.x0) / s.cell_m, (o[1] - s.y0) / s.cell_m);
        let (nx, ny) = (s.nx as f32, s.ny as f32);
        // Enter the grid if the origin lies outside it.
        let mut t_enter = 0.0f32;
        let mut t_exit = MAX_RANGE_M / s.cell_m;
        for (g, d, n) in [(gx, dir[0], nx), (gy, dir[1], ny)] {
            if d.abs() < 1e-9 {
                if g < 0.0 || g >= n {
                    return out;
                }
            } else {
                let (a, b) = ((0.0 - g) / d, (n - g) / d);
                t_enter = t_enter.max(a.min(b));
                t_exit = t_exit.min(a.max(b));
            }
        }
        if t_enter > t_exit {
            return out;
        }
        let start = [
            gx + dir[0] * (t_enter + 1e-4),
            gy + dir[1] * (t_enter + 1e-4),
        ];
        let mut cell = [
            (start[0].floor().clamp(0.0, nx - 1.0)) as i64,
            (start[1].floor().clamp(0.0, ny - 1.0)) as i64,
        ];
        let step = [
            if dir[0] >= 0.0 { 1i64 } else { -1 },
            if dir[1] >= 0.0 { 1i64 } else { -1 },
        ];
        let next_t = |c: i64, g: f32, d: f32, st: i64| -> f32 {
            if d.abs() < 1e-9 {
                f32::INFINITY
            } else {
                let boundary = if st > 0 { (c + 1) as f32 } else { c as f32 };
                (boundary - g) / d
            }
        };
        let mut t_max = [
            next_t(cell[0], gx, dir[0], step[0]),
            next_t(cell[1], gy, dir[1], step[1]),
        ];
        let t_delta = [
            if dir[0].abs() < 1e-9 {
                f32::INFINITY
            } else {
                1.0 / dir[0].abs()
            },
            if dir[1].abs() < 1e-9 {
                f32::INFINITY
            } else {
                1.0 / dir[1].abs()
            },
        ];
        let mut best_slope = f32::NEG_INFINITY;
        loop {
            let ci = cell[1] as usize * s.nx as usize + cell[0] as usize;
            if let Some(b) = self
                .cells
                .get(ci)
                .and_then(|&i| self.buildings.get(i as usize))
                && let Some(t) = entry(b, o, dir)
            {
                let slope = (b.height_m - eye_z) / t.max(1e-3);
                if slope > best_slope || out.len < ALWAYS_KEPT {
                    best_slope = best_slope.max(slope);
                    out.blocks[out.len] = *b;
                    out.len += 1;
                    if out.len == MAX_FACADES {
                        return out;
                    }
                }
            }
            let axis = if t_max[0] < t_max[1] { 0 } else { 1 };
            if t_max[axis] > t_exit {
                return out;
            }
            cell[axis] += step[axis];
            t_max[axis] += t_delta[axis];
            if cell[0] < 0 || cell[1] < 0 || cell[0] >= s.nx as i64 || cell[1] >= s.ny as i64 {
                return out;
            }
        }
    }
}

/// Where a horizontal ray first enters a block's footprint.
fn entry(b: &Building, o: V2, d: V2) -> Option<f32> {
    let mut t0 = f32::NEG_INFINITY;
    let mut t1 = f32::INFINITY;
    for k in 0..2 {
        if d[k].abs() < 1e-9 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
            continue;
        }
        let (ta, tb) = ((b.min[k] - o[k]) / d[k], (b.max[k] - o[k]) / d[k]);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    (t0 > 0.0 && t0 <= t1).then_some(t0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn city() -> BuildingGrid {
        let spec = GridSpec::covering([0.0, 0.0], [1.0, 1.0], 0.0, 4.0);
        let ground: Grid<GroundItem> = Grid::from_entries(spec, Vec::new());
        BuildingGrid::place(&ground, &[], ([0.0, 0.0], [1.0, 1.0]))
    }

    #[test]
    fn empty_maps_are_surrounded_by_blocks() {
        let g = city();
        assert!(g.len() > 100);
        // Along the middle of a row of cells (the inset gaps between blocks are streets).
        let sky = g.skyline([0.5, 8.0], [1.0, 0.0], 1.5);
        assert!(!sky.blocks().is_empty());
        let f = sky.blocks()[0];
        assert!(f.min[0] > 0.5 && f.min[0] < 40.0, "{f:?}");
        for w in sky.blocks().windows(2) {
            assert!(w[1].min[0] > w[0].min[0], "nearest first");
        }
        for (i, b) in sky.blocks().iter().enumerate().skip(2) {
            assert!(
                sky.blocks()[..i]
                    .iter()
                    .all(|a| (b.height_m - 1.5) / b.min[0] > (a.height_m - 1.5) / a.min[0] - 1e-3),
                "each after the second rises above the ones before"
            );
        }
    }

    #[test]
    fn roads_keep_blocks_away() {
        // A road strip along y = 0 across the whole area.
        let spec = GridSpec::covering([-200.0, -5.0], [200.0, 5.0], 8.0, 4.0);
        let tri = |a: V2, b: V2, c: V2| {
            GroundItem::triangle(
                super::super::ground::ItemKind::RoadTriangle,
                super::super::GroundClass::Road,
                0,
                [a, b, c],
            )
            .unwrap()
        };
        let items = [
            tri([-200.0, -5.0], [200.0, -5.0], [200.0, 5.0]),
            tri([-200.0, -5.0], [200.0, 5.0], [-200.0, 5.0]),
        ];
        let mut entries = Vec::new();
        for it in items {
            for iy in 0..spec.ny {
                for ix in 0..spec.nx {
                    if it.may_touch(spec.cell_rect(ix, iy)) {
                        entries.push((iy * spec.nx + ix, 0, it));
                    }
                }
            }
        }
        let ground = Grid::from_entries(spec, entries);
        let g = BuildingGrid::place(&ground, &[], ([-200.0, -5.0], [200.0, 5.0]));
        for x in (-190..190).step_by(3) {
            for y in [-6.0, 0.0, 6.0] {
                assert!(
                    g.at([x as f32, y]).is_none(),
                    "block on the road at {x}, {y}"
                );
            }
        }
        let sky = g.skyline([0.0, 0.0], [0.0, 1.0], 1.5);
        assert!(
            !sky.blocks().is_empty() && sky.blocks()[0].min[1] >= 7.0,
            "{:?}",
            sky.blocks()[0]
        );
    }
}
