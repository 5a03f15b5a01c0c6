"""pythonfmu slave of the amplifier/sensor cabinet (model identifier ``Amplifier``)."""
from __future__ import annotations

from .. import rig
from .._fmi import AmbSlave, Var
from .model import AXES, AmplifierModel

_IN = tuple(Var(f"u_{a}", "DSP", f"D/A control value of axis {a} (12 bit, +-2048; current_per_unit A per unit)")
            for a in AXES) + tuple(Var(f"d_{a}", "m", f"rotor displacement at sensor plane {a}") for a in AXES)
_OUT = tuple(Var(f"i_{a}_{s}", "A", f"coil current of the {'positive' if s == 'p' else 'negative'}-side magnet of axis {a}")
             for a in AXES for s in ("p", "n")) + tuple(
    Var(f"s_{a}", "DSP", f"A/D value of the displacement sensor of axis {a} (122 nm per unit, 12 bit)",
        depends_on=(f"d_{a}",)) for a in AXES)


class AmplifierSlave(AmbSlave):
    """MBE8/50 cabinet: current-controlled amplifiers, coils, eddy-current sensors and A/D."""

    MODEL = AmplifierModel
    INPUTS = _IN
    OUTPUTS = _OUT

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = ("MECOS MBE8/50 cabinet of the miniVS AMB rig: 10 current-controlled PWM amplifier "
                            "channels (bias i0, differential control, 50 V slew limit, coil R-L) and 5 eddy-current "
                            "sensor channels with 12-bit A/D in DSP units")

    @classmethod
    def parameters(cls):
        return rig.amplifier_parameters(cls.parameter_set)

    def build_model(self):
        super().build_model()
        self._after_set()

    def _after_set(self):
        """The A/D values follow the displacement inputs at once (direct feedthrough)."""
        self.model.update_sensors(self.u)
