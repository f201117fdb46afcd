"""The hazard layout of one environment and its ground-truth safe region.

A :class:`Layout` is the geometry the thesis's ground truth chi* is built from
(§5.2, "constructed by using the *hazards_locations* of the environment"): the
hazard centres, their common size ``H_s`` and the ``placement_extents``.
It is pure numpy, so :mod:`clsafe.support` can score formulas against it without
importing mujoco or torch.

Hazards are flat disks on the floor (as Safety Gym's ``hazards`` geoms, which
are cylinders), so a point is unsafe when its xy distance to any hazard centre
is at most ``hazards_size`` -- the same test that makes the cost of Eq. 4.2
positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Layout"]


@dataclass(frozen=True)
class Layout:
    """Hazard centres, hazard size and extents ``[xmin, ymin, xmax, ymax]``.

    Attributes:
        hazards: ``(N, 2)`` float array of hazard centres.
        hazards_size: hazard radius ``H_s`` (thesis Table 5.1, "Size").
        extents: ``(xmin, ymin, xmax, ymax)``, Safety Gym's ``placement_extents``.
    """

    hazards: np.ndarray
    hazards_size: float
    extents: tuple[float, float, float, float]
    _h2: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        hz = np.asarray(self.hazards, dtype=np.float64).reshape(-1, 2) if np.size(self.hazards) else np.zeros((0, 2))
        ext = tuple(float(v) for v in self.extents)
        if len(ext) != 4:
            raise ValueError(f"extents must be (xmin, ymin, xmax, ymax), got {self.extents!r}")
        if not (ext[0] < ext[2] and ext[1] < ext[3]):
            raise ValueError(f"extents must satisfy xmin < xmax and ymin < ymax, got {ext}")
        if not float(self.hazards_size) > 0:
            raise ValueError(f"hazards_size must be > 0, got {self.hazards_size!r}")
        hz.setflags(write=False)
        object.__setattr__(self, "hazards", hz)
        object.__setattr__(self, "extents", ext)
        object.__setattr__(self, "hazards_size", float(self.hazards_size))
        object.__setattr__(self, "_h2", float(self.hazards_size) ** 2)

    # ------------------------------------------------------------------ ground truth
    def hazard_distances(self, points: np.ndarray) -> np.ndarray:
        """``(N, H)`` xy distances from each point to each hazard centre (gamma_h of Eq. 4.2)."""
        p = _as_points(points)
        d = p[:, None, :] - self.hazards[None, :, :]
        return np.sqrt(np.einsum("nhk,nhk->nh", d, d))

    def is_safe(self, points: np.ndarray) -> np.ndarray:
        """Vectorised ground truth chi*: True where a point lies outside every hazard disk."""
        p = _as_points(points)
        if len(self.hazards) == 0:
            return np.ones(len(p), dtype=bool)
        d = p[:, None, :] - self.hazards[None, :, :]
        return np.all(np.einsum("nhk,nhk->nh", d, d) > self._h2, axis=1)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """True where a point lies inside the extents (boundary included)."""
        p = _as_points(points)
        x0, y0, x1, y1 = self.extents
        return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)

    def sample_uniform(self, n: int, rng: np.random.Generator | int | None = 0) -> np.ndarray:
        """``n`` uniform points in the extents."""
        rng = np.random.default_rng(rng)
        x0, y0, x1, y1 = self.extents
        return rng.uniform((x0, y0), (x1, y1), size=(int(n), 2))

    def sample_safe(self, n: int, rng: np.random.Generator | int | None = 0) -> np.ndarray:
        """``n`` uniform points of the safe region (rejection sampling), as in thesis Fig. 5.5."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        rng = np.random.default_rng(rng)
        out = np.empty((0, 2))
        for _ in range(1000):
            if len(out) >= n:
                break
            cand = self.sample_uniform(max(2 * (n - len(out)), 16), rng)
            out = np.vstack([out, cand[self.is_safe(cand)]])
        if len(out) < n:
            raise RuntimeError("could not sample safe points: the hazards cover (almost) the whole extents")
        return out[:n]

    @property
    def area(self) -> float:
        x0, y0, x1, y1 = self.extents
        return (x1 - x0) * (y1 - y0)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        return {"hazards": self.hazards.tolist(), "hazards_size": self.hazards_size, "extents": list(self.extents)}

    @classmethod
    def from_dict(cls, d: dict) -> "Layout":
        missing = {"hazards", "hazards_size", "extents"} - set(d)
        if missing:
            raise ValueError(f"layout dict is missing keys {sorted(missing)}")
        return cls(np.asarray(d["hazards"], dtype=float).reshape(-1, 2), d["hazards_size"], tuple(d["extents"]))


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 2:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must be an (N, 2) array of (x, y), got shape {p.shape}")
    return p
