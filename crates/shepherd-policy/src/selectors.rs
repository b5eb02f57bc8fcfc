//! Heuristic target selectors: farthest from the goal, closest to the herder, random, Voronoi,
//! and P2P (Auletta et al. 2022).
//!
//! All of them use global information from [`HerderView::state`] (not the local observation)
//! and the goal radius [`HerderView::params`]`.rho_g`; they return **global** target indices.
//!
//! # Common conventions
//!
//! - The goal is the disc `|T| ≤ ρ_G` at the origin (the same test as
//!   [`shepherd_sim::State::all_targets_in_goal`] and the settling time). A target inside it is
//!   never chased by any selector; a selector returns `None` (the herder idles at the goal's
//!   edge) when it has no target outside the goal to chase.
//! - Ties (equal distances as computed in `f64`) go to the **lowest target index**.
//!
//! # The rules
//!
//! With `O = {i : |T_i| > ρ_G}` the targets outside the goal and `H_j` the querying herder:
//!
//! - [`FarthestFromGoal`] (global rule): `argmax_{i ∈ O} |T_i|`. The classical
//!   "chase the farthest" rule (Auletta et al. 2022, *global* strategy).
//! - [`ClosestToHerder`]: `argmin_{i ∈ O} |T_i − H_j|`.
//! - [`RandomSelector`]: uniform over `O`, from its own `ChaCha8Rng` (one draw
//!   `random_range(0..|O|)` per query with `O ≠ ∅`; no draw when `O = ∅`).
//! - [`Voronoi`]: each target `i ∈ O` belongs to its nearest herder
//!   `argmin_k |T_i − H_k|` (ties: lowest herder index); herder `j` chases
//!   `argmax |T_i|` over the targets it owns, and idles if it owns none.
//! - [`P2P`] (peer-to-peer, Auletta, Fiore, Richardson, di Bernardo, *Herding stochastic
//!   autonomous agents via local control rules and online target selection strategies*,
//!   Autonomous Robots 2022; the baseline of Napolitano et al.): see below.
//!
//! # P2P sector convention
//!
//! Angles are measured around the goal, `θ = atan2(y, x) ∈ (−π, π]`; a herder exactly at the goal
//! centre is given angle `0` (direction `(1, 0)`). Sort the herders by angle (ties by index). The
//! sector of herder `j` is the arc, going counter-clockwise, from the angular bisector between
//! `j` and its clockwise neighbour to the bisector between `j` and its counter-clockwise
//! neighbour, where the bisector of two angularly adjacent herders is the midpoint of the arc
//! between them that contains no other herder. Herder `j` chases, among the targets of `O` whose
//! angle lies in its sector, the one farthest from the goal (ties: lowest index), and idles if
//! there is none.
//!
//! Consequences: with `n = 1` the sector is the whole plane and P2P is [`FarthestFromGoal`]. With
//! `n = 2` at angles `θ_0, θ_1` the two bisectors are the midpoints of both arcs between them,
//! `θ̄` and `θ̄ + π` with `θ̄` the mean direction, so each herder owns the half-plane on its side
//! of the line through the goal along `θ̄` (each sector is exactly `π` wide). With `n = 3` at
//! `0°, 90°, 180°` the sectors are `[−90°, 45°]`, `[45°, 135°]`, `[135°, 270°]`.
//!
//! Implementation: on a circle, the arc between the bisectors with one's two neighbours is
//! exactly the set of directions whose angular distance to `θ_j` is not larger than to any
//! other herder (a direction between adjacent herders `a` and `b` is at least as far from any
//! other herder `c`, since either way round the path to `c` passes `a` or `b`). So the target
//! `i` is in `j`'s sector iff `ĥ_j · t̂_i ≥ ĥ_k · t̂_i` for every herder `k`, with hats the unit
//! directions from the goal (`cos` is decreasing on `[0, π]`). **A target exactly on a bisector**
//! (equal cosines as computed) **belongs to the lower-index herder**; so do all targets of
//! herders at the same angle (a degenerate, zero-width bisector). Cost `O(n·m)` per query.

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shepherd_env::{HerderView, TargetSelector};
use shepherd_sim::{State, Vec2};

use crate::error::PolicyError;

#[inline]
fn outside(t: &Vec2, rho_g: f64) -> bool {
    t.norm() > rho_g
}

/// `argmax |T_i|` over the targets outside the goal that `keep` accepts (ties: lowest index).
fn farthest_where(state: &State, rho_g: f64, mut keep: impl FnMut(usize) -> bool) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, t) in state.targets.iter().enumerate() {
        let r = t.norm();
        if r > rho_g && keep(i) && best.is_none_or(|(_, b)| r > b) {
            best = Some((i, r));
        }
    }
    best.map(|(i, _)| i)
}

