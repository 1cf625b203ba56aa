#!/usr/bin/env python3
"""Our tables beside the paper's, in Markdown, for docs/validation.md.

    cargo run --release -p aros-agent -- compare --seeds 3 --json --out out > compare.json
    python3 scripts/validation_tables.py compare.json [out]

Reads the `compare --json` document and prints Table 2 (RMSE against the EKF
estimate), Table 3 (IAC) and the T-turn analysis with the paper's values
(Tables 2 and 3 and Section 5 of the paper), then one line per controller
with localization and cross-track figures. Improvements over PD are the
paper's (baseline / controller - 1) x 100. Given the `--out` directory, it
also reads each run's CSV and reports the closest approach of the robot's
centre (ground truth) to a trunk of the default Simcoe orchard (two rows at
y = +-1.35 m, trees every 1 m from x = 0 to 37 m); the platform is 0.79 m
wide, so below about 0.45 m it touches the tree.
"""

import csv
import glob
import math
import os

import json
import sys

TREES = [(float(x), y) for x in range(38) for y in (1.35, -1.35)]

ORDER = ["pd", "clf", "smc", "mpsmc", "nmpc", "tbnmpc"]
NAME = {"pd": "PD", "clf": "CLF", "smc": "SMC", "mpsmc": "MPSMC", "nmpc": "NMPC", "tbnmpc": "TBNMPC"}
# Table 2: x, y, theta, v, omega, sum.
TABLE2 = {
    "pd": (0.2484, 0.2045, 0.2144, 0.0505, 0.0499, 0.7678),
    "clf": (0.3181, 0.1669, 0.0669, 0.0288, 0.0263, 0.6070),
    "smc": (0.2447, 0.2140, 0.0636, 0.02755, 0.0337, 0.5836),
    "mpsmc": (0.1750, 0.1481, 0.0766, 0.0255, 0.0327, 0.4580),
    "nmpc": (0.1186, 0.1087, 0.01948, 0.0320, 0.0295, 0.3083),
    "tbnmpc": (0.1015, 0.0665, 0.0230, 0.0269, 0.0300, 0.2479),
}
# Table 3: v, omega, sum.
TABLE3 = {
    "pd": (1212.1937, 221.2788, 1433.4725),
    "clf": (1190.0362, 189.6777, 1379.7139),
    "smc": (1188.0317, 187.9554, 1375.9871),
    "mpsmc": (1181.8350, 177.1346, 1358.9696),
    "nmpc": (1189.6999, 176.1430, 1365.8429),
    "tbnmpc": (1183.1618, 176.9600, 1360.1218),
}
TTURN = {"pd": 113.12, "clf": 70.41, "smc": 0.5, "mpsmc": 81.13, "nmpc": 17.62, "tbnmpc": 4.76}
RMSE_VS_PD = {"clf": 26.49, "smc": 31.56, "mpsmc": 67.64, "nmpc": 149.04, "tbnmpc": 209.72}
IAC_VS_PD = {"clf": 3.90, "smc": 4.18, "mpsmc": 5.48, "nmpc": 4.95, "tbnmpc": 5.39}


def minus(s):
    return s.replace("-", "\u2212")


def paper(a):
    """A paper value with its own digits: four decimals, five where it has them."""
    t = f"{a:.5f}"
    return t[:-1] if t.endswith("0") else t


def improvement(baseline, value):
    return (baseline / value - 1.0) * 100.0


def change(ours, paper):
    return minus(f"{(ours / paper - 1) * 100:+.0f} %")


def main(path):
    doc = json.load(open(path))
    c = doc["controllers"]
    print("## Table 2: RMSE (against the EKF estimate, as the paper)\n")
    print("| controller | paper x | ours x | paper y | ours y | paper θ | ours θ | paper v | ours v | paper ω | ours ω "
          "| paper sum | **ours sum** | paper vs PD | ours vs PD |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for k in ORDER:
        r, p = c[k]["rmse"], TABLE2[k]
        ours = [r["x"], r["y"], r["theta"], r["v"], r["omega"]]
        cells = " | ".join(f"{paper(a)} | {b:.4f}" for a, b in zip(p[:5], ours))
        pv = f"{RMSE_VS_PD[k]:.2f} %" if k in RMSE_VS_PD else "—"
        ov = minus(f"{improvement(c['pd']['rmse']['sum'], r['sum']):.2f} %") if k != "pd" else "—"
        print(f"| {NAME[k]} | {cells} | {p[5]:.4f} | **{r['sum']:.4f}** | {pv} | {ov} |")
    print("\n## Table 3: IAC\n")
    print("| controller | paper v | ours v | paper ω | ours ω | paper sum | ours sum | paper vs PD | ours vs PD |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k in ORDER:
        r, p = c[k]["iac"], TABLE3[k]
        pv = f"{IAC_VS_PD[k]:.2f} %" if k in IAC_VS_PD else "—"
        ov = minus(f"{improvement(c['pd']['iac']['sum'], r['sum']):.2f} %") if k != "pd" else "—"
        print(f"| {NAME[k]} | {p[0]:.2f} | {r['v']:.2f} ({change(r['v'], p[0])}) | {p[1]:.2f} | "
              f"{r['omega']:.2f} ({change(r['omega'], p[1])}) | {p[2]:.2f} | {r['sum']:.2f} ({change(r['sum'], p[2])}) | {pv} | {ov} |")
    print("\n## T-turn analysis (RMSE sum over the turn sections)\n")
    print("| controller | paper: large worse than small by | ours: small | ours: large | ours: large worse by |")
    print("|---|---|---|---|---|")
    for k in ORDER:
        r = c[k]["tturn"]
        print(f"| {NAME[k]} | {TTURN[k]} % | {r['small']:.4f} | {r['large']:.4f} | {minus(format(r['change_pct'], '.2f'))} % |")
    print()
    for k in ORDER:
        loc, xt = c[k]["localization"], c[k]["cross_track_truth"]
        print(f"{NAME[k]}: EKF RTK {loc['position_rms_rtk_m']:.4f} m, all {loc['position_rms_m']:.4f} m, "
              f"RTK {loc['rtk_fraction']:.3f} of the time; cross-track (truth) max {xt['max_abs_m']:.2f} m, "
              f"RMS {xt['rms_m']:.3f} m; RMSE sum σ over seeds {c[k]['std']['rmse']['sum']:.3f}")


def clearances(out_dir):
    print()
    for f in sorted(glob.glob(os.path.join(out_dir, "*_seed*.csv"))):
        best = (math.inf, 0.0)
        for r in csv.DictReader(open(f)):
            x, y = float(r["x"]), float(r["y"])
            d = min(math.hypot(x - tx, y - ty) for tx, ty in TREES)
            best = min(best, (d, float(r["t"])))
        print(f"{os.path.basename(f)}: closest to a trunk {best[0]:.2f} m at t = {best[1]:.1f} s")


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: validation_tables.py COMPARE_JSON [OUT_DIR]")
    main(sys.argv[1])
    if len(sys.argv) == 3:
        clearances(sys.argv[2])
