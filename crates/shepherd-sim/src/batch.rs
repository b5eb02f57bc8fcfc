//! A third engine beside [`Engine::Exact`](crate::Engine::Exact) and
//! [`Engine::Fast`](crate::Engine::Fast): many episodes of the same size `(n, m)` kept
//! permanently as a structure of arrays ([`BatchState`]) and stepped together by
//! [`BatchSimulator`], vectorised **across episodes** (lane = episode, one vector per target
//! index), with a vectorised Box–Muller normal sampler.
//!
//! What is the same as the fast engine: the kernel (the logistic weight and `exp` of
//! [`crate::fast`], separate multiplies and adds, the same ISA dispatch), the herder sum order
//! (from `+0`, herders by index) and the update's operations, so **with the same normals a step
//! is bit for bit the fast engine's step** (`tests/batch.rs`), and within the fast engine's
//! rounding bound of the exact one.
//!
//! What differs: the normals. Each target-step draws three 32-bit words from its episode's RNG
//! (`w0, w1, w2`, in that order; targets in index order) and turns them into two normals by
//! Box–Muller ([`sample_normals`]):
//! - `u = 1 − j·2^−52 ∈ [2^−52, 1]` with `j` the top 52 bits of `w0 | w1 << 32`;
//! - `θ = 4φ`, `φ = ((w2 + ½)·2^−32 − ½)·π/2` (an angle uniform on a lattice of `2^32` points
//!   of `(−π, π)`, offset half a step from `±π`);
//! - `(N_x, N_y) = √(−2 ln u)·(cos θ, sin θ)`.
//!
//! Accuracy, as documented and tested (`tests/batch.rs`): `ln`, `sin`, `cos` are the crate's
//! own (`ln`: range reduction to `[√½, √2]` and an odd `atanh` series; `cos θ`, `sin θ`: Taylor
//! series of degree 16 and 17 for `φ = θ/4 ∈ (−π/4, π/4)`, then the double-angle formulas
//! twice), each within a few ulps of `libm`, so every normal is within `1e-14` (absolute) of
//! the formula evaluated with `libm` (measured worst: a few `1e-15`). The law: the radius is truncated at
//! `√(2·52·ln 2) ≈ 8.49` (probability `2^−52 ≈ 2.2e-16` per pair cut off), and both `u` and `θ`
//! are discrete (`2^52` resp. `2^32` values); otherwise `N_x, N_y` are exactly independent
//! standard normals. Moments, a Kolmogorov–Smirnov test against `Φ`, the independence of `x`
//! and `y`, and the Ornstein–Uhlenbeck laws of a free target are tested against this engine.
//! It draws 3 words per target-step where the exact engine's ziggurat draws about 4, so its
//! trajectories are **not** those of the other engines (the same seed gives another sample).
//!
//! Determinism: episode `e`'s trajectory is a function of its initial state, its commands and
//! its own RNG stream only: the same bits whatever the number of episodes in the batch, which
//! episodes share it, their order, and the [`Isa`] (every lane performs the same IEEE
//! operations; `tests/batch.rs` checks this bit for bit).
//!
//! Supported conventions: both [`SpeedClamp`]s, both [`Boundary`]s, both [`Integrator`]s; the
//! herder sum is always exact, so [`InteractionEval::Cutoff`] is refused by
//! [`BatchSimulator::new`], and [`InteractionEval::Auto`] by [`BatchSimulator::step`] when
//! `n·m` is above its threshold (typed [`SimError::Inconsistent`] errors).
//!
//! ```
//! use shepherd_sim::batch::{BatchSimulator, BatchState};
//! use shepherd_sim::rand::SeedableRng;
//! use shepherd_sim::rand_chacha::ChaCha8Rng;
//! use shepherd_sim::{InitialCondition, ModelParams, State, Vec2};
//!
//! let ic = InitialCondition::validation(100.0);
//! let mut rngs: Vec<ChaCha8Rng> = (0..16).map(ChaCha8Rng::seed_from_u64).collect();
//! let states: Vec<State> = rngs.iter_mut().map(|r| State::sample(2, 5, &ic, &ic, r).unwrap()).collect();
//! let mut batch = BatchState::from_states(&states).unwrap(); // 16 episodes of (2, 5)
//! let mut sim = BatchSimulator::new(ModelParams::default()).unwrap();
//! let controls = vec![Vec2::new(1.0, -1.0); 16 * 2]; // episode-major: e·n + j
//! for _ in 0..10 {
//!     sim.step(&mut batch, &controls, &mut rngs).unwrap();
//! }
//! let after = batch.to_states();
//! assert_eq!(after.len(), 16);
//! assert!(after.iter().all(|s| s.check().is_ok()));
//! assert!(sim.step(&mut batch, &controls[1..], &mut rngs).is_err()); // typed error, nothing moved
//! ```

use rand::Rng;

use crate::Vec2;
use crate::error::SimError;
use crate::fast::{Isa, Lanes, coef_v};
use crate::params::{Boundary, Integrator, InteractionEval, ModelParams, SpeedClamp};
use crate::simulator::bound_speed;
use crate::state::{MAX_COORDINATE, State};

