"""The suite's CI rule (tests/conftest.py): under ``CI`` a skip, an xfail and a module skipped at collection
time each fail the run; outside CI they stay what they are. Run on probe tests in a child pytest."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CONFTEST = Path(__file__).parents[1] / "conftest.py"
PROBES = {
    "test_probe_module.py": 'import pytest\npytest.skip("module level", allow_module_level=True)\n',
    "test_probe_tests.py": ('import pytest\n\n@pytest.mark.xfail(reason="known")\ndef test_xfail():\n    assert False\n\n'
                            'def test_skip():\n    pytest.skip("why")\n\ndef test_ok():\n    pass\n'),
}


def _run(tmp_path: Path, probe: str, ci: str) -> subprocess.CompletedProcess:
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / probe).write_text(PROBES[probe])
    env = {"PATH": "/usr/bin:/bin", "CI": ci}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                           probe], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize(("ci", "expect"), [("true", "2 failed, 1 passed"), ("", "1 passed, 1 skipped, 1 xfailed")])
def test_skips_and_xfails_fail_under_ci_only(tmp_path: Path, ci: str, expect: str) -> None:
    done = _run(tmp_path, "test_probe_tests.py", ci)
    assert expect in done.stdout, done.stdout


@pytest.mark.parametrize(("ci", "code"), [("true", 2), ("0", 5)])
def test_a_module_skipped_at_collection_fails_under_ci(tmp_path: Path, ci: str, code: int) -> None:
    done = _run(tmp_path, "test_probe_module.py", ci)
    assert done.returncode == code, done.stdout       # 2: collection error; 5: nothing ran (skipped)
    assert ("skipped under CI" in done.stdout) == (ci == "true"), done.stdout
