"""Atomic output: a run either leaves its complete results or nothing new behind.

Three tools, all writing to a temporary sibling on the same file system and moving it into place
with ``os.replace`` / ``os.rename`` (atomic on POSIX and Windows) only once it is complete:

- :func:`atomic_write` yields an open file object;
- :func:`atomic_path` yields a temporary file *name* with the same suffix, for writers that take a
  file name (``np.savez``, matplotlib, ffmpeg);
- :func:`atomic_dir` yields a staging folder for a whole set of outputs.

An output folder holds exactly one run. When :func:`atomic_dir`'s final folder already exists,
it must be empty or look like an emdfx output (hold one of :data:`OUTPUT_MARKERS` or of the
``last`` files): anything else is refused before any work (:func:`check_out_dir`), so a user's
unrelated files are never deleted. On success the old folder is renamed aside, the staging folder
is renamed into place and the old one is deleted: its whole content is replaced, nothing of the
earlier run stays beside the new results (except a synthesis cache, :data:`CACHES`). When the folder's parent is not writable (the folder
itself is) the staging folder is made inside the final folder instead; on success the old content
is deleted and the new files are moved in, those named in ``last`` (``result.npz``) after every
other file. A failed run (an exception inside the ``with`` block, SIGINT, or SIGTERM through
``emdfx/cli.py``) removes its staging folder and leaves the final folder exactly as it was.

Temporary names carry the process id (``.NAME.PID.XXXXXXXX.tmp``): a later write next to the same
target removes the temporaries of processes that are no longer alive (a run killed with SIGKILL,
or by a power cut, cannot clean up after itself).
"""

import contextlib
import os
import re
import shutil
import signal
import tempfile
import threading

from .errors import ParameterError

__all__ = ["atomic_write", "atomic_path", "atomic_dir", "check_out_dir", "check_out_file", "remove_stale",
           "OUTPUT_MARKERS", "CACHES"]

#: Files whose presence says "this folder is an emdfx output": run and demo (result.npz),
#: vectors (manifest.json), sweep (report.md), optimize (optimize.json).
OUTPUT_MARKERS = ("result.npz", "manifest.json", "report.md", "optimize.json", "synth_cache")

#: Entries of an output folder that survive its replacement: the synthesis cache of sweep and
#: optimize (results keyed by config, valid across runs) is moved into the new folder.
CACHES = ("synth_cache",)

# .NAME.PID.RANDOM.tmp[.suffix] (files, staging folders) and .NAME.PID.RANDOM.old (a folder
# being replaced); RANDOM is tempfile's 8 characters.
_TEMP = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[a-z0-9_]{8}\.(?:tmp(?:\..*)?|old)")


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


def remove_stale(folder, name):
    """Remove the temporaries of ``folder/name`` left by processes that are no longer alive."""
    try:
        entries = os.listdir(folder)
    except OSError:
        return
    for entry in entries:
        m = _TEMP.fullmatch(entry)
        if m is None or m.group("name") != name or _alive(int(m.group("pid"))):
            continue
        path = os.path.join(folder, entry)
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(path)


def _temp_name(path, suffix=""):
    folder, name = os.path.split(os.path.abspath(path))
    remove_stale(folder, name)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.{os.getpid()}.", suffix=f".tmp{suffix}", dir=folder)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would otherwise survive the rename
    return tmp


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM back while a commit renames things (delivered right after)."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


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


def _writable(folder):
    return os.access(folder, os.W_OK | os.X_OK)


def _nearest_existing(path):
    probe = path
    while not os.path.lexists(probe):
        probe = os.path.dirname(probe)
    return probe


def check_out_file(path, what):
    """Fail fast, before any work, when the file ``path`` cannot be written (atomically).

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        How the message names the file, e.g. ``"--vcd"``.

    Raises
    ------
    ParameterError
        When ``path`` is a folder, its folder does not exist or is not a folder, or is not writable.
    """
    if not os.fspath(path):
        raise ParameterError(f"{what}: empty file name")
    path = os.path.abspath(os.fspath(path))
    folder = os.path.dirname(path)
    if os.path.isdir(path):
        raise ParameterError(f"{what} {path}: is a folder; give a file name")
    if not os.path.isdir(folder):
        raise ParameterError(f"{what} {path}: folder {folder} does not exist")
    if not _writable(folder):
        raise ParameterError(f"{what} {path}: folder {folder} is not writable")
    return path


