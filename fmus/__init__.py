"""The three FMUs of the miniVS AMB rig: rotor, amplifier/sensor cabinet, digital controller.

Each subpackage holds a plain model class (``model.py``, no FMI in it) and a thin
pythonfmu slave (``fmu.py``).  ``fmus.rig`` is the one source of rig parameters and
``fmus.build`` turns the sources into FMUs.  This package is also shipped, under a
unique name per FMU, inside every FMU: keep it free of imports beyond numpy.
"""
