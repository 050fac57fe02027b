#!/usr/bin/env bash
# The wheel, as a new user gets it: built from this checkout, installed into a fresh venv outside
# it (no LOOPSIEVE_DATA, no repository on any path), and the commands of the README's quick start
# run there. `make test` runs it (so CI does).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/loopsieve-wheel.XXXXXX")
trap 'rm -rf "$work"' EXIT
unset LOOPSIEVE_DATA LOOPSIEVE_CACHE PYTHONPATH VIRTUAL_ENV
export XDG_CACHE_HOME="$work/xdg-cache"

step() { echo "--- wheel smoke: $*"; }

step "build"
(cd "$repo" && "$repo/.venv/bin/maturin" build --release -q -i "$repo/.venv/bin/python" --out "$work/dist")
wheel=$(ls "$work"/dist/loopsieve-*.whl)
python3 -m zipfile -l "$wheel" > "$work/listing.txt"  # (not piped into grep -q: pipefail + SIGPIPE)
grep -q "loopsieve/data/manhattan.g2o" "$work/listing.txt" || { echo "the wheel has no datasets"; exit 1; }
grep -q "LICENSE" "$work/listing.txt" || { echo "the wheel has no LICENSE"; exit 1; }

step "install into a fresh venv (runtime dependencies only)"
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install -q --disable-pip-version-check "$wheel"
ls="$work/venv/bin/loopsieve"
cd "$work"

step "the commands"
"$ls" --version
"$ls" datasets > datasets.txt && grep -q manhattan datasets.txt
"$ls" optimize manhattan -o m.g2o --json m.json --tum m.tum -q
"$ls" inject csail -o c.g2o --scheme mixed --outliers 30 --seed 1
"$ls" optimize c.g2o -m dcs --labels c.labels.json -q
"$ls" evaluate m.g2o --truth manhattan
"$work/venv/bin/python" - <<'PY'
import loopsieve as ls
g = ls.read("manhattan")
r = ls.optimize(g, "dcs")
assert r.converged and len(r.verdicts()) == g.num_loop_closures, r
print("python api:", g.num_poses, "poses,", r.method, r.termination)
PY
"$ls" bench --preset demo --seeds 1 --db d.sqlite --jobs 2 -q
set +e
"$ls" report d.sqlite -o report 2> report.err
code=$?
set -e
[ "$code" = 2 ] && grep -q "loopsieve\[plot\]" report.err || { cat report.err; echo "report without matplotlib: expected exit 2 and the install hint"; exit 1; }
[ ! -e report ] || { echo "a failed report left its folder"; exit 1; }

step "with the plot extra"
"$work/venv/bin/pip" install -q --disable-pip-version-check "$wheel[plot]"
"$ls" report d.sqlite -o report
test -s report/index.html
"$ls" plot csail -m dcs -o csail.png && test -s csail.png
step "ok"
