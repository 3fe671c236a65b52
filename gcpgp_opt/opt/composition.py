"""Step 9 of the planner, composition: a profile along l(s) -> Cartesian rear-axle poses and curvature.

:func:`compose` composes ruckig's arc-length profile sigma(t) (speed and acceleration are ruckig's);
:func:`compose_stations` composes a station profile, e.g. the QP's own, with ``v = s' f``,
``a = s'' f + s'^2 f'``; :func:`refined_reference` projects a refined plan (CasADi) back to the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcpgp_opt.opt.route_frame import ArcLength, PathPlan, RouteFrame
from gcpgp_opt.types import FloatArray
from solvers.ruckig_profile import ProfileResult
from solvers.speed_qp import SpeedQPResult


# ------------------------------------------------------------------------------------------------ compose
@dataclass(frozen=True)
class ComposedPlan:
    """The executed plan on the output grid (T,): rear-axle poses, curvature [1/m], speed, acceleration."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    curvature: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    s: FloatArray


def compose(
    frame: RouteFrame, path: PathPlan, s0: float, profile: ProfileResult | SampledProfile, arc: ArcLength
) -> ComposedPlan:
    """An arc-length profile sigma(t) (ruckig's, from the ego) along l(s) -> Cartesian rear-axle poses.

    The plan's speed and acceleration are the profile's own (d sigma / dt, d^2 sigma / dt^2): ruckig's limits
    are the executed plan's limits, with no Frenet-factor distortion.
    """
    s = s0 + arc.to_station(profile.s)
    l, dl, ddl = path.sample(s)
    x, y, h, kappa = frame.ref.frenet_to_cartesian(s, l, dl, ddl)
    return ComposedPlan(profile.t, x, y, h, kappa, np.maximum(profile.v, 0.0), np.asarray(profile.a, np.float64), s)


def compose_stations(
    frame: RouteFrame, path: PathPlan, s0: float, profile: SampledProfile, arc: ArcLength
) -> ComposedPlan:
    """A station profile s(t) (the speed QP's, relative to ``s0``) along l(s) -> Cartesian poses.

    Speed ``v = s' f(s)`` and acceleration ``a = s'' f(s) + s'^2 f'(s)`` with ``f = d sigma / d s``.
    """
    s_rel = np.asarray(profile.s, np.float64)
    s = s0 + s_rel
    l, dl, ddl = path.sample(s)
    x, y, h, kappa = frame.ref.frenet_to_cartesian(s, l, dl, ddl)
    f = arc.factor_at(s_rel)
    v = np.maximum(profile.v * f, 0.0)
    a = profile.a * f + profile.v**2 * arc.dfactor_at(s_rel)
    return ComposedPlan(profile.t, x, y, h, kappa, v, a, s)


# ------------------------------------------------------------------------------------------------ CasADi
@dataclass(frozen=True)
class SampledProfile:
    """A station profile on a time grid (T,), relative to the planning station s0; ``sample`` interpolates.

    Same ``sample(t) -> (s, v, a)`` interface as the speed QP's result, so ruckig's knots can be taken from
    either. Attributes: t [s], s [m], v [m/s], a [m/s^2], all (T,).
    """

    t: FloatArray
    s: FloatArray
    v: FloatArray
    a: FloatArray

    def __post_init__(self) -> None:
        n = self.t.shape
        if any(getattr(self, k).shape != n for k in ("s", "v", "a")):
            raise ValueError("SampledProfile arrays must share the shape of t")

    def sample(self, t_query: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tq = np.asarray(t_query, np.float64)
        return np.interp(tq, self.t, self.s), np.interp(tq, self.t, self.v), np.interp(tq, self.t, self.a)


def qp_plan(
    frame: RouteFrame, path: PathPlan, s0: float, result: SpeedQPResult, t: FloatArray, arc: ArcLength
) -> ComposedPlan:
    """The QP plan before ruckig: the speed QP's own s(t) on grid t with the path's l(s) (CasADi's reference)."""
    s, v, a = result.sample(t)
    prof = SampledProfile(t, np.maximum.accumulate(s), np.maximum(v, 0.0), a)
    return compose_stations(frame, path, s0, prof, arc)


def refined_reference(
    frame: RouteFrame,
    path: PathPlan,
    s0: float,
    qp: ComposedPlan,
    refined: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[PathPlan, SampledProfile]:
    """Project a refined trajectory back to the frame: (path, station profile) for ruckig and compose.

    Args:
        frame, path, s0: the frame, the QP path and the planning station.
        qp: the QP plan on the output grid (T,) that was refined.
        refined: (x, y, v, a) of the first N + 1 <= T refined samples (rear axle) [m], [m/s], [m/s^2].

    Returns:
        The path with l(s) replaced by the refined offsets over the refined stretch (QP path beyond it, both on
        the QP path's stations plus the refined ones), and the station profile: refined stations / speeds
        over the refined samples, the QP's beyond them shifted to stay continuous.
    """
    rx, ry, rv, ra = (np.asarray(q, np.float64) for q in refined)
    n = rx.shape[0]
    rs, rl = frame.ref.project(np.stack([rx, ry], axis=-1))
    rs = np.maximum.accumulate(rs)
    # path: refined offsets on the refined (strictly increasing) stations, the QP path outside them
    keep = np.concatenate([[True], np.diff(rs) > 1e-3])
    rs_k, rl_k = rs[keep], rl[keep]
    if path.s.shape[0] and rs_k.shape[0] >= 2:
        outside = (path.s < rs_k[0]) | (path.s > rs_k[-1])
        s_k = np.concatenate([path.s[outside], rs_k])
        l_k = np.concatenate([path.sample(path.s[outside])[0], rl_k])
        order = np.argsort(s_k, kind="stable")
        s_k, l_k = s_k[order], l_k[order]
        dl = np.gradient(l_k, s_k) if s_k.shape[0] >= 2 else np.zeros_like(l_k)
        ddl = np.gradient(dl, s_k) if s_k.shape[0] >= 2 else np.zeros_like(l_k)
        new_path = PathPlan(s_k, l_k, dl, ddl, None)
    else:  # the refined stretch has no length (standing still): the QP path is kept
        new_path = path
    # station profile: rear-axle speed / acceleration -> station rates (divide by the Frenet factor)
    l, dl_r, _ = new_path.sample(rs)
    _, _, _, kr = frame.ref.interpolate(rs)
    factor = np.maximum(np.sqrt((1.0 - kr * l) ** 2 + dl_r**2), 1e-3)
    s_rel = np.concatenate([rs - s0, (qp.s[n:] - s0) + (rs[-1] - qp.s[n - 1])])
    v_st = np.concatenate([np.maximum(rv, 0.0) / factor, qp.velocity[n:]])
    a_st = np.concatenate([ra / factor, qp.acceleration[n:]])
    return new_path, SampledProfile(qp.t.copy(), np.maximum.accumulate(s_rel), v_st, a_st)
