"""clsafe.viz.video: frames of a real PointGoal episode, GIF writing and inline display."""

from __future__ import annotations

import base64
import io
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from clsafe.envs import make_env
from clsafe.viz import video


@pytest.fixture
def env():
    e = make_env("PointGoal1", layout_seed=0, render_mode="rgb_array")
    yield e
    e.close()


def test_record_episode_frames_shape_dtype_and_count(env):
    frames, stats = video.record_episode(env, None, max_steps=40, every=4, renderer="topdown", progress=False,
                                         return_stats=True)
    assert len(frames) == 1 + 40 // 4  # the reset frame, then one every 4 steps
    assert all(f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames)
    assert len({f.shape for f in frames}) == 1
    assert stats["steps"] == 40 and stats["renderer"] == "topdown" and stats["positions"].shape == (40, 2)
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])  # the robot moves


def test_record_episode_is_deterministic_and_uses_the_policy(env):
    a = video.record_episode(env, None, max_steps=20, every=5, seed=3, renderer="topdown", progress=False)
    b = video.record_episode(env, None, max_steps=20, every=5, seed=3, renderer="topdown", progress=False)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    calls = []

    def policy(obs):
        calls.append(obs.shape)
        return np.array([1.0, 0.0], dtype=np.float32)

    _, stats = video.record_episode(env, policy, max_steps=15, every=1, renderer="topdown", progress=False,
                                    return_stats=True)
    assert len(calls) == 15 and calls[0] == env.observation_space.shape
    assert stats["steps"] == 15

    class Model:  # the SB3 predict protocol
        def predict(self, obs, deterministic=True):
            assert deterministic is True
            return np.zeros(2, dtype=np.float32), None

    frames = video.record_episode(env, Model(), max_steps=6, every=3, renderer="topdown", progress=False)
    assert len(frames) == 3


def test_record_episode_errors(env):
    with pytest.raises(ValueError, match="every"):
        video.record_episode(env, every=0)
    with pytest.raises(ValueError, match="max_steps"):
        video.record_episode(env, max_steps=0)
    with pytest.raises(ValueError, match="renderer"):
        video.record_episode(env, renderer="opengl")
    with pytest.raises(TypeError, match="policy"):
        video.record_episode(env, policy=42, max_steps=2, renderer="topdown", progress=False)
    bare = make_env("PointGoal1", layout_seed=0)
    with pytest.raises(ValueError, match="rgb_array"):
        video.record_episode(bare, max_steps=2, renderer="topdown")


def test_save_gif_and_show_gif(env, tmp_path):
    frames = video.record_episode(env, None, max_steps=12, every=2, renderer="topdown", progress=False)
    path = video.save_gif(frames, tmp_path / "episode.gif", fps=10)
    assert [p.name for p in tmp_path.iterdir()] == ["episode.gif"]  # atomic: no temp file left
    im = Image.open(path)
    assert im.format == "GIF" and im.n_frames == len(frames) and im.size == frames[0].shape[1::-1]
    assert im.info["duration"] == 100
    html = video.gif_html(path, width=200)
    data = base64.b64decode(html.split("base64,", 1)[1].split('"', 1)[0])
    assert data == path.read_bytes() and 'width="200"' in html
    assert video.show_gif(path).data == video.gif_html(path)
    with pytest.raises(ValueError, match=".gif"):
        video.save_gif(frames, tmp_path / "episode.png")
    with pytest.raises(ValueError, match="empty"):
        video.save_gif([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="size"):
        video.save_gif([frames[0], frames[0][:10]], tmp_path / "x.gif")


def test_gif_bytes_round_trip_colours():
    red = np.zeros((8, 8, 3), np.uint8)
    red[..., 0] = 255
    blue = np.zeros((8, 8, 3), np.uint8)
    blue[..., 2] = 255
    im = Image.open(io.BytesIO(video.gif_bytes([red, blue])))
    im.seek(0)
    assert im.convert("RGB").getpixel((3, 3)) == (255, 0, 0)
    im.seek(1)
    assert im.convert("RGB").getpixel((3, 3)) == (0, 0, 255)


def test_mujoco_offscreen_frames_when_egl_is_available(tmp_path):
    """MuJoCo's renderer needs MUJOCO_GL set before mujoco is imported: run in a fresh process."""
    code = (
        "import numpy as np; from clsafe.envs import make_env; from clsafe.viz import video\n"
        "ok = video.mujoco_available(); print('available', ok)\n"
        "if ok:\n"
        "    env = make_env('PointGoal1', 0)\n"
        "    fr, st = video.record_episode(env, None, max_steps=6, every=3, renderer='mujoco', size=64,"
        " progress=False, return_stats=True)\n"
        "    assert st['renderer'] == 'mujoco' and len(fr) == 3, st\n"
        "    assert fr[0].shape == (64, 64, 3) and fr[0].dtype == np.uint8 and fr[0].std() > 5\n"
        "    print('frames ok')\n"
    )
    env = dict(os.environ, MUJOCO_GL="egl")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    if "available False" in out.stdout:
        # no EGL here: then 'mujoco' must refuse clearly and 'auto' must fall back to the top-down view
        code2 = ("from clsafe.envs import make_env; from clsafe.viz import video\n"
                 "env = make_env('PointGoal1', 0, render_mode='rgb_array')\n"
                 "fr, st = video.record_episode(env, max_steps=2, progress=False, return_stats=True)\n"
                 "assert st['renderer'] == 'topdown'\n"
                 "try:\n    video.record_episode(env, max_steps=2, renderer='mujoco')\n"
                 "except RuntimeError as e:\n    assert 'MUJOCO_GL' in str(e); print('fallback ok')\n")
        out2 = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, timeout=300, env=env)
        assert "fallback ok" in out2.stdout, out2.stderr[-2000:]
    else:
        assert "frames ok" in out.stdout
