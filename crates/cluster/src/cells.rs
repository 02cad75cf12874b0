//! A grid of cells whose diagonal is below the clustering radius, so the points of one
//! cell are all neighbours of each other ("cliques"), with the list of cell pairs that
//! can hold neighbours.
//!
//! This is the grid of grid-based exact DBSCAN (Gunawan, "A faster algorithm for
//! DBSCAN", 2013; Gan and Tao, SIGMOD 2015; Wang, Gu and Shun, "Theoretically-Efficient
//! and Practical Parallel DBSCAN", SIGMOD 2020, §3): with side `r / √3`, a cell holding
//! `min_points` points is all core, and two cells are connected as soon as one pair of
//! their points is, so most work is per cell, not per point pair. Cells that can hold
//! neighbours of each other are at most two cells apart along each axis.
//!
//! Built without comparison sorts: points get a packed cell key and are radix-sorted by
//! it (x fastest) so that a cell's points, and a row of cells (same y, z), are
//! contiguous, and neighbour pairs come from sweeping each row against the 12 rows
//! ahead of it (found by cursors that only move forward, not per cell pair).

use lidarflow_cloud::sort::radix_sort_by_key;

/// Bits per axis of a packed cell key (three axes fit a u64).
const AXIS_BITS: u32 = 21;
/// Largest cell coordinate along an axis; coordinates beyond are clamped onto it.
/// Clamping is monotone, so neighbours stay within two cells, but a clamped cell is
/// no longer a clique (it is flagged and treated point by point).
const AXIS_MAX: i64 = (1 << AXIS_BITS) - 1;
/// Relative shrink of the cell below `r / √3`: keeps a cell's diagonal strictly below
/// `r` despite rounding in the cell computation (f64 error is ~1e-10 cell at the
/// largest coordinate, far below this margin).
const CELL_SHRINK: f64 = 1e-6;
/// Marks an empty hash slot.
const EMPTY: u32 = u32::MAX;

/// Points sorted into clique cells, with each cell's neighbour cells.
#[derive(Debug, Default, Clone)]
pub(crate) struct CellGrid {
    /// Columns ([`CellGrid::build_columns`]): the z axis is not cut into cells.
    flat: bool,
    inv_cell: f64,
    origin: [f64; 3],
    /// Per stored point (cell order, source order inside a cell): coordinates.
    pub(crate) xs: Vec<f32>,
    pub(crate) ys: Vec<f32>,
    pub(crate) zs: Vec<f32>,
    /// Per stored point: its index in the slice given to [`CellGrid::build`].
    pub(crate) source: Vec<u32>,
    /// Per source index: where it is stored.
    pub(crate) stored_of: Vec<u32>,
    /// Per stored point: its cell.
    pub(crate) cell_of: Vec<u32>,
    /// Per cell (sorted by key): packed coordinates.
    cell_key: Vec<u64>,
    /// Per cell: first stored point; one extra entry at the end.
    cell_start: Vec<u32>,
    /// Per cell: all its points are closer than the radius to each other.
    pub(crate) clique: Vec<bool>,
    /// Per cell: the bounding box of its points (min, max corner).
    bounds: Vec<([f32; 3], [f32; 3])>,
    /// Per cell: its neighbour cells (both directions), `adj_start` indexes `adj`.
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    /// Scratch of the build: per point its packed cell key, its key packed to the
    /// frame's extent, and the radix sort's order.
    point_key: Vec<u64>,
    sort_key: Vec<u64>,
    key_tmp: Vec<u64>,
    order: Vec<u32>,
    order_tmp: Vec<u32>,
    /// Write cursors of the adjacency.
    rank: Vec<u32>,
    rows: Vec<(u64, u32, u32)>,
    row_table: Vec<u32>,
    row_shift: u32,
    pairs: Vec<(u32, u32)>,
}

impl CellGrid {
    /// Sorts `xyz` (finite coordinates, fewer than `u32::MAX` points) into clique
    /// cells of side just below `radius_m / √3` (`radius_m` finite, > 0), with cell
    /// bounds and rows; with `pairs`, also the neighbour pairs and the adjacency
    /// ([`CellGrid::pairs`], [`CellGrid::neighbours`]); without, visit the pairs with
    /// [`CellGrid::for_each_pair`].
    pub(crate) fn build(&mut self, xyz: &[[f32; 3]], radius_m: f32, pairs: bool) {
        self.flat = false;
        self.build_cells(xyz, f64::from(radius_m) / 3f64.sqrt() * (1.0 - CELL_SHRINK));
        let cells = self.cell_key.len();
        self.bounds.clear();
        for c in 0..cells {
            let mut b = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for s in self.range(c) {
                let p = [self.xs[s], self.ys[s], self.zs[s]];
                for a in 0..3 {
                    b.0[a] = b.0[a].min(p[a]);
                    b.1[a] = b.1[a].max(p[a]);
                }
            }
            self.bounds.push(b);
        }
        self.build_rows();
        if pairs {
            self.build_pairs();
        } else {
            self.pairs.clear();
            self.adj.clear();
            self.adj_start.clear();
        }
    }

