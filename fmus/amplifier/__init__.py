"""Amplifier/sensor cabinet (MECOS MBE8/50): current amplifiers, eddy-current sensors, A/D."""
