//! One step of the discrete-time model (paper eqs. `herders_dyn`, `targets_dyn`, `targets_vel`,
//! `target_full_dyn`).

use rand::Rng;
use rand_distr::StandardNormal;

use crate::Vec2;
use crate::cell_list::{CellForces, CellGrid};
use crate::error::SimError;
use crate::fast::{self, FastScratch, Isa, UpdateConsts, pair_repulsion_fast};
use crate::kernel::pair_repulsion;
use crate::params::{Boundary, Integrator, InteractionEval, ModelParams, SpeedClamp};
use crate::state::State;

/// A validated model plus reusable scratch space: the only way to step a [`State`].
///
/// One call of [`Simulator::step`] is, with `u` and `V` bounded as [`SpeedClamp`] says:
/// - `H(k+1) = H(k) + u(k)Δt`
/// - `T(k+1) = T(k) + V(k)Δt` (or `V(k+1)Δt` with [`Integrator::SemiImplicit`])
/// - `V(k+1) = V(k) + (−ζV(k) + c·i^HT(H(k), T(k)))Δt + σ·N·√Δt`, then bounded by `V_max,T`
/// - positions clamped to `[−L, L]²` with [`Boundary::Clamp`].
///
/// Noise: two standard normals per target, drawn x then y, targets in index order. The same
/// seed gives bit-identical trajectories.
///
/// ```
/// use rand::SeedableRng;
/// use rand_chacha::ChaCha8Rng;
/// use shepherd_sim::{ModelParams, Simulator, State, Vec2};
///
/// // One herder pushes one target towards the goal at the origin.
/// let mut sim = Simulator::new(ModelParams::default()).unwrap();
/// let mut state = State::at_rest(vec![Vec2::new(22.0, 0.0)], vec![Vec2::new(20.0, 0.0)]).unwrap();
/// let mut rng = ChaCha8Rng::seed_from_u64(0);
/// for _ in 0..400 {
///     let (h, t) = (state.herders[0], state.targets[0]);
///     let behind = t + t.normalize() * 1.5;           // aim just behind the target
///     let u = (behind - h) * 5.0;                      // saturated by V_max,H inside step
///     sim.step(&mut state, &[u], &mut rng).unwrap();
/// }
/// assert!(state.targets[0].norm() < 20.0);
/// ```
#[derive(Debug, Clone)]
pub struct Simulator {
    params: ModelParams,
    grid: CellGrid,
    /// The fast engine's vectorised cell-list sums.
    cell_forces: CellForces,
    engine: Engine,
    isa: Isa,
    fast: FastScratch,
    /// [`Engine::Batch`]'s stepper, made on its first step (and again after `set_params`).
    batch: Option<Box<crate::batch::BatchSimulator>>,
}

