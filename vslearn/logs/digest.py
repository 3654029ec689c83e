"""A content digest inside vslearn's JSON artifacts (model files, policy.json).

JSON has no checksum of its own: a flipped digit in a matrix entry or a lost line of a list
still parses, and would be used as different data. vslearn writes ``"digest":
"sha256:<hex>"`` over the document's canonical text (sorted keys, no spaces, the digest field
left out) and checks it on read. A file without the field (written by hand, by another tool
or by an older vslearn) is read as it is: the digest guards against damage, not against the
user's own edits, and deleting the line is how a user accepts an edit.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput

FIELD = "digest"
ALGORITHM = "sha256"


def json_digest(doc: dict[str, Any]) -> str:
    """``sha256:<hex>`` of ``doc`` without its digest field (a JSON-ready dict)."""
    body = {k: v for k, v in doc.items() if k != FIELD}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return f"{ALGORITHM}:{hashlib.sha256(text.encode()).hexdigest()}"


def with_digest(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with its digest as the last field (``doc`` must already be JSON-ready)."""
    body = {k: v for k, v in doc.items() if k != FIELD}
    return {**body, FIELD: json_digest(body)}


def check_digest(doc: dict[str, Any], path: str | Path) -> None:
    """BadInput when ``doc`` carries a digest that its content does not match."""
    if FIELD not in doc:
        return
    if doc[FIELD] != json_digest(doc):
        raise BadInput(
            path,
            "corrupted: its content does not match its digest (if you edited it by hand, "
            f"delete the {FIELD!r} line to accept the edit)",
        )
