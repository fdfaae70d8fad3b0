#!/usr/bin/env bash
# Record every shipped session (and stress case), or verify them against such recordings bit for
# bit: the check that a refactor or a kernel rewrite changed no output.
#   scripts/verify_sessions.sh record DIR    before the change
#   scripts/verify_sessions.sh verify DIR    after it (exit 1 if any session differs)
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:?record or verify}; dir=${2:?folder for the recordings}
mkdir -p "$dir"
fail=0
for s in sessions/*.toml sessions/stress/*.toml; do
  n=$(basename "$s" .toml)
  opts=(--frames 8 --gt-samples 4 --quality-every 4 --quiet --out "$dir/out_$n")
  if [ "$mode" = record ]; then
    rm -rf "$dir/$n.zarr"
    .venv/bin/workbench run "$s" "${opts[@]}" --record "$dir/$n.zarr" >/dev/null
    echo "recorded $n"
  else
    .venv/bin/workbench run "$s" "${opts[@]}" --verify "$dir/$n.zarr" | grep '^verify' || fail=1
  fi
done
exit $fail
