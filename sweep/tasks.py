"""What a Dask worker runs: a chunk of runs on one FMU instance. The .fmu arrives as bytes
(so workers on other machines need no shared file system) and is extracted once per worker
process."""

from __future__ import annotations

import atexit
import io
import os
import shutil
import tempfile
import zipfile

import fmpy

from . import fmu_run

# digest of the .fmu -> (extracted directory, model description), per worker process.
_unpacked: dict[str, tuple[str, object]] = {}


def _unpack(digest: str, fmu_bytes: bytes):
    if digest not in _unpacked:
        target = tempfile.mkdtemp(prefix="halfcar-sweep-")
        atexit.register(shutil.rmtree, target, True)
        with zipfile.ZipFile(io.BytesIO(fmu_bytes)) as z:
            z.extractall(target)
        _unpacked[digest] = (target, fmpy.read_model_description(target))
    return _unpacked[digest]


def run_chunk(digest: str, fmu_bytes: bytes, axes, chunk, stop_time: float, step: float):
    """[(i, metrics or None, error or None)] for the runs [(i, point), ...] of `chunk`."""
    unzipped, md = _unpack(digest, fmu_bytes)
    return fmu_run.run_chunk(unzipped, md, axes, chunk, stop_time, step,
                             name=f"dask_worker_{os.getpid()}")
