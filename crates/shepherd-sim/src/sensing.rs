//! Local sensing: each herder's `k` nearest targets and `k′` nearest other herders.

use crate::Vec2;
use crate::error::SimError;
use crate::state::State;

/// Largest `k` served by the streaming pass of [`nearest_k`].
const STREAM_K: usize = 16;

/// The order of [`nearest_k`]: squared distance by `total_cmp`, then index.
fn by_distance_then_index(a: &(f64, usize), b: &(f64, usize)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Offers candidate `e` to `best`, the (at most `k ≥ 1`) best so far in ascending order.
#[inline]
fn keep_best(best: &mut Vec<(f64, usize)>, k: usize, e: (f64, usize)) {
    use std::cmp::Ordering::Less;
    if best.len() == k {
        if by_distance_then_index(&e, &best[k - 1]) != Less {
            return;
        }
        best.pop();
    }
    let at = best.partition_point(|q| by_distance_then_index(q, &e) == Less);
    best.insert(at, e);
}

/// Reusable buffer for [`nearest_k`].
#[derive(Debug, Clone, Default)]
pub struct NearestScratch {
    cand: Vec<(f64, usize)>,
}

/// Writes into `out` the indices of the `k` points nearest to `from` (fewer if there are fewer
/// points), nearest first; ties in distance go to the lower index; `exclude` (e.g. the herder
/// itself) is skipped. Expected `O(m + k log k)` (selection, then a sort of the `k` chosen).
/// Distances compare by `f64::total_cmp` of the squared distance, so the result is a total,
/// deterministic order even with NaN coordinates. For `k ≤ 16` (the paper's sensing) a single
/// streaming pass keeps the best `k` in a small sorted buffer (`O(m)` with one comparison per
/// point in the common case, no `O(m)` buffer); larger `k` select then sort. Both give the same
/// result.
///
/// ```
/// use shepherd_sim::{Vec2, sensing::{nearest_k, NearestScratch}};
/// let pts = [Vec2::new(3.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(-1.0, 0.0), Vec2::new(2.0, 0.0)];
/// let mut out = Vec::new();
/// nearest_k(Vec2::zeros(), &pts, 3, None, &mut NearestScratch::default(), &mut out);
/// assert_eq!(out, vec![1, 2, 3]); // 1 and 2 tie at distance 1: lower index first
/// ```
pub fn nearest_k(
    from: Vec2,
    points: &[Vec2],
    k: usize,
    exclude: Option<usize>,
    scratch: &mut NearestScratch,
    out: &mut Vec<usize>,
) {
    out.clear();
    let c = &mut scratch.cand;
    c.clear();
    if k <= STREAM_K {
        if k == 0 {
            return;
        }
        for (i, p) in points.iter().enumerate() {
            if Some(i) != exclude {
                keep_best(c, k, ((p - from).norm_squared(), i));
            }
        }
        out.extend(c.iter().map(|&(_, i)| i));
        return;
    }
    c.extend(
        points
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != exclude)
            .map(|(i, p)| ((p - from).norm_squared(), i)),
    );
    let k = k.min(c.len());
    if k == 0 {
        return;
    }
    if k < c.len() {
        c.select_nth_unstable_by(k - 1, by_distance_then_index);
    }
    c[..k].sort_unstable_by(by_distance_then_index);
    out.extend(c[..k].iter().map(|&(_, i)| i));
}

/// Indices of the `k` targets nearest to herder `herder` (see [`nearest_k`]: nearest first,
/// ties to the lower index), written to `out`.
///
/// Errors: `herder >= state.num_herders()` ([`SimError::Inconsistent`]).
///
/// ```
/// use shepherd_sim::{State, Vec2, sensing::{nearest_targets, NearestScratch}};
/// let s = State::at_rest(vec![Vec2::zeros()], vec![Vec2::new(5.0, 0.0), Vec2::new(1.0, 1.0)]).unwrap();
/// let mut out = Vec::new();
/// nearest_targets(&s, 0, 1, &mut NearestScratch::default(), &mut out).unwrap();
/// assert_eq!(out, vec![1]);
/// ```
pub fn nearest_targets(
    state: &State,
    herder: usize,
    k: usize,
    scratch: &mut NearestScratch,
    out: &mut Vec<usize>,
) -> Result<(), SimError> {
    let from = herder_at(state, herder)?;
    nearest_k(from, &state.targets, k, None, scratch, out);
    Ok(())
}

