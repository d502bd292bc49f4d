"""A capture's file is never left unreadable: :func:`salvage` keeps what a write error left
(in place: a full disk has no room for a copy), :func:`recover_left` rebuilds the file a dead
writer had open, and :func:`recover_partials` turns every ``*.mcap.part`` a crash left into a
readable ``*.mcap`` at the next start. Each result is marked as cut short in the file.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
from pathlib import Path

from stribeck.core.errors import DataError
from stribeck.core.recording.mcap_read import info as recording_info
from stribeck.core.recording.mcap_recover import close_in_place, recover
from stribeck.core.recording.mcap_write import TraceWriter
from stribeck.core.recording.names import PARTIAL_SUFFIX
from stribeck.server.messages import CaptureFailed

log = logging.getLogger("stribeck.capture")


def cause(exc: BaseException, folder: Path) -> str:
    """A write error as a user reads it."""
    where = f"{folder.name}/"
    no = getattr(exc, "errno", None)
    if no == errno.ENOSPC:
        return f"no space left on device in {where}"
    if no == errno.ENOENT:
        return f"the folder {where} was removed during the capture"
    if no == errno.EROFS:
        return f"the folder {where} is read-only"
    if no in (errno.EACCES, errno.EPERM):
        return f"no permission to write in {where}"
    return f"write error in {where}: {getattr(exc, 'strerror', None) or exc}"


def _copy_open_file(fd: int, to: Path) -> None:
    """Copy a file that is still open but whose folder was removed (Linux keeps its data
    while it is open, and /proc/self/fd reads it)."""
    to.parent.mkdir(parents=True, exist_ok=True)
    with open(f"/proc/self/fd/{fd}", "rb") as src, open(to, "wb") as dst:
        shutil.copyfileobj(src, dst)


def _finish_unlinked(w: TraceWriter, part: Path, why: str) -> bool:
    """The folder was removed: make it again and put the file there as ``part``, finished
    whole while it is still open (the open file still takes writes) if that works; True if
    it did."""
    try:
        w.mark_partial({"reason": why, "from": part.name})
        w.finish(close=False)
        complete = True
    except Exception:
        complete = False
    _copy_open_file(w.fd, part)
    return complete


def salvage(cid: int, w: TraceWriter, part: Path, final: Path, exc: BaseException) -> CaptureFailed:
    """After a write error in ``w`` (writing ``part``, to become ``final``): keep what the disk
    holds as a readable MCAP, in place (a full disk has no room for a copy), and say what was
    kept or what is left."""
    why = cause(exc, final.parent)
    made_again = False
    try:
        complete = False
        if not part.exists() and w.fd >= 0:
            complete = _finish_unlinked(w, part, why)
            made_again = True
        w.abandon()
        if not complete:
            close_in_place(part, {"reason": why, "from": part.name})
        os.replace(part, final)
        i = recording_info(final)
    except (OSError, DataError) as exc2:
        w.abandon()
        if part.exists():
            left = (
                f"{part.name} ({part.stat().st_size} bytes) as it was: {cause(exc2, final.parent)}; "
                "it is recovered at the next start"
            )
        else:
            left = f"nothing: {cause(exc2, final.parent)}"
        return CaptureFailed(cid, why, left=left, folder_made_again=made_again)
    return CaptureFailed(
        cid, why, final.name, kept_samples=i["samples"], kept_s=i["duration_s"], folder_made_again=made_again
    )


def recover_left(cid: int, part: Path, final: Path, why: str) -> CaptureFailed:
    """Recover the file a writer that died had open (``part``) into ``final``."""
    try:
        kept = recover(part, final)
        part.unlink()
        i = recording_info(final)
        return CaptureFailed(cid, why, final.name, kept_samples=kept, kept_s=i["duration_s"])
    except FileNotFoundError:
        return CaptureFailed(cid, why, left="nothing: no file was written yet")
    except Exception as exc:
        return CaptureFailed(cid, why, left=f"{part.name} as it was ({exc}): recovered at the next start")


def recover_partials(folder: Path) -> list[str]:
    """Turn every ``*.mcap.part`` left by a crash into a readable ``*.mcap`` (marked recovered)."""
    out = []
    for part in sorted(Path(folder).glob(f"*.mcap{PARTIAL_SUFFIX}")):
        final = part.with_name(part.name[: -len(PARTIAL_SUFFIX)])
        try:
            kept = recover(part, final)
            part.unlink()
            out.append(final.name)
            log.warning("recovered %s: %d samples", final.name, kept)
        except Exception:  # a file we cannot read at all stays where it is, for a human
            log.exception("could not recover %s", part)
    return out
