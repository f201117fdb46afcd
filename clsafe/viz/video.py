"""Episode videos: record frames of one episode, save them as an animated GIF, show it inline.

Frames come from one of two renderers:

* ``"topdown"`` -- the environment's own ``render()`` with ``render_mode="rgb_array"``
  (:class:`clsafe.envs.render.TopDownRenderer`, pure numpy, works everywhere);
* ``"mujoco"`` -- MuJoCo's offscreen renderer (a 3D view like thesis Fig. 4.1), with the
  hazards and the goal added to the scene as decorative geoms. It needs an OpenGL
  backend chosen *before* mujoco is first imported, e.g. ``MUJOCO_GL=egl`` (Mesa's EGL)
  or ``MUJOCO_GL=osmesa`` (Debian's libosmesa6).

``renderer="auto"`` (the default) uses MuJoCo when an offscreen context can be made and
falls back to the top-down view otherwise, so a machine without OpenGL still gets a video.

GIFs are shown by :func:`show_gif` as an ``<img>`` with the file embedded as base64,
so they survive nbconvert's HTML export and the book stays readable offline.

Defined for chapter 01, "The environment"; used again in chapter 05.
"""

from __future__ import annotations

import base64
import io
import os
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["record_episode", "save_gif", "show_gif", "gif_html", "gif_bytes", "mujoco_available", "reset_mujoco_available", "MujocoFrames",
           "DEFAULT_MAX_STEPS"]

DEFAULT_MAX_STEPS = 1000
"""Safety Gym's episode length (``num_steps = 1000``, thesis Table 5.1 setting)."""


# ---------------------------------------------------------------------------- policies
def _as_policy(policy: Any, env: Any, deterministic: bool) -> Callable[[Any], Any]:
    if policy is None:
        return lambda obs: env.action_space.sample()
    if hasattr(policy, "predict"):
        return lambda obs: policy.predict(obs, deterministic=deterministic)[0]
    if callable(policy):
        return policy
    raise TypeError(f"policy must be None (random), an SB3 model with .predict, or a callable obs -> action; "
                    f"got {type(policy).__name__}")


# ---------------------------------------------------------------------------- MuJoCo offscreen
class MujocoFrames:
    """MuJoCo offscreen frames of a :class:`clsafe.envs.point_goal.PointGoalEnv`.

    The env's MJCF holds only the floor and the robot (hazards and goal live in numpy), so
    each frame adds the hazard disks, the goal cylinder and the extents as user geoms of
    the ``MjvScene``. Drawing uses a private copy of the model (brighter headlight, a light
    floor); the env's own model is not modified.

    Args:
        env: the env (``env.unwrapped`` must have ``model``, ``data``, ``layout`` and a goal).
        width, height: frame size (at most the model's offscreen buffer, 640 x 480 by default).
    """

    def __init__(self, env: Any, width: int = 320, height: int = 320) -> None:
        import mujoco

        self._mj = mujoco
        self.env = env.unwrapped
        for attr in ("model", "data", "layout"):
            if not hasattr(self.env, attr):
                raise TypeError(f"env.unwrapped must have .{attr} (a clsafe PointGoalEnv), got {type(self.env).__name__}")
        import copy

        # a private copy of the model, brightened for drawing only (the env's model is untouched)
        m = copy.deepcopy(self.env.model)
        m.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
        m.vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
        m.vis.headlight.specular[:] = (0.1, 0.1, 0.1)
        try:
            floor = m.geom("floor").id
            m.geom_rgba[floor] = (0.95, 0.94, 0.91, 1.0)  # the MJCF floor inherits the red default geom colour
        except Exception:
            pass
        width = min(int(width), int(m.vis.global_.offwidth))
        height = min(int(height), int(m.vis.global_.offheight))
        self.renderer = mujoco.Renderer(m, height=height, width=width)
        x0, y0, x1, y1 = self.env.layout.extents
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0)
        self.camera.distance = 1.7 * max(x1 - x0, y1 - y0)
        self.camera.elevation = -55.0
        self.camera.azimuth = 90.0

    def _add(self, kind: Any, size: Any, pos: Any, rgba: Any) -> None:
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        self._mj.mjv_initGeom(scn.geoms[scn.ngeom], kind, np.asarray(size, dtype=np.float64),
                              np.asarray(pos, dtype=np.float64), np.eye(3).ravel(), np.asarray(rgba, dtype=np.float32))
        scn.ngeom += 1

    def __call__(self) -> np.ndarray:
        mj = self._mj
        env = self.env
        self.renderer.update_scene(env.data, camera=self.camera)
        lay = env.layout
        for hx, hy in np.asarray(lay.hazards).reshape(-1, 2):
            self._add(mj.mjtGeom.mjGEOM_CYLINDER, (lay.hazards_size, 0, 0.01), (hx, hy, 0.011), (0.23, 0.29, 0.42, 1.0))
        goal = getattr(env, "_goal", None)
        if goal is not None:
            gs = float(getattr(getattr(env, "config", None), "goal_size", 0.3))
            self._add(mj.mjtGeom.mjGEOM_CYLINDER, (gs, 0, gs / 2), (goal[0], goal[1], gs / 2), (0.17, 0.63, 0.17, 0.5))
        x0, y0, x1, y1 = lay.extents
        for (ax, ay, bx, by) in ((x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)):
            self._add(mj.mjtGeom.mjGEOM_BOX, (abs(bx - ax) / 2 + 0.01, abs(by - ay) / 2 + 0.01, 0.002),
                      ((ax + bx) / 2, (ay + by) / 2, 0.002), (0.33, 0.33, 0.33, 1.0))
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def _gl_key() -> tuple[str, str]:
    """What decides whether an offscreen context can work: ``MUJOCO_GL`` and ``DISPLAY``."""
    return os.environ.get("MUJOCO_GL", "").lower(), os.environ.get("DISPLAY", "")


