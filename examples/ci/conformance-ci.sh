#!/usr/bin/env bash
# A renderer team's CI job with the gfx-oracle conformance suite (README, "Using it in CI").
#
# Runs the candidate in SHARDS cost-balanced shards (in a CI matrix each shard is its own
# job; here they run one after another), with the team's expectations file and flake
# retries, merges the shards into one results file, report and JUnit file, and compares
# with a baseline run (e.g. the artifact of the last run on main) when one is given.
#
# Exit status: 0 nothing regressed (expected failures and flakes allowed), 1 a pair failed
# unexpectedly, a listed failure passes (remove its line), or a regression against the
# baseline; 2 bad usage (a renderer spec that does not resolve, a bad expectations file).
set -uo pipefail

CONFORMANCE=${CONFORMANCE:-conformance}
RENDERER=${RENDERER:-mypkg.render:Mine}          # or an entry-point name, or cmd:"./build/myrast"
EXPECTATIONS=${EXPECTATIONS:-conformance-expectations.toml}
SHARDS=${SHARDS:-2}
RETRIES=${RETRIES:-2}
OUT=${OUT:-reports/ci}
BASELINE=${BASELINE:-}                           # a previous run's merged folder, if any
read -r -a SELECT <<< "${SELECT:---tag quick}"   # which scenes: --tag, --skip-tag, --scene [!]GLOB

status=0
step() {  # run a step, keep the worst exit status, go on (every artifact gets written)
  "$@"
  local rc=$?
  if [ "$rc" -gt "$status" ]; then status=$rc; fi
}

folders=()
for i in $(seq 1 "$SHARDS"); do
  step "$CONFORMANCE" run --renderer "$RENDERER" "${SELECT[@]}" --expectations "$EXPECTATIONS" \
    --retries "$RETRIES" --shard "$i/$SHARDS" --out "$OUT/shard-$i"
  folders+=("$OUT/shard-$i")
done
[ "$status" -ge 2 ] && exit "$status"
step "$CONFORMANCE" merge "${folders[@]}" --out "$OUT/all" --junit "$OUT/junit.xml"
if [ -n "$BASELINE" ]; then
  step "$CONFORMANCE" compare "$BASELINE" "$OUT/all"
fi
echo "conformance CI: exit $status (report: $OUT/all/index.html, JUnit: $OUT/junit.xml)"
exit "$status"