/// 32-bit words drawn from an episode's RNG per target and step (two normals).
pub const WORDS_PER_TARGET: usize = 3;

/// Lanes are processed in blocks of up to 16 (two AVX-512 vectors); the episode count is padded
/// to a multiple of it.
const BLOCK: usize = 16;

/// `E` episodes of `n` herders and `m` targets each, as a structure of arrays: coordinate `c` of
/// herder `j` of episode `e` at `hc[j·S + e]`, of target `k` at `tc[k·S + e]` (velocities
/// alike), with `S` = `E` rounded up to a multiple of 16 (the padding lanes hold zeros and are
/// never read back).
///
/// Built from validated [`State`]s ([`BatchState::from_states`]); read back with
/// [`BatchState::to_states`], [`BatchState::episode`] or [`BatchState::write_states`].
#[derive(Debug, Clone)]
pub struct BatchState {
    episodes: usize,
    n: usize,
    m: usize,
    stride: usize,
    hx: Vec<f64>,
    hy: Vec<f64>,
    tx: Vec<f64>,
    ty: Vec<f64>,
    vx: Vec<f64>,
    vy: Vec<f64>,
    /// Upper bounds on `|coordinate|` of herders, targets, velocities (so a step needs no scan
    /// of the state to refuse one beyond [`MAX_COORDINATE`], as [`crate::Simulator::step`] does).
    bound_h: f64,
    bound_t: f64,
    bound_v: f64,
}

impl BatchState {
    /// The episodes `states`, which must all have the sizes of the first (`SizeMismatch` with
    /// field `herders` or `targets` otherwise) and pass [`State::check`] (its error otherwise).
    /// An empty slice gives an empty batch of `(0, 0)`.
    pub fn from_states(states: &[State]) -> Result<Self, SimError> {
        let (n, m) = states
            .first()
            .map_or((0, 0), |s| (s.num_herders(), s.num_targets()));
        for s in states {
            check_sizes(s, n, m)?;
            s.check()?;
        }
        let episodes = states.len();
        let stride = episodes.next_multiple_of(BLOCK);
        let mut b = BatchState {
            episodes,
            n,
            m,
            stride,
            hx: vec![0.0; n * stride],
            hy: vec![0.0; n * stride],
            tx: vec![0.0; m * stride],
            ty: vec![0.0; m * stride],
            vx: vec![0.0; m * stride],
            vy: vec![0.0; m * stride],
            bound_h: 0.0,
            bound_t: 0.0,
            bound_v: 0.0,
        };
        for (e, s) in states.iter().enumerate() {
            b.put(e, s);
        }
        b.reset_bounds();
        Ok(b)
    }

    /// Number of episodes `E`.
    pub fn episodes(&self) -> usize {
        self.episodes
    }

    /// Herders per episode `n`.
    pub fn num_herders(&self) -> usize {
        self.n
    }

    /// Targets per episode `m`.
    pub fn num_targets(&self) -> usize {
        self.m
    }

    /// Episode `e` as a [`State`] (`None` when `e ≥ E`).
    pub fn episode(&self, e: usize) -> Option<State> {
        (e < self.episodes).then(|| {
            let mut s = State::default();
            self.get(e, &mut s);
            s
        })
    }

    /// Every episode as a [`State`], in order.
    pub fn to_states(&self) -> Vec<State> {
        (0..self.episodes).filter_map(|e| self.episode(e)).collect()
    }

    /// Writes episode `e` into `out[e]`, reusing its allocations (`SizeMismatch` with field
    /// `states` when `out.len() != E`).
    pub fn write_states(&self, out: &mut [State]) -> Result<(), SimError> {
        if out.len() != self.episodes {
            return Err(SimError::SizeMismatch {
                field: "states",
                expected: self.episodes,
                got: out.len(),
            });
        }
        for (e, s) in out.iter_mut().enumerate() {
            self.get(e, s);
        }
        Ok(())
    }

    /// Replaces episode `e` by `state` (checked like [`BatchState::from_states`]; `e ≥ E` is a
    /// `SizeMismatch` with field `episode`). On error nothing changes.
    pub fn set_episode(&mut self, e: usize, state: &State) -> Result<(), SimError> {
        if e >= self.episodes {
            return Err(SimError::SizeMismatch {
                field: "episode",
                expected: self.episodes,
                got: e,
            });
        }
        check_sizes(state, self.n, self.m)?;
        state.check()?;
        self.put(e, state);
        let (h, t, v) = max_abs_state(state);
        self.bound_h = self.bound_h.max(h);
        self.bound_t = self.bound_t.max(t);
        self.bound_v = self.bound_v.max(v);
        Ok(())
    }

    fn put(&mut self, e: usize, s: &State) {
        let st = self.stride;
        for (j, h) in s.herders.iter().enumerate() {
            (self.hx[j * st + e], self.hy[j * st + e]) = (h.x, h.y);
        }
        for (k, (t, v)) in s.targets.iter().zip(&s.velocities).enumerate() {
            (self.tx[k * st + e], self.ty[k * st + e]) = (t.x, t.y);
            (self.vx[k * st + e], self.vy[k * st + e]) = (v.x, v.y);
        }
    }

