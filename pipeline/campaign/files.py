"""Campaign files: where a bare name resolves (``campaigns/``), bounded reading
(:mod:`pipeline.campaign.safe_yaml`), parsing, then validation (:mod:`pipeline.campaign.validation`)."""
from __future__ import annotations

import os
from pathlib import Path

import yaml

from pipeline.campaign import safe_yaml
from pipeline.campaign.document import Campaign
from pipeline.campaign.limits import Limits
from pipeline.campaign.validation import validate
from pipeline.errors import CampaignError

__all__ = ["project_root", "resolve_path", "load_campaign", "parse_campaign"]


def project_root(start: str | os.PathLike | None = None) -> Path | None:
    """The first directory from ``start`` (default cwd) upwards holding pyproject.toml and
    campaigns/; else the checkout this package was imported from (editable install); else None."""
    here = Path(start or os.getcwd()).resolve()
    for d in (here, *here.parents):
        if (d / "pyproject.toml").is_file() and (d / "campaigns").is_dir():
            return d
    d = Path(__file__).resolve().parent.parent
    if (d / "pyproject.toml").is_file() and (d / "campaigns").is_dir():
        return d
    return None


def resolve_path(path: str | os.PathLike) -> Path:
    """A campaign file: ``path`` if it exists, else ``campaigns/<path>`` (``.yaml`` optional)."""
    p = Path(path)
    if p.is_file():
        return p
    root = project_root()
    candidates = []
    for base in ([root / "campaigns"] if root else []) + [Path("campaigns")]:
        candidates += [base / p, base / (p.name + ".yaml")]
    for c in candidates:
        if c.is_file():
            return c
    if p.is_dir():
        raise CampaignError(_directory_message(path, p))
    raise CampaignError(f"{path}: no such campaign file (looked in ., "
                        f"{root / 'campaigns' if root else 'campaigns'})")


def _directory_message(path, p: Path) -> str:
    """A directory given where a campaign file belongs: say so, with the files it holds."""
    try:
        found = sorted(q.name for q in p.iterdir() if q.suffix in (".yaml", ".yml"))
    except OSError:
        found = []
    shown = ", ".join(found[:5]) + (", ..." if len(found) > 5 else "")
    inside = (f"; it holds {shown}: give one of them, e.g. {Path(path) / found[0]}" if found
              else "; give a campaign .yaml file")
    return f"{path}: is a directory, not a campaign file{inside}"


def _tab_hint(text: str) -> str:
    """' (line N is indented with a tab: ...)' when a line's indentation holds a tab."""
    for n, line in enumerate(text.splitlines(), 1):
        indent = line[: len(line) - len(line.lstrip(" \t"))]
        if "\t" in indent:
            return (f" (line {n} is indented with a tab: YAML indents with spaces only; "
                    "replace the tabs by spaces)")
    return ""


def load_campaign(path: str | os.PathLike, *, limits: Limits | None = None) -> Campaign:
    """Read, parse and validate a campaign file (bare names resolve in ``campaigns/``).

    ``limits``: the size limits (default: :meth:`pipeline.campaign.limits.Limits.from_env`)."""
    p = resolve_path(path)
    try:
        text = safe_yaml.read_text(p)
    except safe_yaml.YamlRefused as exc:
        raise CampaignError(f"{path}: {exc}") from None
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    return parse_campaign(text, source=str(path), default_name=p.stem, limits=limits)


def parse_campaign(text: str, *, source: str = "<string>", default_name: str | None = None,
                   limits: Limits | None = None) -> Campaign:
    """Parse YAML text (bounded: :func:`pipeline.campaign.safe_yaml.load`) and validate it (see
    :func:`validate`)."""
    try:
        doc = safe_yaml.load(text)
    except safe_yaml.YamlRefused as exc:
        raise CampaignError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())  # one line: PyYAML's message spans several
        if len(reason) > 300:
            reason = reason[:297] + "..."
        raise CampaignError(f"{source}: not valid YAML{_tab_hint(text)}: {reason}") from None
    return validate(doc, source=source, text=text, default_name=default_name, limits=limits)
