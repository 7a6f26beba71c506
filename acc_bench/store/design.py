"""Controller designs in a run file: ``/design/acc``.

Layout: the design's arrays (:meth:`acc_bench.synthesis.Design.to_arrays`) as nested groups,
each dataset with its units from :func:`~acc_bench.store.runfile.units_for`; attributes
``source``, ``fs_hz``, ``dt_s`` and ``summary`` (JSON, for a person reading the file).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from ..errors import RunFileError
from ..jsonable import plain
from ..synthesis import Design
from . import runfile as rf

#: The group the synthesize stage writes.
GROUP = "design/acc"


def write_design(f: Any, design: Design, *, source: str, summary: Mapping[str, Any], replace: bool) -> None:
    """Write ``design`` as ``/design/acc`` in an open transaction (an existing one needs ``replace``)."""
    if GROUP in f and not replace:
        raise RunFileError(f"{f.filename}: /{GROUP} exists; use --force to replace it")
    rf.write_tree(f, GROUP, design.to_arrays(), replace=replace,
                  attrs={"source": source, "fs_hz": design.fs_hz, "dt_s": design.dt_s,
                         "summary": json.dumps(plain(dict(summary)))})


def read_design(path: str | Path) -> Design:
    """The :class:`~acc_bench.synthesis.Design` stored in ``/design/acc``."""
    if not rf.has_group(path, GROUP):
        raise RunFileError(f"{path}: has no /{GROUP}; run `acc-bench synthesize` first")
    return Design.from_arrays(rf.read_tree(path, GROUP))


def has_design(path: str | Path) -> bool:
    return rf.has_group(path, GROUP)
