"""Output folders: a safe default name, one writer at a time, replaced as a unit.

``snakeopt solve`` writes a handful of files into one folder. Three rules keep that folder honest:

* **The name.** The default folder is ``./snakeopt-out/<slug>/`` where the slug keeps letters,
  digits and ``._-`` of the problem's ``name`` (anything else becomes ``-``; no leading dot; never
  empty; a slug that differs from the name gets 8 hex digits of its hash, so ``a/b`` and ``a b``
  never share a folder): a name such as ``..``, ``../../x`` or ``/tmp/x`` cannot leave ``./snakeopt-out/``.
  ``--out`` is the only way to choose another path.
* **A unit.** Every file is written into a staging folder beside the target
  (``.<folder>.snakeopt-stage-*``), then the old folder is renamed aside, the staging folder renamed
  into place and the old one removed: a reader sees the old result or the new one, never a mix.
  ``solution.json`` is the mark of a complete folder. Staging and old folders of a killed run are
  removed by the next run into the same folder (an old folder whose swap was cut off is renamed
  back first).
* **Ownership.** A folder holding files snakeopt did not write (anything not in its manifest,
  :data:`MANIFEST`, or among :data:`KNOWN_FILES`) is refused unless ``force``; with ``force``
  snakeopt's own files are replaced in place (``solution.json`` removed first and written last)
  and the others are left as they are.
* **One writer.** A lock (``fcntl.flock`` on ``.<folder>.snakeopt-lock`` beside it, released by the
  kernel if the process dies) makes a second run into the same folder fail at once with a clear
  message.
"""

from __future__ import annotations

import errno
import fcntl
import glob
import hashlib
import os
import re
import secrets
import shutil
import stat
import tempfile

from .errors import ProblemError

#: Longest output folder name (the staging, old and lock names beside it add about 30 characters).
MAX_NAME = 200

__all__ = ["slug", "default_folder", "OutputFolder", "SweepFolder", "MANIFEST", "KNOWN_FILES", "SWEEP_FILES",
           "check_regular_target", "replace_atomically", "write_atomic"]

#: The file in every output folder listing the files snakeopt wrote there.
MANIFEST = ".snakeopt-manifest"
#: Files snakeopt writes (recognized as its own in folders written before the manifest existed).
KNOWN_FILES = frozenset({"solution.json", "joints.csv", "obstacles.png", "maneuver.png", "discrete.png",
                         "fitting.png", "maneuver.gif", "maneuver.mp4", MANIFEST})
_SLUG_MAX = 80


def slug(name: str) -> str:
    """A folder name made from ``name``: letters, digits and ``._-`` only, no leading dot, not empty.

    >>> slug("../../etc")
    'etc'
    >>> slug("my problem #2")
    'my-problem-2'
    """
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", str(name)).strip("-")
    s = s.lstrip(".-")[:_SLUG_MAX].rstrip("-")
    return s or "problem"


def default_folder(name: str) -> str:
    """``snakeopt-out/<slug(name)>`` (relative to the working folder); when the slug is not the name
    itself, 8 hex digits of the name's SHA-256 follow it, so two names never share a folder.

    >>> default_folder("paper-fig5")
    'snakeopt-out/paper-fig5'
    >>> default_folder("a/b"), default_folder("a b")
    ('snakeopt-out/a-b-c14cddc0', 'snakeopt-out/a-b-c8687a08')
    """
    s = slug(name)
    if s != name:  # "a/b", "a b" and "a-b" would otherwise overwrite each other's results
        s = f"{s}-{hashlib.sha256(str(name).encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"
    return os.path.join("snakeopt-out", s)


def _manifest(path):
    """The file names the manifest of folder ``path`` lists (plain names only), or an empty set."""
    try:
        with open(os.path.join(path, MANIFEST), encoding="utf-8") as fh:
            names = {line.strip() for line in fh}
    except (OSError, UnicodeDecodeError):
        return set()
    return {n for n in names if n and n not in (".", "..") and "/" not in n and "\0" not in n}


def _ours(path):
    """The names snakeopt wrote in folder ``path``: its manifest's, or (a folder written before the
    manifest existed) the known names when solution.json is there; nothing otherwise, so a user's
    own ``joints.csv`` alone in a folder is not taken for ours."""
    listed = _manifest(path)
    if listed:
        return listed | {MANIFEST}
    return set(KNOWN_FILES) if os.path.isfile(os.path.join(path, "solution.json")) else set()


