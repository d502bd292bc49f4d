"""The recordings folder, in one place for the API, the panel and the command line: which
files are recordings, a safe way from a name to a path (never out of the folder, never
through a link), deletion, and the CSV export.
"""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

from stribeck.core.errors import DataError

RECORDING_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,150}\.mcap$")
"""a capture's MCAP file"""
DIAGNOSABLE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,150}\.(mcap|csv|mf4|mat)$")
"""what the diagnosis reads from the folder: recordings, interchange CSVs, MF4 and MAT files"""


UPLOAD_MAX_BYTES = 50 * 1024 * 1024
"""the largest recording that may be uploaded [bytes]"""


class NotFoundError(DataError):
    """no such recording in the folder"""


UPLOAD_SUFFIXES = ("csv", "mcap", "mf4", "mat")
"""what can be uploaded: the interchange CSV, MCAP recordings, MF4 and MAT files of the interchange signals"""


def safe_upload_name(name: str) -> str:
    """The name an uploaded file (UPLOAD_SUFFIXES) is saved under: no path separators, only
    [A-Za-z0-9._-] (other characters dropped), its suffix; a ValueError says why not."""
    if not name or "/" in name or "\\" in name or "\0" in name:
        raise ValueError(f"{name!r}: a file name without path separators is needed")
    kept = re.sub(r"[^A-Za-z0-9._-]", "", name).lstrip("._-")
    stem, dot, suffix = kept.rpartition(".")
    if not dot or suffix.lower() not in UPLOAD_SUFFIXES or not stem:
        raise ValueError(f"{name!r}: only {', '.join('.' + s for s in UPLOAD_SUFFIXES)} files can be uploaded")
    kept = f"{stem[:140]}.{suffix.lower()}"  # room for a -N suffix
    if not DIAGNOSABLE_NAME.match(kept):
        raise ValueError(f"{name!r}: not a usable file name")
    return kept


class Store:
    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)

    def names(self, pattern: re.Pattern = RECORDING_NAME, newest_first: bool = False) -> list[str]:
        """The folder's files whose names match ``pattern`` (links left out), sorted."""
        if not self.folder.is_dir():
            return []
        found = (p.name for p in self.folder.iterdir() if pattern.match(p.name) and not p.is_symlink())
        return sorted(found, reverse=newest_first)

    def path(self, name: str, pattern: re.Pattern = RECORDING_NAME) -> Path:
        """The file ``name`` inside the folder. ValueError for a name that is not one (a path,
        another suffix), NotFoundError if there is no such plain file inside the folder."""
        if not isinstance(name, str) or not pattern.match(name) or ".." in name:
            raise ValueError(f"{name!r}: a recording name is letters, digits, '.', '_' or '-' with its suffix")
        folder = self.folder.resolve()
        path = folder / name
        if path.is_symlink() or not path.is_file() or path.resolve().parent != folder:
            raise NotFoundError(f"no recording {name!r}")
        return path

    _upload_lock = threading.Lock()

    def save_upload(self, name: str, data: bytes) -> str:
        """Keep an uploaded recording under a safe name (never over an existing file), if it
        reads as one: an interchange CSV the diagnosis can load, or an MCAP recording.
        Returns the name it got; ValueError or DataError say why not, and leave nothing."""
        kept = safe_upload_name(name)
        if len(data) > UPLOAD_MAX_BYTES:
            raise ValueError(f"{name}: {len(data) / 1e6:.1f} MB, more than {UPLOAD_MAX_BYTES / 1e6:.0f} MB")
        if not data:
            raise ValueError(f"{name}: the file is empty")
        self.folder.mkdir(parents=True, exist_ok=True)
        stem, suffix = kept.rsplit(".", 1)
        tmp = self.folder / f".upload-{threading.get_ident()}-{time.monotonic_ns()}.{suffix}"
        try:
            tmp.write_bytes(data)
            if suffix != "mcap":
                from stribeck.core.diagnosis.data import load

                load(tmp)  # refuse what the diagnosis could not read
            else:
                from stribeck.core.recording.mcap_read import read_recording

                read_recording(tmp)
            with self._upload_lock:
                path, k = self.folder / kept, 1
                while path.exists() or path.is_symlink():
                    path, k = self.folder / f"{stem}-{k}.{suffix}", k + 1
                tmp.rename(path)
        except UnicodeDecodeError as exc:
            raise DataError(f"{name}: not a text CSV ({exc.reason})") from None
        except OSError as exc:
            raise DataError(f"{name}: {exc.strerror or exc}") from None
        finally:
            tmp.unlink(missing_ok=True)
        return path.name

    def delete(self, name: str) -> None:
        self.path(name).unlink()

    def export(self, name: str, fmt: str) -> bytes:
        """The recording ``name`` as a file of ``fmt`` (EXPORT_FORMATS; DataError if it does not read)."""
        from stribeck.core.recording.export import export_bytes

        return export_bytes(self.path(name), fmt)
