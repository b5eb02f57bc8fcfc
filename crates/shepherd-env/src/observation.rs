//! The target-selection observation (local sensing of `m̂` targets and `n̂ − 1` herders).

use serde::{Deserialize, Serialize};
use shepherd_sim::sensing::{NearestScratch, PointGrid, nearest_k};
use shepherd_sim::{State, Vec2};

/// In which order the sensed targets are listed in the observation (and so which action
/// index means which target).
///
/// ```
/// use shepherd_env::{SelectionObserver, TargetOrder};
/// use shepherd_env::shepherd_sim::{State, Vec2};
/// let v = Vec2::new;
/// let s = State::at_rest(vec![v(0.0, 0.0)], vec![v(1.0, 0.0), v(9.0, 0.0), v(4.0, 0.0)]).unwrap();
/// let (mut obs, mut tg, mut hd) = (Vec::new(), Vec::new(), Vec::new());
/// SelectionObserver::new(3, 1).observe(&s, 0, &mut obs, &mut tg, &mut hd);
/// assert_eq!(tg, vec![0, 1, 2]); // the paper's: ascending index
/// let mut o = SelectionObserver::new(3, 1).with_order(TargetOrder::FarthestFromGoalFirst);
/// o.observe(&s, 0, &mut obs, &mut tg, &mut hd);
/// assert_eq!(tg, vec![1, 2, 0]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum TargetOrder {
    /// Ascending global target index (the default; what the shipped networks were trained on).
    #[default]
    Index,
    /// Descending distance from the goal (ties: ascending index). Not in the paper.
    FarthestFromGoalFirst,
}

impl TargetOrder {
    /// Parses `index` or `farthest-first`.
    pub fn parse(s: &str) -> Result<Self, crate::EnvError> {
        match s {
            "index" => Ok(TargetOrder::Index),
            "farthest-first" => Ok(TargetOrder::FarthestFromGoalFirst),
            _ => Err(crate::error::config(
                "target_order",
                format!("unknown target order '{s}' (expected index or farthest-first)"),
            )),
        }
    }

    /// The name [`parse`](Self::parse) accepts.
    pub fn name(self) -> &'static str {
        match self {
            TargetOrder::Index => "index",
            TargetOrder::FarthestFromGoalFirst => "farthest-first",
        }
    }
}

/// Which `m̂` targets a herder senses for target selection.
///
/// ```
/// use shepherd_env::{SelectionObserver, Sensing};
/// use shepherd_env::shepherd_sim::{State, Vec2};
/// let v = Vec2::new;
/// // Herder at (6, 0); targets 0 and 1 are inside the goal (ρ_G = 5), 2 and 3 outside.
/// let s = State::at_rest(
///     vec![v(6.0, 0.0), v(-9.0, 0.0)],
///     vec![v(4.0, 0.0), v(3.0, 0.0), v(20.0, 0.0), v(0.0, 30.0)],
/// )
/// .unwrap();
/// let (mut obs, mut tg, mut hd) = (vec![vec![]; 2], vec![vec![]; 2], vec![vec![]; 2]);
/// let mut paper = SelectionObserver::new(2, 2);
/// paper.observe_all(&s, &mut obs, &mut tg, &mut hd);
/// assert_eq!(tg[0], vec![0, 1]); // the two nearest, both in the goal
/// let mut out = SelectionObserver::new(2, 2).with_sensing(Sensing::NearestOutsideGoal, 5.0);
/// out.observe_all(&s, &mut obs, &mut tg, &mut hd);
/// assert_eq!(tg[0], vec![2, 3]); // the two nearest outside the goal
/// let mut three = SelectionObserver::new(3, 2).with_sensing(Sensing::NearestOutsideGoal, 5.0);
/// three.observe_all(&s, &mut obs, &mut tg, &mut hd);
/// assert_eq!(tg[0], vec![0, 2, 3]); // topped up with the nearest inside
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Sensing {
    /// The `m̂` nearest targets, wherever they are (the paper's sensing; the default).
    #[default]
    Nearest,
    /// The `m̂` nearest targets **outside the goal region** (`|T| > ρ_G`), topped up with the
    /// nearest ones inside when fewer than `m̂` are outside. Not in the paper: a herder whose
    /// nearest targets are already contained keeps sensing the ones still to be brought in.
    /// The observation's layout and length are unchanged, so the same networks take it.
    NearestOutsideGoal,
    /// Like [`NearestOutsideGoal`](Self::NearestOutsideGoal), but among the
    /// [`OWN_CANDIDATES`] nearest targets outside the goal those at least as near to this herder
    /// as to its nearest other herder come first (a local Voronoi cell); topped up with the
    /// other candidates, then with targets inside the goal. Not in the paper.
    NearestOwnOutsideGoal,
    /// Like [`NearestOwnOutsideGoal`](Self::NearestOwnOutsideGoal), but of this herder's own
    /// candidates the ones **farthest from the goal** are sensed (then the others' nearest
    /// first, then targets inside): a herder sees the outer edge of its own part of the flock,
    /// the targets an outside-in gathering brings in first. Not in the paper.
    OwnFarthestOutsideGoal,
}

