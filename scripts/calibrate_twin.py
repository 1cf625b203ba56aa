#!/usr/bin/env python3
"""Calibrate the simulated world on one controller, then predict the others.

The twin's disturbance parameters (`aros_agent::sim::disturbance`: ground
friction and rolling resistance, the number of the patches of other ground,
the RTK-fixed GNSS noise, the IMU's gyro noise and its yaw's magnetic error)
are fitted so that
the simulated NMPC, the paper's reference optimal controller, matches the
paper's NMPC row of Tables 2 and 3. Nothing is tuned against the other five
rows: those are then *predicted* with the paper-faithful controllers
(`--variant paper`) and compared with the paper, a held-out test of the twin.

The fit is least squares on relative residuals, r_i = (ours_i - paper_i) /
paper_i, over the seven numbers of the NMPC row (RMSE x, y, theta, v, omega;
IAC v, omega), each the mean over `--seeds` seeds, minimised by Nelder-Mead
within each parameter's documented range (a point outside is clipped to the
range). Every evaluation runs the real trial through `aros-agent compare`.

    python3 scripts/calibrate_twin.py fit --agent target/release/aros-agent --out docs/twin
    python3 scripts/calibrate_twin.py predict --agent target/release/aros-agent --out docs/twin

    python3 scripts/calibrate_twin.py predict --validation docs/validation.md
    python3 scripts/calibrate_twin.py sweep --svg docs/sensitivity.svg

`fit` writes calibration.json (the fitted values, their ranges, the residuals
and the cost of every evaluation); `predict` reads it, runs the six
controllers over `--seeds` seeds (default 10) in the fitted world and in the
default world, and writes prediction.json and prediction.md (prediction vs
paper: Tables 2 and 3 with mean +- sigma, the ranking, the T-turn analysis),
and with `--validation` that section of docs/validation.md; `sweep` ranks the
six under firm, soft and snow-melt ground and steady, noisy and float-prone
GNSS and GNSS outages, and draws the ranks as an SVG; `tturn` writes the
T-turn table under both turn geometries; `segments` splits Table 2 between
the lanes and the turns; `causes` runs the experiments on the gaps the
prediction leaves (the CLF's x RMSE, the NMPC's heading on the lanes).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

# The paper's field results (Tables 2 and 3, Sec. 5); also in
# robot-agent/src/metrics.rs (PAPER_TABLE2, PAPER_TABLE3, PAPER_TTURN_CHANGE_PCT).
PAPER_RMSE = {
    "pd": [0.2484, 0.2045, 0.2144, 0.0505, 0.0499, 0.7678],
    "clf": [0.3181, 0.1669, 0.0669, 0.0288, 0.0263, 0.6070],
    "smc": [0.2447, 0.2140, 0.0636, 0.02755, 0.0337, 0.5836],
    "mpsmc": [0.1750, 0.1481, 0.0766, 0.0255, 0.0327, 0.4580],
    "nmpc": [0.1186, 0.1087, 0.01948, 0.0320, 0.0295, 0.3083],
    "tbnmpc": [0.1015, 0.0665, 0.0230, 0.0269, 0.0300, 0.2479],
}
PAPER_IAC = {
    "pd": [1212.1937, 221.2788, 1433.4725],
    "clf": [1190.0362, 189.6777, 1379.7139],
    "smc": [1188.0317, 187.9554, 1375.9871],
    "mpsmc": [1181.8350, 177.1346, 1358.9696],
    "nmpc": [1189.6999, 176.1430, 1365.8429],
    "tbnmpc": [1183.1618, 176.9600, 1360.1218],
}
PAPER_TTURN = {"pd": 113.12, "clf": 70.41, "smc": 0.5, "mpsmc": 81.13, "nmpc": 17.62, "tbnmpc": 4.76}
STATES = ["x", "y", "theta", "v", "omega"]
CONTROLLERS = ["pd", "clf", "smc", "nmpc", "tbnmpc", "mpsmc"]

# The fitted knobs: name, range (aros_agent::sim::disturbance), start.
KNOBS = [
    ("friction", 0.5, 1.3, 1.0),
    ("rolling", 0.5, 2.0, 1.0),
    ("patches", 0, 40, 10),
    ("gnss_fixed_sigma", 0.007, 0.05, 0.01),
    ("imu_gyro_noise", 0.0003, 0.003, 0.001),
    ("imu_yaw_error_deg", 0.5, 3.0, 1.0),
]


def log(message):
    print(message, file=sys.stderr)


def disturbance(theta):
    d = {}
    for (name, lo, hi, _), v in zip(KNOBS, theta):
        v = min(hi, max(lo, v))
        d[name] = int(round(v)) if name == "patches" else round(v, 6 if name == "imu_gyro_noise" else 5)
    return d


def run(agent, controllers, seeds, dist, variant):
    cmd = [agent, "compare", "--controllers", ",".join(controllers), "--seeds", str(seeds), "--json", "--variant", variant]
    if dist is not None:
        cmd += ["--disturbance", json.dumps(dist)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def row(doc, c):
    m = doc["controllers"][c]
    return [m["rmse"][k] for k in STATES], [m["iac"]["v"], m["iac"]["omega"]]


def residuals(doc):
    rmse, iac = row(doc, "nmpc")
    paper = PAPER_RMSE["nmpc"][:5] + PAPER_IAC["nmpc"][:2]
    ours = rmse + iac
    return [(o - p) / p for o, p in zip(ours, paper)]


def nelder_mead(f, x0, steps, max_evals, log):
    n = len(x0)
    pts = [list(x0)] + [[x0[j] + (steps[j] if j == i else 0.0) for j in range(n)] for i in range(n)]
    vals = [f(p) for p in pts]
    evals = n + 1
    while evals < max_evals:
        order = sorted(range(n + 1), key=lambda i: vals[i])
        pts = [pts[i] for i in order]
        vals = [vals[i] for i in order]
        log(f"  best cost {vals[0]:.4f} after {evals} evaluations: {disturbance(pts[0])}")
        centroid = [sum(p[j] for p in pts[:-1]) / n for j in range(n)]
        refl = [centroid[j] + (centroid[j] - pts[-1][j]) for j in range(n)]
        fr = f(refl)
        evals += 1
        if fr < vals[0]:
            exp = [centroid[j] + 2 * (centroid[j] - pts[-1][j]) for j in range(n)]
            fe = f(exp)
            evals += 1
            pts[-1], vals[-1] = (exp, fe) if fe < fr else (refl, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = refl, fr
        else:
            con = [centroid[j] + 0.5 * (pts[-1][j] - centroid[j]) for j in range(n)]
            fc = f(con)
            evals += 1
            if fc < vals[-1]:
                pts[-1], vals[-1] = con, fc
            else:
                for i in range(1, n + 1):
                    pts[i] = [pts[0][j] + 0.5 * (pts[i][j] - pts[0][j]) for j in range(n)]
                    vals[i] = f(pts[i])
                    evals += 1
        if max(vals) - min(vals) < 1e-4:
            break
    best = min(range(n + 1), key=lambda i: vals[i])
    return pts[best], vals[best], evals


def fit(args):
    os.makedirs(args.out, exist_ok=True)
    history = []
    cache = {}

    def cost(theta):
        d = disturbance(theta)
        key = json.dumps(d, sort_keys=True)
        if key in cache:
            return cache[key]
        t0 = time.time()
        doc = run(args.agent, ["nmpc"], args.seeds, d, "paper")
        r = residuals(doc)
        c = sum(x * x for x in r)
        history.append({"disturbance": d, "residuals": r, "cost": c, "seconds": round(time.time() - t0, 1)})
        cache[key] = c
        print(f"    {d} -> cost {c:.4f} ({time.time() - t0:.0f} s)", file=sys.stderr)
        return c

    x0 = [k[3] for k in KNOBS]
    steps = [0.15, 0.4, 10, 0.01, 0.0005, 0.5]
    base_cost = cost(x0)
    best, best_cost, evals = nelder_mead(cost, x0, steps, args.max_evals, lambda m: print(m, file=sys.stderr))
    d = disturbance(best)
    doc = run(args.agent, ["nmpc"], args.seeds, d, "paper")
    rmse, iac = row(doc, "nmpc")
    result = {
        "method": "least squares on relative residuals of the paper's NMPC row (RMSE x, y, theta, v, omega; IAC v, omega), Nelder-Mead within the ranges",
        "seeds": args.seeds,
        "fitted": d,
        "ranges": {k[0]: [k[1], k[2]] for k in KNOBS},
        "default_cost": base_cost,
        "fitted_cost": best_cost,
        "evaluations": evals,
        "nmpc": {"rmse": dict(zip(STATES, rmse)), "iac": {"v": iac[0], "omega": iac[1]}},
        "paper_nmpc": {"rmse": dict(zip(STATES, PAPER_RMSE["nmpc"][:5])), "iac": {"v": PAPER_IAC["nmpc"][0], "omega": PAPER_IAC["nmpc"][1]}},
        "residuals": dict(zip(STATES + ["iac_v", "iac_omega"], residuals(doc))),
        "history": history,
    }
    with open(os.path.join(args.out, "calibration.json"), "w") as f:
        json.dump(result, f, indent=2)
    print(json.dumps({k: result[k] for k in ["fitted", "default_cost", "fitted_cost", "evaluations", "residuals"]}, indent=2))


def rank(values):
    return sorted(values, key=lambda c: values[c])


def pairs_in_order(paper_rank, ours_rank):
    """How many of the 15 controller pairs two rankings order alike."""
    return sum(1 for i in range(len(CONTROLLERS)) for j in range(i + 1, len(CONTROLLERS))
               if (paper_rank.index(CONTROLLERS[i]) < paper_rank.index(CONTROLLERS[j])) == (ours_rank.index(CONTROLLERS[i]) < ours_rank.index(CONTROLLERS[j])))


def predict(args):
    with open(os.path.join(args.out, "calibration.json")) as f:
        cal = json.load(f)
    worlds = {"calibrated": cal["fitted"], "default": None}
    docs = {name: run(args.agent, CONTROLLERS, args.seeds, d, "paper") for name, d in worlds.items()}
    with open(os.path.join(args.out, "prediction.json"), "w") as f:
        json.dump({"seeds": args.seeds, "variant": "paper", "worlds": worlds, "results": docs}, f, indent=2)
    lines = [f"Prediction vs paper: the six paper-faithful controllers (`--variant paper`), {args.seeds} seeds, mean ± σ.", ""]
    for name, doc in docs.items():
        lines += [f"### {name} world" + (f": {json.dumps(cal['fitted'])}" if name == "calibrated" else " (the physics defaults)"), ""]
        lines += ["| controller | paper RMSE sum | ours RMSE sum | paper x | ours x | paper θ | ours θ | paper IAC sum | ours IAC sum | paper T-turn | ours T-turn |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        sums = {}
        for c in CONTROLLERS:
            m = doc["controllers"][c]
            s = m["std"]
            sums[c] = m["rmse"]["sum"]
            lines.append(
                f"| {c.upper()} | {PAPER_RMSE[c][5]:.4f} | {m['rmse']['sum']:.4f} ± {s['rmse']['sum']:.4f} | {PAPER_RMSE[c][0]:.4f} | {m['rmse']['x']:.4f} | "
                f"{PAPER_RMSE[c][2]:.4f} | {m['rmse']['theta']:.4f} | {PAPER_IAC[c][2]:.1f} | {m['iac']['sum']:.1f} ± {s['iac']['sum']:.1f} | "
                f"{PAPER_TTURN[c]:+.1f} % | {m['tturn']['change_pct']:+.1f} % |"
            )
        paper_rank = rank({c: PAPER_RMSE[c][5] for c in CONTROLLERS})
        ours_rank = rank(sums)
        agree = pairs_in_order(paper_rank, ours_rank)
        lines += ["", f"Ranking by RMSE sum: paper {' < '.join(c.upper() for c in paper_rank)}; ours {' < '.join(c.upper() for c in ours_rank)} ({agree} of 15 pairs in the paper's order).", ""]
    with open(os.path.join(args.out, "prediction.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    if args.validation:
        splice(args.validation, cal, lines)
    print("\n".join(lines))


BEGIN, END = "<!-- twin:begin (scripts/calibrate_twin.py predict writes this section) -->", "<!-- twin:end -->"


def splice(path, cal, lines):
    """Writes the calibration and the prediction into `path` between the
    twin markers (appended with them the first time)."""
    fitted = cal["fitted"]
    res = cal["residuals"]
    body = [
        BEGIN,
        "",
        "## What the twin predicts and what it does not",
        "",
        f"Calibrated on the NMPC alone ({cal['seeds']} seeds, {cal['evaluations']} evaluations of `aros-agent compare`): "
        + ", ".join(f"`{k}` = {v}" for k, v in fitted.items())
        + f"; cost {cal['default_cost']:.3f} at the defaults → {cal['fitted_cost']:.3f}. "
        + "Relative residuals of the NMPC row after the fit: "
        + ", ".join(f"{k} {100 * v:+.0f} %" for k, v in res.items())
        + ". Reproduce with `python3 scripts/calibrate_twin.py fit` and `python3 scripts/calibrate_twin.py predict --validation docs/validation.md`.",
        "",
        *lines,
        END,
    ]
    text = open(path).read() if os.path.exists(path) else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        text = head + "\n".join(body) + tail
    else:
        text = text.rstrip("\n") + "\n\n" + "\n".join(body) + "\n"
    with open(path, "w") as f:
        f.write(text)


# The sensitivity sweep: ground kinds, and GNSS from good RTK to a receiver
# that keeps dropping to float (and, from float, to no fix).
SWEEP = [
    ("firm", "firm", {}),
    ("soft", "soft", {}),
    ("snowmelt", "snowmelt", {}),
    ("RTK, steady", "soft", {"gnss_fixed_sigma": 0.007, "gnss_fixed_mean_s": 3000}),
    ("RTK, noisy (5 cm)", "soft", {"gnss_fixed_sigma": 0.05}),
    ("float-prone (fix lasts 30 s)", "soft", {"gnss_fixed_mean_s": 30}),
    ("outages (20 s every 2 min)", "soft", {"gnss_outage_s": 20, "gnss_outage_every_s": 120}),
]


def sweep(args):
    """How the ranking by RMSE sum moves with the ground and the GNSS: the
    paper-faithful controllers in each condition (on top of the calibrated
    world when there is one), `--seeds` seeds; writes sweep.json and an SVG
    bump chart (rank per condition, one line per controller)."""
    cal_path = os.path.join(args.out, "calibration.json")
    base = json.load(open(cal_path))["fitted"] if os.path.exists(cal_path) else {}
    rows = []
    for label, terrain, extra in SWEEP:
        d = {**base, **extra}
        cmd = [args.agent, "compare", "--controllers", ",".join(CONTROLLERS), "--seeds", str(args.seeds), "--json", "--variant", "paper", "--terrain", terrain, "--disturbance", json.dumps(d)]
        doc = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        sums = {c: doc["controllers"][c]["rmse"]["sum"] for c in CONTROLLERS}
        rows.append({"condition": label, "terrain": terrain, "disturbance": d, "rmse_sum": sums, "ranking": rank(sums)})
        print(f"{label:32s} " + " < ".join(c.upper() for c in rank(sums)), file=sys.stderr)
    with open(os.path.join(args.out, "sweep.json"), "w") as f:
        json.dump({"seeds": args.seeds, "variant": "paper", "rows": rows}, f, indent=2)
    colors = {"pd": "#1f77b4", "clf": "#ff7f0e", "smc": "#2ca02c", "nmpc": "#d62728", "tbnmpc": "#9467bd", "mpsmc": "#8c564b"}
    w, h, left, top, dx, dy = 900, 360, 150, 60, 130, 45
    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="#fff"/>',
           f'<text x="{w / 2}" y="20" text-anchor="middle" font-weight="bold">Ranking by RMSE sum (1 = best), paper-faithful controllers, {args.seeds} seeds per condition</text>']
    for i, r in enumerate(rows):
        x = left + i * dx
        for j, part in enumerate(r["condition"].split(", ")):
            svg.append(f'<text x="{x}" y="{top - 22 + 14 * j}" text-anchor="middle">{part}</text>')
    for k in range(6):
        svg.append(f'<text x="{left - 60}" y="{top + 20 + k * dy + 4}" text-anchor="end">{k + 1}</text>')
    for c in CONTROLLERS:
        pts = [(left + i * dx, top + 20 + r["ranking"].index(c) * dy) for i, r in enumerate(rows)]
        svg.append(f'<polyline fill="none" stroke="{colors[c]}" stroke-width="3" points="{" ".join(f"{x},{y}" for x, y in pts)}"/>')
        for (x, y), r in zip(pts, rows):
            svg.append(f'<circle cx="{x}" cy="{y}" r="5" fill="{colors[c]}"><title>{c.upper()} {r["condition"]}: RMSE sum {r["rmse_sum"][c]:.4f}</title></circle>')
        x, y = pts[0]
        svg.append(f'<text x="{x - 12}" y="{y + 4}" text-anchor="end" fill="{colors[c]}" font-weight="bold">{c.upper()}</text>')
    svg.append("</svg>")
    with open(os.path.join(args.svg or os.path.join(args.out, "sensitivity.svg")), "w") as f:
        f.write("\n".join(svg) + "\n")


GEOMETRIES = [
    # Today's: 0.5 m/s in both turns (ω_r 0.5 and 0.31 rad/s); derived:
    # ω_r 0.5 rad/s in both (0.5 and 0.8 m/s). See docs/validation.md.
    ("same speed", {}),
    ("same yaw rate", {"turn_speed": 1.0, "max_yaw_rate": 0.5}),
]


def write_table(path, mode, lines):
    """Replaces what stands between the `mode` markers of `path` (a mode's
    table in docs/validation.md) with `lines`; a file without them is left
    as it is."""
    b, e = f"<!-- {mode}:begin (scripts/calibrate_twin.py {mode} writes this table) -->", f"<!-- {mode}:end -->"
    text = open(path).read()
    if b in text and e in text:
        head, rest = text.split(b, 1)
        open(path, "w").write(head + b + "\n" + "\n".join(lines) + "\n" + e + rest.split(e, 1)[1])


def tturn(args):
    """The T-turn analysis under today's and the derived turn geometry, the
    paper-faithful controllers in the calibrated world; writes tturn.json,
    and with `--validation` the table between the tturn markers."""
    cal = json.load(open(os.path.join(args.out, "calibration.json")))["fitted"]
    docs = []
    for label, spec in GEOMETRIES:
        cmd = [args.agent, "compare", "--seeds", str(args.seeds), "--json", "--variant", "paper", "--disturbance", json.dumps(cal), "--path-spec", json.dumps(spec)]
        docs.append(json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout))
    with open(os.path.join(args.out, "tturn.json"), "w") as f:
        json.dump({"seeds": args.seeds, "geometries": [g[0] for g in GEOMETRIES], "results": docs}, f, indent=2)
    lines = [f"T-turn RMSE sums, paper variants, calibrated world, {args.seeds} seeds (mean ± σ of the change):", "",
             "| controller | paper: large worse by | " + " | ".join(f"{g[0]}: small / large, change" for g in GEOMETRIES) + " |", "|---|---|" + "---|" * len(GEOMETRIES)]
    for c in CONTROLLERS:
        cells = []
        for d in docs:
            m = d["controllers"][c]
            cells.append(f"{m['tturn']['small']:.3f} / {m['tturn']['large']:.3f}, {m['tturn']['change_pct']:+.1f} ± {m['std']['tturn']['change_pct']:.1f} %")
        lines.append(f"| {c.upper()} | {PAPER_TTURN[c]:+.1f} % | " + " | ".join(cells) + " |")
    if args.validation:
        write_table(args.validation, "tturn", lines)
    print("\n".join(lines))


def segments(args):
    """Where each paper-faithful controller's error accrues, in the
    calibrated world: Table 2 (against the estimate) on the straight lanes
    and on the T-turns apart, and the share of each squared error that
    accrues in the turns (`metrics.by_segment`), mean over `--seeds` seeds
    of `aros-agent compare`; writes segments.json and, with `--validation`,
    the table between the segments markers."""
    cal = json.load(open(os.path.join(args.out, "calibration.json")))["fitted"]
    cmd = [args.agent, "compare", "--controllers", ",".join(CONTROLLERS), "--seeds", str(args.seeds), "--json", "--variant", "paper", "--disturbance", json.dumps(cal)]
    doc = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    rows = {}
    for c in CONTROLLERS:
        r = doc["controllers"][c]["by_segment"]
        rows[c] = {
            "turn_time": r["turn_time"],
            **{f"{k}_{part}": r[part][k] for k in ("x", "y", "theta", "omega") for part in ("straight", "turns")},
            **{f"{k}_turn_share": r["turn_share"][i] for i, k in enumerate(("x", "y", "theta", "v", "omega"))},
        }
    with open(os.path.join(args.out, "segments.json"), "w") as f:
        json.dump({"seeds": args.seeds, "variant": "paper", "world": cal, "controllers": rows}, f, indent=2)
    lines = [f"Table 2 on the lanes and on the T-turns apart, paper variants, calibrated world, {args.seeds} seeds (the paper gives only the whole trial):", "",
             "| controller | paper θ | θ lanes / turns [rad] | θ² in turns | paper x | x lanes / turns [m] | x² in turns | ω lanes / turns [rad/s] | ω² in turns |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in CONTROLLERS:
        r = rows[c]
        lines.append(f"| {c.upper()} | {PAPER_RMSE[c][2]:.4f} | {r['theta_straight']:.4f} / {r['theta_turns']:.4f} | {100 * r['theta_turn_share']:.0f} % | "
                     f"{PAPER_RMSE[c][0]:.4f} | {r['x_straight']:.4f} / {r['x_turns']:.4f} | {100 * r['x_turn_share']:.0f} % | "
                     f"{r['omega_straight']:.4f} / {r['omega_turns']:.4f} | {100 * r['omega_turn_share']:.0f} % |")
    lines.append("")
    lines.append(f"The turns are {100 * rows['nmpc']['turn_time']:.0f} % of the trial's samples.")
    if args.validation:
        write_table(args.validation, "segments", lines)
    print("\n".join(lines))


def clf_identity(path, k_x):
    """Eq. (17) in a trial's CSV (`aros-agent trial --out`): the body-frame
    along-track error x_e, the cross-track error y_e, the v RMSE, and the RMS
    of K_x x_e, which Eq. (17) says the v RMSE equals up to v_r (cos th_e - 1)
    and the limits."""
    import csv
    n, sa, sc, sv = 0, 0.0, 0.0, 0.0
    for r in csv.DictReader(open(path)):
        ex, ey = float(r["x_ref"]) - float(r["x_est"]), float(r["y_ref"]) - float(r["y_est"])
        th = float(r["theta_est"])
        along, across = math.cos(th) * ex + math.sin(th) * ey, -math.sin(th) * ex + math.cos(th) * ey
        n, sa, sc, sv = n + 1, sa + along * along, sc + across * across, sv + (float(r["v_cmd"]) - float(r["v_ref"])) ** 2
    return {"along": math.sqrt(sa / n), "across": math.sqrt(sc / n), "v_rmse": math.sqrt(sv / n), "kx_along": k_x * math.sqrt(sa / n)}


def shifted_pose_rmse(path, shift):
    """RMSE of x, y, theta in a trial's CSV (`aros-agent trial --out`, one
    row per 40 ms tick) with each estimate compared to the reference `shift`
    ticks away (negative: an earlier reference)."""
    import csv
    rows = list(csv.DictReader(open(path)))
    est = [(float(r["x_est"]), float(r["y_est"]), float(r["theta_est"])) for r in rows]
    ref = [(float(r["x_ref"]), float(r["y_ref"]), float(r["theta_ref"])) for r in rows]
    n, sx, sy, st = 0, 0.0, 0.0, 0.0
    for i in range(max(0, -shift), min(len(rows), len(rows) - shift)):
        (xe, ye, te), (xr, yr, tr) = est[i], ref[i + shift]
        d = math.atan2(math.sin(tr - te), math.cos(tr - te))
        n, sx, sy, st = n + 1, sx + (xr - xe) ** 2, sy + (yr - ye) ** 2, st + d * d
    return {"x": math.sqrt(sx / n), "y": math.sqrt(sy / n), "theta": math.sqrt(st / n)}


# Time offsets between the logged reference and the logged pose, in 40 ms ticks.
OFFSET_TICKS = (0, -2, -4, -6)


def causes(args):
    """Experiments on the gaps the prediction leaves: the paper's CLF x
    RMSE, the NMPC's heading error on the lanes, and the absolute level
    (position error with little heading error). Writes causes.json and,
    with `--validation`, the table between the causes markers.

    1. Eq. (17) in the paper's own CLF row: v - v_r = v_r (cos th_e - 1) +
       K_x x_e, so the v RMSE bounds the along-track error; checked on our
       CLF trials first.
    2. World knobs the fit did not use (actuator lag, command transport
       delay) on the CLF and the NMPC: does any make the CLF's x error grow
       faster than the NMPC's, as in the paper (x ratio 2.68)?
    3. The CLF's lateral gain K_y below Table 1's (the paper says its field
       CLF was retuned, without the values): the direction of its row.
    4. The NMPC's lane heading error by plant and ground.
    5. A time offset between the logged reference and the logged pose: the
       six controllers' x, y, theta RMSE against a reference 0-0.24 s
       earlier. Does one offset give our rows the paper's shape (position
       error with little heading error)?
    """
    cal = json.load(open(os.path.join(args.out, "calibration.json")))["fitted"]
    seeds = list(range(1, args.seeds + 1))
    doc = {"seeds": args.seeds, "world": cal}
    mean = lambda xs: sum(xs) / len(xs)
    # 1 and 3: CLF trials with gains overridden.
    clf = []
    tmp = os.path.join(args.out, "causes-tmp")
    for k_y in (0.7, 0.3, 0.15, 0.07):
        ms, ids = [], []
        for s in seeds:
            out = os.path.join(tmp, f"ky{k_y}-s{s}")
            cmd = [args.agent, "trial", "--controller", "clf", "--seed", str(s), "--json", "--variant", "paper", "--params", json.dumps({"k_y": k_y}),
                   "--disturbance", json.dumps(cal), "--out", out]
            ms.append(json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)["controllers"]["clf"])
            ids.append(clf_identity(os.path.join(out, f"clf_seed{s}.csv"), 1.0))
        clf.append({"k_y": k_y, **{k: mean([m["rmse"][k] for m in ms]) for k in STATES},
                    **{k: mean([i[k] for i in ids]) for k in ("along", "across", "v_rmse", "kx_along")}})
        log(f"  CLF K_y {k_y}: {clf[-1]}")
    subprocess.run(["rm", "-rf", tmp], check=True)
    doc["clf_gain"] = clf
    # 2: world knobs, CLF against NMPC.
    world = []
    for label, extra in (("fitted world", {}), ("actuator lag x3 (tau 0.45 s)", {"actuator_lag": 3.0}), ("actuator lag x6 (tau 0.9 s)", {"actuator_lag": 6.0}),
                         ("command delay 0.1 s", {"command_delay_s": 0.1}), ("command delay 0.2 s", {"command_delay_s": 0.2})):
        d = run(args.agent, ["clf", "nmpc"], args.seeds, {**cal, **extra}, "paper")
        world.append({"condition": label, "disturbance": {**cal, **extra},
                      **{f"{c}_{k}": d["controllers"][c]["rmse"][k] for c in ("clf", "nmpc") for k in ("x", "y", "theta", "sum")}})
        log(f"  {label}: {world[-1]}")
    doc["world"] = world
    # 4: the NMPC on the lanes by plant and ground.
    lanes = []
    for plant in ("dynamic", "icr"):
        for terrain in ("soft", "firm"):
            cmd = [args.agent, "compare", "--controllers", "nmpc", "--seeds", str(args.seeds), "--json", "--variant", "paper", "--plant", plant, "--terrain", terrain,
                   "--disturbance", json.dumps(cal)]
            m = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)["controllers"]["nmpc"]
            lanes.append({"plant": plant, "terrain": terrain, "theta": m["rmse"]["theta"], "theta_lanes": m["by_segment"]["straight"]["theta"],
                          "theta_turns": m["by_segment"]["turns"]["theta"], "y_lanes": m["by_segment"]["straight"]["y"]})
            log(f"  NMPC {plant} {terrain}: {lanes[-1]}")
    doc["nmpc_lanes"] = lanes
    # 5: a time offset between the logged reference and pose, all six.
    offsets = {}
    for c in CONTROLLERS:
        per_seed, vw = [], []
        for s in seeds:
            out = os.path.join(tmp, f"{c}-s{s}")
            cmd = [args.agent, "trial", "--controller", c, "--seed", str(s), "--json", "--variant", "paper", "--disturbance", json.dumps(cal), "--out", out]
            m = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)["controllers"][c]
            vw.append(m["rmse"]["v"] + m["rmse"]["omega"])
            per_seed.append({k: shifted_pose_rmse(os.path.join(out, f"{c}_seed{s}.csv"), k) for k in OFFSET_TICKS})
        offsets[c] = {f"{k * 0.04:+.2f}": {st: mean([p[k][st] for p in per_seed]) for st in ("x", "y", "theta")} for k in OFFSET_TICKS}
        for o in offsets[c].values():
            o["sum"] = o["x"] + o["y"] + o["theta"] + mean(vw)
        log(f"  offsets {c}: {offsets[c]}")
    subprocess.run(["rm", "-rf", tmp], check=True)
    doc["offsets"] = offsets
    with open(os.path.join(args.out, "causes.json"), "w") as f:
        json.dump(doc, f, indent=2)
    px, pv, py = PAPER_RMSE["clf"][0], PAPER_RMSE["clf"][3], PAPER_RMSE["clf"][1]
    pos = math.hypot(px, py)
    base = clf[0]
    lines = [f"Experiments on the gaps the prediction leaves, paper variants, calibrated world, {args.seeds} seeds (`python3 scripts/calibrate_twin.py causes`).", "",
             f"**1. Eq. (17) in the CLF's row.** v − v_r = v_r (cos θ_e − 1) + K_x x_e, so with K_x = 1 the v RMSE is the RMS of the body-frame along-track error x_e, "
             f"up to v_r θ_e²/2 and the limits. On our CLF trials: v RMSE {base['v_rmse']:.4f} against K_x·RMS(x_e) {base['kx_along']:.4f}. "
             f"In the paper's row the v RMSE is {pv:.4f}, so its along-track error is about {pv:.3f} m, and of its position RMS √(x² + y²) = {pos:.3f} m at least "
             f"{math.sqrt(max(pos ** 2 - (pv * 1.2) ** 2, 0)):.3f} m is cross-track (allowing 20 % for the limits). Ours: along {base['along']:.3f} m, across {base['across']:.3f} m.", "",
             "**2. World knobs the fit did not use**, CLF against NMPC (the paper's x ratio CLF/NMPC is %.2f):" % (px / PAPER_RMSE["nmpc"][0]), "",
             "| condition | CLF x | NMPC x | x ratio | CLF sum | NMPC sum |", "|---|---|---|---|---|---|"]
    for w in world:
        lines.append(f"| {w['condition']} | {w['clf_x']:.4f} | {w['nmpc_x']:.4f} | {w['clf_x'] / w['nmpc_x']:.2f} | {w['clf_sum']:.4f} | {w['nmpc_sum']:.4f} |")
    lines += ["", "**3. The CLF's lateral gain** (Table 1: K_y = 0.7; paper row: x %.4f, y %.4f, θ %.4f, v %.4f, ω %.4f):" % tuple(PAPER_RMSE["clf"][:5]), "",
              "| K_y | x | y | θ | v | ω | along-track | cross-track |", "|---|---|---|---|---|---|---|---|"]
    for c in clf:
        lines.append(f"| {c['k_y']} | {c['x']:.4f} | {c['y']:.4f} | {c['theta']:.4f} | {c['v']:.4f} | {c['omega']:.4f} | {c['along']:.4f} | {c['across']:.4f} |")
    lines += ["", "**4. The NMPC's heading error on the lanes** by plant and ground (paper, whole trial: θ %.4f):" % PAPER_RMSE["nmpc"][2], "",
              "| plant | ground | θ whole | θ lanes | θ turns | y lanes |", "|---|---|---|---|---|---|"]
    for l in lanes:
        lines.append(f"| {l['plant']} | {l['terrain']} | {l['theta']:.4f} | {l['theta_lanes']:.4f} | {l['theta_turns']:.4f} | {l['y_lanes']:.4f} |")
    per_m = lambda x, y, th: th / math.hypot(x, y)
    keys = [f"{k * 0.04:+.2f}" for k in OFFSET_TICKS]
    lines += ["", "**5. A time offset between the logged reference and pose**: x, y, θ RMSE of the same trials against the reference 0–0.24 s earlier "
              "(x / θ / θ per metre of √(x² + y²); v and ω unchanged):", "",
              "| controller | paper | " + " | ".join(f"{k} s" for k in keys) + " |", "|---|---|" + "---|" * len(keys)]
    for c in CONTROLLERS:
        px, py, pt = PAPER_RMSE[c][:3]
        cells = [f"{o['x']:.3f} / {o['theta']:.3f} / {per_m(o['x'], o['y'], o['theta']):.2f}" for o in (offsets[c][k] for k in keys)]
        lines.append(f"| {c.upper()} | {px:.3f} / {pt:.3f} / {per_m(px, py, pt):.2f} | " + " | ".join(cells) + " |")
    paper_rank = rank({c: PAPER_RMSE[c][5] for c in CONTROLLERS})
    ranks = [rank({c: offsets[c][k]["sum"] for c in CONTROLLERS}) for k in keys]
    lines.append("| ranking (pairs in the paper's order of 15) | " + " < ".join(c.upper() for c in paper_rank) + " | "
                 + " | ".join(f"{' < '.join(c.upper() for c in r)} ({pairs_in_order(paper_rank, r)})" for r in ranks) + " |")
    if args.validation:
        write_table(args.validation, "causes", lines)
    print("\n".join(lines))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["fit", "predict", "sweep", "tturn", "segments", "causes"])
    p.add_argument("--agent", default="target/release/aros-agent")
    p.add_argument("--out", default="docs/twin")
    p.add_argument("--seeds", type=int, default=None, help="fit: 3, predict: 10")
    p.add_argument("--max-evals", type=int, default=60)
    p.add_argument("--svg", default=None, help="sweep: where the SVG goes (default OUT/sensitivity.svg)")
    p.add_argument("--validation", default=None, help="predict: also write the section into this Markdown file (docs/validation.md)")
    args = p.parse_args()
    if args.seeds is None:
        args.seeds = {"fit": 3, "predict": 10, "sweep": 3, "tturn": 10, "segments": 3, "causes": 3}[args.mode]
    if not math.isfinite(args.seeds) or args.seeds < 1:
        sys.exit("--seeds must be at least 1")
    {"fit": fit, "predict": predict, "sweep": sweep, "tturn": tturn, "segments": segments, "causes": causes}[args.mode](args)


if __name__ == "__main__":
    main()
