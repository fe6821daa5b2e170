"""A validated campaign: its grid axes, fixed parameters and where each came from."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Campaign", "TOP_KEYS"]

TOP_KEYS = ("name", "scene", "description", "grid", "params", "seeds")
"""The keys of a campaign file (docs/campaigns.md)."""


@dataclass(frozen=True)
class Campaign:
    """A validated campaign.

    ``axes`` maps each grid axis (campaign order, then ``seed`` when ``seeds > 1``) to its
    values; ``fixed`` holds every other parameter (defaults filled in); ``where`` maps each
    parameter to the key path it came from (for messages); ``text`` is the file's text.
    """

    name: str
    scene: str
    description: str
    axes: dict
    fixed: dict
    source: str
    text: str
    seeds: int | None = None
    where: dict = field(default_factory=dict, compare=False)

    @property
    def dims(self) -> tuple:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple:
        return tuple(len(v) for v in self.axes.values())

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.axes else 1
