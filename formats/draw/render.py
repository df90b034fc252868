"""Motion as pictures: stick-figure videos (GIF, MP4) and key-frame contact sheets (PNG), headless.

    render([style, content, output], "out.gif", labels=["style", "content", "output"], fps=15, trail="left_ankle")

Every panel shares one fixed orthographic camera (same direction, same scale) over a floor grid, Z up after the
cache's axis handling (`normalize.up_rotation`), in metres where the units are known. Inputs of different lengths
or frame rates are resampled onto one time axis at the output rate; a shorter clip holds its last frame.
The drawing is plain 2-D matplotlib (Agg) on points we project ourselves, with the static parts (grid, captions)
drawn once and only the figures redrawn per frame (blitting). matplotlib, Pillow and ffmpeg are imported lazily.
"""
from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from dlord.formats.draw import plotstyle
from dlord.formats.atomic import atomic_path
from dlord.formats.errors import FormatError
from dlord.formats.motion import Motion
from dlord.formats.body.skeleton import drop_static_roots
from dlord.formats.draw.scene import DrawingClip, camera_azimuth, drawing_clips, grid_step, horizontal_centre

OUTPUT_KINDS = ("gif", "mp4", "png")
DEFAULT_KEYFRAMES = 6
MAX_DEFAULT_FPS = 30.0  # GIF delays are in 1/100 s, and more frames rarely help judge a motion
MAX_GIF_FPS = 50.0  # a GIF delay under 2/100 s is played as 1/10 s by browsers: a faster --fps is drawn at 50
ELEVATION_DEG = 15.0
VIDEO_INSTALL_HINT = "MP4 needs ffmpeg: pip install 'dlord[video]' (it ships one), or write a .gif"


class Camera:
    """Orthographic projection from azimuth / elevation: screen (x right, y up) and depth (larger = nearer)."""

    def __init__(self, azimuth: float, elevation: float = np.deg2rad(ELEVATION_DEG)):
        towards_camera = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                   np.sin(elevation)])
        right = np.cross(-towards_camera, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, -towards_camera)
        self.basis = np.stack([right, up, towards_camera], axis=1)  # columns: screen x, screen y, depth

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        view = points @ self.basis
        return view[..., :2], view[..., 2]


@dataclass
class _Frame:
    """Where one panel looks: `origin` (a ground point at floor height) sits at the same screen spot in every
    panel, so one set of view limits is one camera for all; the floor grid covers [lo, hi] in the ground plane."""

    origin: np.ndarray  # [3]
    lo: np.ndarray  # [2]
    hi: np.ndarray  # [2]

    def corners(self) -> np.ndarray:
        """[4, 3] the grid's corners relative to the origin."""
        return np.array([[x, y, self.origin[2]] for x in (self.lo[0], self.hi[0]) for y in (self.lo[1], self.hi[1])]) \
            - self.origin


def _floor_lines(frame: _Frame) -> np.ndarray:
    """[L, 2, 3] lines of the world's floor grid inside the frame (they stay put in the world as a view moves)."""
    step = grid_step(float(np.max(frame.hi - frame.lo)))
    lines = []
    for axis in (0, 1):
        other = 1 - axis
        for value in np.arange(np.ceil(frame.lo[axis] / step) * step, frame.hi[axis] + 1e-9, step):
            a, b = np.full(3, frame.origin[2]), np.full(3, frame.origin[2])
            a[axis] = b[axis] = value
            a[other], b[other] = frame.lo[other], frame.hi[other]
            lines.append((a, b))
    return np.array(lines).reshape(-1, 2, 3)


def _view_limits(camera: Camera, relative_points: list[np.ndarray], aspect: float) -> tuple[tuple, tuple]:
    """Screen limits holding every point (relative to its panel's origin), padded and widened to the panel aspect."""
    screen = np.concatenate([camera.project(p.reshape(-1, 3))[0] for p in relative_points])
    screen = screen[np.isfinite(screen).all(axis=1)]
    (x0, y0), (x1, y1) = screen.min(0), screen.max(0)
    pad = 0.04 * max(x1 - x0, y1 - y0, 1e-9)
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    width, tall = x1 - x0, y1 - y0
    if width / tall < aspect:
        grow = (tall * aspect - width) / 2
        x0, x1 = x0 - grow, x1 + grow
    else:
        grow = (width / aspect - tall) / 2
        y0, y1 = y0 - grow, y1 + grow
    return (x0, x1), (y0, y1)


