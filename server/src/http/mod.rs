//! HTTP transport: the listener and its connections, CSRF checks on cookie
//! requests, the dashboard's static files, the runtime agent connections
//! are served on, and a WebSocket's writing half shared between tasks.

pub mod csrf;
pub mod embedded;
pub mod linger;
pub mod listener;
pub mod runtime;
pub mod socket;
pub mod tls;
pub mod web;
