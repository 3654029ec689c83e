"""``--shard I/N``: one task of a job array does its part of a stage.

The items of a stage (collect's episodes, extract's input files, evaluate's trials) are
split into ``N`` contiguous blocks; shard ``I`` (counted from 0, as Slurm's
``SLURM_ARRAY_TASK_ID`` is with ``#SBATCH --array=0-(N-1)``) does block ``I``. Every item
keeps its index in the whole run, and its seed comes from that index, so a shard's items are
the same bytes as in a whole run and ``vslearn merge`` of the N outputs gives the whole run.
Blocks (not every N-th item) so that the merged order is the shards' order.
"""

from __future__ import annotations

import re
from typing import NamedTuple

from vslearn.errors import VslearnError

#: the file a sharded collect or evaluate writes in its --out folder, read by vslearn merge
MANIFEST = "shard.json"
_SHARD = re.compile(r"\s*(\d+)\s*/\s*(\d+)\s*", re.ASCII)


class Shard(NamedTuple):
    """Shard ``index`` of ``count`` (0 <= index < count)."""

    index: int
    count: int

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"

    def span(self, total: int) -> range:
        """The indices of this shard's items among ``total``: block ``index`` of ``count``
        near-equal contiguous blocks."""
        return range(self.index * total // self.count, (self.index + 1) * total // self.count)

    def check(self, total: int, what: str) -> None:
        """A shard without an item is a mistake in the job array (more tasks than items)."""
        if self.count > total:
            raise VslearnError(
                f"--shard {self}: {self.count} shards for {total} {what}; "
                f"give at most {total} shard(s)"
            )


def parse_shard(text) -> Shard | None:
    """``"I/N"`` (or a config file's ``[I, N]``) -> :class:`Shard`; None stays None."""
    if text is None or isinstance(text, Shard):
        return text
    if isinstance(text, list | tuple) and len(text) == 2:
        text = f"{text[0]}/{text[1]}"
    match = _SHARD.fullmatch(str(text))
    if match is None:
        raise VslearnError(
            f"--shard {text!r}: expected I/N, shard I of N counted from 0 "
            "(e.g. --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT with --array=0-(N-1))"
        )
    index, count = int(match.group(1)), int(match.group(2))
    if count < 1:
        raise VslearnError(f"--shard {text!r}: N must be at least 1")
    if index >= count:
        raise VslearnError(
            f"--shard {text!r}: I counts from 0, so it must be below N={count} "
            f"(a Slurm array for {count} shards is --array=0-{count - 1})"
        )
    return Shard(index, count)


def shard_setting(what: str):
    """``--shard``, declared the same way on every stage that splits."""
    from vslearn.config import ADVANCED, setting

    return setting(
        None,
        f"do shard I of N (counted from 0) of the {what}, with the whole run's seeds; "
        "vslearn merge joins the N outputs into the whole run's",
        flag="--shard",
        type=str,
        parse=parse_shard,
        default_text="the whole run",
        panel=f"{ADVANCED}: execution",
    )