/// How [`Simulator`] evaluates the herder → target repulsion. Not part of [`ModelParams`]: every
/// engine steps the same model; `Exact` and `Fast` also draw the same random numbers in the same
/// order (`Batch` draws its own).
///
/// - [`Engine::Exact`] (the default): the kernel as written, `½(1 − tanh(β(d − λ)/λ))` with the
///   system `libm`'s `tanh`, target by target. Its trajectories are the reference (the golden
///   tests pin their bits).
/// - [`Engine::Fast`]: the algebraically identical logistic `1/(1 + e^{2β(d − λ)/λ})` with the
///   crate's own `exp` ([`crate::fast`]), vectorised across targets (AVX-512F, AVX2 or portable,
///   chosen at run time, see [`Isa`]), and across episodes in [`Simulator::step_batch`]. The
///   same bits on every x86-64 whatever the vector width, and for `step` and `step_batch`; each
///   kernel weight within `1e-15` of the exact one, so one step from the same state and RNG
///   differs from an exact step by at most `c·Δt²·n·1e-15`-scale amounts in positions and
///   `c·Δt·n·(2e-15 + …)` in velocities (`tests/fast.rs` states and checks the bound). Large
///   herds (the cell list, [`InteractionEval`]) use the same fast weight, vectorised across the
///   targets of each cell.
///
/// ```
/// use rand::SeedableRng;
/// use rand_chacha::ChaCha8Rng;
/// use shepherd_sim::{Engine, ModelParams, Simulator, State, Vec2};
///
/// let exact = Simulator::new(ModelParams::default()).unwrap();
/// assert_eq!(exact.engine(), Engine::Exact);
/// let mut fast = exact.clone().with_engine(Engine::Fast);
/// let mut exact = exact;
/// let s0 = State::at_rest(vec![Vec2::new(1.0, 0.0)], vec![Vec2::new(0.0, 0.5)]).unwrap();
/// let (mut a, mut b) = (s0.clone(), s0);
/// let mut ra = ChaCha8Rng::seed_from_u64(7);
/// let mut rb = ra.clone();
/// for _ in 0..100 {
///     exact.step(&mut a, &[Vec2::zeros()], &mut ra).unwrap();
///     fast.step(&mut b, &[Vec2::zeros()], &mut rb).unwrap();
/// }
/// // Same noise, kernels equal to rounding: the trajectories agree closely.
/// assert!((a.targets[0] - b.targets[0]).norm() < 1e-9);
/// ```
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// The kernel with `libm`'s `tanh`, one target at a time (bit-for-bit the reference).
    #[default]
    Exact,
    /// The logistic kernel with the crate's own `exp`, vectorised across targets and episodes.
    Fast,
    /// The structure-of-arrays engine of [`crate::batch`] (vectorised across episodes, the fast
    /// kernel, its own vectorised Box–Muller sampler): the same model, **other random numbers**
    /// than the two engines above (the same seed gives another sample of the same law). Through
    /// `Simulator` each call converts the states to a [`crate::batch::BatchState`] and back (for
    /// statistical checks of whole protocols; for speed use [`crate::batch::BatchSimulator`]
    /// directly). Every pair is summed, so [`InteractionEval::Cutoff`](crate::InteractionEval),
    /// and `Auto` above its threshold, are refused by `step` with a typed error.
    Batch,
}

impl Simulator {
    /// Validates `params`; an invalid model cannot be built, so it cannot be stepped.
    pub fn new(params: ModelParams) -> Result<Self, SimError> {
        params.validate()?;
        Ok(Simulator {
            params,
            grid: CellGrid::default(),
            cell_forces: CellForces::default(),
            engine: Engine::Exact,
            isa: Isa::detected(),
            fast: FastScratch::default(),
            batch: None,
        })
    }

    /// The engine in use ([`Engine::Exact`] unless set).
    pub fn engine(&self) -> Engine {
        self.engine
    }

    /// Selects the engine for the following steps.
    pub fn set_engine(&mut self, engine: Engine) {
        self.engine = engine;
    }

    /// `self` with `engine` selected.
    pub fn with_engine(mut self, engine: Engine) -> Self {
        self.engine = engine;
        self
    }

    /// The instruction set of [`Engine::Fast`]'s kernel ([`Isa::detected`] unless set).
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Selects the instruction set of [`Engine::Fast`]'s kernel, if this CPU runs it (returns
    /// whether it does; otherwise nothing changes). Every variant gives the same bits.
    pub fn set_isa(&mut self, isa: Isa) -> bool {
        let ok = isa.is_available();
        if ok {
            self.isa = isa;
        }
        ok
    }

    /// The model parameters.
    pub fn params(&self) -> &ModelParams {
        &self.params
    }

    /// Replaces the parameters (validated), e.g. per episode in the robustness experiment.
    pub fn set_params(&mut self, params: ModelParams) -> Result<(), SimError> {
        params.validate()?;
        self.params = params;
        self.batch = None;
        Ok(())
    }

    /// Bounds a vector to `v_max` by the configured [`SpeedClamp`].
    #[inline]
    pub fn bound_speed(&self, v: Vec2, v_max: f64) -> Vec2 {
        bound_speed(self.params.speed_clamp, v, v_max)
    }