    /// Sorts `xyz` into cells of side at least `cell_m` (finite, > 0) and finds the
    /// rows; no bounds or pairs (for the normals' searches).
    pub(crate) fn build_plain(&mut self, xyz: &[[f32; 3]], cell_m: f32) {
        self.flat = false;
        self.build_cells(xyz, f64::from(cell_m) * (1.0 + CELL_SHRINK));
        self.bounds.clear();
        self.build_rows();
        self.pairs.clear();
        self.adj.clear();
        self.adj_start.clear();
    }

    /// Sorts `xyz` into vertical columns: cells of side at least `cell_m` (finite and
    /// positive) in x and y, unbounded in z (every cell is in z cell 0, so the rows are
    /// the y lines and [`CellGrid::for_each_pair`] visits the columns up to two apart in
    /// x and y). A column keeps its points in source order. No bounds or pair list.
    pub(crate) fn build_columns(&mut self, xyz: &[[f32; 3]], cell_m: f32) {
        self.flat = true;
        self.build_cells(xyz, f64::from(cell_m) * (1.0 + CELL_SHRINK));
        self.bounds.clear();
        self.build_rows();
        self.pairs.clear();
        self.adj.clear();
        self.adj_start.clear();
    }

    /// Sorts the points into cells of side `cell` (metres), the cells by key, and
    /// stores the points cell by cell.
    ///
    /// One least-significant-digit radix sort of the points by their cell key, packed
    /// to the bits the frame's extent needs (Knuth, TAOCP vol. 3, §5.2.5): stable, so
    /// a cell keeps its points in source order, and no hash table or comparison sort.
    fn build_cells(&mut self, xyz: &[[f32; 3]], cell: f64) {
        let n = xyz.len();
        self.inv_cell = 1.0 / cell;
        let mut origin = [f64::INFINITY; 3];
        for p in xyz {
            for axis in 0..3 {
                origin[axis] = origin[axis].min(f64::from(p[axis]));
            }
        }
        self.origin = if n == 0 { [0.0; 3] } else { origin };

        // Cell coordinates, and the bits each axis needs in this frame.
        self.point_key.clear();
        let mut top = 0u64;
        let mut top_axis = [0u64; 3];
        for p in xyz {
            let key = self.key_of(p);
            top |= key;
            self.point_key.push(key);
        }
        let m = AXIS_MAX as u64;
        for (axis, t) in top_axis.iter_mut().enumerate() {
            *t = (top >> (axis as u32 * AXIS_BITS)) & m;
        }
        let bits = top_axis.map(|t| u64::BITS - t.leading_zeros());
        let (shift_y, shift_z) = (bits[0], bits[0] + bits[1]);
        self.sort_key.clear();
        self.sort_key.extend(self.point_key.iter().map(|&k| {
            let (x, y, z) = unpack(k);
            (x as u64) | ((y as u64) << shift_y) | ((z as u64) << shift_z)
        }));
        let total_bits = bits[0] + bits[1] + bits[2];

        // LSD radix sort of the indices by `sort_key`'s `total_bits` (about 25 for a
        // street scan: three passes); the keys move with the indices.
        self.order.clear();
        self.order.extend(0..n as u32);
        radix_sort_by_key(
            &mut self.order,
            &mut self.sort_key,
            &mut self.order_tmp,
            &mut self.key_tmp,
            total_bits,
        );

        // Cells are the runs of equal keys; store the points in sorted order.
        for v in [&mut self.xs, &mut self.ys, &mut self.zs] {
            v.clear();
            v.resize(n, 0.0);
        }
        for v in [&mut self.source, &mut self.stored_of, &mut self.cell_of] {
            v.clear();
            v.resize(n, 0);
        }
        self.cell_key.clear();
        self.cell_start.clear();
        self.clique.clear();
        let mut previous = None;
        for (at, &i) in self.order.iter().enumerate() {
            let i = i as usize;
            let key = self.point_key[i];
            if previous != Some(key) {
                previous = Some(key);
                self.cell_key.push(key);
                self.cell_start.push(at as u32);
                let (x, y, z) = unpack(key);
                self.clique
                    .push(x != AXIS_MAX && y != AXIS_MAX && z != AXIS_MAX);
            }
            let p = xyz[i];
            self.xs[at] = p[0];
            self.ys[at] = p[1];
            self.zs[at] = p[2];
            self.source[at] = i as u32;
            self.stored_of[i] = at as u32;
            self.cell_of[at] = self.cell_key.len() as u32 - 1;
        }
        self.cell_start.push(n as u32);
    }

