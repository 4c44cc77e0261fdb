"""A 3D animation of a run: ``phuav run NAME --animate`` writes ``animation.gif``.

Each frame draws the vehicle at one logged pose: its body frame Ψ_B (x red,
y green, z blue), the arms to the rotors with each rotor's disc and a thrust
line along its axis (length ∝ thrust / max thrust), the end-effector rod to
the tip, the desired frame Ψ_CS set-point (dashed axes), the trace of the
centre of mass and of the tip so far, and the wall, if the run had one.
Uses matplotlib's object API (no display needed); GIFs are written with
Pillow, MP4s with ffmpeg when it is installed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["animate"]

_AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # x, y, z
_DISC_POINTS = 24


def animate(
    result,
    path,
    *,
    vehicle=0,
    fps: int = 20,
    speed: float | None = None,
    max_frames: int = 300,
    model=None,
    dpi: int = 80,
) -> Path:
    """Write a 3D animation of one vehicle of a run (GIF, or MP4 with ffmpeg).

    Parameters
    ----------
    result : Result
        The run; uses ``series["H"]`` and ``series["HID"]`` (K, N, 4, 4),
        ``series["lam"]`` for the thrust lines and, when present,
        ``result.meta["scenario"]`` for the wall and the vehicle's geometry.
    path : str or Path
        Output file, ``.gif`` (Pillow) or ``.mp4`` (needs ffmpeg on PATH).
    vehicle : int or Multirotor, default 0
        Index of the vehicle of a batch to draw.  A :class:`~phuav.Multirotor`
        is accepted too, as the geometry (``model``) of vehicle 0.
    fps : int, default 20
        Frames per second of the animation.
    speed : float, optional
        Playback speed (simulated seconds per second of animation).  Default:
        real time, or faster when real time would need more than
        ``max_frames`` frames.
    max_frames : int, default 300
        Upper bound of the number of frames; the log is subsampled evenly.
    model : Multirotor, optional
        Rotor and end-effector geometry.  Default: the scenario's betaX
        (its arm length, cant angle, tip and CoM offset) when the result
        records a scenario, else :meth:`phuav.Hexarotor.betax`.
    dpi : int, default 80
        Resolution of the 6 x 5 in frames.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        For an unsupported file type, a bad ``fps``/``speed``/``max_frames`` or
        a vehicle index out of range.
    FileNotFoundError
        For an ``.mp4`` when ffmpeg is not installed.
    """
    from matplotlib import animation as mpl_animation

    from phuav.model.vehicle import Multirotor

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: can write a .gif or an .mp4 animation, not {suffix or 'this'}")
    if suffix == ".mp4" and not mpl_animation.writers.is_available("ffmpeg"):
        raise FileNotFoundError(
            f"{path}: writing an MP4 needs ffmpeg on PATH, which was not found; "
            "install ffmpeg or write a .gif instead"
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
    anim = mpl_animation.FuncAnimation(
        fig, update, frames=len(frames), interval=1000.0 / fps, blit=False, repeat=False
    )
    if suffix == ".gif":
        writer = mpl_animation.PillowWriter(fps=fps)
    else:
        writer = mpl_animation.FFMpegWriter(
            fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"]
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=writer, dpi=dpi)
    return path


# ------------------------------------------------------------------ pieces
def _model_of(result):
    """The run's betaX geometry (from its scenario), else the default betaX."""
    from phuav.model.vehicle import Hexarotor

    cfg = ((result.meta or {}).get("scenario") or {}).get("vehicle") or {}
    keys = ("L", "alpha_deg", "ee_control_point", "com_offset")
    geometry = {k: cfg[k] for k in keys if cfg.get(k) is not None}
    if "com_offset" in geometry:
        geometry["com_offset"] = tuple(geometry["com_offset"])
    try:
        return Hexarotor.betax(**geometry)
    except (TypeError, ValueError):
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
    fig = Figure(figsize=(6.0, 5.0))
    ax = fig.add_axes((0.0, 0.0, 0.96, 0.9), projection="3d")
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
        axes_of(H[k], axis_len, body)
        axes_of(HID[k], 0.8 * axis_len, desired)
        put(trace_com, com[: j + 1])
        put(trace_tip, tip[: j + 1])
        text = f"t = {t[k]:7.2f} s"
        if abs(speed - 1.0) > 1e-3:
            text += f"  ({speed:.3g}× real time)"
        if wall is not None and f_n is not None:
            text += f"  F_n = {f_n[k]:5.2f} N"
        clock.set_text(text)
        return []

    update(0)
    return fig, update
