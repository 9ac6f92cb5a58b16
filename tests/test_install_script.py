"""tools/install.py, the quick start's installer: uv first, pip where uv fails, never outside a virtual environment."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def installer(monkeypatch: pytest.MonkeyPatch) -> tuple[ModuleType, list[list[str]]]:
    """The script as a module, in a pretend virtual environment, its commands recorded instead of run."""
    spec = importlib.util.spec_from_file_location("shoal_install_script", ROOT / "tools" / "install.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    calls: list[list[str]] = []
    monkeypatch.setattr(sys, "prefix", str(Path(sys.base_prefix) / "pretend-venv"))
    monkeypatch.delenv("SHOAL_INSTALLER", raising=False)
    monkeypatch.setattr(module, "run", lambda cmd: calls.append(cmd) or True)
    return module, calls


def test_installs_with_uv_after_installing_uv_with_pip(installer: tuple[ModuleType, list[list[str]]]) -> None:
    module, calls = installer
    assert module.main(["test,fleet"]) == 0
    pip_uv, uv = calls
    assert pip_uv[1:4] == ["-m", "pip", "install"] and "uv>=0.4" in pip_uv and "--only-binary" in pip_uv
    assert uv[1:5] == ["-m", "uv", "pip", "install"] and uv[-2:] == ["-e", f"{ROOT}[test,fleet]"]


def test_falls_back_to_pip_when_uv_fails(installer: tuple[ModuleType, list[list[str]]], monkeypatch: pytest.MonkeyPatch) -> None:
    module, calls = installer
    monkeypatch.setattr(module, "run", lambda cmd: calls.append(cmd) or "uv" not in cmd)
    assert module.main([]) == 0
    assert calls[-1][1:] == ["-m", "pip", "install", "--no-compile", "-e", str(ROOT)]


def test_shoal_installer_pip_skips_uv(installer: tuple[ModuleType, list[list[str]]], monkeypatch: pytest.MonkeyPatch) -> None:
    module, calls = installer
    monkeypatch.setenv("SHOAL_INSTALLER", "pip")
    assert module.main(["test"]) == 0
    assert len(calls) == 1 and "uv" not in " ".join(calls[0]) and calls[0][-1] == f"{ROOT}[test]"


def test_refuses_bad_extras_and_the_system_python(
    installer: tuple[ModuleType, list[list[str]]], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    module, calls = installer
    assert module.main(["test", "fleet"]) == 2  # one comma-separated list, not several arguments
    assert module.main(["te st"]) == 2
    monkeypatch.setattr(sys, "prefix", sys.base_prefix)
    assert module.main([]) == 2
    assert calls == []
    assert "virtual environment" in capsys.readouterr().err
