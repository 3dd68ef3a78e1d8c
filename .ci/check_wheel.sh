#!/usr/bin/env bash
# CI: the release a user installs works. Builds the wheel from a clean copy of the checkout
# (tracked files plus untracked-but-not-ignored ones: what a clone holds, no .venv, no build
# debris, no compiled extension), installs it NOT editable into a fresh venv pinned with
# constraints.txt, and runs the commands from an unrelated folder, checking exit codes and
# output. 3-5 minutes on the shared 2-core machine: about 2 of them the venv install and up to
# 2 the removal of the venv (torch) afterwards; the commands take under a minute.
#
#   .ci/check_wheel.sh            (PYTHON=python3.11 to choose the interpreter)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PYTHON=${PYTHON:-python3}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/busuq-wheel.XXXXXX")
trap 'printf "\n== [%3d s] removing %s\n" "$SECONDS" "$TMP"; rm -rf "$TMP"' EXIT
export MUJOCO_GL=${MUJOCO_GL:-egl}
unset PYTHONPATH

step() { printf '\n== [%3d s] %s\n' "$SECONDS" "$*"; }
fail() { printf 'check_wheel: FAILED: %s\n' "$*" >&2; exit 1; }

step "clean copy of the checkout"
mkdir -p "$TMP/src"
git ls-files -z --cached --others --exclude-standard |
  while IFS= read -r -d '' f; do [ -f "$f" ] && printf '%s\0' "$f"; done |
  tar --null -T - -cf - | tar -xf - -C "$TMP/src"
