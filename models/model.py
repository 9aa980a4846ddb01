"""A frozen multibody description: the tree of joint frames of section III-B.

Conventions (used throughout the project):

* One *joint frame* per degree of freedom, indexed ``k = 0 .. n-1`` in an
  order where every parent precedes its children (``parent[k] < k``, ``-1``
  is the fixed world frame).  A MuJoCo body that carries several joints
  becomes a chain of joint frames; only the last one carries the body's
  inertia.  Bodies without joints are welded into the frame they hang from.
* ``home[k]`` is M_k, the pose of frame k in its parent frame at ``q_k = 0``,
  so that f_{λ(k),k}(q) = M_k exp([S_k] q_k) (eq. 21).  MuJoCo's joint
  ``ref`` is folded into M_k, so ``q`` is MuJoCo's ``qpos`` itself.
* ``screw[k]`` is S_k in frame k, ordered (ω, v); a hinge about unit axis a
  through point r is (a, r × a), a slide along a is (0, a).
* ``inertia[k]`` is the 6×6 spatial inertia J_k of eq. 20 in frame k.
* Twists are (ω, v), wrenches (m, f); SI units; hinge angles in radians.

The model holds data only; algorithms are plain functions in ``lienewton.dynamics``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from lienewton.models.errors import ModelError

JOINT_TYPES = ("hinge", "slide")
EQUALITY_TYPES = ("connect", "weld")


@dataclass(frozen=True)
class Body:
    """A MuJoCo body, located on the joint-frame tree.

    Attributes:
        name: MJCF body name ("" if unnamed).
        frame: joint frame the body moves with, -1 for the world.
        offset: (4, 4) pose of the body frame in that joint frame.
    """

    name: str
    frame: int
    offset: np.ndarray


@dataclass(frozen=True)
class Site:
    """A MuJoCo site (a named frame fixed on a body), located on the joint-frame tree.

    Attributes:
        name: MJCF site name ("" if unnamed).
        body: index into ``Model.bodies`` of the body it is attached to.
        frame: joint frame it moves with (that body's ``frame``), -1 for the world.
        offset: (4, 4) pose of the site frame in that joint frame: the body's ``offset``
            times the site's pose in the body (MuJoCo's ``site_pos``, ``site_quat``).
    """

    name: str
    body: int
    frame: int
    offset: np.ndarray

    def __post_init__(self) -> None:
        offset = _frozen(self.offset)
        if offset.shape != (4, 4) or not np.all(np.isfinite(offset)):
            raise ModelError(
                f"site {self.name!r}: offset has shape {offset.shape}, expected a finite (4, 4)"
            )
        object.__setattr__(self, "offset", offset)


@dataclass(frozen=True)
class Equality:
    """An equality constraint read from MJCF, kept for loop closures.

    Attributes:
        name: MJCF name ("" if unnamed).
        type: "connect" or "weld".
        body1, body2: indices into ``Model.bodies``.
        anchor1: (3,) point on body1, in body1's frame (connect).
        anchor2: (3,) the anchor on body2, in body2's frame.
        relpose: (4, 4) for weld, MuJoCo's ``relpose``: its rotation is body2's
            orientation in body1 when satisfied, its translation the anchor's target
            position in body1's frame (identity for connect).
        active: MuJoCo's ``eq_active0``.
        solref: (2,) MuJoCo's solver reference, used only by the replay.
    """

    name: str
    type: str
    body1: int
    body2: int
    anchor1: np.ndarray
    anchor2: np.ndarray
    relpose: np.ndarray
    active: bool
    solref: np.ndarray


@dataclass(frozen=True)
class Actuator:
    """A MuJoCo actuator with a constant moment arm (joint or fixed-tendon transmission).

    The optimised quantity is the actuator *force* f (MuJoCo's ``actuator_force``); the
    joints receive τ = f · moment.  MuJoCo's force law without activation dynamics is
    f = gain · ctrl + bias[0] + bias[1] · L + bias[2] · L̇, with L = moment · q the
    actuator length (``actuator_length``), so ctrl = (f − bias(q, q̇)) / gain.

    Attributes:
        name: MJCF name ("" if unnamed).
        joint: index of the driven joint frame (joint transmission), -1 for a tendon.
        gear: MuJoCo's ``gear[0]``.
        ctrlrange: (2,) control range, or (-inf, inf) if unlimited.
        moment: (n,) constant moment arm ∂L/∂q: gear · e_joint, or gear · the fixed
            tendon's coefficients.
        gain: ``gainprm[0]`` (fixed gain).
        bias: (3,) ``biasprm[:3]`` (affine bias; zeros for biastype none).
        forcerange: (2,) force range, or (-inf, inf) if unlimited.
        kind: "motor" (gain, no bias), "position" (bias (0, −kp, 0) with gain kp),
            "velocity" (bias (0, 0, −kv) with gain kv) or "general" (any other affine law).
        tendon: the fixed tendon's name for a tendon transmission, else "".
    """

    name: str
    joint: int
    gear: float
    ctrlrange: np.ndarray
    moment: np.ndarray | None = None
    gain: float = 1.0
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    forcerange: np.ndarray = field(default_factory=lambda: np.array([-np.inf, np.inf]))
    kind: str = "motor"
    tendon: str = ""

    @property
    def has_bias(self) -> bool:
        """True when the force depends on the state (a servo: position, velocity, general)."""
        return bool(np.any(np.asarray(self.bias) != 0))


@dataclass(frozen=True)
class Tendon:
    """A fixed tendon: length L = coef · q (MuJoCo's ``<tendon><fixed>``).

    Attributes:
        name: MJCF name ("" if unnamed).
        coef: (n,) coefficient of every joint (0 where the tendon does not pass).
        length0: MuJoCo's ``tendon_length0``, L at qpos0.
    """

    name: str
    coef: np.ndarray
    length0: float


@dataclass(frozen=True)
class Coupling:
    """A scalar holonomic coupling aᵀq − a0 = Σ_i poly[i] (bᵀq − b0)^i (i = 0 … 4).

    MuJoCo's ``<equality><joint>`` (a = e_joint1, a0 = qpos0 of joint1, b = e_joint2,
    b0 = qpos0 of joint2; b = 0 without joint2, which locks joint1 at a0 + poly[0]) and
    ``<equality><tendon>`` on fixed tendons (a, b their coefficients, a0, b0 their
    ``tendon_length0``); also a problem's ``[hold]`` (type "hold", a = e_joint,
    a0 = the held value, b = 0, poly = 0).

    Attributes:
        name: MJCF name, or the held joint's name.
        type: "joint", "tendon" or "hold".
        a, b: (n,) the two linear forms.
        a0, b0: their offsets.
        poly: (5,) polynomial coefficients (MuJoCo's ``polycoef``).
        element1, element2: names of joint1/joint2 or tendon1/tendon2 ("" if absent).
        active: MuJoCo's ``eq_active0``.
        solref: (2,) MuJoCo's solver reference, used only by the replay.
    """

    name: str
    type: str
    a: np.ndarray
    a0: float
    b: np.ndarray
    b0: float
    poly: np.ndarray
    element1: str = ""
    element2: str = ""
    active: bool = True
    solref: np.ndarray = field(default_factory=lambda: np.array([0.02, 1.0]))

    @property
    def linear(self) -> bool:
        """True when poly[2:] vanish, so that the coupling is a linear constraint on q."""
        return bool(np.all(np.asarray(self.poly)[2:] == 0))


def _frozen(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Model:
    """A kinematic tree of hinge and slide joints (see module docstring).

    Attributes (n = number of joints = degrees of freedom of the tree):
        joint_names: (n,) joint names.
        joint_types: (n,) "hinge" or "slide".
        parent: (n,) parent joint frame, -1 for the world.
        screw: (n, 6) S_k in frame k, (ω, v).
        home: (n, 4, 4) M_k, frame k in its parent at q_k = 0.
        inertia: (n, 6, 6) spatial inertia J_k in frame k (eq. 20).
        armature, damping, stiffness, springref: (n,) joint passive terms;
            τ gains armature·q̈ + damping·q̇ + stiffness·(q − springref).
        gravity: (3,) world gravity, m/s².
        qpos0: (n,) reference pose (MuJoCo's ``qpos0``).
        range: (n, 2) joint range; meaningful where ``limited``.
        limited: (n,) whether the joint range is enforced.
        bodies: bodies on the tree (index 0 is the world).
        equalities: equality constraints (loop closures).
        actuators: actuators with constant moment arms (joint or fixed-tendon).
        tendons: fixed tendons.
        couplings: joint and tendon equalities (polynomial couplings of joints).
        ignored: one line per thing of the file that the plan leaves out on purpose
            (inactive equalities, frictionloss with ``ignore``, …), for reports.
        keyframes: (name, (n,) qpos) pairs from the MJCF.
        name: model name.
        source: file the model came from, if any.
        xml: the MJCF text, when the model was loaded from a string.
        sites: MuJoCo's sites, in MuJoCo's order (each on a body of ``bodies``).
        velocity_limit: (n,) the largest |q̇| of each joint, rad/s or m/s (a URDF's
            ``<limit velocity>``; MJCF has none), inf where none is declared.
        urdf_effort: (joint name, ``<limit effort>`` text) of a URDF's joints, which the plan
            does not apply (MuJoCo applies effort to actuators only); empty for MJCF.
        keyframe_states: (name, (n,) qvel, (na,) act, (nu,) ctrl) of each keyframe, in the
            order of ``keyframes``: what a keyframe sets besides the pose (a plan that
            starts or ends at a keyframe starts and ends at rest).
    """

    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    parent: np.ndarray
    screw: np.ndarray
    home: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    springref: np.ndarray
    gravity: np.ndarray
    qpos0: np.ndarray
    range: np.ndarray
    limited: np.ndarray
    bodies: tuple[Body, ...] = ()
    equalities: tuple[Equality, ...] = ()
    actuators: tuple[Actuator, ...] = ()
    tendons: tuple[Tendon, ...] = ()
    couplings: tuple[Coupling, ...] = ()
    ignored: tuple[str, ...] = ()
    keyframes: tuple[tuple[str, np.ndarray], ...] = ()
    name: str = "model"
    source: str | None = None
    xml: str | None = None
    sites: tuple[Site, ...] = ()
    velocity_limit: np.ndarray | None = None
    urdf_effort: tuple[tuple[str, str], ...] = ()
    keyframe_states: tuple[tuple[str, np.ndarray, np.ndarray, np.ndarray], ...] = ()
    _children: tuple[tuple[int, ...], ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        where = f"model {self.name!r}" + (f" ({self.source})" if self.source else "")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("joint_names", tuple(self.joint_names))
        set_("joint_types", tuple(self.joint_types))
        set_("parent", _frozen(self.parent, np.int64))
        for key, shape in (
            ("screw", (n, 6)),
            ("home", (n, 4, 4)),
            ("inertia", (n, 6, 6)),
            ("armature", (n,)),
            ("damping", (n,)),
            ("stiffness", (n,)),
            ("springref", (n,)),
            ("gravity", (3,)),
            ("qpos0", (n,)),
            ("range", (n, 2)),
        ):
            arr = _frozen(getattr(self, key))
            if arr.shape != shape:
                raise ModelError(f"{where}: {key} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)) and key != "range":
                raise ModelError(f"{where}: {key} contains NaN or inf")
            set_(key, arr)
        vmax = np.full(n, np.inf) if self.velocity_limit is None else self.velocity_limit
        set_("velocity_limit", _frozen(vmax))
        if self.velocity_limit.shape != (n,) or np.any(~(self.velocity_limit > 0)):
            raise ModelError(
                f"{where}: velocity_limit has shape {self.velocity_limit.shape}, expected "
                f"({n},) positive values (inf for none)"
            )
        set_("limited", _frozen(self.limited, bool))
        if self.limited.shape != (n,):
            raise ModelError(f"{where}: limited has shape {self.limited.shape}, expected ({n},)")
        if len(self.joint_types) != n:
            raise ModelError(f"{where}: {len(self.joint_types)} joint types for {n} joints")
        if self.parent.shape != (n,):
            raise ModelError(f"{where}: parent has shape {self.parent.shape}, expected ({n},)")
        for k in range(n):
            name = self.joint_names[k]
            if self.joint_types[k] not in JOINT_TYPES:
                raise ModelError(
                    f"{where}: joint {name!r} has type {self.joint_types[k]!r}, "
                    f"expected one of {JOINT_TYPES}"
                )
            if not -1 <= self.parent[k] < k:
                raise ModelError(
                    f"{where}: joint {name!r} has parent {self.parent[k]}, expected an "
                    f"earlier joint index in [-1, {k - 1}]"
                )
            omega = self.screw[k, :3]
            if self.joint_types[k] == "hinge":
                ok = abs(np.linalg.norm(omega) - 1) < 1e-9 and abs(omega @ self.screw[k, 3:]) < 1e-9
            else:
                ok = np.allclose(omega, 0) and abs(np.linalg.norm(self.screw[k, 3:]) - 1) < 1e-9
            if not ok:
                raise ModelError(
                    f"{where}: joint {name!r} screw {self.screw[k]} is not a unit "
                    f"{self.joint_types[k]} screw"
                )
            J = self.inertia[k]
            if not np.allclose(J, J.T, atol=1e-12 * max(1.0, np.abs(J).max())):
                raise ModelError(f"{where}: inertia of joint frame {name!r} is not symmetric")
            if np.linalg.eigvalsh(J).min() < -1e-9 * max(1.0, np.abs(J).max()):
                raise ModelError(
                    f"{where}: inertia of joint frame {name!r} is not positive semidefinite"
                )
        acts = []
        for a in self.actuators:
            if a.moment is None:  # a joint motor built by hand: moment = gear · e_joint
                mom = np.zeros(n)
                mom[a.joint] = a.gear
                a = dataclasses.replace(a, moment=mom)
            acts.append(a)
        set_("actuators", tuple(acts))
        set_("sites", tuple(self.sites))
        nb = len(self.bodies)
        for s in self.sites:
            if not -1 <= s.frame < n or (nb and not 0 <= s.body < nb):
                raise ModelError(
                    f"{where}: site {s.name!r} has frame {s.frame} and body {s.body}, expected "
                    f"a joint frame in [-1, {n - 1}] and a body in [0, {nb - 1}]"
                )
        children = [[] for _ in range(n)]
        for k in range(n):
            if self.parent[k] >= 0:
                children[self.parent[k]].append(k)
        set_("_children", tuple(tuple(c) for c in children))

    @property
    def n(self) -> int:
        """Number of joints (degrees of freedom of the tree)."""
        return len(self.joint_names)

    @property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Children of each joint frame."""
        return self._children

    def joint_index(self, name: str) -> int:
        """Index of the joint called ``name``; ModelError naming the choices if absent."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ModelError(
                f"model {self.name!r}: no joint named {name!r}; joints are {list(self.joint_names)}"
            ) from None

    def body_index(self, name: str) -> int:
        """Index into ``bodies`` of the body called ``name``."""
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        names = [b.name for b in self.bodies]
        raise ModelError(f"model {self.name!r}: no body named {name!r}; bodies are {names}")

    def site_index(self, name: str) -> int:
        """Index into ``sites`` of the site called ``name``."""
        for i, s in enumerate(self.sites):
            if s.name == name:
                return i
        names = [s.name for s in self.sites]
        raise ModelError(f"model {self.name!r}: no site named {name!r}; sites are {names}")

    @property
    def actuator_moments(self) -> np.ndarray:
        """(na, n) moment arms of every actuator: the joints receive τ = Aᵀ f."""
        if not self.actuators:
            return np.zeros((0, self.n))
        return np.stack([np.asarray(a.moment, dtype=float) for a in self.actuators])

    def actuator_index(self, name: str) -> int:
        """Index of the actuator called ``name``; ModelError naming the choices if absent."""
        for i, a in enumerate(self.actuators):
            if a.name == name:
                return i
        names = [a.name for a in self.actuators]
        raise ModelError(f"model {self.name!r}: no actuator named {name!r}; actuators are {names}")

    def subtree_mask(self) -> np.ndarray:
        """(n, n) bool, ``[j, k]`` true when frame k is j or a descendant of j."""
        n = self.n
        mask = np.eye(n, dtype=bool)
        for k in range(n):
            p = self.parent[k]
            while p >= 0:
                mask[p, k] = True
                p = self.parent[p]
        return mask
