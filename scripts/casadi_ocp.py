#!/usr/bin/env python3
"""Independent check of AROS's NMPC: the same OCP in CasADi, solved by IPOPT
(and CasADi's sqpmethod + qrqp for timing).

The problem is the one `aros-agent ocp` solves (robot-agent/src/cli/ocp.rs):
multiple shooting, one RK4 step per interval, cost
    sum_k |q_k - q_r,k|^2_Q + |u_k - u_r,k|^2_R + |q_N - q_r,N|^2_P
with the heading error wrapped (atan2(sin d, cos d)), and |v| <= v_max,
|w| <= w_max. Reference headings are unwrapped next to the initial heading,
as the Rust solver does.

Commands
    fixture [--count N] [--seed S]   write problems and IPOPT solutions as JSON
                                     lines (fixtures/ocp_ipopt.jsonl)
    hard [--per-class N] [--seed S]  write the hard cold fixture (fixtures/ocp_hard.jsonl):
                                     3 weight sets x horizons 10, 20 x dt 0.2, 0.1,
                                     N problems each (default 25: 300), far from the
                                     reference (metres, heading errors up to pi,
                                     2 pi offsets), bounds often binding; each solved
                                     by IPOPT from several starts, the best kept
    bench --solver ipopt|sqpmethod   read OCP requests (JSON lines) on stdin,
                                     solve them in sequence warm-started from
                                     the previous solution shifted by one
                                     interval, print {"solver", "median_us",
                                     "p99_us", "n", "failures"} as one JSON line
    cold --agent PATH [--fixture F]  the cold benchmark: every problem of the hard
                                     fixture, per line, through `PATH ocp` (one
                                     process, wall clock per line) and through IPOPT
                                     (the nlpsol call alone), from its default guess
                                     and from the fixture's five starts, in
                                     alternating rounds; prints the per-round
                                     medians, the ratios (median over rounds of the
                                     same round's ratio) and how many answers reach
                                     the fixture's best cost
"""
import argparse
import json
import math
import random
import sys
import time

import casadi as ca


def rk4(q, u, dt):
    def f(q):
        return ca.vertcat(u[0] * ca.cos(q[2]), u[0] * ca.sin(q[2]), u[1])

    k1 = f(q)
    k2 = f(q + 0.5 * dt * k1)
    k3 = f(q + 0.5 * dt * k2)
    k4 = f(q + dt * k3)
    return q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def unwrap_near(a, near):
    return near + math.atan2(math.sin(a - near), math.cos(a - near))


