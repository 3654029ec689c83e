"""Seeded byte mutations of valid vslearn files and what reading them gives (no tests here).

The fuzz of the readers (tests/test_fuzz.py, and benchmarks/fuzz_readers.py for 10,000
cases): every mutated file must be either read as exactly the original data or refused as bad
input (exit 2, one line naming the file). Anything else is a finding:

- ``changed``: read without complaint but different (a silent data change),
- ``crashed``: an exception that is not BadInput, or the CLI's exit 1,
- ``hung``: no answer within the time limit,
- ``bad-message``: exit 2 without exactly one stderr line naming the file.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import signal
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

OK = ("same", "refused")
KINDS = ("flip", "truncate", "insert", "delete", "duplicate", "zero")


def mutate(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """One random damage of ``data``: flipped bits, a cut, inserted, deleted, duplicated or
    zeroed bytes (the kinds of damage disks, networks and partial copies do)."""
    kind = KINDS[int(rng.integers(len(KINDS)))]
    buf = bytearray(data)
    n = len(buf)
    at = int(rng.integers(n))
    span = int(rng.integers(1, 17))
    if kind == "flip":
        for _ in range(int(rng.integers(1, 5))):
            buf[int(rng.integers(n))] ^= 1 << int(rng.integers(8))
    elif kind == "truncate":
        del buf[at:]
    elif kind == "insert":
        buf[at:at] = rng.integers(0, 256, span, dtype=np.uint8).tobytes()
    elif kind == "delete":
        del buf[at : at + span]
    elif kind == "duplicate":
        buf[at:at] = buf[at : at + span]
    else:
        buf[at : at + span] = bytes(len(buf[at : at + span]))
    return kind, bytes(buf)


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise TimeoutError in the main thread after ``seconds`` (a hang is a finding)."""

    def _alarm(signum, frame):
        raise TimeoutError(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def canonical(obj):
    """A comparable form of what a reader returned: arrays as (shape, dtype, bytes), NaN-safe."""
    if isinstance(obj, dict):
        return tuple((str(k), canonical(v)) for k, v in obj.items())
    if isinstance(obj, list | tuple):
        return tuple(canonical(v) for v in obj)
    if isinstance(obj, np.ndarray):
        return ("array", obj.shape, str(obj.dtype), obj.tobytes())
    if isinstance(obj, float) and obj != obj:
        return ("nan",)
    return obj


# --------------------------------------------------------------------------- the file kinds
def _mcap_episode(folder: Path) -> Path:
    from tests.stages.test_extract import write_log

    return write_log(folder / "episode.mcap", steps=5, images=True)


def _read_mcap(path: Path):
    from vslearn.logs.readers import open_log

    out = []
    for m in open_log(path).messages():
        data = m.data
        if isinstance(data, np.ndarray):
            data = (data.shape, str(data.dtype), data.tobytes())
        elif not isinstance(data, dict | list | str | bytes | int | float | None):
            data = repr(data)
        out.append((m.topic, m.t_ns, m.msgtype, data))
    return out


def _feature_table(folder: Path) -> Path:
    from tests.helpers.rl import write_feature_table

    return write_feature_table(folder / "features.parquet", "shooter", episodes=3, steps=8)


def _read_table(path: Path):
    """The table's schema, metadata and values; not its digest, which is no data (a damage
    that only loses the digest of a table leaves the same table)."""
    from vslearn.logs.tables import SCHEMA_DIGEST, read_feature_table

    table = read_feature_table(path)
    meta = {k: v for k, v in (table.schema.metadata or {}).items() if k != SCHEMA_DIGEST}
    schema = table.schema.with_metadata(meta)
    return schema.to_string(show_schema_metadata=True), table.to_pydict()


def _extracted(path: Path):
    """extract's table, its ``log`` column by file name (the damaged copy lies elsewhere)."""
    schema, columns = _read_table(path)
    if "log" in columns:
        columns["log"] = [Path(p).name for p in columns["log"]]
    return schema, columns


def _model(folder: Path) -> Path:
    """A model file as vslearn writes it (with its digest)."""
    import json

    from tests.helpers.rl import write_model
    from vslearn.logs.artifacts import write_json_atomic

    path = write_model(folder, "shooter", "ball", l=2, n=2)
    return write_json_atomic(path, json.loads(path.read_text()))


def _read_model(path: Path):
    from vslearn.sysid.model_file import load_model

    return load_model(path).to_dict()


def _policy(folder: Path) -> Path:
    from tests.helpers.rl import chase_factory, train_role, write_role_models

    models = write_role_models(folder / "models", "passer")
    out = folder / "policy"
    train_role(models, "passer", out, episodes=6, seed=0, env_factory=chase_factory)
    return out


def _read_policy(folder: Path):
    from vslearn.rl.policy import controller_arrays, load_policy

    policy = load_policy(folder)
    arrays = {
        k: (v.shape, str(v.dtype), v.tobytes())
        for k, v in controller_arrays(policy.controller).items()
    }
    models = {k: m.cva.to_dict() for k, m in sorted(policy.models.items())}
    return policy.meta, arrays, models


@dataclass(frozen=True)
class Target:
    """A kind of file: how to make a valid one, which file of it to damage, how to read it
    with the library and which command reads it through the CLI."""

    name: str
    make: Callable[[Path], Path]
    read: Callable[[Path], object]
    member: str | None  # the file to damage inside a folder (None: the path itself)
    command: Callable[[Path, Path], list[str]]
    #: the command reads all of the data (else it may pass a file the library refuses: `info`
    #: on a table reads its footer, not every page)
    reads_all: bool = True


TARGETS = {
    "mcap": Target(
        "mcap",
        _mcap_episode,
        _read_mcap,
        None,
        lambda p, out: ["extract", p, "--out", out / "t.parquet"],
    ),
    "parquet": Target(
        "parquet", _feature_table, _read_table, None, lambda p, out: ["info", p], reads_all=False
    ),
    "model": Target("model", _model, _read_model, None, lambda p, out: ["info", p]),
    "policy.json": Target(
        "policy.json", _policy, _read_policy, "policy.json", lambda p, out: ["info", p]
    ),
    "policy.npz": Target(
        "policy.npz", _policy, _read_policy, "policy.npz", lambda p, out: ["info", p]
    ),
}


@dataclass
class Case:
    target: str
    index: int
    kind: str
    outcome: str
    detail: str = ""


def _cli(argv: list[str]) -> tuple[int, str]:
    from vslearn.cli import run

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = run([str(a) for a in argv])
    return code, err.getvalue()


class Fuzzer:
    """One valid file of a target, then cases of it damaged: :meth:`case` returns the outcome."""

    def __init__(self, target: str, workdir: Path, seed: int = 0, timeout: float = 20.0):
        self.target = TARGETS[target]
        self.workdir = Path(workdir)
        self.timeout = timeout
        self.rng = np.random.default_rng(seed)
        self.valid = self.target.make(self.workdir / "valid")
        self.member = self.target.member
        self.original_bytes = self._damaged_file(self.valid).read_bytes()
        self.original = canonical(self.target.read(self.valid))
        self.reference_cli = self._cli_output(self.valid, self.workdir / "reference")

    def _damaged_file(self, path: Path) -> Path:
        return path / self.member if self.member else path

    def _cli_output(self, path: Path, out: Path):
        out.mkdir(parents=True, exist_ok=True)
        code, err = _cli(self.target.command(path, out))
        if code != 0:
            raise RuntimeError(f"the valid {self.target.name} fails its command: {err}")
        table = out / "t.parquet"
        return canonical(_extracted(table)) if table.exists() else None

    def case(self, index: int) -> Case:
        kind, data = mutate(self.original_bytes, self.rng)
        here = self.workdir / f"case{index}"
        if here.exists():
            shutil.rmtree(here)
        here.mkdir()
        path = here / self.valid.name
        if self.valid.is_dir():
            shutil.copytree(self.valid, path)
        self._damaged_file(path).write_bytes(data)
        try:
            return Case(self.target.name, index, kind, *self._judge(path, here, data))
        finally:
            shutil.rmtree(here, ignore_errors=True)

    def _judge(self, path: Path, here: Path, data: bytes) -> tuple[str, str]:
        from vslearn.errors import BadInput

        if data == self.original_bytes:
            return "same", "no change"
        try:
            with time_limit(self.timeout):
                read = canonical(self.target.read(path))
            library = "same" if read == self.original else "changed"
        except BadInput:
            library = "refused"
        except TimeoutError as exc:
            return "hung", f"library: {exc}"
        except Exception as exc:  # noqa: BLE001 - every other exception is the finding
            return "crashed", f"library: {type(exc).__name__}: {exc}"
        if library == "changed":
            return "changed", "library read different data without complaint"
        out = here / "out"
        try:
            with time_limit(self.timeout):
                code, err = _cli([*self.target.command(path, out)])
        except TimeoutError as exc:
            return "hung", f"cli: {exc}"
        lines = err.strip().splitlines()
        if code == 0:
            table = out / "t.parquet"
            got = canonical(_extracted(table)) if table.exists() else None
            if library == "refused" and self.target.reads_all:
                return "changed", f"cli exit 0 where the library refused: {err.strip()[:200]}"
            if got != self.reference_cli:
                return "changed", "cli output differs from the valid file's"
            return "same", ""
        if code == 2:
            if len(lines) != 1 or str(path) not in lines[0]:
                return "bad-message", " | ".join(lines)[:300]
            if (out / "t.parquet").exists():
                return "crashed", "exit 2 left an output behind"
            return "refused", lines[0][:200]
        return "crashed", f"cli exit {code}: {' | '.join(lines)[:300]}"


def run_cases(target: str, workdir: Path, count: int, seed: int = 0, timeout: float = 20.0):
    """``count`` cases of one target: (the findings, the count of each outcome)."""
    fuzzer = Fuzzer(target, workdir, seed=seed, timeout=timeout)
    cases = [fuzzer.case(i) for i in range(count)]
    return [c for c in cases if c.outcome not in OK], Counter(c.outcome for c in cases)
