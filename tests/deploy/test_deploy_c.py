"""The standalone C library (gpsafe.deploy.export_c): compiled with the system C compiler, compared
with the Python filter (README cart, to 1e-12), and the embedded GP posterior against the C++ core."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.control import make
from gpsafe.deploy import deployment, export_c
from gpsafe.deploy._gp import MAX_POINTS, gp_posterior_function, native_core
from gpsafe.learning import CompoundGP, GaussianProcess

pytestmark = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler"
)


def _cart():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    cart = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))
    return cart, x


def _readme_loop(safe, steps=600):
    """README.md 'A first filter', recording every input."""
    state, us, statuses = [0.0, 0.0], [], []
    for _ in range(steps):
        u_safe = safe(state, u_ref=[2.0])
        us.append(float(u_safe[0]))
        statuses.append(safe.info()["status"])
        state = [state[0] + 0.01 * state[1], state[1] + 0.01 * u_safe[0]]
    return np.array(us), statuses, np.array(state)


def test_readme_cart_example_prints_the_python_numbers(tmp_path):
    cart, x = _cart()
    safe = safety_filter(cart, h=5.0 - x[0])
    out = export_c(
        safe, tmp_path / "cart", name="cart", example={"x0": [0, 0], "u_ref": [2.0], "dt": 0.01, "steps": 600}
    )
    for f in (
        "gpsafe_cart.h",
        "gpsafe_cart.c",
        "gpsafe_cart_casadi.c",
        "CMakeLists.txt",
        "Makefile",
        "main.c",
    ):
        assert (out / f).is_file()
    build = subprocess.run(["make", "-s", "-C", str(out), "example"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(out / "example")], capture_output=True, text=True, check=True)
    lines = run.stdout.splitlines()
    assert len(lines) == 601
    c_u = np.array([float(ln.split()[3]) for ln in lines[:-1]])
    c_status = [ln.split()[5] for ln in lines[:-1]]
    c_x = np.array([float(v) for v in lines[-1].split()[2:]])
    py_u, py_status, py_x = _readme_loop(safe)
    assert np.abs(c_u - py_u).max() <= 1e-12 * 2.0  # relative to the input bound
    assert np.abs(c_x - py_x).max() <= 1e-12 * max(1.0, np.abs(py_x).max())
    assert c_status == py_status
    assert np.ptp(py_u) > 1.0  # the filter intervened (the loop is not trivially u = u_ref)
    assert 0.0 <= 5.0 - py_x[0] < 0.2  # and stopped at the wall
    if shutil.which("cmake"):  # the generated CMakeLists.txt builds the same program
        b = tmp_path / "cmake-build"
        subprocess.run(["cmake", "-S", str(out), "-B", str(b)], check=True, capture_output=True)
        subprocess.run(["cmake", "--build", str(b)], check=True, capture_output=True)
        assert subprocess.run([str(b / "example")], capture_output=True, text=True).stdout == run.stdout


def _shared(dep, tmp_path):
    """The library as a shared object, loaded with ctypes (the test's way in; users link it)."""
    src = tmp_path / "lib"
    export_c(dep, src)
    so = tmp_path / "lib.so"
    cc = shutil.which("cc") or shutil.which("gcc")
    files = [str(src / f"gpsafe_{dep.name}.c"), str(src / f"gpsafe_{dep.name}_casadi.c")]
    subprocess.run(
        [cc, "-O2", "-shared", "-fPIC", "-DCASADI_SYMBOL_EXPORT=", *files, "-o", str(so), "-lm"], check=True
    )
    lib = ctypes.CDLL(str(so))
    lib[f"gpsafe_{dep.name}_work_size"].restype = ctypes.c_size_t
    return lib


def _call_step(lib, name, work, x, u_ref, t):
    P = ctypes.POINTER(ctypes.c_double)
    xa = (ctypes.c_double * len(x))(*x)
    ra = (ctypes.c_double * len(u_ref))(*u_ref)
    u = (ctypes.c_double * len(u_ref))(*([123.0] * len(u_ref)))
    st = ctypes.c_int(-7)
    fn = lib[f"gpsafe_{name}_step"]
    fn.argtypes = [P, P, ctypes.c_double, P, ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
    rc = fn(xa, ra, t, u, ctypes.byref(st), work)
    return rc, np.array(list(u)), st.value


def test_step_errors_are_codes_and_change_nothing(tmp_path):
    cart, x = _cart()
    dep = deployment(safety_filter(cart, h=5.0 - x[0]), "cart2")
    lib = _shared(dep, tmp_path)
    work = ctypes.create_string_buffer(lib.gpsafe_cart2_work_size())
    assert lib.gpsafe_cart2_init(work) == 0
    before = work.raw
    assert _call_step(lib, "cart2", work, [np.nan, 0.0], [2.0], 0.0) == (2, np.array([123.0]), -7)
    assert _call_step(lib, "cart2", work, [0.0, 0.0], [np.inf], 0.0)[0] == 2
    assert _call_step(lib, "cart2", work, [0.0, 0.0], [1.0], np.nan)[0] == 2
    assert work.raw == before
    rc, u, st = _call_step(lib, "cart2", work, [4.9, 1.0], [2.0], 0.0)
    assert rc == 0 and st == 0 and u[0] < 0.0  # brakes before the wall


def _gp_data(rng, n=25):
    X = rng.uniform(-3, 3, size=(n, 2))
    return X, np.sin(X[:, 0]) + 0.1 * X[:, 1]


@pytest.mark.parametrize("kind", ["gp", "compound"])
def test_embedded_gp_posterior_equals_the_core(kind):
    rng = np.random.default_rng(1)
    X, y = _gp_data(rng)
    if kind == "gp":
        model = GaussianProcess(length_scale=[1.5, 2.0], signal_std=1.2, noise_std=1e-2).fit(X, y)
    else:
        U = rng.uniform(-1, 1, size=(len(X), 1))
        model = CompoundGP(n_inputs=1, noise_std=1e-2).fit(
            X, U, y + U[:, 0] * np.cos(X[:, 1]), optimize=False
        )
    core = native_core(model)
    fn = gp_posterior_function(core)
    P = core.n_parts
    for q in rng.uniform(-4, 4, size=(20, 2)):
        g = np.asarray(fn(q), dtype=float).ravel()
        mean, cov = core.parts_posterior(q)
        scale = core.parts[0].signal_std ** 2
        assert np.abs(g[:P] - mean).max() <= 1e-12 * max(1.0, np.abs(y).max())
        assert np.abs(g[P:] - np.asarray(cov).reshape(-1, order="F")).max() <= 1e-12 * scale


def test_refusals_name_the_reason():
    from sklearn.gaussian_process import GaussianProcessRegressor

    cart, x = _cart()
    rng = np.random.default_rng(0)
    X, y = _gp_data(rng, 10)
    sk = safety_filter(
        cart, h=5.0 - x[0], method="gp-hocbf", psi=2.0, gp=GaussianProcessRegressor().fit(X, y)
    )
    with pytest.raises(TypeError, match=r"GaussianProcessRegressor.*no C\+\+ core"):
        deployment(sk)
    with pytest.raises(ValueError, match="C identifier"):
        deployment(safety_filter(cart, h=5.0 - x[0]), "not valid")
    with pytest.raises(ValueError, match="reference must be"):
        deployment(safety_filter(cart, h=5.0 - x[0]), reference="both")
    with pytest.raises(TypeError, match="SafeController"):
        deployment(object())
    gp = GaussianProcess(length_scale=[1.0, 1.0], noise_std=0.1).fit(X, y)
    online = make("gp-hocbf-no-ft", cart, 5.0 - x[0], gp=gp, psi=2.0, alphas=[1.0, 1.0], online=True)
    with pytest.raises(TypeError, match="learns online"):
        deployment(online)
    Xb = rng.uniform(-3, 3, size=(MAX_POINTS + 1, 2))
    big = GaussianProcess(length_scale=[1.0, 1.0], noise_std=0.1).fit(Xb, np.sin(Xb[:, 0]))
    with pytest.raises(ValueError, match=f"{MAX_POINTS + 1} training points"):
        deployment(safety_filter(cart, h=5.0 - x[0], method="gp-hocbf", psi=2.0, gp=big))


def test_two_controllers_link_into_one_program(tmp_path):
    """Two filters of one program shape share the solver instance in Python; their libraries rename
    it privately, so both link into one object (and each gives its own answer)."""
    cart, x = _cart()
    a = deployment(safety_filter(cart, h=5.0 - x[0]), "wall_a")
    b = deployment(safety_filter(cart, h=3.0 - x[0]), "wall_b")
    export_c(a, tmp_path / "a")
    export_c(b, tmp_path / "b")
    cc = shutil.which("cc") or shutil.which("gcc")
    files = [
        str(tmp_path / d / f"gpsafe_{n}{s}.c")
        for d, n in (("a", "wall_a"), ("b", "wall_b"))
        for s in ("", "_casadi")
    ]
    so = tmp_path / "both.so"
    build = subprocess.run(
        [cc, "-O1", "-shared", "-fPIC", "-DCASADI_SYMBOL_EXPORT=", *files, "-o", str(so), "-lm"],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    lib = ctypes.CDLL(str(so))
    outs = []
    for name in ("wall_a", "wall_b"):
        lib[f"gpsafe_{name}_work_size"].restype = ctypes.c_size_t
        work = ctypes.create_string_buffer(lib[f"gpsafe_{name}_work_size"]())
        assert lib[f"gpsafe_{name}_init"](work) == 0
        outs.append(_call_step(lib, name, work, [2.5, 1.0], [2.0], 0.0))
    ua, ub = outs[0][1][0], outs[1][1][0]
    assert ua == pytest.approx(a.evaluate([2.5, 1.0], [2.0], 0.0, a.s0)[0][0], abs=1e-12)
    assert ub == pytest.approx(b.evaluate([2.5, 1.0], [2.0], 0.0, b.s0)[0][0], abs=1e-12)
    assert ub < ua  # the nearer wall brakes harder


def test_the_deploy_example_runs_and_agrees(tmp_path):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "deploy_cart.py"
    spec = importlib.util.spec_from_file_location("gpsafe_example_deploy_cart", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    res = module.main(tmp_path, t_final=3.0)
    assert res["fmu_gap"] <= 1e-9 * 5.0 and res["c_gap"] <= 1e-12 * 2.0
    assert res["cosim"]["x"][:, 0].max() <= 5.0
