"""Cost of the book's pictures: exact unsafe polygons, the scene export, episode frames, GIFs.

Prints one JSON object; every rate comes with the baseline measured in the same run:

* ``polygons_ms`` -- :func:`clsafe.viz.scene.unsafe_polygons` on an Env-3-shaped formula
  (16 sub-areas x 4 clauses x 4 halfspaces, the shape §5.2.1 gives), against
  ``grid_eval_ms``, evaluating the same formula on the 300 x 300 grid that
  :func:`clsafe.viz.plot_formula` uses (the exact polygons should be the cheaper of the two);
* ``scene_html_ms`` / ``scene_html_bytes`` -- :func:`layout_scene` plus ``static_html()``
  for PointGoal3 with that formula and 20 trajectories of 500 steps;
* ``record_steps_per_s`` -- :func:`record_episode` with the top-down renderer and
  ``every=2``, against ``bare_steps_per_s``, the same env stepped with random actions and
  no rendering; ``record_overhead`` is their ratio;
* ``gif_ms_per_frame`` -- GIF encoding of those frames;
* ``plot_formula_ms`` -- the Fig. 4.4 figure at the default resolution, saved as PNG.

Best of ``--repeats`` (timeit's rule: on a shared machine the fastest run is the least
disturbed). Usage: ``python benchmarks/viz_render.py [--repeats 3] [--steps 500]``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np


def _best(fn, repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def env3_formula(extents):
    """16 sub-areas, each excluding 4 small squares (4 clauses of 4 halfspaces)."""
    from clsafe.support.formula import Formula, Part

    x0, y0, x1, y1 = extents
    xs, ys = np.linspace(x0, x1, 5), np.linspace(y0, y1, 5)
    rng = np.random.default_rng(0)
    parts = []
    for i in range(4):
        for j in range(4):
            hs, clauses = [], []
            for c in range(4):
                cx = rng.uniform(xs[i], xs[i + 1])
                cy = rng.uniform(ys[j], ys[j + 1])
                r = 0.1
                base = len(hs)
                hs += [[1, 0, cx - r], [-1, 0, -(cx + r)], [0, 1, cy - r], [0, -1, -(cy + r)]]
                clauses.append(tuple(range(base, base + 4)))
            parts.append(Part((xs[i], ys[j], xs[i + 1], ys[j + 1]), np.array(hs, float), tuple(clauses)))
    return Formula(tuple(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")

    from clsafe.envs import make_env, make_layout
    from clsafe.viz import plots, scene, video

    layout = make_layout("PointGoal3", 0)
    f = env3_formula(layout.extents)
    res = {"repeats": args.repeats, "steps": args.steps, "env": "PointGoal3"}

    t, polys = _best(lambda: scene.unsafe_polygons(f, layout.extents), args.repeats)
    res["polygons_ms"] = 1e3 * t
    res["polygons"] = len(polys)
    _, _, grid = plots._grid(layout.extents, 300)
    t, _ = _best(lambda: f(grid), args.repeats)
    res["grid_eval_ms"] = 1e3 * t

    trajs = [np.cumsum(np.random.default_rng(k).normal(0, 0.02, size=(500, 2)), axis=0) for k in range(20)]
    t, html = _best(lambda: scene.layout_scene(layout, f, trajectories=trajs, goal=(0, 0)).static_html(), args.repeats)
    res["scene_html_ms"] = 1e3 * t
    res["scene_html_bytes"] = len(html)

    env = make_env("PointGoal3", 0, render_mode="rgb_array")

    def bare():
        env.action_space.seed(0)
        env.reset(seed=0)
        for _ in range(args.steps):
            env.step(env.action_space.sample())

    t_bare, _ = _best(bare, args.repeats)
    t_rec, frames = _best(lambda: video.record_episode(env, None, max_steps=args.steps, every=2,
                                                       renderer="topdown", progress=False), args.repeats)
    res["bare_steps_per_s"] = args.steps / t_bare
    res["record_steps_per_s"] = args.steps / t_rec
    res["record_overhead"] = t_rec / t_bare
    res["frames"] = len(frames)
    with tempfile.TemporaryDirectory() as d:
        t, path = _best(lambda: video.save_gif(frames, os.path.join(d, "e.gif")), args.repeats)
        res["gif_ms_per_frame"] = 1e3 * t / len(frames)
        res["gif_bytes"] = os.path.getsize(path)
        t, _ = _best(lambda: plots.save_figure(plots.plot_formula(f, layout), "f", directory=d), args.repeats)
        res["plot_formula_ms"] = 1e3 * t
    res["polygons_faster_than_grid"] = res["polygons_ms"] < res["grid_eval_ms"]
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
