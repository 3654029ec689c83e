"""DaISy real data: vslearn's CVA (l/AIC search) against SIPPY's CVA at the same order and horizon.

    python benchmarks/daisy_vs_sippy.py --data DAISY_DIR                     # the defaults
    python benchmarks/daisy_vs_sippy.py --data DAISY_DIR --stabilise off     # A as fitted
    python benchmarks/daisy_vs_sippy.py --data DAISY_DIR --logdet-stop 0     # the paper's rule (a)

Each set is split in time: the first 2/3 identify, the last 1/3 validate. vslearn runs
the search (l <= 10, n <= 10, AIC, k = l) with its defaults: rule (b) alone (l grows while
AIC per window decreases) and a stabilised A; --logdet-stop 0 adds the paper's rule (a)
(stop once log|R| < 0, in the data's own units), --stabilise off keeps A as fitted. SIPPY (PyPI sippy-unipi, benchmark-only) runs ``CVA`` with the
same order n and horizon f = p = max(l, n) (SIPPY needs f >= n), and with its own
order selection (IC='AIC', orders 1-10, f = 10). SIPPY's data are centred on the
identification means (its x0 = 0 then means "at the mean"); ours are scaled inside CVA.
Fit (%) = 100 (1 - ||y - y_hat|| / ||y - mean y||), mean over outputs, on validation rows
from sample l on for every method. One step = Kalman predictor (SIPPY's K, our CVA
predictor); free run = simulation from the inputs only (ours starts from the state of the
first l validation samples, SIPPY's from x0 = 0).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
from pathlib import Path

import numpy as np

from vslearn.sysid import CVASearch, fit_percent

#: set -> (file, input columns, output columns), from each SOURCE.txt
SETS = {
    "dryer": ("dryer/dryer.dat", [0], [1]),
    "robot_arm": ("robot_arm/robot_arm.dat", [0], [1]),
    "CD_player_arm": ("CD_player_arm/CD_player_arm.dat", [0, 1], [2, 3]),
    "evaporator": ("evaporator/evaporator.dat", [0, 1, 2], [3, 4, 5]),
    "heating_system": ("heating_system/heating_system.dat", [1], [2]),
    "glassfurnace": ("glassfurnace/glassfurnace.dat", [1, 2, 3], [4, 5, 6, 7, 8, 9]),
    "ballbeam": ("ballbeam/ballbeam.dat", [0], [1]),
    "exchanger": ("exchanger/exchanger.dat", [1], [2]),
    "winding": ("winding/winding.dat", [0, 1, 2, 3, 4], [5, 6]),
    "dryer2_industrial": ("dryer2_industrial/dryer2.dat", [1, 2, 3], [4, 5, 6]),
    "steamgen": ("steamgen/steamgen.dat", [1, 2, 3, 4], [5, 6, 7, 8]),
    "thermic_res_wall": ("thermic_res_wall/thermic_res_wall.dat", [0, 1], [2]),
}


def load(name: str, daisy: Path):
    file, ucols, ycols = SETS[name]
    data = np.loadtxt(daisy / file)
    return data[:, ucols], data[:, ycols]


def split(u, y, frac=2 / 3):
    n = int(len(y) * frac)
    return u[:n], y[:n], u[n:], y[n:]


def sippy_fit(u, y, f, order=None):
    from sippy_unipi import system_identification

    with contextlib.redirect_stdout(io.StringIO()):
        if order is None:
            return system_identification(
                y.T.copy(), u.T.copy(), "CVA", IC="AIC", SS_orders=[1, 10], SS_f=f
            )
        return system_identification(
            y.T.copy(), u.T.copy(), "CVA", SS_fixed_order=int(order), SS_f=int(f)
        )


def sippy_predict(model, u, y):
    from sippy_unipi.functionsetSIM import SS_lsim_predictor_form, SS_lsim_process_form

    _, free = SS_lsim_process_form(model.A, model.B, model.C, model.D, u.T)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            _, one = SS_lsim_predictor_form(
                model.A_K, model.B_K, model.C, model.D, model.K, y.T, u.T
            )
        one = one.T
    except Exception:  # SIPPY could not compute a Kalman gain
        one = np.full_like(y, np.nan)
    return one, free.T


def mean_fit(y, y_hat, start):
    return float(np.mean(fit_percent(y[start:], y_hat[start:])))


def run(name: str, daisy: Path, k: int | None = None, **options) -> dict:
    u, y = load(name, daisy)
    ui, yi, uv, yv = split(u, y)
    t0 = time.perf_counter()
    search = CVASearch(lmax=10, nmax=10, k=k, **options).fit(ui, yi)
    ours_s = time.perf_counter() - t0
    model = search.best_
    l, n = search.best_l_, search.best_n_  # noqa: E741
    one, free = model.predict(uv, yv), model.simulate(uv, yv)
    row = {
        "set": name,
        "m": u.shape[1],
        "q": y.shape[1],
        "N_id": len(yi),
        "N_val": len(yv),
        "l": l,
        "n": n,
        "ours_one": mean_fit(yv, one, l),
        "ours_free": mean_fit(yv, free, l),
        "ours_s": ours_s,
        "rho": float(np.max(np.abs(model.eigenvalues()))),
        "rho_fitted": float(model.info_.get("spectral_radius_fitted", np.nan)),
        "state_cost": float(model.info_.get("state_residual_increase", np.nan)),
    }
    mu, my = ui.mean(axis=0), yi.mean(axis=0)
    f = max(l, n, search.best_.k_)
    t0 = time.perf_counter()
    sp = sippy_fit(ui - mu, yi - my, f, order=n)
    row["sippy_s"] = time.perf_counter() - t0
    s_one, s_free = sippy_predict(sp, uv - mu, yv - my)
    row.update(
        {
            "sippy_f": f,
            "sippy_n": sp.n,
            "sippy_one": mean_fit(yv - my, s_one, l),
            "sippy_free": mean_fit(yv - my, s_free, l),
        }
    )
    sa = sippy_fit(ui - mu, yi - my, 10)
    a_one, a_free = sippy_predict(sa, uv - mu, yv - my)
    row.update(
        {
            "sippy_aic_n": sa.n,
            "sippy_aic_one": mean_fit(yv - my, a_one, l),
            "sippy_aic_free": mean_fit(yv - my, a_free, l),
        }
    )
    return row


def markdown(rows: list[dict]) -> str:
    head = (
        "| set | m/q | N id/val | vslearn l, n | vslearn 1-step fit % | vslearn free-run fit % "
        "| SIPPY f, n | SIPPY 1-step fit % | SIPPY free-run fit % | SIPPY IC=AIC n (f=10) "
        "| 1-step % | free-run % |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r['set']} | {r['m']}/{r['q']} | {r['N_id']}/{r['N_val']} | {r['l']}, {r['n']} "
        f"| {r['ours_one']:.1f} | {r['ours_free']:.1f} | {r['sippy_f']}, {r['sippy_n']} "
        f"| {r['sippy_one']:.1f} | {r['sippy_free']:.1f} | {r['sippy_aic_n']} "
        f"| {r['sippy_aic_one']:.1f} | {r['sippy_aic_free']:.1f} |\n"
        for r in rows
    )
    return head + body


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--data",
        type=Path,
        required=True,
        help="the folder of the DaISy sets (KU Leuven), one sub-folder per set",
    )
    ap.add_argument("--sets", nargs="+", default=list(SETS))
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    ap.add_argument(
        "--logdet-stop",
        type=float,
        default=None,
        help="rule (a) threshold on log|R| (default: the search's, -inf; the paper: 0)",
    )
    ap.add_argument("--stabilise", default=None, help="reflect or off (default: the search's)")
    ap.add_argument("--k", type=int, default=None, help="future horizon (default k = l)")
    args = ap.parse_args()
    options = {
        key: value
        for key, value in (("logdet_stop", args.logdet_stop), ("stabilise", args.stabilise))
        if value is not None
    }
    rows = []
    for name in args.sets:
        row = run(name, args.data, args.k, **options)
        rows.append(row)
        print(
            f"{name:<18} l={row['l']:>2} n={row['n']:>2}  ours 1-step {row['ours_one']:6.1f} "
            f"free {row['ours_free']:7.1f} ({row['ours_s']:.3f} s) | SIPPY f={row['sippy_f']} "
            f"n={row['sippy_n']} 1-step {row['sippy_one']:6.1f} free {row['sippy_free']:7.1f} "
            f"({row['sippy_s']:.3f} s) | SIPPY AIC n={row['sippy_aic_n']} 1-step "
            f"{row['sippy_aic_one']:6.1f} free {row['sippy_aic_free']:7.1f} | our A: radius "
            f"{row['rho_fitted']:.4f} -> {row['rho']:.4f}, state residual "
            f"+{100 * row['state_cost']:.2f} %",
            flush=True,
        )
    table = markdown(rows)
    print()
    print(table)
    if args.markdown:
        args.markdown.write_text(table)


if __name__ == "__main__":
    main()
