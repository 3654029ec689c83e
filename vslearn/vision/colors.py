"""Colour profiles: which HSV ranges are the ball, the goal and each robot.

A profile is a TOML file with one table per target (DESIGN.md, contract)::

    [ball]
    hsv_min = [5, 120, 100]     # OpenCV HSV: h in 0..179, s and v in 0..255
    hsv_max = [25, 255, 255]

Targets are ``ball``, ``goal``, ``shooter``, ``passer`` (our two robots, by role) and
``robot`` (any other robot, for foreign logs). Additions to the contract, all optional:
``min_area`` per target (components smaller than this many pixels are noise), a ``[field]``
table (the floor colour: then the ball must lie inside the convex hull of the field, grown by
``margin`` pixels; this rejects yellow banners and lights above a real field), for the ball
``min_roundness`` (0..1, area over the disk spanning the longer box side; drops elongated
blobs away from the border) and ``border = "fit" | "visible"`` (the radius of a ball cut by the
image border or a robot: fit a circle to its free outline, the default, or take sqrt(area/pi)
of the visible part, for wide-angle lenses whose border distortion makes a circle fit
meaningless), a hue range
that wraps around 180 when ``hsv_min[0] > hsv_max[0]`` (reds), top-level ``name`` and
``description``, and a ``[cleaning]`` table (``median`` blur and morphological ``open``
kernel sizes, 0 = off). Unknown keys are rejected so that a typo never silently does nothing.

Custom targets: any other table whose name is a target name (lowercase letters, digits and
underscores, starting with a letter; not a column prefix of the feature table such as ``cmd``
or ``u``, and not ``NAME_...`` of another target) is one more target, e.g. ``[marker]`` or
``[cone]``, with the ball's keys except the field (``min_area``, ``min_roundness``,
``border``) and the ball's features: extract writes ``NAME_visible, NAME_area, NAME_cx,
NAME_cy, NAME_r`` after the standard columns (docs/extract.md).

Shipped profiles live in ``vslearn/data/colors/NAME.toml``: ``sim`` (the contract colours
of our rendered world, the default), ``real`` (the same colours with wider ranges and
cleaning, for the world's ``real`` profile and real cameras painted in those colours) and
``msl`` (the yellow ball of the RoboCup MSL frames in tests/data/robocup-msl).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from vslearn.contract_colors import CONTRACT_RGB  # noqa: F401 - re-exported: the colours our logs use
from vslearn.errors import BadInput, VslearnError

DATA_DIR = Path(__file__).resolve().parents[1] / "data" / "colors"
DEFAULT_PROFILE = "sim"
TARGET_TABLES = ("ball", "goal", "shooter", "passer", "robot", "field")
_TARGET_KEYS = {"hsv_min", "hsv_max", "min_area"}
_BALL_KEYS = {*_TARGET_KEYS, "min_roundness", "border"}
BORDER_MODES = ("fit", "visible")
_FIELD_KEYS = {"hsv_min", "hsv_max", "margin"}
_CLEANING_KEYS = {"median", "open"}
_TOP_KEYS = {"name", "description", "cleaning", *TARGET_TABLES}
#: a custom target's table name (its columns are NAME_visible, NAME_area, ...)
CUSTOM_TARGET_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
#: names a custom target cannot take, nor start with followed by ``_``: the feature table's
#: columns and column prefixes (standard targets, ``u_``, ``cmd_`` commands) and the profile's
#: own top-level keys
RESERVED_NAMES = frozenset(
    {
        *_TOP_KEYS,
        "log",
        "episode",
        "step",
        "t",
        "observer",
        "u",
        "reward",
        "event",
        "done",
        "cmd",
        "visible",
    }
)


def check_target_name(name: str) -> str | None:
    """Why ``name`` cannot be a custom target's name (None: it can)."""
    if not CUSTOM_TARGET_NAME.match(name):
        return (
            f"[{name}] is not a target name (lowercase letters, digits and underscores, "
            f"starting with a letter; shipped tables: {', '.join(TARGET_TABLES)}, cleaning)"
        )
    if name in RESERVED_NAMES:
        return f"[{name}] clashes with the feature table's column {name!r}"
    for prefix in sorted(RESERVED_NAMES):
        if name.startswith(prefix + "_"):
            return f"[{name}] clashes with the feature table's {prefix}_ columns"
    if name.endswith("_"):
        return f"[{name}] must not end with an underscore"
    return None


