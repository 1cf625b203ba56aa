//! Storage: the database (SQLite or PostgreSQL), the replicas that share
//! one PostgreSQL, SQLite's WAL checkpoints, the telemetry writer (group
//! commits of every link's batches), telemetry rows and blocks, and the
//! MCAP export of a trial's telemetry.

pub mod db;
pub mod ingest;
pub mod mcap_export;
pub mod replicas;
pub mod telemetry;
pub mod wal;
