"""Soft ranges left: a closed chain's dependent joint outside the range its penalty keeps.

A closed chain's dependent joints are not spline parameters, so control-point bounds
cannot reach them. Their ranges are either constraints at the nodes (an MJCF range with
``[limits] joints = "hard"``, the default; ``solve``'s "between nodes" line and
``validate``'s ``constraint_violation`` judge those) or a **soft penalty**
μ Σ max(0, |q − mid| − half)² in the cost (``[cost] range_weight``): a ``[bounds]`` entry
naming a dependent joint, always, or an MJCF range with ``joints = "soft"``
(``lienewton.dynamics.build._soft_ranges``). A penalty never guarantees its range, and
where the loops fix the joint (the start and end poses) it cannot move it at all: a start
pose outside the range is accepted, penalised for as long as the plan needs to get back,
and J is larger by that penalty.

:func:`excesses` measures each soft range's largest excess on the plan, sampled as
:mod:`lienewton.harness.swing` samples it (:data:`lienewton.harness.swing.SAMPLES_PER_SPAN`
+ 1 times per knot span, the knots included); :func:`left` keeps those beyond
:data:`RELATIVE_TOLERANCE` of the range's width, the tolerance the verdict gives hard
limits (``constraint_checks.RELATIVE_TOLERANCE``, 1 %), and ``solve`` prints one
``warning: soft range: ...`` line for each (:meth:`Excess.line`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lienewton.harness.validation.constraint_checks import RELATIVE_TOLERANCE
from lienewton.models.errors import LieNewtonError

__all__ = ["RELATIVE_TOLERANCE", "Excess", "excesses", "left"]


@dataclass(frozen=True)
class Excess:
    """One soft range's largest excess on a plan.

    Attributes:
        joint: the dependent joint's name.
        kind: ``"hinge"`` or ``"slide"``.
        lo, hi: the range, rad or m.
        value: q where the excess is largest, rad or m.
        time: that time, s.
        excess: how far ``value`` lies outside [lo, hi], rad or m (0 inside).
        at_start, at_end: whether q(0), q(t_f) lie outside the range beyond the tolerance
            (the loops fix them there, so the penalty cannot).
    """

    joint: str
    kind: str
    lo: float
    hi: float
    value: float
    time: float
    excess: float
    at_start: bool
    at_end: bool

    @property
    def relative(self) -> float:
        """The excess relative to the range's width."""
        return self.excess / (self.hi - self.lo)

    @property
    def warns(self) -> bool:
        """True beyond :data:`RELATIVE_TOLERANCE` of the range's width."""
        return self.relative > RELATIVE_TOLERANCE

    def line(self) -> str:
        """``soft range: dependent joint 'elbow' is 20° outside its soft range [0°, 100°],
        at 120° at t = 0 s (20 % of the range; the start pose puts it there, ...)``."""
        scale, unit = (180.0 / math.pi, "°") if self.kind == "hinge" else (1.0, " m")

        def show(v: float) -> str:
            return f"{v * scale:.4g}{unit}"

        fixed = [w for w, f in (("start", self.at_start), ("end", self.at_end)) if f]
        why = ("" if not fixed else
               f"; the {' and '.join(fixed)} pose{'s put' if len(fixed) == 2 else ' puts'} "
               "it there, which the loops fix and no penalty can move")  # fmt: skip
        return (f"soft range: dependent joint {self.joint!r} is {show(self.excess)} outside "
                f"its soft range [{show(self.lo)}, {show(self.hi)}], at {show(self.value)} "
                f"at t = {self.time:.3g} s ({100 * self.relative:.3g} % of the range, beyond "
                f"the {100 * RELATIVE_TOLERANCE:g} % tolerance{why}); a soft range is a "
                "penalty ([cost] range_weight), not a limit")  # fmt: skip


def excesses(built, x) -> tuple[Excess, ...]:
    """Each soft range's largest excess on the plan ``x``.

    Args:
        built: a :class:`lienewton.dynamics.build.BuiltProblem`.
        x: (N,) free control points of a plan, finite.
    Returns:
        One :class:`Excess` per softly ranged dependent joint, in the stage's order; empty
        for a problem without soft ranges, or where the loops do not close on the
        sampling grid (``solve`` reports that failure elsewhere).
    """
    from lienewton.harness.swing import sample_times

    obj, model = built.objective, built.model
    ranged = getattr(obj.stage, "ranged", None)
    if built.loop is None or ranged is None or ranged.size == 0:
        return ()
    t = sample_times(obj.spline)
    try:
        q = np.asarray(obj.joint_states(np.asarray(x, dtype=float), t)[0])[:, ranged]
    except LieNewtonError:
        return ()
    lo = obj.stage.range_mid - obj.stage.range_half
    hi = obj.stage.range_mid + obj.stage.range_half
    beyond = np.maximum(q - hi, lo - q)  # (T, ranged): > 0 outside
    tol = RELATIVE_TOLERANCE * (hi - lo)
    out = []
    for k, j in enumerate(ranged):
        s = int(np.argmax(beyond[:, k]))
        out.append(Excess(model.joint_names[j], model.joint_types[j], float(lo[k]),
                          float(hi[k]), float(q[s, k]), float(t[s]),
                          max(float(beyond[s, k]), 0.0), bool(beyond[0, k] > tol[k]),
                          bool(beyond[-1, k] > tol[k])))  # fmt: skip
    return tuple(out)


def left(built, x) -> tuple[Excess, ...]:
    """The soft ranges the plan ``x`` leaves beyond the tolerance (:attr:`Excess.warns`),
    the largest relative excess first; empty for a plan that is not finite."""
    if not np.all(np.isfinite(np.asarray(x, dtype=float))):
        return ()
    found = [e for e in excesses(built, x) if e.warns]
    return tuple(sorted(found, key=lambda e: -e.relative))
