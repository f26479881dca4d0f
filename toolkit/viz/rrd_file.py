"""Write a Rerun recording to a ``.rrd`` atomically (temporary name, then rename)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import rerun as rr

from toolkit.atomic import atomic_path
from toolkit.errors import ToolkitError


@contextlib.contextmanager
def rrd_stream(
    target: Path, recording_id: str, *, shown_as: Path | None = None
) -> Iterator[rr.RecordingStream]:
    """A ``RecordingStream`` (application ``toolkit``) saving to ``target``, finalized on exit.

    ``shown_as`` is the path named in errors (the final name of a temporary ``target``).
    Unwritable paths raise one-line :class:`ToolkitError`.
    """
    shown = shown_as or target
    # the default properties carry the wall-clock start time: leave them out for determinism
    rec = rr.RecordingStream("toolkit", recording_id=recording_id, send_properties=False)
    try:
        rec.save(target)
    except Exception as err:  # the SDK reports an unwritable path as a generic error
        raise ToolkitError(
            f"{shown}: cannot write ({err}); check the directory's permissions"
        ) from err
    yield rec
    rec.flush()
    rec.disconnect()  # finalizes the file sink (writes the footer)
    if not target.exists() or target.stat().st_size == 0:
        raise ToolkitError(
            f"{shown}: the Rerun SDK wrote nothing; check free disk space and permissions"
        )


@contextlib.contextmanager
def rrd_recording(path: Path, recording_id: str) -> Iterator[rr.RecordingStream]:
    """A ``RecordingStream`` saving to ``path`` through a temporary file.

    The stream writes to a temporary file that replaces ``path`` only once the
    SDK has written the footer, so an error or Ctrl-C leaves no partial
    ``.rrd``. Unwritable paths raise one-line :class:`ToolkitError`.
    """
    path = Path(path)  # a missing parent directory is created, as for every other output
    with atomic_path(path) as tmp, rrd_stream(tmp, recording_id, shown_as=path) as rec:
        yield rec
