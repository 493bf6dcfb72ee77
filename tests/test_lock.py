"""requirements.lock pins every dependency pyproject.toml names, within its range, and is what
this environment holds (tools/lock.py; docs/deployment.md, "Installed versions ...")."""

import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import lock  # noqa: E402

LOCKED_EXTRAS = ("test", "drl", "robot")


def _named() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lines = list(project["dependencies"])
    for extra in LOCKED_EXTRAS:
        lines += project["optional-dependencies"][extra]
    return [Requirement(line) for line in lines]


def test_the_lock_pins_every_named_dependency_within_its_range():
    pins = lock.read(ROOT / "requirements.lock")
    named = _named()
    assert len(named) > 20  # the parse found pyproject's lists
    for req in named:
        key = canonicalize_name(req.name)
        assert key in pins, f"{req.name} is in pyproject.toml but not in requirements.lock"
        assert req.specifier.contains(pins[key], prereleases=True), (
            f"requirements.lock pins {req.name}=={pins[key]}, outside pyproject's {req.specifier}"
        )


def test_the_unlocked_extras_are_the_documented_ones():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert set(extras) - set(LOCKED_EXTRAS) == {"mutation", "profile", "cluster"}
    assert lock.EXTRAS == LOCKED_EXTRAS
    assert "`mutation`, `profile` and `cluster`" in (ROOT / "docs/deployment.md").read_text()


def test_pip_resolves_the_named_dependencies_from_this_environment_under_the_lock():
    """No index: pip can only take what is installed, so any package whose installed version
    differs from its pin (or a pin pyproject's ranges refuse) makes the resolution impossible."""
    result = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--dry-run", "--no-index",
         "--disable-pip-version-check", "-c", str(ROOT / "requirements.lock"),
         *(str(req) for req in _named())],
        capture_output=True, text=True,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "Would install" not in result.stdout, result.stdout  # all there already


def test_the_lock_is_the_closure_of_this_environment(tmp_path):
    """tools/lock.py writes the file it checks against; --check names a drifted package."""
    assert lock.main(["--check"]) == 0
    drifted = tmp_path / "requirements.lock"
    text = (ROOT / "requirements.lock").read_text()
    numpy = next(line for line in text.splitlines() if line.startswith("numpy=="))
    drifted.write_text(text.replace(numpy, "numpy==1.0.0"))
    result = subprocess.run(
        [sys.executable, str(ROOT / "tools/lock.py"), "--check", "--out", str(drifted)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert result.returncode == 1
    assert f"numpy: locked 1.0.0, installed {numpy.split('==')[1]}" in result.stdout


def test_the_makefile_installs_through_the_lock():
    result = subprocess.run(
        ["make", "-n", "-B", "install", "drl"], cwd=ROOT, capture_output=True, text=True
    )
    installs = [line for line in result.stdout.splitlines() if "pip install" in line]
    project_installs = [line for line in installs if "-e '.[" in line]
    assert len(project_installs) == 2, result.stdout + result.stderr
    assert all("-c requirements.lock" in line for line in project_installs), installs
