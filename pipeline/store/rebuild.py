"""Cubes that every reader verifies, rebuilt from their verified records when they fail.

:func:`verified_cube` is what ``api.load``, ``report``, ``figure``, ``compare`` and ``status``
call before they use a cube: a cube whose checksum holds is used as it is; one that fails
(altered, unreadable, a link, or written before cubes carried a checksum) is assembled again
from the task records, each verified, with a warning naming the reason, when the campaign that
made it is known; else it is refused with a message that says how to rebuild it. The campaign
comes from the run log: the text of the last run of that name (stored with its SHA-256 since
cubes carry checksums), else the campaign file that run read if it still names this campaign.
"""
from __future__ import annotations

import hashlib
import logging

from pipeline.errors import CampaignError, CubeUnreadable

__all__ = ["verified_cube", "campaign_for_rebuild", "assemble_and_write", "text_digest"]

log = logging.getLogger("pipeline.store")


def text_digest(text: str) -> str:
    """SHA-256 of a campaign text (stored beside it in the run log)."""
    return hashlib.sha256(str(text).encode("utf-8", "surrogatepass")).hexdigest()


def campaign_for_rebuild(store, name: str):
    """(campaign, where it came from) of the cube ``name`` from the run log, or None."""
    from pipeline.campaign import load_campaign, parse_campaign
    starts = [r for r in store.runs() if r.get("campaign") == name and r.get("event") == "start"]
    for r in reversed(starts):
        text = r.get("campaign_text")
        if isinstance(text, str) and r.get("campaign_sha256") == text_digest(text):
            try:
                return (parse_campaign(text, source=str(r.get("source", "<run log>")),
                                       default_name=name), f"the campaign text of run "
                                                           f"{r.get('run_id')}")
            except CampaignError:
                continue
    for r in reversed(starts):
        source = r.get("source")
        if not source or str(source).startswith("<"):
            continue
        try:
            c = load_campaign(source)
        except (CampaignError, OSError):
            continue
        if c.name == name:
            return c, f"the campaign file {source}"
    return None


def assemble_and_write(store, campaign, tasks, *, scene_outputs, records=None, attrs=None):
    """Assemble the cube of ``campaign`` from its records and write it, under the cube lock
    (the last writer writes the cube of the most records); returns (cube, path)."""
    with store.cube_lock(campaign.name):
        cube = store.assemble(campaign, tasks, scene_outputs=scene_outputs, records=records)
        cube.attrs.update(attrs or {})
        path = store.write_cube(campaign.name, cube)
    return cube, path


def verified_cube(store, name: str, *, outputs_of, rebuild: bool = True, decode: bool = True):
    """The cube ``name`` verified (decoded as ``xarray.open_dataset`` gives it when
    ``decode``), or rebuilt from its records (module docstring).

    ``outputs_of(scene)``: the scene's declared outputs. Raises FileNotFoundError when there
    is no cube, CubeUnreadable when it fails and cannot (or, ``rebuild=False``, may not) be
    rebuilt; the message says how to rebuild it."""
    from pipeline.campaign import expand
    state, ds, reason = store.check_cube(name, decode=decode)
    if state == "verified":
        return ds
    if state == "foreign":
        log.warning("%s: %s: used as it is", store.cube_path(name), reason)
        return ds
    if state == "missing":
        return store.load_cube(name)  # its FileNotFoundError says which campaign to run
    found = campaign_for_rebuild(store, name) if rebuild else None
    if found is None:
        why = reason + ("" if not rebuild else "; the run log names no campaign to rebuild "
                        "it from")
        raise CubeUnreadable(store.cube_path(name), why)
    campaign, where = found
    tasks = expand(campaign)
    assemble_and_write(store, campaign, tasks, scene_outputs=outputs_of(campaign.scene),
                       attrs={"rebuilt_because": reason, "n_corrupt_recomputed": 0})
    log.warning("%s: %s; rebuilt from its verified task records (%d tasks, %s)",
                store.cube_path(name), reason, len(tasks), where)
    state, ds, reason = store.check_cube(name, decode=decode)
    if state != "verified":  # written and read back just now: a failing disk
        raise CubeUnreadable(store.cube_path(name), f"rebuilt, then {reason}")
    return ds
