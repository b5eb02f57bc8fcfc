//! Initial-condition laws for agent positions (velocities always start at zero, eq. `initial_conditions`).

use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

use crate::Vec2;
use crate::error::{SimError, positive};

/// How a radius is drawn for a disc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum RadiusLaw {
    /// `r ~ U(0, R)`, angle uniform: denser near the centre. The validation default — the law the
    /// paper's reported settling times are consistent with.
    #[default]
    RadiusUniform,
    /// `r = R·√U`: uniform over the disc's area.
    AreaUniform,
}

/// A law for one agent's initial position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum InitialCondition {
    /// A disc of radius `radius` centred at the goal (origin). Draws: radius, then angle.
    Disc {
        /// Disc radius (`L/2 = 50` in the paper's validation).
        radius: f64,
        /// Radius law.
        law: RadiusLaw,
    },
    /// Uniform in one open quadrant of `[−half_width, half_width]²`: 0 = (+,+), 1 = (−,+),
    /// 2 = (−,−), 3 = (+,−). Used for quadrant-balanced training. Draws: x, then y.
    Quadrant {
        /// Quadrant index 0..4.
        quadrant: u8,
        /// Half-width of the square.
        half_width: f64,
    },
    /// Uniform in the square `[−half_width, half_width]²`. Draws: x, then y.
    Square {
        /// Half-width of the square.
        half_width: f64,
    },
    /// Uniform in the annulus `inner ≤ r ≤ outer` (area-uniform), e.g. the large-scale scenario's
    /// initial ring. Draws: radius, then angle.
    Annulus {
        /// Inner radius (may be 0).
        inner: f64,
        /// Outer radius.
        outer: f64,
    },
}

impl InitialCondition {
    /// The paper's validation law: radius-uniform disc of radius `L/2`.
    pub fn validation(l: f64) -> Self {
        InitialCondition::Disc {
            radius: l / 2.0,
            law: RadiusLaw::RadiusUniform,
        }
    }

    /// The largest `|x|` or `|y|` a draw can have: the disc's or annulus's outer radius, the
    /// square's half-width. A clamped domain must contain it.
    ///
    /// ```
    /// use shepherd_sim::InitialCondition;
    /// assert_eq!(InitialCondition::validation(100.0).max_coordinate(), 50.0);
    /// assert_eq!(InitialCondition::Square { half_width: 70.0 }.max_coordinate(), 70.0);
    /// ```
    pub fn max_coordinate(&self) -> f64 {
        match *self {
            InitialCondition::Disc { radius, .. } => radius,
            InitialCondition::Quadrant { half_width, .. }
            | InitialCondition::Square { half_width } => half_width,
            InitialCondition::Annulus { outer, .. } => outer,
        }
    }

    /// Checks the law's parameters.
    pub fn validate(&self) -> Result<(), SimError> {
        match *self {
            InitialCondition::Disc { radius, .. } => positive("disc.radius", radius),
            InitialCondition::Quadrant {
                quadrant,
                half_width,
            } => {
                if quadrant > 3 {
                    return Err(SimError::Inconsistent(format!(
                        "quadrant must be 0..=3, got {quadrant}"
                    )));
                }
                positive("quadrant.half_width", half_width)
            }
            InitialCondition::Square { half_width } => positive("square.half_width", half_width),
            InitialCondition::Annulus { inner, outer } => {
                positive("annulus.outer", outer)?;
                if !inner.is_finite() || inner < 0.0 || inner >= outer {
                    return Err(SimError::Inconsistent(format!(
                        "annulus needs 0 <= inner < outer, got inner = {inner}, outer = {outer}"
                    )));
                }
                Ok(())
            }
        }
    }

    /// Draws one position. Call [`InitialCondition::validate`] first for user-supplied laws.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec2 {
        match *self {
            InitialCondition::Disc { radius, law } => {
                let u: f64 = rng.random();
                let r = match law {
                    RadiusLaw::RadiusUniform => radius * u,
                    RadiusLaw::AreaUniform => radius * u.sqrt(),
                };
                let a: f64 = rng.random::<f64>() * TAU;
                Vec2::new(r * a.cos(), r * a.sin())
            }
            InitialCondition::Quadrant {
                quadrant,
                half_width,
            } => {
                let x = rng.random::<f64>() * half_width;
                let y = rng.random::<f64>() * half_width;
                let (sx, sy) = match quadrant % 4 {
                    0 => (1.0, 1.0),
                    1 => (-1.0, 1.0),
                    2 => (-1.0, -1.0),
                    _ => (1.0, -1.0),
                };
                Vec2::new(sx * x, sy * y)
            }
            InitialCondition::Square { half_width } => {
                let x = (rng.random::<f64>() * 2.0 - 1.0) * half_width;
                let y = (rng.random::<f64>() * 2.0 - 1.0) * half_width;
                Vec2::new(x, y)
            }
            InitialCondition::Annulus { inner, outer } => {
                let u: f64 = rng.random();
                let r = (inner * inner + u * (outer * outer - inner * inner)).sqrt();
                let a: f64 = rng.random::<f64>() * TAU;
                Vec2::new(r * a.cos(), r * a.sin())
            }
        }
    }
}
