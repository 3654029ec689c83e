"""Memory and time of ``vslearn identify`` (out of core) as the table grows.

    python benchmarks/bench_identify_scale.py --rows 1e6,1e7          # a shared machine
    python benchmarks/bench_identify_scale.py --rows 1e6,1e7,1e8      # an idle one
    python benchmarks/bench_identify_scale.py --mode features --rows 1e6,4e6

``--mode features``: the same system's response as a feature table (the contract's
columns): the shooter's and the passer's rows interleaved step by step, each observer's
inputs u_v, u_phi and its ball columns from a system of its own (N/2 rows each, the ball
out of view where an output is missing); ``vslearn identify TABLE --targets shooter:ball``,
and in memory the tables read whole, ``feature_series`` and ``CVASearch.fit``.

Each size is a Parquet table written row group by row group (generation stays bounded in
memory): a random stable system of order 4 with m = 2 ternary inputs and q = 4 outputs,
state and output noise, four episodes of equal length, a few missing output rows. Each
identify runs in a fresh subprocess (``python -m vslearn identify --inputs u1,u2 --outputs
y1,..,y4 --episode-column episode``, the default search); its peak memory is the child's
``ru_maxrss`` (os.wait4: the largest process of the tree, identify or one of its
``--workers``; with ``--workers 1`` everything runs in the one process). Targets: peak <=
1.5 GB at 100M rows, t(10M) / t(1M) <= 12.

Up to ``--compare-max`` rows the in-memory path (the whole table read, ``CVASearch.fit``)
runs too, in its own subprocess, and the two models are compared (A, B, C, D, l, n, AIC).
Beside it, SIPPY's CVA (PyPI sippy-unipi, benchmark-only; as benchmarks/daisy_vs_sippy.py
calls it, at our l and n) and ours in memory on the first ``--sippy-rows`` rows.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

INPUTS = ["u1", "u2"]
OUTPUTS = ["y1", "y2", "y3", "y4"]
EIG = [0.9, 0.6 + 0.3j, 0.6 - 0.3j, -0.5]
ROW_GROUP = 1 << 18  # = vslearn.sysid.moments.CHUNK_ROWS: one row group per chunk
EPISODES = 4


def _sizes(text: str) -> list[int]:
    return [int(float(s)) for s in text.split(",") if s.strip()]


def write_table(path: Path, rows: int, seed: int = 0) -> Path:
    """The system's response, simulated and written one row group at a time (the state of
    each mode carried from one group to the next; it restarts at 0 with each episode)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from scipy.signal import lfilter

    from vslearn.sysid.synthetic import random_system

    system = random_system(len(EIG), len(INPUTS), len(OUTPUTS), seed, eigenvalues=EIG)
    lam, V = np.linalg.eig(system.A)
    Vinv = np.linalg.inv(V)
    rng = np.random.default_rng(seed + 1)
    per_episode = -(-rows // EPISODES)
    n = len(EIG)
    with pq.ParquetWriter(path, _schema()) as writer:
        for start in range(0, rows, ROW_GROUP):
            stop = min(start + ROW_GROUP, rows)
            size = stop - start
            episode = np.arange(start, stop) // per_episode
            if start == 0 or episode[0] != (start - 1) // per_episode:
                zi = np.zeros(n, dtype=complex)  # a new episode: x = 0
                z_last = np.zeros(n, dtype=complex)
            u = rng.integers(-1, 2, size=(size, len(INPUTS))).astype(float)
            drive = u @ system.B.T + 0.2 * rng.normal(size=(size, n))
            modal = drive @ Vinv.T
            z = np.empty((size, n), dtype=complex)
            firsts = np.flatnonzero(np.diff(episode)) + 1  # an episode starts inside the group
            for a, b in zip(np.r_[0, firsts], np.r_[firsts, size], strict=True):
                if a > 0:
                    zi, z_last = np.zeros(n, dtype=complex), np.zeros(n, dtype=complex)
                zs = np.empty((b - a, n), dtype=complex)
                for i in range(n):
                    # continue the mode from its last value: lfilter's state is lam * z(t-1)
                    zs[:, i], _ = lfilter([1.0], [1.0, -lam[i]], modal[a:b, i], zi=[zi[i] * lam[i]])
                    zi[i] = zs[-1, i]
                z[a:b] = np.vstack([z_last[None, :], zs[:-1]])  # x(t) = V z(t-1)
                z_last = zs[-1].copy()
            x = (z @ V.T).real
            y = x @ system.C.T + 0.2 * rng.normal(size=(size, len(OUTPUTS)))
            y[rng.random(size) < 2e-5] = np.nan  # the target out of view, now and then
            cols = {c: u[:, j] for j, c in enumerate(INPUTS)}
            cols.update({c: y[:, j] for j, c in enumerate(OUTPUTS)})
            cols["episode"] = episode
            writer.write_table(pa.table(cols, schema=_schema()), row_group_size=ROW_GROUP)
    return path


def _interleave(pair: list[np.ndarray]) -> np.ndarray:
    """shooter, passer, shooter, ...: one row per step and observer."""
    out = np.empty(2 * pair[0].size, dtype=pair[0].dtype)
    out[0::2], out[1::2] = pair
    return out


def write_feature_table(path: Path, rows: int, seed: int = 0) -> Path:
    """A feature table of ``rows`` rows: two generic tables of rows/2 (one per observer,
    :func:`write_table`) interleaved row group by row group (memory: two row groups)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vslearn.logs.tables import BALL_FEATURES, FEATURE_SCHEMA, ROLES

    half = rows // 2
    parts = [
        pq.ParquetFile(write_table(path.with_name(f"{path.stem}.{role}.parquet"), half, seed + i))
        for i, role in enumerate(ROLES)
    ]
    per_episode = -(-half // EPISODES)
    first = 0
    with pq.ParquetWriter(path, FEATURE_SCHEMA) as writer:
        for g in range(parts[0].num_row_groups):
            groups = [p.read_row_group(g) for p in parts]
            n = groups[0].num_rows
            index = np.arange(first, first + n)
            first += n
            cols: dict[str, np.ndarray] = {}

            episode = index // per_episode
            cols["episode"] = np.repeat(episode, 2)
            cols["step"] = np.repeat(index - episode * per_episode, 2)
            cols["t"] = cols["step"] * 0.1
            for j, c in enumerate(("u_v", "u_phi")):
                cols[c] = _interleave(
                    [t.column(INPUTS[j]).to_numpy().astype(np.int8) for t in groups]
                )
            for j, c in enumerate(BALL_FEATURES):
                cols[c] = _interleave(
                    [20.0 * t.column(OUTPUTS[j]).to_numpy() + 80.0 for t in groups]
                )
            cols["ball_visible"] = np.isfinite(cols["ball_cx"])
            arrays = []
            for field in FEATURE_SCHEMA:
                if field.name in cols:
                    arrays.append(pa.array(cols[field.name], type=field.type))
                elif field.name == "observer":
                    arrays.append(pa.array(list(ROLES) * n, type=pa.string()))
                elif field.name in ("log", "event"):
                    arrays.append(pa.array(["run0" if field.name == "log" else ""] * (2 * n)))
                elif pa.types.is_boolean(field.type):
                    arrays.append(pa.array(np.zeros(2 * n, dtype=bool)))
                else:  # the goal and the other robot: never seen; no reward
                    fill = 0.0 if field.name == "reward" else np.nan
                    arrays.append(pa.array(np.full(2 * n, fill)))
            table = pa.Table.from_arrays(arrays, schema=FEATURE_SCHEMA)
            writer.write_table(table, row_group_size=ROW_GROUP)
    for role in ROLES:
        path.with_name(f"{path.stem}.{role}.parquet").unlink()
    return path


def _schema():
    import pyarrow as pa

    fields = [pa.field(c, pa.float64()) for c in INPUTS + OUTPUTS]
    return pa.schema([*fields, pa.field("episode", pa.int64())])


#: runs in a small process started before the benchmark grows: a child forked from a big
#: process keeps that process's resident size as the floor of its ru_maxrss (exec keeps the
#: high-water mark), so the children are started from here instead.
LAUNCHER = r"""
import json, os, subprocess, sys, tempfile, time
for line in sys.stdin:
    args, env = json.loads(line)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(args, stdout=out, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0); err.seek(0)
        reply = [seconds, usage.ru_maxrss, proc.returncode, out.read().decode(),
                 err.read().decode()[-2000:]]
    print(json.dumps(reply), flush=True)
"""


class Launcher:
    """Runs fresh Python processes and reports (wall s, peak RSS MB, stdout) of each."""

    def __init__(self):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", LAUNCHER], stdin=subprocess.PIPE, stdout=subprocess.PIPE
        )

    def run(self, args: list[str]) -> tuple[float, float, str]:
        env = dict(os.environ, VSLEARN_QUIET="1", PYTHONPATH=str(Path(__file__).parents[1]))
        self.proc.stdin.write((json.dumps([[sys.executable, *args], env]) + "\n").encode())
        self.proc.stdin.flush()
        seconds, maxrss_kb, code, out, err = json.loads(self.proc.stdout.readline())
        if code:
            raise SystemExit(f"child failed ({code}): {' '.join(args)}\n{err}")
        return seconds, maxrss_kb / 1024.0, out

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def identify_features(run, table: Path, out: Path, workers: int) -> tuple[float, float, dict]:
    args = ["-m", "vslearn", "identify", str(table), "--targets", "shooter:ball"]
    seconds, peak, _ = run([*args, "--workers", str(workers), "--out", str(out), "--json"])
    return seconds, peak, json.loads((out / "shooter_ball.json").read_text())


def identify_out_of_core(run, table: Path, out: Path, workers: int) -> tuple[float, float, dict]:
    seconds, peak, _ = run(
        [
            "-m",
            "vslearn",
            "identify",
            str(table),
            "--inputs",
            ",".join(INPUTS),
            "--outputs",
            ",".join(OUTPUTS),
            "--episode-column",
            "episode",
            "--workers",
            str(workers),
            "--out",
            str(out),
            "--json",
        ]
    )
    return seconds, peak, json.loads((out / "model.json").read_text())


# ------------------------------------------------------------------ child modes


def child_in_memory(table: str, out: str, rows: int | None) -> None:
    """The in-memory path: the whole table read, then CVASearch.fit (its defaults)."""
    import pyarrow.parquet as pq

    from vslearn.sysid import CVASearch
    from vslearn.sysid.series import load_generic

    path = Path(table)
    if rows is not None:  # the first rows only (SIPPY's comparison)
        part = Path(out).with_suffix(".parquet")
        pq.write_table(pq.ParquetFile(path).read_row_group(0).slice(0, rows), part)
        path = part
    t0 = time.perf_counter()
    s = load_generic([path], INPUTS, OUTPUTS, "episode", "model")
    search = CVASearch().fit(s.u, s.y, s.episodes, input_names=INPUTS, output_names=OUTPUTS)
    search.best_.save(out)
    print(json.dumps({"fit_seconds": time.perf_counter() - t0}))


def child_in_memory_features(table: str, out: str) -> None:
    """The features mode in memory: the table read whole, its series, CVASearch.fit."""
    from vslearn.logs.artifacts import write_json_atomic
    from vslearn.stages.identify import fit_series, read_tables
    from vslearn.sysid import CVASearch
    from vslearn.sysid.series import feature_series

    t0 = time.perf_counter()
    loaded = read_tables([(Path(table), table)])
    (series,) = feature_series(loaded, {"shooter": ["ball"]}, True, ("u_v", "u_phi"), strict=True)
    model = fit_series(series, CVASearch()).best_
    write_json_atomic(out, model.to_dict(observer="shooter", target="ball"))
    print(json.dumps({"fit_seconds": time.perf_counter() - t0}))


def child_sippy(table: str, rows: int, l: int, n: int) -> None:  # noqa: E741
    """SIPPY's CVA at our l (f = max(l, n), SIPPY needs f >= n) and n, on the first rows."""
    import pyarrow.parquet as pq
    from sippy_unipi import system_identification

    from vslearn.sysid.linalg import single_threaded_blas

    part = pq.ParquetFile(table).read_row_group(0).slice(0, rows)
    u = np.column_stack([part.column(c).to_numpy() for c in INPUTS])
    y = np.column_stack([part.column(c).to_numpy() for c in OUTPUTS])
    ok = np.isfinite(y).all(axis=1)  # SIPPY has no gaps: keep the complete rows
    u, y = u[ok] - u[ok].mean(axis=0), y[ok] - y[ok].mean(axis=0)
    t0 = time.perf_counter()
    with single_threaded_blas(), contextlib.redirect_stdout(io.StringIO()):
        model = system_identification(
            y.T.copy(), u.T.copy(), "CVA", SS_fixed_order=n, SS_f=max(l, n)
        )
    print(json.dumps({"fit_seconds": time.perf_counter() - t0, "n": int(model.n)}))


# ------------------------------------------------------------------ the comparison


def same_model(a: dict, b: dict) -> str:
    if (a["l"], a["n"]) != (b["l"], b["n"]):
        return f"DIFFERENT (l, n): {a['l']}, {a['n']} vs {b['l']}, {b['n']}"
    worst = max(
        float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])), initial=0.0))
        for k in ("A", "B", "C", "D")
    )
    aic = [r["aic"] for r in a["search"]], [r["aic"] for r in b["search"]]
    close = all(
        np.allclose(a[k], b[k], rtol=1e-7, atol=1e-9) for k in ("A", "B", "C", "D")
    ) and np.allclose(*aic, rtol=1e-9)
    return f"{'equal' if close else 'DIFFERENT'} (max |delta| A,B,C,D {worst:.1e})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="1e6,1e7,1e8", help="table sizes, comma-separated")
    parser.add_argument("--mode", choices=["generic", "features"], default="generic")
    parser.add_argument("--workers", type=int, default=2, help="identify --workers")
    parser.add_argument("--compare-max", type=float, default=1e6, help="in-memory path up to")
    parser.add_argument("--sippy-rows", type=float, default=1e5, help="SIPPY's table (0: none)")
    parser.add_argument("--dir", type=Path, default=None, help="where the tables go (a temp dir)")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        mode, *rest = args.child
        if mode == "in-memory-features":
            child_in_memory_features(rest[0], rest[1])
        elif mode == "in-memory":
            child_in_memory(rest[0], rest[1], int(rest[2]) if len(rest) > 2 else None)
        else:
            child_sippy(rest[0], int(rest[1]), int(rest[2]), int(rest[3]))
        return
    sizes = _sizes(args.rows)
    launcher = Launcher()
    with (
        contextlib.closing(launcher),
        tempfile.TemporaryDirectory(prefix="vslearn-scale-", dir=args.dir) as tmp,
    ):
        root = Path(tmp)
        seconds: dict[int, float] = {}
        print("rows        | path        | wall s  | us/row | peak MB | l, n | model")
        for rows in sizes:
            t0 = time.perf_counter()
            features = args.mode == "features"
            table = (write_feature_table if features else write_table)(
                root / f"t{rows}.parquet", rows
            )
            gen = time.perf_counter() - t0
            t, peak, model = (identify_features if features else identify_out_of_core)(
                launcher.run, table, root / f"out{rows}", args.workers
            )
            seconds[rows] = t
            print(
                f"{rows:>11,} | out of core | {t:7.1f} | {1e6 * t / rows:6.2f} | {peak:7.0f} "
                f"| {model['l']}, {model['n']} | (table written in {gen:.0f} s, "
                f"{table.stat().st_size / 1e6:.0f} MB)",
                flush=True,
            )
            if rows <= args.compare_max:
                out = root / f"mem{rows}.json"
                script = str(Path(__file__).resolve())
                child = "in-memory-features" if features else "in-memory"
                t, peak, _ = launcher.run([script, "--child", child, str(table), str(out)])
                ref = json.loads(out.read_text())
                print(
                    f"{rows:>11,} | in memory   | {t:7.1f} | {1e6 * t / rows:6.2f} | "
                    f"{peak:7.0f} | {ref['l']}, {ref['n']} | {same_model(model, ref)}",
                    flush=True,
                )
            if args.sippy_rows and rows == sizes[0] and not features:
                few = int(min(args.sippy_rows, rows, ROW_GROUP))
                script = str(Path(__file__).resolve())
                out = root / f"few{few}.json"
                t, peak, _ = launcher.run(
                    [script, "--child", "in-memory", str(table), str(out), str(few)]
                )
                ours = json.loads(out.read_text())
                print(
                    f"{few:>11,} | ours (mem)  | {t:7.1f} | {1e6 * t / few:6.2f} | {peak:7.0f} "
                    f"| {ours['l']}, {ours['n']} | the l/AIC search",
                    flush=True,
                )
                t, peak, text = launcher.run(
                    [
                        script,
                        "--child",
                        "sippy",
                        str(table),
                        str(few),
                        str(ours["l"]),
                        str(ours["n"]),
                    ]
                )
                fit = json.loads(text)
                print(
                    f"{few:>11,} | SIPPY CVA   | {t:7.1f} | {1e6 * t / few:6.2f} | {peak:7.0f} "
                    f"| {ours['l']}, {fit['n']} | fixed l, n (fit {fit['fit_seconds']:.1f} s)",
                    flush=True,
                )
        big = [r for r in sizes if r >= 10 * sizes[0]]
        for rows in big:
            print(f"t({rows:.0e}) / t({sizes[0]:.0e}) = {seconds[rows] / seconds[sizes[0]]:.1f}")


if __name__ == "__main__":
    main()
