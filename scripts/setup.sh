#!/usr/bin/env bash
# Create .venv (once) and install pug with the extras named in $1 (default: plot, so `pug plot` works).
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-plot}"
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
stamp=".venv/.installed${extras:+-$extras}"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip >/dev/null
  # the distribution was called "pug" before it took a name of its own: drop an old editable install
  .venv/bin/python -m pip uninstall --quiet --yes pug >/dev/null 2>&1 || true
  if [ -n "$extras" ]; then
    .venv/bin/python -m pip install --quiet -e ".[$extras]"
  else
    .venv/bin/python -m pip install --quiet -e .
  fi
  touch "$stamp"
fi
