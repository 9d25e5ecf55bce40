"""`pip wheel .` gives a wheel that installs and runs in a fresh virtual environment."""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_wheel_installs_and_imports_in_fresh_venv(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "-w",
            str(wheels),
            f"-Cbuild-dir={tmp_path / 'build'}",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    (wheel,) = wheels.glob("gpsafe-*.whl")

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    install = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", str(wheel)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert install.returncode == 0, install.stderr[-3000:]
    script = (
        "import numpy as np, gpsafe, gpsafe._core\n"
        "from gpsafe.learning import GaussianProcess\n"
        "X = np.linspace(0, 1, 20)[:, None]; y = np.sin(6 * X[:, 0])\n"
        "m, s = GaussianProcess(length_scale=0.2, noise_std=0.01).fit(X, y).predict([[0.5]], return_std=True)\n"
        "assert abs(m[0] - np.sin(3)) < 1e-2 and s[0] < 0.05, (m, s)\n"
        "from gpsafe.control.program.conic import ipm_core_source\n"  # the conic solver's C is shipped
        "src = ipm_core_source()\n"
        "assert 'gpsafe_ipm_solve' in src and '#include \"conic_ipm.h\"' not in src\n"
        "print(gpsafe.__file__)\n"
    )
    run = subprocess.run(
        [str(py), "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path, check=False
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert str(env_dir) in run.stdout  # imported from the venv, not from the source tree