def _foreign(path):
    """Entries of the folder ``path`` that snakeopt did not write (or that are not regular files), sorted."""
    ours = _ours(path)
    return sorted(e for e in os.listdir(path) if e not in ours or not os.path.isfile(os.path.join(path, e))
                  or os.path.islink(os.path.join(path, e)))


def _nearest_existing(path):
    p = os.path.abspath(path)
    while not os.path.exists(p):
        parent = os.path.dirname(p)
        if parent == p:
            break
        p = parent
    return p


def check_regular_target(path):
    """Raise ProblemError when ``path`` exists and is not a regular file (a device, a FIFO, a folder,
    a link): writing by rename would replace it (``/dev/null`` by a file)."""
    path = os.fspath(path)
    if os.path.lexists(path) and (os.path.islink(path) or not os.path.isfile(path)):
        raise ProblemError("expected a regular file for the output (it would be replaced), "
                           "found a device, FIFO, folder or link", path=path)


_SPECIAL = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
            (stat.S_ISSOCK, "a socket"))


def read_regular(path, limit, refuse):
    """At most ``limit`` bytes of the regular file ``path``, read as hostile input: never opening a
    FIFO, a device or a folder, nor reading more than ``limit + 1`` bytes.

    The file is looked at, opened non-blocking (a FIFO put in its place after the look cannot hang
    the open) and its descriptor looked at again before anything is read. ``refuse(reason, detail)``
    raises the caller's one-line error: ``reason`` is ``"missing"``, ``"unreadable"`` (detail: the
    OSError), ``"directory"``, ``"special"`` (detail: what it is, "a FIFO"), ``"large"``
    (detail: its size in bytes) or ``"grown"`` (more than ``limit`` bytes read: the file grew).
    """

    def look(st):
        if stat.S_ISDIR(st.st_mode):
            refuse("directory", None)
        if not stat.S_ISREG(st.st_mode):
            refuse("special", next((k for f, k in _SPECIAL if f(st.st_mode)), "not a regular file"))
        if st.st_size > limit:
            refuse("large", st.st_size)

    def system(call, *args):
        try:
            return call(*args), None
        except FileNotFoundError:
            return None, ("missing", None)
        except ValueError:  # an embedded NUL: no file has that name
            return None, ("missing", None)
        except OSError as exc:
            return None, ("unreadable", exc)

    st, why = system(os.stat, path)
    if why:
        refuse(*why)
    look(st)
    fd, why = system(os.open, path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
                     | getattr(os, "O_BINARY", 0))
    if why:
        refuse(*why)
    with os.fdopen(fd, "rb") as fh:
        look(os.fstat(fh.fileno()))  # the file opened, not the one looked at
        data, why = system(fh.read, limit + 1)
    if why:
        refuse(*why)
    if len(data) > limit:
        refuse("grown", len(data))
    return data


def replace_atomically(path, write, suffix=""):
    """Make the file ``path`` by ``write(tmp)`` into a temporary file beside it, then a rename: a
    reader sees the old file or the whole new one. The new file gets the usual permissions (the
    umask's), not the temporary file's 0600; on any failure the temporary file is removed."""
    path = os.fspath(path)
    check_regular_target(path)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), prefix=".tmp-",
                               suffix=suffix or os.path.basename(path)[-40:])
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_atomic(path, text: str):
    """Write ``text`` (UTF-8) to ``path`` by :func:`replace_atomically`."""

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    replace_atomically(path, write)


def _lock(lock, shown):
    """(fd, path) of the lock file ``lock``, held with ``flock`` (freed by the kernel if the process
    dies); a second holder is refused at once with a ProblemError."""
    for _ in range(10):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ProblemError(f"cannot lock the output folder ({exc.strerror})", path=shown) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise ProblemError("another snakeopt run is writing this output folder; wait for it or "
                                   "choose another --out", path=shown) from None
            raise ProblemError(f"cannot lock the output folder ({exc.strerror or exc})", path=shown) from None
        # the file may have been removed by the run that held it just before: lock the live one
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd, lock
        os.close(fd)
    raise ProblemError("could not lock the output folder", path=shown)


def _unlock(held):
    fd, lock = held
    try:
        os.unlink(lock)
    except OSError:
        pass
    os.close(fd)


