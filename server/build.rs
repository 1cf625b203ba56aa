//! Rebuilds the server when a migration changes. `sqlx::migrate!` embeds
//! `migrations/` at compile time, and on stable Rust cargo does not see
//! that directory unless a build script names it (sqlx's `migrate!` docs).
fn main() {
    println!("cargo:rerun-if-changed=../migrations");
}