/// Chase the target farthest from the goal: `argmax_{|T_i| > ρ_G} |T_i|` (global rule).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FarthestFromGoal;

impl TargetSelector for FarthestFromGoal {
    /// Global information only: no local sensing.
    fn uses_sensing(&self) -> bool {
        false
    }

    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        farthest_where(view.state, view.params.rho_g, |_| true)
    }
}

/// Chase the target closest to this herder: `argmin_{|T_i| > ρ_G} |T_i − H_j|`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClosestToHerder;

impl TargetSelector for ClosestToHerder {
    /// Global information only: no local sensing.
    fn uses_sensing(&self) -> bool {
        false
    }

    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let h = *view.state.herders.get(view.herder)?;
        let rho_g = view.params.rho_g;
        let mut best: Option<(usize, f64)> = None;
        for (i, t) in view.state.targets.iter().enumerate() {
            if !outside(t, rho_g) {
                continue;
            }
            let d = (t - h).norm();
            if best.is_none_or(|(_, b)| d < b) {
                best = Some((i, d));
            }
        }
        best.map(|(i, _)| i)
    }
}

/// Chase a target drawn uniformly among those outside the goal, from its own `ChaCha8Rng`.
#[derive(Debug, Clone)]
pub struct RandomSelector {
    /// The generator (one `random_range(0..|O|)` per query with targets outside the goal).
    pub rng: ChaCha8Rng,
}

impl RandomSelector {
    /// From `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn new(seed: u64) -> Self {
        RandomSelector {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// From a given generator.
    pub fn from_rng(rng: ChaCha8Rng) -> Self {
        RandomSelector { rng }
    }
}

impl TargetSelector for RandomSelector {
    /// Global information only: no local sensing.
    fn uses_sensing(&self) -> bool {
        false
    }

    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let rho_g = view.params.rho_g;
        let count = view
            .state
            .targets
            .iter()
            .filter(|t| outside(t, rho_g))
            .count();
        if count == 0 {
            return None;
        }
        let k = self.rng.random_range(0..count);
        view.state
            .targets
            .iter()
            .enumerate()
            .filter(|(_, t)| outside(t, rho_g))
            .nth(k)
            .map(|(i, _)| i)
    }
}

/// The herder nearest to `p` (ties: lowest index); `None` without herders.
fn nearest_herder(herders: &[Vec2], p: Vec2) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (k, h) in herders.iter().enumerate() {
        let d = (p - h).norm();
        if best.is_none_or(|(_, b)| d < b) {
            best = Some((k, d));
        }
    }
    best.map(|(k, _)| k)
}

/// Voronoi partition: each target outside the goal belongs to its nearest herder (ties: lowest
/// herder index); a herder chases the farthest from the goal among its own, or idles.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Voronoi;

impl TargetSelector for Voronoi {
    /// Global information only: no local sensing.
    fn uses_sensing(&self) -> bool {
        false
    }

    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let s = view.state;
        let j = view.herder;
        farthest_where(s, view.params.rho_g, |i| {
            nearest_herder(&s.herders, s.targets[i]) == Some(j)
        })
    }
}

/// The unit direction of `p` from the goal; `(1, 0)` (angle 0) at the goal centre.
#[inline]
fn direction(p: Vec2) -> Vec2 {
    let r = p.norm();
    if r > 0.0 { p / r } else { Vec2::new(1.0, 0.0) }
}

/// Whether direction `t` (unit) lies in herder `j`'s P2P sector (see the module docs).
fn in_sector(herders: &[Vec2], j: usize, t: Vec2) -> bool {
    let cj = direction(herders[j]).dot(&t);
    herders.iter().enumerate().all(|(k, h)| {
        if k == j {
            return true;
        }
        let ck = direction(*h).dot(&t);
        cj > ck || (cj == ck && j < k)
    })
}

/// Peer-to-peer (Auletta et al. 2022): angular sectors around the goal bounded by the bisectors
/// with one's angular neighbours; chase the farthest from the goal in one's own sector.
/// See the module docs for the exact convention.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct P2P;

impl P2P {
    /// Whether the point `p` lies in herder `j`'s sector for these `herders` (by its direction
    /// from the goal; `p = 0` counts as angle 0). `false` if `j` is out of range.
    pub fn sector_contains(herders: &[Vec2], j: usize, p: Vec2) -> bool {
        j < herders.len() && in_sector(herders, j, direction(p))
    }
}