[ ! -e "$TMP/src/.venv" ] && ! ls "$TMP"/src/envs/*.so >/dev/null 2>&1 ||
  fail "the copy holds build output"

step "build the wheel (pip's isolated build, as 'pip install .' does)"
"$PYTHON" -m pip wheel -q --no-deps -c constraints.txt -w "$TMP/dist" "$TMP/src"
WHEEL=$(ls "$TMP"/dist/busuq-*.whl)
echo "$WHEEL"

step "install it, not editable, into a fresh venv (constraints.txt: torch 2.13.0 CPU)"
"$PYTHON" -m venv "$TMP/venv"
VPY=$TMP/venv/bin/python
BUSUQ=$TMP/venv/bin/busuq
"$VPY" -m pip install -q -c constraints.txt "$WHEEL"

WORK=$(mktemp -d "$TMP/work.XXXXXX")  # unrelated folder: nothing of the checkout in reach
cd "$WORK"

# run NAME CMD...: the command must exit 0; its stdout goes to NAME.out, stderr to NAME.err
run() {
  local name=$1
  shift
  printf '$ %s\n' "$*"
  local rc=0
  timeout 600 "$@" >"$name.out" 2>"$name.err" || rc=$?
  [ "$rc" -eq 0 ] || { cat "$name.err" >&2; fail "$name: exit code $rc"; }
}
# jcheck NAME PYTHON-EXPRESSION: NAME.out is one JSON object d for which the expression holds
jcheck() {
  "$VPY" - "$1.out" "$2" <<'EOF' || fail "$1: output check '$2'"
import json, sys
d = json.load(open(sys.argv[1]))
if not eval("(" + sys.argv[2] + ")", {"d": d, "abs": abs, "len": len, "set": set,
                                      "max": max}):
    print(json.dumps(d)[:2000], file=sys.stderr)
    sys.exit(1)
EOF
}

step "the installed package, not the checkout"
"$VPY" - "$TMP/venv" <<'EOF' || fail "busuq is not imported from the venv"
import pathlib, sys
import busuq, busuq.commands, busuq.envs._airspring, busuq.envs._episode, busuq.assets
venv = pathlib.Path(sys.argv[1]).resolve()
for mod in (busuq, busuq.commands, busuq.envs._airspring, busuq.envs._episode,
            busuq.assets):
    path = pathlib.Path(mod.__file__).resolve()
    assert venv in path.parents and "site-packages" in path.parts, path
print("imported from", pathlib.Path(busuq.__file__).parent)
EOF

step "commands"
run version "$BUSUQ" --version
expected="busuq $("$VPY" -c 'import importlib.metadata as m; print(m.version("busuq"))')"
[ "$(cat version.out)" = "$expected" ] || fail "--version printed '$(cat version.out)'"

run model "$BUSUQ" model --mass-kg 15742 --json
jcheck model 'd["mass_kg"] == 15742 and len(d["modes"]) == 7 and "bounce" in
  [m["name"] for m in d["modes"]] and d["static"]["front"]["pressure_pa"] > 1e5'

run simulate "$BUSUQ" simulate --mass-kg 15742 --road sine --amplitude-m 0.05 \
  --frequency-hz 1 --duration-s 2 --out run.csv --plot run.png --json
jcheck simulate 'set(d["max_abs"]) == {"cg_accel_mps2", "deflection_m", "wheel_load_n"}
  and d["max_abs"]["cg_accel_mps2"] > 1'
[ "$(wc -l <run.csv)" -eq 2002 ] && [ -s run.png ] || fail "simulate: run.csv / run.png"

run uq "$BUSUQ" uq run --dist real --method pce --samples 5 --duration-s 2 --no-progress --json
jcheck uq 'd["pce"]["n_fit_evaluations"] == 5 and d["pce"]["degree"] == 4 and
  d["n_evaluations"] == 5 + d["pce"]["n_validation"] and d["pce"]["n_validation"] == 20 and
  set(d["pce"]["validation_error"]) == {"cg_accel_mps2", "deflection_m", "wheel_load_n"}
  and max(d["pce"]["validation_error"].values()) < 1e-2
  and d["responses"]["cg_accel_mps2"]["max_abs_mean"] > 1'

run evaluate "$BUSUQ" evaluate --policy default --episodes 2 --duration-s 2 --json
jcheck evaluate 'd["policy"] == "default" and d["episodes"] == 2 and
  d["metrics"]["wk_accel_rms_mps2"] > 0 and d["relative_to_passive"]["wk_accel_rms_mps2"] < 0'

run estimate_logs "$BUSUQ" estimate simulate --out logs --kind road --n 1 --seed 0 \
  --duration-s 600
run estimate "$BUSUQ" estimate predict --csv logs/road-0-0000.csv --json
jcheck estimate 'd["method"] == "dnn" and
  abs(d["mass_kg"] / d["mass_label_kg"] - 1) < 0.05 and d["uncertainty_kg"] > 0'

run record "$BUSUQ" record --dist real --samples 2 --seed 1 --duration-s 1 --out runs.rrd --json
jcheck record 'd["samples"] == 2 and d["out"] == "runs.rrd"'
[ -s runs.rrd ] || fail "record: runs.rrd is empty"

step "bad input is one line, exit 2; a closed pipe ends quietly"
rc=0
"$BUSUQ" model --mass-kg -3 >bad.out 2>bad.err || rc=$?
[ "$rc" -eq 2 ] && [ "$(wc -l <bad.err)" -eq 1 ] && grep -q "mass_kg" bad.err ||
  fail "bad input: exit $rc, stderr '$(cat bad.err)'"
set +e +o pipefail
# head stops after one line: busuq exits 0 if it wrote everything first, else 141, quietly
"$BUSUQ" uq run --method pce --samples 5 --duration-s 1 --no-progress --json 2>pipe.err |
  head -1 >pipe.out
rc_head=("${PIPESTATUS[@]}")
# a reader that is gone before busuq writes (true exits at once): always 141, quietly
"$BUSUQ" model --mass-kg 15000 --json 2>gone.err | true
rc_gone=("${PIPESTATUS[@]}")
set -e -o pipefail
[ "$(cat pipe.out)" = "{" ] && [ ! -s pipe.err ] &&
  { [ "${rc_head[0]}" -eq 0 ] || [ "${rc_head[0]}" -eq 141 ]; } ||
  fail "| head -1: exit ${rc_head[0]}, stdout '$(cat pipe.out)', stderr '$(cat pipe.err)'"
[ "${rc_gone[0]}" -eq 141 ] && [ ! -s gone.err ] ||
  fail "| true: exit ${rc_gone[0]}, stderr '$(cat gone.err)'"

step "the wheel works: $(basename "$WHEEL")"
