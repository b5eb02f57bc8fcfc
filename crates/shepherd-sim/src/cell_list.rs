//! The cell list of the cutoff interaction ([`InteractionEval::Cutoff`](crate::InteractionEval)):
//! a uniform grid over the herders, the scalar per-target sums of both engines, and the fast
//! engine's vectorised sum over the targets of one cell ([`CellForces`]).
//!
//! Summation order, which fixes the bits: a target sums the herders of the 3 × 3 cells around
//! its own, "rows up, cells left to right, herders by index", adding a pair only when it is
//! closer than the cutoff. [`CellForces`] keeps that order in every lane: the targets of one
//! cell share the same herder list, so they are the lanes of one vector, and a pair beyond the
//! cutoff adds an exact `+0` in its lane (the accumulator starts at `+0` and is never `−0`, so
//! adding `+0` leaves its bits unchanged).

use crate::Vec2;
#[cfg(test)]
use crate::fast::pair_repulsion_fast;
use crate::fast::{Isa, Lanes, coef_r2_v};
use crate::kernel::pair_repulsion;

/// A uniform grid over the herders' bounding box with cells at least the cutoff radius wide,
/// so a target's interacting herders lie in its own and the 8 neighbouring cells.
///
/// Herder positions are stored sorted by cell (row-major), within a cell in index order, so the
/// 3 cells of one grid row are one contiguous slice: a target visits 3 slices, and sums its
/// herders in exactly the order "rows up, cells left to right, herders by index".
#[derive(Debug, Clone, Default)]
pub(crate) struct CellGrid {
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// Per herder, its cell.
    key: Vec<usize>,
    /// `start[c]..start[c + 1]` is cell `c`'s range in `pos`.
    start: Vec<usize>,
    /// Per herder, its slot in `pos`.
    fill: Vec<usize>,
    /// Herder positions sorted by cell.
    pos: Vec<Vec2>,
}

impl CellGrid {
    pub(crate) fn build(&mut self, herders: &[Vec2], rc: f64) {
        let n = herders.len();
        let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
        for h in herders {
            lo = lo.inf(h);
            hi = hi.sup(h);
        }
        if n == 0 {
            lo = Vec2::zeros();
            hi = Vec2::zeros();
        }
        let ext = hi - lo;
        // Keep the grid at most ~4 cells per herder: coarser cells stay correct (>= rc).
        let max_cells = (4 * n + 16) as f64;
        let mut cell = rc;
        if (ext.x / cell + 1.0) * (ext.y / cell + 1.0) > max_cells {
            cell = cell.max(((ext.x + rc) * (ext.y + rc) / max_cells).sqrt());
        }
        // The rule above sizes near-square boxes; a long thin box (herders far apart along a
        // line) would still get up to ~√(extent) cells, beyond memory or `usize` for a herder
        // far away. Then size cells so the whole box has at most `max_cells` of them, and fall
        // back to one cell if even that is not representable (extent overflowing to inf).
        let fits = |cell: f64| (ext.x / cell + 1.0) * (ext.y / cell + 1.0) <= 16.0 * max_cells;
        if !fits(cell) {
            cell = rc.max(fitting_cell(ext.x, ext.y, max_cells));
            if !fits(cell) {
                cell = f64::INFINITY;
            }
        }
        self.origin = lo;
        self.cell = cell;
        self.nx = axis_cells(ext.x, cell);
        self.ny = axis_cells(ext.y, cell);
        let mut key = std::mem::take(&mut self.key);
        key.clear();
        key.extend(herders.iter().map(|h| self.index(h)));
        self.key = key;
        counting_sort(
            &self.key,
            self.nx * self.ny,
            &mut self.start,
            &mut self.fill,
        );
        self.pos.clear();
        self.pos.resize(n, Vec2::zeros());
        for (h, &slot) in herders.iter().zip(&self.fill) {
            self.pos[slot] = *h;
        }
        // Herders within a cell stay in index order (counting sort is stable).
    }

    /// `p`'s position in cell units from the grid's origin (its cell is the floor of each).
    #[inline]
    fn cell_coords(&self, p: &Vec2) -> (f64, f64) {
        (
            (p.x - self.origin.x) / self.cell,
            (p.y - self.origin.y) / self.cell,
        )
    }

    #[inline]
    fn coords(&self, p: &Vec2) -> (i64, i64) {
        let (qx, qy) = self.cell_coords(p);
        (floor_i64(qx), floor_i64(qy))
    }

