"""Rigid registration of the printed model to the planned shell: landmarks, ICP, automatic start.

All matrices are 4x4 homogeneous. The result maps printed coordinates onto the plan; ICP itself
moves samples of the planned shell onto the printed surface (so the one locator of the printed
surface serves both ICP and the distance measurement) and the result is inverted at the end.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from acetadesk.base.errors import ValidationError
from acetadesk.base.progress import Task
from acetadesk.validation.closest import SurfaceLocator
from acetadesk.validation.geometry import TriangleMesh, apply_matrix

MIN_LANDMARK_PAIRS = 3


@dataclass
class IcpSettings:
    """Named settings of the surface refinement and the automatic alignment."""

    samples: int = 5000  # points of the planned shell used by the final ICP
    max_iterations: int = 60
    min_inlier_mm: float = 0.5  # pairs closer than this are always kept
    inlier_sigmas: float = 3.0  # beyond this many robust sigmas (1.4826 x median) a pair is dropped
    min_normal_cos: float = 0.0  # pairs whose normals face apart (other side of the wall) are dropped
    converged_rad: float = 1e-5
    converged_mm: float = 1e-4
    coarse_samples: int = 1500  # per automatic-alignment candidate
    coarse_iterations: int = 25
    score_fraction: float = 0.75  # candidates are ranked by the RMS of their closest 75% of pairs
    close_eigen_ratio: float = 0.85  # principal axes this alike are ambiguous: try rotations too


@dataclass
class LandmarkFit:
    """A landmark transform (moving to fixed) with its residuals."""

    matrix: np.ndarray
    rms_mm: float
    residuals_mm: np.ndarray
    scale: float


@dataclass
class IcpFit:
    """The outcome of one ICP run (source to target)."""

    matrix: np.ndarray
    rms_mm: float
    inlier_fraction: float
    iterations: int
    converged: bool
    score_mm: float


@dataclass
class RegistrationResult:
    """How the printed model was put onto the plan; `matrix` maps printed to planned coordinates."""

    matrix: np.ndarray
    method: str
    rms_mm: float
    landmark_rms_mm: float | None = None
    landmark_residuals_mm: list[float] = field(default_factory=list)
    landmark_rms_final_mm: float | None = None  # landmarks under the final (refined) transform
    n_landmarks: int = 0
    scale: float = 1.0
    icp_rms_mm: float | None = None
    icp_inlier_fraction: float | None = None
    icp_iterations: int | None = None
    icp_converged: bool | None = None
    initial_alignment: str = ""
    candidates: list[dict] = field(default_factory=list)

    @property
    def rotation_deg(self) -> float:
        """Angle of the rotation part in degrees."""
        r = self.matrix[:3, :3] / self.scale
        return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))

    @property
    def translation_mm(self) -> np.ndarray:
        """Translation part in mm."""
        return self.matrix[:3, 3].copy()

    def to_dict(self) -> dict:
        """Plain JSON-ready data."""
        return {
            "method": self.method,
            "registration_rms_mm": self.rms_mm,
            "landmark_rms_mm": self.landmark_rms_mm,
            "landmark_residuals_mm": [float(r) for r in self.landmark_residuals_mm],
            "landmark_rms_final_mm": self.landmark_rms_final_mm,
            "n_landmarks": self.n_landmarks,
            "scale": self.scale,
            "icp_rms_mm": self.icp_rms_mm,
            "icp_inlier_fraction": self.icp_inlier_fraction,
            "icp_iterations": self.icp_iterations,
            "icp_converged": self.icp_converged,
            "initial_alignment": self.initial_alignment,
            "candidates": self.candidates,
            "matrix_printed_to_planned": self.matrix.tolist(),
        }


def check_landmarks(points: np.ndarray, name: str) -> None:
    """Raise ValidationError unless the points can fix a rigid transform (3+, not on one line)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) < MIN_LANDMARK_PAIRS:
        raise ValidationError(
            f"{len(pts)} landmark pair(s) on the {name} model: a rigid registration needs at least "
            f"{MIN_LANDMARK_PAIRS} (the paper used 10); add more, or align automatically."
        )
    if not np.isfinite(pts).all():
        raise ValidationError(f"A landmark on the {name} model is not a number; place it again.")
    s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    spread = s / np.sqrt(len(pts))  # RMS extent along the principal directions, mm
    if spread[0] < 1.0:
        raise ValidationError(
            f"The landmarks on the {name} model lie within 1 mm of each other; spread them over the model."
        )
    if spread[1] < max(0.5, 0.02 * spread[0]):
        raise ValidationError(
            f"The landmarks on the {name} model lie (nearly) on one line, so the rotation about "
            "that line is undetermined; add landmarks away from that line."
        )


