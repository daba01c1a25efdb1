#!/usr/bin/env bash
# Times the README's two commands on a fresh clone of this repository (nothing installed beforehand but
# what the machine ships) and writes docs/results/setup_times.json. Usage: bash bench/clean_clone.sh
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
git clone -q "$root" "$work/repo"
cd "$work/repo"
t0=$(date +%s); make test > "$work/test.log" 2>&1; t1=$(date +%s)
make demo > "$work/demo.log" 2>&1; t2=$(date +%s)
tests=$(grep -Eo '[0-9]+ passed' "$work/test.log" | tail -1)
mkdir -p "$root/docs/results"
cat > "$root/docs/results/setup_times.json" <<JSON
{"make_test_s": $((t1 - t0)), "make_demo_after_test_s": $((t2 - t1)), "tests": "$tests", "cpus": $(nproc)}
JSON
cat "$root/docs/results/setup_times.json"
rm -rf "$work"
