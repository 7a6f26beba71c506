"""The door's last check: identify's drives built as identify builds them and held to the safety layer.

:mod:`acc_bench.protocol_limits` bounds what the numbers allow (an RMS amplitude below the RMS
limit, a peak amplitude below the volt limit); what the RMS-specified excitations really reach
depends on their random phases (a random-phase multisine's crest factor is 3-6, a Gaussian
record's peak grows with its length), so only the drive itself says whether the safety layer
will play it.  :func:`check_drives` builds the primary and secondary drives exactly as
:func:`acc_bench.stages.identify.run_identify` does (same generator, same seed, same tail period)
and passes them through :func:`acc_bench.daq.safety.apply_limits`, the check
:meth:`~acc_bench.daq.safety.SafeBackend.prepare` makes before it plays anything.  ``protocol
check`` and ``identify`` (before its run file is created) call it, so a protocol the check passes
is not refused half way through an acquisition.

The drives are built whole (their size is bounded by the door's record-memory check first).
"""

from __future__ import annotations

from ..daq.base import parse_backend_url
from ..daq.safety import apply_limits
from ..errors import DataError, ProtocolError
from ..protocol import Protocol
from .identify import IDENTIFY_DRIVES, build_excitation, excitation_rng, safety_limits, with_tail

__all__ = ["check_drives"]


def _check_sim_model(p: Protocol, where: str) -> None:
    """The simulated bench discretised at ``bench.fs_hz`` (as the sim backend does) must be finite:
    absurd corners, gains or damping (1e100 Hz, 1e308 N s/m) overflow the matrix exponential."""
    import warnings

    import numpy as np

    from ..bench import discrete_model

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        model = discrete_model(p.sim)
        finite = all(np.all(np.isfinite(np.asarray(m))) for m in (model.A, model.B, model.C, model.D))
    if not finite:
        raise ProtocolError(f"{where}: [sim]: the simulated bench has no finite discrete model at fs_hz = "
                            f"{p.bench.fs_hz:g} Hz (a value of sim.shaker, sim.truth or sim.higher_mode is "
                            "too large: its poles overflow)")


def check_drives(p: Protocol, where: str) -> None:
    """Raise a one-line :class:`ProtocolError` naming the table when identify's drive of it would be
    refused by the safety layer or cannot be built."""
    try:
        parse_backend_url(p.bench.daq)
    except ProtocolError as exc:
        raise ProtocolError(f"{where}: bench.daq: {exc}") from None
    if p.sim is not None:
        _check_sim_model(p, where)
    limits = safety_limits(p)
    fs = p.bench.fs_hz
    seed = p.sim.seed if p.sim else 0
    for i, (label, output) in enumerate(IDENTIFY_DRIVES):
        cfg = getattr(p.identify, label)
        what = f"identify.{label} ({cfg.kind}, amplitude_v = {cfg.amplitude_v:g} V)"
        try:
            sig = with_tail(build_excitation(cfg, fs, excitation_rng(seed, i)))
            apply_limits({output: sig}, limits, fs)
        except DataError as exc:
            msg = str(exc).removesuffix("; nothing was played")
            raise ProtocolError(f"{where}: {what}: {msg} (identify would refuse to play it)") from None
