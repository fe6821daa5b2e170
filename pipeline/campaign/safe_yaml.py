"""Bounded reading of campaign YAML: file size, text encoding, nesting, aliases, duplicate keys.

``yaml.safe_load`` constructs no objects, but it still lets a small file cost unbounded time
and memory: a 500-byte alias bomb expands to billions of nodes as soon as anything walks the
result, 20,000 nested brackets exhaust the recursion limit, a 60 MB file parses for minutes,
and a duplicate key silently keeps the last value. :func:`load` refuses each of these before
the document is built, from one pass over the parser's event stream (libyaml's C parser when
PyYAML has it; its parser is a state machine, so the pass itself cannot recurse):

- text longer than :data:`MAX_FILE_BYTES` (checked on the file's size, before reading it);
- nesting deeper than :data:`MAX_DEPTH` (a campaign needs 4: top level, grid, axis, range);
- more than :data:`MAX_NODES` nodes once aliases are expanded (counted, never expanded), and
  an alias inside the node it names (a recursive structure);
- a mapping key given twice (named with both lines).

Only then is the document constructed (``SafeLoader``, or its C twin). Every refusal is a
:class:`YamlRefused` whose message is one line without the offending text.
"""
from __future__ import annotations

import os
from pathlib import Path

import yaml

MAX_FILE_BYTES = 64 * 1024
"""Largest campaign file [bytes]. Campaign files are a few kB (the shipped ones under 3 kB);
long sweeps are written as ``{start, stop, num}`` ranges, not as lists of values. At this size
the worst case (a list of 32,000 values) is parsed and checked in under 0.5 s."""

MAX_DEPTH = 20
"""Deepest nesting of mappings and lists accepted (a campaign needs 4)."""

MAX_NODES = 100_000
"""Most YAML nodes a document may have with its aliases expanded (a campaign has tens; no axis
may be longer than the task limit of pipeline.campaign.limits, 100,000 by default)."""

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class YamlRefused(ValueError):
    """A YAML text that is not read: the reason (one line, no file content)."""


def read_text(path: str | os.PathLike) -> str:
    """The UTF-8 text of ``path``, refusing files over MAX_FILE_BYTES before reading them,
    binary files (a NUL byte) and text that is not UTF-8. OSError passes through."""
    with open(Path(path), "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > MAX_FILE_BYTES:
            raise YamlRefused(_too_big(size))
        data = fh.read(MAX_FILE_BYTES + 1)  # a growing or special file: never read more
    if len(data) > MAX_FILE_BYTES:
        raise YamlRefused(_too_big(len(data)))
    return decode(data)


def decode(data: bytes) -> str:
    """``data`` as UTF-8 text (a BOM is dropped); YamlRefused for binary or non-UTF-8 bytes."""
    nul = data.find(b"\x00")
    if nul >= 0:
        raise YamlRefused(f"a binary file (NUL byte at offset {nul}), not a YAML campaign")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise YamlRefused(f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                          f"{exc.start}): save the file as UTF-8") from None


def _too_big(size: int) -> str:
    return (f"{size:,} bytes is more than the {MAX_FILE_BYTES:,} bytes a campaign file may "
            "have (campaign files are a few kB: sweep with {start, stop, num} ranges instead "
            "of long lists)")


def load(text: str):
    """Parse one YAML document with the bounds of this module; YamlRefused if refused,
    yaml.YAMLError if it is not valid YAML."""
    if len(text) > MAX_FILE_BYTES:
        raise YamlRefused(_too_big(len(text.encode("utf-8", "replace"))))
    check_events(yaml.parse(text, Loader=_LOADER))
    return yaml.load(text, Loader=_LOADER)  # noqa: S506 - a SafeLoader (or its C twin)


class _Frame:
    __slots__ = ("mapping", "size", "anchor", "keys", "at_key", "line")

    def __init__(self, mapping, anchor, line):
        self.mapping, self.anchor, self.line = mapping, anchor, line
        self.size = 1
        self.keys: dict = {}
        self.at_key = True


def _line(event) -> int:
    mark = getattr(event, "start_mark", None)
    return mark.line + 1 if mark is not None else 0


def check_events(events) -> None:
    """Walk a YAML event stream: refuse depth > MAX_DEPTH, more than MAX_NODES expanded nodes,
    recursive aliases and duplicate mapping keys (YamlRefused)."""
    stack: list[_Frame] = []
    sizes: dict[str, int] = {}   # anchor -> expanded size of the finished node
    open_anchors: set = set()
    total = 0

    def add(size: int, event, key_text=None):
        nonlocal total
        total += size
        if total > MAX_NODES:
            raise YamlRefused(f"line {_line(event)}: the document expands to more than "
                              f"{MAX_NODES:,} values (aliases counted as copies): a campaign "
                              "has tens; is it an alias bomb?")
        if not stack:
            return
        parent = stack[-1]
        parent.size += size
        if parent.mapping:
            if parent.at_key and key_text is not None:
                first = parent.keys.get(key_text)
                if first is not None:
                    shown = key_text if len(key_text) <= 40 else key_text[:37] + "..."
                    raise YamlRefused(f"line {_line(event)}: duplicate key {shown!r} (first at "
                                      f"line {first}): YAML would silently keep the last; "
                                      "give each key once")
                parent.keys[key_text] = _line(event)
            parent.at_key = not parent.at_key

    for event in events:
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            if len(stack) >= MAX_DEPTH:
                raise YamlRefused(f"line {_line(event)}: nested more than {MAX_DEPTH} levels "
                                  "deep (a campaign needs 4)")
            stack.append(_Frame(isinstance(event, yaml.MappingStartEvent), event.anchor,
                                _line(event)))
            if event.anchor:
                open_anchors.add(event.anchor)
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            frame = stack.pop()
            if frame.anchor:
                open_anchors.discard(frame.anchor)
                sizes[frame.anchor] = frame.size
            total -= frame.size - 1  # its children were counted as they came; count it once
            add(frame.size, event)
        elif isinstance(event, yaml.ScalarEvent):
            if event.anchor:
                sizes[event.anchor] = 1
            add(1, event, key_text=event.value)
        elif isinstance(event, yaml.AliasEvent):
            if event.anchor in open_anchors:
                raise YamlRefused(f"line {_line(event)}: alias *{event.anchor} inside the node "
                                  "it names (a recursive structure)")
            # an undefined alias is left to the parser's own error
            add(sizes.get(event.anchor, 1), event, key_text=None)
