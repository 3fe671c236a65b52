"""Reference path (route centreline) with Frenet projection and Frenet -> Cartesian conversion.

The polyline is interpolated with a ``scipy.interpolate.CubicSpline`` in its chord length and resampled at a
constant ``ds``; s is that chord-length parameter (≈ arc length for ds ≲ 1 m). A kinked polyline (recorded maps:
lanelet joins, coarse turn geometry) makes the interpolating spline's curvature spike far above what a car can
steer, which leaves every curvature-bounded path QP on it infeasible; with ``max_curvature`` the polyline is then
fitted by a cubic smoothing spline (``scipy.interpolate.make_smoothing_spline``, one per coordinate) whose
smoothing weight is the smallest that brings |κ| under the bound, within ``max_deviation`` of the polyline.
Projection uses a ``scipy.spatial.cKDTree`` on the resampled vertices plus exact refinement on the two adjacent
segments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline, make_smoothing_spline
from scipy.spatial import cKDTree


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.asarray((angle + np.pi) % (2.0 * np.pi) - np.pi)


def _curvature(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed curvature [1/m] of a planar curve from its first / second derivatives (N, 2)."""
    num = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return np.asarray(num / np.maximum(np.hypot(d1[:, 0], d1[:, 1]) ** 3, 1e-12))


_Fit = tuple[float, float, float, np.ndarray, np.ndarray, np.ndarray]  # lambda, deviation, bound excess, xy, d1, d2
_LOG_LAMBDA_RANGE = (-6.0, 4.0)  # [log10 m^3] smoothing weights searched
_LOG_LAMBDA_STEPS = 12  # bisection steps on log10(lambda): resolution 10 / 2^12 (0.6 % in lambda)


def _smoothest_within(
    u: np.ndarray,
    pts: np.ndarray,
    s: np.ndarray,
    max_curvature: float,
    max_deviation: float,
    max_curvature_rate: float = math.inf,
) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray] | None:
    """Smallest smoothing weight whose fit keeps |κ| ≤ max_curvature and |dκ/ds| ≤ max_curvature_rate, capped by
    ``max_deviation``.

    Curvature (and its rate) fall and deviation grows monotonically in λ (up to numerics), so both are
    bisections on log λ. Returns (λ, deviation [m], xy, d1, d2) at stations s, or None when even the least
    smoothing moves a vertex farther than ``max_deviation``.
    """

    def fit(log_lam: float) -> _Fit:
        lam = 10.0**log_lam
        sx = make_smoothing_spline(u, pts[:, 0], lam=lam)
        sy = make_smoothing_spline(u, pts[:, 1], lam=lam)
        dev = float(np.max(np.hypot(sx(u) - pts[:, 0], sy(u) - pts[:, 1])))
        xy = np.column_stack([sx(s), sy(s)])
        d1 = np.column_stack([sx(s, 1), sy(s, 1)])
        d2 = np.column_stack([sx(s, 2), sy(s, 2)])
        return lam, dev, _excess(_curvature(d1, d2), s, max_curvature, max_curvature_rate), xy, d1, d2

    lo, hi = _LOG_LAMBDA_RANGE
    least = fit(lo)
    if least[1] > max_deviation:
        return None
    if least[2] <= 1.0:
        return least[0], least[1], least[3], least[4], least[5]
    feasible: _Fit | None = None  # smallest lambda seen within both bounds and the deviation cap
    smoothest = least  # largest lambda seen within the deviation cap (the fallback when the bounds are out of reach)
    for _ in range(_LOG_LAMBDA_STEPS):
        mid = 0.5 * (lo + hi)
        cand = fit(mid)
        if cand[1] > max_deviation:
            hi = mid
        elif cand[2] <= 1.0:
            feasible, hi = cand, mid
        else:
            smoothest, lo = cand, mid
    best = feasible if feasible is not None else smoothest
    lam, dev, _, xy, d1, d2 = best
    return lam, dev, xy, d1, d2


def _excess(curv: np.ndarray, s: np.ndarray, max_curvature: float, max_curvature_rate: float) -> float:
    """max(|κ| / max_curvature, |dκ/ds| / max_curvature_rate) over the samples (≤ 1: both bounds hold)."""
    out = float(np.max(np.abs(curv))) / max_curvature
    if math.isfinite(max_curvature_rate) and curv.size > 2:
        out = max(out, float(np.max(np.abs(np.gradient(curv, s)))) / max_curvature_rate)
    return out