    fn get(&self, e: usize, s: &mut State) {
        let st = self.stride;
        s.herders.clear();
        s.herders
            .extend((0..self.n).map(|j| Vec2::new(self.hx[j * st + e], self.hy[j * st + e])));
        s.targets.clear();
        s.targets
            .extend((0..self.m).map(|k| Vec2::new(self.tx[k * st + e], self.ty[k * st + e])));
        s.velocities.clear();
        s.velocities
            .extend((0..self.m).map(|k| Vec2::new(self.vx[k * st + e], self.vy[k * st + e])));
    }

    /// Sets the bounds to the exact largest `|coordinate|` of each field.
    fn reset_bounds(&mut self) {
        let (e, st) = (self.episodes, self.stride);
        let max_abs = |a: &[f64], rows: usize| {
            (0..rows)
                .flat_map(|r| a[r * st..r * st + e].iter())
                .fold(0.0f64, |acc, x| acc.max(x.abs()))
        };
        self.bound_h = max_abs(&self.hx, self.n).max(max_abs(&self.hy, self.n));
        self.bound_t = max_abs(&self.tx, self.m).max(max_abs(&self.ty, self.m));
        self.bound_v = max_abs(&self.vx, self.m).max(max_abs(&self.vy, self.m));
    }

    /// The check of [`crate::Simulator::step`]: every coordinate within `±MAX_COORDINATE`.
    /// Free while the tracked bounds say so; otherwise a scan (rare: a state near the bound).
    fn check_range(&mut self) -> Result<(), SimError> {
        if self.bound_h <= MAX_COORDINATE
            && self.bound_t <= MAX_COORDINATE
            && self.bound_v <= MAX_COORDINATE
        {
            return Ok(());
        }
        self.range_error()?;
        self.reset_bounds();
        Ok(())
    }