@dataclass(frozen=True)
class HsvRange:
    """An inclusive OpenCV HSV box; the hue wraps around 180 when h_min > h_max."""

    hsv_min: tuple[int, int, int]
    hsv_max: tuple[int, int, int]
    min_area: int = 1
    margin: int = 0  # [field] only: grow the field by this many pixels
    min_roundness: float = 0.0  # [ball] only: drop elongated blobs (1 = disk)
    border: str = (
        "fit"  # [ball] only: radius of a cut ball from a circle "fit" or the "visible" area
    )

    @property
    def wraps(self) -> bool:
        return self.hsv_min[0] > self.hsv_max[0]

    def contains(self, h: int, s: int, v: int) -> bool:
        """Scalar membership test (the vectorised one is vision.segment.target_mask)."""
        lo, hi = self.hsv_min, self.hsv_max
        hue_ok = (h >= lo[0] or h <= hi[0]) if self.wraps else lo[0] <= h <= hi[0]
        return hue_ok and lo[1] <= s <= hi[1] and lo[2] <= v <= hi[2]


@dataclass(frozen=True)
class ColorProfile:
    """Named HSV ranges per target plus the mask cleaning to apply. Picklable (sent to workers)."""

    name: str
    ranges: dict[str, HsvRange]
    median: int = 0
    open: int = 0
    description: str = ""
    source: str = ""
    #: the custom targets (tables besides the shipped ones), in file order; in ``ranges`` too
    targets: tuple[str, ...] = ()

    def robot_range(self, observer: str) -> HsvRange | None:
        """The colour of "the other robot" seen by ``observer``.

        Our shooter sees the passer and the passer sees the shooter; any other observer
        (a foreign camera) uses ``[robot]`` if the profile has it.
        """
        other = {"shooter": "passer", "passer": "shooter"}.get(observer)
        if other is not None and other in self.ranges:
            return self.ranges[other]
        return self.ranges.get("robot")


def _triple(value, where: str, key: str) -> tuple[int, int, int]:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in value)
    ):
        raise VslearnError(
            f"{where}.{key} must be a list of three integers [h, s, v], got {value!r}"
        )
    h, s, v = value
    if not (0 <= h <= 179 and 0 <= s <= 255 and 0 <= v <= 255):
        raise VslearnError(
            f"{where}.{key} = {value!r} is out of range (OpenCV HSV: h 0..179, s and v 0..255)"
        )
    return (h, s, v)


