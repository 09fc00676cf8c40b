"""The verify command is a placeholder: they say so and fail, and --help works."""

from __future__ import annotations

import pytest

import verify.cli


@pytest.mark.parametrize("mod, name", [(verify.cli, "verify")])
def test_placeholder_says_not_implemented_and_returns_1(mod, name, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert mod.main([]) == 1
    assert mod.main(["run", "--out", "x"]) == 1
    cap = capsys.readouterr()
    assert cap.err.splitlines() == [f"{name}: not implemented yet (tracked in the {name} issue)"] * 2
    assert cap.out == ""
    assert list(tmp_path.iterdir()) == []  # no fake output


@pytest.mark.parametrize("mod, name", [(verify.cli, "verify")])
def test_placeholder_help_exits_0(mod, name, capsys):
    assert mod.main(["--help"]) == 0
    assert f"usage: {name}" in capsys.readouterr().out