@dataclass(frozen=True)
class ReferencePath:
    """Resampled reference path.

    Attributes:
        s: Station of each vertex, (N,) [m], s[0] = 0, spacing ds.
        x, y: Vertex positions, (N,) [m].
        heading: Tangent heading, (N,) [rad], unwrapped (continuous).
        curvature: Signed curvature (left positive), (N,) [1/m].
        dcurvature: dκ/ds, (N,) [1/m²].
        smoothing: smoothing weight λ of the fit [m³] (0 = the interpolating spline).
        fit_deviation_m: [m] largest distance of the input polyline's vertices from the fitted curve (0 when
            interpolated).

    Build with :meth:`from_polyline`. Shapes are validated in ``__post_init__`` (ValueError).
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    dcurvature: np.ndarray
    smoothing: float = 0.0
    fit_deviation_m: float = 0.0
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
    def from_polyline(
        cls,
        points: np.ndarray,
        ds: float = 0.5,
        max_curvature: float | None = None,
        max_deviation: float = 0.5,
        max_curvature_rate: float | None = None,
        rate_max_deviation: float | None = None,
    ) -> ReferencePath:
        """Fit an (M, 2) polyline [m] (M ≥ 2, no repeated points) and resample it at ``ds`` [m].

        Args:
            points: polyline vertices (M, 2) [m].
            ds: resampling step [m].
            max_curvature: [1/m] when the interpolating spline exceeds it anywhere (and M ≥ 5), the smoothing
                spline with the smallest weight λ that keeps |κ| ≤ max_curvature is used instead (bisection on
                log λ); None = always interpolate.
            max_deviation: [m] the fit never moves a vertex farther than this; when the curvature bound needs
                more, the smoothest fit within it is used (its curvature then still exceeds the bound).
            max_curvature_rate: [1/m^2] the same for |dκ/ds| (kinked joins of recorded lane polylines: a
                curvature spike a metre long); the refit then meets both bounds. None = no rate bound.
            rate_max_deviation: [m] the deviation cap when only the rate bound is broken (a tight one: a
                kink's spike spreads within millimetres, while a smooth road's own curvature ramps stay);
                None = ``max_deviation``.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (M>=2, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)) or not ds > 0:
            raise ValueError("points must be finite and ds > 0")
        if max_curvature is not None and not (max_curvature > 0 and max_deviation > 0):
            raise ValueError("max_curvature and max_deviation must be > 0")
        if max_curvature_rate is not None and not (max_curvature_rate > 0 and max_deviation > 0):
            raise ValueError("max_curvature_rate and max_deviation must be > 0")
        if rate_max_deviation is not None and not rate_max_deviation > 0:
            raise ValueError("rate_max_deviation must be > 0")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        keep = np.concatenate([[True], seg > 1e-9])
        pts = pts[keep]
        if pts.shape[0] < 2:
            raise ValueError("polyline is degenerate (all points coincide)")
        u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        n = max(int(np.floor(u[-1] / ds)) + 1, 2)
        s = ds * np.arange(n)  # constant spacing; a tail shorter than ds is dropped
        if pts.shape[0] == 2:
            d = (pts[1] - pts[0]) / u[-1]
            xy = pts[0] + s[:, None] * d
            heading = np.full(n, float(np.arctan2(d[1], d[0])))
            zero = np.zeros(n)
            return cls(s=s, x=xy[:, 0], y=xy[:, 1], heading=heading, curvature=zero, dcurvature=zero)
        # 1. interpolating spline in chord length; 2. if its curvature (or curvature rate) breaks its bound, the
        # least smoothing that meets both within max_deviation; 3. resample and take analytic derivatives
        spline = CubicSpline(u, pts, axis=0, bc_type="natural")
        xy, d1, d2 = spline(s), spline(s, 1), spline(s, 2)
        curv = _curvature(d1, d2)
        lam_used, deviation = 0.0, 0.0
        k_max = math.inf if max_curvature is None else max_curvature
        dk_max = math.inf if max_curvature_rate is None else max_curvature_rate
        if pts.shape[0] >= 5 and _excess(curv, s, k_max, dk_max) > 1.0:
            cap = max_deviation
            if rate_max_deviation is not None and _excess(curv, s, k_max, math.inf) <= 1.0:
                cap = min(cap, rate_max_deviation)  # only the rate bound is broken
            fit = _smoothest_within(u, pts, s, k_max, cap, dk_max)
            if fit is not None:
                lam_used, deviation, xy, d1, d2 = fit
                curv = _curvature(d1, d2)
        heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
        dcurv = np.gradient(curv, s) if n > 2 else np.zeros(n)
        return cls(
            s=s,
            x=xy[:, 0],
            y=xy[:, 1],
            heading=heading,
            curvature=curv,
            dcurvature=dcurv,
            smoothing=lam_used,
            fit_deviation_m=deviation,
        )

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
