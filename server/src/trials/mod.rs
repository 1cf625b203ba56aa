//! Trials on the server's side: the state machine every trial goes
//! through, the settings stored with it, and the queue simulations wait in.

pub mod lifecycle;
pub mod queue;
pub mod settings;
