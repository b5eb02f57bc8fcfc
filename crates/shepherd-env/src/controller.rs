//! The two layers' interfaces: a driving (low-level) controller and a target selector
//! (high-level). Backend-agnostic: implemented by learned networks and by heuristics.

use shepherd_sim::{ModelParams, State, Vec2};

/// Low-level layer: the velocity command that makes a herder drive one target (goal at origin).
pub trait DrivingController: Send {
    /// Command for a herder at `herder` chasing a target at `target` moving with `velocity`.
    /// The simulator bounds the result by `V_max,H`.
    fn command(&mut self, herder: Vec2, target: Vec2, velocity: Vec2) -> Vec2;

    /// Command when the herder has nothing to chase: by default [`hold_at_goal_edge`].
    fn idle(&mut self, herder: Vec2, params: &ModelParams) -> Vec2 {
        hold_at_goal_edge(herder, params)
    }

    /// The plain driving network this controller is, if it is one (its commands are exactly
    /// that [`MlpDriver`](crate::MlpDriver)'s): [`validate`](crate::validate) then runs the
    /// episodes in lockstep with batched forwards. The default, `None`, is always correct.
    fn as_mlp_driver(&self) -> Option<&crate::MlpDriver> {
        None
    }
}

impl<D: DrivingController + ?Sized> DrivingController for Box<D> {
    fn command(&mut self, herder: Vec2, target: Vec2, velocity: Vec2) -> Vec2 {
        (**self).command(herder, target, velocity)
    }
    fn idle(&mut self, herder: Vec2, params: &ModelParams) -> Vec2 {
        (**self).idle(herder, params)
    }
    fn as_mlp_driver(&self) -> Option<&crate::MlpDriver> {
        (**self).as_mlp_driver()
    }
}

/// Heads radially to the goal region's edge (`|H| = ρ_G`) at up to `V_max,H` and stops there;
/// a herder already inside moves out to the edge.
///
/// ```
/// use shepherd_env::hold_at_goal_edge;
/// use shepherd_env::shepherd_sim::{ModelParams, Vec2};
/// let p = ModelParams::default(); // ρ_G = 5, V_max,H = 5, Δt = 0.05
/// assert_eq!(hold_at_goal_edge(Vec2::new(0.0, 20.0), &p), Vec2::new(0.0, -5.0));
/// assert_eq!(hold_at_goal_edge(Vec2::new(0.0, 5.0), &p), Vec2::zeros());
/// ```
pub fn hold_at_goal_edge(herder: Vec2, params: &ModelParams) -> Vec2 {
    let r = herder.norm();
    if r == 0.0 {
        return Vec2::new(params.v_max_h, 0.0);
    }
    let aim = herder * (params.rho_g / r);
    let u = (aim - herder) / params.dt;
    let s = u.norm();
    if s > params.v_max_h {
        u * (params.v_max_h / s)
    } else {
        u
    }
}

/// What one herder knows when it picks a target.
#[derive(Debug, Clone, Copy)]
pub struct HerderView<'a> {
    /// This herder's index `j`.
    pub herder: usize,
    /// The full state (heuristics such as P2P use global information; learned selectors use `obs`).
    pub state: &'a State,
    /// Model parameters (goal radius and so on).
    pub params: &'a ModelParams,
    /// The herder's observation, `2(n̂ + m̂)` values (see [`crate::SelectionObserver`]).
    pub obs: &'a [f32],
    /// Global indices of the `m̂` sensed targets, in observation order (ascending index).
    pub visible_targets: &'a [usize],
    /// Global indices of the `n̂ − 1` sensed other herders, in observation order.
    pub visible_herders: &'a [usize],
}

/// High-level layer: which target a herder pursues.
pub trait TargetSelector: Send {
    /// The global index of the target to pursue, or `None` for nothing (the herder idles).
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize>;

