//! Parameter validation shared by every controller: [`ParamError`], which
//! names the offending parameter, and the checks that produce it. A leaf of
//! `control`: the controllers and [`super::params`] import it, it imports
//! none of them.

use thiserror::Error;

/// Why parameters were refused. Every variant names the parameter.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    #[error("unknown controller `{0}`; expected one of pd, clf, smc, nmpc, tbnmpc, mpsmc")]
    UnknownController(String),
    #[error("parameter `{name}` must be a finite number, got {value}")]
    NotFinite { name: String, value: f64 },
    #[error("parameter `{name}` must be non-negative, got {value}")]
    Negative { name: String, value: f64 },
    #[error("parameter `{name}` must be positive, got {value}")]
    NotPositive { name: String, value: f64 },
    #[error("weight `{name}` must be positive definite: every diagonal entry > 0, got {values:?}")]
    NotPositiveDefinite { name: String, values: Vec<f64> },
    #[error("parameter `{name}` must lie in (0, 1], got {value}")]
    OutOfUnitInterval { name: String, value: f64 },
    #[error("parameter `{name}` must be at least 1, got {value}")]
    ZeroHorizon { name: String, value: usize },
    #[error("parameter `{name}`: {message}")]
    Invalid { name: String, message: String },
}

// Validation helpers shared by every parameter struct.

pub fn finite(name: &str, v: f64) -> Result<f64, ParamError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ParamError::NotFinite { name: name.into(), value: v })
    }
}

pub fn non_negative(name: &str, v: f64) -> Result<(), ParamError> {
    if finite(name, v)? < 0.0 {
        return Err(ParamError::Negative { name: name.into(), value: v });
    }
    Ok(())
}

pub fn positive(name: &str, v: f64) -> Result<(), ParamError> {
    if finite(name, v)? <= 0.0 {
        return Err(ParamError::NotPositive { name: name.into(), value: v });
    }
    Ok(())
}

pub fn unit_interval(name: &str, v: f64) -> Result<(), ParamError> {
    if !(finite(name, v)? > 0.0 && v <= 1.0) {
        return Err(ParamError::OutOfUnitInterval { name: name.into(), value: v });
    }
    Ok(())
}

/// A diagonal weight: every entry finite and positive. The error names the
/// first bad entry (`weights.q[1]`), so that a form marks only that field.
pub fn positive_definite(name: &str, w: &[f64]) -> Result<(), ParamError> {
    for (i, &v) in w.iter().enumerate() {
        finite(&format!("{name}[{i}]"), v)?;
    }
    if let Some(i) = w.iter().position(|&v| v <= 0.0) {
        return Err(ParamError::NotPositiveDefinite { name: format!("{name}[{i}]"), values: w.to_vec() });
    }
    Ok(())
}

/// A control period: at least one motor tick, at most 2 s.
pub fn period(name: &str, dt: f64) -> Result<(), ParamError> {
    let min = crate::control::MOTOR_PERIOD_S;
    if !(finite(name, dt)? >= min - 1e-12 && dt <= 2.0) {
        return Err(ParamError::Invalid {
            name: name.into(),
            message: format!("the control period must be between one motor tick ({min} s, 25 Hz) and 2 s, got {dt}"),
        });
    }
    Ok(())
}

pub fn horizon(name: &str, n: usize) -> Result<(), ParamError> {
    if n == 0 {
        return Err(ParamError::ZeroHorizon { name: name.into(), value: n });
    }
    if n > 200 {
        return Err(ParamError::Invalid { name: name.into(), message: format!("at most 200 intervals, got {n}") });
    }
    Ok(())
}
