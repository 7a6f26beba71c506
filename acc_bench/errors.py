"""One error family for acc-bench and the CLI's exit statuses.

Every error a user can meet is an :class:`AccBenchError`; each member also subclasses the
built-in exception that describes it (``ValueError``, ``OSError``, ...), so library callers can
catch either.  The CLI turns an ``AccBenchError`` into one line on stderr and the member's
:attr:`exit_status`.
"""

from __future__ import annotations

import enum


class ExitStatus(enum.IntEnum):
    """Process exit codes of the ``acc-bench`` command."""

    OK = 0
    ERROR = 1
    USAGE = 2  # typer/click's own code for bad command-line usage
    BAD_INPUT = 3  # protocol, run file or data the command cannot use
    UNSTABLE = 4  # a design or closed loop refused as unstable
    HARDWARE = 5  # a device, backend or optional library is missing or failed
    ABORTED = 130  # SIGINT (128 + 2), the shell's convention


class AccBenchError(Exception):
    """Base of every acc-bench error."""

    exit_status: ExitStatus = ExitStatus.ERROR


class ProtocolError(AccBenchError, ValueError):
    """A protocol file is malformed, has an unknown or missing key, or a bad value."""

    exit_status = ExitStatus.BAD_INPUT


class RunFileError(AccBenchError, OSError):
    """A run file is missing, not HDF5, of another schema or version, or lacks a stage."""

    exit_status = ExitStatus.BAD_INPUT


class DataError(AccBenchError, ValueError):
    """Recorded or supplied data cannot be used (NaN, clipped, too short, wrong shape)."""

    exit_status = ExitStatus.BAD_INPUT


class DesignError(AccBenchError, ValueError):
    """A controller design is impossible or refused (non-physical plant, singular weights)."""

    exit_status = ExitStatus.BAD_INPUT


class UnstableError(DesignError):
    """A design or closed loop is unstable or marginal."""

    exit_status = ExitStatus.UNSTABLE


class BackendError(AccBenchError, RuntimeError):
    """A DAQ backend, device or optional library is missing or failed."""

    exit_status = ExitStatus.HARDWARE


class AbortedError(AccBenchError, RuntimeError):
    """An acquisition was aborted (Ctrl-C, SIGTERM, watchdog, packet loss threshold)."""

    exit_status = ExitStatus.ABORTED