impl TargetSelector for P2P {
    /// Global information only: no local sensing.
    fn uses_sensing(&self) -> bool {
        false
    }

    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let s = view.state;
        let j = view.herder;
        if j >= s.herders.len() {
            return None;
        }
        farthest_where(s, view.params.rho_g, |i| {
            in_sector(&s.herders, j, direction(s.targets[i]))
        })
    }

    /// All herders in `O(n log n + m log n)`: each target outside the goal is given to its
    /// sector's owner once (found by binary search over the herders' angles, then the exact
    /// cosine test of [`select`](Self::select) among the angular neighbours), and each herder
    /// keeps the farthest of its own. Same result as `select` per herder (proptested).
    fn select_all(&mut self, views: &[HerderView<'_>], out: &mut [Option<usize>]) {
        let Some(v0) = views.first() else {
            return;
        };
        let s = v0.state;
        let rho_g = v0.params.rho_g;
        let owners = SectorOwners::new(&s.herders);
        let mut best: Vec<Option<(usize, f64)>> = vec![None; s.herders.len()];
        for (i, t) in s.targets.iter().enumerate() {
            let r = t.norm();
            if r > rho_g
                && let Some(k) = owners.owner(direction(*t))
                && best[k].is_none_or(|(_, b)| r > b)
            {
                best[k] = Some((i, r));
            }
        }
        for (v, o) in views.iter().zip(out.iter_mut()) {
            *o = best.get(v.herder).copied().flatten().map(|(i, _)| i);
        }
    }
}

/// The owner of a direction among the P2P sectors: the herder whose direction has the largest
/// cosine with it (ties: the lowest index), as [`in_sector`] decides, found in `O(log n)`.
struct SectorOwners {
    dirs: Vec<Vec2>,
    /// `(angle, herder)` sorted by angle, then index.
    by_angle: Vec<(f64, usize)>,
}

impl SectorOwners {
    /// Herders closer in angle than this to an angular neighbour are compared too, so rounding
    /// in `atan2` can never hide the herder with the largest cosine.
    const ANGLE_SLACK: f64 = 1e-6;

    fn new(herders: &[Vec2]) -> Self {
        let dirs: Vec<Vec2> = herders.iter().map(|h| direction(*h)).collect();
        let mut by_angle: Vec<(f64, usize)> = dirs
            .iter()
            .enumerate()
            .map(|(k, d)| (d.y.atan2(d.x), k))
            .collect();
        by_angle.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        SectorOwners { dirs, by_angle }
    }

    fn owner(&self, t: Vec2) -> Option<usize> {
        let n = self.by_angle.len();
        if n == 0 {
            return None;
        }
        let better = |k: usize, best: Option<(usize, f64)>| {
            let c = self.dirs[k].dot(&t);
            match best {
                Some((b, bc)) if !(c > bc || (c == bc && k < b)) => best,
                _ => Some((k, c)),
            }
        };
        let mut best = None;
        if n <= 8 || !(t.x.is_finite() && t.y.is_finite()) {
            for k in 0..n {
                best = better(k, best);
            }
            return best.map(|(k, _)| k);
        }
        let theta = t.y.atan2(t.x);
        let p = self.by_angle.partition_point(|&(a, _)| a < theta);
        // The angular neighbours on either side (cyclically), and every herder within the slack
        // of each of them.
        let ang = |q: usize| self.by_angle[q % n].0;
        let close = |a: f64, b: f64| {
            let d = (a - b).abs();
            d.min(std::f64::consts::TAU - d) <= Self::ANGLE_SLACK
        };
        let lower = (p + n - 1) % n;
        let upper = p % n;
        let mut seen = 0;
        for (start, step) in [(lower, n - 1), (upper, 1)] {
            let a0 = ang(start);
            let mut q = start;
            loop {
                best = better(self.by_angle[q].1, best);
                seen += 1;
                q = (q + step) % n;
                if seen >= n || !close(ang(q), a0) {
                    break;
                }
            }
        }
        best.map(|(k, _)| k)
    }
}

/// Farthest from the goal among the **sensed** targets only (the `m̂` nearest that the learned
/// selector sees, [`HerderView::visible_targets`]): the local counterpart of
/// [`FarthestFromGoal`], with the paper's local sensing. Prefers sensed targets outside the goal;
/// when every sensed target is inside, it still picks the farthest of them (like a learned
/// selector, which must pick one of its `m̂`). Ties: the lowest target index.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LocalFarthest;

impl TargetSelector for LocalFarthest {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        farthest_sensed(view, |_| true)
    }
}

/// `argmax |T_i|` over the sensed targets that `keep` accepts (ties: the lowest index; indices
/// out of range are skipped).
fn farthest_sensed(view: &HerderView<'_>, keep: impl Fn(usize) -> bool) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for &i in view.visible_targets {
        let Some(t) = view.state.targets.get(i) else {
            continue;
        };
        let r = t.norm();
        if keep(i) && best.is_none_or(|(b, br)| r > br || (r == br && i < b)) {
            best = Some((i, r));
        }
    }
    best.map(|(i, _)| i)
}