    /// The cutoff radius in use for `n` herders and `m` targets, `None` when the sum is exact.
    pub fn cutoff_for(&self, n: usize, m: usize) -> Option<f64> {
        match self.params.interaction {
            InteractionEval::Exact => None,
            InteractionEval::Cutoff { tolerance } => Some(self.params.cutoff_radius(tolerance)),
            InteractionEval::Auto { threshold } => {
                (n.saturating_mul(m) > threshold).then(|| self.params.cutoff_radius(1e-12))
            }
        }
    }

    /// The repulsion `i^HT` on a target at `t` from all `herders` (exact sum).
    pub fn interaction(&self, t: Vec2, herders: &[Vec2]) -> Vec2 {
        crate::kernel::interaction(t, herders, self.params.beta, self.params.lambda)
    }

    /// The repulsion `i^HT_i` on every target, written to `out` (resized to `targets.len()`),
    /// evaluated exactly as [`Simulator::step`] does for these sizes: the exact sum or the cell
    /// list, per [`ModelParams::interaction`] and [`Simulator::cutoff_for`]. Bit-identical to the
    /// force inside `step`; allocation-free once `out` and the cell list are warm.
    ///
    /// The inputs are not checked: the field is finite for coordinates within
    /// `±`[`MAX_COORDINATE`](crate::MAX_COORDINATE) (what `step` accepts); beyond it the exact
    /// sum can be NaN (a difference of positions overflowing to inf).
    ///
    /// ```
    /// use shepherd_sim::{ModelParams, Simulator, Vec2};
    /// let mut sim = Simulator::new(ModelParams::default()).unwrap();
    /// let mut f = Vec::new();
    /// sim.interaction_field(&[Vec2::zeros()], &[Vec2::new(1.0, 0.0), Vec2::new(50.0, 0.0)], &mut f);
    /// assert!(f[0].x > 0.9 && f[1].x < 1e-12);
    /// ```
    pub fn interaction_field(&mut self, herders: &[Vec2], targets: &[Vec2], out: &mut Vec<Vec2>) {
        let cutoff = self.cutoff_for(herders.len(), targets.len());
        if let Some(rc) = cutoff {
            self.grid.build(herders, rc);
        }
        out.clear();
        let (beta, lambda) = (self.params.beta, self.params.lambda);
        match (self.engine, cutoff) {
            (Engine::Exact, _) => out.extend(
                targets
                    .iter()
                    .map(|&t| force_on(t, herders, &self.grid, cutoff, beta, lambda)),
            ),
            (Engine::Fast | Engine::Batch, Some(rc)) => {
                let s = 2.0 * beta / lambda;
                let cf = &mut self.cell_forces;
                cf.compute(self.isa, &self.grid, targets, rc, lambda, s);
                out.extend((0..targets.len()).map(|i| Vec2::new(cf.fx[i], cf.fy[i])));
            }
            (Engine::Fast | Engine::Batch, None) => {
                let s = 2.0 * beta / lambda;
                self.fast.load_targets(targets.iter().copied());
                self.fast.run_shared(self.isa, herders, lambda, s);
                let f = &self.fast;
                out.extend((0..targets.len()).map(|i| Vec2::new(f.fx[i], f.fy[i])));
            }
        }
    }

    /// The deterministic part of the target acceleration, `−ζV + c·i^HT(H, T)` (exact sum).
    pub fn drift(&self, t: Vec2, v: Vec2, herders: &[Vec2]) -> Vec2 {
        -v * self.params.zeta + self.interaction(t, herders) * self.params.c
    }

