"""Fixed-step co-simulation of the AMB rig FMUs with fmpy: system, algorithm, recorder, scenarios."""
