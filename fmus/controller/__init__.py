"""FDC controller board (TMS320C25 DSP): sampled decentralised PID or a downloaded state-space controller."""