class OutputFolder:
    """Write a set of files into ``path`` as a unit (see the module docstring).

    Use :meth:`preflight` before long work (it checks without creating anything), then::

        with OutputFolder(path) as out:
            write files into out.stage
            out.commit(["solution.json", ...])

    Leaving the block without :meth:`commit` (an error, an interrupt) leaves the old folder as it
    was and removes the staging folder.

    Parameters
    ----------
    path : str
        The output folder.
    force : bool
        Write into a folder holding files snakeopt did not write (they are kept).
    """

    def __init__(self, path, force=False):
        self.path = os.path.abspath(path)
        self.shown = path
        self.force = force
        self.parent, self.base = os.path.split(self.path)
        self.stage = None
        self._lock = None

    # -- checks ----------------------------------------------------------------------------------
    def preflight(self):
        """Refuse, before any work, a target that cannot or may not be written. Creates nothing."""
        if not self.base or not self.shown:
            raise ProblemError("expected a folder name for the output, found the root folder or ''",
                               path=self.shown or None)
        if len(self.base) > MAX_NAME:  # the staging and lock names beside it add ~30 characters
            raise ProblemError(f"expected an output folder name of at most {MAX_NAME} characters, found "
                               f"{len(self.base)}")
        if os.path.lexists(self.path) and not os.path.isdir(self.path) or os.path.islink(self.path):
            raise ProblemError("expected a folder for the output, found a file or link", path=self.shown)
        if os.path.isdir(self.path):
            foreign = _foreign(self.path)
            clash = [f for f in foreign if f in KNOWN_FILES and os.path.lexists(os.path.join(self.path, f))
                     and not os.path.isfile(os.path.join(self.path, f))]
            if clash:
                raise ProblemError(f"the output folder holds {clash[0]!r}, which is not a regular file; snakeopt "
                                   "cannot write its file of that name there", path=self.shown)
            if foreign and not self.force:
                shown = ", ".join(repr(f) for f in foreign[:3]) + (" ..." if len(foreign) > 3 else "")
                raise ProblemError(f"the output folder holds files snakeopt did not write ({shown}); "
                                   "choose another --out or pass --force to write beside them", path=self.shown)
            if not os.access(self.path, os.W_OK):
                raise ProblemError("the output folder is not writable", path=self.shown)
        anc = _nearest_existing(self.parent)
        if not os.path.isdir(anc):
            raise ProblemError(f"cannot create the output folder: {anc} is not a folder", path=self.shown)
        if not os.access(anc, os.W_OK | os.X_OK):
            raise ProblemError(f"cannot create the output folder: {anc} is not writable", path=self.shown)

    # -- the lock and the staging folder ---------------------------------------------------------
    def __enter__(self):
        self.preflight()
        self._made = []  # folders created here, removed again if nothing is committed
        p = self.parent
        while not os.path.isdir(p) and os.path.dirname(p) != p:
            self._made.append(p)
            p = os.path.dirname(p)
        try:
            os.makedirs(self.parent, exist_ok=True)
        except OSError as exc:
            raise ProblemError(f"cannot create the output folder ({exc.strerror})", path=self.shown) from None
        self.committed = False
        try:
            self._acquire()
        except BaseException:
            self._unmake()
            raise
        try:
            self._recover()
            self.preflight()  # again, under the lock
            self.stage = tempfile.mkdtemp(prefix=f".{self.base}.snakeopt-stage-", dir=self.parent)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.stage, 0o777 & ~umask)  # mkdtemp's 0700 would become the result's mode
        except BaseException:
            self._release()
            self._unmake()
            raise
        return self

    def __exit__(self, *exc):
        try:
            if self.stage is not None:
                shutil.rmtree(self.stage, ignore_errors=True)
                self.stage = None
        finally:
            self._release()
            if not self.committed:
                self._unmake()
        return False

    def _unmake(self):
        for d in self._made:  # innermost first; only if still empty
            try:
                os.rmdir(d)
            except OSError:
                break

    def _acquire(self):
        self._lock = _lock(os.path.join(self.parent, f".{self.base}.snakeopt-lock"), self.shown)

    def _release(self):
        if self._lock is not None:
            _unlock(self._lock)
            self._lock = None

    def _recover(self):
        """Under the lock: put back an old folder whose swap was cut off, remove stale staging."""
        olds = sorted(glob.glob(os.path.join(glob.escape(self.parent), f".{glob.escape(self.base)}.snakeopt-old-*")))
        if olds and not os.path.lexists(self.path):
            os.rename(olds.pop(), self.path)
        stale = olds + glob.glob(os.path.join(glob.escape(self.parent), f".{glob.escape(self.base)}.snakeopt-stage-*"))
        for d in stale:
            shutil.rmtree(d, ignore_errors=True)

    # -- the swap --------------------------------------------------------------------------------
    def commit(self, files):
        """Make the staged ``files`` (names in the staging folder) the content of the folder.

        Returns the paths of the files in the output folder.
        """
        files = list(files)
        with open(os.path.join(self.stage, MANIFEST), "w", encoding="utf-8") as fh:
            fh.write("\n".join(files + [MANIFEST]) + "\n")
        self.committed = True
        if os.path.isdir(self.path) and _foreign(self.path):  # only with force: in place, beside theirs
            old = _ours(self.path)
            for name in ["solution.json"] + sorted(old - {"solution.json"}):
                target = os.path.join(self.path, name)
                if os.path.isfile(target) and not os.path.islink(target):
                    os.unlink(target)
            for name in sorted(files + [MANIFEST], key=lambda f: f == "solution.json"):
                os.replace(os.path.join(self.stage, name), os.path.join(self.path, name))
        else:
            old = None
            if os.path.lexists(self.path):
                old = os.path.join(self.parent, f".{self.base}.snakeopt-old-{os.getpid()}-{secrets.token_hex(4)}")
                os.rename(self.path, old)
            os.rename(self.stage, self.path)
            self.stage = None
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        return [os.path.join(self.shown, f) for f in files]