    /// Advances `state` by one step `Δt` with herder commands `controls` (one per herder; bounded
    /// by `V_max,H` here, so callers may pass raw commands).
    ///
    /// Errors (nothing is modified, no random number is drawn): `controls.len() != n`,
    /// `velocities.len() != m`, a non-finite command, or a state that [`State::check`] refuses
    /// (a coordinate NaN, ±inf, or finite but beyond `±`[`MAX_COORDINATE`](crate::MAX_COORDINATE),
    /// where a difference of positions could overflow to inf and the step to NaN).
    ///
    /// The bound the crate guarantees: from an accepted state, a model with the scales the
    /// invariant tests cover (every positive parameter within `10^±6`, `Δt ≤ 10`) steps to a
    /// finite state. On the unbounded plane agents can drift beyond the bound only after about
    /// `1e30 / (V_max·Δt)` steps; the step after that is refused, never NaN.
    ///
    /// Allocation-free once warm: the exact path never allocates, and the cell list reuses its
    /// buffers (it grows only when a step needs more cells or herders than any before it).
    pub fn step<R: Rng + ?Sized>(
        &mut self,
        state: &mut State,
        controls: &[Vec2],
        rng: &mut R,
    ) -> Result<(), SimError> {
        check_step_inputs(state, controls)?;
        if self.engine == Engine::Batch {
            return self.step_with_batch_engine(std::slice::from_mut(state), controls, &mut [rng]);
        }
        self.step_unchecked(state, controls, rng);
        Ok(())
    }

    /// [`Engine::Batch`]: the episodes (all of one size, or else one at a time) stepped by
    /// [`crate::batch::BatchSimulator`], converted to its layout and back.
    fn step_with_batch_engine<R: Rng>(
        &mut self,
        states: &mut [State],
        controls: &[Vec2],
        rngs: &mut [R],
    ) -> Result<(), SimError> {
        use crate::batch::{BatchSimulator, BatchState};
        let batch = match &mut self.batch {
            Some(b) => b,
            slot => slot.insert(Box::new(BatchSimulator::new(self.params)?)),
        };
        let Some(first) = states.first() else {
            return Ok(());
        };
        let shape = (first.num_herders(), first.num_targets());
        if states
            .iter()
            .all(|s| (s.num_herders(), s.num_targets()) == shape)
        {
            let mut b = BatchState::from_states(states)?;
            batch.step(&mut b, controls, rngs)?;
            return b.write_states(states);
        }
        // Mixed sizes: check every episode's batch first (nothing moves on error), then step.
        let mut packed = Vec::with_capacity(states.len());
        for s in states.iter() {
            packed.push(BatchState::from_states(std::slice::from_ref(s))?);
        }
        let mut off = 0;
        for ((s, b), rng) in states.iter_mut().zip(&mut packed).zip(rngs.iter_mut()) {
            let n = s.num_herders();
            batch.step(b, &controls[off..off + n], std::slice::from_mut(rng))?;
            b.write_states(std::slice::from_mut(s))?;
            off += n;
        }
        Ok(())
    }

