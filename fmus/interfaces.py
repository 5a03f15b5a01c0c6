"""The interface tables of the three FMUs, rendered as Markdown from the slaves' own rows.

``python -m fmus.interfaces`` prints them; README.md carries the output and a test keeps
the two in step.
"""
from __future__ import annotations

from .amplifier.fmu import AmplifierSlave
from .controller.fmu import ControllerSlave
from .rotor.fmu import RotorSlave

SLAVES = {"Rotor": RotorSlave, "Amplifier": AmplifierSlave, "Controller": ControllerSlave}


def rows(slave):
    """(name, causality, type, unit, start, description) for every variable of a slave class."""
    out = []
    for p in slave.parameters():
        out.append((p.name, "parameter", p.kind, p.unit, p.value, f"{p.description} ({p.origin})"))
    for v in slave.INPUTS:
        out.append((v.name, "input", v.kind, v.unit, v.start, v.description))
    for v in slave.OUTPUTS:
        dep = f" (direct feedthrough from {', '.join(v.depends_on)})" if v.depends_on else ""
        out.append((v.name, "output", v.kind, v.unit, "", v.description + dep))
    return out


def _fmt(value):
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str) and value == "":
        return ""
    return str(value)


def markdown(causalities=("parameter", "input", "output"), level="###") -> str:
    lines = []
    for ident, slave in SLAVES.items():
        lines.append(f"{level} {ident} (`{ident}.fmu`)\n")
        lines.append("| variable | causality | type | unit | start | description |")
        lines.append("|---|---|---|---|---|---|")
        for name, caus, kind, unit, start, desc in rows(slave):
            if caus not in causalities:
                continue
            desc = desc.replace("|", "\\|")
            lines.append(f"| `{name}` | {caus} | {kind} | {unit} | {_fmt(start)} | {desc} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    if "--io" in sys.argv:
        print(markdown(("input", "output"), level="####"))
    else:
        print(markdown())
