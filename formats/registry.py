"""Readers and writers by format name and extension; third parties add theirs via entry points.

A plugin package declares, in its pyproject.toml,

    [project.entry-points."dlord.formats"]
    myformat = "my_package.dlord_plugin:FORMAT"

where FORMAT is a `FormatSpec` (or a list of them, or a callable returning either).
"""
from __future__ import annotations

import importlib
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dlord.formats.errors import FormatError
from dlord.formats.motion import Motion

ENTRY_POINT_GROUP = "dlord.formats"

# Built-in format modules; each defines FORMATS, a list of FormatSpec. Imported on first use.
_BUILTIN_MODULES = ["dlord.formats.files.bvh", "dlord.formats.files.c3d", "dlord.formats.files.csv_markers", "dlord.formats.files.trc", "dlord.formats.files.mhad_txt",
                    "dlord.formats.files.npz", "dlord.formats.files.gltf", "dlord.formats.files.fbx",
                    "dlord.formats.files.npy_joints"]


@dataclass(frozen=True)
class FormatSpec:
    """One file format. `sniff(path) -> bool` settles extensions that several formats share (.txt, .csv)."""

    name: str
    extensions: tuple[str, ...]
    reader: Callable[..., Motion] | None = None
    writer: Callable[..., None] | None = None
    sniff: Callable[[Path], bool] | None = None
    description: str = ""


_formats: dict[str, FormatSpec] = {}
_loaded = False


def register(spec: FormatSpec) -> FormatSpec:
    """Add or replace a format (later registrations win, so plugins may override built-ins)."""
    _formats[spec.name] = spec
    return spec


def _load() -> None:
    """Register the built-in formats and the plugins, once. Under a lock: writer threads that write a batch's
    first files at once (`dlord sample` of labels reads nothing before) saw a half-filled registry ("no writer
    for extension '.csv' (known: bvh)"). A module that asks for the formats while they load (the same thread)
    sees those registered so far."""
    global _loaded, _loading
    if _loaded:
        return
    with _LOAD_LOCK:
        if _loaded or _loading:
            return
        _loading = True
        try:
            for module in _BUILTIN_MODULES:
                for spec in importlib.import_module(module).FORMATS:
                    register(spec)
            if _may_declare_plugins():
                from importlib.metadata import entry_points

                for ep in entry_points(group=ENTRY_POINT_GROUP):
                    obj = ep.load()
                    obj = obj() if callable(obj) and not isinstance(obj, FormatSpec) else obj
                    for spec in obj if isinstance(obj, (list, tuple)) else [obj]:
                        register(spec)
        finally:
            _loaded, _loading = True, False  # (once, as before: a plugin that fails to load is not retried)


_LOAD_LOCK = threading.RLock()
_loading = False


def _may_declare_plugins() -> bool:
    """Whether a distribution on sys.path may declare the entry-point group: a look at the entry_points.txt files
    importlib.metadata would read, since importing it costs 30-80 ms of a one-pair `stylize`. Whatever the look
    does not cover (a zip or egg on the path, another distribution finder, an unreadable folder) says yes."""
    import sys

    for finder in sys.meta_path:
        if hasattr(finder, "find_distributions") and getattr(finder, "__name__", "") != "PathFinder":
            return True
    tag = f"[{ENTRY_POINT_GROUP}]"
    for entry in sys.path:
        folder = entry or "."
        if not os.path.isdir(folder):
            if os.path.exists(folder):
                return True  # a zip archive
            continue
        try:
            names = os.listdir(folder)
        except OSError:
            return True
        for name in names:
            low = name.lower()
            if low.endswith(".egg"):
                return True
            if low.endswith((".dist-info", ".egg-info")):
                try:
                    with open(os.path.join(folder, name, "entry_points.txt"), encoding="utf-8",
                              errors="replace") as handle:
                        if tag in handle.read():
                            return True
                except FileNotFoundError:
                    continue
                except OSError:
                    if os.path.isdir(os.path.join(folder, name)):
                        return True
    return False


def formats() -> dict[str, FormatSpec]:
    _load()
    return dict(_formats)


def get(name: str) -> FormatSpec:
    _load()
    try:
        return _formats[name.lower()]
    except KeyError:
        raise FormatError(None, f"unknown format '{name}' (known: {', '.join(sorted(_formats))})") from None


def _suffix(path: Path) -> str:
    return path.suffix.lower().lstrip(".")


def for_path(path: str | os.PathLike, *, want: str, format: str | None = None) -> FormatSpec:
    """The format that reads (want='reader') or writes (want='writer') `path`."""
    _load()
    path = Path(path)
    if format:
        spec = get(format)
        if getattr(spec, want) is None:
            raise FormatError(path, f"format '{spec.name}' has no {want}")
        return spec
    ext = _suffix(path)
    candidates = [s for s in _formats.values() if ext in s.extensions and getattr(s, want) is not None]
    if not candidates:
        known = sorted({e for s in _formats.values() if getattr(s, want) for e in s.extensions})
        what = f"extension '.{ext}'" if ext else "a file without an extension"  # (it was "extension '.'")
        raise FormatError(path, f"no {want} for {what} (known: {', '.join(known)})")
    if len(candidates) > 1 and want == "reader":
        for spec in candidates:
            if spec.sniff is not None and spec.sniff(path):
                return spec
    return candidates[0]
