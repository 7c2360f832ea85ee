#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment and install fadnet-nas into it.
#
# torch is installed only when the environment cannot import it yet, and then as the pinned
# 2.13.0: on CPU-only machines with a local CPU wheel that is what pip picks, so no multi-GB
# CUDA build is downloaded. A GPU user keeps the torch they installed: create the venv with
# `python3 -m venv --system-site-packages .venv` first, or point VENV at an existing env.
set -euo pipefail
VENV=${VENV:-${1:-.venv}}
PYTHON=${PYTHON:-python3}
EXTRAS=${EXTRAS:-dev}

# pip's own failures still fail the script; only its "Location ... is ignored" lines are dropped
quiet_pip() { "$VENV/bin/python" -m pip --quiet "$@" 2> >(grep -v "^WARNING: Location" >&2); }

if [ ! -x "$VENV/bin/python" ]; then
    echo "bootstrap: creating $VENV" >&2
    "$PYTHON" -m venv "$VENV"
fi
if ! "$VENV/bin/python" -c "import torch" >/dev/null 2>&1; then
    echo "bootstrap: installing torch==2.13.0" >&2
    quiet_pip install "torch==2.13.0" numpy
fi
echo "bootstrap: installing fadnet-nas[$EXTRAS] (keeping torch $("$VENV/bin/python" -c 'import torch; print(torch.__version__)'))" >&2
quiet_pip install -e ".[$EXTRAS]"
"$VENV/bin/python" -c "import fadnet_nas, torch, fvcore, optuna, cv2" >/dev/null
touch "$VENV/.fadnet-installed"
