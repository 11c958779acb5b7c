"""Writing result files atomically: a file exists under its name only once it
is complete (docs/commands.md)."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(target):
    """Yield a temporary path beside ``target``; rename it onto ``target`` on
    success, remove it on failure."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(target, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


class Staging:
    """The result files of one run, written under ``OUT/.staging-<name>/``
    and moved into OUT only once the run is complete (:meth:`publish`).

    A run that stops at any point leaves OUT as it was: the previous run's
    files, whole.  Publishing first removes the files of the run(s) it
    replaces (``replaces``: the manifests of those commands; pages first),
    then moves the new files in (pages last) and records them in
    ``OUT/.<name>.manifest.json``, so OUT never holds files of two runs side
    by side.  The staging folder persists across a stop: a resumable chain
    store in it (``chain.h5``) is picked up by the next run.
    """

    def __init__(self, out, name: str, replaces=()):
        self.out = Path(out)
        self.name = name
        self.dir = self.out / f".staging-{name}"
        self.replaces = tuple(dict.fromkeys((name, *replaces)))

    def path(self, filename: str) -> Path:
        self.dir.mkdir(parents=True, exist_ok=True)
        return self.dir / filename

    def published(self, filename: str) -> Path:
        return self.out / filename

    def resumable(self, filename: str) -> Path:
        """The staging path of a file a run resumes (a chain store): where an
        interrupted run left it, else a copy of the last published one."""
        import shutil

        staged, published = self.path(filename), self.published(filename)
        if not staged.exists() and published.is_file():
            shutil.copyfile(published, staged)
        return staged

    def _manifest(self, name: str) -> Path:
        return self.out / f".{name}.manifest.json"

    def publish(self) -> list[Path]:
        """Move the staged files into OUT; the paths now there."""
        import json

        new = sorted(p.name for p in self.dir.iterdir() if p.is_file() and not p.name.startswith("."))
        pages_last = sorted(new, key=lambda n: n.endswith(".html"))
        old = []
        for name in self.replaces:
            manifest = self._manifest(name)
            if manifest.is_file():
                old += json.loads(manifest.read_text(encoding="utf-8"))
        for filename in sorted(set(old), key=lambda n: not n.endswith(".html")):  # pages first
            (self.out / filename).unlink(missing_ok=True)
        for name in self.replaces:
            self._manifest(name).unlink(missing_ok=True)
        for filename in pages_last:
            os.replace(self.dir / filename, self.out / filename)
        write_text(self._manifest(self.name), json.dumps(new) + "\n")
        for leftover in self.dir.iterdir():  # temporary files of an earlier, killed write
            leftover.unlink()
        self.dir.rmdir()
        return [self.out / n for n in new]


def write_csv(target, frame) -> None:
    """``frame`` as a CSV file (no index; 6 significant digits), atomically."""
    with atomic_path(target) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")


class OutError(ValueError):
    """An output folder that cannot be used, with why in one line."""


def check_out(out) -> Path:
    """``out`` as a folder results can be written to, checked before any
    work starts: it may not exist yet (its nearest existing parent must then
    be a writable folder), but it may not be a file nor a folder that cannot
    be written.  Creates nothing; ``OutError`` naming the problem."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutError(f"--out {out}: is a file, not a folder")
    existing = out
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise OutError(f"--out {out}: {existing} is a file, not a folder")
    try:  # the one honest test (permissions, a read-only file system, root alike): write a file there
        fd, probe = tempfile.mkstemp(prefix=".silo-uq-probe.", dir=existing)
    except OSError as exc:
        raise OutError(f"--out {out}: {existing} cannot be written to ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)
    return out