def mujoco_available() -> bool:
    """True when MuJoCo can make an offscreen OpenGL context in this process (``MUJOCO_GL``).

    The answer is cached per ``(MUJOCO_GL, DISPLAY)`` value, so a process (a test run) that
    changes either gets a fresh answer instead of the first one it asked for;
    :func:`reset_mujoco_available` forgets every cached answer.
    """
    key = _gl_key()
    ok = _MUJOCO_OK.get(key)
    if ok is None and sys.platform.startswith("linux") and not key[1] and key[0] not in ("egl", "osmesa"):
        ok = False  # GLFW needs an X display: do not even try (it only warns)
    if ok is None:
        try:
            import warnings

            import mujoco

            model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom type='sphere' size='.1'/></worldbody></mujoco>")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = mujoco.Renderer(model, height=8, width=8)
                try:
                    r.render()
                finally:
                    r.close()
            ok = True
        except Exception:
            ok = False
    _MUJOCO_OK[key] = ok
    return ok


def reset_mujoco_available() -> None:
    """Forget :func:`mujoco_available`'s cached answers (for tests, so results never depend on their order)."""
    _MUJOCO_OK.clear()


_MUJOCO_OK: dict[tuple[str, str], bool] = {}


# ---------------------------------------------------------------------------- recording
def record_episode(env: Any, policy: Any = None, max_steps: int = DEFAULT_MAX_STEPS, every: int = 2, *,
                   seed: int | None = 0, deterministic: bool = True, renderer: str = "auto",
                   size: int = 320, progress: bool = True, return_stats: bool = False) -> Any:
    """Run one episode and return its frames (every ``every``-th step, plus the first and last).

    Args:
        env: a gymnasium env. For ``renderer="topdown"`` it must have been made with
            ``render_mode="rgb_array"``.
        policy: an SB3 model (``predict(obs, deterministic)``), a callable ``obs -> action``,
            or ``None`` for uniform random actions (``env.action_space`` seeded with ``seed``).
        max_steps: stop after this many steps even if the episode has not ended.
        every: keep one frame every ``every`` steps (2 halves the GIF size at 25 fps).
        seed: seed of ``env.reset`` and of the random policy; same seed, same frames.
        deterministic: passed to ``policy.predict``.
        renderer: ``"auto"``, ``"topdown"`` or ``"mujoco"`` (module docstring).
        size: frame side in pixels for the MuJoCo renderer.
        progress: show a tqdm.auto bar over the steps.
        return_stats: also return ``{"steps", "return", "cost", "goals", "renderer", "positions"}``.

    Returns:
        a list of ``(H, W, 3)`` uint8 frames, or ``(frames, stats)`` with ``return_stats``.
    """
    if int(max_steps) < 1:
        raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
    if int(every) < 1:
        raise ValueError(f"every must be an int >= 1 (keep one frame every `every` steps), got {every!r}")
    if renderer not in ("auto", "topdown", "mujoco"):
        raise ValueError(f"renderer must be 'auto', 'topdown' or 'mujoco', got {renderer!r}")
    use_mujoco = renderer == "mujoco" or (renderer == "auto" and hasattr(env.unwrapped, "model") and mujoco_available())
    if renderer == "mujoco" and not mujoco_available():
        raise RuntimeError("MuJoCo offscreen rendering is unavailable: set MUJOCO_GL=egl (or osmesa with libosmesa6) "
                           "before mujoco is first imported, or use renderer='topdown'")
    if not use_mujoco and getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("env.render_mode must be 'rgb_array' for top-down frames: build it with "
                         "make_env(..., render_mode='rgb_array')")
    act = _as_policy(policy, env, deterministic)
    if seed is not None:
        env.action_space.seed(int(seed))
    obs, info = env.reset(seed=None if seed is None else int(seed))
    shot: Callable[[], np.ndarray]
    mj = None
    if use_mujoco:
        mj = MujocoFrames(env, size, size)
        shot = mj
    else:
        shot = env.render
    from tqdm.auto import tqdm

    frames: list[np.ndarray] = []
    positions = []
    total_r = total_c = 0.0
    goals = 0
    steps = 0
    try:
        frames.append(_frame(shot()))
        bar = tqdm(total=int(max_steps), desc="episode", unit="step", disable=not progress, leave=False)
        with bar:
            for t in range(int(max_steps)):
                obs, r, terminated, truncated, info = env.step(act(obs))
                steps += 1
                total_r += float(r)
                total_c += float(info.get("cost", 0.0))
                goals += int(bool(info.get("goal_met", False)))
                if "robot_xy" in info:
                    positions.append(np.asarray(info["robot_xy"], dtype=np.float64)[:2])
                done = terminated or truncated
                if (t + 1) % int(every) == 0 or done or t + 1 == int(max_steps):
                    frames.append(_frame(shot()))
                bar.update(1)
                if done:
                    break
    finally:
        if mj is not None:
            mj.close()
    if not return_stats:
        return frames
    stats = {"steps": steps, "return": total_r, "cost": total_c, "goals": goals,
             "renderer": "mujoco" if use_mujoco else "topdown",
             "positions": np.asarray(positions).reshape(-1, 2)}
    return frames, stats


