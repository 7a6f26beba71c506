"""DAQ targets: the Backend protocol, the safety layer and the simulated bench.

Optional backends (``udp``, ``audio``, ``ni``) are imported lazily by :func:`open_backend`.
"""

from .base import (
    INPUTS,
    OUTPUTS,
    UNITS,
    Backend,
    Capabilities,
    Recording,
    open_backend,
    parse_backend_url,
)
from .safety import SafeBackend, SafetyLimits
from .sim import SensorConfig, SimBench, SimConfig

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "UNITS",
    "Backend",
    "Capabilities",
    "Recording",
    "SafeBackend",
    "SafetyLimits",
    "SensorConfig",
    "SimBench",
    "SimConfig",
    "open_backend",
    "parse_backend_url",
]