    /// Squared distance from stored point `s` to the bounding box of cell `c` (f32;
    /// compare with a margin).
    #[inline]
    pub(crate) fn gap_sq_to_cell(&self, s: usize, c: usize) -> f32 {
        let (lo, hi) = self.bounds[c];
        let p = [self.xs[s], self.ys[s], self.zs[s]];
        let mut sq = 0.0;
        for a in 0..3 {
            let g = (lo[a] - p[a]).max(p[a] - hi[a]).max(0.0);
            sq += g * g;
        }
        sq
    }

    /// Squared distance between the bounding boxes of cells `a` and `b` (f32).
    #[inline]
    pub(crate) fn gap_sq_between(&self, a: usize, b: usize) -> f32 {
        let ((alo, ahi), (blo, bhi)) = (self.bounds[a], self.bounds[b]);
        let mut sq = 0.0;
        for k in 0..3 {
            let g = (alo[k] - bhi[k]).max(blo[k] - ahi[k]).max(0.0);
            sq += g * g;
        }
        sq
    }

    /// Rows: runs of cells with the same (y, z), and a hash table to find them.
    fn build_rows(&mut self) {
        let cells = self.cell_key.len();
        self.rows.clear();
        for c in 0..cells {
            let row = self.cell_key[c] >> AXIS_BITS;
            match self.rows.last_mut() {
                Some(last) if last.0 == row => last.2 = c as u32 + 1,
                _ => self.rows.push((row, c as u32, c as u32 + 1)),
            }
        }
        let slots = (2 * self.rows.len()).next_power_of_two().max(16);
        self.row_table.clear();
        self.row_table.resize(slots, EMPTY);
        self.row_shift = 64 - slots.trailing_zeros();
        let mask = slots - 1;
        for (r, row) in self.rows.iter().enumerate() {
            let mut slot = hash(row.0, self.row_shift);
            while self.row_table[slot] != EMPTY {
                slot = (slot + 1) & mask;
            }
            self.row_table[slot] = r as u32;
        }
    }

    /// Calls `visit(a, b)` once for each unordered pair of cells that may hold
    /// neighbours of each other (a < b), row by row: the cells up to two ahead in x in
    /// the same row, then the 12 rows ahead ((dy, dz) = (1, 0), (2, 0), then dy in
    /// -2..=2 for dz = 1 and 2: with the row itself, each unordered pair once), swept
    /// with two pointers.
    pub(crate) fn for_each_pair(&self, mut visit: impl FnMut(u32, u32)) {
        let x_of = |key: u64| (key & AXIS_MAX as u64) as i64;
        let mut cursors = [0usize; 3];
        for r in 0..self.rows.len() {
            let (row, first, end) = self.rows[r];
            // Along the row itself: cells up to two ahead in x.
            for a in first..end {
                let xa = x_of(self.cell_key[a as usize]);
                for b in a + 1..end {
                    if x_of(self.cell_key[b as usize]) > xa + 2 {
                        break;
                    }
                    visit(a, b);
                }
            }
            // The 12 rows ahead, in the order above: for each dz, the rows
            // (y + dy_lo ..= y + 2, z + dz) are contiguous in the sorted rows, and where
            // they start only moves forward from one row to the next, so one cursor per
            // dz finds them (no hash lookups).
            let (y, z) = ((row & AXIS_MAX as u64) as i64, (row >> AXIS_BITS) as i64);
            for dz in 0..3 {
                let z2 = z + dz;
                if z2 > AXIS_MAX {
                    break;
                }
                let dy_lo = if dz == 0 { 1 } else { -2 };
                let row_key = |y: i64| (y.clamp(0, AXIS_MAX) as u64) | ((z2 as u64) << AXIS_BITS);
                let (lo_key, hi_key) = (row_key(y + dy_lo), row_key(y + 2));
                let cursor = &mut cursors[dz as usize];
                while *cursor < self.rows.len() && self.rows[*cursor].0 < lo_key {
                    *cursor += 1;
                }
                for &(other_row, first2, end2) in &self.rows[*cursor..] {
                    if other_row > hi_key {
                        break;
                    }
                    // Two-pointer sweep: cells of the other row with |x2 - x| <= 2.
                    let mut lo = first2;
                    for a in first..end {
                        let xa = x_of(self.cell_key[a as usize]);
                        while lo < end2 && x_of(self.cell_key[lo as usize]) < xa - 2 {
                            lo += 1;
                        }
                        for b in lo..end2 {
                            if x_of(self.cell_key[b as usize]) > xa + 2 {
                                break;
                            }
                            visit(a, b);
                        }
                    }
                }
            }
        }
    }

