"""Where the data files are: ``$NNRLS_DATA``, then the user cache; checked downloads.

Every file the loaders read is listed in ``registry.txt`` beside this module, with its
SHA-256 and its upstream URL (the authors' repository at a pinned commit, and the CMU
motion-capture database). :func:`find_file` looks for a file in ``$NNRLS_DATA`` and
then in the user cache directory (``$NNRLS_CACHE``, default ``~/.cache/nnrls``),
checks its checksum and returns its path; :func:`download` fetches missing files into
the user cache with pooch, checking the same checksums. Nothing is ever written into
``$NNRLS_DATA``.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

__all__ = [
    "TRAINING_CODE",
    "DataCorruptError",
    "DataNotFoundError",
    "DownloadError",
    "DownloadReport",
    "RegistryEntry",
    "cache_dir",
    "code_hash",
    "data_roots",
    "download",
    "download_report",
    "find_file",
    "probe_writable",
    "registry",
]

AUTHORS_REPO = "msc-berkeley/Human-Motion-Prediction"
AUTHORS_COMMIT = "739bd045c2c9712ff4a1abfbe5cc037323440088"
HOW_TO_GET = (
    "run `nnrls data download` (needs network access), or give the folder that holds it "
    "with --data-dir DIR (or the environment variable NNRLS_DATA)"
)


class DataNotFoundError(FileNotFoundError):
    """A data file is in neither ``$NNRLS_DATA`` nor the user cache."""


class DataCorruptError(ValueError):
    """A data file exists but its SHA-256 differs from the registry's."""


class DownloadError(RuntimeError):
    """A file could not be downloaded (offline, moved, or a checksum mismatch)."""


@dataclass(frozen=True)
class RegistryEntry:
    """One registered file: its path under a data root, checksum and upstream URL."""

    path: str
    sha256: str
    url: str
    size: int = 0  #: bytes (0: unknown)


@lru_cache(maxsize=1)
def registry() -> dict[str, RegistryEntry]:
    """All registered files, by relative path."""
    text = (Path(__file__).with_name("registry.txt")).read_text()
    out: dict[str, RegistryEntry] = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        path, sha, url, *rest = line.split()
        out[path] = RegistryEntry(path, sha, url, int(rest[0]) if rest else 0)
    return out


def cache_dir() -> Path:
    """The user cache directory: ``$NNRLS_CACHE`` or ``~/.cache/nnrls``."""
    env = os.environ.get("NNRLS_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nnrls"


def probe_writable(path: Path) -> None:
    """Create `path` if needed and write a file into it (OSError when that fails)."""
    import tempfile

    path.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path, prefix=".nnrls-write-test-"):
        pass


def data_roots() -> list[Path]:
    """The folders searched for data, in order: ``$NNRLS_DATA`` (if set), the cache."""
    roots = []
    env = os.environ.get("NNRLS_DATA")
    if env:
        roots.append(Path(env).expanduser())
    roots.append(cache_dir())
    return roots


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@lru_cache(maxsize=256)
def _checked(path: str, size: int, mtime_ns: int, expected: str) -> str:
    return _sha256(Path(path))


def find_file(relpath: str) -> Path:
    """The verified local path of a registered file.

    Raises
    ------
    KeyError
        If `relpath` is not a registered file.
    DataNotFoundError
        If the file is in no data root; the message says how to obtain it.
    DataCorruptError
        If the file's SHA-256 differs from the registry's.
    """
    entries = registry()
    if relpath not in entries:
        raise KeyError(f"{relpath!r} is not a registered data file")
    entry = entries[relpath]
    roots = data_roots()
    for root in roots:
        candidate = root / relpath
        if candidate.is_file():
            st = candidate.stat()
            actual = _checked(str(candidate), st.st_size, st.st_mtime_ns, entry.sha256)
            if actual != entry.sha256:
                raise DataCorruptError(
                    f"{candidate} is corrupt: SHA-256 {actual} differs from the expected "
                    f"{entry.sha256}; delete it and {HOW_TO_GET} (upstream: {entry.url})"
                )
            return candidate
    searched = ", ".join(str(r) for r in roots)
    raise DataNotFoundError(
        f"data file {relpath} not found (searched {searched}); {HOW_TO_GET} "
        f"(upstream: {entry.url})"
    )


