"""What each scene accepts: the parameter table (:mod:`pipeline.campaign.params`) read through
the scene registry (:mod:`pipeline.scenes`). A scene accepts every ``common`` parameter and the
ones it names in its registration; nothing here lists scenes by hand."""
from __future__ import annotations

import textwrap

from pipeline.campaign.params import PARAMS, ParamSpec
from pipeline.scenes import SCENES

__all__ = ["scene_names", "scene_params", "scenes_using", "defaults", "schema_table"]


def scene_names() -> tuple:
    """The registered scenes, in registration order."""
    return tuple(SCENES)


def scene_params(scene: str) -> dict[str, ParamSpec]:
    """The parameters ``scene`` accepts (every common one plus its own), in table order.
    ValueError if the scene names a parameter the table does not have."""
    own = set(SCENES[scene].params)
    unknown = own - set(PARAMS)
    if unknown:
        raise ValueError(f"scene {scene!r} names parameters the table lacks: "
                         f"{', '.join(sorted(unknown))} (add them to "
                         "pipeline.campaign.params.PARAMS)")
    return {n: s for n, s in PARAMS.items() if s.common or n in own}


def scenes_using(name: str) -> tuple | None:
    """The scenes that accept parameter ``name``; None when every scene does."""
    if PARAMS[name].common:
        return None
    return tuple(s for s, sc in SCENES.items() if name in sc.params)


def defaults(scene: str = "strain") -> dict:
    """The default value of every parameter of ``scene``."""
    return {n: s.default for n, s in scene_params(scene).items()}


def _default_text(value) -> str:
    if value is None:
        return "null"
    return str(value).lower() if isinstance(value, bool) else repr(value)


def schema_table() -> str:
    """Every parameter with its default, units, scenes and the default's source (for --help)."""
    lines = []
    for s in PARAMS.values():
        users = scenes_using(s.name)
        scenes = "" if users is None else f" [{', '.join(users)} only]"
        units = "" if s.units == "1" else f" {s.units}"
        lines.append(f"  {s.name:<18} {_default_text(s.default)}{units}: {s.long_name}{scenes}")
        lines += textwrap.wrap(f"({s.source})", 96, initial_indent=" " * 21, break_on_hyphens=False,
                               subsequent_indent=" " * 22)
    return "\n".join(lines)
