#!/usr/bin/env python3
"""Independent peer for the gateway's H-infinity certificate (numpy/scipy only).

For each system (A, B, C, D) it computes ||G||_inf of G(s) = C (sI - A)^-1 B + D by
1. a dense logarithmic frequency sweep (default 4000 points, 1e-5 .. 1e7 rad/s, plus
   omega = 0 and infinity) with dense complex solves and numpy SVDs, refined by
   golden-section search in log(omega) around the best grid point; then
2. plain bisection on gamma (Boyd, Balakrishnan & Kabamba 1989) with the Hamiltonian
   H = [A + B R^-1 D'C, B R^-1 B'; -C'(I + D R^-1 D')C, -(A + B R^-1 D'C)'],
   R = gamma^2 I - D'D, whose eigenvalues (scipy.linalg.eigvals, LAPACK dgeev with
   balancing) are tested for imaginary ones: |Re| <= 1e-8 (1 + |lambda|), each candidate
   confirmed by sigma_max(G(j Im lambda)) >= gamma (1 - 1e-7), which removes spurious
   candidates. The bracket starts at [sweep peak, ...] and is bisected to 1e-11 relative.
This differs from the Rust implementation (Bruinsma-Steinbuch level update, Hessenberg
evaluation, nalgebra Schur, different Hamiltonian scaling).

Usage: hinf.py IN.json OUT.json
    IN  = {"systems": [{"name", "A", "B", "C", "D"}, ...]}, each matrix as
          {"rows", "cols", "data": row-major list};
    OUT = {"results": [{"name", "stable", "max_real_eig", "hinf", "hinf_lower",
          "hinf_upper", "sweep", "peak_frequency_rad_s"}, ...]}.
"""

import json
import math
import sys

import numpy as np
import scipy.linalg as la


def sigma_max(A, B, C, D, w):
    n = A.shape[0]
    if math.isinf(w):
        G = D.astype(complex)
    else:
        X = np.linalg.solve(1j * w * np.eye(n) - A, B.astype(complex))
        G = C @ X + D
    if G.size == 0:
        return 0.0
    return float(np.linalg.svd(G, compute_uv=False)[0])


def sweep(A, B, C, D, points=4000, lo=1e-5, hi=1e7):
    ws = np.logspace(math.log10(lo), math.log10(hi), points)
    vals = np.array([sigma_max(A, B, C, D, w) for w in ws])
    k = int(np.argmax(vals))
    best, wbest = float(vals[k]), float(ws[k])
    a, b = math.log(ws[max(k - 1, 0)]), math.log(ws[min(k + 1, points - 1)])
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    f = lambda lw: sigma_max(A, B, C, D, math.exp(lw))
    c, d = b - phi * (b - a), a + phi * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(300):
        if b - a < 1e-13:
            break
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - phi * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + phi * (b - a)
            fd = f(d)
    for lw, v in ((c, fc), (d, fd)):
        if v > best:
            best, wbest = v, math.exp(lw)
    for w in (0.0, math.inf):
        v = sigma_max(A, B, C, D, w)
        if v > best:
            best, wbest = v, w
    return best, wbest


def crosses(A, B, C, D, gamma):
    """True if gamma is a singular value of G(j w) for some real w (gamma <= ||G||)."""
    n, m = B.shape
    p = C.shape[0]
    R = gamma**2 * np.eye(m) - D.T @ D
    Ri = np.linalg.inv(R)
    Ah = A + B @ Ri @ D.T @ C
    H = np.block(
        [
            [Ah, B @ Ri @ B.T],
            [-C.T @ (np.eye(p) + D @ Ri @ D.T) @ C, -Ah.T],
        ]
    )
    ev = la.eigvals(H)
    for lam in ev:
        if abs(lam.real) <= 1e-8 * (1.0 + abs(lam)):
            if sigma_max(A, B, C, D, abs(lam.imag)) >= gamma * (1.0 - 1e-7):
                return True
    return False


def hinf(A, B, C, D):
    max_re = float(np.max(la.eigvals(A).real)) if A.size else -math.inf
    if max_re >= 0.0:
        return {"stable": False, "max_real_eig": max_re}
    s, ws = sweep(A, B, C, D)
    sd = float(np.linalg.svd(D, compute_uv=False)[0]) if D.size else 0.0
    lo = max(s, sd)
    if lo == 0.0:
        return {"stable": True, "max_real_eig": max_re, "hinf": 0.0, "hinf_lower": 0.0,
                "hinf_upper": 0.0, "sweep": 0.0, "peak_frequency_rad_s": 0.0}
    hi = lo * (1.0 + 1e-6)
    while crosses(A, B, C, D, hi):
        lo = hi
        hi *= 2.0
    while (hi - lo) > 1e-11 * lo:
        mid = 0.5 * (lo + hi)
        if crosses(A, B, C, D, mid):
            lo = mid
        else:
            hi = mid
    return {
        "stable": True,
        "max_real_eig": max_re,
        "hinf": 0.5 * (lo + hi),
        "hinf_lower": lo,
        "hinf_upper": hi,
        "sweep": s,
        "peak_frequency_rad_s": ws if math.isfinite(ws) else None,
    }


def main(argv):
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    with open(argv[0]) as f:
        data = json.load(f)
    out = []
    for sysd in data["systems"]:
        A, B, C, D = (
            np.array(sysd[k]["data"], dtype=float).reshape(sysd[k]["rows"], sysd[k]["cols"])
            for k in ("A", "B", "C", "D")
        )
        r = hinf(A, B, C, D)
        r["name"] = sysd["name"]
        out.append(r)
    with open(argv[1], "w") as f:
        json.dump({"results": out}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