    /// The neighbouring cell pairs by sweeping rows, then the adjacency.
    fn build_pairs(&mut self) {
        let cells = self.cell_key.len();
        let mut pairs = std::mem::take(&mut self.pairs);
        pairs.clear();
        self.for_each_pair(|a, b| pairs.push((a, b)));
        self.pairs = pairs;

        // Adjacency in both directions (CSR).
        self.adj_start.clear();
        self.adj_start.resize(cells + 1, 0);
        for &(a, b) in &self.pairs {
            self.adj_start[a as usize + 1] += 1;
            self.adj_start[b as usize + 1] += 1;
        }
        for c in 0..cells {
            self.adj_start[c + 1] += self.adj_start[c];
        }
        self.adj.clear();
        self.adj.resize(self.pairs.len() * 2, 0);
        // Reuse `rank` as the write cursor per cell.
        self.rank.clear();
        self.rank.extend_from_slice(&self.adj_start[..cells]);
        for &(a, b) in &self.pairs {
            let at = &mut self.rank[a as usize];
            self.adj[*at as usize] = b;
            *at += 1;
            let at = &mut self.rank[b as usize];
            self.adj[*at as usize] = a;
            *at += 1;
        }
    }

    /// The rows: (packed y, z; first cell; end cell), sorted by (z, y).
    pub(crate) fn rows(&self) -> &[(u64, u32, u32)] {
        &self.rows
    }

    /// The (y, z) cell coordinates of a packed row key.
    pub(crate) fn row_yz(row: u64) -> (i64, i64) {
        ((row & AXIS_MAX as u64) as i64, (row >> AXIS_BITS) as i64)
    }

    /// The row at cell coordinates (y, z), if any cell is in it.
    pub(crate) fn row_at(&self, y: i64, z: i64) -> Option<usize> {
        if !(0..=AXIS_MAX).contains(&y) || !(0..=AXIS_MAX).contains(&z) {
            return None;
        }
        self.row(y as u64 | ((z as u64) << AXIS_BITS))
    }

    /// The x cell coordinate of cell `c`.
    #[inline]
    pub(crate) fn cell_x(&self, c: usize) -> i64 {
        (self.cell_key[c] & AXIS_MAX as u64) as i64
    }

    /// The stored points of cells `first..end` (contiguous).
    #[inline]
    pub(crate) fn span(&self, first: usize, end: usize) -> std::ops::Range<usize> {
        self.cell_start[first] as usize..self.cell_start[end] as usize
    }

    /// The box of the cells x in `x_lo..=x_hi` of the row at (y, z), padded outwards
    /// by more than f32 rounding, or `None` when it touches the clamping boundary.
    pub(crate) fn span_box(
        &self,
        x_lo: i64,
        x_hi: i64,
        y: i64,
        z: i64,
    ) -> Option<([f32; 3], [f32; 3])> {
        if x_hi == AXIS_MAX || y == AXIS_MAX || z == AXIS_MAX {
            return None;
        }
        let cell = 1.0 / self.inv_cell;
        let lo = [x_lo as f64, y as f64, z as f64];
        let hi = [x_hi as f64 + 1.0, y as f64 + 1.0, z as f64 + 1.0];
        let pad = |v: f64| 1e-5 * (1.0 + v.abs());
        let mut b = ([0.0f32; 3], [0.0f32; 3]);
        for a in 0..3 {
            let l = self.origin[a] + lo[a] * cell;
            let h = self.origin[a] + hi[a] * cell;
            b.0[a] = (l - pad(l)) as f32;
            b.1[a] = (h + pad(h)) as f32;
        }
        Some(b)
    }

