"""Reference path (route centreline) with Frenet projection and Frenet -> Cartesian conversion.

The polyline is interpolated with a ``scipy.interpolate.CubicSpline`` in its chord length and resampled at a
constant ``ds``; s is that chord-length parameter (≈ arc length for ds ≲ 1 m). Projection uses a
``scipy.spatial.cKDTree`` on the resampled vertices plus exact refinement on the two adjacent segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi)


@dataclass(frozen=True)
class ReferencePath:
    """Resampled reference path.

    Attributes:
        s: Station of each vertex, (N,) [m], s[0] = 0, spacing ds.
        x, y: Vertex positions, (N,) [m].
        heading: Tangent heading, (N,) [rad], unwrapped (continuous).
        curvature: Signed curvature (left positive), (N,) [1/m].
        dcurvature: dκ/ds, (N,) [1/m²].

    Build with :meth:`from_polyline`. Shapes are validated in ``__post_init__`` (ValueError).
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    dcurvature: np.ndarray
    _tree: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = np.shape(self.s)
        if len(n) != 1 or n[0] < 2:
            raise ValueError(f"s must be 1-D with >= 2 vertices, got {n}")
        for name in ("s", "x", "y", "heading", "curvature", "dcurvature"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != n or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite with shape {n}")
            object.__setattr__(self, name, arr)
        if np.any(np.diff(self.s) <= 0):
            raise ValueError("s must be strictly increasing")
        object.__setattr__(self, "_tree", cKDTree(np.column_stack([self.x, self.y])))

    @classmethod
    def from_polyline(cls, points: np.ndarray, ds: float = 0.5) -> ReferencePath:
        """Spline-interpolate an (M, 2) polyline [m] (M ≥ 2, no repeated points) and resample it at ``ds`` [m]."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (M>=2, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)) or not ds > 0:
            raise ValueError("points must be finite and ds > 0")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        keep = np.concatenate([[True], seg > 1e-9])
        pts = pts[keep]
        if pts.shape[0] < 2:
            raise ValueError("polyline is degenerate (all points coincide)")
        u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        # 1. spline in chord length (linear for 2 points); 2. resample; 3. analytic derivatives
        spline = CubicSpline(u, pts, axis=0, bc_type="natural") if pts.shape[0] > 2 else None
        n = max(int(np.floor(u[-1] / ds)) + 1, 2)
        s = ds * np.arange(n)  # constant spacing; a tail shorter than ds is dropped
        if spline is None:
            d = (pts[1] - pts[0]) / u[-1]
            xy = pts[0] + s[:, None] * d
            d1 = np.broadcast_to(d, xy.shape)
            d2 = np.zeros_like(xy)
        else:
            xy, d1, d2 = spline(s), spline(s, 1), spline(s, 2)
        heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
        curv = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(np.hypot(d1[:, 0], d1[:, 1]) ** 3, 1e-12)
        dcurv = np.gradient(curv, s) if n > 2 else np.zeros(n)
        return cls(s=s, x=xy[:, 0], y=xy[:, 1], heading=heading, curvature=curv, dcurvature=dcurv)

    @property
    def length(self) -> float:
        """Total station range [m]."""
        return float(self.s[-1])

    def interpolate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reference state at stations ``s`` (M,) [m] (clamped to the path) -> x, y, heading (wrapped), κ."""
        s = np.asarray(s, dtype=float)
        x = np.interp(s, self.s, self.x)
        y = np.interp(s, self.s, self.y)
        h = _wrap(np.interp(s, self.s, self.heading))
        k = np.interp(s, self.s, self.curvature)
        return x, y, h, k

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frenet coordinates of (M, 2) points [m] -> (s (M,) [m], l (M,) [m], left positive).

        Recipe: 1. nearest vertex by cKDTree; 2. project onto the segments before and after it (clamped);
        3. keep the closer foot point.
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if p.shape[1] != 2:
            raise ValueError(f"points must have shape (M, 2), got {p.shape}")
        _, i = self._tree.query(p)
        n = self.s.size
        best_s = np.zeros(p.shape[0])
        best_l = np.zeros(p.shape[0])
        best_d = np.full(p.shape[0], np.inf)
        for i0 in (np.clip(i - 1, 0, n - 2), np.clip(i, 0, n - 2)):
            a = np.column_stack([self.x[i0], self.y[i0]])
            b = np.column_stack([self.x[i0 + 1], self.y[i0 + 1]])
            ab = b - a
            seg_len = np.hypot(ab[:, 0], ab[:, 1])
            ap = p - a
            t = np.clip(np.einsum("ij,ij->i", ap, ab) / seg_len**2, 0.0, 1.0)
            foot = a + t[:, None] * ab
            d = np.hypot(*(p - foot).T)
            lat = (ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0]) / seg_len
            better = d < best_d
            best_d = np.where(better, d, best_d)
            best_s = np.where(better, self.s[i0] + t * (self.s[i0 + 1] - self.s[i0]), best_s)
            best_l = np.where(better, lat, best_l)
        return best_s, best_l

    def frenet_to_cartesian(
        self, s: np.ndarray, l: np.ndarray, dl: np.ndarray, ddl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cartesian pose and curvature of a Frenet curve (Apollo ``CartesianFrenetConverter``).

        Args:
            s: Stations (M,) [m]; l: lateral offsets (M,) [m]; dl = dl/ds (M,) [-]; ddl = d²l/ds² (M,) [1/m].

        Returns:
            x, y [m], heading [rad] (wrapped), curvature [1/m], each (M,). Requires 1 − κ_r·l > 0.
        """
        s, l, dl, ddl = (np.asarray(v, dtype=float) for v in (s, l, dl, ddl))
        xr, yr, hr, kr = self.interpolate(s)
        dkr = np.interp(s, self.s, self.dcurvature)
        one_m = 1.0 - kr * l
        dth = np.arctan2(dl, one_m)
        cos_d = np.cos(dth)
        x = xr - l * np.sin(hr)
        y = yr + l * np.cos(hr)
        k_l_prime = dkr * l + kr * dl
        kappa = ((ddl + k_l_prime * np.tan(dth)) * cos_d**2 / one_m + kr) * cos_d / one_m
        return x, y, _wrap(hr + dth), kappa
