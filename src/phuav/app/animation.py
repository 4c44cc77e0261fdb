"""A 3D animation of a run: ``phuav run NAME --animate`` writes ``animation.gif``.

Each frame draws the vehicle at one logged pose: its body frame Ψ_B (x red,
y green, z blue), the arms to the rotors with each rotor's disc and a thrust
line along its axis (length ∝ thrust / max thrust), the end-effector rod to
the tip, the desired frame Ψ_CS set-point (dashed axes), the trace of the
centre of mass and of the tip so far, and the wall, if the run had one, with
the contact point and the contact force while the tip touches it.  The frame
reads the time, the playback speed and the normal force.  Uses matplotlib's
object API (no display needed); GIFs are written with Pillow, MP4s with the
ffmpeg of the ``video`` extra (imageio-ffmpeg); both from one rendering.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["animate", "mp4_available"]

_AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # x, y, z
_DISC_POINTS = 24


#: Frame size: 6.4 x 5.6 in at 100 dpi, 640 x 560 pixels (a multiple of 16,
#: as H.264 wants).
FIGSIZE = (6.4, 5.6)

#: Length of the drawn contact force: metres per newton.
FORCE_SCALE = 0.04

#: The contact point and force (magenta: no other part of the scene has it).
CONTACT_COLOR = "#e7298a"


def animate(
    result,
    path,
    *,
    vehicle=0,
    fps: int = 20,
    speed: float | None = None,
    max_frames: int = 300,
    model=None,
    dpi: int = 100,
    progress=None,
):
    """Write a 3D animation of one vehicle of a run (GIF, MP4, or both in one pass).

    Parameters
    ----------
    result : Result
        The run; uses ``series["H"]`` and ``series["HID"]`` (K, N, 4, 4),
        ``series["lam"]`` for the thrust lines and, when present,
        ``result.meta["scenario"]`` for the wall and the vehicle's geometry.
    path : str or Path, or a list of them
        Output file(s): ``.gif`` (Pillow) or ``.mp4`` (H.264, needs the
        ``video`` extra: ``pip install "phuav[video]"``).  Several paths are
        written from one rendering of the frames.
    vehicle : int or Multirotor, default 0
        Index of the vehicle of a batch to draw.  A :class:`~phuav.Multirotor`
        is accepted too, as the geometry (``model``) of vehicle 0.
    fps : int, default 20
        Frames per second of the animation.
    speed : float, optional
        Playback speed (simulated seconds per second of animation).  Default:
        real time, or faster when real time would need more than
        ``max_frames`` frames; the frame says which ("10.7× real time").
    max_frames : int, default 300
        Upper bound of the number of frames; the log is subsampled evenly.
    model : Multirotor, optional
        Rotor and end-effector geometry.  Default: the scenario's betaX
        (its arm length, cant angle, tip and CoM offset) when the result
        records a scenario, else :meth:`phuav.Hexarotor.betax`.
    dpi : int, default 100
        Resolution of the :data:`FIGSIZE` frames (640 x 560 pixels at 100).
    progress : callable(done, total), optional
        Called after each frame.

    Returns
    -------
    Path, or a list of Paths when ``path`` is a list
        The file(s) written.

    Raises
    ------
    ValueError
        For an unsupported file type, a bad ``fps``/``speed``/``max_frames`` or
        a vehicle index out of range.
    ModuleNotFoundError
        For an ``.mp4`` without the ``video`` extra.
    """
    from phuav.model.vehicle import Multirotor

    many = isinstance(path, (list, tuple))
    paths = [Path(p) for p in (path if many else [path])]
    for p in paths:
        if p.suffix.lower() not in (".gif", ".mp4"):
            raise ValueError(
                f"{p}: can write a .gif or an .mp4 animation, not {p.suffix or 'this'}"
            )
    if any(p.suffix.lower() == ".mp4" for p in paths) and not mp4_available():
        raise ModuleNotFoundError(
            'writing an MP4 needs the video extra: pip install "phuav[video]" (or write a .gif)'
        )
    if isinstance(vehicle, Multirotor):
        model, vehicle = (model or vehicle), 0
    i = int(vehicle)
    if not 0 <= i < result.n_vehicles:
        raise ValueError(f"vehicle {i} out of range: the run has {result.n_vehicles} vehicle(s)")
    if not fps > 0 or not max_frames >= 1 or (speed is not None and not speed > 0):
        raise ValueError(f"fps, max_frames and speed must be > 0; got {fps}, {max_frames}, {speed}")
    if model is None:
        model = _model_of(result)

    s = result.series
    t, H, HID = s["t"], s["H"][:, i], s["HID"][:, i]
    finite = np.isfinite(H).all(axis=(1, 2)) & np.isfinite(HID).all(axis=(1, 2))
    last = int(np.nonzero(finite)[0][-1]) if finite.any() else 0
    frames, speed = _frames(t[: last + 1], fps, speed, max_frames)

    fig, update = _scene(result, i, model, frames, speed)
    fig.set_dpi(dpi)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    sinks = []
    for p in paths:
        p.parent.mkdir(parents=True, exist_ok=True)
        sinks.append((_Mp4 if p.suffix.lower() == ".mp4" else _Gif)(p, fps, canvas))
    try:
        for j in range(len(frames)):
            update(j)
            canvas.draw()
            rgb = np.asarray(canvas.buffer_rgba())[..., :3]
            for sink in sinks:
                sink.add(rgb)
            if progress is not None:
                progress(j + 1, len(frames))
    finally:
        for sink in sinks:
            sink.close()
    return paths if many else paths[0]


def mp4_available() -> bool:
    """True when an MP4 can be written (the ``video`` extra: imageio-ffmpeg)."""
    import importlib.util

    return importlib.util.find_spec("imageio_ffmpeg") is not None


class _Gif:
    """Frames to an animated GIF (Pillow): one palette, that of the first frame
    (the scene's colours do not change), no dithering, so that the frames
    compress well."""

    def __init__(self, path, fps, canvas):
        self.path, self.fps, self.frames = path, fps, []

    def add(self, rgb):
        from PIL import Image

        im = Image.fromarray(rgb)
        if not self.frames:
            self.frames.append(im.quantize(colors=256, dither=Image.Dither.NONE))
        else:
            self.frames.append(im.quantize(palette=self.frames[0], dither=Image.Dither.NONE))

    def close(self):
        if self.frames:
            first, *rest = self.frames
            first.save(self.path, save_all=True, append_images=rest,
                       duration=int(round(1000 / self.fps)), loop=0)  # fmt: skip


class _Mp4:
    """Frames to an H.264 MP4 through imageio-ffmpeg's ffmpeg."""

    def __init__(self, path, fps, canvas):
        import imageio_ffmpeg

        w, h = canvas.get_width_height()
        self.gen = imageio_ffmpeg.write_frames(
            str(path), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
            macro_block_size=16, quality=7, ffmpeg_log_level="error",
        )  # fmt: skip
        self.gen.send(None)

    def add(self, rgb):
        self.gen.send(np.ascontiguousarray(rgb))

    def close(self):
        self.gen.close()


# ------------------------------------------------------------------ pieces
def _model_of(result):
    """The run's vehicle (from its scenario: arm length, cant angle, tip and CoM
    offset), else the default betaX."""
    from phuav.app.plotting import scenario_of
    from phuav.app.schema import build_vehicle
    from phuav.model.vehicle import Hexarotor

    try:
        sc = scenario_of(result)
        return Hexarotor.betax() if sc is None else build_vehicle(sc)
    except ValueError:  # a scenario that no longer validates: draw the default
        return Hexarotor.betax()


def _frames(t, fps, speed, max_frames):
    """Indices of the logged samples to draw, and the playback speed."""
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    if span <= 0:
        return np.zeros(1, dtype=int), 1.0
    if speed is None:
        speed = max(1.0, span * fps / max(max_frames - 1, 1))
    n = int(min(max_frames, max(2, round(span * fps / speed) + 1)))
    times = np.linspace(t[0], t[-1], n)
    idx = np.clip(np.searchsorted(t, times), 0, len(t) - 1)
    return idx, span * fps / max(n - 1, 1)


def _disc(center, axis, radius):
    """(P, 3) points of a circle of ``radius`` around ``axis`` at ``center``."""
    a = np.asarray(axis, dtype=np.float64)
    ref = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(a, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    phi = np.linspace(0.0, 2.0 * np.pi, _DISC_POINTS + 1)
    return center + radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def _wall_of(result):
    """(point, unit normal) of the run's wall, or None."""
    sc = (result.meta or {}).get("scenario") or {}
    wall = (sc.get("environment") or {}).get("wall")
    if not wall:
        return None
    p = np.asarray(wall.get("point", (1.0, 0.0, 0.0)), dtype=np.float64)
    n = np.asarray(wall.get("normal", (-1.0, 0.0, 0.0)), dtype=np.float64)
    nn = np.linalg.norm(n)
    if p.shape != (3,) or n.shape != (3,) or not nn > 0:
        return None
    return p, n / nn


def _wall_patch(point, normal, center, half):
    """Corners of the wall plane's square of half-size ``half`` nearest ``center``."""
    ref = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, ref)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    c = center - np.dot(center - point, normal) * normal
    return np.array([c + half * (a * u + b * v) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def _scene(result, i, model, frames, speed):
    """The figure and its per-frame update function."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from phuav.app.plotting import _ROTOR_COLORS

    s = result.series
    t, H, HID = s["t"], s["H"][:, i], s["HID"][:, i]
    rotor_p = np.array([r.position for r in model.rotors])
    rotor_u = np.array([r.axis for r in model.rotors])
    r_tip = model.H_B_E[:3, 3]
    n_rot = len(model.rotors)
    arm = float(np.max(np.linalg.norm(rotor_p, axis=1)))
    gaps = np.linalg.norm(rotor_p[:, None] - rotor_p[None], axis=-1)
    radius = 0.35 * float(gaps[gaps > 1e-9].min()) if n_rot > 1 else 0.1
    axis_len = 0.6 * arm
    thrust_len = 0.8 * arm
    lam = s.get("lam")
    lam_max = None
    if lam is not None and result.rotor_limits is not None:
        lam_max = np.maximum(np.asarray(result.rotor_limits[1])[i], 1e-9)
    f_n = s["contact"][:, i, 0] if "contact" in s else None
    wall = _wall_of(result)

    # the view: a cube around everything the animation will show
    com = H[frames, :3, 3]
    tip = com + np.einsum("kij,j->ki", H[frames, :3, :3], r_tip)
    pts = np.concatenate([com, tip, HID[frames, :3, 3]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) + arm + radius + 0.1

    # fixed axes placement: a layout engine would cost ~40 % more time per frame
    fig = Figure(figsize=FIGSIZE)
    # room below for the lowest tick label and the x/y axis labels
    ax = fig.add_axes((0.02, 0.06, 0.92, 0.80), projection="3d")
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1, 1, 1))
    for a in (ax.xaxis, ax.yaxis, ax.zaxis):  # tick labels are most of a frame's drawing
        a.set_major_locator(MaxNLocator(4))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=22, azim=-60)
    name = (result.meta or {}).get("scenario_name", "run")
    fig.suptitle(f"{name}: {result.meta.get('vehicle', 'vehicle')}", fontsize=10, y=0.98)

    if wall is not None:
        corners = _wall_patch(*wall, center, half)
        ax.add_collection3d(
            Poly3DCollection([corners], facecolor="0.6", edgecolor="0.4", alpha=0.25, lw=0.8)
        )

    def line(**kw):
        return ax.plot([], [], [], **kw)[0]

    trace_com = line(color="0.35", lw=1.0)
    trace_tip = line(color="#ff7f0e", lw=0.8, alpha=0.8)
    arms = [line(color="0.15", lw=2.0) for _ in range(n_rot)]
    discs = [line(color=_ROTOR_COLORS[k % 8], lw=1.4) for k in range(n_rot)]
    thrusts = [line(color=_ROTOR_COLORS[k % 8], lw=2.2) for k in range(n_rot)]
    rod = line(color="0.15", lw=2.5)
    tip_dot = line(color="#ff7f0e", marker="o", ms=5, ls="none")
    contact_dot = line(color=CONTACT_COLOR, marker="X", ms=9, mew=1, ls="none")
    force = line(color=CONTACT_COLOR, lw=2.5)
    body = [line(color=c, lw=2.0) for c in _AXIS_COLORS]
    desired = [line(color=c, lw=1.3, ls="--") for c in _AXIS_COLORS]
    clock = fig.text(0.5, 0.915, "", ha="center", fontsize=9, family="monospace")

    handles = [
        Line2D([], [], color=_AXIS_COLORS[0], lw=2.0, label="body frame (x, y, z)"),
        Line2D([], [], color=_AXIS_COLORS[0], lw=1.3, ls="--", label="desired frame"),
        Line2D([], [], color="0.15", lw=2.5, label="end-effector"),
        Line2D([], [], color="0.35", lw=1.0, label="CoM trace"),
        Line2D([], [], color="#ff7f0e", lw=0.8, label="tip trace"),
    ]
    if wall is not None:
        handles.append(Line2D([], [], color="0.6", lw=6, alpha=0.4, label="wall"))
        per10 = f"{FORCE_SCALE * 10:g} m per 10 N"
        handles.append(Line2D([], [], color=CONTACT_COLOR, lw=2.5, marker="X", ms=7,
                              label=f"contact point, force ({per10})"))  # fmt: skip
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, 0.9), fontsize=7)

    def put(artist, pts):
        pts = np.asarray(pts)
        artist.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])

    def axes_of(pose, length, artists):
        p, R = pose[:3, 3], pose[:3, :3]
        for j, a in enumerate(artists):
            put(a, [p, p + length * R[:, j]])

    def update(j):
        k = int(frames[j])
        R, p = H[k, :3, :3], H[k, :3, 3]
        world = p + rotor_p @ R.T
        u_world = rotor_u @ R.T
        for r in range(n_rot):
            put(arms[r], [p, world[r]])
            put(discs[r], _disc(world[r], u_world[r], radius))
            frac = 0.0
            if lam_max is not None and r < lam.shape[-1]:
                frac = float(np.clip(lam[k, i, r] / lam_max[r], 0.0, 1.0))
            put(thrusts[r], [world[r], world[r] + thrust_len * frac * u_world[r]])
        tip_w = p + R @ r_tip
        put(rod, [p, tip_w])
        put(tip_dot, [tip_w])
        if wall is not None and f_n is not None and f_n[k] > 0.0:
            w0, nrm = wall  # the contact point: the tip on the wall's plane
            c = tip_w - np.dot(tip_w - w0, nrm) * nrm
            put(contact_dot, [c])
            put(force, [c, c + FORCE_SCALE * f_n[k] * nrm])
        else:
            put(contact_dot, np.empty((0, 3)))
            put(force, np.empty((0, 3)))
        axes_of(H[k], axis_len, body)
        axes_of(HID[k], 0.8 * axis_len, desired)
        put(trace_com, com[: j + 1])
        put(trace_tip, tip[: j + 1])
        text = f"t = {t[k]:7.2f} s"
        if abs(speed - 1.0) > 1e-3:
            text += f"  (played at {speed:.3g}× real time)"
        if wall is not None and f_n is not None:
            text += f"  F_n = {f_n[k]:5.2f} N"
        clock.set_text(text)
        return []

    update(0)
    return fig, update
