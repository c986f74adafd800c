"""scripts/install-udunits.sh (run by .ci/run before the tests) installs the UDUNITS-2 C library of
the CF checker where it can and never fails the CI run; the checker is in the test extra."""

import os
import shutil
import subprocess
from pathlib import Path

from study.spec import tomllib

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "install-udunits.sh"


def test_test_extra_has_the_cf_checker_and_ci_installs_udunits_before_the_tests():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(r.split(">")[0].split("=")[0] == "cfchecker" for r in extras["test"])
    ci = (ROOT / ".ci" / "run").read_text()
    assert ci.index("scripts/install-udunits.sh") < ci.index("-m pytest")
    assert os.access(SCRIPT, os.X_OK)


def _script(tmp_path, **env):
    path = tmp_path / "bin"
    path.mkdir(exist_ok=True)
    for tool in ("id", "grep"):  # the script's tools, but neither ldconfig nor apt-get nor sudo
        if not (path / tool).exists():
            (path / tool).symlink_to(shutil.which(tool))
    return subprocess.run(
        [shutil.which("bash"), str(SCRIPT)],
        env={"PATH": str(path), "HOME": str(tmp_path), **env},
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_without_apt_it_says_why_and_succeeds(tmp_path):
    out = _script(tmp_path)
    assert out.returncode == 0
    assert "no apt-get on this machine" in out.stderr and "the CF check will skip" in out.stderr
    out = _script(tmp_path, COOLGAS_SKIP_UDUNITS_INSTALL="1")
    assert out.returncode == 0 and "COOLGAS_SKIP_UDUNITS_INSTALL=1" in out.stderr


def test_an_installed_library_is_left_alone(tmp_path):
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "ldconfig").write_text(
        "#!/bin/sh\necho '\tlibudunits2.so.0 (libc6,x86-64) => /usr/lib/libudunits2.so.0'\n"
    )
    (fake / "ldconfig").chmod(0o755)
    out = _script(tmp_path)
    assert out.returncode == 0 and "libudunits2 is there; nothing to do" in out.stderr
