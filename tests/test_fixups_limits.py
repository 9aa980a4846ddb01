"""``solve``'s limit lines judge an excess as ``validate`` does (issue 19's fix-up).

A hard limit is met at the cost's nodes to ``ctol`` and may be exceeded between them by a
small amount; the verdict's ``constraint_violation`` and ``clamped`` criteria pass an excess
up to 1 % of the range (``constraint_checks.RELATIVE_TOLERANCE``).  ``solve`` states each
excess relative to its range and warns only beyond that tolerance.  The figures it prints
are held against MuJoCo's ``mj_inverse`` on the plan's q(t) from scipy's ``BSpline`` of the
``solve --json`` record's control points, and its warnings against the verdict's criteria.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.interpolate import BSpline

from lienewton.dynamics.build import build
from lienewton.harness.cli.app import main
from lienewton.harness.validation import constraint_checks as cc
from lienewton.harness.validation import validate as V
from lienewton.models.problem import load_problem

MODELS = Path(__file__).resolve().parents[1] / "models"
TWO_LINK_XML = (MODELS / "two_link.xml").read_text()
LIMIT = 9.7  # N·m, as tests/test_limits_two_link.py
TOML = (f'mjcf = "{MODELS / "two_link.xml"}"\nt_f = 1.0\n'
        "[start]\nshoulder = -90.0\nelbow = 0.0\n[end]\nshoulder = 0.0\nelbow = 90.0\n"
        "[spline]\ncontrol_points = {m}\n[quadrature]\npoints_per_span = 10\n")  # fmt: skip


def _motors(ranges: dict[str, str]) -> str:
    xml = TWO_LINK_XML
    for joint, attrs in ranges.items():
        xml = xml.replace(f'<motor name="{joint}" joint="{joint}" gear="1"/>',
                          f'<motor name="{joint}" joint="{joint}" gear="1" {attrs}/>')  # fmt: skip
    assert xml != TWO_LINK_XML
    return xml


def _write(tmp_path: Path, name: str, m: int, extra: str = "", xml: str | None = None) -> Path:
    toml = TOML.format(m=m) + extra
    if xml is not None:
        (tmp_path / f"{name}.xml").write_text(xml)
        toml = toml.replace(f'"{MODELS / "two_link.xml"}"', f'"{name}.xml"')
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\n' + toml)
    return path


FORCE_LIMITS = f"[limits.force]\nshoulder = {LIMIT}\nelbow = {LIMIT}\n"


def _solve(path: Path, capsys) -> tuple[list[str], dict]:
    """solve's text lines and its --json record of the same problem."""
    assert main(["solve", str(path)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert main(["solve", str(path), "--json"]) == 0
    return text, json.loads(capsys.readouterr().out)


def _mujoco_torques(record: dict, t: np.ndarray) -> np.ndarray:
    """(T, 2) mj_inverse's joint torques on q(t) from scipy's BSpline of the record."""
    m = mujoco.MjModel.from_xml_path(record["mjcf"])
    d = mujoco.MjData(m)
    spl = BSpline(np.array(record["knots"]), np.array(record["control_points"]).T,
                  record["degree"])  # fmt: skip
    q, qd, qdd = spl(t), spl.derivative(1)(t), spl.derivative(2)(t)
    out = np.empty_like(q)
    for s in range(t.size):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(m, d)
        out[s] = d.qfrc_inverse
    return out


def _grid(record: dict) -> np.ndarray:
    """validate's check grid: 10 × (the cost's nodes) + 1 even times over [0, t_f]."""
    spans = len(set(record["knots"])) - 1
    nodes = spans * record["quadrature"]["points_per_span"]
    return np.linspace(0.0, record["t_f"], cc.GRID_FACTOR * nodes + 1)


def _nodes(record: dict) -> np.ndarray:
    """The cost's Gauss–Legendre nodes, by numpy's leggauss on each knot span."""
    xg, _ = np.polynomial.legendre.leggauss(record["quadrature"]["points_per_span"])
    edges = np.unique(record["knots"])
    a, b = edges[:-1, None], edges[1:, None]
    return ((a + b) / 2 + (b - a) / 2 * xg).ravel()


def _between(lines: list[str]) -> str:
    (line,) = [ln for ln in lines if "between nodes:" in ln]
    return line


def _percent(line: str) -> float:
    return float(re.search(r": ([0-9.e+-]+) % of its range", line).group(1)) / 100


def test_a_hard_limits_excess_between_the_nodes_is_within_the_tolerance(tmp_path, capsys):
    """The two-link with |u| ≤ 9.7 N·m ([limits.force]) at 9 control points: 0.36 % of the
    range between the nodes, no warning, and the verdict's constraint_violation passes."""
    path = _write(tmp_path, "limited", 9, FORCE_LIMITS)
    lines, record = _solve(path, capsys)
    assert not [ln for ln in lines if ln.startswith("warning:")], lines
    line = _between(lines)
    assert line.startswith("between nodes: largest excess over the limits ")
    assert line.endswith("% of its range, within the 1 % tolerance")
    # MuJoCo's torques on the check grid: the excess over 9.7 N·m and its share of 19.4
    tau = _mujoco_torques(record, _grid(record))
    excess = np.abs(tau).max() - LIMIT
    amount = float(re.search(r"over the limits ([0-9.e+-]+) ", line).group(1))
    assert amount == pytest.approx(excess, rel=5e-3)  # printed to 3 digits
    assert _percent(line) == pytest.approx(excess / (2 * LIMIT), rel=2e-2)  # to 2 digits
    assert 0 < excess / (2 * LIMIT) <= cc.RELATIVE_TOLERANCE
    built = build(load_problem(path))
    x = built.objective.parameters(np.array(record["control_points"]).T)
    v = V.validate(built, x, tracking=False)
    crit = {c.name: c for c in v.criteria}
    assert crit["constraint_violation"].passed
    assert crit["constraint_violation"].value == pytest.approx(excess / (2 * LIMIT), rel=1e-6)


def test_a_hard_mjcf_forcerange_met_at_the_nodes_is_no_warning(tmp_path, capsys):
    """The same limit as MuJoCo forceranges: the plan meets it at the nodes to ctol, which
    solve states relative to the range (not an ``outside range`` warning)."""
    xml = _motors({j: f'forcerange="-{LIMIT} {LIMIT}" forcelimited="true"'
                   for j in ("shoulder", "elbow")})  # fmt: skip
    lines, record = _solve(_write(tmp_path, "ranged", 9, xml=xml), capsys)
    assert not [ln for ln in lines if ln.startswith("warning:")], lines
    at_nodes = [ln for ln in lines if ln.startswith("limits: plan: actuator ")]
    tau = _mujoco_torques(record, _nodes(record))
    excess = np.abs(tau).max() - LIMIT
    assert excess <= 1e-6  # ctol: the limit holds at the nodes
    assert at_nodes, lines
    for line in at_nodes:
        assert line.endswith("% of its range, within the 1 % tolerance")
        assert " at its range [" in line and "outside" not in line, line
        assert _percent(line) <= 1e-6 / (2 * LIMIT) * 1.01
    assert _between(lines).endswith("within the 1 % tolerance")


def test_a_real_excess_between_the_nodes_is_a_warning_naming_row_time_and_amount(
    tmp_path, capsys
):
    """At 7 control points the same limits are exceeded by 1.5 % of the range at t = 1 s
    (the elbow): solve warns with the row, the time and the amount, and the verdict's
    constraint_violation fails on the same figure."""
    path = _write(tmp_path, "coarse", 7, FORCE_LIMITS)
    lines, record = _solve(path, capsys)
    line = _between(lines)
    assert line.startswith("warning: between nodes: largest excess over the limits ")
    assert "beyond the 1 % tolerance (validate's constraint_violation criterion fails)" in line
    t = _grid(record)
    tau = _mujoco_torques(record, t)
    s, j = np.unravel_index(np.argmax(np.abs(tau)), tau.shape)
    joint = record["joint_names"][j]
    assert f"(actuator '{joint}' force in [-9.7, 9.7] ([limits.force]) at t = {t[s]:.4g} s)" \
        in line
    excess = np.abs(tau[s, j]) - LIMIT
    assert excess / (2 * LIMIT) > cc.RELATIVE_TOLERANCE
    assert _percent(line) == pytest.approx(excess / (2 * LIMIT), rel=2e-2)
    built = build(load_problem(path))
    x = built.objective.parameters(np.array(record["control_points"]).T)
    crit = {c.name: c for c in V.validate(built, x, tracking=False).criteria}
    assert not crit["constraint_violation"].passed


def test_a_plan_that_leaves_its_ranges_is_warned_per_actuator(tmp_path, capsys):
    """test_validate_verdict's clamp fixture (ranges in the MJCF, [limits] actuators = off):
    each actuator's excess at the nodes by MuJoCo's torques, relative to its range, and
    validate's clamped criterion fails."""
    xml = _motors({"shoulder": 'ctrlrange="-5 5" ctrllimited="true"',
                   "elbow": 'forcerange="-3 3" forcelimited="true"'})  # fmt: skip
    path = _write(tmp_path, "clamp", 9, '[limits]\nactuators = "off"\n', xml=xml)
    lines, record = _solve(path, capsys)
    warned = {re.search(r"actuator '(\w+)'", ln).group(1): ln for ln in lines
              if ln.startswith("warning: outside range: plan: actuator ")}  # fmt: skip
    assert set(warned) == {"shoulder", "elbow"}
    t = _nodes(record)
    tau = _mujoco_torques(record, t)
    for j, (name, half) in enumerate((("shoulder", 5.0), ("elbow", 3.0))):
        line = warned[name]
        excess = np.abs(tau[:, j]).max() - half
        first = t[np.flatnonzero(np.abs(tau[:, j]) > half)[0]]
        assert f"from t = {first:.4g} s, worst excess {excess:.3g}" in line
        assert _percent(line) == pytest.approx(excess / (2 * half), rel=2e-2)
        assert "beyond the 1 % tolerance (validate's clamped criterion fails)" in line
    built = build(load_problem(path))
    x = built.objective.parameters(np.array(record["control_points"]).T)
    crit = {c.name: c for c in V.validate(built, x, tracking=False).criteria}
    assert not crit["clamped"].passed


# -- validate lists each clamp once -----------------------------------------------------------


def test_validate_lists_each_clamp_once_with_every_run_that_clamps(tmp_path, capsys):
    """The clamp fixture's plan clamps in the replays at dt and dt/2 (both named "replay"
    before, so each clamp was listed twice, word for word), the windowed and tracking
    replays and the plan: one ``clamped:`` line per actuator and kind, every run's clamp in
    it with its own figures, no clause twice."""
    xml = _motors({"shoulder": 'ctrlrange="-5 5" ctrllimited="true"',
                   "elbow": 'forcerange="-3 3" forcelimited="true"'})  # fmt: skip
    path = _write(tmp_path, "clamp", 9, '[limits]\nactuators = "off"\n', xml=xml)
    assert main(["validate", str(path)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(set(lines)), "a line printed twice"
    clamped = [ln for ln in lines if ln.startswith("clamped: ")]
    facts = [ln.split(":")[1] for ln in clamped]
    assert sorted(facts) == [" actuator 'elbow' force outside [-3, 3]",
                             " actuator 'shoulder' ctrl outside [-5, 5]"]  # fmt: skip
    built = build(load_problem(path))
    obj = built.objective
    assert main(["solve", str(path), "--json"]) == 0  # validate PROBLEM solves as solve does
    record = json.loads(capsys.readouterr().out)
    v = V.validate(built, obj.parameters(np.array(record["control_points"]).T))
    assert v.clamp_lines() == clamped  # the same plan, the same lines
    runs = {"replay dt = 2 ms": v.replay, "replay dt = 1 ms": v.replay_half,
            "windowed replay": v.windowed, "tracking replay": v.tracking}  # fmt: skip
    assert v.replay_half.timestep == v.replay.timestep / 2
    for line in clamped:
        actuator = re.search(r"actuator '(\w+)'", line).group(1)
        clauses = line.split(": ", 2)[2].split("; ")
        assert len(clauses) == len(set(clauses))
        named = {}
        for clause in clauses:
            names, figures = clause.split(" from t = ")
            for name in names.split(", "):
                assert name not in named, f"{name} listed twice for {actuator}"
                named[name] = figures
        expected = {n: r for n, r in runs.items()
                    if any(c.actuator == actuator for c in r.clamps)}  # fmt: skip
        assert set(named) == set(expected) | {"plan"}
        for name, run in [*expected.items(), ("plan", None)]:
            (c,) = [c for c in (v.plan_clamps if run is None else run.clamps)
                    if c.actuator == actuator]  # fmt: skip
            assert named[name].startswith(f"{c.first_time:.4g} s, worst excess "
                                          f"{c.worst_excess:.3g} (")  # fmt: skip


def test_a_limit_met_within_the_tolerance_is_said_to_be_at_its_range():
    """The clamp line's two wordings: "at its range" within the tolerance, "outside"
    beyond it, with the same actuator, kind, range, time and excess."""
    from lienewton.harness.validation.rollout import Clamp

    c = Clamp("shoulder", "force", 0.4598, 4.1e-8, (-9.7, 9.7), "plan")
    assert c.line(within=True) == ("plan: actuator 'shoulder' force at its range [-9.7, 9.7] "
                                   "from t = 0.4598 s, beyond it by at most 4.1e-08")  # fmt: skip
    assert c.line() == ("plan: actuator 'shoulder' force outside [-9.7, 9.7] from "
                        "t = 0.4598 s, worst excess 4.1e-08")  # fmt: skip