    #[inline]
    fn index(&self, p: &Vec2) -> usize {
        let (cx, cy) = self.coords(p);
        let cx = cx.clamp(0, self.nx as i64 - 1);
        let cy = cy.clamp(0, self.ny as i64 - 1);
        cy as usize * self.nx + cx as usize
    }

    #[inline]
    pub(crate) fn interaction(&self, t: Vec2, rc: f64, beta: f64, lambda: f64) -> Vec2 {
        self.interaction_with(t, rc, |t, h| pair_repulsion(t, h, beta, lambda))
    }

    /// [`Self::interaction`] with the fast engine's pair force (`s = 2β/λ`): the reference that
    /// [`CellForces`] reproduces bit for bit.
    #[cfg(test)]
    #[inline]
    pub(crate) fn interaction_fast(&self, t: Vec2, rc: f64, lambda: f64, s: f64) -> Vec2 {
        self.interaction_with(t, rc, |t, h| pair_repulsion_fast(t, h, lambda, s))
    }

    /// The herders a point in cell `(cx, cy)` may interact with: up to 3 ranges of `pos` (the
    /// rows `cy − 1 ..= cy + 1` of the 3 cells `cx − 1 ..= cx + 1`, clipped to the grid), in
    /// summation order; the count of ranges used. Saturating: a point far outside the herders'
    /// box has saturated cell coordinates (±i64::MAX), and its neighbourhood is then empty, in
    /// every build profile.
    #[inline(always)]
    fn neighbour_rows(&self, cx: i64, cy: i64) -> ([(usize, usize); 3], usize) {
        let mut rows = [(0usize, 0usize); 3];
        let mut nrows = 0;
        let x0 = cx.saturating_sub(1).max(0);
        let x1 = cx.saturating_add(1).min(self.nx as i64 - 1);
        if x0 <= x1 {
            for gy in cy.saturating_sub(1).max(0)..=cy.saturating_add(1).min(self.ny as i64 - 1) {
                let row = gy as usize * self.nx;
                rows[nrows] = (
                    self.start[row + x0 as usize],
                    self.start[row + x1 as usize + 1],
                );
                nrows += 1;
            }
        }
        (rows, nrows)
    }

    #[inline(always)]
    fn interaction_with(&self, t: Vec2, rc: f64, pair: impl Fn(Vec2, Vec2) -> Vec2) -> Vec2 {
        let (cx, cy) = self.coords(&t);
        let mut f = Vec2::zeros();
        let rc2 = rc * rc;
        let (rows, nrows) = self.neighbour_rows(cx, cy);
        for &(a, b) in &rows[..nrows] {
            for &h in &self.pos[a..b] {
                if (t - h).norm_squared() < rc2 {
                    f += pair(t, h);
                }
            }
        }
        f
    }
}

/// A stable counting sort of the items `0..keys.len()` into `buckets` buckets by `keys[i]`
/// (each `< buckets`): afterwards `start[b]..start[b + 1]` is bucket `b`'s range and `slot[i]`
/// item `i`'s place in it (items of one bucket in index order). Reuses both vectors.
fn counting_sort(keys: &[usize], buckets: usize, start: &mut Vec<usize>, slot: &mut Vec<usize>) {
    start.clear();
    start.resize(buckets + 1, 0);
    for &k in keys {
        start[k + 1] += 1;
    }
    for b in 0..buckets {
        start[b + 1] += start[b];
    }
    slot.clear();
    slot.extend(keys.iter().map(|&k| {
        let at = start[k];
        start[k] += 1;
        at
    }));
    // `start[b]` now ends bucket `b`; shift back so it starts it again.
    for b in (1..=buckets).rev() {
        start[b] = start[b - 1];
    }
    start[0] = 0;
}

/// `q.floor() as i64` (saturating, NaN → 0) without a libm call.
#[inline]
fn floor_i64(q: f64) -> i64 {
    let i = q as i64;
    if (i as f64) > q {
        i.saturating_sub(1)
    } else {
        i
    }
}

/// Cells along one axis of extent `e`: `⌊e / cell⌋ + 1`, or 1 when that is not finite.
#[inline]
fn axis_cells(e: f64, cell: f64) -> usize {
    let q = e / cell;
    if q.is_finite() { q as usize + 1 } else { 1 }
}

