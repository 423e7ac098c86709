"""The digest every key of the platform is: dataset, model and trial keys alike."""

from __future__ import annotations

import hashlib
import json
from typing import Any


def digest(identity: Any) -> str:
    """The first 16 hex digits of the sha256 of ``identity`` as JSON with sorted keys."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]
