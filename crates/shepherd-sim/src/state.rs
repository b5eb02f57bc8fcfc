//! The explicit state of a simulation: herder positions `H`, target positions `T`, velocities `V`.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Vec2;
use crate::error::SimError;
use crate::init::InitialCondition;

/// The largest magnitude of a state coordinate (position or velocity component) that
/// [`State::check`] and [`Simulator::step`](crate::Simulator::step) accept: `1e30`.
///
/// Far beyond any scene of the paper (its box is `[−100, 100]²`), and far enough inside the
/// floating-point ranges that nothing derived from an accepted state overflows: a difference of
/// two positions (`≤ 2e30`) and its square (`≤ 8e60`) are finite in `f64`, and a position or a
/// difference converted to an `f32` observation (`f32::MAX ≈ 3.4e38`) is finite too. A finite
/// state beyond it (say a herder at `−1e308` and a target at `+1e308`, whose difference is
/// `inf`) is refused with [`SimError::OutOfRange`] naming the field and the agent, instead of
/// stepping to NaN.
///
/// ```
/// use shepherd_sim::{MAX_COORDINATE, SimError, State, Vec2};
/// let far = |x: f64| State::at_rest(vec![Vec2::new(-x, 0.0)], vec![Vec2::new(x, 0.0)]);
/// assert!(far(MAX_COORDINATE).is_ok());
/// let e = far(1e308).unwrap_err();
/// assert!(matches!(e, SimError::OutOfRange { field: "herders", index: 0, .. }), "{e}");
/// ```
pub const MAX_COORDINATE: f64 = 1e30;

/// `true` when every coordinate is within `±MAX_COORDINATE` (`false` for NaN); branch-free, so
/// the per-step check costs little next to the step.
#[inline]
fn within(v: &[Vec2]) -> bool {
    v.iter().fold(true, |ok, p| {
        ok & (p.x.abs() <= MAX_COORDINATE) & (p.y.abs() <= MAX_COORDINATE)
    })
}

/// Positions of the `n` herders and positions and velocities of the `m` targets (f64).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct State {
    /// Herder positions `H_j`.
    pub herders: Vec<Vec2>,
    /// Target positions `T_i`.
    pub targets: Vec<Vec2>,
    /// Target velocities `V_i`.
    pub velocities: Vec<Vec2>,
}

impl State {
    /// A state from positions, with zero target velocities (eq. `initial_conditions`).
    pub fn at_rest(herders: Vec<Vec2>, targets: Vec<Vec2>) -> Result<Self, SimError> {
        let m = targets.len();
        let s = State {
            herders,
            targets,
            velocities: vec![Vec2::zeros(); m],
        };
        s.check()?;
        Ok(s)
    }

    /// Draws `n` herders then `m` targets (in that order) from their laws; velocities zero.
    pub fn sample<R: Rng + ?Sized>(
        n: usize,
        m: usize,
        herder_ic: &InitialCondition,
        target_ic: &InitialCondition,
        rng: &mut R,
    ) -> Result<Self, SimError> {
        herder_ic.validate()?;
        target_ic.validate()?;
        let herders = (0..n).map(|_| herder_ic.sample(rng)).collect();
        let targets = (0..m).map(|_| target_ic.sample(rng)).collect();
        State::at_rest(herders, targets)
    }

    /// Number of herders `n`.
    pub fn num_herders(&self) -> usize {
        self.herders.len()
    }

    /// Number of targets `m`.
    pub fn num_targets(&self) -> usize {
        self.targets.len()
    }

    /// Every coordinate's bits, herders, then targets, then velocities (x before y): for
    /// comparing states bit for bit, which `==` cannot do when a value is NaN and does not do
    /// for the sign of a zero.
    ///
    /// ```
    /// use shepherd_sim::{State, Vec2};
    /// let a = State::at_rest(vec![Vec2::new(0.0, 1.0)], vec![Vec2::new(-0.0, 2.0)]).unwrap();
    /// let b = State::at_rest(vec![Vec2::new(0.0, 1.0)], vec![Vec2::new(0.0, 2.0)]).unwrap();
    /// assert_eq!(a, b); // -0.0 == 0.0
    /// assert_ne!(a.bit_pattern(), b.bit_pattern());
    /// assert_eq!(a.bit_pattern().len(), 2 * (1 + 1 + 1));
    /// ```
    pub fn bit_pattern(&self) -> Vec<u64> {
        self.herders
            .iter()
            .chain(&self.targets)
            .chain(&self.velocities)
            .flat_map(|v| [v.x.to_bits(), v.y.to_bits()])
            .collect()
    }

    /// Checks that `velocities` matches `targets` and every coordinate is finite
    /// ([`SimError::NonFiniteValue`]) and within `±`[`MAX_COORDINATE`]
    /// ([`SimError::OutOfRange`]); the first offending agent is named, herders before targets
    /// before velocities.
    pub fn check(&self) -> Result<(), SimError> {
        if self.velocities.len() != self.targets.len() {
            return Err(SimError::SizeMismatch {
                field: "velocities",
                expected: self.targets.len(),
                got: self.velocities.len(),
            });
        }
        self.check_values()
    }

    /// The value part of [`State::check`] (sizes not checked): a branch-free scan, and the
    /// search for the culprit only when it fails (kept out of line, off the step's hot path).
    #[inline]
    pub(crate) fn check_values(&self) -> Result<(), SimError> {
        if within(&self.herders) & within(&self.targets) & within(&self.velocities) {
            Ok(())
        } else {
            Err(self.value_error())
        }
    }

    #[cold]
    #[inline(never)]
    fn value_error(&self) -> SimError {
        for (field, v) in [
            ("herders", &self.herders),
            ("targets", &self.targets),
            ("velocities", &self.velocities),
        ] {
            for (index, p) in v.iter().enumerate() {
                for value in [p.x, p.y] {
                    if !value.is_finite() {
                        return SimError::NonFiniteValue { field, index };
                    }
                    if value.abs() > MAX_COORDINATE {
                        return SimError::OutOfRange {
                            field,
                            index,
                            value,
                        };
                    }
                }
            }
        }
        SimError::Inconsistent("state value check failed without a culprit".into())
    }

    /// `true` when every target is within `rho_g` of the goal (`|T_i| ≤ ρ_G`).
    pub fn all_targets_in_goal(&self, rho_g: f64) -> bool {
        self.targets.iter().all(|t| t.norm() <= rho_g)
    }
}
