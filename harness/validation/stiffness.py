"""Joint time constants of a MuJoCo model and the RK4 step they allow.

MuJoCo's RK4 integrates joint damping and stiffness explicitly, so a joint whose inertia
is small against its damping (the robosuite Jaco's last link: 1e-6 kg·m² behind
0.01 N·m·s/rad) needs a step far below the default 2 ms, or the replay blows up (MuJoCo's
QACC warning).  Per degree of freedom i (docs/validation.md, "Stiff models"):

* m_i = 1 / (M⁻¹)_ii, the inertia joint i sees with the other joints free, from MuJoCo's
  joint-space mass matrix M (``mj_fullM``; MuJoCo puts ``armature`` on M's diagonal, so
  M_ii = link inertia + armature, the inertia with the others locked).  m_i ≤ M_ii; it is
  what a damping mode at joint i feels (robosuite Jaco, joint 3 at qpos0: M_ii 1.05e-3,
  m_i 4.1e-4 kg·m²), so it is used instead of M_ii, which would overrate τ;
* the damping time constant τ_d = m_i / b_i (b_i: ``dof_damping``, plus the actuators'
  velocity gains −Bᵀ diag(bias₂) B on the diagonal, plus any feedback kd);
* the stiffness time constant 1/ω_i = sqrt(m_i / k_i) (k_i: ``jnt_stiffness``, plus the
  actuators' position gains −Bᵀ diag(bias₁) B, plus any feedback kp);
* τ_i = min(τ_d, 1/ω_i); the model's time constant is the smallest τ_i over its joints and
  over the poses given (M changes with the pose).

RK4 is stable for λh on the negative real axis down to −2.785 (|R(z)| ≤ 1 for
R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 on [−2.785, 0]; on the imaginary axis to ±2.828), so a
mode of time constant τ needs h ≤ 2.785 τ.  The joints are coupled, though: random trees
with three hinges on one body had modes 1.6× faster than the fastest τ_i (MuJoCo's RK4
diverged at 0.5·2.785·τ_i, ``tests/test_stiff.py``).  So the step comes from the modes
themselves: the eigenvalues λ of the linearised passive dynamics
[[0, I], [−M⁻¹K, −M⁻¹D]] at each pose (K, D the full stiffness and damping matrices: joint
terms, the actuators' bias gains, the feedback's), and for each the largest h with
|R(hλ)| ≤ 1 along its ray (:func:`rk4_limit`; 2.785/|λ| for a real λ).  The step used is
the smallest of those times :data:`SAFETY` = 0.5 (the poses between samples, and the
velocity terms left out of the linearisation).  The per-joint τ_i names the joint to blame.
Tendon damping and stiffness are not counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from lienewton.models.errors import ProblemError

RK4_REAL_BOUND = 2.7852935634052933  # |R(z)| = 1 at z = −2.785…, RK4's real-axis limit
SAFETY = 0.5  # the step used is SAFETY × RK4_REAL_BOUND × τ (module docstring)
MAX_STEP = 2e-3  # s, the default replay step: the chosen step never exceeds it

_UNITS = {  # (inertia, damping, stiffness) units of a hinge and of a slide
    int(mujoco.mjtJoint.mjJNT_SLIDE): ("kg", "N·s/m", "N/m"),
}
_HINGE_UNITS = ("kg·m²", "N·m·s/rad", "N·m/rad")


@dataclass(frozen=True)
class JointTimeConstant:
    """The time constant of one degree of freedom at its smallest over the poses.

    Attributes:
        joint: the joint's name (``joint #j`` if unnamed).
        inertia: m_i = 1/(M⁻¹)_ii at that pose (kg·m² or kg), armature included.
        damping: b_i (N·m·s/rad or N·s/m), joint damping plus actuator and feedback gains.
        stiffness: k_i (N·m/rad or N/m), joint stiffness plus actuator and feedback gains.
        units: (inertia, damping, stiffness) unit names.
    """

    joint: str
    inertia: float
    damping: float
    stiffness: float
    units: tuple[str, str, str] = _HINGE_UNITS

    @property
    def tau_damping(self) -> float:
        """τ_d = m_i / b_i, s (inf without damping)."""
        return self.inertia / self.damping if self.damping > 0 else math.inf

    @property
    def tau_stiffness(self) -> float:
        """1/ω = sqrt(m_i / k_i), s (inf without stiffness)."""
        return math.sqrt(self.inertia / self.stiffness) if self.stiffness > 0 else math.inf

    @property
    def tau(self) -> float:
        """min(τ_d, 1/ω), s."""
        return min(self.tau_damping, self.tau_stiffness)

    def text(self) -> str:
        """``joint 'j7' 9.9e-05 s (inertia 1e-06 kg·m² against damping 0.01 N·m·s/rad)``."""
        mu, bu, ku = self.units
        if self.tau_damping <= self.tau_stiffness:
            against = f"damping {self.damping:.3g} {bu}"
        else:
            against = f"stiffness {self.stiffness:.3g} {ku}"
        return f"joint {self.joint!r} {self.tau:.2g} s (inertia {self.inertia:.3g} {mu} " \
               f"against {against})"  # fmt: skip


@dataclass(frozen=True)
class Stiffness:
    """Every joint's time constant and the RK4 step they allow.

    Attributes:
        joints: one :class:`JointTimeConstant` per degree of freedom.
        mode_limit: the largest RK4 step for the linearised passive modes, s (the smallest
            over the poses of min over λ of :func:`rk4_limit`; inf without any).
        fastest_mode: 1/|λ| of the mode that sets ``mode_limit``, s (inf without any).
    """

    joints: tuple[JointTimeConstant, ...]
    mode_limit: float = math.inf
    fastest_mode: float = math.inf

    @property
    def smallest(self) -> JointTimeConstant | None:
        """The joint with the smallest finite τ, or None (no damping, no stiffness)."""
        finite = [j for j in self.joints if math.isfinite(j.tau)]
        return min(finite, key=lambda j: j.tau) if finite else None

    @property
    def tau(self) -> float:
        """The smallest τ_i, s (inf if none)."""
        j = self.smallest
        return math.inf if j is None else j.tau

    @property
    def rk4_bound(self) -> float:
        """RK4's stability limit for the passive modes, s (inf if there are none)."""
        return self.mode_limit

    @property
    def rk4_step(self) -> float:
        """The largest step used: SAFETY × the modes' RK4 limit, s."""
        return SAFETY * self.rk4_bound

    def line(self) -> str:
        """One line for ``info`` and ``validate``."""
        j = self.smallest
        if j is None:
            return "smallest joint time constant: none (no joint damping or stiffness)"
        return (
            f"smallest joint time constant: {j.text()}; fastest mode 1/|λ| = "
            f"{self.fastest_mode:.2g} s, for which RK4 needs dt ≤ {self.rk4_step:.3g} s "
            f"(its stability limit × safety {SAFETY:g})"
        )

    def to_json(self) -> dict:
        j = self.smallest
        return {
            "joint": None if j is None else j.joint,
            "seconds": None if j is None else j.tau,
            "inertia": None if j is None else j.inertia,
            "damping": None if j is None else j.damping,
            "stiffness": None if j is None else j.stiffness,
            "fastest_mode": None if j is None else self.fastest_mode,
            "rk4_step": None if j is None else self.rk4_step,
            "safety": SAFETY,
        }


