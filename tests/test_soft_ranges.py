"""A closed chain's soft ranges (harness/soft_ranges.py): ``solve`` warns when the plan
leaves one, and says when the start pose, which the loops fix, puts it there."""

from __future__ import annotations

import contextlib
import io
import math
import re
from pathlib import Path

import mujoco
import numpy as np

from lienewton.dynamics.build import build
from lienewton.harness import soft_ranges
from lienewton.harness.cli import app as cli
from lienewton.models.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
_LINE = re.compile(r"^warning: soft range: dependent joint '(\w+)' is ([\d.]+)° outside its "
                   r"soft range \[([-\d.]+)°, ([-\d.]+)°\], at ([-\d.]+)° at t = ([\d.]+) s",
                   re.M)  # fmt: skip


def _toml(tmp_path: Path, bounds: str) -> Path:
    text = (ROOT / "models" / "closed_chain.toml").read_text()
    text = text.replace('mjcf = "closed_chain.xml"',
                        f'mjcf = "{(ROOT / "models" / "closed_chain.xml").as_posix()}"')
    path = tmp_path / "cc.toml"
    path.write_text(text + f"\n[bounds]\n{bounds}\n")
    return path


def _solve(path: Path) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = cli.main(["solve", str(path)])
    return code, out.getvalue()


def _closure_residual(built, joint: str, value_deg: float) -> float:
    """MuJoCo's equality residual with the independent joints at the start pose and the
    dependent ones closed by our loops except ``joint``, set to the reported value: zero
    only if that value is the joint's closed pose."""
    model = built.model
    m = mujoco.MjModel.from_xml_path(str(ROOT / "models" / "closed_chain.xml"))
    d = mujoco.MjData(m)
    y0, w0 = built.objective.stage.start
    q = np.empty(model.n)
    q[built.loop.independent], q[built.loop.dependent] = y0, w0
    q[model.joint_index(joint)] = math.radians(value_deg)
    for j, name in enumerate(model.joint_names):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = q[j]
    mujoco.mj_forward(m, d)
    return float(np.abs(d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max())


def test_solve_warns_of_a_start_pose_outside_a_soft_range(tmp_path):
    """The closed chain's elbow starts at 120° (its loops close there, by MuJoCo's own
    equality residual); a [bounds] range [0°, 100°] on it is a penalty, so the plan starts
    20° outside and ``solve`` says so, naming the start pose."""
    code, out = _solve(_toml(tmp_path, "elbow = [0.0, 100.0]"))
    assert code == 0
    (joint, excess, lo, hi, value, t), = _LINE.findall(out)
    assert (joint, float(lo), float(hi), float(t)) == ("elbow", 0.0, 100.0, 0.0)
    assert math.isclose(float(excess), float(value) - 100.0, abs_tol=0.05)
    assert "the start pose puts it there" in out
    built = build(load_problem(str(_toml(tmp_path, "elbow = [0.0, 100.0]"))))
    assert _closure_residual(built, "elbow", float(value)) < 1e-3  # the printed 4 digits
    assert _closure_residual(built, "elbow", float(value) - 5.0) > 1e-2


def test_a_plan_inside_its_soft_range_and_a_chain_without_one_get_no_warning(tmp_path):
    """The same chain with the elbow's range wide enough: the plan's elbow, sampled
    independently by the objective, stays inside it, and nothing is printed; the bundled
    closed chain has no soft range at all."""
    path = _toml(tmp_path, "elbow = [-180.0, 180.0]")
    code, out = _solve(path)
    assert code == 0 and "soft range" not in out
    built = build(load_problem(str(path)))
    (e,) = soft_ranges.excesses(built, built.objective.x0)
    assert e.joint == "elbow" and e.excess == 0.0 and not e.warns
    code, out = _solve(ROOT / "models" / "closed_chain.toml")
    assert code == 0 and "soft range" not in out
    assert soft_ranges.excesses(build(load_problem("closed_chain")), np.zeros(1)) == ()