    /// The first coordinate beyond the range, episode by episode (herders, targets,
    /// velocities), as [`SimError::OutOfRange`] with the index `e·n + j` resp. `e·m + k`.
    #[cold]
    fn range_error(&self) -> Result<(), SimError> {
        let st = self.stride;
        for e in 0..self.episodes {
            for (field, rows, x, y) in [
                ("herders", self.n, &self.hx, &self.hy),
                ("targets", self.m, &self.tx, &self.ty),
                ("velocities", self.m, &self.vx, &self.vy),
            ] {
                for r in 0..rows {
                    for value in [x[r * st + e], y[r * st + e]] {
                        let index = e * rows + r;
                        if !value.is_finite() {
                            return Err(SimError::NonFiniteValue { field, index });
                        }
                        if value.abs() > MAX_COORDINATE {
                            return Err(SimError::OutOfRange {
                                field,
                                index,
                                value,
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

fn check_sizes(s: &State, n: usize, m: usize) -> Result<(), SimError> {
    if s.num_herders() != n {
        return Err(SimError::SizeMismatch {
            field: "herders",
            expected: n,
            got: s.num_herders(),
        });
    }
    if s.num_targets() != m {
        return Err(SimError::SizeMismatch {
            field: "targets",
            expected: m,
            got: s.num_targets(),
        });
    }
    Ok(())
}

fn max_abs_state(s: &State) -> (f64, f64, f64) {
    let m = |v: &[Vec2]| {
        v.iter()
            .fold(0.0f64, |a, p| a.max(p.x.abs()).max(p.y.abs()))
    };
    (m(&s.herders), m(&s.targets), m(&s.velocities))
}

/// Steps a [`BatchState`] (see the [module docs](self)): a validated model, the instruction set
/// and reusable scratch space.
#[derive(Debug, Clone)]
pub struct BatchSimulator {
    params: ModelParams,
    isa: Isa,
    scratch: Scratch,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Per target lane: the 64 random bits of `u` (as `f64` bits) resp. the angle word (or the
    /// injected normals' x and y).
    a: Vec<f64>,
    b: Vec<f64>,
    /// The herders' next positions.
    hx: Vec<f64>,
    hy: Vec<f64>,
}

/// The per-step constants of the kernel and update.
#[derive(Clone, Copy)]
struct Consts {
    lambda: f64,
    s: f64,
    c: f64,
    zeta: f64,
    dt: f64,
    noise: f64,
    v_max: f64,
    l: Option<f64>,
    semi: bool,
    norm: bool,
}

impl BatchSimulator {
    /// Validates `params` ([`ModelParams::validate`]); [`InteractionEval::Cutoff`] is refused
    /// with [`SimError::Inconsistent`] (this engine always sums every pair).
    pub fn new(params: ModelParams) -> Result<Self, SimError> {
        check_params(&params)?;
        Ok(BatchSimulator {
            params,
            isa: Isa::detected(),
            scratch: Scratch::default(),
        })
    }

    /// The model parameters.
    pub fn params(&self) -> &ModelParams {
        &self.params
    }

    /// Replaces the parameters (checked as by [`BatchSimulator::new`]; on error nothing changes).
    pub fn set_params(&mut self, params: ModelParams) -> Result<(), SimError> {
        check_params(&params)?;
        self.params = params;
        Ok(())
    }

    /// The instruction set in use ([`Isa::detected`] unless set).
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Selects the instruction set, if this CPU runs it (returns whether it does). Every
    /// variant gives the same bits.
    pub fn set_isa(&mut self, isa: Isa) -> bool {
        let ok = isa.is_available();
        if ok {
            self.isa = isa;
        }
        ok
    }

    /// Advances every episode of `state` by one step: episode `e` with the commands
    /// `controls[e·n .. (e + 1)·n]` (bounded by `V_max,H` here) and the normals drawn from
    /// `rngs[e]` ([`WORDS_PER_TARGET`] words per target, see the [module docs](self)).
    ///
    /// Errors (nothing is modified, no random number is drawn): `rngs.len() != E` (field
    /// `rngs`), `controls.len() != E·n` (field `controls`), a non-finite command
    /// ([`SimError::NonFiniteValue`], index `e·n + j`), a coordinate of the state beyond
    /// `±`[`MAX_COORDINATE`] ([`SimError::OutOfRange`]; reachable only by drifting on the
    /// unbounded plane for ~`1e30/(V_max·Δt)` steps), or [`InteractionEval::Auto`] with `n·m`
    /// above its threshold.
    pub fn step<R: Rng>(
        &mut self,
        state: &mut BatchState,
        controls: &[Vec2],
        rngs: &mut [R],
    ) -> Result<(), SimError> {
        if rngs.len() != state.episodes {
            return Err(SimError::SizeMismatch {
                field: "rngs",
                expected: state.episodes,
                got: rngs.len(),
            });
        }
        self.prepare(state, controls)?;
        let (m, st) = (state.m, state.stride);
        let (a, b) = (&mut self.scratch.a[..m * st], &mut self.scratch.b[..m * st]);
        for (e, rng) in rngs.iter_mut().enumerate() {
            for k in 0..m {
                (a[k * st + e], b[k * st + e]) = draw(rng);
            }
        }
        self.finish(state, false);
        Ok(())
    }

    /// [`BatchSimulator::step`] with the normals given instead of drawn: `normals[e·m + k]` is
    /// `(N_x, N_y)` of target `k` of episode `e` (field `normals` when the length is not
    /// `E·m`; a non-finite normal is refused as `NonFiniteValue`). The same operations as
    /// `step` after its sampler; with the normals the exact engine would draw (two
    /// `StandardNormal`s per target, x then y), the result is bit for bit
    /// [`Engine::Fast`](crate::Engine::Fast)'s step.
    pub fn step_with_normals(
        &mut self,
        state: &mut BatchState,
        controls: &[Vec2],
        normals: &[Vec2],
    ) -> Result<(), SimError> {
        let (m, st) = (state.m, state.stride);
        if normals.len() != state.episodes * m {
            return Err(SimError::SizeMismatch {
                field: "normals",
                expected: state.episodes * m,
                got: normals.len(),
            });
        }
        if let Some(index) = normals
            .iter()
            .position(|v| !(v.x.is_finite() && v.y.is_finite()))
        {
            return Err(SimError::NonFiniteValue {
                field: "normals",
                index,
            });
        }
        self.prepare(state, controls)?;
        let sc = &mut self.scratch;
        for e in 0..state.episodes {
            for k in 0..m {
                let v = normals[e * m + k];
                (sc.a[k * st + e], sc.b[k * st + e]) = (v.x, v.y);
            }
        }
        self.finish(state, true);
        Ok(())
    }

    /// The checks of a step, and the herders' next positions into the scratch.
    fn prepare(&mut self, state: &mut BatchState, controls: &[Vec2]) -> Result<(), SimError> {
        let (e_n, n, m, st) = (state.episodes, state.n, state.m, state.stride);
        let p = &self.params;
        let threshold = match p.interaction {
            InteractionEval::Auto { threshold } => threshold,
            _ => usize::MAX,
        };
        if n.saturating_mul(m) > threshold {
            return Err(SimError::Inconsistent(format!(
                "the batch engine sums every herder-target pair; n·m = {} is above the \
                 InteractionEval::Auto threshold {threshold} (use InteractionEval::Exact, or \
                 Simulator::step_batch for the cell list)",
                n * m
            )));
        }
        if controls.len() != e_n * n {
            return Err(SimError::SizeMismatch {
                field: "controls",
                expected: e_n * n,
                got: controls.len(),
            });
        }
        if let Some(index) = controls
            .iter()
            .position(|u| !(u.x.is_finite() && u.y.is_finite()))
        {
            return Err(SimError::NonFiniteValue {
                field: "controls",
                index,
            });
        }
        state.check_range()?;
        let sc = &mut self.scratch;
        for a in [&mut sc.a, &mut sc.b] {
            a.resize(m * st, 0.0);
        }
        for a in [&mut sc.hx, &mut sc.hy] {
            a.resize(n * st, 0.0);
        }
        // The herders, as `move_herders` (simulator.rs) moves them: the same operations, herder
        // by herder over all episodes (contiguous rows).
        let (clamp, l) = (p.boundary == Boundary::Clamp, p.l);
        for j in 0..n {
            let row = j * st..j * st + e_n;
            let (hx, hy) = (&state.hx[row.clone()], &state.hy[row.clone()]);
            let (ox, oy) = (&mut sc.hx[row.clone()], &mut sc.hy[row]);
            for (e, (((&x, &y), ox), oy)) in hx.iter().zip(hy).zip(ox).zip(oy).enumerate() {
                let mut h = Vec2::new(x, y);
                h += bound_speed(p.speed_clamp, controls[e * n + j], p.v_max_h) * p.dt;
                if clamp {
                    h = Vec2::new(h.x.clamp(-l, l), h.y.clamp(-l, l));
                }
                (*ox, *oy) = (h.x, h.y);
            }
        }
        Ok(())
    }

    /// The kernel and update of every target lane, then the herders' move and the bounds.
    fn finish(&mut self, state: &mut BatchState, given: bool) {
        let p = self.params;
        let k = Consts {
            lambda: p.lambda,
            s: 2.0 * p.beta / p.lambda,
            c: p.c,
            zeta: p.zeta,
            dt: p.dt,
            noise: p.sigma * p.dt.sqrt(),
            v_max: p.v_max_t,
            l: (p.boundary == Boundary::Clamp).then_some(p.l),
            semi: p.integrator == Integrator::SemiImplicit,
            norm: p.speed_clamp == SpeedClamp::Norm,
        };
        run(self.isa, given, &k, state, &self.scratch);
        std::mem::swap(&mut state.hx, &mut self.scratch.hx);
        std::mem::swap(&mut state.hy, &mut self.scratch.hy);
        // Conservative bounds of the new state (rounding covered by the factor 1 + 1e-12).
        let grow = 1.0 + 1e-12;
        let v_new = p.v_max_t * grow;
        let v_pos = if k.semi { v_new } else { state.bound_v };
        let box_l = |b: f64| if let Some(l) = k.l { b.min(l) } else { b };
        state.bound_t = box_l((state.bound_t + v_pos * p.dt) * grow);
        state.bound_v = v_new;
        state.bound_h = box_l((state.bound_h + p.v_max_h * grow * p.dt) * grow);
    }
}

fn check_params(p: &ModelParams) -> Result<(), SimError> {
    p.validate()?;
    if let InteractionEval::Cutoff { .. } = p.interaction {
        return Err(SimError::Inconsistent(
            "the batch engine sums every herder-target pair: InteractionEval::Cutoff is not \
             supported (use Exact or Auto, or Simulator::step_batch for the cell list)"
                .into(),
        ));
    }
    Ok(())
}

/// One target's three words, as the sampler's inputs: `w0 | w1 << 32` (one `next_u64`: the
/// low word first, as the stream runs) as `f64` bits, and `w2` (one `next_u32`) as an `f64`.
#[inline(always)]
fn draw<R: Rng + ?Sized>(rng: &mut R) -> (f64, f64) {
    let a = f64::from_bits(rng.next_u64());
    (a, f64::from(rng.next_u32()))
}

/// Draws `out.len()` pairs of normals from `rng` with the batch engine's sampler (the same
/// words and the same bits as a [`BatchSimulator::step`] of one episode with `m = out.len()`
/// targets draws; see the [module docs](self) for the law and its accuracy), computed with
/// [`Isa::detected`] (every ISA gives the same bits).
///
/// ```
/// use shepherd_sim::rand::SeedableRng;
/// let mut rng = shepherd_sim::rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let mut z = vec![shepherd_sim::Vec2::zeros(); 10_000];
/// shepherd_sim::batch::sample_normals(&mut rng, &mut z);
/// let mean = z.iter().map(|v| v.x).sum::<f64>() / 1e4;
/// let var = z.iter().map(|v| v.x * v.x).sum::<f64>() / 1e4;
/// assert!(mean.abs() < 0.05 && (var - 1.0).abs() < 0.05);
/// ```
pub fn sample_normals<R: Rng + ?Sized>(rng: &mut R, out: &mut [Vec2]) {
    sample_normals_with(Isa::detected(), rng, out)
}

/// [`sample_normals`] computed with `isa` (an ISA the CPU lacks runs as [`Isa::Portable`]).
pub fn sample_normals_with<R: Rng + ?Sized>(isa: Isa, rng: &mut R, out: &mut [Vec2]) {
    let m = out.len();
    let len = m.next_multiple_of(BLOCK);
    let (mut a, mut b) = (vec![0.0; len], vec![0.0; len]);
    for k in 0..m {
        (a[k], b[k]) = draw(rng);
    }
    let (mut nx, mut ny) = (vec![0.0; len], vec![0.0; len]);
    normals(isa, &a, &b, &mut nx, &mut ny);
    for (k, o) in out.iter_mut().enumerate() {
        *o = Vec2::new(nx[k], ny[k]);
    }
}

/// `√2`: mantissas above it are halved, so `ln` works on `[√½, √2]`.
const SQRT_2: f64 = std::f64::consts::SQRT_2;
/// `ln 2` split as in [`crate::fast`] (fdlibm's `ln2_hi`, `ln2_lo`): `e·ln2_hi` is exact.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1/(2k + 3)`, `k = 0, 1, …, 9`: `atanh(s)/s − 1 = z·Σ_k z^k/(2k + 3)`, `z = s²`
/// (truncation `z^11/23 < 1e-18` relative for `|s| ≤ 0.172`).
const ATANH: [f64; 10] = [
    1.0 / 3.0,
    1.0 / 5.0,
    1.0 / 7.0,
    1.0 / 9.0,
    1.0 / 11.0,
    1.0 / 13.0,
    1.0 / 15.0,
    1.0 / 17.0,
    1.0 / 19.0,
    1.0 / 21.0,
];
/// `(−1)^(k+1)/(2k + 3)!`, `k = 0, …, 7`: `sin x = x + x·z·Σ_k SIN[k]·z^k`, `z = x²`
/// (degree 17; truncation `x^19/19! < 1e-19` on `|x| ≤ π/4`).
const SIN: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5_040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
/// `(−1)^(k+1)/(2k + 2)!`, `k = 0, …, 7`: `cos x = 1 + z·Σ_k COS[k]·z^k` (degree 16;
/// truncation `x^18/18! < 3e-18`).
const COS: [f64; 8] = [
    -1.0 / 2.0,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
];
/// A quarter of the angle: `φ = w2·K + K0 = ((w2 + ½)·2^−32 − ½)·π/2 ∈ (−π/4, π/4)` (both
/// constants rounded once; `θ = 4φ`).
const K_ANGLE: f64 = std::f64::consts::FRAC_PI_2 / 4_294_967_296.0;
const K0_ANGLE: f64 = 0.5 * K_ANGLE - std::f64::consts::FRAC_PI_4;

/// `Σ_i c_i z^i` (at most 16 coefficients) by Estrin's scheme: pairs `c_i + c_{i+1}z`, then
/// pairs of those with `z²`, `z⁴`, …: a few dependent levels instead of Horner's `len − 1`, so
/// the sampler is not latency-bound.
#[inline(always)]
unsafe fn estrin<V: Lanes>(z: V, c: &[f64]) -> V {
    unsafe {
        let mut t = [V::splat(0.0); 8];
        let mut len = 0;
        for p in c.chunks(2) {
            t[len] = match *p {
                [a, b] => V::splat(a).add(V::splat(b).mul(z)),
                _ => V::splat(p[0]),
            };
            len += 1;
        }
        let mut zp = z.mul(z);
        while len > 1 {
            let mut k = 0;
            for i in (0..len).step_by(2) {
                t[k] = if i + 1 < len {
                    t[i].add(t[i + 1].mul(zp))
                } else {
                    t[i]
                };
                k += 1;
            }
            len = k;
            if len > 1 {
                zp = zp.mul(zp);
            }
        }
        t[0]
    }
}

/// Two vectors as one: every operation on both halves, adjacent in the instruction stream, so
/// two independent dependency chains are in flight (the sampler and the kernel are long
/// chains). Lane-wise the same operations as `V`, so the same bits.
#[derive(Clone, Copy)]
struct Pair<V>(V, V);

impl<V: Lanes> Lanes for Pair<V> {
    const N: usize = 2 * V::N;
    #[inline(always)]
    unsafe fn splat(x: f64) -> Self {
        unsafe { Pair(V::splat(x), V::splat(x)) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self {
        unsafe { Pair(V::load(p), V::load(p.add(V::N))) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        unsafe {
            self.0.store(p);
            self.1.store(p.add(V::N));
        }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        unsafe { Pair(self.0.add(b.0), self.1.add(b.1)) }
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        unsafe { Pair(self.0.sub(b.0), self.1.sub(b.1)) }
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        unsafe { Pair(self.0.mul(b.0), self.1.mul(b.1)) }
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        unsafe { Pair(self.0.div(b.0), self.1.div(b.1)) }
    }
    #[inline(always)]
    unsafe fn sqrt(self) -> Self {
        unsafe { Pair(self.0.sqrt(), self.1.sqrt()) }
    }
    #[inline(always)]
    unsafe fn min(self, b: Self) -> Self {
        unsafe { Pair(self.0.min(b.0), self.1.min(b.1)) }
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        unsafe { Pair(self.0.max(b.0), self.1.max(b.1)) }
    }
    #[inline(always)]
    unsafe fn exp2_bits(self) -> Self {
        unsafe { Pair(self.0.exp2_bits(), self.1.exp2_bits()) }
    }
    #[inline(always)]
    unsafe fn keep(self, r: Self, y: Self, y_max: Self) -> Self {
        unsafe {
            Pair(
                self.0.keep(r.0, y.0, y_max.0),
                self.1.keep(r.1, y.1, y_max.1),
            )
        }
    }
    #[inline(always)]
    unsafe fn all_ge(self, b: Self) -> bool {
        unsafe { self.0.all_ge(b.0) & self.1.all_ge(b.1) }
    }
    #[inline(always)]
    unsafe fn select_lt(self, b: Self, x: Self, y: Self) -> Self {
        unsafe {
            Pair(
                self.0.select_lt(b.0, x.0, y.0),
                self.1.select_lt(b.1, x.1, y.1),
            )
        }
    }
    #[inline(always)]
    unsafe fn one_to_two_from_bits(self) -> Self {
        unsafe { Pair(self.0.one_to_two_from_bits(), self.1.one_to_two_from_bits()) }
    }
    #[inline(always)]
    unsafe fn exponent_mantissa(self) -> (Self, Self) {
        unsafe {
            let ((e0, m0), (e1, m1)) = (self.0.exponent_mantissa(), self.1.exponent_mantissa());
            (Pair(e0, e1), Pair(m0, m1))
        }
    }
}

/// Box–Muller on every lane: `a` holds the 64 random bits of `u` (as `f64` bits), `b` the angle
/// word `w2` as an `f64` (an integer in `[0, 2^32)`). Only multiplies, adds, one division, one
/// square root and exact bit operations, in one order: the same bits on every [`Isa`].
#[inline(always)]
unsafe fn normal_v<V: Lanes>(a: V, b: V) -> (V, V) {
    unsafe {
        let one = V::splat(1.0);
        // u = 2 − [1, 2) ∈ [2^−52, 1] (exact), u = 2^e·m, m ∈ [√½, √2].
        let u = V::splat(2.0).sub(a.one_to_two_from_bits());
        let (e0, m0) = u.exponent_mantissa();
        let sq2 = V::splat(SQRT_2);
        let m = sq2.select_lt(m0, m0.mul(V::splat(0.5)), m0);
        let e = sq2.select_lt(m0, e0.add(one), e0);
        // ln m = 2·atanh(s), s = (m − 1)/(m + 1) ∈ [−0.172, 0.172].
        let s = m.sub(one).div(m.add(one));
        let z = s.mul(s);
        let t = s.add(s.mul(z).mul(estrin(z, &ATANH)));
        let ln_m = t.add(t);
        let ln_u = e
            .mul(V::splat(LN2_HI))
            .add(ln_m.add(e.mul(V::splat(LN2_LO))));
        let r = ln_u.mul(V::splat(-2.0)).sqrt();
        // θ = 4φ, φ = x ∈ (−π/4, π/4): cos and sin of φ by their series, then the double-angle
        // formulas twice (`cos 2φ = c² − s²`, `sin 2φ = 2cs`).
        let x = b.mul(V::splat(K_ANGLE)).add(V::splat(K0_ANGLE));
        let x2 = x.mul(x);
        let sn = x.add(x.mul(x2).mul(estrin(x2, &SIN)));
        let cs = one.add(x2.mul(estrin(x2, &COS)));
        let double = |c: V, s: V| {
            let cs = c.mul(s);
            (c.mul(c).sub(s.mul(s)), cs.add(cs))
        };
        let (c2, s2) = double(cs, sn);
        let (ox, oy) = double(c2, s2);
        (r.mul(ox), r.mul(oy))
    }
}

/// [`normal_v`] over arrays of a length that is a multiple of [`BLOCK`].
///
/// # Safety
/// The CPU runs `V`'s instructions.
#[inline(always)]
unsafe fn normals_body<V: Lanes>(a: &[f64], b: &[f64], nx: &mut [f64], ny: &mut [f64]) {
    let len = a.len();
    assert!(len.is_multiple_of(BLOCK) && b.len() == len && nx.len() == len && ny.len() == len);
    // SAFETY: every access is at `i + V::N ≤ len`.
    unsafe {
        for i in (0..len).step_by(V::N) {
            let (x, y) = normal_v(V::load(a.as_ptr().add(i)), V::load(b.as_ptr().add(i)));
            x.store(nx.as_mut_ptr().add(i));
            y.store(ny.as_mut_ptr().add(i));
        }
    }
}

/// One coordinate's update, as `update_comp` in [`crate::fast`] (the same operations), except
/// the speed bound, done by the caller for the norm bound.
#[inline(always)]
unsafe fn velocity<V: Lanes>(k: &Consts, v0: V, f: V, nz: V) -> V {
    unsafe {
        let a = f
            .mul(V::splat(k.c))
            .sub(v0.mul(V::splat(k.zeta)))
            .mul(V::splat(k.dt));
        v0.add(a).add(nz.mul(V::splat(k.noise)))
    }
}

#[inline(always)]
unsafe fn position<V: Lanes>(k: &Consts, t0: V, vp: V) -> V {
    unsafe {
        let t1 = t0.add(vp.mul(V::splat(k.dt)));
        match k.l {
            Some(l) => t1.max(V::splat(-l)).min(V::splat(l)),
            None => t1,
        }
    }
}

/// The whole step of every target lane: the force from the episode's herders (the lanes'
/// current positions in `st.hx`, `st.hy`), the normals (computed from the scratch's words, or
/// read from it when `GIVEN`), the update.
///
/// # Safety
/// The CPU runs `V`'s instructions.
#[inline(always)]
unsafe fn step_body<V: Lanes, const GIVEN: bool>(k: &Consts, st: &mut BatchState, sc: &Scratch) {
    let (n, m, stride) = (st.n, st.m, st.stride);
    assert!(stride.is_multiple_of(BLOCK));
    assert!(st.hx.len() == n * stride && st.hy.len() == n * stride);
    for a in [&st.tx, &st.ty, &st.vx, &st.vy, &sc.a, &sc.b] {
        assert!(a.len() == m * stride);
    }
    // SAFETY: every access is at `row·stride + b + V::N ≤ rows·stride` in arrays of that length.
    unsafe {
        let (lv, sv) = (V::splat(k.lambda), V::splat(k.s));
        let (vlo, vhi) = (V::splat(-k.v_max), V::splat(k.v_max));
        for b in (0..stride).step_by(V::N) {
            for t in 0..m {
                let o = t * stride + b;
                let tx = V::load(st.tx.as_ptr().add(o));
                let ty = V::load(st.ty.as_ptr().add(o));
                let mut fx = V::splat(0.0);
                let mut fy = V::splat(0.0);
                for j in 0..n {
                    let h = j * stride + b;
                    let dx = tx.sub(V::load(st.hx.as_ptr().add(h)));
                    let dy = ty.sub(V::load(st.hy.as_ptr().add(h)));
                    let c = coef_v(dx, dy, lv, sv);
                    fx = fx.add(dx.mul(c));
                    fy = fy.add(dy.mul(c));
                }
                let (na, nb) = (V::load(sc.a.as_ptr().add(o)), V::load(sc.b.as_ptr().add(o)));
                let (nx, ny) = if GIVEN { (na, nb) } else { normal_v(na, nb) };
                let vx0 = V::load(st.vx.as_ptr().add(o));
                let vy0 = V::load(st.vy.as_ptr().add(o));
                let mut wx = velocity(k, vx0, fx, nx);
                let mut wy = velocity(k, vy0, fy, ny);
                if k.norm {
                    // `bound_speed(Norm)`: `if |w| > v_max { w·(v_max/|w|) } else { w }`
                    // (`|w|` finite: velocities and forces are bounded).
                    let r = wx.mul(wx).add(wy.mul(wy)).sqrt();
                    let q = vhi.div(r);
                    wx = vhi.select_lt(r, wx.mul(q), wx);
                    wy = vhi.select_lt(r, wy.mul(q), wy);
                } else {
                    wx = wx.max(vlo).min(vhi);
                    wy = wy.max(vlo).min(vhi);
                }
                let (px, py) = if k.semi { (wx, wy) } else { (vx0, vy0) };
                position(k, tx, px).store(st.tx.as_mut_ptr().add(o));
                position(k, ty, py).store(st.ty.as_mut_ptr().add(o));
                wx.store(st.vx.as_mut_ptr().add(o));
                wy.store(st.vy.as_mut_ptr().add(o));
            }
        }
    }
}

fn run_portable(given: bool, k: &Consts, st: &mut BatchState, sc: &Scratch) {
    // SAFETY: `f64` lanes need no extension.
    unsafe {
        if given {
            step_body::<Pair<f64>, true>(k, st, sc)
        } else {
            step_body::<Pair<f64>, false>(k, st, sc)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2(given: bool, k: &Consts, st: &mut BatchState, sc: &Scratch) {
    use std::arch::x86_64::__m256d;
    // SAFETY: this function runs only with AVX2.
    unsafe {
        if given {
            step_body::<Pair<__m256d>, true>(k, st, sc)
        } else {
            step_body::<Pair<__m256d>, false>(k, st, sc)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn run_avx512(given: bool, k: &Consts, st: &mut BatchState, sc: &Scratch) {
    use std::arch::x86_64::__m512d;
    // SAFETY: this function runs only with AVX-512F.
    unsafe {
        if given {
            step_body::<Pair<__m512d>, true>(k, st, sc)
        } else {
            step_body::<Pair<__m512d>, false>(k, st, sc)
        }
    }
}

/// [`step_body`] with `isa` (unavailable ⇒ portable).
fn run(isa: Isa, given: bool, k: &Consts, st: &mut BatchState, sc: &Scratch) {
    #[cfg(target_arch = "x86_64")]
    {
        if isa == Isa::Avx512 && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { run_avx512(given, k, st, sc) };
        }
        if isa == Isa::Avx2 && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { run_avx2(given, k, st, sc) };
        }
    }
    let _ = isa;
    run_portable(given, k, st, sc)
}

fn normals_portable(a: &[f64], b: &[f64], nx: &mut [f64], ny: &mut [f64]) {
    // SAFETY: `f64` lanes need no extension.
    unsafe { normals_body::<Pair<f64>>(a, b, nx, ny) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn normals_avx2(a: &[f64], b: &[f64], nx: &mut [f64], ny: &mut [f64]) {
    // SAFETY: this function runs only with AVX2.
    unsafe { normals_body::<Pair<std::arch::x86_64::__m256d>>(a, b, nx, ny) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn normals_avx512(a: &[f64], b: &[f64], nx: &mut [f64], ny: &mut [f64]) {
    // SAFETY: this function runs only with AVX-512F.
    unsafe { normals_body::<Pair<std::arch::x86_64::__m512d>>(a, b, nx, ny) }
}

fn normals(isa: Isa, a: &[f64], b: &[f64], nx: &mut [f64], ny: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if isa == Isa::Avx512 && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { normals_avx512(a, b, nx, ny) };
        }
        if isa == Isa::Avx2 && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { normals_avx2(a, b, nx, ny) };
        }
    }
    let _ = isa;
    normals_portable(a, b, nx, ny)
}
