"""The pipeline's exceptions (STYLE.md point 12).

- :class:`CampaignError` (a ``ValueError``): bad user input, raised before anything runs or is
  written. Its message names the file, the key and the reason, e.g.
  ``campaigns/fig10.yaml: grid.ell[3]: expected a number greater than zero, got -0.5``.
- :class:`TaskFailed`: one task's scene raised; carries the task key. The runner records the
  failure (status ``failed`` plus the message) and goes on with the other tasks.
- :class:`StoreCorrupted` (a ``RuntimeError``): records that cannot be trusted (unreadable, or
  a stored key that does not match the stored parameters); carries the task keys.
- :class:`CubeUnreadable` (a ``RuntimeError``): a stored cube that exists but cannot be read.
- :class:`StoreError` (a ``RuntimeError``): the results directory cannot be used (read-only,
  full disk, a directory where a record belongs); names the path and what to do.
- :class:`ExecutionError` (a ``RuntimeError``): dask cannot run the tasks (an unreachable or
  lost scheduler, workers with other code, a script without the ``__main__`` guard).
- :class:`CampaignInterrupted` (a ``KeyboardInterrupt``): Ctrl-C; says how many tasks are stored.
"""
from __future__ import annotations


class CampaignError(ValueError):
    """A campaign file (or a campaign dict) that cannot be run; nothing has been written."""


class TaskFailed(RuntimeError):
    """A task whose scene raised. ``key`` is the task hash, ``reason`` the error text."""

    def __init__(self, key: str, reason: str):
        super().__init__(f"task {key[:12]}: {reason}")
        self.key = key
        self.reason = reason


class StoreCorrupted(RuntimeError):
    """Records that are unreadable or whose stored key does not match their parameters."""

    def __init__(self, keys, reason: str = "unreadable or mismatched record"):
        self.keys = tuple(keys)
        shown = ", ".join(k[:12] for k in self.keys[:5])
        more = f" and {len(self.keys) - 5} more" if len(self.keys) > 5 else ""
        super().__init__(f"{reason}: {shown}{more}")


class CubeUnreadable(RuntimeError):
    """A stored cube (``results/<name>.nc``) that exists but cannot be read. ``path`` is the
    file, ``reason`` what went wrong; rerunning the campaign rebuilds it from the records."""

    def __init__(self, path, reason: str):
        self.path = path
        self.reason = reason
        name = getattr(path, "stem", str(path))
        super().__init__(f"{path}: cannot read the cube ({reason}): it is damaged or not a "
                         f"cube; rerun `python -m pipeline campaign {name}.yaml` to rebuild it "
                         "from the stored records")


class StoreError(RuntimeError):
    """The results directory cannot be written or read as a store (read-only, full disk, a
    file or directory in the wrong place, a planted link). The message names the path and
    says what to do; every record written before it stays valid."""

    def __init__(self, path, reason: str, advice: str = ""):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}" + (f"; {advice}" if advice else ""))


class ExecutionError(RuntimeError):
    """The dask side cannot run the campaign: a scheduler that cannot be reached or was lost,
    workers that do not start or run other code, a script without the ``__main__`` guard.
    Every record finished before it stays stored; a rerun computes the rest."""


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped a campaign: ``stored`` of its ``total`` unique tasks have
    records (None: stopped before any task ran), the rest are computed by the next run. A
    KeyboardInterrupt, so that a notebook or script treats it as the interrupt it is."""

    def __init__(self, stored: int | None, total: int, name: str = ""):
        self.stored, self.total, self.name = stored, total, name
        what = ("before any task ran; rerun to start" if stored is None
                else f"{stored} of {total} tasks stored; rerun to resume")
        super().__init__(f"{name + ': ' if name else ''}interrupted: {what}")
