"""Atomic output: a run either leaves its complete results or nothing new behind.

Three tools, all writing to a temporary sibling on the same file system and moving it into place
with ``os.replace`` / ``os.rename`` (atomic on POSIX and Windows) only once it is complete:

- :func:`atomic_write` yields an open file object;
- :func:`atomic_path` yields a temporary file *name* with the same suffix, for writers that take a
  file name (``np.savez``, matplotlib, ffmpeg);
- :func:`atomic_dir` yields a staging folder for a whole set of outputs.

Choice for :func:`atomic_dir` when the final folder already exists (the SPEC is silent): its other
files are kept, files of the same name are replaced one by one, and the files named in ``last``
(``result.npz``) are moved in after every other file. So ``result.npz`` appears only when the
pictures beside it are in place, and a failed run (an exception inside the ``with`` block) removes
its staging folder and leaves the final folder exactly as it was, never with a partial
``result.npz``. When the final folder does not exist yet, the staging folder is renamed into
place in one step.
"""

import contextlib
import os
import shutil
import tempfile

from .errors import ParameterError

__all__ = ["atomic_write", "atomic_path", "atomic_dir", "check_out_dir"]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _temp_name(path, suffix=""):
    folder, name = os.path.split(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=f".tmp{suffix}", dir=folder)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would otherwise survive the rename
    return tmp


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary file name next to ``path``; move it onto ``path`` on success.

    The temporary name ends with the same suffix as ``path`` (``.npz``, ``.png``, ``.mp4``) so
    writers that pick the format from the name, or append a missing suffix, behave. On an
    exception the temporary file is removed and ``path`` is untouched.
    """
    path = os.fspath(path)
    tmp = _temp_name(path, os.path.splitext(path)[1])
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path, mode="wb", **kwargs):
    """Open a temporary sibling of ``path`` for writing; replace ``path`` with it on success."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


def check_out_dir(path):
    """Fail fast, before any work, when ``path`` cannot become an output folder.

    Raises
    ------
    ParameterError
        When ``path`` exists and is not a folder, or its nearest existing ancestor is not writable.
    """
    path = os.path.abspath(os.fspath(path))
    if os.path.exists(path) and not os.path.isdir(path):
        raise ParameterError(f"--out {path}: exists and is not a folder")
    probe = path
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ParameterError(f"--out {path}: {probe} is not writable")
    return path


@contextlib.contextmanager
def atomic_dir(final, last=("result.npz",)):
    """Yield a staging folder whose content replaces files in ``final`` on success.

    Parameters
    ----------
    final : str or os.PathLike
        The output folder (created with its parents if missing).
    last : sequence of str
        File names (at any depth) moved in after all other files: the "commit" marker.
    """
    final = check_out_dir(final)
    parent = os.path.dirname(final)
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=f".{os.path.basename(final)}.", suffix=".tmp", dir=parent)
    os.chmod(staging, 0o777 & ~_umask())  # as a plain mkdir would
    try:
        yield staging
        if not os.path.exists(final):
            os.rename(staging, final)
            return
        files = []
        for root, _dirs, names in os.walk(staging):
            files.extend(os.path.relpath(os.path.join(root, n), staging) for n in names)
        # Stable order: everything else first, the commit markers last.
        files.sort(key=lambda rel: (os.path.basename(rel) in last, rel))
        for rel in files:
            dst = os.path.join(final, rel)
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            os.replace(os.path.join(staging, rel), dst)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
