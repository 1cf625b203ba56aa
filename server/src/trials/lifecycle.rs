//! The trial state machine, in one place. Every status change of a trial,
//! robot or simulation, is a [`Event`] applied by [`TrialStatus::apply`];
//! an illegal change is a typed [`TransitionError`] and changes nothing.
//!
//! ```text
//!  queued ──started──▶ running ──ended(completed)──▶ completed
//!    │                   │ ├────ended(stopped)─────▶ stopped
//!    │                   │ ├────ended(failed)──────▶ failed
//!    │                   │ └────ended(interrupted)─▶ interrupted
//!    ├──stop─────────────┴──────────────────────────▶ stopped
//!    └──interrupt / fail (from queued or running) ──▶ interrupted / failed
//! ```
//!
//! A trial the operator stopped is `stopped` at once; the agent's end report
//! that follows seals it (its last samples are still taken) but cannot turn
//! it into anything else. The end states are final: a robot cannot flip its
//! completed trial to failed and back.

use aros_agent::link::TrialState;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrialStatus {
    Queued,
    Running,
    Completed,
    Stopped,
    Failed,
    Interrupted,
}

/// What happens to a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// The first sample arrived, or a simulation took its slot.
    Started,
    /// The operator asked to stop it.
    Stop,
    /// The agent (or the simulation) reported its end, every sample stored.
    Ended(TrialState),
    /// The server gave up on it: the agent no longer holds it, or the server died mid-run.
    Interrupt,
    /// It could not run at all.
    Fail,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("a {from} trial cannot be {event}")]
pub struct TransitionError {
    pub from: &'static str,
    pub event: &'static str,
}

impl TrialStatus {
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Completed => "completed",
            Self::Stopped => "stopped",
            Self::Failed => "failed",
            Self::Interrupted => "interrupted",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [Self::Queued, Self::Running, Self::Completed, Self::Stopped, Self::Failed, Self::Interrupted].into_iter().find(|t| t.as_str() == s)
    }

    /// Queued or running.
    pub const fn is_active(self) -> bool {
        matches!(self, Self::Queued | Self::Running)
    }

    /// The status after `event`, or why it cannot happen.
    pub fn apply(self, event: Event) -> Result<Self, TransitionError> {
        use TrialStatus::*;
        let next = match (self, event) {
            (Queued, Event::Started) | (Running, Event::Started) => Some(Running),
            (Queued | Running, Event::Stop) => Some(Stopped),
            (Queued | Running, Event::Ended(s)) => Some(match s {
                TrialState::Running => Running,
                TrialState::Completed => Completed,
                TrialState::Stopped => Stopped,
                TrialState::Failed => Failed,
                TrialState::Interrupted => Interrupted,
            }),
            // The end report of a trial the operator stopped: it stays stopped.
            (Stopped, Event::Ended(_)) => Some(Stopped),
            (Queued | Running, Event::Interrupt) => Some(Interrupted),
            (Queued | Running, Event::Fail) => Some(Failed),
            _ => None,
        };
        next.ok_or(TransitionError { from: self.as_str(), event: event.name() })
    }
}

impl Event {
    const fn name(self) -> &'static str {
        match self {
            Self::Started => "started",
            Self::Stop => "stopped",
            Self::Ended(TrialState::Completed) => "ended as completed",
            Self::Ended(TrialState::Stopped) => "ended as stopped",
            Self::Ended(TrialState::Failed) => "ended as failed",
            Self::Ended(TrialState::Interrupted) => "ended as interrupted",
            Self::Ended(TrialState::Running) => "reported running",
            Self::Interrupt => "interrupted",
            Self::Fail => "failed",
        }
    }
}

impl std::fmt::Display for TrialStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use TrialStatus::*;

    const ALL: [TrialStatus; 6] = [Queued, Running, Completed, Stopped, Failed, Interrupted];

    #[test]
    fn end_states_are_final_except_sealing_a_stop() {
        for s in [Completed, Failed, Interrupted] {
            for e in [Event::Started, Event::Stop, Event::Interrupt, Event::Fail, Event::Ended(TrialState::Failed), Event::Ended(TrialState::Completed)] {
                assert!(s.apply(e).is_err(), "{s} then {e:?}");
            }
        }
        assert_eq!(Stopped.apply(Event::Ended(TrialState::Completed)), Ok(Stopped));
        assert!(Stopped.apply(Event::Started).is_err());
    }

    #[test]
    fn active_trials_reach_every_end() {
        assert_eq!(Queued.apply(Event::Started), Ok(Running));
        assert_eq!(Running.apply(Event::Ended(TrialState::Completed)), Ok(Completed));
        assert_eq!(Running.apply(Event::Ended(TrialState::Interrupted)), Ok(Interrupted));
        assert_eq!(Queued.apply(Event::Interrupt), Ok(Interrupted));
        assert_eq!(Running.apply(Event::Stop), Ok(Stopped));
        for s in ALL {
            assert_eq!(TrialStatus::parse(s.as_str()), Some(s));
        }
    }
}