def actuator_gains(m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """(K, D), each (nv, nv): the joint-space stiffness and damping of the actuators' affine
    bias, −Bᵀ diag(bias₁) B and −Bᵀ diag(bias₂) B (B = ``actuator_moment`` at d's pose;
    position servos: bias₁ = −kp, velocity servos and kv: bias₂ = −kv)."""
    if not m.nu:
        return np.zeros((m.nv, m.nv)), np.zeros((m.nv, m.nv))
    B = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(B, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                            d.moment_colind)  # fmt: skip
    affine = m.actuator_biastype == int(mujoco.mjtBias.mjBIAS_AFFINE)
    b1 = np.where(affine, m.actuator_biasprm[:, 1], 0.0)
    b2 = np.where(affine, m.actuator_biasprm[:, 2], 0.0)
    return -(B.T * b1) @ B, -(B.T * b2) @ B


def _R(z):
    """RK4's amplification factor for y' = λy, z = hλ."""
    return 1 + z + z * z / 2 + z**3 / 6 + z**4 / 24


_RADII = np.linspace(1e-3, 3.5, 3500)  # |z| grid of the reference's first exit
# the fast path's coarser grid: the first exit from |R| ≤ 1 along every ray is the same as on
# the reference's (tests/test_stiff.py checks 20 001 directions); bisection does the rest
_COARSE_RADII = np.linspace(1e-3, 3.5, 351)
_CHUNK = 4096  # eigenvalues per grid evaluation (351 × 4096 complex: 23 MB)


def _first_exit(unit: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """|z| at which |R(s z)| first exceeds 1 along each unit direction (m,), found on the
    grid ``radii`` and refined by 50 bisections."""
    z = radii[:, None] * unit[None, :]
    outside = np.abs(_R(z)) > 1 + 1e-12
    first = np.where(outside.any(axis=0), outside.argmax(axis=0), len(radii) - 1)
    lo, hi = radii[np.maximum(first - 1, 0)], radii[first]
    for _ in range(50):  # bisection to the boundary between the grid points
        mid = (lo + hi) / 2
        out_mid = np.abs(_R(mid * unit)) > 1 + 1e-12
        hi, lo = np.where(out_mid, mid, hi), np.where(out_mid, lo, mid)
    return lo


def rk4_limit(lam: np.ndarray, *, reference: bool = False) -> np.ndarray:
    """The largest h ≥ 0 with |R(s·hλ)| ≤ 1 for all s in (0, 1], per eigenvalue, s.

    inf for λ = 0 or a mode growing on its own (Re λ > 0: a physical instability, not
    RK4's); 2.785/|λ| for real negative λ, 2.828/|λ| on the imaginary axis.  Any shape of
    λ, evaluated in chunks; ``reference``: on a 10 times finer grid (the path the fast one is
    tested against).
    """
    lam = np.asarray(lam, dtype=complex)
    out = np.full(lam.shape, np.inf)
    size = np.abs(lam)
    ok = (size > 0) & (lam.real <= 1e-12 * size)
    if not ok.any():
        return out
    unit = lam[ok] / size[ok]
    radii = _RADII if reference else _COARSE_RADII
    chunk = _CHUNK * len(_COARSE_RADII) // len(radii)  # the same memory per evaluation
    radius = np.concatenate([_first_exit(unit[i : i + chunk], radii)
                             for i in range(0, len(unit), chunk)])  # fmt: skip
    out[ok] = radius / size[ok]
    return out


def time_constants(
    m: mujoco.MjModel,
    qpos: np.ndarray | None = None,
    *,
    actuators: bool = True,
    kp: np.ndarray | None = None,
    kd: np.ndarray | None = None,
) -> Stiffness:
    """The :class:`Stiffness` of a compiled model at the poses ``qpos``.

    Args:
        m: MuJoCo's compiled model.
        qpos: (T, nq) poses; None: qpos0.
        actuators: count the actuators' bias gains (servos) as stiffness and damping.
        kp, kd: (nv,) or (T, nv) extra feedback gains per degree of freedom (the tracking
            replay's), for every pose or per pose.
    """
    d = mujoco.MjData(m)
    poses = np.atleast_2d(m.qpos0 if qpos is None else np.asarray(qpos, dtype=float))
    T = len(poses)
    damping = np.tile(m.dof_damping.astype(float), (T, 1))
    stiffness = np.tile(m.jnt_stiffness[m.dof_jntid].astype(float), (T, 1))
    for extra, base in ((kp, stiffness), (kd, damping)):
        if extra is not None:
            base += np.broadcast_to(np.asarray(extra, dtype=float), base.shape)
    best_inertia = np.full(m.nv, np.inf)
    best_b, best_k = damping[0].copy(), stiffness[0].copy()
    best_tau = np.full(m.nv, np.inf)
    M = np.zeros((m.nv, m.nv))
    n = m.nv
    modes = []  # the passive modes' eigenvalues of every pose: one rk4_limit call for all
    for s, q in enumerate(poses):
        if not np.all(np.isfinite(q)):  # a plan that is not finite has no time constants
            continue
        d.qpos[:] = q
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fullM(m, d, M)
        try:
            inertia = 1.0 / np.diag(np.linalg.inv(M))
        except np.linalg.LinAlgError:  # a massless joint: no finite inertia to report
            inertia = 1.0 / np.diag(np.linalg.pinv(M))
        b, k = damping[s], stiffness[s]
        Kf, Df = np.diag(k), np.diag(b)
        if actuators and m.nu:
            K, D = actuator_gains(m, d)
            b, k = b + np.diag(D), k + np.diag(K)
            Kf, Df = Kf + K, Df + D
        if np.any(Kf) or np.any(Df):  # the passive modes: eigenvalues of the first-order map
            Minv = np.linalg.pinv(M)
            A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ Kf, -Minv @ Df]])
            modes.append(np.linalg.eigvals(A))
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.minimum(np.where(b > 0, inertia / b, np.inf),
                             np.where(k > 0, np.sqrt(inertia / np.where(k > 0, k, 1)), np.inf))
        better = tau < best_tau
        best_tau[better], best_inertia[better] = tau[better], inertia[better]
        best_b[better], best_k[better] = b[better], k[better]
        unset = ~np.isfinite(best_inertia)
        best_inertia[unset] = inertia[unset]
    limit, fastest = math.inf, math.inf
    if modes:  # the first pose's smallest limit wins a tie, as pose by pose
        lam = np.concatenate(modes)
        h = rk4_limit(lam)
        i = int(np.argmin(h))
        if h[i] < limit:
            limit, fastest = float(h[i]), float(1 / abs(lam[i]))
    joints = []
    for i in range(m.nv):
        j = int(m.dof_jntid[i])
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint #{j}"
        units = _UNITS.get(int(m.jnt_type[j]), _HINGE_UNITS)
        joints.append(JointTimeConstant(name, float(best_inertia[i]), float(best_b[i]),
                                        float(best_k[i]), units))  # fmt: skip
    return Stiffness(tuple(joints), limit, fastest)


