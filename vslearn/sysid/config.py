"""``IdentifyConfig``: what ``vslearn identify`` fits (features or generic mode) and the
l/AIC search it fits with (:class:`~vslearn.sysid.search.CVASearch`, its own settings)."""

from __future__ import annotations

from dataclasses import dataclass

from vslearn.actions import MODEL_INPUTS
from vslearn.config import ADVANCED, nested, setting
from vslearn.errors import VslearnError
from vslearn.sysid.search import CVASearch
from vslearn.sysid.series import DEFAULT_TARGETS, check_model_inputs

FEATURES = f"{ADVANCED}: features mode"
GENERIC = f"{ADVANCED}: generic mode"


def parse_columns(text) -> list[str]:
    """'u1, u2' (or a list in a config file) -> ['u1', 'u2']."""
    if isinstance(text, list | tuple):
        return [str(c) for c in text]
    return [c.strip() for c in str(text).split(",") if c.strip()]


def parse_targets(text) -> dict[str, list[str]]:
    """'shooter:ball,goal;passer:ball,goal,shooter' (or a table) -> {observer: [targets]}."""
    if isinstance(text, dict):
        return {str(k): parse_columns(v) for k, v in text.items()}
    out: dict[str, list[str]] = {}
    for part in str(text).split(";"):
        observer, sep, names = part.partition(":")
        if not sep or not names.strip():
            raise VslearnError(f"--targets: expected OBSERVER:T1,T2[;OBSERVER:...], got {part!r}")
        out[observer.strip()] = [t.strip() for t in names.split(",") if t.strip()]
    return out


@dataclass
class IdentifyConfig:
    """Generic mode when ``input_columns`` or ``output_columns`` are given (one model of any
    time series), features mode otherwise (one model per (observer, target))."""

    SECTION = "identify"

    input_columns: list[str] | None = setting(
        None,
        "generic mode: input columns, comma-separated",
        flag="--inputs",
        panel=GENERIC,
        type=str,
        parse=parse_columns,
        default_text="none",
    )
    output_columns: list[str] | None = setting(
        None,
        "generic mode: output columns, comma-separated",
        flag="--outputs",
        panel=GENERIC,
        type=str,
        parse=parse_columns,
        default_text="none",
    )
    episode_column: str | None = setting(
        None,
        "generic mode: windows never span a change of this column",
        flag="--episode-column",
        panel=GENERIC,
        default_text="none",
    )
    name: str = setting(
        "model", "generic mode: model file name (NAME.json)", flag="--name", panel=GENERIC
    )
    targets: dict[str, list[str]] | None = setting(
        None,
        "features mode: e.g. 'shooter:ball,goal,passer;passer:ball,shooter'",
        flag="--targets",
        panel=FEATURES,
        type=str,
        parse=parse_targets,
        default_text=";".join(f"{o}:{','.join(t)}" for o, t in DEFAULT_TARGETS.items()),
    )
    model_inputs: list[str] | None = setting(
        None,
        "features mode: inputs from the command, u_v,u_phi or u_v,u_phi,u_turn (u_turn = "
        "u_v * u_phi, the yaw-rate command; docs/identify.md)",
        flag="--model-inputs",
        panel=FEATURES,
        type=str,
        parse=parse_columns,
        fallback=list(MODEL_INPUTS),
    )
    search: CVASearch = nested(CVASearch)

    def __post_init__(self) -> None:
        if self.generic:
            if self.model_inputs is not None:
                raise VslearnError(
                    "--model-inputs is for features mode; generic mode takes --inputs"
                )
            if not self.output_columns:
                raise VslearnError("generic mode needs --outputs (and usually --inputs)")
            self.input_columns = list(self.input_columns or [])
        else:
            self.model_inputs = list(check_model_inputs(self.model_inputs))

    @property
    def generic(self) -> bool:
        return self.input_columns is not None or self.output_columns is not None
