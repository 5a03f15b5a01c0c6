"""Rigid rotor of the miniVS AMB rig: plain model (model.py) and its FMU (fmu.py)."""