    /// Advances many independent episodes by one step each, in lockstep, with shared parameters.
    ///
    /// Episode `e` is `states[e]`, driven by its own RNG `rngs[e]` and by the commands
    /// `controls[o_e .. o_e + n_e]`, where `n_e = states[e].num_herders()` and `o_e` is the sum of
    /// the `n` of the episodes before it (the episodes' commands concatenated in order). The
    /// result is **bit-for-bit** what `step(&mut states[e], &controls[o_e..o_e + n_e], &mut
    /// rngs[e])` gives for each `e` in turn; episodes may have different `n` and `m`.
    ///
    /// All inputs are checked before any episode is touched: on error nothing has moved.
    /// Errors: `rngs.len() != states.len()` (field `rngs`), `controls.len() != Σ n_e` (field
    /// `controls`), and the per-episode errors of [`Simulator::step`].
    ///
    /// To use several cores, split `states`, `rngs` and `controls` at episode boundaries and give
    /// each thread its own clone of the `Simulator` (the clone only carries scratch space).
    ///
    /// ```
    /// use rand::SeedableRng;
    /// use rand_chacha::ChaCha8Rng;
    /// use shepherd_sim::{InitialCondition, ModelParams, Simulator, State, Vec2};
    ///
    /// let mut sim = Simulator::new(ModelParams::default()).unwrap();
    /// let ic = InitialCondition::validation(100.0);
    /// let mut rngs: Vec<ChaCha8Rng> = (0..8).map(ChaCha8Rng::seed_from_u64).collect();
    /// let mut states: Vec<State> =
    ///     rngs.iter_mut().map(|r| State::sample(2, 5, &ic, &ic, r).unwrap()).collect();
    /// let controls = vec![Vec2::new(1.0, -1.0); 8 * 2]; // 2 herders per episode
    /// for _ in 0..10 {
    ///     sim.step_batch(&mut states, &controls, &mut rngs).unwrap();
    /// }
    /// assert!(sim.step_batch(&mut states, &controls[1..], &mut rngs).is_err());
    /// ```
    pub fn step_batch<R: Rng>(
        &mut self,
        states: &mut [State],
        controls: &[Vec2],
        rngs: &mut [R],
    ) -> Result<(), SimError> {
        if rngs.len() != states.len() {
            return Err(SimError::SizeMismatch {
                field: "rngs",
                expected: states.len(),
                got: rngs.len(),
            });
        }
        let total: usize = states.iter().map(State::num_herders).sum();
        if controls.len() != total {
            return Err(SimError::SizeMismatch {
                field: "controls",
                expected: total,
                got: controls.len(),
            });
        }
        let mut off = 0;
        for s in states.iter() {
            let n = s.num_herders();
            check_step_inputs(s, &controls[off..off + n])?;
            off += n;
        }
        match self.engine {
            Engine::Exact => {
                let mut off = 0;
                for (s, rng) in states.iter_mut().zip(rngs.iter_mut()) {
                    let n = s.num_herders();
                    self.step_exact(s, &controls[off..off + n], rng);
                    off += n;
                }
            }
            Engine::Fast => self.step_batch_fast(states, controls, rngs),
            Engine::Batch => return self.step_with_batch_engine(states, controls, rngs),
        }
        Ok(())
    }

    /// The step proper; inputs already checked by [`check_step_inputs`].
    fn step_unchecked<R: Rng + ?Sized>(
        &mut self,
        state: &mut State,
        controls: &[Vec2],
        rng: &mut R,
    ) {
        match self.engine {
            Engine::Exact => self.step_exact(state, controls, rng),
            Engine::Fast => self.step_fast(state, controls, rng),
            Engine::Batch => unreachable!("Engine::Batch is stepped by step_with_batch_engine"),
        }
    }

    /// [`Engine::Fast`]'s step of one episode: the vectorised kernel over its targets (or the
    /// cell list with the fast weight), then the same update and draws as [`Self::step_exact`].
    fn step_fast<R: Rng + ?Sized>(&mut self, state: &mut State, controls: &[Vec2], rng: &mut R) {
        let n = state.herders.len();
        let m = state.targets.len();
        let p = self.params;
        let sqrt_dt = p.dt.sqrt();
        let (lambda, s) = (p.lambda, 2.0 * p.beta / p.lambda);
        match self.cutoff_for(n, m) {
            Some(rc) => {
                self.grid.build(&state.herders, rc);
                let cf = &mut self.cell_forces;
                cf.compute(self.isa, &self.grid, &state.targets, rc, lambda, s);
                update_targets_with(&p, sqrt_dt, state, &cf.fx, &cf.fy, rng);
            }
            // Fewer targets than one vector: the scalar lane, with no packing (the same
            // operations in the same order as the vectorised kernel, so the same bits).
            None if m < crate::fast::LANES => {
                let herders = &state.herders;
                for (t, v) in state.targets.iter_mut().zip(state.velocities.iter_mut()) {
                    let f = herders.iter().fold(Vec2::zeros(), |acc, &h| {
                        acc + pair_repulsion_fast(*t, h, lambda, s)
                    });
                    update_target(&p, sqrt_dt, t, v, f, rng);
                }
            }
            None => {
                let fast = &mut self.fast;
                fast.load_targets(state.targets.iter().copied());
                fast.run_shared(self.isa, &state.herders, lambda, s);
                update_targets_with(&p, sqrt_dt, state, &fast.fx, &fast.fy, rng);
            }
        }
        move_herders(&p, state, controls);
    }

