//! Learned controllers with plain-Rust inference (no libtorch): Q-networks in PyTorch layout,
//! acting greedily. They load our checkpoints and the paper authors' networks alike.

use plain_mlp::{PlainMlp, Scratch};
use shepherd_sim::Vec2;

use crate::actions::{NUM_DRIVING_ACTIONS, driving_command};
use crate::controller::{DrivingController, HerderView, TargetSelector};
use crate::error::EnvError;

/// The driving network as a controller: input `[T_x, T_y, V_x, V_y, H_x, H_y]` (raw units, goal at
/// the origin), 25 Q-values, greedy action mapped by [`driving_command`].
#[derive(Debug, Clone)]
pub struct MlpDriver {
    mlp: PlainMlp,
    v_max_h: f64,
    scratch: Scratch,
}

impl MlpDriver {
    /// Wraps a 6-input, 25-output network; `v_max_h` scales the action bins.
    pub fn new(mlp: PlainMlp, v_max_h: f64) -> Result<Self, EnvError> {
        if mlp.input_dim() != 6 || mlp.output_dim() != NUM_DRIVING_ACTIONS {
            return Err(EnvError::Network(format!(
                "a driving network maps 6 inputs to {NUM_DRIVING_ACTIONS} Q-values; this one has shape {:?}",
                mlp.shape()
            )));
        }
        if !(v_max_h.is_finite() && v_max_h > 0.0) {
            return Err(crate::error::config(
                "v_max_h",
                format!("must be > 0, got {v_max_h}"),
            ));
        }
        Ok(MlpDriver {
            mlp,
            v_max_h,
            scratch: Scratch::default(),
        })
    }

    /// The greedy action for a driving observation.
    pub fn action(&mut self, obs: &[f32; 6]) -> usize {
        self.mlp.argmax_with(obs, &mut self.scratch).unwrap_or(12)
    }

    /// The network.
    pub fn network(&self) -> &PlainMlp {
        &self.mlp
    }

    /// The velocity command of greedy action `action` (what [`command`](DrivingController::command)
    /// returns once the network has chosen it).
    pub fn command_of(&self, action: usize) -> Vec2 {
        driving_command(action, self.v_max_h).unwrap_or_else(|_| Vec2::zeros())
    }
}

/// The driving observation `[T_x, T_y, V_x, V_y, H_x, H_y]` as f32.
#[inline]
pub fn driving_observation(herder: Vec2, target: Vec2, velocity: Vec2) -> [f32; 6] {
    [
        target.x as f32,
        target.y as f32,
        velocity.x as f32,
        velocity.y as f32,
        herder.x as f32,
        herder.y as f32,
    ]
}

impl DrivingController for MlpDriver {
    fn command(&mut self, herder: Vec2, target: Vec2, velocity: Vec2) -> Vec2 {
        let a = self.action(&driving_observation(herder, target, velocity));
        self.command_of(a)
    }
    fn as_mlp_driver(&self) -> Option<&MlpDriver> {
        Some(self)
    }
}

impl PartialEq for MlpDriver {
    /// The same network and action scale (the scratch buffers do not count).
    fn eq(&self, other: &Self) -> bool {
        self.mlp == other.mlp && self.v_max_h == other.v_max_h
    }
}

impl PartialEq for MlpSelector {
    /// The same network (the scratch buffers do not count).
    fn eq(&self, other: &Self) -> bool {
        self.mlp == other.mlp
    }
}

/// The selection network as a selector: input the herder's observation (`2(n̂ + m̂)` values),
/// `m̂` Q-values, greedy index into the sensed targets.
#[derive(Debug, Clone)]
pub struct MlpSelector {
    mlp: PlainMlp,
    scratch: Scratch,
}

impl MlpSelector {
    /// Wraps a network with `2(n̂ + m̂)` inputs and `m̂` outputs.
    pub fn new(mlp: PlainMlp, n_hat: usize, m_hat: usize) -> Result<Self, EnvError> {
        if mlp.input_dim() != 2 * (n_hat + m_hat) || mlp.output_dim() != m_hat {
            return Err(EnvError::Network(format!(
                "a selection network for n̂ = {n_hat}, m̂ = {m_hat} maps {} inputs to {m_hat} Q-values; this one has shape {:?}",
                2 * (n_hat + m_hat),
                mlp.shape()
            )));
        }
        Ok(MlpSelector {
            mlp,
            scratch: Scratch::default(),
        })
    }

    /// The network.
    pub fn network(&self) -> &PlainMlp {
        &self.mlp
    }

    /// `(n̂, m̂)` this network was built for.
    pub fn sizes(&self) -> (usize, usize) {
        let m_hat = self.mlp.output_dim();
        (self.mlp.input_dim() / 2 - m_hat, m_hat)
    }
}

impl TargetSelector for MlpSelector {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let slot = self.mlp.argmax_with(view.obs, &mut self.scratch).ok()?;
        view.visible_targets.get(slot).copied()
    }
    fn as_mlp_selector(&self) -> Option<&MlpSelector> {
        Some(self)
    }
}

