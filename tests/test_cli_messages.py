"""The command line's own handling of MuJoCo's warnings (harness/cli/mujoco_messages.py):
one line on stderr, once, and no MUJOCO_LOG.TXT written into the current folder."""

from __future__ import annotations

from pathlib import Path

import mujoco

from lienewton.harness.cli import mujoco_messages
from lienewton.harness.cli.app import main
from lienewton.harness.cli.mujoco_messages import PREFIX

ROOT = Path(__file__).resolve().parents[1]


def test_a_mujoco_warning_is_one_line_on_stderr_and_writes_no_log_file(tmp_path, capsys,
                                                                        monkeypatch):  # fmt: skip
    xml = (ROOT / "models" / "two_link.xml").read_text()
    nan = xml.replace('timestep="0.002"', 'timestep="nan"')
    assert nan != xml  # MuJoCo warns of a NaN in the XML (and compiles it)
    (tmp_path / "nan.xml").write_text(nan)
    toml = (ROOT / "models" / "two_link.toml").read_text()
    (tmp_path / "nan.toml").write_text(toml.replace('mjcf = "two_link.xml"', 'mjcf = "nan.xml"'))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(mujoco_messages, "_seen", set())  # once per process, not per test
    monkeypatch.setattr(mujoco_messages, "_pending", [])
    before = mujoco.get_mju_user_warning()
    assert main(["solve", "nan.toml"]) == 0
    # the command's handler was the command's: the process's own is back, nothing kept
    assert mujoco.get_mju_user_warning() is before
    assert not mujoco_messages._seen and not mujoco_messages._pending
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith(PREFIX)]
    assert lines == [PREFIX + "XML contains a 'NaN'. Please check it carefully."], err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan.toml", "nan.xml"]
    # a command that ends in an error prints that one line alone (the loader names the NaN)
    damped = nan.replace('axis="0 -1 0"/>', 'axis="0 -1 0" damping="nan"/>', 1)
    (tmp_path / "nan.xml").write_text(damped)
    assert main(["solve", "nan.toml"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("lienewton: error: "), err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