/// The smallest cell `c` with `(ex/c + 1)(ey/c + 1) ≤ max_cells` (`max_cells > 1`): the positive
/// root of `(M − 1)c² − (ex + ey)c − ex·ey = 0`, written so it cannot overflow before `ex + ey` does.
fn fitting_cell(ex: f64, ey: f64, max_cells: f64) -> f64 {
    let s = ex + ey;
    if s.is_nan() || s <= 0.0 {
        return 0.0;
    }
    let k = max_cells - 1.0;
    let q = (ex / s) * (ey / s);
    // Just above the root, so rounding cannot leave the product a hair above `max_cells`.
    s / (2.0 * k) * (1.0 + (1.0 + 4.0 * k * q).sqrt()) * (1.0 + 1e-12)
}

/// Lanes per block of [`CellForces`] (a multiple of every [`Isa`]'s vector width).
const BLOCK: usize = 8;

/// Each cell's targets are ordered by `SUB × SUB` sub-cells, so the lanes of a block lie close
/// together and a herder out of reach of all of them is skipped before the `exp` (in a packed
/// crowd about half the herders of the 3 × 3 cells, against a tenth with the lanes spread over
/// the whole cell).
const SUB: usize = 2;

/// The bucket layout of [`CellForces`] for `grid`: `SUB × SUB` sub-cells per cell, row-major
/// over the `(nx + 2) × (ny + 2)` cells around and on the grid; the number of buckets per row,
/// and the index of the "no herder within reach" bucket (= the number of the others).
fn buckets(grid: &CellGrid) -> (usize, usize) {
    let bx = (grid.nx + 2) * SUB;
    (bx, bx * (grid.ny + 2) * SUB)
}

/// The fast engine's cell-list force on every target, vectorised across the targets of each
/// cell, bit-identical target by target to the scalar fast cell list (`CellGrid::interaction_fast`;
/// see the module docs): `tests/fast.rs` pins the bits, and the unit tests compare the two on
/// every ISA.
///
/// The targets are bucketed by their cell coordinates relative to the herders' grid, in
/// `[−1, nx] × [−1, ny]` (a target further out has no herder within reach: force `+0`), and by
/// sub-cell within the cell, with a counting sort that keeps index order in each bucket; each bucket's targets are gathered into
/// blocks of [`BLOCK`] lanes (the last one padded with copies of its first target) and summed
/// against the bucket's 3 herder row slices. Cost: `O(n + m + pairs)` per step, where "pairs"
/// counts the lane-pairs of a bucket with its neighbouring herders (at least every pair within the
/// cutoff), and no allocation once warm.
#[derive(Debug, Clone, Default)]
pub(crate) struct CellForces {
    /// Per target, its bucket.
    bucket: Vec<usize>,
    /// `start[b]..start[b + 1]` is bucket `b`'s range in `order`.
    start: Vec<usize>,
    /// Per target, its slot in `order`.
    slot: Vec<usize>,
    /// Target indices sorted by bucket.
    order: Vec<usize>,
    /// Herder coordinates in the grid's cell order (structure of arrays).
    hx: Vec<f64>,
    hy: Vec<f64>,
    /// The force on each target, by target index.
    pub(crate) fx: Vec<f64>,
    pub(crate) fy: Vec<f64>,
}

