"""A controller as a standalone C library: ``.c``/``.h``, no Python, no allocation after init.

:func:`export_c` writes, for a :class:`~gpsafe.deploy.plan.Deployment` named ``<name>``:

* ``gpsafe_<name>_casadi.c`` — the CasADi-generated step (barrier terms, filter data, the conic
  solver and its verification, the embedded GP posteriors);
* ``gpsafe_<name>.h`` / ``gpsafe_<name>.c`` — the documented API::

      size_t gpsafe_<name>_work_size(void);        /* bytes of the work area (also a macro) */
      int    gpsafe_<name>_init(void *work);       /* initial controller state */
      int    gpsafe_<name>_step(const double *x, const double *u_ref, double t,
                                double *u, int *status, void *work);
      void   gpsafe_<name>_detect(void *work, double t);   /* a fault detected at t */

  plus ``_compute``/``_commit`` (the step in two halves: an FMU computes its outputs from its
  inputs and commits the controller state at the communication point), the diagnostics and the
  names of the diagnostics, the state and the statuses;
* ``CMakeLists.txt`` and ``Makefile`` building the static library ``libgpsafe_<name>.a``, and
  with ``example=`` a ``main.c`` running a closed loop on the nominal model (explicit Euler).

The work area is caller-owned memory aligned for ``double`` (``malloc`` or a ``double`` array of
``GPSAFE_<NAME>_WORK_BYTES``): the step writes only there and into ``u``/``status``, so one area
per controller instance, any number of instances, and a copy of the area is a copy of the
controller's state (what an FMU's ``fmi2GetFMUstate`` takes).
"""

from __future__ import annotations

import os
import re
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe import _cc
from gpsafe._interrupt import interrupt_safe
from gpsafe.deploy.plan import Deployment, deployment
from gpsafe.status import Status

__all__ = ["ERRORS", "export_c", "library_sources"]

#: return codes of ``_step``/``_compute`` other than 0 (success)
ERRORS = {
    1: "the generated step failed (a GP posterior or the program was not finite)",
    2: "a non-finite state, reference input or time",
    3: "the step produced a non-finite input or controller state",
}


def _c_string_list(items: Sequence[str]) -> str:
    for s in items:
        if '"' in s or "\\" in s or "\n" in s:
            raise ValueError(f"name {s!r} cannot be a C string literal")
    return "{" + ", ".join(f'"{s}"' for s in items) + "}" if items else "{0}"


def _c_doubles(values: Sequence[float]) -> str:
    vals = [repr(float(v)) for v in values]
    return "{" + ", ".join(vals) + "}" if vals else "{0.0}"


def _sizes(fn: ca.Function) -> dict[str, int]:
    return {"arg": fn.sz_arg(), "res": fn.sz_res(), "iw": fn.sz_iw(), "w": fn.sz_w()}


def _header(dep: Deployment) -> str:
    N, P = dep.name, f"GPSAFE_{dep.name.upper()}"
    sz = _sizes(dep.function)
    ns, nd = dep.n_state, len(dep.diagnostic_names)
    doubles = 3 * max(ns, 1) + 2 * dep.m + max(nd, 1) + sz["w"] + 1
    work_bytes = 8 * doubles + 8 * (sz["iw"] + 1)
    statuses = "\n".join(f"  GPSAFE_STATUS_{s.name} = {int(s.code)}," for s in Status)
    return f"""/* {N}: the gpsafe controller '{dep.controller.method}' as standalone C (gpsafe.deploy.export_c).

   One control step: u = gpsafe_{N}_step(x, u_ref, t) with the controller state in the work area.
   x: {dep.n} measured states ({", ".join(dep.state_names_x)}); u_ref, u: {dep.m} inputs ({", ".join(dep.input_names)});
   u_ref {"is the reference input" if dep.uses_u_ref else "is ignored (may be NULL): the controller's own reference is compiled in"}.
   Return 0, or an error code (1 step failed, 2 non-finite argument, 3 non-finite result): then
   u, status and the controller state are left unchanged. No allocation, no global state. */
#ifndef {P}_H
#define {P}_H
#include <stddef.h>
#ifdef __cplusplus
extern "C" {{
#endif

#define {P}_NX {dep.n}
#define {P}_NU {dep.m}
#define {P}_NS {ns}
#define {P}_ND {nd}
#define {P}_USES_U_REF {int(dep.uses_u_ref)}
#define {P}_USES_DETECTION {int(dep.uses_detection)}
#define {P}_FAULT_TIME_INDEX {dep.fault_time_index}
#define {P}_STATUS_INDEX {dep.status_index()}
#define {P}_WORK_BYTES {work_bytes}

#ifndef GPSAFE_STATUS_DEFINED
#define GPSAFE_STATUS_DEFINED
/* what produced the input of a step (gpsafe.Status codes) */
enum {{
{statuses}
}};
#endif

extern const char* const gpsafe_{N}_status_names[{len(Status)}];
extern const char* const gpsafe_{N}_diagnostic_names[{max(nd, 1)}];
extern const char* const gpsafe_{N}_state_names[{max(ns, 1)}];
extern const double gpsafe_{N}_s0[{max(ns, 1)}];

size_t gpsafe_{N}_work_size(void);
int gpsafe_{N}_init(void* work);
int gpsafe_{N}_step(const double* x, const double* u_ref, double t, double* u, int* status, void* work);
/* the step in two halves: compute (u, diagnostics, next state) without changing the state, then commit */
int gpsafe_{N}_compute(const double* x, const double* u_ref, double t, int detected, void* work);
void gpsafe_{N}_commit(void* work);
void gpsafe_{N}_detect(void* work, double t);
double* gpsafe_{N}_state(void* work);
const double* gpsafe_{N}_input(const void* work);
const double* gpsafe_{N}_diagnostics(const void* work);
int gpsafe_{N}_status(const void* work);

#ifdef __cplusplus
}}
#endif
#endif
"""


