# Sourced by the .ci scripts: sets PY, the interpreter gpsafe is installed into.
#   $PYTHON if set; else python3, unless it is a distribution Python that refuses pip installs
#   (PEP 668 "externally managed", e.g. Debian's /usr/bin/python3): then a project venv .venv/.
if [[ -n "${PYTHON:-}" ]]; then
  PY=$PYTHON
else
  PY=python3
  managed=$($PY - <<'PYEOF'
import os, sys, sysconfig
in_venv = sys.prefix != sys.base_prefix
marker = os.path.join(sysconfig.get_paths()["stdlib"], "EXTERNALLY-MANAGED")
print(int(os.path.exists(marker) and not in_venv))
PYEOF
)
  if [[ "$managed" == 1 ]]; then
    if [[ ! -x .venv/bin/python ]]; then
      echo "[setup] $($PY -c 'import sys; print(sys.executable)') is externally managed: creating .venv"
      if ! $PY -m venv .venv 2>/dev/null; then
        SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO=sudo
        $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-venv >/dev/null
        $PY -m venv .venv
      fi
    fi
    PY=.venv/bin/python
  fi
fi
export PYTHON=$PY