def check_out_dir(path, markers=()):
    """Fail fast, before any work, when ``path`` cannot become an output folder.

    Parameters
    ----------
    path : str or os.PathLike
    markers : sequence of str
        More file names (besides :data:`OUTPUT_MARKERS`) that mark an existing folder as an emdfx
        output whose content may be replaced.

    Raises
    ------
    ParameterError
        When ``path`` exists and is not a folder; when it exists and is not writable, or is not
        empty and holds none of the markers (it would be emptied); when it does not exist and its
        nearest existing ancestor is not a writable folder.
    """
    if not os.fspath(path):
        raise ParameterError("--out: empty folder name")
    path = os.path.abspath(os.fspath(path))
    if os.path.lexists(path) and not os.path.isdir(path):
        raise ParameterError(f"--out {path}: exists and is not a folder")
    if os.path.isdir(path):
        if not _writable(path):
            raise ParameterError(f"--out {path}: folder is not writable")
        entries = [e for e in os.listdir(path) if _TEMP.fullmatch(e) is None]
        known = tuple(OUTPUT_MARKERS) + tuple(markers)
        if entries and not any(os.path.exists(os.path.join(path, m)) for m in known):
            raise ParameterError(
                f"--out {path}: folder is not empty and is not an emdfx output (no {', '.join(sorted(set(known)))}); "
                "its content would be replaced: give a new or empty folder")
        return path
    probe = _nearest_existing(path)
    if not os.path.isdir(probe):
        raise ParameterError(f"--out {path}: {probe} is not a folder")
    if not _writable(probe):
        raise ParameterError(f"--out {path}: {probe} is not writable")
    return path


def _remove(path):
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path)
    else:
        os.unlink(path)


def _move_in(staging, final, last):
    """Move every file of ``staging`` into ``final`` (emptied first), the ``last`` ones last."""
    keep = {os.path.basename(staging)} | {c for c in CACHES if not os.path.lexists(os.path.join(staging, c))}
    for entry in os.listdir(final):
        if entry not in keep:
            _remove(os.path.join(final, entry))
    files = []
    for root, _dirs, names in os.walk(staging):
        files.extend(os.path.relpath(os.path.join(root, n), staging) for n in names)
    # Stable order: everything else first, the commit markers last.
    files.sort(key=lambda rel: (os.path.basename(rel) in last, rel))
    for rel in files:
        dst = os.path.join(final, rel)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        os.replace(os.path.join(staging, rel), dst)


@contextlib.contextmanager
def atomic_dir(final, last=("result.npz",)):
    """Yield a staging folder whose content replaces the content of ``final`` on success.

    Parameters
    ----------
    final : str or os.PathLike
        The output folder (created with its parents if missing). When it exists it must be empty
        or an emdfx output (see the module docstring); its whole content is replaced.
    last : sequence of str
        File names (at any depth) moved in after all other files when the folder cannot be
        swapped as a whole: the "commit" marker. They also mark ``final`` as an emdfx output.
    """
    final = check_out_dir(final, markers=last)
    parent, name = os.path.split(final)
    os.makedirs(parent, exist_ok=True)
    inside = os.path.isdir(final) and not _writable(parent)
    if inside:  # the folder cannot be renamed: stage in it
        remove_stale(final, name)
    else:
        remove_stale(parent, name)
    staging = tempfile.mkdtemp(prefix=f".{name}.{os.getpid()}.", suffix=".tmp", dir=final if inside else parent)
    os.chmod(staging, 0o777 & ~_umask())  # as a plain mkdir would
    try:
        yield staging
        with _signals_held():
            if inside:
                _move_in(staging, final, last)
            elif not os.path.exists(final):
                os.rename(staging, final)
            else:
                for cache in CACHES:
                    if os.path.isdir(os.path.join(final, cache)) and not os.path.lexists(os.path.join(staging, cache)):
                        os.rename(os.path.join(final, cache), os.path.join(staging, cache))
                old = staging[: -len(".tmp")] + ".old"
                os.rename(final, old)
                try:
                    os.rename(staging, final)
                except BaseException:
                    os.rename(old, final)
                    raise
                shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