#: Files ``snakeopt sweep`` writes in its folder (``sweep.json`` marks the folder as a sweep's).
SWEEP_FILES = frozenset({"sweep.json", "results.csv", "min_links.csv", "summary.md", "success_vs_links.png",
                         "time_per_case.png", "fit_G.png"})


def _is_sweep_json(path):
    """Whether ``path`` is a sweep.json snakeopt wrote (not another tool's file of that name)."""
    import json

    try:
        if os.path.islink(path) or not os.path.isfile(path) or os.path.getsize(path) > 1 << 20:
            return False
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and d.get("format") == "snakeopt-sweep-1"


class SweepFolder:
    """The folder of a sweep: its rows grow case by case, so it is not replaced as a unit.

    A new or empty folder, or one a sweep wrote (its ``sweep.json``), is taken; anything else is
    refused. One writer at a time: a lock file inside the folder (``.snakeopt-lock``, ``flock``),
    so nothing is written beside it. ``sweep.json`` says whether
    the sweep is complete; it is written when the sweep starts (``complete: false``) and again
    when it ends, so a folder whose run was cut off never looks complete. Use as::

        with SweepFolder(path) as folder:
            folder.file("results.csv") ...
    """

    #: The lock file inside the folder.
    LOCK = ".snakeopt-lock"

    def __init__(self, path):
        self.path = os.path.abspath(path)
        self.shown = path
        self._guard = OutputFolder(path)  # its checks of a new folder's name and parents
        self._held = None

    def preflight(self):
        """Refuse, before any work, a folder that is not a sweep's or cannot be written. Creates nothing."""
        if not os.path.isdir(self.path) or os.path.islink(self.path):
            self._guard.preflight()  # a new folder: its name and the nearest existing folder
        else:
            entries = [e for e in os.listdir(self.path) if e != self.LOCK]
            if entries and not _is_sweep_json(os.path.join(self.path, "sweep.json")):
                shown = ", ".join(repr(f) for f in sorted(entries)[:3]) + (" ..." if len(entries) > 3 else "")
                raise ProblemError(f"the output folder holds files that are not a sweep's ({shown}); choose an "
                                   "empty or new --out, or the folder of an earlier run of a sweep", path=self.shown)
            odd = sorted(e for e in entries if e in SWEEP_FILES and not os.path.isfile(os.path.join(self.path, e))
                         or os.path.islink(os.path.join(self.path, e)))
            if odd:
                raise ProblemError(f"the output folder holds {odd[0]!r}, which is not a regular file", path=self.shown)
            if not os.access(self.path, os.W_OK | os.X_OK):
                raise ProblemError("the output folder is not writable", path=self.shown)

    def __enter__(self):
        self.preflight()
        try:
            os.makedirs(self.path, exist_ok=True)
        except OSError as exc:
            raise ProblemError(f"cannot create the output folder ({exc.strerror})", path=self.shown) from None
        lock = os.path.join(self.path, self.LOCK)
        if os.path.islink(lock) or os.path.lexists(lock) and not os.path.isfile(lock):
            raise ProblemError(f"the output folder holds {self.LOCK!r}, which is not a regular file", path=self.shown)
        self._held = _lock(lock, self.shown)
        try:
            self.preflight()  # again, under the lock
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(self, *exc):
        self._release()
        return False

    def _release(self):
        if self._held is not None:
            _unlock(self._held)
            self._held = None

    def file(self, name):
        """The path of one of :data:`SWEEP_FILES` in the folder."""
        if name not in SWEEP_FILES:
            raise ValueError(f"not a sweep file: {name!r}")
        return os.path.join(self.path, name)
