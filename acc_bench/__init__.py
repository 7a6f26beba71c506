"""acc-bench: identify, synthesize and evaluate active composite vibration isolation."""

__version__ = "0.1.0"