def _floor_height(clip: DrawingClip) -> float:
    return float(np.nanmin(clip.source_positions[..., 2]))


def _body_height(clip: DrawingClip) -> float:
    return max(float(np.nanmax(clip.source_positions[..., 2])) - _floor_height(clip), 1e-9)


def _video_frames(clips: list[DrawingClip]) -> list[_Frame]:
    """The fixed camera: each panel is centred on its clip's whole ground-plane extent, the grid a bit beyond."""
    frames = []
    for clip in clips:
        p = clip.source_positions
        lo, hi = np.nanmin(p[..., :2], axis=(0, 1)), np.nanmax(p[..., :2], axis=(0, 1))
        margin = 0.15 * _body_height(clip)
        centre = (lo + hi) / 2
        frames.append(_Frame(np.array([centre[0], centre[1], _floor_height(clip)]), lo - margin, hi + margin))
    return frames


def _sheet_reach(clips: list[DrawingClip]) -> float:
    """Half width of the square floor patch around a figure that holds every pose of every clip."""
    reach = 0.0
    for clip in clips:
        p = clip.source_positions
        reach = max(reach, float(np.nanmax(np.abs(p[..., :2] - horizontal_centre(p)[:, None, :]))))
        reach = max(reach, 0.35 * _body_height(clip))
    return 1.15 * reach


def _key_frame(clip: DrawingClip, index: int, reach: float) -> _Frame:
    """The floor patch of a sheet's cell: about the figure at frame `index`, or where the nearest frame that shows
    some of it puts it (a frame of no marker seen: BTK's Gait.c3d starts with one, and its centre is NaN)."""
    centre = horizontal_centre(clip.source_positions[index])
    if not np.isfinite(centre).all():  # (the whole clip's centres only then: a sheet asks for up to 100 frames)
        centres = horizontal_centre(clip.source_positions)
        seen = np.flatnonzero(np.isfinite(centres).all(axis=1))
        centre = centres[seen[np.argmin(np.abs(seen - index))]]
    return _Frame(np.array([centre[0], centre[1], _floor_height(clip)]), centre - reach, centre + reach)


def _caption_size(text: str, width_px: float) -> float:
    """The style's font size, shrunk so that `text` fits in width_px (DejaVu Sans: about 0.6 em per character)."""
    per_point = 0.6 * plotstyle.DPI / 72.0
    return float(np.clip(0.95 * width_px / (max(len(text), 1) * per_point), 5.0, plotstyle.FONT_SIZE))


class _Panel:
    """One clip's axes: static floor grid, and the artists that change per frame."""

    def __init__(self, fig, rect, clip: DrawingClip, camera: Camera, frame: _Frame, limits: tuple, animated: bool):
        from matplotlib.collections import LineCollection

        self.clip, self.camera, self.origin = clip, camera, frame.origin
        ax = fig.add_axes(rect)
        ax.set_axis_off()
        ax.set_xlim(*limits[0])
        ax.set_ylim(*limits[1])
        grid, _ = camera.project(_floor_lines(frame) - self.origin)
        ax.add_collection(LineCollection(grid, colors=plotstyle.FLOOR_GRID, linewidths=0.6, zorder=0))
        self.colours = np.array([plotstyle.SIDE_COLOURS[clip.sides[c]] for _, c in clip.bones], dtype=object)
        self.point_colours = [plotstyle.SIDE_COLOURS[s] for s in clip.sides]
        self.bones = LineCollection([], linewidths=2.0, capstyle="round", zorder=2, animated=animated)
        ax.add_collection(self.bones)
        self.points = ax.scatter([], [], s=6, zorder=3, animated=animated)
        (self.trail,) = ax.plot([], [], color=plotstyle.TRAIL, linewidth=1.2, zorder=1, animated=animated)
        self.ax = ax

    @property
    def artists(self) -> list:
        return [self.trail, self.bones, self.points]

    def show(self, pose: np.ndarray, trail_path: np.ndarray | None) -> None:
        """Pose [J, 3] (world, Z up); bones far from the camera are drawn first."""
        screen, depth = self.camera.project(pose - self.origin)
        bones = self.clip.bones
        if len(bones):
            order = np.argsort(depth[bones].mean(axis=1))
            self.bones.set_segments(screen[bones[order]])
            self.bones.set_color(list(self.colours[order]))
            self.points.set_offsets(np.zeros((0, 2)))
        else:
            visible = np.isfinite(screen).all(axis=1)
            self.points.set_offsets(screen[visible])
            self.points.set_color([c for c, v in zip(self.point_colours, visible) if v])
        if trail_path is not None:
            path, _ = self.camera.project(trail_path - self.origin)
            self.trail.set_data(path[:, 0], path[:, 1])


