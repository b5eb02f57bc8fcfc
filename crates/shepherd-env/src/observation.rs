//! The target-selection observation (local sensing of `m̂` targets and `n̂ − 1` herders).

use shepherd_sim::sensing::{NearestScratch, PointGrid, nearest_k};
use shepherd_sim::{State, Vec2};

/// Builds one herder's selection observation: the positions of its `m̂` nearest targets **listed
/// in ascending global target index** (not distance order), then its own position, then its
/// `n̂ − 1` nearest other herders in ascending index — `2(n̂ + m̂)` f32 values, raw units.
///
/// ```
/// use shepherd_env::SelectionObserver;
/// use shepherd_env::shepherd_sim::{State, Vec2};
///
/// let v = Vec2::new;
/// // Herder 0 at the origin; targets 2 (d = 1) and 0 (d = 2) are its nearest two.
/// let s = State::at_rest(
///     vec![v(0.0, 0.0), v(9.0, 0.0)],
///     vec![v(2.0, 0.0), v(7.0, 0.0), v(0.0, 1.0)],
/// )
/// .unwrap();
/// let mut o = SelectionObserver::new(2, 2);
/// let (mut obs, mut targets, mut herders) = (Vec::new(), Vec::new(), Vec::new());
/// o.observe(&s, 0, &mut obs, &mut targets, &mut herders);
/// assert_eq!(targets, vec![0, 2]); // ascending index, not distance order
/// assert_eq!(herders, vec![1]);
/// assert_eq!(obs, vec![2.0, 0.0, 0.0, 1.0, 0.0, 0.0, 9.0, 0.0]); // T_0, T_2, own, H_1
/// ```
#[derive(Debug, Clone)]
pub struct SelectionObserver {
    m_hat: usize,
    n_hat: usize,
    scratch: NearestScratch,
    grid: PointGrid,
}

/// From this many targets on, [`SelectionObserver::observe_all`] senses through a [`PointGrid`]
/// (same result, faster for the large-scale scenarios).
pub const GRID_MIN_TARGETS: usize = 256;

impl SelectionObserver {
    /// `m_hat` targets and `n_hat − 1` other herders are sensed.
    pub fn new(m_hat: usize, n_hat: usize) -> Self {
        SelectionObserver {
            m_hat,
            n_hat,
            scratch: NearestScratch::default(),
            grid: PointGrid::default(),
        }
    }

    /// Observation length `2(n̂ + m̂)`.
    pub fn len(&self) -> usize {
        2 * (self.n_hat + self.m_hat)
    }

    /// Always false (an observation has at least the herder's own position).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Fills `obs`, `targets` (global ids in observation order) and `herders` for herder `j`.
    /// Requires `m ≥ m̂` and `n ≥ n̂` (checked by the environment configs).
    pub fn observe(
        &mut self,
        state: &State,
        j: usize,
        obs: &mut Vec<f32>,
        targets: &mut Vec<usize>,
        herders: &mut Vec<usize>,
    ) {
        let h = state.herders[j];
        nearest_k(
            h,
            &state.targets,
            self.m_hat,
            None,
            &mut self.scratch,
            targets,
        );
        self.finish(state, j, obs, targets, herders);
    }

    /// [`observe`](Self::observe) for every herder `j` at once (`obs[j]`, `targets[j]`,
    /// `herders[j]`), with identical results; with [`GRID_MIN_TARGETS`] targets or more the
    /// targets are put in a grid once and every herder queries it.
    ///
    /// ```
    /// use shepherd_env::SelectionObserver;
    /// use shepherd_env::shepherd_sim::{State, Vec2};
    /// let t: Vec<Vec2> = (0..600).map(|i| Vec2::new((i % 30) as f64, (i / 30) as f64)).collect();
    /// let s = State::at_rest(vec![Vec2::new(3.3, 4.4), Vec2::new(20.0, 9.0)], t).unwrap();
    /// let mut o = SelectionObserver::new(5, 2);
    /// let (mut obs, mut tg, mut hd) = (vec![vec![]; 2], vec![vec![]; 2], vec![vec![]; 2]);
    /// o.observe_all(&s, &mut obs, &mut tg, &mut hd);
    /// let (mut o1, mut t1, mut h1) = (Vec::new(), Vec::new(), Vec::new());
    /// o.observe(&s, 1, &mut o1, &mut t1, &mut h1);
    /// assert_eq!((&obs[1], &tg[1], &hd[1]), (&o1, &t1, &h1));
    /// ```
    pub fn observe_all(
        &mut self,
        state: &State,
        obs: &mut [Vec<f32>],
        targets: &mut [Vec<usize>],
        herders: &mut [Vec<usize>],
    ) {
        let use_grid = state.targets.len() >= GRID_MIN_TARGETS;
        if use_grid {
            self.grid.build(&state.targets);
        }
        let n = state
            .herders
            .len()
            .min(obs.len())
            .min(targets.len())
            .min(herders.len());
        for j in 0..n {
            if use_grid {
                self.grid.nearest_k(
                    &state.targets,
                    state.herders[j],
                    self.m_hat,
                    None,
                    &mut targets[j],
                );
                self.finish(state, j, &mut obs[j], &mut targets[j], &mut herders[j]);
            } else {
                self.observe(state, j, &mut obs[j], &mut targets[j], &mut herders[j]);
            }
        }
    }

    /// Sorts the sensed targets, senses the herders and writes the observation.
    fn finish(
        &mut self,
        state: &State,
        j: usize,
        obs: &mut Vec<f32>,
        targets: &mut [usize],
        herders: &mut Vec<usize>,
    ) {
        let h = state.herders[j];
        targets.sort_unstable();
        nearest_k(
            h,
            &state.herders,
            self.n_hat - 1,
            Some(j),
            &mut self.scratch,
            herders,
        );
        herders.sort_unstable();
        obs.clear();
        let push = |obs: &mut Vec<f32>, p: Vec2| {
            obs.push(p.x as f32);
            obs.push(p.y as f32);
        };
        for &i in targets.iter() {
            push(obs, state.targets[i]);
        }
        push(obs, h);
        for &i in herders.iter() {
            push(obs, state.herders[i]);
        }
    }
}
