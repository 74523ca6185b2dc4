import os
import subprocess

import emdfx
from emdfx.child import spawn_python


def test_child_imports_this_installation_not_the_working_folders(tmp_path):
    # A decoy package in the working folder: a plain `python -c` would import it first.
    (tmp_path / "emdfx").mkdir()
    (tmp_path / "emdfx" / "__init__.py").write_text("raise SystemExit('the decoy was imported')\n")
    proc = spawn_python(["-c", "import emdfx, os; print(os.path.abspath(emdfx.__file__))"], cwd=tmp_path,
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                        env=dict(os.environ, PYTHONPATH=str(tmp_path)))
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert out.strip() == os.path.abspath(emdfx.__file__)