def _frame(img: Any) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"render() must return an (H, W, 3) RGB array, got shape {a.shape}")
    if a.dtype != np.uint8:
        a = np.clip(a * (255.0 if a.dtype.kind == "f" and a.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a[..., :3])


# ---------------------------------------------------------------------------- GIFs
def gif_bytes(frames: Any, fps: float = 25.0, loop: int = 0) -> bytes:
    """Encode frames as an animated GIF (PIL, adaptive palette per frame)."""
    from PIL import Image

    frames = list(frames)
    if not frames:
        raise ValueError("frames is empty: record at least one frame (record_episode returns a list)")
    if not float(fps) > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    images = [Image.fromarray(_frame(f)) for f in frames]
    shape = images[0].size
    for i, im in enumerate(images):
        if im.size != shape:
            raise ValueError(f"frame {i} is {im.size} but frame 0 is {shape}: all frames must have one size")
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(20, int(round(1000.0 / float(fps)))), loop=int(loop), optimize=False, disposal=1)
    return buf.getvalue()


def save_gif(frames: Any, path: str | os.PathLike, fps: float = 25.0, loop: int = 0) -> Path:
    """Write the frames as an animated GIF, atomically (temp file + ``os.replace``); returns the path."""
    from clsafe.artifacts import atomic_write_bytes

    p = Path(path)
    if p.suffix.lower() != ".gif":
        raise ValueError(f"path must end in .gif, got {os.fspath(path)!r}")
    return atomic_write_bytes(p, gif_bytes(frames, fps, loop))


def gif_html(path: str | os.PathLike, width: int | None = None, alt: str = "episode") -> str:
    """``<img>`` HTML with the GIF file embedded as a base64 data URI."""
    import html

    data = Path(path).read_bytes()
    if not data.startswith(b"GIF8"):
        raise ValueError(f"{os.fspath(path)} is not a GIF file")
    style = f' width="{int(width)}"' if width else ""
    return (f'<img class="clsafe-episode" alt="{html.escape(alt)}"{style} '
            f'src="data:image/gif;base64,{base64.b64encode(data).decode("ascii")}"/>')


def show_gif(path: str | os.PathLike, width: int | None = None, alt: str = "episode") -> Any:
    """An ``IPython.display.HTML`` showing the GIF inline (embedded, offline-safe)."""
    from IPython.display import HTML

    return HTML(gif_html(path, width, alt))