# ------------------------------------------------------------------------------------------------ output
def find_ffmpeg() -> str | None:
    """The ffmpeg of the `dlord[video]` extra (imageio-ffmpeg), else one on PATH."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return shutil.which("ffmpeg")
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return shutil.which("ffmpeg")


def _gif_palette():
    """One fixed palette for every frame: ramps from the background to each style colour (anti-aliased edges).

    A shared palette keeps colours steady between frames and lets the GIF encoder reuse unchanged pixels.
    """
    from PIL import Image

    ends = [plotstyle.LEFT, plotstyle.RIGHT, plotstyle.CENTRE, plotstyle.TRAIL, plotstyle.FLOOR_GRID, plotstyle.TEXT]
    background = np.array(plotstyle.hex_to_rgba(plotstyle.BACKGROUND)[:3])
    colours = [background]
    for end in ends:
        rgb = np.array(plotstyle.hex_to_rgba(end)[:3])
        colours += [background + (rgb - background) * w for w in np.linspace(0.1, 1.0, 24)]
    grid = np.array(plotstyle.hex_to_rgba(plotstyle.FLOOR_GRID)[:3])
    for end in ends[:4]:  # lines crossing the grid
        rgb = np.array(plotstyle.hex_to_rgba(end)[:3])
        colours += [grid + (rgb - grid) * w for w in np.linspace(0.2, 0.8, 4)]
    table = (np.clip(np.array(colours[:256]), 0, 1) * 255).round().astype(np.uint8)
    palette = Image.new("P", (1, 1))
    palette.putpalette(table.reshape(-1).tolist() + [0] * (768 - table.size))
    return palette


class _GifSink:
    """Frames kept as palette images (1 byte a pixel), written as one looping GIF when the render succeeds."""

    def __init__(self, tmp: Path, fps: float):
        self.tmp, self.fps, self.frames, self.palette = tmp, fps, [], _gif_palette()

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image

        self.frames.append(Image.fromarray(rgb).quantize(palette=self.palette, dither=Image.Dither.NONE))

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.frames[0].save(self.tmp, format="GIF", save_all=True, append_images=self.frames[1:], loop=0,
                                duration=gif_delays(len(self.frames), self.fps), disposal=1)


def gif_delays(n_frames: int, fps: float) -> list[int]:
    """Each frame's delay in ms, whole hundredths of a second (all a GIF holds) that add up to the clip's time: one
    delay of round(1000 / fps) ms is stored as 3/100 s at 30 fps, and every GIF played 11 % fast (a 5.83 s take in
    5.28 s); 3, 3, 4, 3, 3, 4 ... plays it in time."""
    ticks = np.round(np.arange(n_frames + 1) * 100.0 / fps)
    return (np.diff(ticks) * 10).astype(int).tolist()


class _Mp4Sink:
    """Raw RGB frames piped into ffmpeg (H.264, yuv420p: plays everywhere)."""

    def __init__(self, tmp: Path, fps: float, size: tuple[int, int], ffmpeg: str, path: Path):
        self.path = path
        command = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                   "-s", f"{size[0]}x{size[1]}", "-r", f"{fps:g}", "-i", "-", "-an", "-c:v", "libx264",
                   "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(tmp)]
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.PIPE)

    def add(self, rgb: np.ndarray) -> None:
        try:
            self.process.stdin.write(np.ascontiguousarray(rgb).tobytes())
        except BrokenPipeError:
            self._raise_failure()

    def _raise_failure(self):
        lines = self.process.communicate()[1].decode(errors="replace").strip().splitlines()
        reason = lines[-1] if lines else f"exit status {self.process.returncode}"
        raise FormatError(self.path, f"ffmpeg failed: {reason}")

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.process.kill()
            self.process.communicate()
            return
        self.process.communicate()
        if self.process.returncode != 0:
            self._raise_failure()


def picture_output(path: Path) -> tuple[str, str | None]:
    """(the kind of picture `path` asks for: gif, mp4, png; the ffmpeg an MP4 is encoded with, None for the
    others); FormatError for another kind, or for an MP4 without ffmpeg (checked before anything is drawn, or a
    command that renders last would fail after its other outputs). ffmpeg is looked up once: a command that checked
    its pictures before its work gives it to `render`."""
    if str(path) == "-":
        raise FormatError(path, "a picture cannot be written to stdout; give a .gif, .mp4 or .png file name")
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if not kind:
        raise FormatError(path, "no extension to tell the picture's kind: give a .gif, .mp4 or .png file name")
    if kind not in OUTPUT_KINDS:
        raise FormatError(path, f"cannot render to '.{kind}' (use .gif, .mp4 or .png)")
    ffmpeg = find_ffmpeg() if kind == "mp4" else None
    if kind == "mp4" and ffmpeg is None:
        raise FormatError(path, VIDEO_INSTALL_HINT)
    return kind, ffmpeg


def default_size(kind: str, n_inputs: int, keyframes: int = DEFAULT_KEYFRAMES) -> tuple[int, int]:
    if kind == "png":
        return 150 * keyframes, 200 * n_inputs + 20
    return min(360 * n_inputs, 1440), 360


# ------------------------------------------------------------------------------------------------ render
def render(motions: Sequence[Motion], path, labels: Sequence[str] | None = None, fps: float | None = None,
           size: tuple[int, int] | None = None, trail: str | None = None, keyframes: int | None = None,
           on_frame: Callable[[int, int], None] | None = None, ffmpeg: str | None = None) -> dict:
    """Draw `motions` side by side into `path` (.gif / .mp4 video, or a .png sheet of `keyframes` poses per input).

    labels: one caption per motion (default: file names). fps: output rate (default: the fastest input's, at
    most 30). size: (width, height) pixels of the whole picture. trail: a joint whose path is drawn (`trail_joint`).
    on_frame(done, total) is called after each frame (or key frame). ffmpeg: the one `picture_output` found for
    an MP4 (a command that checked its pictures first), None: looked up here. Returns {"frames", "fps", "size",
    "kind"}.
    Written atomically; bad inputs raise FormatError.
    """
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if ffmpeg is None or kind != "mp4":
        kind, ffmpeg = picture_output(path)  # (ffmpeg looked up once, here or by the caller)
    motions = [drop_static_roots(m) for m in motions]
    if not motions:
        raise FormatError(path, "nothing to render (no input motions)")
    if labels is not None and len(labels) != len(motions):
        raise FormatError(path, f"{len(labels)} labels for {len(motions)} inputs")
    if keyframes is not None and kind != "png":
        raise FormatError(path, "key frames are drawn into a .png contact sheet, not a video")
    if fps is not None and kind == "png":
        raise FormatError(path, "a frame rate is a video's: a .png sheet draws --keyframes poses, evenly over time")
    if fps is not None and not fps > 0:
        raise FormatError(path, f"fps must be positive, got {fps}")
    keyframes = keyframes if keyframes is not None else DEFAULT_KEYFRAMES
    if kind == "png" and keyframes < 1:
        raise FormatError(path, f"need at least one key frame, got {keyframes}")
    width, height = size if size is not None else default_size(kind, len(motions), keyframes)
    if kind == "mp4":
        width, height = width - width % 2, height - height % 2  # H.264 in yuv420p needs even sizes
    if width < 16 or height < 16:
        raise FormatError(path, f"size {width}x{height} is too small (at least 16x16)")
    out_fps = float(fps) if fps else min(max(m.fps for m in motions), MAX_DEFAULT_FPS)
    if kind == "gif":
        out_fps = min(out_fps, MAX_GIF_FPS)
    clips, times = drawing_clips(motions, labels, out_fps, trail)
    camera = Camera(camera_azimuth(clips, motions))
    if kind == "png":
        return _render_sheet(clips, camera, path, (width, height), keyframes, on_frame)
    return _render_video(clips, camera, path, kind, (width, height), out_fps, times, ffmpeg, on_frame)


@plotstyle.styled
def _render_video(clips, camera, path, kind, size, fps, times, ffmpeg, on_frame) -> dict:
    width, height = size
    fig = plotstyle.figure(width, height)
    frames = _video_frames(clips)
    caption_px = 2.2 * plotstyle.FONT_SIZE * plotstyle.DPI / 72.0
    top = 1.0 - caption_px / height
    panel_w = width / len(clips)
    every = max(1, len(times) // 200)  # the view holds every pose; a few hundred of them find its limits
    limits = _view_limits(camera, [c.positions[::every] - f.origin for c, f in zip(clips, frames)]
                          + [f.corners() for f in frames], panel_w / (height * top))
    panels = []
    for i, (clip, frame) in enumerate(zip(clips, frames)):
        panels.append(_Panel(fig, [i / len(clips), 0.0, 1.0 / len(clips), top], clip, camera, frame, limits,
                             animated=True))
        fig.text((i + 0.5) / len(clips), 1.0 - 0.5 * caption_px / height, clip.label, ha="center", va="center",
                 fontsize=_caption_size(clip.label, panel_w))
    clock = fig.text(0.995, 0.01, "", ha="right", va="bottom", fontsize=plotstyle.FONT_SIZE - 2,
                     color=plotstyle.TEXT, animated=True)
    canvas = fig.canvas
    canvas.draw()  # everything static; animated artists are skipped
    background = canvas.copy_from_bbox(fig.bbox)
    with atomic_path(path, suffix=f".{kind}") as tmp, \
            (_GifSink(tmp, fps) if kind == "gif" else _Mp4Sink(tmp, fps, size, ffmpeg, path)) as sink:
        for k, t in enumerate(times):
            canvas.restore_region(background)
            for panel in panels:
                clip = panel.clip
                panel.show(clip.positions[k], clip.positions[: k + 1, clip.trail] if clip.trail is not None else None)
                for artist in panel.artists:
                    panel.ax.draw_artist(artist)
            clock.set_text(f"{t:5.2f} s")
            fig.draw_artist(clock)
            sink.add(np.asarray(canvas.buffer_rgba())[..., :3].copy())
            if on_frame:
                on_frame(k + 1, len(times))
    return {"frames": len(times), "fps": fps, "size": (width, height), "kind": kind}


@plotstyle.styled
def _render_sheet(clips, camera, path, size, keyframes, on_frame) -> dict:
    """Rows = inputs, columns = key frames evenly spaced over each input's own length; the view follows the
    figure (the floor grid shows how far it went), the scale is shared by every cell."""
    width, height = size
    fig = plotstyle.figure(width, height)
    reach = _sheet_reach(clips)
    label_px = 1.8 * plotstyle.FONT_SIZE * plotstyle.DPI / 72.0
    row_h = height / len(clips)
    cell_w = width / keyframes
    relative = []
    for clip in clips:
        p = clip.source_positions[:: max(1, clip.source_positions.shape[0] // 200)]
        ground = np.concatenate([horizontal_centre(p), np.full((len(p), 1), _floor_height(clip))], axis=1)
        relative += [p - ground[:, None, :], _key_frame(clip, 0, reach).corners()]
    limits = _view_limits(camera, relative, cell_w / (row_h - label_px))
    total, done = len(clips) * keyframes, 0
    for r, clip in enumerate(clips):
        top = 1.0 - r * row_h / height
        fig.text(0.005, top - 0.5 * label_px / height, clip.label, ha="left", va="center",
                 fontsize=_caption_size(clip.label, width))
        source = clip.source_positions
        for c, index in enumerate(np.linspace(0, source.shape[0] - 1, keyframes).round().astype(int)):
            rect = [c / keyframes, top - row_h / height, 1.0 / keyframes, (row_h - label_px) / height]
            panel = _Panel(fig, rect, clip, camera, _key_frame(clip, index, reach), limits, animated=False)
            panel.show(source[index], source[: index + 1, clip.trail] if clip.trail is not None else None)
            panel.ax.text(0.5, 0.02, f"{index / clip.fps:.2f} s", transform=panel.ax.transAxes, ha="center",
                          va="bottom", fontsize=plotstyle.FONT_SIZE - 2)
            done += 1
            if on_frame:
                on_frame(done, total)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=plotstyle.DPI)
    return {"frames": total, "fps": None, "size": (width, height), "kind": "png"}
