#!/usr/bin/env bash
# The main job: builds the dashboard and runs aros-server in release mode
# with its embedded defaults (SQLite file ./aros.db, 127.0.0.1:8080) and a
# simulated demo fleet. Extra arguments go to aros-server, e.g.
#   bash scripts/run.sh --listen 0.0.0.0:8080 --demo-robots 5
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/web.sh
exec cargo run --release --locked -p aros-server -- --demo "$@"