    /// Every herder's choice at once: `out[j] = select(&views[j])`, where all views are of the
    /// same state. The default queries [`select`](Self::select) once per view, in order;
    /// selectors whose per-herder work can be shared (P2P's sectors) override it, with the same
    /// result.
    fn select_all(&mut self, views: &[HerderView<'_>], out: &mut [Option<usize>]) {
        for (v, o) in views.iter().zip(out.iter_mut()) {
            *o = self.select(v);
        }
    }

    /// Whether [`select`](Self::select) reads the view's local sensing (`obs`,
    /// `visible_targets`, `visible_herders`). The default, `true`, is always correct. Selectors
    /// that use global information only (the heuristics of `shepherd-policy`: farthest,
    /// closest, random, Voronoi, P2P) return `false`, and
    /// [`ShepherdingEnv::run_episode`](crate::ShepherdingEnv::run_episode) then skips computing
    /// the observations (their views carry empty slices): the same choices, without the
    /// `m̂`-nearest search per herder per step, which is most of a large herd's step after the
    /// repulsion sum.
    fn uses_sensing(&self) -> bool {
        true
    }

    /// The plain selection network this selector is, if it is one (its choices are exactly that
    /// [`MlpSelector`](crate::MlpSelector)'s, nothing added): [`validate`](crate::validate)
    /// then runs the episodes in lockstep with batched forwards. The default, `None`, is always
    /// correct; wrappers that change the choices (sticky, hysteresis) keep it.
    fn as_mlp_selector(&self) -> Option<&crate::MlpSelector> {
        None
    }
}

impl<S: TargetSelector + ?Sized> TargetSelector for Box<S> {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        (**self).select(view)
    }
    fn select_all(&mut self, views: &[HerderView<'_>], out: &mut [Option<usize>]) {
        (**self).select_all(views, out)
    }
    fn uses_sensing(&self) -> bool {
        (**self).uses_sensing()
    }
    fn as_mlp_selector(&self) -> Option<&crate::MlpSelector> {
        (**self).as_mlp_selector()
    }
}

/// A selector that always picks the first sensed target (for one-target scenarios).
#[derive(Debug, Clone, Copy, Default)]
pub struct FirstVisible;

impl TargetSelector for FirstVisible {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        view.visible_targets.first().copied()
    }
}

/// Wraps a selector so that each herder keeps its target while that target is still sensed
/// and outside the goal region (`|T| > ρ_G`), and asks the inner selector only when it is not
/// (or the herder has none yet). Not in the paper (which re-selects every `n_w` steps): a
/// commitment rule against switching targets from one step to the next.
///
/// ```
/// use shepherd_env::{FirstVisible, HerderView, Sticky, TargetSelector};
/// use shepherd_env::shepherd_sim::{ModelParams, State, Vec2};
/// let s = State::at_rest(vec![Vec2::new(0.0, 9.0)], vec![Vec2::new(8.0, 0.0), Vec2::new(9.0, 0.0)]).unwrap();
/// let p = ModelParams::default();
/// let view = |vis: &'static [usize]| HerderView {
///     herder: 0, state: &s, params: &p, obs: &[], visible_targets: vis, visible_herders: &[],
/// };
/// let mut sel = Sticky::new(FirstVisible);
/// assert_eq!(sel.select(&view(&[1, 0])), Some(1)); // asks FirstVisible
/// assert_eq!(sel.select(&view(&[0, 1])), Some(1)); // keeps 1: still sensed, outside the goal
/// assert_eq!(sel.select(&view(&[0])), Some(0)); // 1 no longer sensed: asks again
/// ```
#[derive(Debug, Clone)]
pub struct Sticky<S> {
    inner: S,
    current: Vec<Option<usize>>,
}

impl<S> Sticky<S> {
    /// Wraps `inner`; no herder has a target yet.
    pub fn new(inner: S) -> Self {
        Sticky {
            inner,
            current: Vec::new(),
        }
    }
}

impl<S: TargetSelector> TargetSelector for Sticky<S> {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let j = view.herder;
        if self.current.len() <= j {
            self.current.resize(j + 1, None);
        }
        let keep = self.current[j].filter(|&t| {
            view.visible_targets.contains(&t)
                && view
                    .state
                    .targets
                    .get(t)
                    .is_some_and(|p| p.norm() > view.params.rho_g)
        });
        let choice = keep.or_else(|| self.inner.select(view));
        self.current[j] = choice;
        choice
    }
}
