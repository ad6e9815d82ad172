"""Robust rigid registration of each fragment onto the template, main fragment first.

Point-to-plane ICP of a fragment's outer-surface vertices onto the template's surface (libigl
closest points), with what makes it hold on a fracture:
- pairs whose normals differ by more than 60 degrees, or that lie beyond a distance that shrinks
  from `start_inlier_mm` to `final_inlier_mm` (and beyond three robust sigmas), are dropped, and the
  rest weighted by Tukey's biweight: fracture surfaces and the template's own differences do not pull;
- once a fragment is placed, the template's faces it covers are taken away from the next fragments'
  target (each fragment goes onto the part of the template it belongs to, not onto one already filled),
  and a fragment's vertices that enter a placed fragment are pushed back onto that fragment's surface
  (a penetration term);
- several starts (the CT position, and turns of `start_turn_deg` about each axis through the
  fragment's centre), each run briefly, the best by trimmed residual plus penetration run to the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acetadesk.base.progress import Task
from acetadesk.reduction import rigid
from acetadesk.reduction.surfaces import Solid, Surface, Target


@dataclass
class RegistrationSettings:
    """Named settings of the per-fragment ICP."""

    samples: int = 6000
    coarse_samples: int = 800
    iterations: int = 60
    coarse_iterations: int = 25
    start_inlier_mm: float = 12.0
    final_inlier_mm: float = 2.5
    min_inlier_mm: float = 1.0
    normal_cos: float = 0.5
    claim_mm: float = 3.0
    """Template faces this close to a placed fragment (normals agreeing) belong to it."""
    penetration_mm: float = 1.5
    penetration_weight: float = 2.0
    start_turn_deg: float = 8.0
    score_fraction: float = 0.75
    converged_mm: float = 0.005


@dataclass
class Fit:
    """One fragment's registration: the matrix from its CT position onto the template, and how well."""

    matrix: np.ndarray
    score_mm: float
    inlier_fraction: float
    penetration_mm: float
    iterations: int
    start: str


def _tukey(r: np.ndarray, c: float) -> np.ndarray:
    w = np.zeros_like(r)
    inside = r < c
    w[inside] = (1.0 - (r[inside] / c) ** 2) ** 2
    return w