/// Voronoi with the paper's local sensing: among the **sensed** targets, those nearer to this
/// herder than to each **sensed** other herder ([`HerderView::visible_herders`]) are its own;
/// it chases the farthest from the goal of its own targets outside the goal, else of any sensed
/// target outside the goal, else of any sensed target. Ties: the lowest target index.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LocalVoronoi;

impl TargetSelector for LocalVoronoi {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let s = view.state;
        let h = *s.herders.get(view.herder)?;
        let rho_g = view.params.rho_g;
        let mine = |i: usize| {
            let d = (s.targets[i] - h).norm();
            view.visible_herders.iter().all(|&k| {
                s.herders
                    .get(k)
                    .is_none_or(|o| d <= (s.targets[i] - o).norm())
            })
        };
        let out = |i: usize| s.targets[i].norm() > rho_g;
        farthest_sensed(view, |i| out(i) && mine(i))
            .or_else(|| farthest_sensed(view, out))
            .or_else(|| farthest_sensed(view, |_| true))
    }
}

/// The heuristic selectors by name, for command lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SelectorKind {
    /// `farthest`: [`FarthestFromGoal`].
    Farthest,
    /// `closest`: [`ClosestToHerder`].
    Closest,
    /// `random`: [`RandomSelector`].
    Random,
    /// `voronoi`: [`Voronoi`].
    Voronoi,
    /// `p2p`: [`P2P`].
    P2P,
    /// `local-farthest`: [`LocalFarthest`] (the paper's local sensing).
    LocalFarthest,
    /// `local-voronoi`: [`LocalVoronoi`] (the paper's local sensing).
    LocalVoronoi,
}

impl SelectorKind {
    /// The valid names, in declaration order.
    pub const NAMES: &'static [&'static str] = &[
        "farthest",
        "closest",
        "random",
        "voronoi",
        "p2p",
        "local-farthest",
        "local-voronoi",
    ];

    /// Every kind, in declaration order.
    pub const ALL: [SelectorKind; 7] = [
        SelectorKind::Farthest,
        SelectorKind::Closest,
        SelectorKind::Random,
        SelectorKind::Voronoi,
        SelectorKind::P2P,
        SelectorKind::LocalFarthest,
        SelectorKind::LocalVoronoi,
    ];

    /// Parses `farthest|closest|random|voronoi|p2p` (exactly, lower case).
    pub fn parse(s: &str) -> Result<Self, PolicyError> {
        match s {
            "farthest" => Ok(SelectorKind::Farthest),
            "closest" => Ok(SelectorKind::Closest),
            "random" => Ok(SelectorKind::Random),
            "voronoi" => Ok(SelectorKind::Voronoi),
            "p2p" => Ok(SelectorKind::P2P),
            "local-farthest" => Ok(SelectorKind::LocalFarthest),
            "local-voronoi" => Ok(SelectorKind::LocalVoronoi),
            _ => Err(PolicyError::UnknownName {
                kind: "selector",
                name: s.to_owned(),
                valid: Self::NAMES,
            }),
        }
    }

    /// The name [`parse`](Self::parse) accepts.
    pub fn name(self) -> &'static str {
        match self {
            SelectorKind::Farthest => "farthest",
            SelectorKind::Closest => "closest",
            SelectorKind::Random => "random",
            SelectorKind::Voronoi => "voronoi",
            SelectorKind::P2P => "p2p",
            SelectorKind::LocalFarthest => "local-farthest",
            SelectorKind::LocalVoronoi => "local-voronoi",
        }
    }

    /// A fresh selector of this kind; `seed` seeds [`RandomSelector`] and is ignored otherwise.
    pub fn build(self, seed: u64) -> Box<dyn TargetSelector> {
        match self {
            SelectorKind::Farthest => Box::new(FarthestFromGoal),
            SelectorKind::Closest => Box::new(ClosestToHerder),
            SelectorKind::Random => Box::new(RandomSelector::new(seed)),
            SelectorKind::Voronoi => Box::new(Voronoi),
            SelectorKind::P2P => Box::new(P2P),
            SelectorKind::LocalFarthest => Box::new(LocalFarthest),
            SelectorKind::LocalVoronoi => Box::new(LocalVoronoi),
        }
    }
}

impl FromStr for SelectorKind {
    type Err = PolicyError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SelectorKind::parse(s)
    }
}

impl fmt::Display for SelectorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Builds the named selector (see [`SelectorKind::parse`] and [`SelectorKind::build`]).
pub fn selector_by_name(name: &str, seed: u64) -> Result<Box<dyn TargetSelector>, PolicyError> {
    Ok(SelectorKind::parse(name)?.build(seed))
}
