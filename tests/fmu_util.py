"""Small fmpy helpers for the tests: open an FMU with captured log messages, step it."""
from __future__ import annotations

from ctypes import byref

import fmpy
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks


class OpenFMU:
    """An instantiated co-simulation FMU whose log messages land in ``self.messages``."""

    def __init__(self, path, instance="inst", unzip_dir=None):
        self.md = fmpy.read_model_description(str(path))
        self.unzip_dir = unzip_dir or fmpy.extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages = []  # (status, text)

        def log(component, instance_name, status, category, message):
            self.messages.append((status, message.decode("utf-8", "replace")))

        self._cb_func = fmi2CallbackLoggerTYPE(log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._cb_func
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(self.callbacks))
        except Exception:  # pragma: no cover - older fmpy
            pass
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception as e:
            raise RuntimeError(f"instantiating {path} failed: {self.messages}") from e

    def init(self, params=None, t0=0.0):
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        for name, value in (params or {}).items():
            self.set(name, value)
        self.fmu.exitInitializationMode()
        return self

    def set(self, name, value):
        kind = self.vars[name].type
        vr = [self.vr[name]]
        if kind == "Real":
            self.fmu.setReal(vr, [float(value)])
        elif kind == "Integer":
            self.fmu.setInteger(vr, [int(value)])
        elif kind == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        else:
            self.fmu.setString(vr, [str(value)])

    def set_reals(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def get(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def errors(self):
        return [m for s, m in self.messages if s >= 3]

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()
