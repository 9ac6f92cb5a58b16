"""The shipped checks behind ``shoal check`` pass on the catalog and the controllers (the bundled scenarios: in CI)."""

from __future__ import annotations

from shoal.conformance import run_checks


def test_the_catalog_and_controller_checks_pass() -> None:
    results = run_checks(include_scenarios=False)
    assert any(r.check == "formation is an equilibrium" for r in results)
    failed = [f"{r.subject}: {r.check}: {r.detail}" for r in results if not r.passed]
    assert not failed, "\n".join(failed)