    /// [`Engine::Fast`]'s batch: episodes that sum exactly are packed, a few hundred targets at
    /// a time, into one structure-of-arrays block (lane = target, each lane carrying its own
    /// episode's herders, padded with the target itself, which adds an exact `+0`), so one
    /// kernel call serves many small episodes; then each episode draws its noise in order, as
    /// [`Self::step_fast`] does. Episodes large enough for the cell list are stepped alone.
    fn step_batch_fast<R: Rng>(&mut self, states: &mut [State], controls: &[Vec2], rngs: &mut [R]) {
        /// Targets per packed block: the block's arrays stay in L1/L2.
        const CHUNK: usize = 512;
        let p = self.params;
        let sqrt_dt = p.dt.sqrt();
        let (lambda, s) = (p.lambda, 2.0 * p.beta / p.lambda);
        let sizes = |st: &State| (st.num_herders(), st.num_targets());
        // Cell-list episodes, and episodes of fewer targets than one vector (whose scalar step
        // with the far-pair skip measured faster than packing them), step alone.
        let alone = |sim: &Self, (n, m): (usize, usize)| {
            m < crate::fast::LANES || sim.cutoff_for(n, m).is_some()
        };
        let (mut e, mut off) = (0, 0);
        while e < states.len() {
            let (n, m) = sizes(&states[e]);
            if alone(self, (n, m)) {
                self.step_fast(&mut states[e], &controls[off..off + n], &mut rngs[e]);
                off += n;
                e += 1;
                continue;
            }
            let (start, mut g, mut total, mut nmax) = (e, e, 0, 0);
            while g < states.len() {
                let (n, m) = sizes(&states[g]);
                if alone(self, (n, m)) || (g > start && total + m > CHUNK) {
                    break;
                }
                total += m;
                nmax = nmax.max(n);
                g += 1;
            }
            let group = &mut states[start..g];
            let fast = &mut self.fast;
            fast.load_targets(group.iter().flat_map(|st| st.targets.iter().copied()));
            let len = fast.tx.len();
            if fast.hx.len() != nmax * len {
                fast.hx.resize(nmax * len, 0.0);
                fast.hy.resize(nmax * len, 0.0);
            }
            let mut i = 0;
            for st in group.iter() {
                for (k, t) in st.targets.iter().enumerate() {
                    for j in 0..nmax {
                        let h = st.herders.get(j).unwrap_or(t);
                        fast.hx[j * len + i + k] = h.x;
                        fast.hy[j * len + i + k] = h.y;
                    }
                }
                i += st.num_targets();
            }
            fast.run_per_lane(self.isa, nmax, lambda, s);
            // The noise, episode by episode in target order (x then y), as `step` draws it.
            for a in [&mut fast.vx, &mut fast.vy, &mut fast.nx, &mut fast.ny] {
                a.resize(len, 0.0);
            }
            let mut i = 0;
            for (st, rng) in group.iter().zip(rngs[start..g].iter_mut()) {
                for (k, v) in st.velocities.iter().enumerate() {
                    fast.vx[i + k] = v.x;
                    fast.vy[i + k] = v.y;
                    fast.nx[i + k] = rng.sample(StandardNormal);
                    fast.ny[i + k] = rng.sample(StandardNormal);
                }
                i += st.num_targets();
            }
            match p.speed_clamp {
                SpeedClamp::PerComponent => {
                    let u = UpdateConsts {
                        c: p.c,
                        zeta: p.zeta,
                        dt: p.dt,
                        noise: p.sigma * sqrt_dt,
                        v_max: p.v_max_t,
                        l: (p.boundary == Boundary::Clamp).then_some(p.l),
                        semi: p.integrator == Integrator::SemiImplicit,
                    };
                    fast::update(self.isa, u, fast);
                }
                SpeedClamp::Norm => {
                    for k in 0..len {
                        let (mut t, mut v) = (
                            Vec2::new(fast.tx[k], fast.ty[k]),
                            Vec2::new(fast.vx[k], fast.vy[k]),
                        );
                        let f = Vec2::new(fast.fx[k], fast.fy[k]);
                        let noise = Vec2::new(fast.nx[k], fast.ny[k]);
                        update_with_noise(&p, sqrt_dt, &mut t, &mut v, f, noise);
                        (fast.tx[k], fast.ty[k], fast.vx[k], fast.vy[k]) = (t.x, t.y, v.x, v.y);
                    }
                }
            }
            let mut i = 0;
            for st in group.iter_mut() {
                let n = st.num_herders();
                for (k, (t, v)) in st
                    .targets
                    .iter_mut()
                    .zip(st.velocities.iter_mut())
                    .enumerate()
                {
                    *t = Vec2::new(fast.tx[i + k], fast.ty[i + k]);
                    *v = Vec2::new(fast.vx[i + k], fast.vy[i + k]);
                }
                move_herders(&p, st, &controls[off..off + n]);
                i += st.num_targets();
                off += n;
            }
            e = g;
        }
    }

