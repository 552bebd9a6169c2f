//! Errors raised when user parameters are validated.

/// A user parameter that cannot be used, with what would be accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ParamError {
    /// A number outside its admissible range.
    #[error("`{name}` must be {expected}, got {value}")]
    OutOfRange {
        /// Parameter name as written in a scene file.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What would be accepted, e.g. "> 0".
        expected: &'static str,
    },
    /// A combination of parameters that cannot be used together.
    #[error("{0}")]
    Inconsistent(String),
}

impl ParamError {
    /// Checks `value > 0` and finite.
    pub fn positive(name: &'static str, value: f64) -> Result<f64, ParamError> {
        if value.is_finite() && value > 0.0 {
            Ok(value)
        } else {
            Err(ParamError::OutOfRange {
                name,
                value,
                expected: "finite and > 0",
            })
        }
    }

    /// Checks `value >= 0` and finite.
    pub fn non_negative(name: &'static str, value: f64) -> Result<f64, ParamError> {
        if value.is_finite() && value >= 0.0 {
            Ok(value)
        } else {
            Err(ParamError::OutOfRange {
                name,
                value,
                expected: "finite and >= 0",
            })
        }
    }

    /// Checks `lo <= value <= hi`.
    pub fn in_range(
        name: &'static str,
        value: f64,
        lo: f64,
        hi: f64,
        expected: &'static str,
    ) -> Result<f64, ParamError> {
        if value.is_finite() && (lo..=hi).contains(&value) {
            Ok(value)
        } else {
            Err(ParamError::OutOfRange { name, value, expected })
        }
    }
}