impl CellForces {
    /// Fills `fx`, `fy` with the force on every target from the herders in `grid` (built for
    /// `rc`), with the fast pair coefficient (`s = 2β/λ`), using `isa`'s vectors (an ISA the CPU
    /// lacks runs as [`Isa::Portable`]).
    pub(crate) fn compute(
        &mut self,
        isa: Isa,
        grid: &CellGrid,
        targets: &[Vec2],
        rc: f64,
        lambda: f64,
        s: f64,
    ) {
        let m = targets.len();
        let (bx, far) = buckets(grid);
        self.bucket.clear();
        self.bucket.extend(targets.iter().map(|t| {
            let (qx, qy) = grid.cell_coords(t);
            let (cx, cy) = (floor_i64(qx), floor_i64(qy));
            if (-1..=grid.nx as i64).contains(&cx) && (-1..=grid.ny as i64).contains(&cy) {
                // Which sub-cell only orders the lanes (the herders depend on the cell alone),
                // so a rounding at a sub-cell edge is harmless; clamped into the cell.
                let sub = |q: f64, c: i64| {
                    (floor_i64(q * SUB as f64).saturating_sub(c * SUB as i64))
                        .clamp(0, SUB as i64 - 1) as usize
                };
                ((cy + 1) as usize * SUB + sub(qy, cy)) * bx + (cx + 1) as usize * SUB + sub(qx, cx)
            } else {
                far
            }
        }));
        counting_sort(&self.bucket, far + 1, &mut self.start, &mut self.slot);
        self.order.clear();
        self.order.resize(m, 0);
        for (i, &slot) in self.slot.iter().enumerate() {
            self.order[slot] = i;
        }
        self.hx.clear();
        self.hx.extend(grid.pos.iter().map(|h| h.x));
        self.hy.clear();
        self.hy.extend(grid.pos.iter().map(|h| h.y));
        self.fx.clear();
        self.fx.resize(m, 0.0);
        self.fy.clear();
        self.fy.resize(m, 0.0);
        #[cfg(target_arch = "x86_64")]
        {
            if isa == Isa::Avx512 && std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F (checked just above).
                return unsafe { self.run_avx512(grid, targets, rc, lambda, s) };
            }
            if isa == Isa::Avx2 && std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked just above).
                return unsafe { self.run_avx2(grid, targets, rc, lambda, s) };
            }
        }
        let _ = isa;
        // SAFETY: `f64` lanes need no extension.
        unsafe { self.run::<f64>(grid, targets, rc, lambda, s) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2(&mut self, grid: &CellGrid, targets: &[Vec2], rc: f64, lambda: f64, s: f64) {
        use std::arch::x86_64::__m256d;
        // SAFETY: this function runs only with AVX2.
        unsafe { self.run::<__m256d>(grid, targets, rc, lambda, s) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn run_avx512(&mut self, grid: &CellGrid, targets: &[Vec2], rc: f64, lambda: f64, s: f64) {
        use std::arch::x86_64::__m512d;
        // SAFETY: this function runs only with AVX-512F.
        unsafe { self.run::<__m512d>(grid, targets, rc, lambda, s) }
    }

    /// The bucket loop with `V`'s lanes.
    ///
    /// # Safety
    /// The CPU runs `V`'s instructions.
    #[inline(always)]
    unsafe fn run<V: Lanes>(
        &mut self,
        grid: &CellGrid,
        targets: &[Vec2],
        rc: f64,
        lambda: f64,
        s: f64,
    ) {
        let (bx, far) = buckets(grid);
        let (mut tx, mut ty) = ([0.0f64; BLOCK], [0.0f64; BLOCK]);
        let (mut ox, mut oy) = ([0.0f64; BLOCK], [0.0f64; BLOCK]);
        // SAFETY (loads and stores): every block access is at `l + V::N ≤ BLOCK` on the stack
        // arrays, and every herder index is below `start[ncell] = n`.
        unsafe {
            let (lv, sv, rc2) = (V::splat(lambda), V::splat(s), V::splat(rc * rc));
            let zero = V::splat(0.0);
            for b in 0..far {
                let members = &self.order[self.start[b]..self.start[b + 1]];
                if members.is_empty() {
                    continue;
                }
                // The bucket's cell, and its herders as `CellGrid::interaction_with` finds them.
                let (cx, cy) = (((b % bx) / SUB) as i64 - 1, ((b / bx) / SUB) as i64 - 1);
                let (rows, nrows) = grid.neighbour_rows(cx, cy);
                for chunk in members.chunks(BLOCK) {
                    for l in 0..BLOCK {
                        let t = targets[chunk[if l < chunk.len() { l } else { 0 }]];
                        tx[l] = t.x;
                        ty[l] = t.y;
                    }
                    // Herder by herder, all the block's vectors at once: independent `exp`s
                    // side by side, and one skip test per herder for the whole block.
                    let nv = BLOCK / V::N;
                    let (mut px, mut py) = ([zero; BLOCK], [zero; BLOCK]);
                    for v in 0..nv {
                        px[v] = V::load(tx.as_ptr().add(v * V::N));
                        py[v] = V::load(ty.as_ptr().add(v * V::N));
                    }
                    let (mut ax, mut ay) = ([zero; BLOCK], [zero; BLOCK]);
                    for &(a, e) in &rows[..nrows] {
                        for j in a..e {
                            let hxj = V::splat(*self.hx.get_unchecked(j));
                            let hyj = V::splat(*self.hy.get_unchecked(j));
                            let mut d = [(zero, zero, zero); BLOCK];
                            let mut near = false;
                            for v in 0..nv {
                                let dx = px[v].sub(hxj);
                                let dy = py[v].sub(hyj);
                                let d2 = dx.mul(dx).add(dy.mul(dy));
                                near |= !d2.all_ge(rc2);
                                d[v] = (dx, dy, d2);
                            }
                            if !near {
                                continue;
                            }
                            for v in 0..nv {
                                let (dx, dy, d2) = d[v];
                                let c = coef_r2_v(d2, lv, sv);
                                ax[v] = ax[v].add(d2.select_lt(rc2, dx.mul(c), zero));
                                ay[v] = ay[v].add(d2.select_lt(rc2, dy.mul(c), zero));
                            }
                        }
                    }
                    for v in 0..nv {
                        ax[v].store(ox.as_mut_ptr().add(v * V::N));
                        ay[v].store(oy.as_mut_ptr().add(v * V::N));
                    }
                    for (l, &i) in chunk.iter().enumerate() {
                        self.fx[i] = ox[l];
                        self.fy[i] = oy[l];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i64_matches_floor_cast() {
        for q in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999_999_999,
            -2.000_000_001,
            1e18,
            -1e18,
            1e30,
            -1e30,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            9.3e18,
            -9.3e18,
        ] {
            assert_eq!(floor_i64(q), q.floor() as i64, "{q}");
        }
    }

    #[test]
    fn fitting_cell_bounds_the_cell_count() {
        for (ex, ey) in [
            (1e6, 0.0),
            (1e300, 1.0),
            (200.0, 200.0),
            (0.0, 0.0),
            (5.0, 1e9),
        ] {
            for m in [16.0, 416.0, 4016.0] {
                let c = fitting_cell(ex, ey, m);
                assert!(c >= 0.0);
                if c > 0.0 {
                    assert!(
                        (ex / c + 1.0) * (ey / c + 1.0) <= m * (1.0 + 1e-9),
                        "{ex} {ey} {m}"
                    );
                }
            }
        }
    }

    #[test]
    fn grid_never_exceeds_its_cell_budget() {
        for far in [10.0, 1e4, 1e8, 1e12, 1e300, f64::MAX] {
            let herders = [Vec2::zeros(), Vec2::new(far, 0.0), Vec2::new(0.0, 1.0)];
            let mut g = CellGrid::default();
            g.build(&herders, 9.4);
            assert!(
                g.nx * g.ny <= 16 * (4 * 3 + 16),
                "far = {far}: {} x {}",
                g.nx,
                g.ny
            );
            assert_eq!(g.pos.len(), 3);
        }
    }

    /// The vectorised cell list gives the scalar one's bits, target by target, on every ISA:
    /// packed and spread layouts, targets outside the herders' grid, a herder on a target,
    /// coarsened grids (a far herder), and kernels of other widths.
    #[test]
    fn cell_forces_match_the_scalar_cell_list_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for case in 0..12 {
            let n = [1, 2, 7, 40, 100, 3][case % 6];
            let m = [0, 1, 9, 300, 2000][case % 5];
            let (hw, tw) = [(5.0, 12.0), (60.0, 60.0), (20.0, 200.0)][case % 3];
            let mut hs: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(-hw..hw), rng.random_range(-hw..hw)))
                .collect();
            let mut ts: Vec<Vec2> = (0..m)
                .map(|_| Vec2::new(rng.random_range(-tw..tw), rng.random_range(-tw..tw)))
                .collect();
            if case % 4 == 1 && n > 1 {
                hs[n - 1] = Vec2::new(1e6, -3e5);
            }
            if m > 3 && n > 0 {
                ts[2] = hs[0];
            }
            for (beta, lambda, tol) in [(5.0, 2.5, 1e-12), (0.5, 4.0, 1e-9), (50.0, 1.0, 1e-15)] {
                let p = crate::ModelParams {
                    beta,
                    lambda,
                    ..Default::default()
                };
                let rc = p.cutoff_radius(tol);
                let s = 2.0 * beta / lambda;
                let mut grid = CellGrid::default();
                grid.build(&hs, rc);
                let mut cf = CellForces::default();
                for isa in Isa::available() {
                    cf.compute(isa, &grid, &ts, rc, lambda, s);
                    for (i, t) in ts.iter().enumerate() {
                        let f = grid.interaction_fast(*t, rc, lambda, s);
                        assert_eq!(
                            (cf.fx[i].to_bits(), cf.fy[i].to_bits()),
                            (f.x.to_bits(), f.y.to_bits()),
                            "case {case} n {n} m {m} target {i} {isa:?}"
                        );
                    }
                }
            }
        }
    }
}