def _source(dep: Deployment) -> str:
    N, P = dep.name, f"GPSAFE_{dep.name.upper()}"
    sz = _sizes(dep.function)
    ns, nd = dep.n_state, len(dep.diagnostic_names)
    names = [s.value for s in Status]
    return f"""/* {N}: the API of gpsafe_{N}.h over the generated step gpsafe_{N}_casadi (see the header). */
#include <math.h>
#include <string.h>

#include "gpsafe_{N}.h"

#define casadi_real double
#define casadi_int long long int
int gpsafe_{N}_casadi(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);

#define NX {P}_NX
#define NU {P}_NU
#define NS {P}_NS
#define ND {P}_ND
#define NS1 (NS > 0 ? NS : 1)
#define ND1 (ND > 0 ? ND : 1)

typedef struct {{
  double s[NS1];      /* controller state (episode state: controller state, then settings) */
  double s_next[NS1]; /* the state after the computed step */
  double sk[NS1];     /* the state the step is computed from (with a detection applied) */
  double u[NU];
  double zero[NU];
  double diag[ND1];
  double w[{sz["w"] + 1}];
  casadi_int iw[{sz["iw"] + 1}];
}} work_t;

typedef char gpsafe_{N}_work_fits[(sizeof(work_t) <= {P}_WORK_BYTES) ? 1 : -1];

const char* const gpsafe_{N}_status_names[{len(Status)}] = {_c_string_list(names)};
const char* const gpsafe_{N}_diagnostic_names[{max(nd, 1)}] = {_c_string_list(dep.diagnostic_names)};
const char* const gpsafe_{N}_state_names[{max(ns, 1)}] = {_c_string_list(dep.state_names)};
const double gpsafe_{N}_s0[{max(ns, 1)}] = {_c_doubles(dep.s0)};

size_t gpsafe_{N}_work_size(void) {{ return sizeof(work_t); }}

int gpsafe_{N}_init(void* work) {{
  work_t* k = (work_t*)work;
  if (!k) return 2;
  memset(k, 0, sizeof(work_t));
  memcpy(k->s, gpsafe_{N}_s0, sizeof(double) * NS1);
  memcpy(k->s_next, k->s, sizeof(double) * NS1);
  return 0;
}}

int gpsafe_{N}_compute(const double* x, const double* u_ref, double t, int detected, void* work) {{
  work_t* k = (work_t*)work;
  const double* arg[{max(sz["arg"], 4)}];
  double* res[{max(sz["res"], 3)}];
  int i;
  if (!k || !x || !isfinite(t)) return 2;
  for (i = 0; i < NX; ++i)
    if (!isfinite(x[i])) return 2;
#if {P}_USES_U_REF
  if (!u_ref) return 2;
  for (i = 0; i < NU; ++i)
    if (!isfinite(u_ref[i])) return 2;
#else
  (void)u_ref;
#endif
  memcpy(k->sk, k->s, sizeof(double) * NS1);
  if (detected && t < k->sk[{P}_FAULT_TIME_INDEX]) k->sk[{P}_FAULT_TIME_INDEX] = t;
  arg[0] = x;
  arg[1] = {P}_USES_U_REF ? u_ref : k->zero;
  arg[2] = &t;
  arg[3] = k->sk;
  res[0] = k->u;
  res[1] = k->diag;
  res[2] = k->s_next;
  if (gpsafe_{N}_casadi(arg, res, k->iw, k->w, 0)) return 1;
  for (i = 0; i < NU; ++i)
    if (!isfinite(k->u[i])) return 3;
  for (i = 0; i < NS; ++i)
    if (!isfinite(k->s_next[i])) return 3;
  return 0;
}}

void gpsafe_{N}_commit(void* work) {{
  work_t* k = (work_t*)work;
  memcpy(k->s, k->s_next, sizeof(double) * NS1);
}}

int gpsafe_{N}_step(const double* x, const double* u_ref, double t, double* u, int* status, void* work) {{
  int rc = gpsafe_{N}_compute(x, u_ref, t, 0, work);
  if (rc) return rc;
  if (u) memcpy(u, ((work_t*)work)->u, sizeof(double) * NU);
  if (status) *status = gpsafe_{N}_status(work);
  gpsafe_{N}_commit(work);
  return 0;
}}

void gpsafe_{N}_detect(void* work, double t) {{
  work_t* k = (work_t*)work;
  if (k && isfinite(t) && t < k->s[{P}_FAULT_TIME_INDEX]) k->s[{P}_FAULT_TIME_INDEX] = t;
}}

double* gpsafe_{N}_state(void* work) {{ return ((work_t*)work)->s; }}
const double* gpsafe_{N}_input(const void* work) {{ return ((const work_t*)work)->u; }}
const double* gpsafe_{N}_diagnostics(const void* work) {{ return ((const work_t*)work)->diag; }}
int gpsafe_{N}_status(const void* work) {{
  double c = ((const work_t*)work)->diag[{P}_STATUS_INDEX];
  return isfinite(c) ? (int)c : -1;
}}
"""


