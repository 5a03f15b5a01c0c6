"""Build the foreign C controller FMU (tests/data/pid_controller) with gcc and fmpy's FMI 2.0 headers.

``build_c_controller(out_dir)`` compiles ``PIDController.c`` into
``binaries/linux64/PIDController.so`` and zips it with ``modelDescription.xml`` (and the
source under ``sources/``) into ``out_dir/PIDController.fmu``.  ``-ffp-contract=off`` keeps
gcc from fusing multiply-adds, so the C arithmetic is the same as the Python controller's.
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

DATA = Path(__file__).resolve().parent / "data" / "pid_controller"
MODEL_IDENTIFIER = "PIDController"


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_shared(sources, out: Path, include=(), extra=()) -> Path:
    """gcc a shared library; raises RuntimeError with gcc's messages on failure."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc is not installed")
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [gcc, "-shared", "-fPIC", "-O2", "-std=c99", "-D_GNU_SOURCE", "-ffp-contract=off", "-Wall", "-Werror",
           *[f"-I{i}" for i in include], *map(str, sources), "-o", str(out), "-lm", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stderr}")
    return out


def build_c_controller(out_dir: str | Path) -> Path:
    out_dir = Path(out_dir)
    stage = out_dir / "pid_controller_build"
    if stage.exists():
        shutil.rmtree(stage)
    so = compile_shared([DATA / "PIDController.c"], stage / "binaries" / "linux64" / f"{MODEL_IDENTIFIER}.so",
                        include=[fmi_headers()])
    fmu = out_dir / f"{MODEL_IDENTIFIER}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(DATA / "modelDescription.xml", "modelDescription.xml")
        z.write(so, f"binaries/linux64/{MODEL_IDENTIFIER}.so")
        z.write(DATA / "PIDController.c", "sources/PIDController.c")
    shutil.rmtree(stage)
    return fmu
