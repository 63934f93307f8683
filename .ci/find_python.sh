#!/usr/bin/env bash
# Print the newest supported Python interpreter present (3.13, then 3.12), for `make` and CI.
# $PYTHON, when set, wins (it must still be >= 3.12). Candidates are run, not just found:
# pyenv shims exist for every installed version but fail for versions not selected.
set -u
ok() { "$1" -c 'import sys, venv; sys.exit(0 if sys.version_info >= (3, 12) else 1)' \
        >/dev/null 2>&1; }
if [ -n "${PYTHON:-}" ]; then
    if ok "$PYTHON"; then echo "$PYTHON"; exit 0; fi
    echo "find_python: PYTHON=$PYTHON is not a working Python >= 3.12" >&2; exit 1
fi
root=$(pyenv root 2>/dev/null || echo "$HOME/.pyenv")
for v in 3.13 3.12; do
    for cand in "python$v" $(ls -d "$root"/versions/"$v".*/bin/python 2>/dev/null | sort -V -r); do
        if ok "$cand"; then command -v "$cand" || echo "$cand"; exit 0; fi
    done
done
if ok python3; then command -v python3; exit 0; fi
echo "find_python: no Python >= 3.12 found (tried python3.13, python3.12, pyenv, python3);" \
     "install one or set PYTHON=/path/to/python3.12" >&2
exit 1