def _build_files(dep: Deployment, example: bool) -> dict[str, str]:
    N = dep.name
    lib_src = [f"gpsafe_{N}.c", f"gpsafe_{N}_casadi.c"]
    cmake = f"""cmake_minimum_required(VERSION 3.10)
project(gpsafe_{N} C)
# generated by gpsafe.deploy.export_c: the controller '{dep.controller.method}' as a static library
add_library(gpsafe_{N} STATIC {" ".join(lib_src)})
target_include_directories(gpsafe_{N} PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})
target_compile_definitions(gpsafe_{N} PRIVATE CASADI_SYMBOL_EXPORT=)
find_library(M_LIB m)
if(M_LIB)
  target_link_libraries(gpsafe_{N} PUBLIC ${{M_LIB}})
endif()
"""
    make = f"""# generated by gpsafe.deploy.export_c: the controller '{dep.controller.method}' as a static library
CC ?= cc
CFLAGS ?= -O2
CPPFLAGS += -DCASADI_SYMBOL_EXPORT=
LIB = libgpsafe_{N}.a
OBJ = gpsafe_{N}.o gpsafe_{N}_casadi.o

all: $(LIB){" example" if example else ""}

$(LIB): $(OBJ)
\t$(AR) rcs $@ $(OBJ)

%.o: %.c gpsafe_{N}.h
\t$(CC) $(CPPFLAGS) $(CFLAGS) -c $< -o $@
"""
    if example:
        cmake += f"add_executable(example main.c)\ntarget_link_libraries(example gpsafe_{N})\n"
        make += "\nexample: main.o $(LIB)\n\t$(CC) $(CFLAGS) main.o $(LIB) -lm -o $@\n"
    make += "\nclean:\n\trm -f *.o $(LIB) example\n\n.PHONY: all clean\n"
    return {"CMakeLists.txt": cmake, "Makefile": make}


def _model_function(dep: Deployment) -> ca.Function:
    """``xdot = f(x) + g(x) u`` of the controller's nominal model at its default parameters."""
    sysm = dep.controller.system
    x, u = ca.SX.sym("x", dep.n), ca.SX.sym("u", dep.m)
    p = ca.DM(np.asarray(sysm.param_defaults, dtype=float).reshape(-1, 1))
    rhs = ca.Function("rhs", [sysm.x, sysm.u, sysm.p], [sysm.rhs()])
    return ca.Function(f"gpsafe_{dep.name}_model", [x, u], [ca.densify(rhs(x, u, p))], ["x", "u"], ["xdot"])