    /// The row with packed (y, z) `row`, if any cell is in it.
    fn row(&self, row: u64) -> Option<usize> {
        let mask = self.row_table.len() - 1;
        let mut slot = hash(row, self.row_shift);
        loop {
            let r = self.row_table[slot];
            if r == EMPTY {
                return None;
            }
            if self.rows[r as usize].0 == row {
                return Some(r as usize);
            }
            slot = (slot + 1) & mask;
        }
    }

    /// Number of cells.
    pub(crate) fn cells(&self) -> usize {
        self.cell_key.len()
    }

    /// Stored-point range of cell `c`.
    #[inline]
    pub(crate) fn range(&self, c: usize) -> std::ops::Range<usize> {
        self.cell_start[c] as usize..self.cell_start[c + 1] as usize
    }

    /// The cells that may hold neighbours of cell `c`'s points (not `c` itself).
    #[inline]
    pub(crate) fn neighbours(&self, c: usize) -> &[u32] {
        &self.adj[self.adj_start[c] as usize..self.adj_start[c + 1] as usize]
    }

    /// Each unordered pair of neighbouring cells once, as (lower, higher) index.
    pub(crate) fn pairs(&self) -> &[(u32, u32)] {
        &self.pairs
    }

    /// The packed cell coordinates of a point.
    #[inline]
    fn key_of(&self, p: &[f32; 3]) -> u64 {
        let axis = |a: usize| {
            // Non-negative (the origin is the minimum), so truncation is the floor; `as`
            // saturates huge values, and the clamp bounds them.
            let c = (f64::from(p[a]) - self.origin[a]) * self.inv_cell;
            (c as i64).clamp(0, AXIS_MAX)
        };
        let z = if self.flat { 0 } else { axis(2) };
        pack(axis(0), axis(1), z)
    }
}

/// Fibonacci hashing: the top bits of key * 2^64 / phi.
#[inline]
fn hash(key: u64, shift: u32) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> shift) as usize
}

#[inline]
fn pack(cx: i64, cy: i64, cz: i64) -> u64 {
    (cx as u64) | ((cy as u64) << AXIS_BITS) | ((cz as u64) << (2 * AXIS_BITS))
}

#[inline]
fn unpack(key: u64) -> (i64, i64, i64) {
    let m = AXIS_MAX as u64;
    (
        (key & m) as i64,
        ((key >> AXIS_BITS) & m) as i64,
        ((key >> (2 * AXIS_BITS)) & m) as i64,
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn cloud() -> Vec<[f32; 3]> {
        (0..400)
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin() * 3.0, (t * 1.3).cos() * 3.0, t * 0.02 - 2.0]
            })
            .collect()
    }

    #[test]
    fn cells_are_cliques_and_neighbours_are_listed() {
        let pts = cloud();
        let radius = 0.6f32;
        let mut grid = CellGrid::default();
        grid.build(&pts, radius, true);
        let n = pts.len();
        let cell_of = |s: usize| grid.cell_of[s] as usize;
        for s in 0..n {
            for t in 0..n {
                let d2 = (grid.xs[s] - grid.xs[t]).powi(2)
                    + (grid.ys[s] - grid.ys[t]).powi(2)
                    + (grid.zs[s] - grid.zs[t]).powi(2);
                let (a, b) = (cell_of(s), cell_of(t));
                if a == b {
                    assert!(d2 < radius * radius, "same cell but {d2}");
                } else if d2 < radius * radius {
                    assert!(grid.neighbours(a).contains(&(b as u32)), "{a} {b} missing");
                }
            }
        }
        for i in 0..n {
            let s = grid.stored_of[i] as usize;
            assert_eq!(grid.source[s] as usize, i);
            assert_eq!([grid.xs[s], grid.ys[s], grid.zs[s]], pts[i]);
            assert!(grid.range(cell_of(s)).contains(&s));
        }
        // Pairs are unique and symmetric in the adjacency.
        let mut seen = std::collections::HashSet::new();
        for &(a, b) in grid.pairs() {
            assert!(a < b && seen.insert((a, b)));
            assert!(grid.neighbours(b as usize).contains(&a));
        }
        assert!(grid.clique.iter().all(|&c| c));
    }

    #[test]
    fn far_apart_coordinates_clamp_into_non_clique_cells() {
        let pts = [[0.0, 0.0, 0.0], [1e30, -1e30, 3e38], [-1e30, 1e30, 3e38]];
        let mut grid = CellGrid::default();
        grid.build(&pts, 1e-3, true);
        let total: usize = (0..grid.cells()).map(|c| grid.range(c).len()).sum();
        assert_eq!(total, 3);
        assert!(grid.clique.iter().any(|&c| !c));
    }
}
