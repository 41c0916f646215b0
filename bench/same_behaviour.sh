#!/usr/bin/env bash
# Behaviour unchanged across a refactor: the same map build and the same eval rows from two trees.
#
#   bench/same_behaviour.sh BEFORE_ROOT EXACT_MAP REAL_MAP [WORK]
#
# BEFORE_ROOT holds the old tree as BEFORE_ROOT/legnav (e.g. `git archive COMMIT | tar -x -C
# BEFORE_ROOT/legnav`); the new tree is the installed one. EXACT_MAP / REAL_MAP: NavWorld maps
# (e.g. from `legnav experiment paper --chains map [--realism real]`), evaluated by both trees.
set -euo pipefail
BEFORE=$1 EXACT_MAP=$2 REAL_MAP=$3 W=${4:-/tmp/same_behaviour}
mkdir -p "$W"
export LEGNAV_CACHE_DIR=$W/cache
[ -d "$W/human" ] || legnav sim demos -n 80 --steps 10 --seed 3 --realism real -o "$W/human" >/dev/null 2>&1
[ -d "$W/walks" ] || legnav sim walks -n 20 --seed 4 --realism real -o "$W/walks" >/dev/null 2>&1
for tree in before after; do
  if [ $tree = before ]; then export PYTHONPATH=$BEFORE; else unset PYTHONPATH; fi
  python -c "import legnav; print('$tree:', legnav.__file__)"
  [ -f "$W/$tree.map.npz" ] || python -m legnav map build "$W/human" --walks "$W/walks" -o "$W/$tree.map.npz" >/dev/null 2>&1
  python -m legnav eval --world navworld --policy "$EXACT_MAP" --distance 2,5 --episodes 12 --seed 1000 --no-record \
    -o "$W/ev_exact_$tree" >/dev/null 2>&1
  python -m legnav eval --world navworld --policy "$REAL_MAP" --realism real --distance 2 --episodes 12 --seed 1000 \
    --no-record -o "$W/ev_real_$tree" >/dev/null 2>&1
done
unset PYTHONPATH
W=$W python - <<'PY'
import json, os
import numpy as np
from legnav.learning.nav.place_map import PlaceMap

W = os.environ["W"]
a, b = np.load(f"{W}/before.map.npz"), np.load(f"{W}/after.map.npz")
arrays = [k for k in a.files if k != "meta"]
print("map arrays identical:", all(np.array_equal(a[k], b[k]) for k in arrays), f"({len(arrays)} arrays)")
ma, mb = PlaceMap.load(f"{W}/before.map.npz"), PlaceMap.load(f"{W}/after.map.npz")
print("map info identical:", ma.info == mb.info)


def rows(x):
    if isinstance(x, dict):
        return {k: rows(v) for k, v in x.items() if "latency" not in k and k not in ("wall_s", "output", "log", "strips")}
    return [rows(v) for v in x] if isinstance(x, list) else x


for ev in ("ev_exact", "ev_real"):
    ra, rb = (json.load(open(f"{W}/{ev}_{t}/report.json")) for t in ("before", "after"))
    print(f"{ev} report rows identical (timings and paths aside):", rows(ra) == rows(rb))
PY
