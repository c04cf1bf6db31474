#!/usr/bin/env bash
# Prove a plain (non-editable) install works: build the wheel, install it into an empty target
# folder and import it from there, outside the repository, resolving a model through the API.
set -euo pipefail
PY="${1:-.venv/bin/python}"
PY="$(cd "$(dirname "$PY")" && pwd)/$(basename "$PY")"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
# models/ subfolders are data, not packages: setuptools' "would be ignored" notes are expected.
if ! "$PY" -m pip wheel -q --no-deps --no-build-isolation . -w "$tmp/dist" >"$tmp/build.log" 2>&1; then
  cat "$tmp/build.log" >&2
  exit 1
fi
"$PY" -m pip install -q --no-deps --target "$tmp/site" "$tmp"/dist/fmgrasp-*.whl
cd "$tmp"
PYTHONPATH="$tmp/site" "$PY" - "$tmp/site" <<'PYEOF'
import sys
from pathlib import Path

site = Path(sys.argv[1]).resolve()
import correspondence
import fmgrasp_env
from fmgrasp_env.paths import models_dir

for mod in (fmgrasp_env, correspondence):
    assert Path(mod.__file__).resolve().is_relative_to(site), f"{mod.__name__} from {mod.__file__}"
root = models_dir().resolve()
assert root.is_relative_to(site), f"models resolved to {root}, not inside the wheel install"
xml = sorted(root.rglob("*.xml"))
objs = sorted(root.rglob("*.obj"))
print(f"wheel check: ok ({len(xml)} MJCF files, {len(objs)} OBJ files under {root.relative_to(site)})")
PYEOF
