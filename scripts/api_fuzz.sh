#!/usr/bin/env bash
# Property-based fuzzing of the whole REST API from its own OpenAPI
# document (schemathesis, from PyPI into a venv under target/): every
# operation, bounded examples, a fixed seed. Checks: no 5xx, and every
# response as documented (status code, content type, body schema,
# headers), so the document cannot drift from the handlers. Traffic goes
# only to 127.0.0.1. Usage:
#   bash scripts/api_fuzz.sh path/to/aros-server
# AROS_FUZZ_CHECKS (comma-separated schemathesis checks, e.g. `all`) and
# AROS_FUZZ_EXAMPLES (default 25) override the defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/debug/aros-server}
venv=target/venv
if [ ! -x "$venv/bin/schemathesis" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check 'schemathesis>=4,<5'
fi
dir=$(mktemp -d)
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
AROS_ADMIN_TOKEN=aros_op_fuzz "$bin" --db "$dir/aros.db" --listen "127.0.0.1:$port" --web-dir "$dir" --demo --demo-robots 1 --time-scale 50 > "$dir/server.log" 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true; wait $pid 2>/dev/null || true; rm -rf "$dir"' EXIT
python3 - "$port" <<'PY'
import sys, time, urllib.request
for _ in range(200):
    try:
        urllib.request.urlopen(f"http://127.0.0.1:{sys.argv[1]}/api/v1/health", timeout=1)
        break
    except Exception:
        time.sleep(0.1)
PY
# Real data for the documented examples (trials 1 and 2): two finished
# simulations, so that the trial, series, telemetry and comparison bodies
# are checked against their schemas with content, not only as 404s.
python3 - "$port" <<'PY'
import json, sys, time, urllib.request
base = f"http://127.0.0.1:{sys.argv[1]}/api/v1"
def call(method, path, body=None):
    req = urllib.request.Request(base + path, method=method, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Authorization": "Bearer aros_op_fuzz", "Content-Type": "application/json"})
    return json.load(urllib.request.urlopen(req, timeout=10))
rows = [{"y": 3.0 * i, "x_start": 0.0, "x_end": 20.0, "spacing": 4.0} for i in range(3)]
orchard = call("POST", "/orchards", {"name": "fuzz", "rows": rows})
path = call("POST", "/paths", {"orchard_id": orchard["id"], "name": "fuzz", "spec": {"target_duration": 60}})
ids = call("POST", "/simulations", {"path_id": path["id"], "controllers": ["pd", "nmpc"]})["trial_ids"]
deadline = time.time() + 120
while time.time() < deadline and not all(call("GET", f"/trials/{i}")["status"] == "completed" for i in ids):
    time.sleep(0.5)
assert all(call("GET", f"/trials/{i}")["status"] == "completed" for i in ids), "the seed simulations did not complete"
print("seeded trials", ids)
PY
# The WebSockets are tested by the Rust suites; the e-stops would latch the demo robot.
# From the temp directory: schemathesis keeps its cache in the working directory.
st="$PWD/$venv/bin/schemathesis"
(cd "$dir" && "$st" run "http://127.0.0.1:$port/api/openapi.json" -H "Authorization: Bearer aros_op_fuzz" \
  --checks ${AROS_FUZZ_CHECKS:-not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance,response_headers_conformance} --max-examples ${AROS_FUZZ_EXAMPLES:-25} --seed 1 \
  --exclude-path /api/v1/agent --exclude-path /api/v1/live --exclude-path-regex estop)
kill -0 $pid 2>/dev/null || { echo "aros-server died during the fuzz run"; cat "$dir/server.log"; exit 1; }
