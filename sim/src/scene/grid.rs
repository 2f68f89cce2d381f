//! A uniform 2-D grid of items in compressed rows: the scene's spatial index.
//!
//! Items are copied into every cell they may touch, so that a point query reads one
//! contiguous slice with no indirection; within a cell, items keep the order of their sort key.

/// Where the cells of a grid lie, in the scene frame (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GridSpec {
    pub x0: f32,
    pub y0: f32,
    pub cell_m: f32,
    pub nx: u32,
    pub ny: u32,
}

/// Beyond this many cells the cell size grows: a pathological map must not exhaust memory.
const MAX_CELLS: u64 = 1 << 23;

impl GridSpec {
    /// A grid covering `[min, max]` plus `margin_m`, with cells of about `cell_m` (larger if the
    /// area would need more than [`MAX_CELLS`]).
    pub fn covering(min: [f32; 2], max: [f32; 2], margin_m: f32, cell_m: f32) -> GridSpec {
        // Callers skip non-finite items, but a grid must never be sized from infinity.
        let finite = min.iter().chain(&max).all(|v| v.is_finite());
        let (min, max) = if finite {
            (min, max)
        } else {
            ([0.0; 2], [1.0; 2])
        };
        let (x0, y0) = (min[0] - margin_m, min[1] - margin_m);
        let (w, h) = (
            (max[0] - min[0] + 2.0 * margin_m).max(1.0),
            (max[1] - min[1] + 2.0 * margin_m).max(1.0),
        );
        let mut cell = cell_m;
        while ((w / cell).ceil() as u64) * ((h / cell).ceil() as u64) > MAX_CELLS {
            cell *= 2.0;
        }
        GridSpec {
            x0,
            y0,
            cell_m: cell,
            nx: (w / cell).ceil().max(1.0) as u32,
            ny: (h / cell).ceil().max(1.0) as u32,
        }
    }

    pub fn cell_count(&self) -> usize {
        self.nx as usize * self.ny as usize
    }

    /// The cell holding `p`, if inside the grid.
    #[inline(always)]
    pub fn cell_of(&self, p: [f32; 2]) -> Option<usize> {
        let fx = (p[0] - self.x0) / self.cell_m;
        let fy = (p[1] - self.y0) / self.cell_m;
        // Negated comparisons also reject NaN.
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (ix, iy) = (fx as u32, fy as u32);
        if ix >= self.nx || iy >= self.ny {
            return None;
        }
        Some(iy as usize * self.nx as usize + ix as usize)
    }

    /// The inclusive cell index ranges overlapped by a box, clamped to the grid; `None` if the
    /// box misses the grid.
    pub fn cell_range(&self, min: [f32; 2], max: [f32; 2]) -> Option<([u32; 2], [u32; 2])> {
        let lo_x = ((min[0] - self.x0) / self.cell_m).floor();
        let lo_y = ((min[1] - self.y0) / self.cell_m).floor();
        let hi_x = ((max[0] - self.x0) / self.cell_m).floor();
        let hi_y = ((max[1] - self.y0) / self.cell_m).floor();
        if !(hi_x >= 0.0 && hi_y >= 0.0 && lo_x < self.nx as f32 && lo_y < self.ny as f32) {
            return None;
        }
        let clamp = |v: f32, n: u32| v.max(0.0).min((n - 1) as f32) as u32;
        Some((
            [clamp(lo_x, self.nx), clamp(lo_y, self.ny)],
            [clamp(hi_x, self.nx), clamp(hi_y, self.ny)],
        ))
    }

    /// The rectangle `[x0, y0, x1, y1]` of a cell.
    pub fn cell_rect(&self, ix: u32, iy: u32) -> [f32; 4] {
        let x = self.x0 + ix as f32 * self.cell_m;
        let y = self.y0 + iy as f32 * self.cell_m;
        [x, y, x + self.cell_m, y + self.cell_m]
    }
}

/// Items bucketed by cell, in compressed-row form.
#[derive(Debug, Clone)]
pub(crate) struct Grid<T> {
    pub spec: GridSpec,
    start: Vec<u32>,
    items: Vec<T>,
}

impl<T: Copy> Grid<T> {
    /// Builds the grid from `(cell, key, item)` entries; items of one cell are ordered by key.
    pub fn from_entries(spec: GridSpec, mut entries: Vec<(u32, u32, T)>) -> Grid<T> {
        entries.sort_by_key(|e| (e.0, e.1));
        let mut start = vec![0u32; spec.cell_count() + 1];
        for e in &entries {
            start[e.0 as usize + 1] += 1;
        }
        for i in 1..start.len() {
            start[i] += start[i - 1];
        }
        let items = entries.into_iter().map(|e| e.2).collect();
        Grid { spec, start, items }
    }

    /// The items of the cell holding `p` (empty outside the grid).
    #[inline(always)]
    pub fn items_at(&self, p: [f32; 2]) -> &[T] {
        match self.spec.cell_of(p) {
            Some(c) => self.items_in(c),
            None => &[],
        }
    }

    /// The items of cell `c` (row-major index).
    #[inline(always)]
    pub fn items_in(&self, c: usize) -> &[T] {
        let (a, b) = (self.start.get(c), self.start.get(c + 1));
        match (a, b) {
            (Some(&a), Some(&b)) => self.items.get(a as usize..b as usize).unwrap_or(&[]),
            _ => &[],
        }
    }

    /// Number of stored (cell, item) entries.
    pub fn entry_count(&self) -> usize {
        self.items.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_land_in_their_cells_in_key_order() {
        let spec = GridSpec::covering([0.0, 0.0], [10.0, 10.0], 0.0, 5.0);
        assert_eq!((spec.nx, spec.ny), (2, 2));
        let g = Grid::from_entries(spec, vec![(3, 2, 'b'), (0, 0, 'x'), (3, 1, 'a')]);
        assert_eq!(g.items_at([7.0, 7.0]), &['a', 'b']);
        assert_eq!(g.items_at([1.0, 1.0]), &['x']);
        assert!(g.items_at([7.0, 1.0]).is_empty());
        assert!(g.items_at([-1.0, 1.0]).is_empty());
        assert!(g.items_at([f32::NAN, 1.0]).is_empty());
        assert!(g.items_at([11.0, 1.0]).is_empty());
    }

    #[test]
    fn cell_range_clamps_and_rejects_outside_boxes() {
        let spec = GridSpec::covering([0.0, 0.0], [10.0, 10.0], 0.0, 5.0);
        assert_eq!(
            spec.cell_range([-3.0, 2.0], [6.0, 20.0]),
            Some(([0, 0], [1, 1]))
        );
        assert_eq!(spec.cell_range([20.0, 2.0], [30.0, 3.0]), None);
    }

    #[test]
    fn huge_areas_get_coarser_cells() {
        let spec = GridSpec::covering([0.0, 0.0], [1.0e6, 1.0e6], 0.0, 1.0);
        assert!(spec.cell_count() as u64 <= MAX_CELLS);
    }
}