def _solve(p: np.ndarray, q: np.ndarray, n: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The small rigid step minimising sum w ((p' - q) . n)^2 (linearised point-to-plane)."""
    c0 = (p * w[:, None]).sum(axis=0) / max(float(w.sum()), 1e-12)
    a = np.hstack([np.cross(p - c0, n), n]) * np.sqrt(w)[:, None]
    b = -np.einsum("ij,ij->i", p - q, n) * np.sqrt(w)
    x = np.linalg.lstsq(a.T @ a + 1e-6 * np.eye(6), a.T @ b, rcond=None)[0]
    return rigid.motion(rigid.rotation(x[:3]), x[3:], c0)


class _Problem:
    """One fragment against the template (and the fragments already placed)."""

    def __init__(self, surface: Surface, target: Target, placed: list[Solid], s: RegistrationSettings):
        self.surface, self.target, self.placed, self.s = surface, target, placed, s
        self.centre = (
            surface.points[surface.fit].mean(axis=0) if surface.fit.any() else surface.points.mean(axis=0)
        )

    def pairs(self, m: np.ndarray, pts: np.ndarray, nrm: np.ndarray, cap: float):
        p = rigid.apply(m, pts)
        ns = rigid.apply_normals(m, nrm)
        d, q, nt = self.target.query(p)
        ok = np.einsum("ij,ij->i", ns, nt) > self.s.normal_cos
        med = float(np.median(d[ok])) if ok.any() else cap
        thr = min(cap, max(self.s.min_inlier_mm, 3.0 * 1.4826 * med))
        w = _tukey(d, thr) * ok
        return p, q, nt, w, d

    def penetration(self, m: np.ndarray, pts: np.ndarray):
        """Points of the fragment inside a placed fragment: their position, the surface point, its normal."""
        if not self.placed:
            return None
        p = rigid.apply(m, pts)
        out: tuple[list[np.ndarray], ...] = ([], [], [], [])
        for solid in self.placed:
            hit, depth, way = solid.inside(p, self.s.penetration_mm)
            out[0].append(p[hit])
            out[1].append(p[hit] + depth[:, None] * way)
            out[2].append(way)
            out[3].append(depth)
        return tuple(np.concatenate(o) for o in out)

    def score(
        self, m: np.ndarray, pts: np.ndarray, nrm: np.ndarray, all_pts: np.ndarray
    ) -> tuple[float, float, float]:
        """(trimmed mean distance of the fitted vertices, inlier share, mean penetration of all)."""
        _, _, _, w, d = self.pairs(m, pts, nrm, self.s.final_inlier_mm)
        keep = np.sort(d)[: max(1, int(len(d) * self.s.score_fraction))]
        pen = self.penetration(m, all_pts)
        pen_mm = float(pen[3].sum() / len(all_pts)) if pen is not None and len(pen[3]) else 0.0
        return float(keep.mean()), float((w > 0).mean()), pen_mm

    def run(self, m0: np.ndarray, pts, nrm, all_pts, iterations: int) -> tuple[np.ndarray, int]:
        m = m0.copy()
        s = self.s
        anneal = max(1, iterations * 2 // 3)
        it = 0
        for it in range(1, iterations + 1):
            cap = s.start_inlier_mm * (s.final_inlier_mm / s.start_inlier_mm) ** min(1.0, (it - 1) / anneal)
            p, q, n, w, _ = self.pairs(m, pts, nrm, cap)
            if np.count_nonzero(w) < 12:
                break
            pen = self.penetration(m, all_pts)
            if pen is not None and len(pen[0]):
                wp = np.full(len(pen[0]), s.penetration_weight * float(w.sum()) / max(len(pts), 1))
                p, q, n = np.vstack([p, pen[0]]), np.vstack([q, pen[1]]), np.vstack([n, pen[2]])
                w = np.concatenate([w, wp])
            step = _solve(p, q, n, w)
            m = step @ m
            moved = rigid.displacement_mm(step, pts[:: max(1, len(pts) // 200)])
            if moved < s.converged_mm and it > anneal:
                break
        return m, it


def starts(centre: np.ndarray, turn_deg: float) -> list[tuple[str, np.ndarray]]:
    """Start matrices: no motion, and a turn of +-`turn_deg` about each patient axis through `centre`."""
    out = [("CT position", np.eye(4))]
    if turn_deg <= 0:
        return out
    for axis, name in enumerate("xyz"):
        for sign in (1.0, -1.0):
            v = np.zeros(3)
            v[axis] = sign * np.radians(turn_deg)
            out.append(
                (
                    f"turned {sign * turn_deg:+.0f} deg about {name}",
                    rigid.motion(rigid.rotation(v), centre_mm=centre),
                )
            )
    return out


def register_fragment(
    surface: Surface,
    target: Target,
    placed: list[Solid],
    settings: RegistrationSettings,
    initial: np.ndarray | None = None,
    task: Task | None = None,
    seed: int = 0,
    candidates: list[tuple[str, np.ndarray]] | None = None,
) -> Fit:
    """Register one fragment surface onto `target` (avoiding `placed`), from several starts.

    `candidates` (name, matrix applied after `initial`) replace the default starts.
    """
    task = task or Task()
    prob = _Problem(surface, target, placed, settings)
    m_init = np.eye(4) if initial is None else np.asarray(initial, dtype=float)
    cpts, cnrm = surface.sample(settings.coarse_samples, seed + 1)
    call, _ = surface.sample(settings.coarse_samples, seed + 2, fit_only=False)
    centre = rigid.apply(m_init, prob.centre[None])[0]
    tried = []
    cands = candidates if candidates is not None else starts(centre, settings.start_turn_deg)
    for i, (name, m0) in enumerate(cands):
        m, _ = prob.run(m0 @ m_init, cpts, cnrm, call, settings.coarse_iterations)
        sc, _, pen = prob.score(m, cpts, cnrm, call)
        tried.append((sc + pen, name, m))
        task.report("reduce", (i + 1) / (len(cands) + 2))
    tried.sort(key=lambda t: t[0])
    _, name, m = tried[0]
    pts, nrm = surface.sample(settings.samples, seed + 3)
    allp, _ = surface.sample(2 * settings.samples, seed + 4, fit_only=False)
    m, iters = prob.run(m, pts, nrm, allp, settings.iterations)
    sc, inl, pen = prob.score(m, pts, nrm, allp)
    task.report("reduce", 1.0)
    return Fit(m, sc, inl, pen, iters, name)


def claimed(template: Surface, placed: Surface, claim_mm: float, normal_cos: float) -> np.ndarray:
    """Template vertices covered by a placed fragment: near its outer surface, facing the same way."""
    if not placed.fit.any():
        return np.zeros(len(template.points), dtype=bool)
    d, _, n = Target.of(placed, placed.fit).query(template.points)
    return (d < claim_mm) & (np.einsum("ij,ij->i", template.normals, n) > normal_cos)
