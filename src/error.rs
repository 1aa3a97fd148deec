//! Typed errors of the constructors and of the estimators' input.

use std::fmt;

/// Invalid input to a ray or to an estimator call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum InputError {
    /// The ray's origin has a NaN or infinite component.
    NonFiniteOrigin,
    /// The ray's direction has a NaN or infinite component.
    NonFiniteDirection,
    /// The ray's direction is zero or cannot be normalised.
    ZeroDirection,
    /// `t_max` is NaN or negative.
    InvalidTMax,
    /// Curve distances are not sorted, are NaN, or lie outside `[0, t_max]`, or the output
    /// slice has another length.
    InvalidCurveDistances,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            InputError::NonFiniteOrigin => "ray origin has a NaN or infinite component",
            InputError::NonFiniteDirection => "ray direction has a NaN or infinite component",
            InputError::ZeroDirection => "ray direction is zero or cannot be normalised",
            InputError::InvalidTMax => "t_max is NaN or negative",
            InputError::InvalidCurveDistances => {
                "curve distances must be sorted, within [0, t_max], and match the output length"
            }
        })
    }
}

impl std::error::Error for InputError {}

/// An invalid parameter given to a medium's or an estimator's constructor.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum ParamError {
    /// A parameter that must be finite and `>= 0` is not.
    NotNonNegative {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A parameter that must be finite and `> 0` is not.
    NotPositive {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A parameter that must be finite is not.
    NotFinite {
        /// The parameter's name.
        name: &'static str,
    },
    /// A parameter is outside its allowed range.
    OutOfRange {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        range: &'static str,
    },
    /// An axis-aligned box is empty, inverted or not finite.
    InvalidBounds,
    /// A grid's resolution or data is inconsistent.
    InvalidGrid(String),
    /// A user-given majorant does not bound a built-in medium's density.
    MajorantTooLow {
        /// The majorant given.
        majorant: f64,
        /// The density's maximum.
        max_density: f64,
    },
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamError::NotNonNegative { name, value } => {
                write!(f, "{name} must be finite and >= 0, got {value}")
            }
            ParamError::NotPositive { name, value } => {
                write!(f, "{name} must be finite and > 0, got {value}")
            }
            ParamError::NotFinite { name } => write!(f, "{name} must be finite"),
            ParamError::OutOfRange { name, value, range } => {
                write!(f, "{name} must be {range}, got {value}")
            }
            ParamError::InvalidBounds => {
                f.write_str("bounding box must be finite with min < max on every axis")
            }
            ParamError::InvalidGrid(why) => write!(f, "invalid grid: {why}"),
            ParamError::MajorantTooLow {
                majorant,
                max_density,
            } => write!(
                f,
                "majorant {majorant} is below the density's maximum {max_density}"
            ),
        }
    }
}

impl std::error::Error for ParamError {}

/// Check `x` is finite and `>= 0`.
pub(crate) fn non_negative(name: &'static str, x: f32) -> Result<f32, ParamError> {
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(ParamError::NotNonNegative {
            name,
            value: x as f64,
        })
    }
}

/// Check `x` is finite and `> 0`.
pub(crate) fn positive(name: &'static str, x: f32) -> Result<f32, ParamError> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(ParamError::NotPositive {
            name,
            value: x as f64,
        })
    }
}

/// Check `x` is finite.
pub(crate) fn finite(name: &'static str, x: f32) -> Result<f32, ParamError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(ParamError::NotFinite { name })
    }
}
