"""The pipeline's log messages (logger ``pipeline``) on stderr, for scripts and notebooks."""
from __future__ import annotations

import logging
import sys

__all__ = ["configure_logging", "dask_log_level"]

log = logging.getLogger("pipeline.execute")


def configure_logging(level: int | str = "INFO", *, stream=None) -> logging.Handler:
    """Send the pipeline's messages (logger ``pipeline``) to ``stream`` (stderr) at ``level``
    (a logging level or its name: "DEBUG", "INFO", "WARNING", ...); returns the handler.

    Calling it again replaces the handler. At DEBUG the messages carry the logger name and
    dask's own log messages are let through as well."""
    if isinstance(level, str):
        names = {"DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARNING": logging.WARNING,
                 "ERROR": logging.ERROR, "CRITICAL": logging.CRITICAL}
        if level.upper() not in names:
            raise ValueError(f"unknown log level {level!r}; expected one of "
                             + ", ".join(names))
        level = names[level.upper()]
    logger = logging.getLogger("pipeline")
    for h in list(logger.handlers):
        if getattr(h, "_pipeline_handler", False):
            logger.removeHandler(h)
    handler = logging.StreamHandler(stream or sys.stderr)
    handler._pipeline_handler = True
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"
                                           if level <= logging.DEBUG else "%(message)s"))
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    return handler


def dask_log_level() -> int:
    return logging.WARNING if log.getEffectiveLevel() <= logging.DEBUG else logging.CRITICAL
