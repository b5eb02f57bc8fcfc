//! Typed errors of the simulator.

/// Everything that can go wrong when building or stepping a simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A parameter is NaN or ±inf.
    #[error("parameter `{field}` must be finite, got {value}")]
    NotFinite {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A parameter that must be strictly positive is not.
    #[error("parameter `{field}` must be > 0, got {value}")]
    NotPositive {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// Parameters are individually valid but inconsistent with each other.
    #[error("inconsistent parameters: {0}")]
    Inconsistent(String),
    /// Two lengths that must agree do not.
    #[error("size mismatch for `{field}`: expected {expected}, got {got}")]
    SizeMismatch {
        /// What was measured.
        field: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A state or control value is NaN or ±inf.
    #[error("`{field}`[{index}] is not finite")]
    NonFiniteValue {
        /// Which array.
        field: &'static str,
        /// Index of the agent.
        index: usize,
    },
    /// A state coordinate is finite but beyond [`MAX_COORDINATE`](crate::MAX_COORDINATE)
    /// (`±1e30`), where differences, squared distances or `f32` observations would overflow.
    #[error(
        "`{field}`[{index}] has a coordinate {value:e}, beyond the simulator's range ±{max:e} (shepherd_sim::MAX_COORDINATE)",
        max = crate::MAX_COORDINATE
    )]
    OutOfRange {
        /// Which array (`herders`, `targets` or `velocities`).
        field: &'static str,
        /// Index of the agent.
        index: usize,
        /// The offending coordinate.
        value: f64,
    },
}

/// Checks `value` is finite and `> 0`.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<(), SimError> {
    if !value.is_finite() {
        return Err(SimError::NotFinite { field, value });
    }
    if value <= 0.0 {
        return Err(SimError::NotPositive { field, value });
    }
    Ok(())
}