/// Indices of the `k′` herders nearest to herder `herder`, itself excluded (see [`nearest_k`]),
/// written to `out`.
///
/// Errors: `herder >= state.num_herders()` ([`SimError::Inconsistent`]).
pub fn nearest_herders(
    state: &State,
    herder: usize,
    k: usize,
    scratch: &mut NearestScratch,
    out: &mut Vec<usize>,
) -> Result<(), SimError> {
    let from = herder_at(state, herder)?;
    nearest_k(from, &state.herders, k, Some(herder), scratch, out);
    Ok(())
}

fn herder_at(state: &State, herder: usize) -> Result<Vec2, SimError> {
    state.herders.get(herder).copied().ok_or_else(|| {
        SimError::Inconsistent(format!(
            "herder index {herder} out of range for {} herders",
            state.num_herders()
        ))
    })
}

/// A uniform grid over a point set (built once per step) answering the same queries as
/// [`nearest_k`] — same indices, same order, ties to the lower index — by visiting rings of cells
/// around the query point until no unvisited cell can hold a point as near as the `k`-th found.
/// Worth it for many points and many queries (the large-scale scenarios: 10,000 targets sensed
/// by 100 herders); any non-finite coordinate makes every query fall back to [`nearest_k`].
///
/// ```
/// use shepherd_sim::{Vec2, sensing::{nearest_k, NearestScratch, PointGrid}};
/// let pts: Vec<Vec2> = (0..1000).map(|i| Vec2::new((i % 37) as f64, (i / 37) as f64 * 0.5)).collect();
/// let mut grid = PointGrid::default();
/// grid.build(&pts);
/// let (mut a, mut b) = (Vec::new(), Vec::new());
/// grid.nearest_k(&pts, Vec2::new(10.2, 3.1), 5, None, &mut a);
/// nearest_k(Vec2::new(10.2, 3.1), &pts, 5, None, &mut NearestScratch::default(), &mut b);
/// assert_eq!(a, b);
/// ```
#[derive(Debug, Clone, Default)]
pub struct PointGrid {
    origin: Vec2,
    cell: f64,
    nx: i64,
    ny: i64,
    /// `start[c]..start[c + 1]` indexes `items` for cell `c` (row-major).
    start: Vec<usize>,
    /// Point indices sorted by cell.
    items: Vec<usize>,
    /// Number of points the grid was built for; `None` if a coordinate was not finite.
    built_for: Option<usize>,
    /// Build scratch: each point's cell, and the next free slot of each cell.
    cell_of_point: Vec<usize>,
    fill: Vec<usize>,
    cand: Vec<(f64, usize)>,
    scratch: NearestScratch,
}

