//! The runtime the agent link's sessions run on, apart from the workers
//! that serve the HTTP API: the data plane beside the control plane.
//!
//! A thousand robots at 25 Hz send 25 000 telemetry messages a second and
//! get as many acks. On the API's workers every health check, dashboard
//! request and operator's e-stop request would wait behind those sessions'
//! wake-ups in one run queue. So each upgraded link is handed to workers of
//! its own ([`LinkRuntime::spawn`]), and the API's workers stay free for
//! requests. Its threads run below the API's in priority
//! ([`crate::priority`]), so when the cores are busy the operating system
//! runs an e-stop request before the next batch.
//!
//! An agent link's connection is also served here from its first byte
//! ([`crate::http::listener`] sees its request line): its socket is registered
//! with this runtime's reactor, so the worker a socket wakes is the one
//! that runs its session. Registered with the API's reactor, every
//! message would be a wake-up there handed on to a worker here: at 1000
//! agents the API's workers spend 0.11 of a core on it that way, and under
//! 0.01 this way (the ingest benchmark, docs/ingest.md).
//!
//! The runtime is owned by [`crate::AppState`] and shut down (without
//! waiting) when the last clone of the state is dropped.

use std::future::Future;
use std::sync::Arc;
use tokio::runtime::{Builder, Runtime};
use tokio::task::JoinHandle;

/// The sessions' runtime; cheap to clone.
#[derive(Clone)]
pub struct LinkRuntime(Arc<Owned>);

struct Owned(Option<Runtime>);

impl Drop for Owned {
    fn drop(&mut self) {
        // Dropping a runtime inside another one's context would panic;
        // shutting it down in the background does not, and a server that
        // is going away does not wait for its sessions' last wake-ups.
        if let Some(rt) = self.0.take() {
            rt.shutdown_background();
        }
    }
}

impl LinkRuntime {
    /// A runtime with `workers` threads (at least one), named `aros-link`.
    pub fn start(workers: usize) -> std::io::Result<Self> {
        let rt = Builder::new_multi_thread()
            .worker_threads(workers.max(1))
            .thread_name("aros-link")
            .on_thread_start(|| crate::priority::lower_this_thread(crate::priority::data_plane_nice()))
            .enable_all()
            .build()?;
        Ok(Self(Arc::new(Owned(Some(rt)))))
    }

    /// Runs a session on the sessions' workers; what it spawns runs there too.
    pub fn spawn<F>(&self, session: F) -> JoinHandle<F::Output>
    where
        F: Future + Send + 'static,
        F::Output: Send + 'static,
    {
        self.0 .0.as_ref().expect("the sessions' runtime lives as long as the state").spawn(session)
    }
}