def parse_profile(data: dict, name: str, source: str) -> ColorProfile:
    """Validate a parsed TOML document; raise BadInput naming ``source`` on any problem."""
    try:
        custom = [k for k in data if k not in _TOP_KEYS]
        unknown = [k for k in custom if not isinstance(data[k], dict)]
        if unknown:
            raise VslearnError(
                f"unknown key(s) {', '.join(sorted(unknown))} (tables: {', '.join(TARGET_TABLES)}, "
                "cleaning, or a custom target table such as [marker])"
            )
        for target in custom:
            problem = check_target_name(target)
            if problem:
                raise VslearnError(problem)
        for target in custom:
            for other in custom:
                if other != target and other.startswith(target + "_"):
                    raise VslearnError(
                        f"[{other}] clashes with the {target}_ columns of [{target}]"
                    )
        ranges: dict[str, HsvRange] = {}
        for target in [*TARGET_TABLES, *custom]:
            if target not in data:
                continue
            table = data[target]
            if not isinstance(table, dict):
                raise VslearnError(f"[{target}] must be a table with hsv_min and hsv_max")
            allowed = {"field": _FIELD_KEYS, "ball": _BALL_KEYS}.get(
                target, _BALL_KEYS if target in custom else _TARGET_KEYS
            )
            bad = sorted(set(table) - allowed)
            if bad:
                raise VslearnError(f"[{target}] has unknown key(s) {', '.join(bad)}")
            for key in ("hsv_min", "hsv_max"):
                if key not in table:
                    raise VslearnError(f"[{target}] needs {key} = [h, s, v]")
            lo = _triple(table["hsv_min"], target, "hsv_min")
            hi = _triple(table["hsv_max"], target, "hsv_max")
            if lo[1] > hi[1] or lo[2] > hi[2]:
                raise VslearnError(f"[{target}] hsv_min s/v must not exceed hsv_max s/v")
            min_area = table.get("min_area", 1)
            if not isinstance(min_area, int) or isinstance(min_area, bool) or min_area < 1:
                raise VslearnError(f"[{target}] min_area must be a positive integer (pixels)")
            margin = table.get("margin", 0)
            if not isinstance(margin, int) or isinstance(margin, bool) or margin < 0:
                raise VslearnError(f"[{target}] margin must be a non-negative integer (pixels)")
            roundness = table.get("min_roundness", 0.0)
            if (
                not isinstance(roundness, int | float)
                or isinstance(roundness, bool)
                or not 0 <= roundness <= 1
            ):
                raise VslearnError(f"[{target}] min_roundness must be a number in [0, 1]")
            border = table.get("border", "fit")
            if border not in BORDER_MODES:
                raise VslearnError(f"[{target}] border must be one of {', '.join(BORDER_MODES)}")
            ranges[target] = HsvRange(lo, hi, min_area, margin, float(roundness), border)
        if not set(ranges) - {"field"}:
            raise VslearnError(f"no target tables (expected some of {', '.join(TARGET_TABLES)})")
        cleaning = data.get("cleaning", {})
        if not isinstance(cleaning, dict):
            raise VslearnError("[cleaning] must be a table")
        bad = sorted(set(cleaning) - _CLEANING_KEYS)
        if bad:
            raise VslearnError(f"[cleaning] has unknown key(s) {', '.join(bad)}")
        kernels = {}
        for key in _CLEANING_KEYS:
            k = cleaning.get(key, 0)
            if not isinstance(k, int) or isinstance(k, bool) or k < 0 or (k and k % 2 == 0):
                raise VslearnError(f"[cleaning] {key} must be 0 (off) or an odd kernel size")
            kernels[key] = k
        return ColorProfile(
            name=str(data.get("name", name)),
            ranges=ranges,
            median=kernels["median"],
            open=kernels["open"],
            description=str(data.get("description", "")),
            source=source,
            targets=tuple(custom),
        )
    except BadInput:
        raise
    except VslearnError as exc:
        raise BadInput(source, f"bad colour profile: {exc}") from None


def list_profiles() -> list[str]:
    """Names of the shipped colour profiles."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def load_color_profile(spec: str | Path | None = None) -> ColorProfile:
    """A shipped profile by name (default ``sim``) or a user TOML file by path."""
    spec = DEFAULT_PROFILE if spec is None else spec
    text_spec = str(spec)
    path = Path(text_spec)
    if path.suffix != ".toml" and "/" not in text_spec:
        shipped = DATA_DIR / f"{text_spec}.toml"
        if not shipped.is_file():
            raise VslearnError(
                f"unknown colour profile {text_spec!r} (shipped: {', '.join(list_profiles())}; "
                "or give a FILE.toml)"
            )
        path = shipped
    if not path.is_file():
        raise BadInput(path, "no such colour profile file")
    try:
        data = tomllib.loads(path.read_text())
    except UnicodeDecodeError:
        raise BadInput(path, "not a text file (expected a TOML colour profile)") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(path, f"not valid TOML ({exc})") from None
    return parse_profile(data, path.stem, str(path))
