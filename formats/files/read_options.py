"""The reading options a user may give for any motion file (`--allow-truncated`, `--markers`, `--units`, `--up`).

Defined once so that every command, and preprocess's worker processes (the record is picklable), read a file the
same way. Each option goes to the readers that take it (C3D and TRC take allow_truncated, C3D takes markers);
units and up axis are overrides applied to whatever the reader found, for every format; a given up axis is kept
in motion.meta["up_declared"], so that what maps a body (`humanoid.to_canonical`) takes it over the body's look.
"""
from __future__ import annotations

import inspect
import os
from dataclasses import dataclass

from dlord.formats.motion import Motion


def truncated(promised: int, found: int) -> str:
    """The reason a C3D / TRC file holding fewer frames than its header promises is refused, saying what a user
    can do (the library's keyword is `allow_truncated=True`)."""
    if not found:  # (nothing --allow-truncated could read)
        return f"truncated: header promises {promised} frames, file holds none"
    return (f"truncated: header promises {promised} frames, file holds {found} (pass --allow-truncated to read the "
            f"{found} it holds)")


@dataclass(frozen=True)
class ReadOptions:
    allow_truncated: bool = False  # read the frames a file holds when its header promises more
    markers: str | None = None  # C3D: "all" keeps model outputs (angles, forces ...) too; or "A,B,C" labels
    units: str | None = None  # override the file's (or the guessed) units
    up_axis: str | None = None  # override the file's (or the convention's) up axis

    def reader_options(self, reader) -> dict:
        """The options `reader` takes, as keyword arguments. Units and up axis go to the readers that take them, so
        that a reader which would otherwise detect them (BVH) does not; `read` sets them on the others' motions."""
        accepted = inspect.signature(reader).parameters
        options = {}
        if self.units and "units" in accepted:
            options["units"] = self.units
        if self.up_axis:
            for name in ("up_axis", "up"):
                if name in accepted:
                    options[name] = self.up_axis
        if self.allow_truncated and "allow_truncated" in accepted:
            options["allow_truncated"] = True
        if self.markers and "markers" in accepted:
            labels = [m.strip() for m in self.markers.split(",") if m.strip()]
            options["markers"] = "all" if self.markers.strip() == "all" else labels
        return options

    def read(self, path: str | os.PathLike, format: str | None = None, channels: bool | str = True) -> Motion:
        """`path` read with these options. channels, for a reader that keeps local channels (BVH: rotations,
        translations; `read_bvh(channels=...)`): True exact, "float32" as a prior (half the memory), False the
        caller needs positions only."""
        from dlord import formats
        from dlord.formats import registry

        if not os.path.isfile(path):  # formats.read names what is wrong (no such file, a folder)
            return formats.read(path, format=format)
        reader = registry.for_path(path, want="reader", format=format).reader
        options = self.reader_options(reader)
        if channels is not True and "channels" in inspect.signature(reader).parameters:
            options["channels"] = channels
        motion = formats.read(path, format=format, **options)
        if self.units:
            motion.units = self.units
            motion.meta.pop("units_guessed", None)
        if self.up_axis:  # the user's word: the humanoid mapping takes it over its own guess (`to_canonical`)
            motion.up_axis = motion.meta["up_declared"] = self.up_axis
            motion.meta.pop("up_guessed", None)
        return motion