/// The selection network with a switching margin (not in the paper, an option against
/// dithering): herder `j` keeps the target it chose last while that target is still sensed and
/// outside the goal region and its Q-value is within `margin · (max Q − min Q)` of the best
/// sensed target's; otherwise it takes the network's greedy choice. `margin = 0` is the plain
/// greedy network (up to ties); `margin = 1` keeps a target as long as [`crate::Sticky`] does.
///
/// ```
/// use shepherd_env::{HysteresisSelector, HerderView, TargetSelector};
/// use shepherd_env::plain_mlp::{Activation, Linear, PlainMlp};
/// use shepherd_env::shepherd_sim::{ModelParams, State, Vec2};
/// // A "network" whose Q-values are its inputs 2, 4 and 6 (the three sensed targets' x).
/// let mut w = vec![0.0; 3 * 8];
/// (w[2], w[8 + 4], w[16 + 6]) = (1.0, 1.0, 1.0);
/// let net = PlainMlp::new(vec![Linear::new(8, 3, w, vec![0.0; 3]).unwrap()], Activation::Relu).unwrap();
/// let t = vec![Vec2::new(10.0, 0.0), Vec2::new(9.0, 0.0), Vec2::new(8.0, 0.0)];
/// let s = State::at_rest(vec![Vec2::new(0.0, 9.0)], t).unwrap();
/// let p = ModelParams::default();
/// let mut sel = HysteresisSelector::new(net, 1, 3, 0.5).unwrap();
/// let view = |obs: &'static [f32]| HerderView {
///     herder: 0, state: &s, params: &p, obs, visible_targets: &[0, 1, 2], visible_herders: &[],
/// };
/// let q = |a: f32, b: f32, c: f32| -> &'static [f32] { Box::leak(Box::new([0.0, 9.0, a, 0.0, b, 0.0, c, 0.0])) };
/// assert_eq!(sel.select(&view(q(10.0, 9.0, 0.0))), Some(0)); // greedy
/// assert_eq!(sel.select(&view(q(9.0, 10.0, 0.0))), Some(0)); // 9 ≥ 10 − 0.5·(10 − 0): keeps 0
/// assert_eq!(sel.select(&view(q(3.0, 10.0, 0.0))), Some(1)); // 3 < 5: switches to the best
/// ```
#[derive(Debug, Clone)]
pub struct HysteresisSelector {
    mlp: PlainMlp,
    scratch: Scratch,
    margin: f32,
    current: Vec<Option<usize>>,
}

impl HysteresisSelector {
    /// Wraps a selection network (as [`MlpSelector::new`]) with a switching margin in `[0, 1]`.
    pub fn new(mlp: PlainMlp, n_hat: usize, m_hat: usize, margin: f64) -> Result<Self, EnvError> {
        if !(margin.is_finite() && (0.0..=1.0).contains(&margin)) {
            return Err(crate::error::config(
                "switch_margin",
                format!("must be in [0, 1], got {margin}"),
            ));
        }
        let MlpSelector { mlp, scratch } = MlpSelector::new(mlp, n_hat, m_hat)?;
        Ok(HysteresisSelector {
            mlp,
            scratch,
            margin: margin as f32,
            current: Vec::new(),
        })
    }
}

/// The switching-margin test of [`HysteresisSelector`]: whether `q[slot]` is within
/// `margin`·(max Q − min Q) of the best Q-value (false for a slot beyond `q`).
///
/// ```
/// use shepherd_env::learned::within_switch_margin;
/// let q = [9.0, 10.0, 0.0];
/// assert!(within_switch_margin(&q, 0, 0.5)); // 9 ≥ 10 − 0.5·10
/// assert!(!within_switch_margin(&q, 0, 0.05));
/// assert!(!within_switch_margin(&q, 3, 1.0));
/// ```
pub fn within_switch_margin(q: &[f32], slot: usize, margin: f32) -> bool {
    let (hi, lo) = q
        .iter()
        .fold((f32::NEG_INFINITY, f32::INFINITY), |(h, l), &v| {
            (h.max(v), l.min(v))
        });
    q.get(slot).is_some_and(|&v| v >= hi - margin * (hi - lo))
}

impl TargetSelector for HysteresisSelector {
    fn select(&mut self, view: &HerderView<'_>) -> Option<usize> {
        let j = view.herder;
        if self.current.len() <= j {
            self.current.resize(j + 1, None);
        }
        let q = self.mlp.forward_with(view.obs, &mut self.scratch).ok()?;
        let best = plain_mlp::argmax(q);
        let keep = self.current[j].and_then(|t| {
            let slot = view.visible_targets.iter().position(|&v| v == t)?;
            let outside = view
                .state
                .targets
                .get(t)
                .is_some_and(|p| p.norm() > view.params.rho_g);
            (outside && within_switch_margin(q, slot, self.margin)).then_some(t)
        });
        let choice = keep.or_else(|| view.visible_targets.get(best).copied());
        self.current[j] = choice;
        choice
    }
}
