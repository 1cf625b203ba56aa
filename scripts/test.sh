#!/usr/bin/env bash
# Runs every AROS test: formatting, lints, the whole workspace's tests, and
# the dashboard's browser tests (playwright-core in Debian's chromium,
# installed here with apt-get when missing), and a schemathesis run over the
# whole REST API (installed from PyPI into target/venv), and the ROS 2
# interop and bridge tests against a Cyclone DDS peer and robot base (PyPI, into target/dds-venv), and the API, fleet and
# replica tests again on a real PostgreSQL (Debian's postgresql, installed with apt-get when missing, a throwaway
# cluster in a temp dir: scripts/postgres.sh), and the deployment: TLS through Debian's nginx, /metrics read by
# prometheus_client (PyPI), the .deb packages (cargo-deb) with their units checked by systemd-analyze and their
# binaries started (scripts/packages.sh), and the MCAP export read by PyPI's mcap-ros2-support (target/mcap-venv). This is the README's test command, and .ci/run calls exactly this script.
set -euo pipefail
# A clean clone gains nothing from incremental artifacts, and they double the
# target directory.
export CARGO_INCREMENTAL=0
cd "$(dirname "$0")/.."

echo "== dashboard build (web/)"
bash scripts/web.sh
if [ ! -x /usr/bin/chromium ]; then
  echo "== installing chromium for the browser tests"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
fi

echo "== cargo fmt --check, prettier --check (web/)"
cargo fmt --all -- --check
(cd web && npm run --silent fmt:check)

echo "== cargo clippy (all targets, warnings are errors)"
cargo clippy --workspace --all-targets --locked -- -D warnings

log=$(mktemp)
pg=$(mktemp -d)
trap 'bash scripts/postgres.sh stop "$pg"; rm -rf "$log" "$pg"' EXIT
# The independent MCAP reader (PyPI's mcap, mcap-ros2-support, jsonschema) that tests/mcap.rs checks the export with.
if [ ! -x target/mcap-venv/bin/python ] || ! target/mcap-venv/bin/python -c 'import mcap_ros2, jsonschema' 2>/dev/null; then
  python3 -m venv target/mcap-venv && target/mcap-venv/bin/pip install -q --disable-pip-version-check 'mcap>=1.2' 'mcap-ros2-support>=0.5' 'jsonschema>=4'
fi
set +e
echo "== cargo test"
AROS_MCAP_PYTHON="$PWD/target/mcap-venv/bin/python" cargo test --workspace --locked --no-fail-fast 2>&1 | tee "$log"
rust=${PIPESTATUS[0]}
echo "== PostgreSQL: the API, fleet and replica tests on a real server (scripts/postgres.sh)"
if started=$(bash scripts/postgres.sh start "$pg"); then
  eval "$started"
  # The same binaries as above, now on PostgreSQL; replicas.rs needs it (ignored without it).
  cargo test --workspace --locked --no-fail-fast --test server_api --test fleet --test hardening --test accounts --test link_fuzz --test replicas --test ingest_once --test postgres_outage -- --include-ignored 2>&1 | tee -a "$log"
  postgres=${PIPESTATUS[0]}
  unset AROS_TEST_POSTGRES
else
  echo "PostgreSQL did not start (above); its tests did not run"
  postgres=1
fi
# The Cyclone DDS peer and robot base (PyPI, in target/dds-venv): the browser's teleop test drives one, the ROS 2 tests below too.
if [ ! -x target/dds-venv/bin/python ] || ! target/dds-venv/bin/python -c 'import cyclonedds, utm' 2>/dev/null; then
  python3 -m venv target/dds-venv && target/dds-venv/bin/pip install -q --disable-pip-version-check 'cyclonedds>=0.10' 'utm>=0.7'
fi
echo "== browser tests (web/tests)"
# `cargo test` built the server binary (server/tests use it); building it
# again with `-p` would re-resolve features and recompile half the tree.
[ -x target/debug/aros-server ] || cargo build --locked --workspace --tests 2>&1 | tail -1
(cd web && AROS_SERVER_BIN=../target/debug/aros-server AROS_DDS_PYTHON="$PWD/../target/dds-venv/bin/python" node --test --test-concurrency=1 tests/) 2>&1 | tee -a "$log"
web=${PIPESTATUS[0]}
echo "== ROS 2 (an Eclipse Cyclone DDS peer and robot base from PyPI, in target/dds-venv)"
# --workspace (not -p): the same feature resolution as `cargo test` above, so nothing is rebuilt.
# The bridge's tests run real-time trials (the longest 5 min) side by side, each on its own ROS_DOMAIN_ID.
AROS_DDS_PYTHON="$PWD/target/dds-venv/bin/python" AROS_MCAP_PYTHON="$PWD/target/mcap-venv/bin/python" cargo test --workspace --test ros2_interop --test ros2_bridge --locked --no-fail-fast -- --ignored --test-threads 5 2>&1 | tee -a "$log"
dds=${PIPESTATUS[0]}
echo "== deployment: TLS through nginx, /metrics through Prometheus' parser, the .deb packages and their systemd units"
# nginx and systemd-analyze from Debian, prometheus_client from PyPI (target/tools-venv), cargo-deb from crates.io (target/tools).
if ! command -v nginx >/dev/null || ! command -v systemd-analyze >/dev/null || ! command -v curl >/dev/null; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nginx systemd curl >/dev/null
fi
if [ ! -x target/tools-venv/bin/python ] || ! target/tools-venv/bin/python -c 'import prometheus_client' 2>/dev/null; then
  python3 -m venv target/tools-venv && target/tools-venv/bin/pip install -q --disable-pip-version-check 'prometheus_client>=0.20'
fi
[ -x target/tools/bin/cargo-deb ] || cargo install --locked --quiet --root target/tools cargo-deb
AROS_NGINX="$(command -v nginx)" AROS_PROM_PYTHON="$PWD/target/tools-venv/bin/python" \
  cargo test --workspace --locked --no-fail-fast --test tls --test monitoring -- --ignored 2>&1 | tee -a "$log"
deploy=${PIPESTATUS[0]}
PATH="$PWD/target/tools/bin:$PATH" bash scripts/packages.sh 2>&1 | tee -a "$log"
packages=${PIPESTATUS[0]}
echo "== API fuzz (schemathesis against /api/openapi.json: no 5xx, every response as documented)"
bash scripts/api_fuzz.sh target/debug/aros-server 2>&1 | tail -15
fuzz=${PIPESTATUS[0]}
set -e
# One closing line for the whole run: cargo prints one per test binary (the
# last, the doc tests, counts none) and node's runner its own `# pass N`.
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     /^# pass [0-9]+$/ { p += $3 } /^# fail [0-9]+$/ { f += $3 }
     END { printf "total: %d passed, %d failed\n", p, f }' "$log"
[ "$rust" -eq 0 ] && [ "$postgres" -eq 0 ] && [ "$web" -eq 0 ] && [ "$dds" -eq 0 ] && [ "$deploy" -eq 0 ] && [ "$packages" -eq 0 ] && [ "$fuzz" -eq 0 ]
