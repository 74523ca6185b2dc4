"""A child Python process that imports this very installation.

``emdfx run``'s drawing process (:mod:`emdfx.movie_worker`) and ``emdfx demo``'s kernel
compilation run in a Python of their own; both must import the packages of the running emdfx (an
editable tree, a ``PYTHONPATH`` one), never a checkout that the current folder happens to hold.
"""

import os
import subprocess
import sys

__all__ = ["spawn_python"]


def spawn_python(args, **popen):
    """``subprocess.Popen`` of ``python -P ARGS`` whose imports resolve to this installation.

    Parameters
    ----------
    args : list of str
        The interpreter's arguments after ``-P`` (``["-m", module]`` or ``["-c", code]``).
    **popen
        Passed to :class:`subprocess.Popen` (``env`` too: this installation's folder is put
        first on its ``PYTHONPATH``).
    """
    import emdfx

    root = os.path.dirname(os.path.dirname(os.path.abspath(emdfx.__file__)))
    env = dict(popen.pop("env", None) or os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    # -P: the working directory is not put first on sys.path.
    return subprocess.Popen([sys.executable, "-P", *args], env=env, **popen)
