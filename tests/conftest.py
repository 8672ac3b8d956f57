"""Suite-wide rule: under ``CI`` (set and not ``0``/``false``) a skipped test is a failed test, and so are an
``xfail`` test and a module skipped at collection time.

The only skips left in this suite are for things ``make test`` (dev dependencies, llama-cpp-python and the
SmolLM2 GGUF) or ``.ci/run`` (Debian's chromium) installs, and the multihost test where network namespaces
cannot be made (not root; CI runs as root, so there it must run). On a developer's
machine without them a skip with its reason is the honest answer; in CI their absence is a broken
install, and a quiet skip would hide the tests behind it. Code of this repository is imported directly,
never through ``importorskip``, so an import error there fails instead of skipping.
"""

from __future__ import annotations

import os

import pytest


def _ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _reason(longrepr: object) -> str:
    # A skip's longrepr is (file, line, "Skipped: reason"); anything else is shown as it is.
    return longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)


def _fail_skip(report: pytest.TestReport) -> None:
    report.outcome = "failed"
    report.longrepr = (f"skipped under CI={os.environ.get('CI')!r}, which is a failure there: "
                       f"{_reason(report.longrepr)}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> object:
    outcome = yield
    report = outcome.get_result()
    if not _ci():
        return
    if hasattr(report, "wasxfail"):
        # An expected failure (xfailed, or xpassed) hides a test just as a skip does.
        report.outcome = "failed"
        report.longrepr = (f"xfail under CI={os.environ.get('CI')!r}, which is a failure there: "
                           f"{report.wasxfail or 'no reason given'}")
    elif report.skipped:
        _fail_skip(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> object:
    """A module skipped while it is collected (``pytest.skip(allow_module_level=True)``, a module-level
    ``importorskip``) never reaches the run-time hook above: under ``CI`` it fails here."""
    outcome = yield
    report = outcome.get_result()
    if _ci() and report.skipped:
        _fail_skip(report)

