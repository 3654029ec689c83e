"""``IdentifyConfig``: what ``vslearn identify`` fits (features or generic mode) and the
l/AIC search it fits with (:class:`~vslearn.sysid.search.CVASearch`, its own settings)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from vslearn.config import ADVANCED, nested, setting
from vslearn.errors import VslearnError
from vslearn.stages.configs import SOURCES, ExtractConfig
from vslearn.sysid.search import CVASearch
from vslearn.sysid.series import DEFAULT_TARGETS, check_model_inputs

FEATURES = f"{ADVANCED}: features mode"
GENERIC = f"{ADVANCED}: generic mode"
LOGS = f"{ADVANCED}: logs (the extraction)"
#: identify's --source: extract's, or auto (per log: features where it has them)
LOG_SOURCES = ("auto", *SOURCES)


def parse_columns(text) -> list[str]:
    """'u1, u2' (or a list in a config file) -> ['u1', 'u2']."""
    if isinstance(text, list | tuple):
        return [str(c) for c in text]
    return [c.strip() for c in str(text).split(",") if c.strip()]


def parse_targets(text) -> dict[str, list[str]]:
    """'shooter:ball,goal;passer:ball,goal,shooter' (or a table) -> {observer: [targets]};
    any observer name of the table, ``*`` for every observer not named."""
    if isinstance(text, dict):
        return {str(k): parse_columns(v) for k, v in text.items()}
    out: dict[str, list[str]] = {}
    for part in str(text).split(";"):
        observer, sep, names = part.partition(":")
        if not sep or not names.strip():
            raise VslearnError(f"--targets: expected OBSERVER:T1,T2[;OBSERVER:...], got {part!r}")
        targets = [t.strip() for t in names.split(",") if t.strip()]
        if not observer.strip() or not targets:
            raise VslearnError(f"--targets: expected OBSERVER:T1,T2[;OBSERVER:...], got {part!r}")
        out[observer.strip()] = targets
    return out


def _extract_setting(name: str):
    """One of ExtractConfig's settings, declared there, shown in identify's logs panel."""
    f = next(f for f in dataclasses.fields(ExtractConfig) if f.name == name)
    cli = dataclasses.replace(f.metadata["cli"], panel=LOGS)
    return dataclasses.field(default=f.default, metadata={"cli": cli})


@dataclass
class IdentifyExtract:
    """What identify passes to the extract stage when its INPUTs are logs: ExtractConfig's
    own settings (``--colors``, ``--camera-topic``, ``--command-topic``, ``--reward-topic``)
    and the source, which may also be ``auto``."""

    source: str = setting(
        "auto",
        "logs: images, features, or auto (per log: features where it has vslearn's "
        "/ROBOT/camera/features topics, images otherwise)",
        flag="--source",
        panel=LOGS,
    )
    colors: str | None = _extract_setting("colors")
    camera_topics: dict[str, str] | None = _extract_setting("camera_topics")
    command_topics: dict[str, str] | None = _extract_setting("command_topics")
    reward_topics: dict[str, str] | None = _extract_setting("reward_topics")

    def __post_init__(self) -> None:
        if self.source not in LOG_SOURCES:
            raise VslearnError(
                f"unknown --source {self.source!r} (choose from {', '.join(LOG_SOURCES)})"
            )

    def given(self) -> list[str]:
        """The flags of the settings that differ from their defaults."""
        return [
            f.metadata["cli"].flag
            for f in dataclasses.fields(self)
            if getattr(self, f.name) != f.default
        ]

    def config(self, source: str) -> ExtractConfig:
        """The extract stage's config for logs of ``source`` (images or features)."""
        return ExtractConfig(
            source=source,
            camera_topics=self.camera_topics,
            colors=self.colors,
            command_topics=self.command_topics,
            reward_topics=self.reward_topics,
        )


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
        "features mode: OBSERVER:T1,T2;... (any observer of the table, * for the rest; "
        "targets ball, goal, robot or the other role, or a prefix P with P_visible), e.g. "
        "'shooter:ball,goal,passer;passer:ball,shooter'",
        flag="--targets",
        panel=FEATURES,
        type=str,
        parse=parse_targets,
        default_text=";".join(f"{o}:{','.join(t)}" for o, t in DEFAULT_TARGETS.items())
        + " for vslearn's tables; for others every (observer, target) seen often enough",
    )
    model_inputs: list[str] | None = setting(
        None,
        "features mode: the model inputs, columns of the table, or u_turn (= u_v * u_phi, the "
        "yaw-rate command; docs/identify.md)",
        flag="--model-inputs",
        panel=FEATURES,
        type=str,
        parse=parse_columns,
        default_text="the table's: its cmd_ columns (vslearn.inputs), else u_v,u_phi",
    )
    search: CVASearch = nested(CVASearch)
    extract: IdentifyExtract = nested(IdentifyExtract)

    def __post_init__(self) -> None:
        if self.generic:
            if self.model_inputs is not None:
                raise VslearnError(
                    "--model-inputs is for features mode; generic mode takes --inputs"
                )
            if not self.output_columns:
                raise VslearnError("generic mode needs --outputs (and usually --inputs)")
            self.input_columns = list(self.input_columns or [])
            given = self.extract.given()
            if given:
                raise VslearnError(f"{', '.join(given)}: for logs; generic mode reads tables")
        elif self.model_inputs is not None:
            self.model_inputs = list(check_model_inputs(self.model_inputs))

    @property
    def generic(self) -> bool:
        return self.input_columns is not None or self.output_columns is not None