def _example_main(dep: Deployment, x0: Sequence[float], u_ref: Sequence[float], dt: float, steps: int) -> str:
    N, P = dep.name, f"GPSAFE_{dep.name.upper()}"
    return textwrap.dedent(
        f"""\
        /* Closed loop of the controller '{dep.controller.method}' on its nominal model, explicit Euler
           x <- x + dt (f(x) + g(x) u): {steps} steps of {dt!r} s from x0 with a constant u_ref.
           Prints each step's input and status, then the final state (%.17g: every digit). */
        #include <stdio.h>
        #include <stdlib.h>

        #include "gpsafe_{N}.h"

        #define casadi_real double
        #define casadi_int long long int
        int gpsafe_{N}_model(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);

        int main(void) {{
          double x[{P}_NX] = {_c_doubles(x0)};
          const double u_ref[{P}_NU] = {_c_doubles(u_ref)};
          double u[{P}_NU], xdot[{P}_NX], mw[64];
          casadi_int miw[64];
          int status, k, i, rc;
          void* work = malloc(gpsafe_{N}_work_size()); /* the only allocation */
          if (!work || gpsafe_{N}_init(work)) return 1;
          for (k = 0; k < {steps}; ++k) {{
            const double* arg[2] = {{x, u}};
            double* res[1] = {{xdot}};
            rc = gpsafe_{N}_step(x, u_ref, k * {dt!r}, u, &status, work);
            if (rc) {{
              fprintf(stderr, "step %d failed: %d\\n", k, rc);
              return 2;
            }}
            printf("step %d u", k);
            for (i = 0; i < {P}_NU; ++i) printf(" %.17g", u[i]);
            printf(" status %s\\n", gpsafe_{N}_status_names[status]);
            if (gpsafe_{N}_model(arg, res, miw, mw, 0)) return 3;
            for (i = 0; i < {P}_NX; ++i) x[i] = x[i] + {dt!r} * xdot[i];
          }}
          printf("final x");
          for (i = 0; i < {P}_NX; ++i) printf(" %.17g", x[i]);
          printf("\\n");
          free(work);
          return 0;
        }}
        """
    )


def library_sources(dep: Deployment, *, with_model: bool = False) -> dict[str, str]:
    """The library's files (name -> text) for a :class:`Deployment`."""
    fns = [dep.function]
    if with_model:
        fns.append(_model_function(dep))
    return {
        f"gpsafe_{dep.name}.h": _header(dep),
        f"gpsafe_{dep.name}.c": _source(dep),
        f"gpsafe_{dep.name}_casadi.c": _private_externals(
            _cc.casadi_source(fns, f"gpsafe_{dep.name}_casadi"), dep.name
        ),
    }


_EXTERNAL_SUFFIXES = ("", "_n_in", "_n_out", "_sparsity_in", "_sparsity_out", "_work")


def _private_externals(source: str, name: str) -> str:
    """The external functions in ``source`` (conic solver instances, GP posteriors: named by their
    shape or data, shared between controllers in the Python process) renamed ``gpsafe_<name>_…``,
    so several exported controllers link into one program."""
    syms = sorted(set(re.findall(r"\b(gpsafe_(?:ipm|gp)_[0-9a-f]{12})\(", source)))
    lines = [
        f"#define {s}{suf} gpsafe_{name}_{s[len('gpsafe_') :]}{suf}"
        for s in syms
        for suf in _EXTERNAL_SUFFIXES
    ]
    private = [
        f"#define CASADI_CODEGEN_PREFIX gpsafe_{name}_",
        f"#define CODEGEN_PREFIX gpsafe_{name}_",
        *lines,
    ]
    return (
        "/* CasADi's helpers and the externals private to this library */\n"
        + "\n".join(private)
        + "\n"
        + source
    )


@interrupt_safe  # CasADi code generation: a Ctrl-C there is never lost
def export_c(
    controller: Any,
    directory: str | os.PathLike[str],
    *,
    name: str | None = None,
    reference: str = "auto",
    example: dict[str, Any] | None = None,
) -> Path:
    """Write ``controller`` as a standalone C library into ``directory`` (see the module doc).

    ``example``: ``{"x0": [...], "u_ref": [...], "dt": 0.01, "steps": 600}`` adds ``main.c`` (a
    closed loop on the nominal model; ``make example``).  Returns the directory."""
    dep = (
        controller
        if isinstance(controller, Deployment)
        else deployment(controller, name, reference=reference)
    )
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise ValueError(f"directory {str(out)!r} exists and is not a directory")
    files = library_sources(dep, with_model=example is not None)
    if example is not None:
        unknown = set(example) - {"x0", "u_ref", "dt", "steps"}
        if unknown:
            raise ValueError(f"example: unknown key(s) {sorted(unknown)} (x0, u_ref, dt, steps)")
        x0 = np.asarray(example.get("x0", np.zeros(dep.n)), dtype=float).reshape(-1)
        ur = np.asarray(example.get("u_ref", np.zeros(dep.m)), dtype=float).reshape(-1)
        dt, steps = float(example.get("dt", 0.01)), int(example.get("steps", 100))
        if x0.size != dep.n or ur.size != dep.m or not (np.isfinite(x0).all() and np.isfinite(ur).all()):
            raise ValueError(f"example: x0 needs {dep.n} and u_ref {dep.m} finite values")
        if not (np.isfinite(dt) and dt > 0 and steps >= 0):
            raise ValueError(f"example: need dt > 0 and steps >= 0, got dt={dt}, steps={steps}")
        files["main.c"] = _example_main(dep, x0, ur, dt, steps)
    files.update(_build_files(dep, example is not None))
    out.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (out / fname).write_text(text, encoding="utf-8")
    return out
