"""Random MIMO systems in innovations form: does the default l/AIC search find the order, and
how far is its one-step error from the true Kalman predictor's?

    python benchmarks/random_mimo.py                          # the defaults
    python benchmarks/random_mimo.py --logdet-stop 0          # the paper's literal rule (a)
    python benchmarks/random_mimo.py --scale 1000             # the same systems, large units

Six systems (seeds 0-5, orders 3, 4, 5, 6, 3, 4), m = 2 ternary inputs, q = 2 outputs:
x(t+1) = A x + B u + K e, y = C x + D u + e, e ~ N(0, sigma^2 I), eigenvalues of A random
in +-[0.2, 0.9], K random with A - K C stable (so the Kalman predictor is the model itself).
Outputs multiplied by ``--scale`` (default 0.01: small-valued outputs). 20,000 samples
identify; a second record of 20,000 samples (other noise) validates. The true predictor runs
from the true x(0) = 0, so its one-step error is exactly e. Reported per system: chosen l, n,
the ratio of the one-step mean squared error (mean over outputs) to the Kalman predictor's,
and the free-run fit % (simulation from the inputs) of the model and of the true system.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vslearn.sysid import CVASearch, fit_percent
from vslearn.sysid.synthetic import random_system

ORDERS = (3, 4, 5, 6, 3, 4)


def innovations_system(n: int, seed: int, m: int = 2, q: int = 2):
    """(A, B, C, D, K) with A stable and A - K C stable (|eig| <= 0.9)."""
    system = random_system(n, m, q, seed)
    rng = np.random.default_rng(seed + 1000)
    K = rng.normal(size=(n, q)) * 0.5
    for _ in range(100):
        if np.max(np.abs(np.linalg.eigvals(system.A - K @ system.C))) <= 0.9:
            break
        K = 0.8 * K
    D = rng.normal(size=(q, m)) * 0.3
    return system.A, system.B, system.C, D, K


def simulate(sys, n_samples: int, seed: int, sigma: float):
    """(u, y, y_kalman, y_free): inputs, outputs, the true one-step predictions, the true
    noise-free response."""
    A, B, C, D, K = sys
    rng = np.random.default_rng(seed)
    m, q, n = B.shape[1], C.shape[0], A.shape[0]
    u = rng.integers(-1, 2, size=(n_samples, m)).astype(float)
    e = sigma * rng.normal(size=(n_samples, q))
    x, xf = np.zeros(n), np.zeros(n)
    y, yk, yf = (np.empty((n_samples, q)) for _ in range(3))
    for t in range(n_samples):
        yk[t] = C @ x + D @ u[t]  # the Kalman predictor (x(0) known: its error is e)
        y[t] = yk[t] + e[t]
        yf[t] = C @ xf + D @ u[t]
        x = A @ x + B @ u[t] + K @ e[t]
        xf = A @ xf + B @ u[t]
    return u, y, yk, yf


def mse(y, y_hat):
    return np.nanmean((y - y_hat) ** 2, axis=0)


def run(seed: int, n: int, args, search_kw: dict) -> dict:
    sys = innovations_system(n, seed)
    u, y, _, _ = simulate(sys, args.samples, seed + 1, args.sigma)
    uv, yv, ykv, yfv = simulate(sys, args.samples, seed + 2, args.sigma)
    y, yv, ykv, yfv = (args.scale * a for a in (y, yv, ykv, yfv))
    t0 = time.perf_counter()
    search = CVASearch(lmax=args.lmax, nmax=args.nmax, **search_kw).fit(u, y)
    seconds = time.perf_counter() - t0
    model = search.best_
    start = args.lmax  # the same validation rows for every model
    one = model.predict(uv, yv)[start:]
    free = model.simulate(uv, yv)[start:]
    ratio = float(np.mean(mse(yv[start:], one) / mse(yv[start:], ykv[start:])))
    info = getattr(model, "info_", {})
    return {
        "seed": seed,
        "order": n,
        "l": search.best_l_,
        "n": search.best_n_,
        "ratio": ratio,
        "free": float(np.mean(fit_percent(yv[start:], free))),
        "true_free": float(np.mean(fit_percent(yv[start:], yfv[start:]))),
        "rho": float(np.max(np.abs(model.eigenvalues()))),
        "stabilised": info.get("stabilised", "-"),
        "reason": search.stop_reason_,
        "seconds": seconds,
    }


def markdown(rows: list[dict]) -> str:
    head = (
        "| seed | true n | l, n | n found | one-step MSE / Kalman's | free-run fit % "
        "| true system's free-run fit % | spectral radius of A | stopped |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r['seed']} | {r['order']} | {r['l']}, {r['n']} | {'yes' if r['n'] == r['order'] else 'no'} "
        f"| {r['ratio']:.3f} | {r['free']:.1f} | {r['true_free']:.1f} | {r['rho']:.3f} "
        f"| {r['reason'].replace('|', chr(92) + '|')} |\n"
        for r in rows
    )
    found = sum(r["n"] == r["order"] for r in rows)
    worst = max(r["ratio"] for r in rows)
    return (
        head + body + f"\norders found {found}/{len(rows)}; worst one-step MSE ratio {worst:.3f}\n"
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(len(ORDERS))))
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--scale", type=float, default=0.01, help="output units (default 0.01)")
    ap.add_argument("--sigma", type=float, default=0.3, help="innovation std (unit scale)")
    ap.add_argument("--lmax", type=int, default=10)
    ap.add_argument("--nmax", type=int, default=10)
    ap.add_argument("--logdet-stop", type=float, default=None, help="default: the search's")
    ap.add_argument("--stabilise", default=None, help="default: the search's")
    args = ap.parse_args()
    search_kw = {}
    if args.logdet_stop is not None:
        search_kw["logdet_stop"] = args.logdet_stop
    if args.stabilise is not None:
        search_kw["stabilise"] = args.stabilise
    rows = []
    for seed in args.seeds:
        row = run(seed, ORDERS[seed % len(ORDERS)], args, search_kw)
        rows.append(row)
        print(
            f"seed {seed} order {row['order']}: l={row['l']} n={row['n']} one-step MSE ratio "
            f"{row['ratio']:.3f} free {row['free']:.1f} (true {row['true_free']:.1f}) "
            f"rho {row['rho']:.3f} ({row['reason']}; {row['seconds']:.2f} s)",
            flush=True,
        )
    print()
    print(markdown(rows))


if __name__ == "__main__":
    main()
