"""Exceptions of the orchestrator.

Two families, so that the command line can tell a user's mistake from a failed run:

* :class:`ConfigError` (a ``ValueError``): the system, a connection, a parameter,
  a scenario option or an FMU file is wrong.  Found before any result is written.
* :class:`SimulationError` (a ``RuntimeError``): an FMU call failed while the
  co-simulation was being initialised or stepped.  The message carries what the
  FMU logged through the fmi2 logger callback.
"""
from __future__ import annotations


class ConfigError(ValueError):
    """Bad input: names what was given and what was expected."""


class FmuLoadError(ConfigError):
    """An FMU file does not exist, is not an FMU, or is not an FMI 2.0 co-simulation FMU."""


class ConnectionCheckError(ConfigError):
    """A connection of the system is invalid (causality, type, unit, source count, name)."""


class SimulationError(RuntimeError):
    """An FMU call failed; ``instance``, ``call``, ``time`` and the FMU's ``log`` are attached."""

    def __init__(self, instance: str, call: str, time: float | None, log: list[str], during: str = "run"):
        self.instance, self.call, self.time, self.log, self.during = instance, call, time, list(log), during
        where = f" at t = {time:.6g} s" if time is not None else ""
        msg = f"{instance}: {call} failed{where}"
        if self.log:
            msg += ": " + " | ".join(" ".join(m.split()) for m in self.log[-3:])
        super().__init__(msg)
