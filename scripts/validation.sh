#!/usr/bin/env bash
# Regenerates every measured figure of docs/validation.md and the twin's
# files in docs/twin/: the six controllers in the default world (the
# tables at the top, from validation_tables.py, written to
# docs/twin/improved_tables.md), the fit of the world on the NMPC row
# (docs/twin/calibration.json), the prediction of the other five with the
# paper variants (the "What the twin predicts" section), the sensitivity
# sweep (docs/sensitivity.svg), the T-turn geometry table and where the
# error accrues (lanes against turns), and the experiments on the gaps
# the prediction leaves (causes). 17 to 28
# minutes on 2 cores. The prose around the tables quotes figures from the
# run it was written with; read it again after a rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p aros-agent --bin aros-agent
agent=target/release/aros-agent
mkdir -p docs/twin
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
"$agent" compare --seeds 3 --json --out "$out" > "$out/compare.json"
python3 scripts/validation_tables.py "$out/compare.json" "$out" > docs/twin/improved_tables.md
python3 scripts/calibrate_twin.py fit --agent "$agent" --out docs/twin
python3 scripts/calibrate_twin.py predict --agent "$agent" --out docs/twin --validation docs/validation.md
python3 scripts/calibrate_twin.py sweep --agent "$agent" --out docs/twin --svg docs/sensitivity.svg
python3 scripts/calibrate_twin.py tturn --agent "$agent" --out docs/twin --validation docs/validation.md
python3 scripts/calibrate_twin.py segments --agent "$agent" --out docs/twin --validation docs/validation.md
python3 scripts/calibrate_twin.py causes --agent "$agent" --out docs/twin --validation docs/validation.md
echo "docs/validation.md, docs/twin/ and docs/sensitivity.svg regenerated"
