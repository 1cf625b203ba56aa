//! The error of parsing a kind by its name (a terrain, a plant, a
//! controller variant): it quotes what was given and lists what is known.
//! A leaf.

/// A name that is none of the known ones.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{got}`; expected {expected}")]
pub struct UnknownName {
    /// What was being named (`terrain`).
    pub what: &'static str,
    pub got: String,
    /// The known names, as a sentence (`firm, soft or snowmelt`).
    pub expected: &'static str,
}

impl UnknownName {
    pub fn new(what: &'static str, got: &str, expected: &'static str) -> Self {
        Self { what, got: got.to_string(), expected }
    }
}