def step_times(t_f: float, timestep: float) -> np.ndarray:
    """(K+1,) the times k·dt, k = 0 … K = round(t_f/dt), of a replay on steps dt that
    divide t_f, capped at t_f: k·dt can round past t_f (175 × 0.002 = 0.35000000000000003 >
    0.35 s), where the clamped spline's basis is 0 and q(t) would read 0.  The one grid of
    every replay, of the tracking gains and of the time constants along its steps.

    Args:
        t_f: the motion's duration, s.
        timestep: the step dt, s (dividing t_f up to rounding: callers check it).
    """
    steps = int(round(t_f / timestep))
    return np.minimum(np.arange(steps + 1) * timestep, t_f)


def stable_timestep(t_f: float, bound: float, max_step: float = MAX_STEP) -> float:
    """The largest step t_f/N (N a whole number) that is ≤ ``max_step`` and ≤ ``bound``.

    Args:
        t_f: the motion's duration, s.
        bound: the step the model allows (:attr:`Stiffness.rk4_step`), s; inf for none.
        max_step: the default step, s.
    """
    if not (t_f > 0 and math.isfinite(t_f)):
        raise ProblemError(f"t_f: got {t_f!r}, expected a positive time in s")
    if not bound > 0:
        raise ProblemError(f"step bound: got {bound!r}, expected a positive time in s")
    h = min(max_step, bound)
    n = math.ceil(t_f / h * (1 - 1e-12))  # t_f/h whole up to rounding keeps h itself
    return t_f / n