/// How many of the nearest targets outside the goal [`Sensing::NearestOwnOutsideGoal`] sorts
/// into the herder's own and the others'.
pub const OWN_CANDIDATES: usize = 16;

impl Sensing {
    /// Parses `nearest` or `outside-goal`.
    pub fn parse(s: &str) -> Result<Self, crate::EnvError> {
        match s {
            "nearest" => Ok(Sensing::Nearest),
            "outside-goal" => Ok(Sensing::NearestOutsideGoal),
            "own-outside-goal" => Ok(Sensing::NearestOwnOutsideGoal),
            "own-farthest-outside-goal" => Ok(Sensing::OwnFarthestOutsideGoal),
            _ => Err(crate::error::config(
                "sensing",
                format!(
                    "unknown sensing '{s}' (expected nearest, outside-goal, own-outside-goal \
                     or own-farthest-outside-goal)"
                ),
            )),
        }
    }

    /// The name [`parse`](Self::parse) accepts.
    pub fn name(self) -> &'static str {
        match self {
            Sensing::Nearest => "nearest",
            Sensing::NearestOutsideGoal => "outside-goal",
            Sensing::NearestOwnOutsideGoal => "own-outside-goal",
            Sensing::OwnFarthestOutsideGoal => "own-farthest-outside-goal",
        }
    }
}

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
    sensing: Sensing,
    order: TargetOrder,
    rho_g: f64,
    scratch: NearestScratch,
    grid: PointGrid,
    /// `NearestOutsideGoal`: the targets outside / inside the goal (global ids, positions) and
    /// a grid over those inside.
    split: [(Vec<usize>, Vec<Vec2>); 2],
    grid_inside: PointGrid,
    local: Vec<usize>,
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
            sensing: Sensing::Nearest,
            order: TargetOrder::Index,
            rho_g: 0.0,
            scratch: NearestScratch::default(),
            grid: PointGrid::default(),
            split: Default::default(),
            grid_inside: PointGrid::default(),
            local: Vec::new(),
        }
    }

    /// Senses targets by `sensing`; `rho_g` is the goal radius that
    /// [`Sensing::NearestOutsideGoal`] uses (ignored by [`Sensing::Nearest`]).
    pub fn with_sensing(mut self, sensing: Sensing, rho_g: f64) -> Self {
        self.sensing = sensing;
        self.rho_g = rho_g;
        self
    }

    /// Lists the sensed targets in `order`.
    pub fn with_order(mut self, order: TargetOrder) -> Self {
        self.order = order;
        self
    }

    /// The sensing rule.
    pub fn sensing(&self) -> Sensing {
        self.sensing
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
        if self.sensing != Sensing::Nearest {
            self.split_targets(state, false);
            let other = self.other_herder(state, j);
            self.sense_split(state.herders[j], other, targets, false);
        } else {
            nearest_k(
                state.herders[j],
                &state.targets,
                self.m_hat,
                None,
                &mut self.scratch,
                targets,
            );
        }
        self.finish(state, j, obs, targets, herders);
    }

    /// `NearestOutsideGoal`: splits the targets by the goal test (and grids each part).
    fn split_targets(&mut self, state: &State, use_grid: bool) {
        for (ids, pos) in self.split.iter_mut() {
            ids.clear();
            pos.clear();
        }
        for (i, t) in state.targets.iter().enumerate() {
            let part = &mut self.split[usize::from(t.norm() <= self.rho_g)];
            part.0.push(i);
            part.1.push(*t);
        }
        if use_grid {
            self.grid.build(&self.split[0].1);
            self.grid_inside.build(&self.split[1].1);
        }
    }

    /// `NearestOwnOutsideGoal`: the nearest other herder's position (ties: lowest index).
    fn other_herder(&mut self, state: &State, j: usize) -> Option<Vec2> {
        if !matches!(
            self.sensing,
            Sensing::NearestOwnOutsideGoal | Sensing::OwnFarthestOutsideGoal
        ) {
            return None;
        }
        nearest_k(
            state.herders[j],
            &state.herders,
            1,
            Some(j),
            &mut self.scratch,
            &mut self.local,
        );
        self.local.first().map(|&k| state.herders[k])
    }

    /// `NearestOutsideGoal`: the `m̂` nearest outside the goal, topped up from inside;
    /// `NearestOwnOutsideGoal` (`other` = the nearest other herder): the own ones among the
    /// [`OWN_CANDIDATES`] nearest outside first.
    fn sense_split(
        &mut self,
        h: Vec2,
        other: Option<Vec2>,
        targets: &mut Vec<usize>,
        use_grid: bool,
    ) {
        targets.clear();
        let mut want = self.m_hat;
        for part in 0..2 {
            if want == 0 {
                break;
            }
            let (ids, pos) = &self.split[part];
            let grid = if part == 0 {
                &mut self.grid
            } else {
                &mut self.grid_inside
            };
            let k = match other {
                Some(_) if part == 0 => want.max(OWN_CANDIDATES),
                _ => want,
            };
            if use_grid {
                grid.nearest_k(pos, h, k, None, &mut self.local);
            } else {
                nearest_k(h, pos, k, None, &mut self.scratch, &mut self.local);
            }
            if let (Some(o), 0) = (other, part) {
                // Stable: own candidates first, each group nearest first (or the own ones
                // farthest from the goal first).
                let farthest = self.sensing == Sensing::OwnFarthestOutsideGoal;
                self.local.sort_by(|&a, &b| {
                    let not_own = |l: usize| (pos[l] - h).norm() > (pos[l] - o).norm();
                    not_own(a).cmp(&not_own(b)).then_with(|| {
                        if farthest && !not_own(a) {
                            pos[b].norm().total_cmp(&pos[a].norm())
                        } else {
                            std::cmp::Ordering::Equal
                        }
                    })
                });
                self.local.truncate(want);
            }
            targets.extend(self.local.iter().map(|&l| ids[l]));
            want -= self.local.len();
        }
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
        let split = self.sensing != Sensing::Nearest;
        if split {
            self.split_targets(state, use_grid);
        } else if use_grid {
            self.grid.build(&state.targets);
        }
        let n = state
            .herders
            .len()
            .min(obs.len())
            .min(targets.len())
            .min(herders.len());
        for j in 0..n {
            if split {
                let other = self.other_herder(state, j);
                self.sense_split(state.herders[j], other, &mut targets[j], use_grid);
                self.finish(state, j, &mut obs[j], &mut targets[j], &mut herders[j]);
            } else if use_grid {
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
        match self.order {
            TargetOrder::Index => targets.sort_unstable(),
            TargetOrder::FarthestFromGoalFirst => targets.sort_unstable_by(|&a, &b| {
                let (ra, rb) = (state.targets[a].norm(), state.targets[b].norm());
                rb.total_cmp(&ra).then(a.cmp(&b))
            }),
        }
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
