"""Write a Rerun recording to a ``.rrd`` atomically (temporary name, then rename)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import rerun as rr

from toolkit.atomic import atomic_path
from toolkit.errors import ToolkitError


@contextlib.contextmanager
def rrd_recording(path: Path, recording_id: str) -> Iterator[rr.RecordingStream]:
    """A ``RecordingStream`` (application ``toolkit``) saving to ``path``, finalized on exit.

    The stream writes to a temporary file that replaces ``path`` only once the
    SDK has written the footer, so an error or Ctrl-C leaves no partial
    ``.rrd``. Unwritable paths raise one-line :class:`ToolkitError`.
    """
    path = Path(path)  # a missing parent directory is created, as for every other output
    # the default properties carry the wall-clock start time: leave them out for determinism
    rec = rr.RecordingStream("toolkit", recording_id=recording_id, send_properties=False)
    with atomic_path(path) as tmp:
        try:
            rec.save(tmp)
        except Exception as err:  # the SDK reports an unwritable path as a generic error
            raise ToolkitError(
                f"{path}: cannot write ({err}); check the directory's permissions"
            ) from err
        yield rec
        rec.flush()
        rec.disconnect()  # finalizes the file sink (writes the footer) before the rename
        if not tmp.exists() or tmp.stat().st_size == 0:
            raise ToolkitError(
                f"{path}: the Rerun SDK wrote nothing; check free disk space and permissions"
            )