class Ocp:
    """A parametric CasADi OCP for a fixed horizon, dt and solver."""

    def __init__(self, n, dt, solver, tol=1e-10):
        self.n, self.dt = n, dt
        X = ca.SX.sym("X", 3, n + 1)
        U = ca.SX.sym("U", 2, n)
        x0 = ca.SX.sym("x0", 3)
        XR = ca.SX.sym("XR", 3, n + 1)
        UR = ca.SX.sym("UR", 2, n)
        W = ca.SX.sym("W", 8)  # q(3) r(2) p(3)
        cost = 0
        g = [X[:, 0] - x0]

        def serr(x, xr, w):
            d = x - xr
            dth = ca.atan2(ca.sin(d[2]), ca.cos(d[2]))
            return w[0] * d[0] ** 2 + w[1] * d[1] ** 2 + w[2] * dth ** 2

        for k in range(n):
            cost += serr(X[:, k], XR[:, k], W[0:3])
            du = U[:, k] - UR[:, k]
            cost += W[3] * du[0] ** 2 + W[4] * du[1] ** 2
            g.append(X[:, k + 1] - rk4(X[:, k], U[:, k], dt))
        cost += serr(X[:, n], XR[:, n], W[5:8])
        w = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
        p = ca.vertcat(x0, ca.reshape(XR, -1, 1), ca.reshape(UR, -1, 1), W)
        nlp = {"x": w, "f": cost, "g": ca.vertcat(*g), "p": p}
        if solver == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": tol, "ipopt.sb": "yes",
                    # No bound relaxation: the fixture must respect |u| <= limits exactly.
                    "ipopt.bound_relax_factor": 0.0}
        else:
            opts = {"qpsol": "qrqp", "print_time": False, "print_header": False, "print_iteration": False,
                    "print_status": False, "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                    "tol_pr": 1e-8, "tol_du": 1e-8, "max_iter": 50, "error_on_fail": False}
        self.solver = ca.nlpsol("ocp", solver, nlp, opts)
        self.nx = 3 * (n + 1)

    def solve(self, req, guess=None):
        n = self.n
        x0 = req["state"]
        th = x0[2]
        xr = []
        for s in req["reference"]["states"]:
            th = unwrap_near(s[2], th)
            xr.append([s[0], s[1], th])
        ur = req["reference"]["inputs"]
        wq, wr = req["weights"]["q"], req["weights"]["r"]
        wp = req["weights"].get("p") or wq
        vmax, wmax = req["limits"]["v_max"], req["limits"]["w_max"]
        if guess is None:
            # Same initial guess as the Rust solver: clipped reference inputs, simulated.
            us = [[min(max(u[0], -vmax), vmax), min(max(u[1], -wmax), wmax)] for u in ur]
            xs = [list(x0)]
            for k in range(n):
                nxt = rk4(ca.DM(xs[-1]), ca.DM(us[k]), self.dt)
                xs.append([float(v) for v in nxt.full().ravel()])
        else:
            xs, us = guess
        w0 = [v for x in xs for v in x] + [v for u in us for v in u]
        lbx = [-ca.inf] * self.nx + [-vmax, -wmax] * n
        ubx = [ca.inf] * self.nx + [vmax, wmax] * n
        p = list(x0) + [v for x in xr for v in x] + [v for u in ur for v in u] + list(wq) + list(wr) + list(wp)
        t0 = time.perf_counter()
        sol = self.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
        us_elapsed = (time.perf_counter() - t0) * 1e6
        st = self.solver.stats()
        wv = sol["x"].full().ravel().tolist()
        xs = [wv[3 * k:3 * k + 3] for k in range(n + 1)]
        us = [wv[self.nx + 2 * k:self.nx + 2 * k + 2] for k in range(n)]
        return {"cost": float(sol["f"]), "inputs": us, "states": xs, "status": st.get("return_status", ""),
                "success": bool(st.get("success", False)), "solve_us": us_elapsed}


def trajectory(kind, t):
    """(x, y, theta, v, w) of the test trajectories (robot-agent/src/trajectories.rs)."""
    if kind == "line":
        return (0.5 * t, 0.0, 0.0, 0.5, 0.0)
    if kind == "circle":
        r, v = 2.0, 0.5
        th = v / r * t
        return (r * math.sin(th), r * (1 - math.cos(th)), th, v, v / r)
    a, w = 3.0, 0.1
    p = w * t
    dx, dy = a * w * math.cos(p), a * w * math.cos(2 * p)
    ddx, ddy = -a * w * w * math.sin(p), -2 * a * w * w * math.sin(2 * p)
    v2 = dx * dx + dy * dy
    return (a * math.sin(p), 0.5 * a * math.sin(2 * p), math.atan2(dy, dx), math.sqrt(v2), (dx * ddy - dy * ddx) / v2)


def make_problems(count, seed):
    rng = random.Random(seed)
    out = []
    for i in range(count):
        kind = ["line", "circle", "figure8"][i % 3]
        t0 = rng.uniform(0, 60)
        n, dt = (10, 0.2) if i % 4 else (rng.choice([5, 15, 20]), rng.choice([0.1, 0.2]))
        samples = [trajectory(kind, t0 + k * dt) for k in range(n + 1)]
        wraps = rng.randint(-2, 2)
        states = [[s[0], s[1], s[2] + 2 * math.pi * wraps] for s in samples]
        inputs = [[s[3], s[4]] for s in samples[:n]]
        big = i % 5 == 0
        off = (rng.uniform(-1, 1) * (2.0 if big else 0.5), rng.uniform(-1, 1) * (2.0 if big else 0.5),
               rng.uniform(-1, 1) * (1.2 if big else 0.4))
        state = [samples[0][0] + off[0], samples[0][1] + off[1], samples[0][2] + off[2] + 2 * math.pi * rng.randint(-1, 1)]
        if i % 3 == 2:
            weights = {"q": [rng.uniform(0.2, 3) for _ in range(3)], "r": [rng.uniform(0.1, 2) for _ in range(2)],
                       "p": [rng.uniform(0.2, 5) for _ in range(3)]}
        else:
            weights = {"q": [1.0, 1.0, 1.3], "r": [0.5, 0.5], "p": [1.0, 1.0, 1.3]}
        limits = {"v_max": 1.0, "w_max": 1.0} if i % 7 else {"v_max": 0.4, "w_max": 0.3}
        out.append({"horizon": n, "dt": dt, "weights": weights, "limits": limits, "state": state,
                    "reference": {"states": states, "inputs": inputs}})
    return out


WEIGHT_SETS = {
    "paper": {"q": [1.0, 1.0, 1.3], "r": [0.5, 0.5], "p": [1.0, 1.0, 1.3]},
    "heading": {"q": [2.0, 2.0, 5.0], "r": [0.1, 0.1], "p": [5.0, 5.0, 10.0]},
    "smooth": {"q": [0.5, 0.5, 0.5], "r": [2.0, 2.0], "p": [2.0, 2.0, 2.0]},
}


def make_hard(per_class, seed):
    """The hard cold problems: every class of the issue, far from the reference."""
    rng = random.Random(seed)
    out = []
    for wname, weights in WEIGHT_SETS.items():
        for n in (10, 20):
            for dt in (0.2, 0.1):
                for i in range(per_class):
                    kind = ["line", "circle", "figure8"][i % 3]
                    t0 = rng.uniform(0, 60)
                    samples = [trajectory(kind, t0 + k * dt) for k in range(n + 1)]
                    wraps = rng.randint(-2, 2)
                    states = [[s[0], s[1], s[2] + 2 * math.pi * wraps] for s in samples]
                    inputs = [[s[3], s[4]] for s in samples[:n]]
                    dist = rng.uniform(0.5, 4.0)
                    ang = rng.uniform(-math.pi, math.pi)
                    dth = rng.uniform(-math.pi, math.pi) if i % 2 == 0 else rng.uniform(-1.0, 1.0)
                    state = [samples[0][0] + dist * math.cos(ang), samples[0][1] + dist * math.sin(ang),
                             samples[0][2] + dth + 2 * math.pi * rng.randint(-1, 1)]
                    limits = [{"v_max": 1.0, "w_max": 1.0}, {"v_max": 0.6, "w_max": 0.5}, {"v_max": 0.4, "w_max": 0.3}][i % 3]
                    out.append({"class": f"{wname}/N{n}/dt{dt}", "request": {"horizon": n, "dt": dt, "weights": weights, "limits": limits,
                                "state": state, "reference": {"states": states, "inputs": inputs}}})
    return out


def starts(req, dt):
    """Initial guesses for the multi-start: the Rust solver's (clipped reference
    inputs rolled out from the state), the reference itself, standing still,
    and full turns either way followed by the reference inputs."""
    n = req["horizon"]
    vmax, wmax = req["limits"]["v_max"], req["limits"]["w_max"]
    x0 = req["state"]
    ur = req["reference"]["inputs"]
    clip = lambda u: [min(max(u[0], -vmax), vmax), min(max(u[1], -wmax), wmax)]

    def rollout(us):
        xs = [list(x0)]
        for k in range(n):
            nxt = rk4(ca.DM(xs[-1]), ca.DM(us[k]), dt)
            xs.append([float(v) for v in nxt.full().ravel()])
        return xs, us

    out = [None, rollout([[0.0, 0.0]] * n)]
    th = x0[2]
    xr = []
    for s in req["reference"]["states"]:
        th = unwrap_near(s[2], th)
        xr.append([s[0], s[1], th])
    out.append(([list(x0)] + xr[1:], [clip(u) for u in ur]))
    for sign in (1, -1):
        out.append(rollout([[0.3 * vmax, sign * wmax] if k < n // 2 else clip(ur[k]) for k in range(n)]))
    return out


def cmd_hard(args):
    solvers = {}
    for prob in make_hard(args.per_class, args.seed):
        req = prob["request"]
        key = (req["horizon"], req["dt"])
        if key not in solvers:
            solvers[key] = Ocp(req["horizon"], req["dt"], "ipopt")
        best, costs = None, []
        for guess in starts(req, req["dt"]):
            sol = solvers[key].solve(req, guess)
            ok = sol["success"] and all(abs(u[0]) <= req["limits"]["v_max"] + 1e-9 and abs(u[1]) <= req["limits"]["w_max"] + 1e-9 for u in sol["inputs"])
            costs.append(sol["cost"] if ok else None)
            if ok and (best is None or sol["cost"] < best["cost"]):
                best = sol
        if best is None:
            continue
        best.pop("solve_us")
        print(json.dumps({"class": prob["class"], "request": req, "ipopt": best, "start_costs": costs}))


def cmd_fixture(args):
    solvers = {}
    for req in make_problems(args.count, args.seed):
        key = (req["horizon"], req["dt"])
        if key not in solvers:
            solvers[key] = Ocp(req["horizon"], req["dt"], "ipopt")
        sol = solvers[key].solve(req)
        sol.pop("solve_us")
        print(json.dumps({"request": req, "ipopt": sol}))


def cmd_bench(args):
    solvers = {}
    times, failures, prev = [], 0, None
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        key = (req["horizon"], req["dt"])
        if key not in solvers:
            solvers[key] = Ocp(req["horizon"], req["dt"], args.solver, tol=1e-8)
        guess = None
        if prev is not None and len(prev["inputs"]) == req["horizon"]:
            # Warm start: previous solution shifted by one interval.
            xs = prev["states"][1:] + [prev["states"][-1]]
            us = prev["inputs"][1:] + [prev["inputs"][-1]]
            xs[0] = req["state"]
            guess = (xs, us)
        sol = solvers[key].solve(req, guess)
        failures += 0 if sol["success"] else 1
        times.append(sol["solve_us"])
        prev = sol
    times.sort()
    pick = lambda q: times[min(len(times) - 1, max(0, math.ceil(q * len(times)) - 1))] if times else float("nan")
    print(json.dumps({"solver": args.solver, "n": len(times), "median_us": pick(0.5), "p99_us": pick(0.99), "failures": failures}))


def cmd_cold(args):
    import subprocess
    rows = [json.loads(l) for l in open(args.fixture) if l.strip()]
    lines = "".join(json.dumps(r["request"]) + "\n" for r in rows)
    solvers = {}
    rounds = []
    at_best = {"aros": 0, "ipopt_default_guess": 0, "ipopt_5_starts": 0}
    reached = lambda c, best: c is not None and c <= best * (1 + 1e-6) + 1e-12
    for rnd in range(args.rounds):
        # AROS: the whole fixture through one `ocp` process, wall clock per line.
        t0 = time.perf_counter()
        out = subprocess.run([args.agent, "ocp"], input=lines, capture_output=True, text=True, check=True).stdout.splitlines()
        rust_wall = (time.perf_counter() - t0) * 1e6 / len(rows)
        sols = [json.loads(l) for l in out]
        rust_solve = sorted(o["solve_us"] for o in sols)
        # IPOPT: the nlpsol call only, from the default guess and from the five starts.
        one, five = [], []
        for row in rows:
            req = row["request"]
            key = (req["horizon"], req["dt"])
            if key not in solvers:
                solvers[key] = Ocp(req["horizon"], req["dt"], "ipopt")
            s1 = solvers[key].solve(req)
            one.append(s1["solve_us"])
            s5 = [solvers[key].solve(req, g) for g in starts(req, req["dt"])]
            five.append(sum(x["solve_us"] for x in s5))
            if rnd == 0:
                best = row["ipopt"]["cost"]
                at_best["ipopt_default_guess"] += reached(s1["cost"] if s1["success"] else None, best)
                at_best["ipopt_5_starts"] += reached(min((x["cost"] for x in s5 if x["success"]), default=None), best)
        if rnd == 0:
            at_best["aros"] = sum(reached(o.get("cost"), r["ipopt"]["cost"]) for o, r in zip(sols, rows))
        mean = lambda t: sum(t) / len(t)
        rounds.append({"aros_wall_per_line_us": rust_wall, "aros_solve_median_us": rust_solve[len(rust_solve) // 2], "aros_solve_mean_us": mean(rust_solve),
                       "ipopt_default_mean_us": mean(one), "ipopt_default_median_us": sorted(one)[len(one) // 2],
                       "ipopt_5_starts_mean_us": mean(five), "ipopt_5_starts_median_us": sorted(five)[len(five) // 2]})
        print(json.dumps(rounds[-1]), file=sys.stderr)
    med = lambda k: sorted(r[k] for r in rounds)[len(rounds) // 2]
    ratio = lambda peer: sorted(r[peer] / r["aros_wall_per_line_us"] for r in rounds)[len(rounds) // 2]
    print(json.dumps({"problems": len(rows), "rounds": len(rounds), **{k: med(k) for k in rounds[0]},
                      "ratio_vs_ipopt_default_guess": ratio("ipopt_default_mean_us"), "ratio_vs_ipopt_5_starts": ratio("ipopt_5_starts_mean_us"),
                      "at_best_cost": at_best}, indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fixture")
    f.add_argument("--count", type=int, default=60)
    f.add_argument("--seed", type=int, default=20230113)
    h = sub.add_parser("hard")
    h.add_argument("--per-class", type=int, default=25)
    h.add_argument("--seed", type=int, default=20261215)
    b = sub.add_parser("bench")
    b.add_argument("--solver", choices=["ipopt", "sqpmethod"], default="ipopt")
    c = sub.add_parser("cold")
    c.add_argument("--agent", required=True)
    c.add_argument("--fixture", default="fixtures/ocp_hard.jsonl")
    c.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    {"fixture": cmd_fixture, "hard": cmd_hard, "bench": cmd_bench, "cold": cmd_cold}[args.cmd](args)


if __name__ == "__main__":
    main()