def landmark_transform(moving: np.ndarray, fixed: np.ndarray, allow_scaling: bool = False) -> LandmarkFit:
    """Least-squares rigid (or similarity) transform taking `moving` landmarks onto `fixed`."""
    mv = np.asarray(moving, dtype=float).reshape(-1, 3)
    fx = np.asarray(fixed, dtype=float).reshape(-1, 3)
    if len(mv) != len(fx):
        raise ValidationError(f"{len(mv)} and {len(fx)} landmarks: they must come in pairs.")
    check_landmarks(fx, "planned")
    check_landmarks(mv, "printed")
    cm, cf = mv.mean(axis=0), fx.mean(axis=0)
    a, b = mv - cm, fx - cf
    u, s, vt = np.linalg.svd(a.T @ b)  # Kabsch / Umeyama
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    dm = np.diag([1.0, 1.0, d])
    rot = vt.T @ dm @ u.T
    scale = float((s * np.diag(dm)).sum() / (a**2).sum()) if allow_scaling else 1.0
    m = np.eye(4)
    m[:3, :3] = scale * rot
    m[:3, 3] = cf - scale * rot @ cm
    res = np.linalg.norm(apply_matrix(m, mv) - fx, axis=1)
    return LandmarkFit(m, float(np.sqrt(np.mean(res**2))), res, scale)


