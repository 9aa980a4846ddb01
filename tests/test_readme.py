"""The README's Python example runs as written and gives what it says."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks, "the README has no Python example"
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)  # noqa: S102
    result = namespace["result"]
    assert result.success and abs(result.fun - 62.5222879) < 1e-6
    assert namespace["H"].shape == (5, 6, 6)


def test_readme_closed_chain_example_solves_and_validates(tmp_path):
    """The worked four-bar: its MJCF and TOML blocks, written as files, solve and replay."""
    from harness import validate
    from models.problem import build, load_problem
    from solvers import minimize

    text = README.read_text()
    section = text.split("### Worked example: a four-bar linkage", 1)[1].split("\n## ", 1)[0]
    xml = re.findall(r"```xml\n(.*?)```", section, re.S)[0]
    toml = re.findall(r"```toml\n(.*?)```", section, re.S)[0]
    (tmp_path / "fourbar.xml").write_text(xml)
    (tmp_path / "fourbar.toml").write_text(toml)
    obj = build(load_problem(tmp_path / "fourbar.toml"))
    newton = minimize(obj, method="newton")
    bfgs = minimize(obj, method="bfgs")
    assert newton.success and bfgs.success and newton.nit == 3
    assert abs(newton.fun - 1.3041428) < 1e-6 and abs(bfgs.fun - newton.fun) < 1e-5 * newton.fun
    v = validate.validate(obj, newton.x)
    assert v.order >= 1.8 and v.replay.max_error.max() <= 1e-4
    assert v.replay.loop_residual <= 1e-7
