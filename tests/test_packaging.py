"""The wheel that ``pip install .`` builds holds every module and data file of the source tree.

Regression test for the first README command failing on a fresh machine: the wheel once left out
``emdfx/commands/`` because ``pyproject.toml`` listed the packages by hand.
"""

import os
import subprocess
import sys
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("emdfx_base", "golden", "fixedpoint", "hdl", "pipelines", "testvectors", "fpga", "studies", "emdfx")


def _source_files():
    files = set()
    for package in PACKAGES:
        for folder, dirs, names in os.walk(os.path.join(ROOT, package)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            for name in names:
                if not name.endswith((".pyc", ".pyo")):
                    files.add(os.path.relpath(os.path.join(folder, name), ROOT).replace(os.sep, "/"))
    return files


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), ROOT],
                   check=True, capture_output=True, text=True)
    (path,) = out.glob("emdfx-*.whl")
    return path


def test_wheel_holds_every_source_file(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
    missing = sorted(_source_files() - names)
    assert not missing, f"left out of the wheel: {missing}"


def test_wheel_declares_the_console_script_and_version(wheel):
    import emdfx

    with zipfile.ZipFile(wheel) as zf:
        entry = next(n for n in zf.namelist() if n.endswith(".dist-info/entry_points.txt"))
        meta = next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
        assert "emdfx = emdfx.cli:main" in zf.read(entry).decode()
        assert f"Version: {emdfx.__version__}" in zf.read(meta).decode()


def test_version_flag(capsys):
    import emdfx
    from emdfx.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"emdfx {emdfx.__version__}"


def _readme_commands():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    quick = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    blocks = quick.split("```")[1::2]
    return [block.strip() for block in blocks]


def test_ci_runs_both_readme_commands_verbatim():
    commands = _readme_commands()
    assert len(commands) == 2
    assert commands[0].startswith("pip install . ") and "emdfx demo" in commands[0]
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as fh:
        ci = fh.read().splitlines()
    for command in commands:
        assert command in ci, f".ci/run does not run the README command {command!r}"
    # Each in a fresh virtual environment of its own, the demo's first.
    assert ci.index(commands[0]) < ci.index(commands[1])
    assert sum("fresh_venv " in line for line in ci) == 2
