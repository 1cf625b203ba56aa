//! How the errors of the rooms below the API become HTTP answers: each
//! room has its own error type, and its mapping to a status is the API's
//! business, here.

use crate::error::ApiError;

impl From<crate::accounts::AccountError> for ApiError {
    fn from(e: crate::accounts::AccountError) -> Self {
        use crate::accounts::AccountError as E;
        match e {
            E::Name(_) | E::Password => Self::Invalid(e.to_string()),
            E::Hash(m) => Self::Unavailable(m),
            E::Busy => Self::TooMany(1, e.to_string()),
            E::Storage(s) => s.into(),
        }
    }
}

impl From<crate::store::telemetry::LoadError> for ApiError {
    fn from(e: crate::store::telemetry::LoadError) -> Self {
        match e {
            crate::store::telemetry::LoadError::Db(e) => e.into(),
            other => Self::Unavailable(other.to_string()),
        }
    }
}

impl From<crate::trials::queue::QueueFull> for ApiError {
    fn from(e: crate::trials::queue::QueueFull) -> Self {
        Self::Busy(crate::trials::queue::RETRY_AFTER_S, e.to_string())
    }
}

impl From<crate::trials::settings::SettingsError> for ApiError {
    fn from(e: crate::trials::settings::SettingsError) -> Self {
        Self::Invalid(e.to_string())
    }
}

impl From<crate::simulation::StartError> for ApiError {
    fn from(e: crate::simulation::StartError) -> Self {
        match e {
            crate::simulation::StartError::Full(f) => f.into(),
            crate::simulation::StartError::Storage(s) => s.into(),
        }
    }
}