def available(relpaths: Iterable[str]) -> bool:
    """Whether every file is present and verified."""
    try:
        for p in relpaths:
            find_file(p)
    except (DataNotFoundError, DataCorruptError):
        return False
    return True


@dataclass(frozen=True)
class DownloadReport:
    """What :func:`download` did: the files found or fetched, and the failures."""

    present: tuple[Path, ...]  #: already there (verified)
    fetched: tuple[Path, ...]  #: downloaded now (verified)
    failed: tuple[tuple[str, str], ...]  #: (file, reason)
    bytes_fetched: int

    @property
    def paths(self) -> list[Path]:
        """Every file that is there now."""
        return [*self.present, *self.fetched]


def download(
    relpaths: Iterable[str] | None = None,
    *,
    root: Path | None = None,
    progress: bool = True,
    keep_going: bool = False,
) -> list[Path]:
    """Fetch registered files that are missing into the user cache, checking SHA-256.

    Parameters
    ----------
    relpaths : iterable of str, optional
        Which files (default: all registered: the data, the authors' pretrained weights
        and their stored results).
    root : Path, optional
        Where to put them (default :func:`cache_dir`). Never ``$NNRLS_DATA``.
    progress : bool
        Show pooch's progress bars.
    keep_going : bool
        Go on past a failed file (:func:`download_report` says which failed).

    Raises
    ------
    DownloadError
        With the file, its URL and the cause, when a download fails (offline, say) and
        `keep_going` is false.
    """
    report = download_report(relpaths, root=root, progress=progress, keep_going=keep_going)
    return report.paths


def download_report(
    relpaths: Iterable[str] | None = None,
    *,
    root: Path | None = None,
    progress: bool = True,
    keep_going: bool = True,
) -> DownloadReport:
    """:func:`download`, returning a :class:`DownloadReport`."""
    import pooch

    target = root if root is not None else cache_dir()
    entries = registry()
    wanted = list(entries) if relpaths is None else list(relpaths)
    present: list[Path] = []
    fetched: list[Path] = []
    failed: list[tuple[str, str]] = []
    n_bytes = 0
    for rel in wanted:
        if rel not in entries:
            raise KeyError(f"{rel!r} is not a registered data file")
        try:
            present.append(find_file(rel))
            continue
        except DataNotFoundError:
            pass
        entry = entries[rel]
        dest = target / rel
        try:
            got = Path(
                pooch.retrieve(
                    entry.url,
                    known_hash=f"sha256:{entry.sha256}",
                    fname=dest.name,
                    path=dest.parent,
                    progressbar=progress,
                )
            )
        except Exception as exc:  # network errors come in many types
            why = f"could not download {rel} from {entry.url}: {exc}"
            if not keep_going:
                raise DownloadError(
                    f"{why}. If this machine is offline, copy the data folder here and "
                    "set NNRLS_DATA to it (or pass --data-dir)."
                ) from exc
            failed.append((rel, str(exc)))
            continue
        fetched.append(got)
        n_bytes += got.stat().st_size
    return DownloadReport(tuple(present), tuple(fetched), tuple(failed), n_bytes)


#: The modules whose code makes a network: a change to any of them is a new cache key.
TRAINING_CODE = ("training.py", "parameterization.py", "features.py", "activations.py",
                 "data/windows.py")  # fmt: skip


@functools.cache
def code_hash(*files: str) -> str:
    """SHA-256 (16 hex digits) of the source of `files` (paths inside the package; by
    default :data:`TRAINING_CODE`), so that caches are keyed by the code that made them
    as well as by configuration and data: a changed training function trains again
    rather than reusing a stale network."""
    root = Path(__file__).parent.parent
    h = hashlib.sha256()
    for name in files or TRAINING_CODE:
        h.update(name.encode())
        h.update((root / name).read_bytes())
    return h.hexdigest()[:16]