    /// [`Engine::Exact`]'s step: the reference, target by target.
    fn step_exact<R: Rng + ?Sized>(&mut self, state: &mut State, controls: &[Vec2], rng: &mut R) {
        let n = state.herders.len();
        let m = state.targets.len();
        let p = self.params;
        let sqrt_dt = p.dt.sqrt();
        let (beta, lambda) = (p.beta, p.lambda);
        let cutoff = self.cutoff_for(n, m);
        if let Some(rc) = cutoff {
            self.grid.build(&state.herders, rc);
        }
        let herders = &state.herders;
        let grid = &self.grid;
        for (t, v) in state.targets.iter_mut().zip(state.velocities.iter_mut()) {
            let f = force_on(*t, herders, grid, cutoff, beta, lambda);
            update_target(&p, sqrt_dt, t, v, f, rng);
        }
        move_herders(&p, state, controls);
    }
}

/// One target's Euler–Maruyama update with force `f`: two standard normals (x, then y), the
/// velocity, its bound, the position, the box. Shared by both engines, so they differ only in `f`.
#[inline(always)]
/// [`update_target`] for every target in index order, with the force `(fx[i], fy[i])`.
fn update_targets_with<R: Rng + ?Sized>(
    p: &ModelParams,
    sqrt_dt: f64,
    state: &mut State,
    fx: &[f64],
    fy: &[f64],
    rng: &mut R,
) {
    for (i, (t, v)) in state
        .targets
        .iter_mut()
        .zip(state.velocities.iter_mut())
        .enumerate()
    {
        update_target(p, sqrt_dt, t, v, Vec2::new(fx[i], fy[i]), rng);
    }
}

fn update_target<R: Rng + ?Sized>(
    p: &ModelParams,
    sqrt_dt: f64,
    t: &mut Vec2,
    v: &mut Vec2,
    f: Vec2,
    rng: &mut R,
) {
    let nx: f64 = rng.sample(StandardNormal);
    let ny: f64 = rng.sample(StandardNormal);
    update_with_noise(p, sqrt_dt, t, v, f, Vec2::new(nx, ny));
}

/// [`update_target`] with its two normals drawn already.
#[inline(always)]
fn update_with_noise(
    p: &ModelParams,
    sqrt_dt: f64,
    t: &mut Vec2,
    v: &mut Vec2,
    f: Vec2,
    noise: Vec2,
) {
    let v_old = *v;
    let mut v_new = v_old + (f * p.c - v_old * p.zeta) * p.dt + noise * (p.sigma * sqrt_dt);
    v_new = bound_speed(p.speed_clamp, v_new, p.v_max_t);
    let v_pos = match p.integrator {
        Integrator::Explicit => v_old,
        Integrator::SemiImplicit => v_new,
    };
    *t += v_pos * p.dt;
    *v = v_new;
    if p.boundary == Boundary::Clamp {
        *t = clamp_box(*t, p.l);
    }
}