def _rotation(omega: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector `omega` (Rodrigues)."""
    theta = float(np.linalg.norm(omega))
    if theta < 1e-12:
        return np.eye(3)
    k = omega / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def _trimmed_rms(r: np.ndarray, fraction: float) -> float:
    keep = np.sort(r)[: max(1, int(len(r) * fraction))]
    return float(np.sqrt(np.mean(keep**2)))


def icp(
    source: np.ndarray,
    source_normals: np.ndarray,
    target: SurfaceLocator,
    initial: np.ndarray,
    settings: IcpSettings,
    max_iterations: int | None = None,
    task: Task | None = None,
    stage: str = "Refining the registration",
) -> IcpFit:
    """Trimmed point-to-plane ICP of source points onto the target surface, from `initial`.

    A pair is dropped when it lies beyond max(min_inlier_mm, inlier_sigmas robust sigmas) or its
    normals face apart, so a leftover support or a missing part of the print does not pull.
    """
    m = np.asarray(initial, dtype=float).copy()
    iters = max_iterations or settings.max_iterations
    converged, it = False, 0
    for it in range(1, iters + 1):
        p = apply_matrix(m, source)
        cp = target.query(p)
        nt = target.face_normals[cp.faces]
        ns = source_normals @ m[:3, :3].T
        ns /= np.linalg.norm(ns, axis=1, keepdims=True)
        r = cp.distances
        thr = max(settings.min_inlier_mm, settings.inlier_sigmas * 1.4826 * float(np.median(r)))
        inl = (r <= thr) & (np.einsum("ij,ij->i", ns, nt) > settings.min_normal_cos)
        if inl.sum() < 12:
            raise ValidationError(
                "The printed and planned surfaces hardly overlap after alignment; check that both "
                "files show the same model (and the landmarks, if given)."
            )
        c0 = p[inl].mean(axis=0)
        pc, n = p[inl] - c0, nt[inl]
        a = np.hstack([np.cross(pc, n), n])
        b = -np.einsum("ij,ij->i", p[inl] - cp.points[inl], n)
        x = np.linalg.solve(a.T @ a + 1e-9 * np.eye(6), a.T @ b)
        d = np.eye(4)
        d[:3, :3] = _rotation(x[:3])
        d[:3, 3] = c0 + x[3:] - d[:3, :3] @ c0
        m = d @ m
        if task is not None:
            task.report(stage, it / iters)
        if np.linalg.norm(x[:3]) < settings.converged_rad and np.linalg.norm(x[3:]) < settings.converged_mm:
            converged = True
            break
    r = target.query(apply_matrix(m, source)).distances
    thr = max(settings.min_inlier_mm, settings.inlier_sigmas * 1.4826 * float(np.median(r)))
    inl = r <= thr
    return IcpFit(
        matrix=m,
        rms_mm=float(np.sqrt(np.mean(r[inl] ** 2))),
        inlier_fraction=float(inl.mean()),
        iterations=it,
        converged=converged,
        score_mm=_trimmed_rms(r, settings.score_fraction),
    )


def _principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = points.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((points - c).T))
    order = np.argsort(w)[::-1]
    return c, w[order], v[:, order]


def _axis_rotation(axis: int, angle: float) -> np.ndarray:
    r = np.eye(3)
    i, j = [k for k in range(3) if k != axis]
    c, s = np.cos(angle), np.sin(angle)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def principal_axes_candidates(
    source: np.ndarray, target: np.ndarray, close_ratio: float = 0.85
) -> list[tuple[str, np.ndarray]]:
    """Start transforms (source to target) matching principal axes, one per sign choice.

    Where two axes are nearly equal in extent their directions are arbitrary, so rotations about
    the third axis in 30 degree steps are tried as well.
    """
    cs, ws, vs = _principal_axes(source)
    ct, wt, vt = _principal_axes(target)
    spins, spin_axis = [0.0], 2
    for pair, third in (((0, 1), 2), ((1, 2), 0)):
        ratio = min(ws[pair[1]] / ws[pair[0]], wt[pair[1]] / wt[pair[0]])
        if ratio > close_ratio:
            spins = [np.radians(30.0 * k) for k in range(12)]
            spin_axis = third
            break
    out = []
    for signs in itertools.product((1.0, -1.0), repeat=3):
        for angle in spins:
            spin = _axis_rotation(spin_axis, angle)
            rot = vt @ np.diag(signs) @ spin @ vs.T
            if np.linalg.det(rot) < 0:
                continue
            m = np.eye(4)
            m[:3, :3] = rot
            m[:3, 3] = ct - rot @ cs
            name = "principal axes, signs " + "".join("+" if s > 0 else "-" for s in signs)
            if angle:
                name += f", turned {np.degrees(angle):.0f} deg"
            out.append((name, m))
    return out


def register(
    planned: TriangleMesh,
    printed: SurfaceLocator,
    landmarks: tuple[np.ndarray, np.ndarray] | None = None,
    refine: bool = True,
    allow_scaling: bool = False,
    settings: IcpSettings | None = None,
    task: Task | None = None,
) -> RegistrationResult:
    """Register the printed surface to the planned shell.

    With `landmarks` = (planned points, printed points): the landmark transform, then ICP unless
    `refine` is False. Without: principal axes (every sign choice, plus no motion at all) each
    refined by a short ICP, the best by trimmed RMS refined fully.
    """
    settings = settings or IcpSettings()
    task = task or Task()
    src, src_n = planned.sample(settings.samples, seed=1)
    if landmarks is not None:
        lm_planned, lm_printed = landmarks
        fit = landmark_transform(lm_printed, lm_planned, allow_scaling)
        result = RegistrationResult(
            matrix=fit.matrix,
            method="landmarks",
            rms_mm=fit.rms_mm,
            landmark_rms_mm=fit.rms_mm,
            landmark_residuals_mm=list(fit.residuals_mm),
            n_landmarks=len(lm_planned),
            scale=fit.scale,
            initial_alignment=f"{len(lm_planned)} landmark pairs",
        )
        task.report("Registering landmarks", 1.0)
        if not refine:
            return result
        best = icp(src, src_n, printed, np.linalg.inv(fit.matrix), settings, task=task)
        method = "landmarks+icp"
    else:
        if not refine:
            raise ValidationError(
                "Automatic alignment always refines on the surfaces; give landmark files to "
                "register without refinement."
            )
        pr_pts, _ = printed.mesh.sample(settings.coarse_samples * 2, seed=2)
        pl_pts, _ = planned.sample(settings.coarse_samples * 2, seed=3)
        cands = [
            ("no motion", np.eye(4)),
            *principal_axes_candidates(pl_pts, pr_pts, settings.close_eigen_ratio),
        ]
        csrc, csrc_n = planned.sample(settings.coarse_samples, seed=4)
        scored = []
        for i, (name, m0) in enumerate(cands):
            task.report("Aligning automatically", i / len(cands))
            try:
                fit_c = icp(csrc, csrc_n, printed, m0, settings, settings.coarse_iterations)
            except ValidationError:
                continue
            scored.append((fit_c.score_mm, name, fit_c))
        if not scored:
            raise ValidationError("No automatic alignment overlaps the two surfaces; use landmarks.")
        scored.sort(key=lambda s: s[0])
        _, name, coarse = scored[0]
        best = icp(src, src_n, printed, coarse.matrix, settings, task=task)
        method = "identity+icp" if name == "no motion" else "principal-axes+icp"
        result = RegistrationResult(
            matrix=np.eye(4),
            method=method,
            rms_mm=0.0,
            initial_alignment=name,
            candidates=[{"start": n, "score_mm": s} for s, n, _ in scored],
        )
    result.matrix = np.linalg.inv(best.matrix)
    result.method = method
    result.rms_mm = best.rms_mm
    result.icp_rms_mm = best.rms_mm
    result.icp_inlier_fraction = best.inlier_fraction
    result.icp_iterations = best.iterations
    result.icp_converged = best.converged
    if landmarks is not None:
        lm_planned, lm_printed = landmarks
        res = np.linalg.norm(apply_matrix(result.matrix, lm_printed) - lm_planned, axis=1)
        result.landmark_rms_final_mm = float(np.sqrt(np.mean(res**2)))
    return result