impl PointGrid {
    /// (Re)builds the grid over `points` (about two points per cell), reusing its buffers.
    pub fn build(&mut self, points: &[Vec2]) {
        self.built_for = None;
        if points.is_empty() || !points.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
            return;
        }
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        let ext = hi - lo;
        let area = (ext.x.max(1e-9)) * (ext.y.max(1e-9));
        let mut cell = (2.0 * area / points.len() as f64).sqrt();
        // Keep the grid within about 4 cells per point along a degenerate (thin) extent.
        let max_cells = 4 * points.len() as i64 + 16;
        loop {
            let nx = (ext.x / cell).floor() as i64 + 1;
            let ny = (ext.y / cell).floor() as i64 + 1;
            if cell.is_finite() && cell > 0.0 && nx.saturating_mul(ny) <= max_cells {
                self.nx = nx;
                self.ny = ny;
                break;
            }
            cell = if cell.is_finite() && cell > 0.0 {
                cell * 2.0
            } else {
                ext.x.max(ext.y).max(1.0)
            };
        }
        self.origin = lo;
        self.cell = cell;
        let cells = (self.nx * self.ny) as usize;
        self.start.clear();
        self.start.resize(cells + 1, 0);
        self.cell_of_point.clear();
        for p in points {
            let c = self.cell_of(*p);
            self.cell_of_point.push(c);
            self.start[c + 1] += 1;
        }
        for c in 0..cells {
            self.start[c + 1] += self.start[c];
        }
        self.items.clear();
        self.items.resize(points.len(), 0);
        // Fill in index order, so each cell lists its points by increasing index.
        self.fill.clear();
        self.fill.extend_from_slice(&self.start[..cells]);
        for (i, &c) in self.cell_of_point.iter().enumerate() {
            self.items[self.fill[c]] = i;
            self.fill[c] += 1;
        }
        self.built_for = Some(points.len());
    }

    fn coords(&self, p: Vec2) -> (i64, i64) {
        let cx = ((p.x - self.origin.x) / self.cell).floor();
        let cy = ((p.y - self.origin.y) / self.cell).floor();
        // Saturating float→int casts: a far-away query lands far outside, which is fine.
        (cx as i64, cy as i64)
    }

    fn cell_of(&self, p: Vec2) -> usize {
        let (cx, cy) = self.coords(p);
        (cy.clamp(0, self.ny - 1) * self.nx + cx.clamp(0, self.nx - 1)) as usize
    }

    /// Exactly [`nearest_k`]`(from, points, k, exclude, ..)`; `points` must be the slice the grid
    /// was last built from (same length is checked; otherwise, and for non-finite data, the
    /// brute-force path answers).
    pub fn nearest_k(
        &mut self,
        points: &[Vec2],
        from: Vec2,
        k: usize,
        exclude: Option<usize>,
        out: &mut Vec<usize>,
    ) {
        let usable = self.built_for == Some(points.len())
            && from.x.is_finite()
            && from.y.is_finite()
            && k <= STREAM_K;
        if !usable {
            nearest_k(from, points, k, exclude, &mut self.scratch, out);
            return;
        }
        out.clear();
        let mut c = std::mem::take(&mut self.cand);
        c.clear();
        if k == 0 {
            self.cand = c;
            return;
        }
        let (cx, cy) = self.coords(from);
        let (cx, cy) = (cx.clamp(-1, self.nx), cy.clamp(-1, self.ny));
        let mut r: i64 = 0;
        loop {
            // Cells at Chebyshev ring distance r from (cx, cy), clipped to the grid.
            let (x0, x1, y0, y1) = (cx - r, cx + r, cy - r, cy + r);
            let mut visit = |x: i64, y: i64| {
                let cidx = (y * self.nx + x) as usize;
                for &i in &self.items[self.start[cidx]..self.start[cidx + 1]] {
                    if Some(i) != exclude {
                        keep_best(&mut c, k, ((points[i] - from).norm_squared(), i));
                    }
                }
            };
            let inside_x = |x: i64| (0..self.nx).contains(&x);
            for y in y0.max(0)..=y1.min(self.ny - 1) {
                if y == y0 || y == y1 {
                    for x in x0.max(0)..=x1.min(self.nx - 1) {
                        visit(x, y);
                    }
                } else {
                    // Inside the ring only its two end columns belong to it.
                    if inside_x(x0) {
                        visit(x0, y);
                    }
                    if inside_x(x1) && x1 != x0 {
                        visit(x1, y);
                    }
                }
            }
            let (more_left, more_right) = (x0 > 0, x1 < self.nx - 1);
            let (more_below, more_above) = (y0 > 0, y1 < self.ny - 1);
            if !(more_left || more_right || more_below || more_above) {
                break; // the block covers the whole grid
            }
            if c.len() == k {
                // Every unvisited cell lies beyond one of the block's sides that still has
                // cells behind it; `from` is on the inner side of each such side.
                let mut gap = f64::INFINITY;
                if more_left {
                    gap = gap.min(from.x - (self.origin.x + x0 as f64 * self.cell));
                }
                if more_right {
                    gap = gap.min(self.origin.x + (x1 + 1) as f64 * self.cell - from.x);
                }
                if more_below {
                    gap = gap.min(from.y - (self.origin.y + y0 as f64 * self.cell));
                }
                if more_above {
                    gap = gap.min(self.origin.y + (y1 + 1) as f64 * self.cell - from.y);
                }
                // Strictly nearer than anything unvisited (with a relative safety margin), so no
                // unvisited point can beat or tie the k-th.
                if gap > 0.0 && c[k - 1].0 < gap * gap * (1.0 - 1e-9) {
                    break;
                }
            }
            r += 1;
        }
        out.extend(c.iter().map(|&(_, i)| i));
        self.cand = c;
    }
}