/// The herders' update: `H += bound(u)·Δt`, then the box.
#[inline(always)]
fn move_herders(p: &ModelParams, state: &mut State, controls: &[Vec2]) {
    for (h, u) in state.herders.iter_mut().zip(controls) {
        *h += bound_speed(p.speed_clamp, *u, p.v_max_h) * p.dt;
        if p.boundary == Boundary::Clamp {
            *h = clamp_box(*h, p.l);
        }
    }
}

/// `i^HT` on one target: exact sum in herder index order, or the cell list (`grid` built for `rc`).
#[inline(always)]
fn force_on(
    t: Vec2,
    herders: &[Vec2],
    grid: &CellGrid,
    cutoff: Option<f64>,
    beta: f64,
    lambda: f64,
) -> Vec2 {
    match cutoff {
        None => herders.iter().fold(Vec2::zeros(), |acc, &h| {
            acc + pair_repulsion(t, h, beta, lambda)
        }),
        Some(rc) => grid.interaction(t, rc, beta, lambda),
    }
}

/// The checks of [`Simulator::step`]: sizes, finite commands, and the state's values.
fn check_step_inputs(state: &State, controls: &[Vec2]) -> Result<(), SimError> {
    let n = state.herders.len();
    let m = state.targets.len();
    if controls.len() != n {
        return Err(SimError::SizeMismatch {
            field: "controls",
            expected: n,
            got: controls.len(),
        });
    }
    if state.velocities.len() != m {
        return Err(SimError::SizeMismatch {
            field: "velocities",
            expected: m,
            got: state.velocities.len(),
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
    state.check_values()
}

/// Bounds `v` to `v_max` per component or by norm.
#[inline]
pub fn bound_speed(mode: SpeedClamp, v: Vec2, v_max: f64) -> Vec2 {
    match mode {
        SpeedClamp::PerComponent => Vec2::new(v.x.clamp(-v_max, v_max), v.y.clamp(-v_max, v_max)),
        SpeedClamp::Norm => {
            let n = v.norm();
            if n > v_max {
                if n.is_finite() {
                    v * (v_max / n)
                } else {
                    norm_bound_huge(v, v_max)
                }
            } else {
                v
            }
        }
    }
}

/// Norm bound for a vector whose norm overflows (a component above ~1.3e154, or infinite):
/// `v·(v_max/|v|)` would give `0` or NaN there; rescale first (the direction of the infinite
/// components when there are any).
#[cold]
fn norm_bound_huge(v: Vec2, v_max: f64) -> Vec2 {
    let w = if v.x.is_infinite() || v.y.is_infinite() {
        let unit = |c: f64| if c.is_infinite() { c.signum() } else { 0.0 };
        Vec2::new(unit(v.x), unit(v.y))
    } else {
        v / v.x.abs().max(v.y.abs())
    };
    let n = w.norm();
    if n > 0.0 { w * (v_max / n) } else { w }
}

#[inline]
fn clamp_box(p: Vec2, l: f64) -> Vec2 {
    Vec2::new(p.x.clamp(-l, l), p.y.clamp(-l, l))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norm_bound_of_overflowing_vectors() {
        let b = |x: f64, y: f64| bound_speed(SpeedClamp::Norm, Vec2::new(x, y), 5.0);
        assert!((b(1e200, 0.0) - Vec2::new(5.0, 0.0)).norm() < 1e-12);
        assert!((b(f64::MAX, -f64::MAX).norm() - 5.0).abs() < 1e-12);
        assert!((b(f64::INFINITY, 1.0) - Vec2::new(5.0, 0.0)).norm() < 1e-12);
        assert!((b(3.0, 4.0) - Vec2::new(3.0, 4.0)).norm() == 0.0);
    }
}
