#!/usr/bin/env python3
"""Independent peer for the gateway's LMI layer: solve an exported LMI problem with cvxpy.

Reads problems in the neutral format `ftc-gateway/lmi-problem` v1 (written by
`Problem::to_json()` in gateway/src/lmi/export.rs), rebuilds each one in cvxpy with the
coordinate vector x as one cvxpy Variable and every constraint as its affine form
F(x) = F0 + sum_k x_k F_k, and solves it with CLARABEL (interior point) and SCS (first
order). Nothing is shared with the Rust code except the JSON file.

Usage:
    solve_lmi.py --out RESULT.json PROBLEM.json [PROBLEM.json ...] [--solvers CLARABEL,SCS]

RESULT.json maps each input's file stem to
    {"name": ..., "n": ..., "CLARABEL": {"status", "objective", "x", "solve_time_s",
     "solver_time_s", "iterations", "min_slack"}, "SCS": {...}}
(solve_time_s: the whole prob.solve, cvxpy's compilation included; solver_time_s and
iterations: the solver's own, from cvxpy's SolverStats)
(status "solver_error" with a "message" when cvxpy raised SolverError; solve_time_s is then
the time of the failed attempt)
where objective = c.x + constant at the returned x (null if the solve failed), and
min_slack is the smallest constraint slack at x (lambda_min(-F) - margin for "negative"
LMIs, lambda_min(F) - margin for "positive" ones, -|Ax - b|_inf for equalities).
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import scipy.sparse as sp

import cvxpy as cp

FORMAT = "ftc-gateway/lmi-problem"


def lmi_matrices(con, n):
    """Sparse M (d*d x n) and dense f0 (d*d) with vec(F(x)) = M x + f0 (column-major)."""
    d = con["size"]
    rows, cols, vals = [], [], []
    F = con["F"]
    for k, i, j, v in zip(F["k"], F["i"], F["j"], F["v"]):
        rows.append(i + j * d)
        cols.append(k)
        vals.append(v)
        if i != j:
            rows.append(j + i * d)
            cols.append(k)
            vals.append(v)
    M = sp.csr_matrix((vals, (rows, cols)), shape=(d * d, n))
    f0 = np.zeros(d * d)
    F0 = con["F0"]
    for i, j, v in zip(F0["i"], F0["j"], F0["v"]):
        f0[i + j * d] += v
        if i != j:
            f0[j + i * d] += v
    return M, f0


def build(problem):
    if problem.get("format") != FORMAT or problem.get("version") != 1:
        raise ValueError(f"not a {FORMAT} v1 file: {problem.get('format')!r}")
    n = problem["n"]
    x = cp.Variable(n)
    constraints = []
    checks = []  # callables x -> slack, for our own check at the returned point
    for con in problem["constraints"]:
        kind = con["kind"]
        if kind == "lmi":
            d = con["size"]
            M, f0 = lmi_matrices(con, n)
            Fx = cp.reshape(M @ x + f0, (d, d), order="F")
            G = -Fx if con["sense"] == "negative" else Fx
            constraints.append(G - con["margin"] * np.eye(d) >> 0)

            def slack(xv, M=M, f0=f0, d=d, con=con):
                F = (M @ xv + f0).reshape((d, d), order="F")
                G = -F if con["sense"] == "negative" else F
                G = 0.5 * (G + G.T)
                return float(np.linalg.eigvalsh(G).min() - con["margin"])

            checks.append(slack)
        elif kind == "equality":
            A = sp.csr_matrix(
                (con["A"]["v"], (con["A"]["row"], con["A"]["k"])), shape=(con["rows"], n)
            )
            b = np.asarray(con["b"], dtype=float)
            constraints.append(A @ x == b)
            checks.append(lambda xv, A=A, b=b: -float(np.abs(A @ xv - b).max(initial=0.0)))
        elif kind == "scalar":
            a = np.zeros(n)
            for k, v in zip(con["k"], con["a"]):
                a[k] += v
            e = a @ x + con["a0"]
            if con["sense"] == "less_eq":
                constraints.append(e <= con["rhs"])
                checks.append(lambda xv, a=a, con=con: float(con["rhs"] - (a @ xv + con["a0"])))
            else:
                constraints.append(e >= con["rhs"])
                checks.append(lambda xv, a=a, con=con: float(a @ xv + con["a0"] - con["rhs"]))
        else:
            raise ValueError(f"unknown constraint kind {kind!r}")
    c = np.asarray(problem["objective"]["c"], dtype=float)
    const = float(problem["objective"]["constant"])
    expr = c @ x + const
    if problem["objective"]["sense"] == "maximize":
        objective = cp.Maximize(expr)
    else:
        objective = cp.Minimize(expr)
    return cp.Problem(objective, constraints), x, c, const, checks


SOLVER_OPTIONS = {
    # Same tolerances as the Rust side's defaults.
    "CLARABEL": dict(tol_gap_abs=1e-8, tol_gap_rel=1e-8, tol_feas=1e-8, max_iter=200),
    # First order. Tighter eps or more iterations mostly cost time here: on these SDPs SCS
    # reaches ~1e-8 on small well-scaled BRLs but only ~1e-3..1e-2 on the (ill-conditioned)
    # syntheses, and fails on badly scaled data such as the book's observer with |L| ~ 5e5.
    "SCS": dict(eps_abs=1e-7, eps_rel=1e-7, max_iters=50000),
}


def solve_one(problem, solver):
    prob, x, c, const, checks = build(problem)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=solver, verbose=False, **SOLVER_OPTIONS.get(solver, {}))
        status = prob.status
    except cp.error.SolverError as e:
        # The failed attempt took time too (e.g. Clarabel's InsufficientProgress, which cvxpy
        # raises as SolverError): report it, so a timing sum counts it.
        return {
            "status": "solver_error",
            "message": str(e),
            "objective": None,
            "x": None,
            "solve_time_s": time.perf_counter() - t0,
        }
    elapsed = time.perf_counter() - t0
    if x.value is None:
        return {"status": status, "objective": None, "x": None, "solve_time_s": elapsed}
    xv = np.asarray(x.value, dtype=float)
    return {
        "status": status,
        "objective": float(c @ xv + const),
        "cvxpy_value": float(prob.value),
        "x": xv.tolist(),
        "solve_time_s": elapsed,
        # the solver's own share of it, and its iterations (cvxpy's SolverStats)
        "solver_time_s": prob.solver_stats.solve_time,
        "iterations": prob.solver_stats.num_iters,
        "min_slack": min((f(xv) for f in checks), default=0.0),
    }


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--solvers", default="CLARABEL,SCS")
    args = ap.parse_args(argv)
    solvers = [s for s in args.solvers.split(",") if s]
    missing = [s for s in solvers if s not in cp.installed_solvers()]
    if missing:
        print(f"solve_lmi.py: solvers not installed in cvxpy: {missing}", file=sys.stderr)
        return 2
    results = {}
    for path in args.problems:
        with open(path) as f:
            problem = json.load(f)
        stem = os.path.splitext(os.path.basename(path))[0]
        entry = {"name": problem["name"], "n": problem["n"]}
        for s in solvers:
            entry[s] = solve_one(problem, s)
        results[stem] = entry
    with open(args.out, "w") as f:
        json.dump(results, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
